"""``bnash pipeline``: everything from the raw data to the paper's experiments, per training seed.

Stages, in order, for each seed s:

1. the human data (once): ``bnash data fetch`` unless the cache exists;
2. PPO_SP (self-play)                      -> ``ppo_sp_s<s>.pt``
3. the PPO_noop^p population with it       -> ``ppo_noop<p>_s<s>.pt``
4. BC and H_proxy                          -> ``bc_s<s>.pt``, ``h_proxy_s<s>.pt``
5. PPO_BC with that BC                     -> ``ppo_bc_s<s>.pt``

then both experiments over the same seeds, so that episode seed s plays the models of training
seed s. A stage whose files exist is skipped unless ``overwrite``. Ray must be initialised.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bnash.config import PartnerConfig, PipelineConfig
from bnash.data.fetch import fetch_human_data
from bnash.data.trials import cache_dir
from bnash.env.layouts import load_layout
from bnash.train.population import member_name, train_population
from bnash.train.ppo import check_config, train_ppo


def _on_layout(env: Any, layout: str) -> Any:
    return dataclasses.replace(env, layout=layout)


def stage_configs(cfg: PipelineConfig, seed: int) -> dict[str, Any]:
    """The config of every training stage for ``seed``, with paths chained stage to stage."""
    layout = load_layout(cfg.layout).name
    models = Path(cfg.models_root) / layout
    runs = Path(cfg.run_root) / layout / f"seed{seed}"
    sp_path = models / f"ppo_sp_s{seed}.pt"
    sp = dataclasses.replace(cfg.sp, seed=seed, env=_on_layout(cfg.sp.env, layout), run_dir=str(runs / "ppo_sp"),
                             export_path=str(sp_path), resume=False)
    noop = dataclasses.replace(cfg.noop, seed=seed, env=_on_layout(cfg.noop.env, layout), partner_policy=str(sp_path),
                               run_dir=str(runs / "ppo_noop"), export_dir=str(models), resume=False)
    bc = dataclasses.replace(cfg.bc, seed=seed, layout=layout, data_dir=cfg.data.data_dir, export_dir=str(models),
                             run_dir=str(runs / "bc"))
    ppo_bc = dataclasses.replace(
        cfg.ppo_bc, seed=seed, name="ppo_bc", kind="ppo_bc", env=_on_layout(cfg.ppo_bc.env, layout),
        partner=PartnerConfig(kind="fixed", policy=str(models / f"bc_s{seed}.pt"), noop_prob=0.0),
        init_from=str(sp_path), run_dir=str(runs / "ppo_bc"), export_path=str(models / f"ppo_bc_s{seed}.pt"),
        resume=False,
    )
    outputs = {
        "sp": [sp_path],
        "noop": [models / f"{member_name(p)}_s{seed}.pt" for p in noop.noop_probs],
        "bc": [models / f"{m}_s{seed}.pt" for m in bc.which],
        "ppo_bc": [models / f"ppo_bc_s{seed}.pt"],
    }
    return {"sp": sp, "noop": noop, "bc": bc, "ppo_bc": ppo_bc, "outputs": outputs}


def check_pipeline(cfg: PipelineConfig) -> None:
    """What can be checked before any work: the layout, the seeds, the first training stage."""
    load_layout(cfg.layout)
    if not cfg.seeds:
        raise ValueError("seeds is empty: give at least one training seed")
    if len(set(cfg.seeds)) != len(cfg.seeds):
        raise ValueError(f"seeds repeats a seed: {cfg.seeds}")
    for seed in cfg.seeds:
        check_config(stage_configs(cfg, seed)["sp"])


def run_pipeline(cfg: PipelineConfig, log: Any = print) -> dict[str, Any]:
    """Run every stage; returns the experiment's results."""
    from bnash.evaluate.experiment import experiment_command
    from bnash.train.bc import train_human_models

    check_pipeline(cfg)
    if not (cache_dir(cfg.data.data_dir) / "manifest.json").is_file():
        log(f"[pipeline] fetching the human data into {cfg.data.data_dir}")
        fetch_human_data(cfg.data.data_dir, cfg.data.source_path, progress=log)
    runners: dict[str, Callable[[Any], Any]] = {
        "sp": train_ppo, "noop": train_population, "bc": train_human_models, "ppo_bc": train_ppo,
    }
    for seed in cfg.seeds:
        stages = stage_configs(cfg, seed)
        for stage in ("sp", "noop", "bc", "ppo_bc"):
            files = stages["outputs"][stage]
            if not cfg.overwrite and all(f.is_file() for f in files):
                log(f"[pipeline] seed {seed}: {stage} exists ({', '.join(f.name for f in files)}), skipped")
                continue
            log(f"[pipeline] seed {seed}: training {stage}")
            runners[stage](stages[stage])
    # The experiment resolves the shipped names in this pipeline's models folder, seed by seed.
    experiment = dataclasses.replace(cfg.experiment, seeds=list(cfg.seeds), models_root=cfg.models_root,
                                     env=_on_layout(cfg.experiment.env, load_layout(cfg.layout).name))
    return experiment_command(experiment, log=log)
