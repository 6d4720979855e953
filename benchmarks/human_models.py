"""The human models against the published setting (Carroll et al. 2019, REFERENCE §3).

On cramped_room with the simulator and the shipped models, 400-step episodes in both player
orders, mean ± standard error over episodes, beside Carroll et al.'s numbers. Also reports the BC
and H_proxy validation accuracies beside the published range (about 0.62 to 0.71).

Ends with one JSON line of the pair means.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from bnash.env.layouts import load_layout
from bnash.evaluate.rollout import mean_and_stderr, play_episodes
from bnash.policies.registry import UnknownPolicyError, resolve_policy

LAYOUT = "cramped_room"
PAIRS = [
    ("ppo_sp", "ppo_sp", "198.8 ± 4.1"),
    ("ppo_sp", "h_proxy", "96.8 ± 5.3 / 111.2 ± 3.0"),
    ("bc", "h_proxy", "103.5 ± 3.4 / 110.0 ± 3.4"),
    ("ppo_bc", "h_proxy", "156.4 ± 1.5 / 163.9 ± 1.6"),
    ("h_proxy", "h_proxy", "115.0 ± 3.3"),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=50, help="episodes per player order")
    parser.add_argument("--quick", action="store_true", help="10 episodes per order")
    args = parser.parse_args()
    episodes = 10 if args.quick else args.episodes
    layout = load_layout(LAYOUT)
    rng = np.random.default_rng(0)
    means: dict[str, float] = {}
    print(f"{'pair':<20}{'first order':>16}{'second order':>16}{'both':>16}   Carroll et al.")
    for a, b, published in PAIRS:
        try:
            orders = []
            for first in (True, False):
                p, q = resolve_policy(a, LAYOUT), resolve_policy(b, LAYOUT)
                seat0, seat1 = (p, q) if first else (q, p)
                orders.append(play_episodes(layout, seat0, seat1, episodes, rng).sparse_return)
        except UnknownPolicyError as err:
            print(f"{a} + {b}: skipped ({err})")
            continue
        both = mean_and_stderr(np.concatenate(orders))
        cells = [f"{m:.1f} ± {s:.1f}" for m, s in (mean_and_stderr(o) for o in orders)]
        print(f"{a + ' + ' + b:<20}{cells[0]:>16}{cells[1]:>16}{both[0]:>10.1f} ± {both[1]:.1f}   {published}")
        means[f"{a}+{b}"] = round(both[0], 2)
    for name in ("bc", "h_proxy"):
        try:
            policy = resolve_policy(name, LAYOUT)
        except UnknownPolicyError:
            continue
        meta = getattr(policy, "metadata", None) or getattr(getattr(policy, "base", None), "metadata", {})
        print(f"{name} validation accuracy {meta.get('val_accuracy', float('nan')):.3f}"
              f" (published range about 0.62 to 0.71)")
    print(json.dumps(means))


if __name__ == "__main__":
    main()
