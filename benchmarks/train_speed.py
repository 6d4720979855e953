"""PPO training speed, where an iteration's time goes, and the learning figures.

Throughput: env steps/s of RLlib PPO on 2 cores, end to end (sampling plus learning), with the same
PPO settings (conf/train/sp.yaml) and the same MLP, side by side in this run on
  - bnash as shipped: ``BatchedGamesRunner`` stepping all games of a runner in one call;
  - bnash on RLlib's stock ``MultiAgentEnvRunner`` (``train.runner=rllib``, 2 runners x 8 games);
  - the reference ``overcooked==0.2.1`` wrapped minimally (``get_state_transition`` plus its
    lossless encoding, flattened), on the stock runner, 2 runners x 8 games.
Every figure is measured after one warm-up iteration, so ``--quick`` (fewer iterations, same batch)
predicts the full run's. Targets: bnash >= 3x the reference, and >= 10,000 env steps/s.

Profile: one process, no remote runners (so cProfile sees everything), the same PPO settings; the
shares of an iteration's CPU time spent stepping the env, in RLlib's connectors, in episode
bookkeeping and per-step metrics, in the runner's module forward pass, in the learner's update, and
in the weight sync. With remote runners (the stock setup), object transfer and waiting show as the
driver's sampling wall time less the runners' own sampling time.

Learning (not with --quick): the shipped PPO_SP's self-play return, each PPO_noop^p with its training
partner, and the PPO_SP learning curves before (stock runner, 8 epochs) and after (batched runner,
shipped settings) side by side, from benchmarks/results/training/.

Prints its figures, then one JSON line with ``env_steps_per_s``, ``reference_env_steps_per_s``,
``ratio``, ``stock_runner_env_steps_per_s`` and ``profile``.
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import glob
import json
import os
import pstats
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("RAY_DEDUP_LOGS", "0")

import gymnasium as gym
import numpy as np
from omegaconf import OmegaConf
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.multi_agent_env import MultiAgentEnv

from bnash import plots
from bnash.config import PPOSettings, PPOTrainConfig
from bnash.env.layouts import load_layout
from bnash.episodes import mean_and_stderr, sparse_returns_in_both_seats
from bnash.policies.base import NoopPartner
from bnash.policies.registry import resolve_policy, shipped_path
from bnash.runtime.ray_session import start_local_ray
from bnash.tables import markdown_table
from bnash.train.module import BnashPPOModule
from bnash.train.ppo import SHARED, build_rllib_config, net_spec

RESULTS = Path("benchmarks/results")
LAYOUT = "cramped_room"
HORIZON = 400


class ReferenceOvercookedEnv(MultiAgentEnv):
    """The reference implementation behind the same multi-agent API, with nothing added."""

    def __init__(self, config: dict[str, Any] | None = None) -> None:
        super().__init__()
        from bnash.env.reference import reference_actions, reference_mdp

        self.mdp = reference_mdp(load_layout(LAYOUT))
        self.actions = reference_actions()
        self.shaping_factor = 1.0
        self.agents = self.possible_agents = ["agent_0", "agent_1"]
        size = int(np.prod(self.mdp.lossless_state_encoding_shape))
        space = gym.spaces.Box(0.0, 20.0, (size,), np.float32)
        self.observation_spaces = {a: space for a in self.agents}
        self.action_spaces = {a: gym.spaces.Discrete(6) for a in self.agents}

    def _obs(self) -> dict[str, np.ndarray]:
        enc = self.mdp.lossless_state_encoding(self.state)
        return {a: np.asarray(e, dtype=np.float32).ravel() for a, e in zip(self.agents, enc, strict=True)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):  # type: ignore[override]
        self.state = self.mdp.get_standard_start_state()
        self.t = 0
        return self._obs(), {a: {} for a in self.agents}

    def step(self, action_dict):  # type: ignore[override]
        joint = [self.actions[int(action_dict[a])] for a in self.agents]
        self.state, info = self.mdp.get_state_transition(self.state, joint)
        self.t += 1
        team = sum(info["sparse_reward_by_agent"])
        rewards = {a: team + self.shaping_factor * s for a, s in zip(self.agents, info["shaped_reward_by_agent"], strict=True)}
        done = self.t >= HORIZON
        return (self._obs(), rewards, {"__all__": False}, {a: done for a in self.agents} | {"__all__": done},
                {a: {} for a in self.agents})


def shipped_settings(**changes: Any) -> PPOSettings:
    """PPO_SP's settings as conf/train/sp.yaml ships them, with ``changes``."""
    merged = OmegaConf.merge(OmegaConf.structured(PPOSettings), OmegaConf.load("conf/train/sp.yaml"))
    settings = OmegaConf.to_object(merged)
    assert isinstance(settings, PPOSettings)
    return dataclasses.replace(settings, **changes)


def shipped_torch_threads() -> int:
    return int(OmegaConf.load("conf/train_sp.yaml").get("torch_threads", 1))


