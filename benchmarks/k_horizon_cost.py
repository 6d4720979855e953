"""What the ``k_horizon`` sweep costs per episode, batched against per-game, side by side: for each
(k, H, leaf value) cell of the sweep, Bayes-Nash {PPO_SP, PPO_noop^0.75} + H_proxy on cramped_room,
CPU seconds per 400-step episode of the per-game path one game at a time (the sweep at 10 episodes
a job: one game per unit) and of the batched path 5 games at a time (the sweep at 50 episodes a
job: 5 seeds x 2 positions x 5 games). The two take turns step by step over the first ``--steps``
steps of an episode (the cost of a step barely changes along an episode until the last H steps).

The sweep's wall time at 50 episodes a job is then estimated from its measured 67.1 min at 10:
``67.1 min x (50 x sum of batched costs) / (10 x sum of per-game costs)``.

Writes ``benchmarks/results/k_horizon_cost.json``; prints a table, then one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np
import torch

from bnash.bayes_nash.agent import BayesNashAgent, BayesNashSettings, Planning
from bnash.bayes_nash.type_set import WITHOUT_HUMAN_DATA, PartnerType, load_types
from bnash.env.dynamics import step
from bnash.env.layouts import load_layout
from bnash.env.state import start_state
from bnash.policies.registry import resolve_policy

LAYOUT = "cramped_room"
RESULTS = Path(__file__).resolve().parent / "results"
GAMES = {Planning.per_game: 1, Planning.batched: 5}  # games a unit plays at 10 and at 50 episodes a job
MEASURED_10_EPISODES_MIN = 67.1  # the sweep at 10 episodes a job (README, benchmarks/results/sweeps/k_horizon/)


def cost_per_episode(types: list[PartnerType], k: int, horizon: int, leaf: str, steps: int) -> dict[str, float]:
    """CPU seconds per 400-step episode of each path, from ``steps`` steps taken in turns."""
    layout = load_layout(LAYOUT)
    agents = {p: BayesNashAgent(types, BayesNashSettings(k=k, plan_steps=horizon, leaf_value=leaf, planning=p), LAYOUT)
              for p in GAMES}
    partners = {p: resolve_policy("h_proxy", LAYOUT) for p in GAMES}
    rngs = {p: np.random.default_rng(0) for p in GAMES}
    states = {p: start_state(layout, n) for p, n in GAMES.items()}
    cpu = dict.fromkeys(GAMES, 0.0)
    for p in GAMES:
        agents[p].reset()
        partners[p].reset()
    order = list(GAMES)
    for t in range(steps):
        for p in order if t % 2 == 0 else order[::-1]:
            state, start = states[p], time.process_time()
            joint = np.stack([agents[p].act(state, 0, rngs[p]), partners[p].act(state, 1, rngs[p])], axis=1)
            agents[p].observe(state, joint, 0)
            partners[p].observe(state, joint, 1)
            states[p] = step(state, joint).state
            cpu[p] += time.process_time() - start
    return {p.value: cpu[p] / GAMES[p] * 400 / steps for p in GAMES}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=40, help="steps measured per cell")
    args = parser.parse_args()
    torch.set_num_threads(1)
    types = load_types(list(WITHOUT_HUMAN_DATA), LAYOUT)
    cost_per_episode(types, 4, 10, "critic", 5)  # warm up numba and torch
    cells = {}
    print(f"{'k':>3} {'H':>3} {'leaf':>7} {'per-game s/ep':>14} {'batched s/ep':>13}")
    for k in (1, 2, 4, 8, 16):
        for horizon in (5, 10, 20, 40):
            for leaf in ("none", "critic"):
                c = cells[f"k{k}_h{horizon}_{leaf}"] = cost_per_episode(types, k, horizon, leaf, args.steps)
                print(f"{k:>3} {horizon:>3} {leaf:>7} {c['per_game']:>14.2f} {c['batched']:>13.2f}", flush=True)
    per_game = sum(c["per_game"] for c in cells.values())
    batched = sum(c["batched"] for c in cells.values())
    line = {
        "steps_per_cell": args.steps,
        "sum_per_game_cpu_s_per_episode": round(per_game, 2),
        "sum_batched_cpu_s_per_episode": round(batched, 2),
        "per_episode_per_game_over_batched": round(per_game / batched, 2),
        "sweep_50_episodes_min_estimate": round(MEASURED_10_EPISODES_MIN * 50 * batched / (10 * per_game), 1),
        "sweep_50_episodes_per_game_min_estimate": round(MEASURED_10_EPISODES_MIN * 5, 1),
        "cells": {key: {p: round(v, 3) for p, v in c.items()} for key, c in cells.items()},
    }
    (RESULTS / "k_horizon_cost.json").write_text(json.dumps(line, indent=1) + "\n")
    print(json.dumps(line))


if __name__ == "__main__":
    main()
