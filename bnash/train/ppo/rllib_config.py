"""Config -> RLlib: the chained PPO config, the modules of each seat, and the algorithm built from it.

Two ways to sample (``train.runner``):

- ``batched`` (the default): single-agent PPO on every learner seat. bnash's
  :class:`~bnash.train.batched_runner.BatchedGamesRunner` steps all of a runner's games in one call
  and plays the frozen partner inside its batch; the learner is RLlib's default module.
  A population partner and a bias reward exist on this path only.
- ``rllib``: RLlib's stock multi-agent runner, one env per game. Self-play maps both agents to one
  shared module. With a partner, ``agent_0`` is the learner and ``agent_1`` the frozen partner (an
  inference-only module, not in ``policies_to_train``).

Either way seats are shuffled per episode, so the learner plays both start positions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec

from bnash.config import PPOTrainConfig, Runner
from bnash.env.layouts import load_layout
from bnash.env.observations import check_observation, observation_shape
from bnash.policies.artifact import load_policy
from bnash.policies.nets import NetSpec
from bnash.train.batched_runner import BATCHED_ENV, BatchedGamesRunner
from bnash.train.module import BnashPPOModule, FrozenPartnerModule
from bnash.train.multiagent_env import OvercookedMultiAgentEnv
from bnash.train.ppo.errors import TrainingError

LEARNER, PARTNER, SHARED = "learner", "partner", "shared"


def net_spec(cfg: PPOTrainConfig) -> NetSpec:
    shape = observation_shape(load_layout(cfg.env.layout), cfg.env.observation)
    return NetSpec(cfg.env.observation, shape, hidden=tuple(cfg.model.hidden), conv_filters=tuple(cfg.model.conv_filters),
                   vf_share_layers=cfg.model.vf_share_layers)


def _self_play_mapping(agent_id: str, episode: Any, **kwargs: Any) -> str:
    return SHARED


def _partner_mapping(agent_id: str, episode: Any, **kwargs: Any) -> str:
    # agent_1 is the frozen partner; agent_0 and, in mixed-partner episodes, agent_2 are the learner.
    return PARTNER if agent_id == "agent_1" else LEARNER


class SparseReturnCallback(RLlibCallback):
    """Logs the team's sparse return and the shaped return of each episode, apart."""

    def on_episode_step(self, *, episode: Any, **kwargs: Any) -> None:
        infos = episode.get_infos(-1)
        data = episode.custom_data
        if "agent_0" in infos and "sparse_reward" in infos["agent_0"]:
            data["sparse"] = data.get("sparse", 0.0) + float(infos["agent_0"]["sparse_reward"])
            data["shaped"] = data.get("shaped", 0.0) + sum(float(i.get("shaped_reward", 0.0)) for i in infos.values())

    def on_episode_end(self, *, episode: Any, metrics_logger: Any = None, **kwargs: Any) -> None:
        if metrics_logger is not None:
            metrics_logger.log_value("sparse_return", episode.custom_data.get("sparse", 0.0), reduce="mean", window=100)
            metrics_logger.log_value("shaped_return", episode.custom_data.get("shaped", 0.0), reduce="mean", window=100)


def build_rllib_config(cfg: PPOTrainConfig, partner_path: str | None, init_from: str | None = None) -> PPOConfig:
    """The chained RLlib config for ``cfg``; ``partner_path`` None means self-play."""
    p = cfg.train
    entropy_schedule = [[0, p.entropy_coeff_start], [max(1, p.entropy_anneal_env_steps), p.entropy_coeff_end]]
    config = (
        PPOConfig()
        .training(
            lr=p.lr,
            gamma=p.gamma,
            lambda_=p.gae_lambda,
            clip_param=p.clip_param,
            grad_clip=p.grad_clip,
            vf_loss_coeff=p.vf_loss_coeff,
            vf_clip_param=p.vf_clip_param,
            entropy_coeff=entropy_schedule,  # type: ignore[arg-type]  # RLlib takes a piecewise schedule
            kl_coeff=p.kl_coeff,
            train_batch_size_per_learner=p.train_batch_size,
            minibatch_size=p.minibatch_size,
            num_epochs=p.num_epochs,
        )
        .learners(num_learners=0)
        .debugging(seed=cfg.seed)
    )
    if p.runner == Runner.batched:
        return _batched_sampling(config, cfg, partner_path)
    return _multi_agent_sampling(config, cfg, partner_path)


def _env_config(cfg: PPOTrainConfig) -> dict[str, Any]:
    env_config: dict[str, Any] = {
        "layout": cfg.env.layout,
        "horizon_steps": cfg.env.horizon_steps,
        "observation": cfg.env.observation,
        "shaping_factor": 1.0,
        "shuffle_positions": cfg.env.shuffle_positions,
        "seed": cfg.seed,
    }
    if cfg.partner.kind != "self_play":
        env_config["partner_observation"] = partner_observation(cfg)
        if cfg.partner.share_schedule:
            env_config["partner_share"] = partner_share(cfg, 0)
    return env_config


