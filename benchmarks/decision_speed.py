"""Speed of the Bayes-Nash agent on cramped_room with the shipped policies, one core: the batched
planner (``planning=batched``) side by side with the first waves' per-game loop
(``planning=per_game``), in one run.

Two figures, both in CPU time of this process (the cores may be shared; CPU time is the cost on a
free core):

- **Latency of one game**: for each (k, H, leaf value), the CPU milliseconds of ``act`` (k joint
  rollouts of H steps, the k x k game in one batched simulation, the critic on its end states,
  equilibrium selection) plus ``observe`` (the HMM update), at each step of one recorded episode
  of the agent with H_proxy (PPO_SP if H_proxy is not shipped), the same states for both paths,
  which take turns step by step; median and 90th percentile. Target: the batched path no slower than the per-game one for a
  single game.
- **Throughput**: Bayes-Nash {PPO_SP, PPO_noop^0.75} (k = 4, H = 10, leaf values) + H_proxy
  episodes of 400 steps per CPU second, for batches of 1 (four of them), 10 and 50 games
  (as ``play_episodes`` plays them in evaluation), the two paths taking turns step by step. Target: at 10
  games the batched path at least 8x the per-game one.

Writes ``benchmarks/results/decision_speed.json`` and ``decision_speed.txt`` (not with
``--quick``); prints a table, then one JSON line holding ``decision_ms_median`` (batched, single
game, k = 4, H = 10, leaf values), its per-game twin, ``episodes_per_cpu_s`` per path and batch
size, and ``batched_over_per_game`` per batch size.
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
from bnash.env.state import BatchState, start_state
from bnash.policies.base import Policy
from bnash.policies.registry import UnknownPolicyError, resolve_policy

LAYOUT = "cramped_room"
RESULTS = Path(__file__).resolve().parent / "results"
PLANNINGS = (Planning.per_game, Planning.batched)
LATENCY_SETTINGS = [(2, 10, "critic"), (4, 10, "critic"), (4, 10, "none"), (8, 10, "critic"), (16, 10, "critic"),
                    (4, 5, "critic"), (4, 20, "critic"), (4, 40, "critic")]
BATCH_SIZES = (1, 10, 50)
BATCHES = {1: 4, 10: 1, 50: 1}  # batches played per size: single games vary most from episode to episode
EPISODE_STEPS = 400  # the study's episode length


def partner_policy() -> Policy:
    try:
        return resolve_policy("h_proxy", LAYOUT)
    except UnknownPolicyError:
        return resolve_policy("ppo_sp", LAYOUT)


def recorded_episode(types: list[PartnerType], partner: Policy, steps: int, seed: int = 0) -> list[tuple[BatchState, np.ndarray]]:
    """The (state, joint action) of each of ``steps`` steps of one episode of the default agent
    (per-game) with ``partner``: both paths are timed on these same states and observations, so
    they believe the same and plan for the same types."""
    agent = BayesNashAgent(types, BayesNashSettings(planning=Planning.per_game), LAYOUT)
    rng = np.random.default_rng(seed)
    agent.reset()
    partner.reset()
    state = start_state(load_layout(LAYOUT))
    out = []
    for _ in range(steps):
        joint = np.stack([agent.act(state, 0, rng), partner.act(state, 1, rng)], axis=1)
        agent.observe(state, joint, 0)
        partner.observe(state, joint, 1)
        out.append((state, joint))
        state = step(state, joint).state
    return out


def time_decisions(types: list[PartnerType], episode: list[tuple[BatchState, np.ndarray]], k: int, horizon: int,
                   leaf_value: str = "critic", seed: int = 0) -> dict[Planning, np.ndarray]:
    """CPU milliseconds of (act + observe) of one game at each step of the recorded ``episode``, per
    path; the two paths take turns step by step (first one, then the other), so the machine's load
    weighs on both alike."""
    agents = {p: BayesNashAgent(types, BayesNashSettings(k=k, plan_steps=horizon, leaf_value=leaf_value, planning=p), LAYOUT)
              for p in PLANNINGS}
    rngs = {p: np.random.default_rng(seed) for p in PLANNINGS}
    times = {p: np.empty(len(episode)) for p in PLANNINGS}
    for agent in agents.values():
        agent.reset()
    for t, (state, joint) in enumerate(episode):
        for planning in PLANNINGS if t % 2 == 0 else PLANNINGS[::-1]:
            start = time.process_time()
            agents[planning].act(state, 0, rngs[planning])
            agents[planning].observe(state, joint, 0)
            times[planning][t] = (time.process_time() - start) * 1e3
    return times


def episodes_per_cpu_s(types: list[PartnerType], num_games: int, batches: int, episode_steps: int,
                       seed: int = 0) -> dict[Planning, float]:
    """Bayes-Nash (k = 4, H = 10, leaf values) + H_proxy episodes per CPU second, per path:
    ``batches`` batches of ``num_games`` games, each batch played as one (the steps of
    :func:`bnash.episodes.play_episodes`: act, act, observe, observe, step). The two pairings take
    turns step by step, each timed on its own. A shortened episode counts as ``episode_steps / 400``
    of one."""
    layout = load_layout(LAYOUT)
    cpu = dict.fromkeys(PLANNINGS, 0.0)
    for batch in range(batches):
        agents = {p: BayesNashAgent(types, BayesNashSettings(planning=p), LAYOUT, horizon_steps=EPISODE_STEPS)
                  for p in PLANNINGS}
        partners = {p: partner_policy() for p in PLANNINGS}
        rngs = {p: np.random.default_rng([seed, batch]) for p in PLANNINGS}
        states = {p: start_state(layout, num_games) for p in PLANNINGS}
        for p in PLANNINGS:
            agents[p].reset()
            partners[p].reset()
        for t in range(episode_steps):
            for p in PLANNINGS if t % 2 == 0 else PLANNINGS[::-1]:
                start = time.process_time()
                state = states[p]
                joint = np.stack([agents[p].act(state, 0, rngs[p]), partners[p].act(state, 1, rngs[p])], axis=1)
                agents[p].observe(state, joint, 0)
                partners[p].observe(state, joint, 1)
                states[p] = step(state, joint).state
                cpu[p] += time.process_time() - start
    return {p: batches * num_games * episode_steps / EPISODE_STEPS / cpu[p] for p in PLANNINGS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="fewer steps: 60 per latency setting, 100-step episodes")
    args = parser.parse_args()
    torch.set_num_threads(1)
    steps = 60 if args.quick else 200
    episode_steps = 100 if args.quick else EPISODE_STEPS
    types = load_types(list(WITHOUT_HUMAN_DATA), LAYOUT)
    partner = partner_policy()
    episode = recorded_episode(types, partner, steps)  # also warms up numba and torch

    latency: dict[str, dict[str, tuple[float, float]]] = {p.value: {} for p in PLANNINGS}
    for k, horizon, leaf in LATENCY_SETTINGS:
        for planning, ms in time_decisions(types, episode, k, horizon, leaf).items():
            latency[planning.value][f"k{k}_h{horizon}_{leaf}"] = (float(np.median(ms)), float(np.percentile(ms, 90)))
    throughput: dict[str, dict[str, float]] = {p.value: {} for p in PLANNINGS}
    for num_games in BATCH_SIZES:
        for planning, rate in episodes_per_cpu_s(types, num_games, BATCHES[num_games], episode_steps).items():
            throughput[planning.value][str(num_games)] = rate
    lines = [f"Bayes-Nash speed on {LAYOUT}, one core, CPU time ({partner.name} partner; "
             f"{'quick: ' if args.quick else ''}{steps} steps per latency setting, {episode_steps}-step episodes)",
             "", "Latency of one game, act + observe, CPU ms:",
             f"{'k':>3} {'H':>3} {'leaf':>7} {'per-game median':>16} {'p90':>7} {'batched median':>15} {'p90':>7}"]
    for k, horizon, leaf in LATENCY_SETTINGS:
        key = f"k{k}_h{horizon}_{leaf}"
        (pm, p90), (bm, b90) = latency["per_game"][key], latency["batched"][key]
        lines.append(f"{k:>3} {horizon:>3} {leaf:>7} {pm:>16.2f} {p90:>7.2f} {bm:>15.2f} {b90:>7.2f}")
    lines += ["", "Episodes per CPU second, BN (k = 4, H = 10, leaf values) + partner:",
              f"{'games':>6} {'per-game':>9} {'batched':>8} {'batched / per-game':>19}"]
    ratios = {}
    for num_games in BATCH_SIZES:
        per_game, batched = throughput["per_game"][str(num_games)], throughput["batched"][str(num_games)]
        ratios[str(num_games)] = round(batched / per_game, 2)
        lines.append(f"{num_games:>6} {per_game:>9.3f} {batched:>8.3f} {batched / per_game:>19.2f}")
    main_key = "k4_h10_critic"
    line = {
        "decision_ms_median": round(latency["batched"][main_key][0], 3),
        "decision_ms_p90": round(latency["batched"][main_key][1], 3),
        "decision_ms_median_per_game": round(latency["per_game"][main_key][0], 3),
        "single_game_batched_over_per_game_ms": round(latency["batched"][main_key][0] / latency["per_game"][main_key][0], 3),
        "decision_ms_median_no_leaf": round(latency["batched"]["k4_h10_none"][0], 3),
        "by_k_h_leaf": {key: round(v[0], 3) for key, v in latency["batched"].items()},
        "by_k_h_leaf_per_game": {key: round(v[0], 3) for key, v in latency["per_game"].items()},
        "episodes_per_cpu_s": {p: {n: round(v, 4) for n, v in by_n.items()} for p, by_n in throughput.items()},
        "batched_over_per_game": ratios,
        "episode_steps": episode_steps,
        "clock": "process CPU time, 1 torch thread",
    }
    text = "\n".join(lines)
    print(text)
    if not args.quick:
        (RESULTS / "decision_speed.json").write_text(json.dumps(line, indent=1) + "\n")
        (RESULTS / "decision_speed.txt").write_text(text + "\n" + json.dumps(line) + "\n")
    print(json.dumps(line))


if __name__ == "__main__":
    main()
