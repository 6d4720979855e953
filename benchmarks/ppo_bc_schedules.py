"""PPO_BC trained two ways, side by side: BC in every episode, or Carroll et al.'s schedule.

Plays each PPO_BC file with BC (its training partner, the criterion for which one ships: H_proxy is
for evaluation only) and with H_proxy, on cramped_room, 400-step episodes in both player orders,
the same episode seeds for both files. Writes ``benchmarks/results/ppo_bc_schedules.json`` and ends
with one JSON line.

    .venv/bin/python benchmarks/ppo_bc_schedules.py ALWAYS.pt SCHEDULE.pt [--episodes 30]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from bnash.env.layouts import load_layout
from bnash.episodes import mean_and_stderr, play_episodes
from bnash.policies.artifact import load_policy
from bnash.policies.registry import resolve_policy

LAYOUT = "cramped_room"
RESULTS = Path(__file__).resolve().parent / "results" / "ppo_bc_schedules.json"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("always", help="PPO_BC trained with BC in every episode")
    parser.add_argument("schedule", help="PPO_BC trained with the partner-share schedule")
    parser.add_argument("--episodes", type=int, default=30, help="episodes per player order")
    args = parser.parse_args()
    layout = load_layout(LAYOUT)
    out: dict[str, dict[str, list[float]]] = {}
    for label, path in (("always_bc", args.always), ("schedule", args.schedule)):
        policy = load_policy(path)
        for partner_name in ("bc", "h_proxy"):
            returns = []
            for first, seed in ((True, 11), (False, 12)):
                partner = resolve_policy(partner_name, LAYOUT)
                pair = (policy, partner) if first else (partner, policy)
                returns.append(play_episodes(layout, *pair, args.episodes, np.random.default_rng(seed)).sparse_return)
            mean, stderr = mean_and_stderr(np.concatenate(returns))
            out.setdefault(label, {})[partner_name] = [round(mean, 2), round(stderr, 2)]
            print(f"{label:>10} + {partner_name:<8} {mean:6.1f} ± {stderr:.1f}  ({2 * args.episodes} episodes)")
    RESULTS.write_text(json.dumps({"episodes_per_order": args.episodes, "results": out,
                                   "files": {"always_bc": args.always, "schedule": args.schedule}}, indent=1))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