def _learner_spec(cfg: PPOTrainConfig) -> RLModuleSpec:
    return RLModuleSpec(module_class=BnashPPOModule, model_config={"net_spec": net_spec(cfg).to_dict()})


def _batched_sampling(config: PPOConfig, cfg: PPOTrainConfig, partner_path: str | None) -> PPOConfig:
    """Single-agent PPO on every learner seat; the partner plays inside the runner's :class:`GameBatch`."""
    p = cfg.train
    env_config = _env_config(cfg)
    if cfg.partner.kind == "population":
        env_config |= {"partner_population": list(cfg.partner.population), "partner_weights": list(cfg.partner.weights),
                       "partner_noop_prob": cfg.partner.noop_prob}
    elif cfg.partner.kind != "self_play":
        env_config |= {"partner_policy": partner_path, "partner_noop_prob": cfg.partner.noop_prob}
    if cfg.bias.active:
        env_config |= {"bias": dict(cfg.bias.reward), "bias_pot": cfg.bias.pot}
    return (
        config.environment(env=BATCHED_ENV, env_config=env_config)
        .env_runners(
            env_runner_cls=BatchedGamesRunner,
            num_env_runners=p.num_env_runners,
            num_envs_per_env_runner=p.num_envs_per_env_runner,
            num_cpus_per_env_runner=p.num_cpus_per_env_runner,  # type: ignore[arg-type]  # Ray takes fractions
            rollout_fragment_length="auto",
        )
        .rl_module(rl_module_spec=_learner_spec(cfg))
    )


def _multi_agent_sampling(config: PPOConfig, cfg: PPOTrainConfig, partner_path: str | None) -> PPOConfig:
    """RLlib's stock multi-agent runner on one :class:`OvercookedMultiAgentEnv` per game."""
    p = cfg.train
    learner_spec = _learner_spec(cfg)
    if cfg.partner.kind == "self_play":
        modules = {SHARED: learner_spec}
        mapping, to_train = _self_play_mapping, [SHARED]
    else:
        partner_spec = RLModuleSpec(
            module_class=FrozenPartnerModule,
            model_config={"policy_path": partner_path, "noop_prob": cfg.partner.noop_prob},
        )
        modules = {LEARNER: learner_spec, PARTNER: partner_spec}
        mapping, to_train = _partner_mapping, [LEARNER]
    return (
        config.environment(OvercookedMultiAgentEnv, env_config=_env_config(cfg))
        .env_runners(
            num_env_runners=p.num_env_runners,
            num_envs_per_env_runner=p.num_envs_per_env_runner,
            num_cpus_per_env_runner=p.num_cpus_per_env_runner,  # type: ignore[arg-type]  # Ray takes fractions
            rollout_fragment_length="auto",
        )
        .multi_agent(policies=set(modules), policy_mapping_fn=mapping, policies_to_train=to_train)  # type: ignore[arg-type]
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs=modules))
        .callbacks(SparseReturnCallback)
    )


def partner_observation(cfg: PPOTrainConfig) -> str:
    """The observation kind the frozen partner was trained on (the learner's when it always stays)."""
    return load_policy(cfg.partner.policy).encoding.observation if cfg.partner.policy else cfg.env.observation


def partner_share(cfg: PPOTrainConfig, env_steps: int) -> float:
    """Share of episodes with the partner at ``env_steps``: ``partner.share_schedule``, piecewise linear."""
    points = cfg.partner.share_schedule
    if not points:
        return 1.0
    steps, shares = zip(*sorted((float(p[0]), float(p[1])) for p in points), strict=True)
    return float(np.interp(env_steps, steps, shares))


def learner_module_id(cfg: PPOTrainConfig) -> str:
    """The RLModule that learns: RLlib's default module with the batched runner (single-agent),
    else the shared (self-play) or learner module of the multi-agent setup."""
    if cfg.train.runner == Runner.batched:
        return DEFAULT_MODULE_ID
    return SHARED if cfg.partner.kind == "self_play" else LEARNER


def learner_module(algo: Any, cfg: PPOTrainConfig) -> BnashPPOModule:
    module = algo.get_module(learner_module_id(cfg))
    assert isinstance(module, BnashPPOModule)
    return module


def init_learner_from(algo: Any, cfg: PPOTrainConfig, path: str) -> None:
    """Start the learner from an exported policy's weights (PPO_noop^p starts from PPO_SP)."""
    source = load_policy(path)
    check_observation(cfg.env.observation, source.encoding.observation, f"init_from {path!r}")
    if source.net.spec.to_dict() != net_spec(cfg).to_dict():
        raise TrainingError(f"init_from {path!r} has network {source.net.spec}, this run builds {net_spec(cfg)}")
    module_id = learner_module_id(cfg)
    weights = {k: v.clone() for k, v in source.net.state_dict().items()}

    def load(learner: Any) -> None:
        learner.module[module_id].net.load_state_dict(weights)

    algo.learner_group.foreach_learner(load)
    algo.env_runner_group.sync_weights(from_worker_or_learner_group=algo.learner_group)