STOCK = {"runner": "rllib", "num_env_runners": 2, "num_envs_per_env_runner": 8}  # the stock runner's best layout here


def algorithm(settings: PPOSettings, reference: bool = False) -> Any:
    cfg = PPOTrainConfig(train=settings)
    rl_config = build_rllib_config(cfg, None)
    if reference:
        # The same network on the reference's (larger) observation: only the input width differs.
        size = ReferenceOvercookedEnv().observation_spaces["agent_0"].shape[0]
        spec = dataclasses.replace(net_spec(cfg), obs_shape=(size,))
        module = RLModuleSpec(module_class=BnashPPOModule, model_config={"net_spec": spec.to_dict()})
        rl_config = rl_config.environment(ReferenceOvercookedEnv, env_config={}).rl_module(
            rl_module_spec=MultiRLModuleSpec(rl_module_specs={SHARED: module})
        )
    return rl_config.build_algo()


def throughput(settings: PPOSettings, iterations: int, reference: bool = False) -> dict[str, float]:
    """Env steps/s over ``iterations`` PPO iterations after one warm-up iteration, and the driver's
    wall time per iteration: sampling (with any transfer and waiting), the runners' own sampling,
    and the learner's update."""
    algo = algorithm(settings, reference)
    try:
        algo.train()
        start_steps = algo.metrics.peek(("env_runners", "num_env_steps_sampled_lifetime"), default=0)
        start = time.time()
        steps, timers = start_steps, []
        for _ in range(iterations):
            result = algo.train()
            steps = result["env_runners"]["num_env_steps_sampled_lifetime"]
            timers.append((result["timers"]["env_runner_sampling_timer"], result["env_runners"].get("sample", np.nan),
                           result["timers"]["learner_update_timer"]))
        sampling, runner_sampling, learner = np.nanmean(np.array(timers, dtype=float), axis=0)
        return {"env_steps_per_s": float((steps - start_steps) / (time.time() - start)),
                "sampling_wall_s": float(sampling), "runner_sampling_s": float(runner_sampling),
                "learner_update_s": float(learner)}
    finally:
        algo.stop()


def _cumulative(stats: pstats.Stats, file_suffix: str, function: str) -> float:
    return sum(ct for (file, _, name), (_, _, _, ct, _) in stats.stats.items()  # type: ignore[attr-defined]
               if name == function and file.endswith(file_suffix))


def profile(settings: PPOSettings, iterations: int) -> dict[str, float]:
    """Shares of an iteration's time, in one process (no remote runners), by where it is spent."""
    batched = settings.runner == "batched"
    algo = algorithm(dataclasses.replace(settings, num_env_runners=0))
    try:
        algo.train()
        profiler = cProfile.Profile()
        profiler.enable()
        for _ in range(iterations):
            algo.train()
        profiler.disable()
    finally:
        algo.stop()
    stats = pstats.Stats(profiler)
    total = _cumulative(stats, "algorithm.py", "_run_one_training_iteration")
    env_file = "game_batch.py" if batched else "multiagent_env.py"
    parts = {
        "env_stepping": _cumulative(stats, env_file, "step") + _cumulative(stats, env_file, "reset"),
        "connectors": _cumulative(stats, "connector_pipeline_v2.py", "__call__")
        - _cumulative(stats, "learner_connector_pipeline.py", "__call__"),
        "module_forward": _cumulative(stats, "torch_rl_module.py", "forward_exploration"),
        "learner_update": _cumulative(stats, "learner_group.py", "update"),
        "weight_sync": _cumulative(stats, "env_runner_group.py", "sync_weights"),
    }
    sampling = _cumulative(stats, "rollout_ops.py", "synchronous_parallel_sample")
    parts["episodes_and_metrics"] = sampling - parts["env_stepping"] - parts["connectors"] - parts["module_forward"]
    parts["other"] = total - sampling - parts["learner_update"] - parts["weight_sync"]
    # A difference of two cumulative times can come out a hair below zero.
    shares = {k: round(max(0.0, v) / total, 3) for k, v in parts.items()}
    shares["seconds_per_iteration"] = round(total / iterations, 3)
    return shares


def profile_table(profiles: dict[str, dict[str, float]]) -> str:
    """The profiles (runner -> :func:`profile`'s shares; the JSON line's ``profile``) as a table, a row a runner."""
    keys = ["env_stepping", "connectors", "episodes_and_metrics", "module_forward", "learner_update", "weight_sync", "other"]
    rows = [{"runner": name, "s/iteration": f"{shares['seconds_per_iteration']:.2f}",
             **{k: f"{shares[k]:.0%}" for k in keys}} for name, shares in profiles.items()]
    return markdown_table(rows, ["runner", "s/iteration", *keys])


