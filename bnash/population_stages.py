"""The pipeline's partner-population stages (issue 22): human-data-free partners and the robots
trained with them. ``bnash.pipeline`` runs them after PPO_BC when ``population.enabled``.

Per training seed s, into ``<models_root>/<layout>``:

1. ``snapshots``: PPO_SP re-run with seed s and PPO_SP's settings up to the last point of
   ``population.snapshot_at``, keeping the learner at each point -> ``ppo_sp_at<steps>_s<s>.pt``.
   These are the skill levels of Fictitious Co-Play (Strouse et al. 2021: the initial, a middle and
   the final checkpoint); the final level is ``ppo_sp_s<s>`` itself.
2. ``fcp``: PPO with the frozen population of every ``fcp_seeds`` PPO_SP at every level (and, with
   ``fcp_with_biased``, seed s's biased partners); each game draws one member per episode
   -> ``fcp_s<s>.pt``.
3. ``biased``: self-play from PPO_SP where each seat adds a bias reward on chosen events
   (hidden-utility self-play, Yu et al. 2023), one learner per name in ``population.biases``
   -> ``ppo_bias_<name>_s<s>.pt``.
4. ``br``: one best response per cluster of ``population.br_clusters`` (model names of seed s),
   trained with the cluster as a population -> ``br_<cluster>_s<s>.pt``. With its cluster as the
   human model, each is a type of the paper's form (robot best response, human model).

FCP of any seed plays with the snapshots of every ``fcp_seeds``, so the pipeline runs the
snapshots of every seed before the first FCP (:data:`PHASES`). Every exported model's metadata
names its partners (``partners``, ``partner_weights``, ``bias``, ``init_from``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from bnash.config import PartnerConfig, PartnerKind, PartnerPopulationConfig, PPOTrainConfig
from bnash.train.ppo import PROGRESS_FILE
from bnash.train.ppo.outputs import snapshot_name, snapshot_path

STAGES = ("snapshots", "fcp", "biased", "br")
MULTI_MEMBER = ("biased", "br")  # stages whose learners train in parallel, each with its own file
SP_NAME = "ppo_sp"


def bias_model(name: str) -> str:
    return f"ppo_bias_{name}"


def br_model(cluster: str) -> str:
    return f"br_{cluster}"


def level_names(pop: PartnerPopulationConfig) -> list[str]:
    """The skill levels of PPO_SP by model name: the snapshots, then the final policy."""
    return [snapshot_name(SP_NAME, p) for p in sorted(pop.snapshot_at)] + [SP_NAME]


def check_population_stages(pop: PartnerPopulationConfig) -> None:
    """The stages' own settings: bias names, clusters, seeds. One line naming what is wrong.

    Raises:
        ValueError: an undefined bias (listing those defined), an empty or unnamed cluster, no FCP
            seed (``snapshot_at`` is checked by its schema).
    """
    unknown = [b for b in pop.biases if b not in pop.bias_defs]
    if unknown:
        raise ValueError(f"population.biases names undefined bias(es) {unknown}; defined (conf/bias/):"
                         f" {', '.join(sorted(pop.bias_defs)) or 'none'}")
    if len(set(pop.biases)) != len(pop.biases):
        raise ValueError(f"population.biases repeats a bias: {pop.biases}")
    if not pop.fcp_seeds:
        raise ValueError("population.fcp_seeds is empty: give the seeds whose PPO_SP levels FCP plays with")
    names = [c.name for c in pop.br_clusters]
    if len(set(names)) != len(names) or not all(names):
        raise ValueError(f"population.br_clusters needs distinct, non-empty names, got {names}")
    for cluster in pop.br_clusters:
        if not cluster.members:
            raise ValueError(f"population.br_clusters {cluster.name!r} is empty: list the model names it holds")


def _resumable(cfg: PPOTrainConfig) -> bool:
    return (Path(cfg.run_dir) / PROGRESS_FILE).is_file()


def _learner(base: PPOTrainConfig, *, name: str, kind: str, seed: int, env: Any, run_dir: Path,
             export: Path | None, overwrite: bool, **changes: Any) -> PPOTrainConfig:
    cfg = dataclasses.replace(base, name=name, kind=kind, seed=seed, env=env, run_dir=str(run_dir),
                              export_path=None if export is None else str(export), overwrite=overwrite,
                              resume=False, **changes)
    if not overwrite:
        cfg.resume = _resumable(cfg)
    return cfg


def population_stage_configs(pop: PartnerPopulationConfig, seed: int, env: Any, models: Path, runs: Path,
                             overwrite: bool) -> dict[str, Any]:
    """The config of every population stage for ``seed`` (lists of configs for the multi-member
    stages, only the members still missing unless ``overwrite``) and each stage's output files."""
    env_of = {name: dataclasses.replace(getattr(pop, name).env, layout=env.layout, horizon_steps=env.horizon_steps)
              for name in ("snapshots", "fcp", "biased", "br")}
    sp_path = models / f"{SP_NAME}_s{seed}.pt"
    snapshots = _learner(
        pop.snapshots, name=SP_NAME, kind=SP_NAME, seed=seed, env=env_of["snapshots"], run_dir=runs / "ppo_sp_snapshots",
        export=None, overwrite=overwrite, partner=PartnerConfig(), snapshot_at=sorted(pop.snapshot_at),
        snapshot_dir=str(models), init_from=None,
        train=dataclasses.replace(pop.snapshots.train, total_env_steps=max(1, *pop.snapshot_at)),
    )
    if not overwrite and not snapshots.resume:
        # Snapshots written by a run killed before its first checkpoint: that run starts over.
        snapshots.overwrite = any(snapshot_path(snapshots, p).is_file() for p in snapshots.snapshot_at)
    biased = {b: _learner(pop.biased, name=bias_model(b), kind="ppo_bias", seed=seed, env=env_of["biased"],
                          run_dir=runs / bias_model(b), export=models / f"{bias_model(b)}_s{seed}.pt",
                          overwrite=overwrite, partner=PartnerConfig(), init_from=str(sp_path),
                          bias=dataclasses.replace(pop.bias_defs[b], name=b))
              for b in pop.biases if b in pop.bias_defs}
    members = [models / f"{level}_s{k}.pt" for k in pop.fcp_seeds for level in level_names(pop)]
    if pop.fcp_with_biased:
        members += [models / f"{bias_model(b)}_s{seed}.pt" for b in pop.biases]
    fcp = _learner(pop.fcp, name="fcp", kind="fcp", seed=seed, env=env_of["fcp"], run_dir=runs / "fcp",
                   export=models / f"fcp_s{seed}.pt", overwrite=overwrite, init_from=str(sp_path),
                   partner=PartnerConfig(kind=PartnerKind.population, population=[str(m) for m in members]))
    br = {c.name: _learner(pop.br, name=br_model(c.name), kind="br", seed=seed, env=env_of["br"],
                           run_dir=runs / br_model(c.name), export=models / f"{br_model(c.name)}_s{seed}.pt",
                           overwrite=overwrite, init_from=str(sp_path),
                           partner=PartnerConfig(kind=PartnerKind.population,
                                                 population=[str(models / f"{m}_s{seed}.pt") for m in c.members]))
          for c in pop.br_clusters}
    outputs = {
        "snapshots": [models / f"{snapshot_name(SP_NAME, p)}_s{seed}.pt" for p in sorted(pop.snapshot_at)],
        "fcp": [models / f"fcp_s{seed}.pt"],
        "biased": [Path(str(c.export_path)) for c in biased.values()],
        "br": [Path(str(c.export_path)) for c in br.values()],
    }

    def missing(c: PPOTrainConfig) -> bool:
        return overwrite or not Path(str(c.export_path)).is_file()

    return {"snapshots": snapshots, "fcp": fcp, "biased": [c for c in biased.values() if missing(c)],
            "br": [c for c in br.values() if missing(c)], "outputs": outputs}
