"""What the critic the planner adds at the horizon measures: the shipped robots' value against the
team's realised discounted sparse return-to-go.

The Bayes-Nash leaf value is ``leaf_scale · γ^H' · V(s_H')``, with V the type's robot critic. The
README says V is the team's discounted sparse return-to-go (γ = 0.99, 20 per soup), since the
shipped models end training with no shaped reward. This script checks that on cramped_room, for
every training seed's PPO_SP (with PPO_SP) and PPO_noop^0.75 (with PPO_SP at noop rate 0.75, its
training partner): it plays 16 episodes of 400 steps, records V(s_t) of the robot (seat 0) and the
realised G_t = Σ_k γ^k r_{t+k} of the team's sparse reward, and reports their means over windows
of timesteps, pooled over the seeds. Near the episode's end G_t falls (the episode is cut at 400
steps) while V need not: a critic trained by bootstrapping at the time limit values a state as if
the game went on.

Writes ``benchmarks/results/critic_scale.{json,md}``; ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from bnash.env.dynamics import step
from bnash.env.layouts import load_layout
from bnash.env.state import start_state
from bnash.policies.registry import resolve_policy
from bnash.tables import markdown_table

RESULTS = Path(__file__).resolve().parent / "results"
LAYOUT = "cramped_room"
PAIRS = {"PPO_SP with PPO_SP": ("ppo_sp", "ppo_sp"),
         "PPO_noop^0.75 with PPO_SP, noop 0.75": ("ppo_noop0.75", "noop(ppo_sp,0.75)")}
WINDOWS = ((0, 100), (100, 200), (200, 300), (300, 360), (360, 390), (390, 400))
GAMMA = 0.99  # the shipped models' training γ


def values_and_returns(robot: str, partner: str, seed: int, episodes: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """``(T, n)`` the robot's V(s_t) and the realised discounted team sparse return-to-go G_t."""
    layout = load_layout(LAYOUT)
    me, other = resolve_policy(robot, LAYOUT, seed), resolve_policy(partner, LAYOUT, seed)
    rng = np.random.default_rng(seed)
    state = start_state(layout, episodes)
    values, rewards = np.zeros((horizon, episodes)), np.zeros((horizon, episodes))
    for t in range(horizon):
        values[t] = me.value(state, 0)  # type: ignore[attr-defined]
        result = step(state, np.stack([me.act(state, 0, rng), other.act(state, 1, rng)], axis=1))
        rewards[t] = result.sparse_reward.sum(axis=1)
        state = result.state
    returns, to_go = np.zeros_like(rewards), np.zeros(episodes)
    for t in reversed(range(horizon)):
        to_go = rewards[t] + GAMMA * to_go
        returns[t] = to_go
    return values, returns


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--episodes", type=int, default=16)
    args = parser.parse_args()
    figures: dict[str, list[dict[str, float]]] = {}
    for label, (robot, partner) in PAIRS.items():
        runs = [values_and_returns(robot, partner, seed, args.episodes, 400) for seed in args.seeds]
        values, returns = np.concatenate([v for v, _ in runs], axis=1), np.concatenate([g for _, g in runs], axis=1)
        figures[label] = [{"from": lo, "to": hi, "value": float(values[lo:hi].mean()),
                           "return_to_go": float(returns[lo:hi].mean()),
                           "ratio": float(values[lo:hi].mean() / returns[lo:hi].mean())} for lo, hi in WINDOWS]
        for w in figures[label]:
            print(f"{label}, steps {w['from']}-{w['to']}: V {w['value']:.1f}, G {w['return_to_go']:.1f}, V/G {w['ratio']:.3f}")
    columns = ["pairing", "timesteps", "mean V(s_t)", "mean realised G_t", "V / G"]
    rows = [dict(zip(columns, [label, f"{w['from']}-{w['to']}", f"{w['value']:.1f}", f"{w['return_to_go']:.1f}",
                               f"{w['ratio']:.3f}"], strict=True)) for label, ws in figures.items() for w in ws]
    note = (f"cramped_room, training seeds {args.seeds}, {args.episodes} episodes of 400 steps each, the robot in seat 0;"
            f" G_t = the team's sparse return from t to the episode's end, discounted by {GAMMA}.")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "critic_scale.json").write_text(json.dumps({"note": note, "pairings": figures}, indent=1) + "\n")
    (RESULTS / "critic_scale.md").write_text(f"# The critic against the realised return-to-go\n\n{note}\n\n"
                                             f"{markdown_table(rows, columns)}\n")
    print(json.dumps({label: {"first_100_ratio": round(ws[0]["ratio"], 3), "last_10_ratio": round(ws[-1]["ratio"], 3)}
                      for label, ws in figures.items()}))


if __name__ == "__main__":
    main()
