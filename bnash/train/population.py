"""The partner population PPO_noop^p: one learner per noop rate p, trained in parallel on Ray.

Each member is a Ray task that runs :func:`bnash.train.ppo.train_ppo` with a frozen partner that
plays PPO_SP with probability 1 - p and STAY otherwise. On a 2-core machine the tasks share the
cores (``cpus_per_member`` 0.4); on a cluster, give each member 1 CPU or more and
``ray.address`` spreads them with no code change. The population is one MLflow parent run with a
child run per member.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection
from pathlib import Path
from typing import Any

import ray

from bnash import tracking
from bnash.config import PartnerConfig, PartnerKind, PopulationConfig, PPOTrainConfig
from bnash.runtime import provenance
from bnash.train.ppo import TrainingError, check_config, train_ppo


def member_name(noop_prob: float) -> str:
    return f"ppo_noop{noop_prob:g}"


def member_config(cfg: PopulationConfig, noop_prob: float) -> PPOTrainConfig:
    """The full training config of member p."""
    shared = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(PPOTrainConfig)}
    name = member_name(noop_prob)
    shared.update(
        name=name,
        kind="ppo_noop",
        partner=PartnerConfig(kind=PartnerKind.fixed, policy=cfg.partner_policy, noop_prob=noop_prob),
        run_dir=str(Path(cfg.run_dir) / f"p{noop_prob:g}"),
        export_path=str(Path(cfg.export_dir) / f"{name}_s{cfg.seed}.pt") if cfg.export_dir else None,
        init_from=cfg.partner_policy if cfg.init_from_partner else None,
    )
    return PPOTrainConfig(**shared)


def check_population(cfg: PopulationConfig, pending: Collection[str] = ()) -> list[PPOTrainConfig]:
    """Every member's config, checked before Ray starts. ``pending``: policy files an earlier stage
    writes (PPO_SP in ``bnash train partners``), checked once they exist."""
    if not cfg.noop_probs:
        raise TrainingError("noop_probs is empty: give at least one noop rate in [0, 1]")
    for p in cfg.noop_probs:
        if not 0.0 <= p <= 1.0:
            raise TrainingError(f"noop rate {p} in noop_probs is outside [0, 1]")
    if len(set(cfg.noop_probs)) != len(cfg.noop_probs):
        raise TrainingError(f"noop_probs repeats a rate: {cfg.noop_probs}")
    if cfg.cpus_per_member <= 0:
        raise TrainingError(f"cpus_per_member must be positive, got {cfg.cpus_per_member}")
    members = [member_config(cfg, p) for p in cfg.noop_probs]
    for member in members:
        check_config(member, pending)
    return members


def _train_member(cfg: PPOTrainConfig, parent_run_id: str) -> dict[str, Any]:
    tracking.configure(cfg.tracking.root)
    return train_ppo(cfg, parent_run_id=parent_run_id, log=lambda line: print(line, flush=True))


def train_population(cfg: PopulationConfig, log: Any = print) -> list[dict[str, Any]]:
    """Train every member in parallel as Ray tasks; Ray must be initialised."""
    members = check_population(cfg)
    params = {"config": dataclasses.asdict(cfg), "git_commit": provenance.git_commit()}
    return train_in_parallel(members, cfg.cpus_per_member, f"ppo_noop_population_s{cfg.seed}", "ppo_noop_population",
                             params, log)


def train_in_parallel(members: list[PPOTrainConfig], cpus_per_member: float, run_name: str, kind: str,
                      params: dict[str, Any], log: Any = print) -> list[dict[str, Any]]:
    """Train ``members`` (checked) in parallel as Ray tasks under one MLflow parent run named
    ``run_name``; Ray must be initialised. Returns each member's :func:`train_ppo` summary."""
    first = members[0]
    tags = {"kind": kind, "seed": str(first.seed)}
    with tracking.run(first.tracking.experiment, run_name, params=params, tags=tags,
                      root=first.tracking.root) as parent_id:
        task = ray.remote(num_cpus=cpus_per_member, max_retries=0)(_train_member)
        log(f"training {len(members)} members in parallel on Ray: {[m.name for m in members]}")
        results = ray.get([task.remote(m, parent_id) for m in members])
        for r in results:
            log(f"{r['name']}: sparse return with its partner {r['eval_sparse_return']:.1f}"
                f" ± {r['eval_sparse_return_stderr']:.1f}, {r['env_steps']:,} env steps, {r['wall_clock_s'] / 60:.1f} min")
            tracking.log_metrics(parent_id, {f"eval/{r['name']}/sparse_return": r["eval_sparse_return"]}, step=0)
        return list(results)
