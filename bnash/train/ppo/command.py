"""``bnash train sp`` / ``ppo_bc`` and every PPO stage of the pipeline and the population: :func:`train_ppo`."""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bnash import tracking
from bnash.config import PPOTrainConfig
from bnash.env.layouts import load_layout
from bnash.runtime import provenance
from bnash.train.ppo.checkpoint import Progress, start_run_dir
from bnash.train.ppo.checks import check_config
from bnash.train.ppo.errors import TrainingError
from bnash.train.ppo.loop import Checkpoints, MlflowMetrics, Snapshots, ppo_iterations, progress_bar
from bnash.train.ppo.outputs import POLICY_FILE, copy_export, evaluate_with_partner, export_policy, write_run_files
from bnash.train.ppo.rllib_config import build_rllib_config, init_learner_from
from bnash.train.ppo.shared_checkpoint import SharedCheckpoints


def train_ppo(cfg: PPOTrainConfig, parent_run_id: str | None = None, log: Any = print,
              tags: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Train one PPO learner as ``cfg`` says; returns a summary dict. Ray must be initialised.

    Check the config, start (a cleared ``run_dir``, or the verified checkpoint with ``resume``), run
    the loop with its callbacks, then export the learner, evaluate it with its training partner and
    write the run's files. ``tags`` go on the MLflow run beside bnash's own (a sweep job's key).
    """
    check_config(cfg)
    seed_process(cfg)
    start, restore_from = start_run_dir(cfg)
    algo = start_algo(cfg, start, restore_from, log)
    params = {"config": asdict(cfg), "git_commit": provenance.git_commit()}
    run_tags = {"kind": cfg.kind, "layout": load_layout(cfg.env.layout).name, "seed": str(cfg.seed), **(tags or {})}
    try:
        with tracking.run(cfg.tracking.experiment, cfg.name, params=params, tags=run_tags, root=cfg.tracking.root,
                          parent_run_id=parent_run_id, resume_run_id=start.mlflow_run_id) as run_id:
            began = time.time()
            snapshots = Snapshots(algo, cfg, start, log)
            shared = SharedCheckpoints.for_run(cfg, run_id, resumed=start.iteration > 0)
            checkpoints = Checkpoints(algo, cfg, start, run_id, shared)
            metrics = MlflowMetrics(run_id, checkpoints)
            with progress_bar(cfg, start) as progress:
                for iteration in ppo_iterations(algo, cfg, start):
                    for callback in (snapshots, checkpoints, metrics, progress):
                        callback(iteration)
            env_steps = checkpoints.progress.env_steps
            policy = export_policy(algo, cfg, Path(cfg.run_dir) / POLICY_FILE, env_steps, cfg.name)
            mean, stderr, episodes = evaluate_with_partner(cfg, policy)
            tracking.log_metrics(run_id, {"eval/sparse_return": mean, "eval/sparse_return_stderr": stderr}, step=env_steps)
            log(f"[{cfg.name}] eval with its training partner: sparse return {mean:.1f} ± {stderr:.1f}"
                f" ({episodes} episodes)")
            write_run_files(cfg, run_id, checkpoints.history)
            return {"name": cfg.name, "run_id": run_id, "policy_path": copy_export(cfg, log), "env_steps": env_steps,
                    "eval_sparse_return": mean, "eval_sparse_return_stderr": stderr, "wall_clock_s": time.time() - began}
    finally:
        algo.stop()


def seed_process(cfg: PPOTrainConfig) -> None:
    """torch's threads and the seeds of numpy and torch in this process (RLlib seeds its own)."""
    torch.set_num_threads(cfg.torch_threads)
    os.environ.setdefault("OMP_NUM_THREADS", str(cfg.torch_threads))
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)


def start_algo(cfg: PPOTrainConfig, start: Progress, restore_from: Path | None, log: Any) -> Any:
    """The RLlib algorithm, restored from ``restore_from`` (a verified checkpoint), or with the learner
    started from ``init_from``'s weights, or fresh."""
    algo = build_rllib_config(cfg, cfg.partner.policy).build_algo()
    try:
        if restore_from is not None:
            try:
                algo.restore_from_path(str(restore_from.resolve()))
            except Exception as err:  # RLlib raises many types on a checkpoint it cannot read
                raise TrainingError(f"cannot restore the checkpoint {restore_from}: {type(err).__name__}: {err}") from err
            log(f"[{cfg.name}] resumed from {restore_from} at iteration {start.iteration}, {start.env_steps:,} env steps")
        elif cfg.init_from:
            init_learner_from(algo, cfg, cfg.init_from)
    except BaseException:
        algo.stop()
        raise
    return algo