def learning_figures() -> dict[str, Any]:
    """The shipped seed-0 models with their training partners, 20 episodes each, 10 in each seat."""
    layout = load_layout(LAYOUT)
    rng = np.random.default_rng(0)
    out: dict[str, Any] = {}
    sp = resolve_policy("ppo_sp", LAYOUT)
    mean, stderr = mean_and_stderr(sparse_returns_in_both_seats(layout, sp, sp, 20, rng))
    out["ppo_sp_self_play"] = {"mean": mean, "stderr": stderr, "env_steps": sp.metadata.get("env_steps")}  # type: ignore[attr-defined]
    for p in (0.0, 0.25, 0.5, 0.75, 1.0):
        name = f"ppo_noop{p:g}"
        if not shipped_path(name, LAYOUT).is_file():
            continue
        learner = resolve_policy(name, LAYOUT)
        partner = NoopPartner(sp, p)
        m, s = mean_and_stderr(sparse_returns_in_both_seats(layout, learner, partner, 20, rng))
        out[name] = {"mean_with_training_partner": m, "stderr": s}
    return out


def learning_curves() -> dict[str, Any]:
    """PPO_SP's curves before (stock runner) and after (batched runner), from the training histories
    under benchmarks/results/training/: when each first reached 200, and where it ended."""
    runs: dict[str, list[dict[str, float]]] = {}
    before = RESULTS / "ppo_sp_history.json"  # the shipped seed 0, stock runner, 8 epochs
    if before.is_file():
        runs["stock runner, seed 0"] = json.loads(before.read_text())
    for path in sorted(glob.glob(str(RESULTS / "training" / "ppo_sp_cramped_room_s*_batched_history.json"))):
        seed = Path(path).name.split("_s")[2].split("_")[0]
        runs[f"batched runner, seed {seed}"] = json.loads(Path(path).read_text())
    summary = {}
    for label, history in runs.items():
        first = next((h for h in history if h["train/sparse_return"] >= 200), None)
        summary[label] = {
            "env_steps": history[-1]["env_steps"],
            "final_sparse_return": history[-1]["train/sparse_return"],
            "first_200_env_steps": first["env_steps"] if first else None,
            "wall_clock_min": history[-1]["elapsed_s"] / 60 if "elapsed_s" in history[-1] else None,
        }
    if runs:
        plots.learning_curves_png(runs, RESULTS / "ppo_sp_learning_curves_runners.png",
                                  "PPO_SP self-play on cramped_room: stock vs batched runner")
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="throughput and profile only, about 2 minutes")
    args = parser.parse_args()
    iterations = 3 if args.quick else 8
    import torch

    torch.set_num_threads(shipped_torch_threads())  # the learner runs in this process, as in bnash train sp
    shipped = shipped_settings()
    session = start_local_ray(num_cpus=2, log_to_driver=False)  # loopback only, ended with this process
    try:
        ours = throughput(shipped, iterations)
        stock = throughput(shipped_settings(**STOCK), iterations)
        reference = throughput(shipped_settings(**STOCK), iterations, reference=True)
        profiles = {"batched": profile(shipped, max(2, iterations // 2)),
                    "stock": profile(shipped_settings(**STOCK), max(2, iterations // 2))}
    finally:
        session.stop()
    ratio = ours["env_steps_per_s"] / reference["env_steps_per_s"]
    print(f"PPO env steps/s on 2 cores, PPO settings of conf/train/sp.yaml ({shipped.num_epochs} epochs,"
          f" batch {shipped.train_batch_size}, minibatch {shipped.minibatch_size}), {iterations} iterations after a warm-up:")
    print(f"  bnash, batched runner ({shipped.num_env_runners} remote runners, {shipped.num_envs_per_env_runner} games each):"
          f" {ours['env_steps_per_s']:,.0f}")
    print(f"  bnash, stock runner (2 runners x 8 games): {stock['env_steps_per_s']:,.0f}")
    print(f"  reference, stock runner (2 runners x 8 games): {reference['env_steps_per_s']:,.0f}")
    print(f"  ratio bnash / reference: {ratio:.2f} (target >= 3); bnash target >= 10,000")
    for name, t in (("batched", ours), ("stock", stock), ("reference", reference)):
        print(f"  {name}: per iteration, sampling wall {t['sampling_wall_s']:.2f} s"
              f" (runners' own {t['runner_sampling_s']:.2f} s), learner {t['learner_update_s']:.2f} s")
    print("profile, one process, shares of an iteration:")
    print(profile_table(profiles))
    figures: dict[str, Any] = {
        "env_steps_per_s": round(ours["env_steps_per_s"], 1),
        "reference_env_steps_per_s": round(reference["env_steps_per_s"], 1),
        "ratio": round(ratio, 2),
        "stock_runner_env_steps_per_s": round(stock["env_steps_per_s"], 1),
        "iterations": iterations,
        "timers": {"batched": ours, "stock": stock, "reference": reference},
        "profile": profiles,
    }
    if not args.quick:
        learning = learning_figures()
        learning["curves"] = learning_curves()
        for key, value in learning.items():
            print(f"{key}: {value}")
        figures["learning"] = learning
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
