"""PPO training speed and learning figures.

Throughput: env steps/s of RLlib PPO on 2 cores, end to end (sampling plus learning), with the same
PPO config (2 env runners x 8 envs, the shipped MLP), side by side in this run on
  - bnash's ``OvercookedMultiAgentEnv`` (compact features), and
  - the reference ``overcooked==0.2.1`` wrapped minimally (``get_state_transition`` plus its
    lossless encoding, flattened).
Target: >= 4,000 env steps/s for bnash; the reference reached about 1,850 in REFERENCE §5.

Learning (not with --quick): the shipped PPO_SP's training curve (steps, wall-clock, when the sparse
return first reached 200), its self-play sparse return over 20 episodes of 400 steps, and each
PPO_noop^p with its own training partner.

Prints its figures, then one JSON line with ``env_steps_per_s`` and ``reference_env_steps_per_s``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from typing import Any

os.environ.setdefault("RAY_DEDUP_LOGS", "0")

import gymnasium as gym
import numpy as np
import ray
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.env.multi_agent_env import MultiAgentEnv

from bnash.config import PPOSettings, PPOTrainConfig
from bnash.env.layouts import load_layout
from bnash.episodes import mean_and_stderr, play_episodes
from bnash.policies.base import NoopPartner
from bnash.policies.registry import resolve_policy, shipped_path
from bnash.train.module import BnashPPOModule
from bnash.train.ppo import SHARED, build_rllib_config, net_spec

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


def throughput(env_class: Any, iterations: int, batch: int) -> float:
    """Env steps/s over ``iterations`` PPO iterations after one warm-up iteration."""
    cfg = PPOTrainConfig(train=PPOSettings(train_batch_size=batch, minibatch_size=min(2000, batch)))
    rl_config = build_rllib_config(cfg, None)
    if env_class is not None:
        # The same network on the reference's (larger) observation: only the input width differs.
        size = ReferenceOvercookedEnv().observation_spaces["agent_0"].shape[0]
        spec = dataclasses.replace(net_spec(cfg), obs_shape=(size,))
        module = RLModuleSpec(module_class=BnashPPOModule, model_config={"net_spec": spec.to_dict()})
        rl_config = rl_config.environment(env_class, env_config={}).rl_module(
            rl_module_spec=MultiRLModuleSpec(rl_module_specs={SHARED: module})
        )
    algo = rl_config.build_algo()
    try:
        algo.train()
        start_steps = algo.metrics.peek(("env_runners", "num_env_steps_sampled_lifetime"), default=0)
        start = time.time()
        steps = start_steps
        for _ in range(iterations):
            result = algo.train()
            steps = result["env_runners"]["num_env_steps_sampled_lifetime"]
        return float((steps - start_steps) / (time.time() - start))
    finally:
        algo.stop()


def learning_figures() -> dict[str, Any]:
    """From the shipped models and their training history (metadata and runs/ progress)."""
    layout = load_layout(LAYOUT)
    rng = np.random.default_rng(0)
    out: dict[str, Any] = {}
    sp = resolve_policy("ppo_sp", LAYOUT)
    mean, stderr = mean_and_stderr(play_episodes(layout, sp, sp, 20, rng).sparse_return)
    out["ppo_sp_self_play"] = {"mean": mean, "stderr": stderr, "env_steps": sp.metadata.get("env_steps")}  # type: ignore[attr-defined]
    history_file = f"runs/ppo_sp/{LAYOUT}/seed0/history.json"
    if os.path.isfile(history_file):
        with open(history_file) as f:
            history = json.load(f)
        first = next((h for h in history if h["train/sparse_return"] >= 200), None)
        def minutes(entry: dict[str, Any] | None) -> float | None:  # runs before bnash logged wall time have none
            return entry["elapsed_s"] / 60 if entry and "elapsed_s" in entry else None

        out["ppo_sp_training"] = {
            "env_steps": history[-1]["env_steps"],
            "wall_clock_min": minutes(history[-1]),
            "first_200_env_steps": first["env_steps"] if first else None,
            "first_200_min": minutes(first),
        }
    for p in (0.0, 0.25, 0.5, 0.75, 1.0):
        name = f"ppo_noop{p:g}"
        if not shipped_path(name, LAYOUT).is_file():
            continue
        learner = resolve_policy(name, LAYOUT)
        partner = NoopPartner(sp, p)
        m, s = mean_and_stderr(play_episodes(layout, learner, partner, 20, rng).sparse_return)
        out[name] = {"mean_with_training_partner": m, "stderr": s}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="throughput only, under 60 s")
    args = parser.parse_args()
    iterations, batch = (2, 8000) if args.quick else (4, 12000)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        ours = throughput(None, iterations, batch)
        reference = throughput(ReferenceOvercookedEnv, iterations, batch)
    finally:
        ray.shutdown()
    print(f"PPO env steps/s on 2 cores, 2 runners x 8 envs: bnash {ours:,.0f}, reference {reference:,.0f}"
          f" (ratio {ours / reference:.1f}; target >= 4,000)")
    figures: dict[str, Any] = {"env_steps_per_s": round(ours, 1), "reference_env_steps_per_s": round(reference, 1)}
    if not args.quick:
        learning = learning_figures()
        for key, value in learning.items():
            print(f"{key}: {value}")
        figures["learning"] = learning
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
