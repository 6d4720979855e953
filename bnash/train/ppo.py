"""Multi-agent PPO with RLlib (new API stack): self-play and training with a frozen partner.

Reading order: the settings (``bnash.config.PPOTrainConfig``), the RLlib config builder, the
metrics callback, then the loop in :func:`train_ppo`, which anneals the shaping factor, logs every
iteration to MLflow, checkpoints, and exports the trained network as a Ray-free policy file.

Self-play maps both agents to one shared module. With a partner, ``agent_0`` is the learner and
``agent_1`` the frozen partner (an inference-only module, not in ``policies_to_train``); seats are
shuffled per episode, so the learner plays both start positions.

Checkpoints and resume. Restoring an RLlib checkpoint unpickles its files, and a pickle can run any
code, so every checkpoint's files are hashed when it is written: the hashes go into
``progress.json`` and their digest into the MLflow run (tag ``bnash.checkpoint_sha256``), and
``resume=true`` restores only a checkpoint whose files match both. The per-iteration metrics reach
MLflow with each checkpoint, from the history that checkpoint holds, so a resumed run logs every
step exactly once. Nothing is overwritten without ``overwrite=true``: neither a checkpoint in
``run_dir`` nor an existing ``export_path``.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
import shutil
import time
from collections.abc import Collection
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec

from bnash import plots, tracking
from bnash.config import PPOTrainConfig
from bnash.env.layouts import load_layout
from bnash.env.observations import OBSERVATION_KINDS, check_observation, observation_shape
from bnash.evaluate.rollout import mean_and_stderr, play_episodes
from bnash.policies.artifact import EncodingSpec, PolicyArtifactError, TorchPolicy, load_policy, save_policy
from bnash.policies.base import NoopPartner, Policy, StayPolicy
from bnash.policies.nets import NetSpec, PolicyNet
from bnash.train.batched_runner import BATCHED_ENV, BatchedGamesRunner
from bnash.train.module import BnashPPOModule, FrozenPartnerModule
from bnash.train.multiagent_env import (
    OvercookedMultiAgentEnv,
    set_partner_share_on_runner,
    set_shaping_factor_on_runner,
)
from bnash.train.ray_session import check_ray_config

LEARNER, PARTNER, SHARED = "learner", "partner", "shared"
PROGRESS_FILE = "progress.json"
CHECKPOINT_DIR = "checkpoint"  # the last committed checkpoint ...
_CHECKPOINT_NEW, _CHECKPOINT_OLD = "checkpoint.tmp", "checkpoint.old"  # ... and the two sides of a swap
CHECKPOINT_TAG = "bnash.checkpoint_sha256"  # MLflow tag: the digests of the newest two checkpoints


class TrainingError(RuntimeError):
    """A training run cannot start or resume."""


# --- config -> RLlib ---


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


RUNNERS = ("batched", "rllib")  # train.runner: bnash's BatchedGamesRunner, or RLlib's stock multi-agent runner


def learner_module_id(cfg: PPOTrainConfig) -> str:
    """The RLModule that learns: RLlib's default module with the batched runner (single-agent),
    else the shared (self-play) or learner module of the multi-agent setup."""
    if cfg.train.runner == "batched":
        return DEFAULT_MODULE_ID
    return SHARED if cfg.partner.kind == "self_play" else LEARNER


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
    if p.runner == "batched":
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
    if cfg.partner.kind != "self_play":
        env_config |= {"partner_policy": partner_path, "partner_noop_prob": cfg.partner.noop_prob}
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


# --- partner and export ---


def partner_policy(cfg: PPOTrainConfig) -> Policy | None:
    """The training partner as a bnash policy (for evaluation), or None for self-play."""
    if cfg.partner.kind == "self_play":
        return None
    if not 0.0 <= cfg.partner.noop_prob <= 1.0:
        raise TrainingError(f"partner.noop_prob must be in [0, 1], got {cfg.partner.noop_prob}")
    if cfg.partner.policy is None:
        if cfg.partner.noop_prob < 1.0:
            raise TrainingError("partner.policy is required unless partner.noop_prob is 1")
        return StayPolicy()
    base = load_policy(cfg.partner.policy)
    base.check_layout(load_layout(cfg.env.layout).name)
    return NoopPartner(base, cfg.partner.noop_prob) if cfg.partner.noop_prob > 0 else base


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


def _check_share_schedule(cfg: PPOTrainConfig) -> None:
    points = cfg.partner.share_schedule
    if points and cfg.partner.kind == "self_play":
        raise TrainingError("partner.share_schedule needs partner.kind=fixed: self-play has no partner to share with")
    for point in points:
        numbers = isinstance(point, list | tuple) and all(isinstance(v, int | float) for v in point)
        if not numbers or len(point) != 2 or point[0] < 0 or not 0.0 <= point[1] <= 1.0:
            raise TrainingError(
                f"partner.share_schedule must list [env_steps >= 0, share in [0, 1]] points, got {list(point)}"
            )


def _learner_module(algo: Any, cfg: PPOTrainConfig) -> BnashPPOModule:
    module = algo.get_module(learner_module_id(cfg))
    assert isinstance(module, BnashPPOModule)
    return module


def export_policy(algo: Any, cfg: PPOTrainConfig, path: Path, env_steps: int, name: str) -> TorchPolicy:
    """Write the learner's network as a Ray-free policy file and return it loaded back."""
    module = _learner_module(algo, cfg)
    net = PolicyNet(module.net.spec)
    net.load_state_dict({k: v.detach().cpu() for k, v in module.net.state_dict().items()})
    encoding = EncodingSpec(cfg.env.observation, load_layout(cfg.env.layout).name, cfg.env.horizon_steps)
    metadata = {
        "layout": encoding.layout,
        "seed": cfg.seed,
        "stage": cfg.kind,
        "env_steps": int(env_steps),
        "git_commit": tracking.git_commit(),
        "runner": cfg.train.runner,
        "partner": cfg.partner.kind,
        "noop_prob": cfg.partner.noop_prob,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    save_policy(path, net, encoding, name=name, kind=cfg.kind, metadata=metadata)
    return load_policy(path)


def _init_learner_from(algo: Any, cfg: PPOTrainConfig, path: str) -> None:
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


# --- the loop ---


def _metric(result: dict[str, Any], *path: str) -> float:
    node: Any = result
    for key in path:
        if not isinstance(node, dict) or key not in node:
            return float("nan")
        node = node[key]
    try:
        return float(node)
    except (TypeError, ValueError):
        return float("nan")


def iteration_metrics(result: dict[str, Any], module_id: str) -> dict[str, float]:
    """The per-iteration numbers bnash logs, as ``train/...`` names."""
    learner = result.get("learners", {}).get(module_id, {})
    return {
        "train/sparse_return": _metric(result, "env_runners", "sparse_return"),
        "train/shaped_return": _metric(result, "env_runners", "shaped_return"),
        "train/episode_return": _metric(result, "env_runners", "episode_return_mean"),
        "train/policy_loss": float(learner.get("policy_loss", float("nan"))),
        "train/vf_loss": float(learner.get("vf_loss", float("nan"))),
        "train/total_loss": float(learner.get("total_loss", float("nan"))),
        "train/entropy": float(learner.get("entropy", float("nan"))),
        "train/kl": float(learner.get("mean_kl_loss", float("nan"))),
        "train/entropy_coeff": float(learner.get("curr_entropy_coeff", float("nan"))),
    }


def shaping_factor(cfg: PPOTrainConfig, env_steps: int) -> float:
    """Linear anneal of the shaped-reward factor from 1 to 0 over ``shaping_anneal_env_steps``."""
    horizon = cfg.train.shaping_anneal_env_steps
    return 0.0 if horizon <= 0 else max(0.0, 1.0 - env_steps / horizon)


def _format_eta(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m" if hours else f"{minutes}m{secs:02d}s"


def _without_pending(cfg: PPOTrainConfig, pending: Collection[str]) -> PPOTrainConfig:
    """``cfg`` less its references to policy files that an earlier stage has yet to write."""
    later = {os.path.abspath(p) for p in pending}
    partner, init_from = cfg.partner, cfg.init_from
    if partner.policy is not None and os.path.abspath(partner.policy) in later:
        if not 0.0 <= partner.noop_prob <= 1.0:
            raise TrainingError(f"partner.noop_prob must be in [0, 1], got {partner.noop_prob}")
        partner = dataclasses.replace(partner, policy=None, noop_prob=1.0)
    if init_from is not None and os.path.abspath(init_from) in later:
        init_from = None
    return dataclasses.replace(cfg, partner=partner, init_from=init_from)


def _check_numbers(cfg: PPOTrainConfig) -> None:
    """The PPO settings RLlib would otherwise take (a negative lr trains) or reject from deep inside."""
    p = cfg.train
    ranges = [
        ("lr", p.lr, p.lr > 0, "a positive number"),
        ("gamma", p.gamma, 0 < p.gamma <= 1, "in (0, 1]"),
        ("gae_lambda", p.gae_lambda, 0 <= p.gae_lambda <= 1, "in [0, 1]"),
        ("clip_param", p.clip_param, p.clip_param > 0, "a positive number"),
        ("grad_clip", p.grad_clip, p.grad_clip > 0, "a positive number"),
        ("vf_loss_coeff", p.vf_loss_coeff, p.vf_loss_coeff >= 0, "a number >= 0"),
        ("vf_clip_param", p.vf_clip_param, p.vf_clip_param > 0, "a positive number"),
        ("kl_coeff", p.kl_coeff, p.kl_coeff >= 0, "a number >= 0"),
        ("entropy_coeff_start", p.entropy_coeff_start, p.entropy_coeff_start >= 0, "a number >= 0"),
        ("entropy_coeff_end", p.entropy_coeff_end, p.entropy_coeff_end >= 0, "a number >= 0"),
        ("entropy_anneal_env_steps", p.entropy_anneal_env_steps, p.entropy_anneal_env_steps >= 0, "a number >= 0"),
        ("shaping_anneal_env_steps", p.shaping_anneal_env_steps, p.shaping_anneal_env_steps >= 0, "a number >= 0"),
        ("num_cpus_per_env_runner", p.num_cpus_per_env_runner, p.num_cpus_per_env_runner > 0, "a positive number"),
    ]
    for name, value, ok, allowed in ranges:
        if not ok or not math.isfinite(value):
            raise TrainingError(f"train.{name} must be {allowed}, got {value}")
    if not cfg.model.hidden or min(cfg.model.hidden) < 1:
        raise TrainingError(f"model.hidden must list positive layer widths, got {list(cfg.model.hidden)}")
    if cfg.env.observation == "grid" and (not cfg.model.conv_filters or min(cfg.model.conv_filters) < 1):
        raise TrainingError(f"model.conv_filters must list positive filter counts, got {list(cfg.model.conv_filters)}")
    if cfg.torch_threads < 1:
        raise TrainingError(f"torch_threads must be at least 1, got {cfg.torch_threads}")


def check_config(cfg: PPOTrainConfig, pending: Collection[str] = ()) -> None:
    """Fail fast, before Ray starts, on a bad value; the message names it and what is allowed.

    ``pending``: policy files that an earlier stage of the same command writes; a partner or a
    starting point among them is checked when that stage has run.
    """
    if pending:
        cfg = _without_pending(cfg, pending)
    load_layout(cfg.env.layout)  # raises LayoutError listing the known layouts
    try:
        cfg.env.check()
        check_ray_config(cfg.ray)
        tracking.check_root(cfg.tracking.root)
    except ValueError as err:
        raise TrainingError(str(err)) from err
    _check_numbers(cfg)
    if cfg.checkpoint_every_iterations < 1:
        raise TrainingError(f"checkpoint_every_iterations must be at least 1, got {cfg.checkpoint_every_iterations}")
    if cfg.eval_episodes < 1:
        raise TrainingError(f"eval_episodes must be at least 1, got {cfg.eval_episodes}")
    for name in ("total_env_steps", "train_batch_size", "minibatch_size", "num_epochs", "num_envs_per_env_runner"):
        value = getattr(cfg.train, name)
        if value <= 0:
            raise TrainingError(f"train.{name} must be positive, got {value}")
    if cfg.train.num_env_runners < 0:
        raise TrainingError(f"train.num_env_runners must be >= 0, got {cfg.train.num_env_runners}")
    if cfg.train.minibatch_size > cfg.train.train_batch_size:
        raise TrainingError(
            f"train.minibatch_size ({cfg.train.minibatch_size}) must not exceed"
            f" train.train_batch_size ({cfg.train.train_batch_size})"
        )
    if cfg.env.observation not in OBSERVATION_KINDS:
        raise TrainingError(f"env.observation must be one of {list(OBSERVATION_KINDS)}, got {cfg.env.observation!r}")
    if cfg.train.runner not in RUNNERS:
        raise TrainingError(f"train.runner must be one of {list(RUNNERS)}, got {cfg.train.runner!r}")
    if cfg.partner.kind not in ("self_play", "fixed"):
        raise TrainingError(f"partner.kind must be 'self_play' or 'fixed', got {cfg.partner.kind!r}")
    _check_share_schedule(cfg)
    try:
        partner = partner_policy(cfg)
        if partner is not None and not partner.history_free:
            raise TrainingError(f"partner.policy {cfg.partner.policy!r} depends on its own past actions"
                                " (history=prev_action); a frozen RLlib partner must be history-free")
        if cfg.init_from:
            check_observation(cfg.env.observation, load_policy(cfg.init_from).encoding.observation,
                              f"init_from {cfg.init_from!r}")
    except (PolicyArtifactError, ValueError) as err:
        raise TrainingError(str(err)) from err
    if cfg.resume:
        progress = Path(cfg.run_dir) / PROGRESS_FILE
        if not progress.is_file():
            raise TrainingError(f"resume=true but {progress} does not exist: nothing to resume from")
        try:
            saved = json.loads(progress.read_text())
        except json.JSONDecodeError as err:
            raise TrainingError(f"checkpoint progress file {progress} is corrupt: {err}") from err
        # Progress files written before train.runner existed came from RLlib's stock runner.
        if saved.get("runner", "rllib") != cfg.train.runner:
            raise TrainingError(
                f"checkpoint in {cfg.run_dir} was trained with train.runner={saved.get('runner', 'rllib')!r}, whose"
                f" modules differ from train.runner={cfg.train.runner!r}: resume with train.runner="
                f"{saved.get('runner', 'rllib')}, or overwrite=true to start over"
            )
        if saved.get("net_spec") != net_spec(cfg).to_dict() or saved.get("layout") != load_layout(cfg.env.layout).name:
            raise TrainingError(
                f"checkpoint in {cfg.run_dir} is incompatible: it was trained for layout {saved.get('layout')!r} with"
                f" network {saved.get('net_spec')}, this run asks for {load_layout(cfg.env.layout).name!r}"
                f" with {net_spec(cfg).to_dict()}"
            )
        verified_checkpoint(cfg)
    else:
        _check_fresh_start(cfg)
    if cfg.export_path and Path(cfg.export_path).exists() and not cfg.overwrite:
        raise TrainingError(f"export_path {cfg.export_path} exists: overwrite=true replaces it, or give another export_path")


def _check_fresh_start(cfg: PPOTrainConfig) -> None:
    run_dir = Path(cfg.run_dir)
    found = [run_dir / n for n in (CHECKPOINT_DIR, _CHECKPOINT_OLD, PROGRESS_FILE) if (run_dir / n).exists()]
    if found and not cfg.overwrite:
        raise TrainingError(
            f"run_dir {run_dir} already holds a training run ({found[0]}): resume=true continues it,"
            " overwrite=true deletes it and starts over, or give another run_dir"
        )


# --- checkpoint hashes ---


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def checkpoint_hashes(folder: Path) -> dict[str, str]:
    """``{relative path: sha256}`` of every file in a checkpoint folder."""
    return {str(p.relative_to(folder)): _sha256(p) for p in sorted(folder.rglob("*")) if p.is_file() or p.is_symlink()}


def checkpoint_digest(hashes: dict[str, str]) -> str:
    """One sha256 over a checkpoint's file hashes (what the MLflow run records)."""
    return hashlib.sha256(json.dumps(sorted(hashes.items())).encode()).hexdigest()


def _first_difference(expected: dict[str, str], actual: dict[str, str]) -> str:
    for name in sorted(set(expected) | set(actual)):
        if name not in actual:
            return f"{name} is missing"
        if name not in expected:
            return f"{name} was not part of it"
        if expected[name] != actual[name]:
            return f"{name} has sha256 {actual[name][:16]}..., not the {expected[name][:16]}... recorded"
    return "it differs"


def verified_checkpoint(cfg: PPOTrainConfig) -> Path:
    """The checkpoint folder of ``run_dir`` whose files match the hashes recorded when it was written.

    The hashes are in ``progress.json``; their digest must also be one the run's MLflow record
    vouches for, so a checkpoint and a progress file swapped in together are refused too.

    Raises:
        TrainingError: naming the file that differs, or what is missing, and why bnash refuses.
    """
    run_dir = Path(cfg.run_dir)
    progress = run_dir / PROGRESS_FILE
    saved = json.loads(progress.read_text())
    record = saved.get("checkpoint")
    why = "restoring a checkpoint unpickles its files, and a pickle can run any code"
    if not isinstance(record, dict) or not isinstance(record.get("files"), dict):
        raise TrainingError(f"{progress} records no hashes of its checkpoint (an older bnash wrote it): {why}, so"
                            " bnash restores only checkpoints it hashed; overwrite=true starts over")
    hashes: dict[str, str] = record["files"]
    digest = checkpoint_digest(hashes)
    run_id = saved.get("mlflow_run_id")
    try:
        tracking.configure(cfg.tracking.root)
        vouched = tracking.get_run(run_id).data.tags.get(CHECKPOINT_TAG, "").split()
    except Exception as err:  # MLflow raises its own types for an unknown run
        raise TrainingError(f"the MLflow run {run_id} of {progress} is not in the tracking store {cfg.tracking.root}"
                            f" ({type(err).__name__}), which holds the checkpoint's hash: {why}, so bnash refuses to"
                            " restore it; resume with the tracking.root the run used") from err
    if digest != record.get("sha256") or digest not in vouched:
        raise TrainingError(f"the checkpoint hashes in {progress} are not the ones MLflow run {run_id} recorded when"
                            f" the checkpoint was written: {why}, so bnash refuses to restore it")
    for folder in (run_dir / CHECKPOINT_DIR, run_dir / _CHECKPOINT_OLD):  # the old one if a swap was cut short
        if folder.is_dir() and checkpoint_hashes(folder) == hashes:
            return folder
    live = run_dir / CHECKPOINT_DIR
    if not live.is_dir():
        raise TrainingError(f"resume=true but the checkpoint folder {live} is missing")
    raise TrainingError(f"checkpoint {live} is not the one bnash wrote: {_first_difference(hashes, checkpoint_hashes(live))}."
                        f" It was changed or damaged after it was written; {why}, so bnash refuses to restore it."
                        " overwrite=true starts over")


def train_ppo(cfg: PPOTrainConfig, parent_run_id: str | None = None, log: Any = print) -> dict[str, Any]:
    """Train one PPO learner as ``cfg`` says; returns a summary dict. Ray must be initialised."""
    check_config(cfg)
    torch.set_num_threads(cfg.torch_threads)
    os.environ.setdefault("OMP_NUM_THREADS", str(cfg.torch_threads))
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    run_dir = Path(cfg.run_dir)
    progress_path = run_dir / PROGRESS_FILE
    restore_from = verified_checkpoint(cfg) if cfg.resume else None
    saved: dict[str, Any] = json.loads(progress_path.read_text()) if cfg.resume else {}
    if not cfg.resume:  # what is left of an earlier run; check_config refused this without overwrite=true
        for name in (CHECKPOINT_DIR, _CHECKPOINT_OLD, _CHECKPOINT_NEW):
            shutil.rmtree(run_dir / name, ignore_errors=True)
        progress_path.unlink(missing_ok=True)
    run_dir.mkdir(parents=True, exist_ok=True)
    module_id = learner_module_id(cfg)
    algo = build_rllib_config(cfg, cfg.partner.policy).build_algo()
    history: list[dict[str, float]] = saved.get("history", [])
    env_steps = int(saved.get("env_steps", 0))
    iteration = int(saved.get("iteration", 0))
    committed = str(saved.get("checkpoint", {}).get("sha256", ""))
    if restore_from is not None:
        try:
            algo.restore_from_path(str(restore_from.resolve()))
        except Exception as err:  # RLlib raises many types on a checkpoint it cannot read
            algo.stop()
            raise TrainingError(f"cannot restore the checkpoint {restore_from}: {type(err).__name__}: {err}") from err
        log(f"[{cfg.name}] resumed from {restore_from} at iteration {iteration}, {env_steps:,} env steps")
    elif cfg.init_from:
        _init_learner_from(algo, cfg, cfg.init_from)
    params = {"config": asdict(cfg), "git_commit": tracking.git_commit()}
    try:
        with tracking.run(
            cfg.tracking.experiment,
            cfg.name,
            params=params,
            tags={"kind": cfg.kind, "layout": load_layout(cfg.env.layout).name, "seed": str(cfg.seed)},
            root=cfg.tracking.root,
            parent_run_id=parent_run_id,
            resume_run_id=saved.get("mlflow_run_id"),
        ) as run_id:
            # Steps the checkpoint holds but MLflow lacks (the run was killed just after a checkpoint).
            logged = _log_history(run_id, history, tracking.last_step(run_id, "train/env_steps"))
            start, start_steps = time.time(), env_steps
            while env_steps < cfg.train.total_env_steps:
                factor = shaping_factor(cfg, env_steps)
                assert algo.env_runner_group is not None
                algo.env_runner_group.foreach_env_runner(functools.partial(set_shaping_factor_on_runner, value=factor))
                share = partner_share(cfg, env_steps) if cfg.partner.kind != "self_play" else float("nan")
                if cfg.partner.share_schedule:
                    algo.env_runner_group.foreach_env_runner(functools.partial(set_partner_share_on_runner, value=share))
                t0 = time.time()
                result = algo.train()
                iteration += 1
                new_steps = int(_metric(result, "env_runners", "num_env_steps_sampled_lifetime"))
                dt = time.time() - t0
                steps_this_iter = max(0, new_steps - env_steps) if new_steps == new_steps else 0
                env_steps = new_steps
                metrics = iteration_metrics(result, module_id)
                metrics["train/shaping_factor"] = factor
                if cfg.partner.kind != "self_play":
                    metrics["train/partner_share"] = share
                metrics["train/env_steps_per_s"] = steps_this_iter / max(dt, 1e-9)
                metrics["train/env_steps"] = float(env_steps)
                elapsed = float(saved.get("elapsed_s", 0.0)) + time.time() - start
                history.append({"env_steps": float(env_steps), "elapsed_s": elapsed, **metrics})
                rate = (env_steps - start_steps) / max(time.time() - start, 1e-9)
                eta = (cfg.train.total_env_steps - env_steps) / rate if rate > 0 else float("inf")
                log(
                    f"[{cfg.name}] it {iteration:4d} | {env_steps / 1e6:6.2f}M/{cfg.train.total_env_steps / 1e6:.2f}M steps"
                    f" | sparse {metrics['train/sparse_return']:6.1f} | shaped {metrics['train/shaped_return']:6.1f}"
                    f" | shaping {factor:.2f} | {metrics['train/env_steps_per_s']:5.0f} steps/s | ETA {_format_eta(eta)}"
                )
                if iteration % cfg.checkpoint_every_iterations == 0 or env_steps >= cfg.train.total_env_steps:
                    committed = _checkpoint(algo, cfg, run_dir, iteration, env_steps, history, run_id, elapsed, committed)
                    logged = _log_history(run_id, history, logged)
            policy = export_policy(algo, cfg, run_dir / "policy.pt", env_steps, cfg.name)
            partner = partner_policy(cfg) or policy
            episodes = play_episodes(
                load_layout(cfg.env.layout), policy, partner, cfg.eval_episodes, np.random.default_rng(cfg.seed)
            )
            mean, stderr = mean_and_stderr(episodes.sparse_return)
            tracking.log_metrics(run_id, {"eval/sparse_return": mean, "eval/sparse_return_stderr": stderr}, step=env_steps)
            log(f"[{cfg.name}] eval with its training partner: sparse return {mean:.1f} ± {stderr:.1f}"
                f" ({cfg.eval_episodes} episodes)")
            tracking.log_artifact(run_id, run_dir / "policy.pt", "policy")
            curve = plots.ppo_learning_curve_png(history, run_dir / "learning_curve.png", f"{cfg.name} on {cfg.env.layout}")
            tracking.log_artifact(run_id, curve, "plots")
            (run_dir / "history.json").write_text(json.dumps(history))
            if cfg.export_path:
                Path(cfg.export_path).parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(run_dir / "policy.pt", cfg.export_path)
                log(f"[{cfg.name}] exported {cfg.export_path}")
            return {
                "name": cfg.name,
                "run_id": run_id,
                "policy_path": str(cfg.export_path or run_dir / "policy.pt"),
                "env_steps": env_steps,
                "eval_sparse_return": mean,
                "eval_sparse_return_stderr": stderr,
                "wall_clock_s": time.time() - start,
            }
    finally:
        algo.stop()


def _log_history(run_id: str, history: list[dict[str, float]], after_step: int) -> int:
    """Log the iterations of ``history`` past ``after_step`` to MLflow; returns the last step logged."""
    for entry in history:
        step = int(entry["env_steps"])
        if step > after_step:
            tracking.log_metrics(run_id, {k: v for k, v in entry.items() if "/" in k}, step=step)
            after_step = step
    return after_step


def _checkpoint(algo: Any, cfg: PPOTrainConfig, run_dir: Path, iteration: int, env_steps: int,
                history: list[dict[str, float]], run_id: str, elapsed_s: float, committed: str) -> str:
    """Write a checkpoint, hash it, and make it the committed one; returns its digest.

    ``committed`` is the digest of the checkpoint it replaces. At every point a SIGKILL may strike,
    ``progress.json`` names a whole checkpoint, ``checkpoint/`` or ``checkpoint.old/``, whose digest
    the MLflow run vouches for.
    """
    new, live, old = run_dir / _CHECKPOINT_NEW, run_dir / CHECKPOINT_DIR, run_dir / _CHECKPOINT_OLD
    shutil.rmtree(new, ignore_errors=True)
    algo.save_to_path(str(new.resolve()))
    hashes = checkpoint_hashes(new)
    digest = checkpoint_digest(hashes)
    tracking.set_tag(run_id, CHECKPOINT_TAG, f"{digest} {committed}".strip())  # before progress.json names it
    shutil.rmtree(old, ignore_errors=True)
    if live.exists():
        live.rename(old)
    new.rename(live)
    progress = {
        "iteration": iteration,
        "env_steps": env_steps,
        "mlflow_run_id": run_id,
        "elapsed_s": elapsed_s,
        "history": history,
        "net_spec": net_spec(cfg).to_dict(),
        "layout": load_layout(cfg.env.layout).name,
        "runner": cfg.train.runner,
        "checkpoint": {"sha256": digest, "files": hashes},
    }
    tmp = run_dir / f"{PROGRESS_FILE}.tmp"
    tmp.write_text(json.dumps(progress))
    os.replace(tmp, run_dir / PROGRESS_FILE)
    shutil.rmtree(old, ignore_errors=True)
    return digest

