"""Decision latency of the Bayes-Nash agent on cramped_room with the shipped policies, one core.

For each (k, H, leaf value) it times ``act`` (belief argmax, k joint rollouts of H steps, the k x k
game in one batched simulation, the critic on the k x k end states in one forward pass,
equilibrium selection) plus ``observe`` (the HMM update) from states of a real episode against
H_proxy (or PPO_SP if H_proxy is not shipped), and reports the median and the 90th percentile in
milliseconds. Target: median <= 5 ms at k = 4, H = 10 with leaf values (the default).

Writes ``benchmarks/results/decision_speed.json``; prints a table, then one JSON line holding
``decision_ms_median`` at k = 4, H = 10 with leaf values, and the same without.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import torch

from bnash.bayes_nash.agent import BayesNashAgent, BayesNashSettings
from bnash.bayes_nash.types import WITHOUT_HUMAN_DATA, load_types
from bnash.env.dynamics import step
from bnash.env.layouts import load_layout
from bnash.env.state import start_state
from bnash.policies.registry import UnknownPolicyError, resolve_policy

LAYOUT = "cramped_room"
RESULTS = Path(__file__).resolve().parent / "results"


def time_decisions(k: int, horizon: int, steps: int, leaf_value: str = "critic", seed: int = 0) -> np.ndarray:
    """Milliseconds per (act + observe) over ``steps`` steps of one episode."""
    layout = load_layout(LAYOUT)
    settings = BayesNashSettings(k=k, horizon=horizon, leaf_value=leaf_value)
    agent = BayesNashAgent(load_types(list(WITHOUT_HUMAN_DATA), LAYOUT), settings, LAYOUT)
    try:
        partner = resolve_policy("h_proxy", LAYOUT)
    except UnknownPolicyError:
        partner = resolve_policy("ppo_sp", LAYOUT)
    rng = np.random.default_rng(seed)
    agent.reset()
    partner.reset()
    state = start_state(layout)
    times = np.empty(steps)
    for t in range(steps):
        start = time.perf_counter()
        robot = agent.act(state, 0, rng)
        human = partner.act(state, 1, rng)
        joint = np.stack([robot, human], axis=1)
        agent.observe(state, joint, 0)
        times[t] = (time.perf_counter() - start) * 1e3
        partner.observe(state, joint, 1)
        state = step(state, joint).state
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer steps per setting")
    args = parser.parse_args()
    torch.set_num_threads(1)
    steps = 60 if args.quick else 200
    time_decisions(4, 10, 5)  # warm up numba and torch
    rows = []
    for k, horizon, leaf in [(2, 10, "critic"), (4, 10, "critic"), (4, 10, "none"), (8, 10, "critic"), (16, 10, "critic"),
                             (4, 5, "critic"), (4, 20, "critic"), (4, 40, "critic")]:
        ms = time_decisions(k, horizon, steps, leaf)
        rows.append((k, horizon, leaf, float(np.median(ms)), float(np.percentile(ms, 90))))
    print(f"{'k':>3} {'H':>3} {'leaf':>7} {'median ms':>10} {'p90 ms':>8}")
    for k, horizon, leaf, median, p90 in rows:
        print(f"{k:>3} {horizon:>3} {leaf:>7} {median:>10.2f} {p90:>8.2f}")
    main_row = next(r for r in rows if r[:3] == (4, 10, "critic"))
    no_leaf = next(r for r in rows if r[:3] == (4, 10, "none"))
    line = {
        "decision_ms_median": round(main_row[3], 3),
        "decision_ms_p90": round(main_row[4], 3),
        "decision_ms_median_no_leaf": round(no_leaf[3], 3),
        "by_k_h_leaf": {f"k{k}_h{h}_{leaf}": round(m, 3) for k, h, leaf, m, _ in rows},
    }
    if not args.quick:
        (RESULTS / "decision_speed.json").write_text(json.dumps(line, indent=1))
    print(json.dumps(line))


if __name__ == "__main__":
    main()
