"""``bnash pipeline``: everything from the raw data to the paper's experiments, per training seed.

Stages, in order, for each seed s:

1. the human data (once): ``bnash data fetch`` unless the cache holds the layout;
2. PPO_SP (self-play)                      -> ``ppo_sp_s<s>.pt``
3. the PPO_noop^p population with it       -> ``ppo_noop<p>_s<s>.pt``
4. BC and H_proxy                          -> ``bc_s<s>.pt``, ``h_proxy_s<s>.pt``
5. PPO_BC with that BC                     -> ``ppo_bc_s<s>.pt``

and, with ``population.enabled``, the partner-population stages of :mod:`bnash.population_stages`
(PPO_SP's skill levels, FCP, biased partners, their best responses), in :data:`PHASES`: every
seed's first phase before any seed's second, as FCP plays with the levels of every seed;

then both experiments over the same seeds, so that episode seed s plays the models of training
seed s. A stage whose files exist is skipped unless ``overwrite``; a stage cut short (its
checkpoints are in ``run_root``) resumes. Every stage's config is checked before the first stage
starts (:func:`check_pipeline`): what an earlier stage has yet to write is checked once it exists.
Ray must be initialised to run it.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bnash import tracking
from bnash.config import BCTrainConfig, PartnerKind, PipelineConfig, PPOTrainConfig
from bnash.data.fetch import check_layouts, fetch_human_data
from bnash.data.trials import HumanDataError, available_layouts, cache_dir
from bnash.env.layouts import load_layout
from bnash.population_stages import MULTI_MEMBER, check_population_stages, population_stage_configs
from bnash.runtime import provenance
from bnash.runtime.ray_session import check_ray_config
from bnash.train.population import check_population, member_config, member_name, train_in_parallel, train_population
from bnash.train.ppo import PROGRESS_FILE, TrainingError, check_config, train_ppo

STAGES = ("sp", "noop", "bc", "ppo_bc")
POPULATION_STAGES = ("snapshots", "fcp", "biased", "br")
# Each phase runs for every seed before the next: FCP (phase 2) plays with every seed's snapshots.
PHASES = ((*STAGES, "snapshots"), ("fcp", "biased", "br"))


def _on_layout(env: Any, layout: str) -> Any:
    return dataclasses.replace(env, layout=layout)


def _resumable(cfg: PPOTrainConfig) -> bool:
    return (Path(cfg.run_dir) / PROGRESS_FILE).is_file()


def stage_configs(cfg: PipelineConfig, seed: int) -> dict[str, Any]:
    """The config of every training stage for ``seed``, with paths chained stage to stage."""
    layout = load_layout(cfg.layout).name
    models = Path(cfg.models_root) / layout
    runs = Path(cfg.run_root) / layout / f"seed{seed}"
    sp_path = models / f"ppo_sp_s{seed}.pt"
    sp = dataclasses.replace(cfg.sp, seed=seed, env=_on_layout(cfg.sp.env, layout), run_dir=str(runs / "ppo_sp"),
                             export_path=str(sp_path), resume=False, overwrite=cfg.overwrite)
    noop = dataclasses.replace(cfg.noop, seed=seed, env=_on_layout(cfg.noop.env, layout), partner_policy=str(sp_path),
                               run_dir=str(runs / "ppo_noop"), export_dir=str(models), resume=False,
                               overwrite=cfg.overwrite)
    bc = dataclasses.replace(cfg.bc, seed=seed, layout=layout, data_dir=cfg.data.data_dir, export_dir=str(models),
                             run_dir=str(runs / "bc"), overwrite=cfg.overwrite)
    ppo_bc = dataclasses.replace(
        cfg.ppo_bc, seed=seed, name="ppo_bc", kind="ppo_bc", env=_on_layout(cfg.ppo_bc.env, layout),
        partner=dataclasses.replace(cfg.ppo_bc.partner, kind=PartnerKind.fixed, policy=str(models / f"bc_s{seed}.pt"),
                                    noop_prob=0.0),
        init_from=str(sp_path), run_dir=str(runs / "ppo_bc"), export_path=str(models / f"ppo_bc_s{seed}.pt"),
        resume=False, overwrite=cfg.overwrite,
    )
    # A stage cut short continues from its checkpoints rather than starting over (and is refused
    # without overwrite=true if it cannot).
    outputs = {
        "sp": [sp_path],
        "noop": [models / f"{member_name(p)}_s{seed}.pt" for p in noop.noop_probs],
        "bc": [models / f"{m}_s{seed}.pt" for m in bc.which],
        "ppo_bc": [models / f"ppo_bc_s{seed}.pt"],
    }
    if not cfg.overwrite:
        sp.resume, ppo_bc.resume = _resumable(sp), _resumable(ppo_bc)
        noop.resume = all(_resumable(member_config(noop, p)) for p in noop.noop_probs)
        # A human-model stage cut short between its two models trains only the one still missing.
        bc = dataclasses.replace(bc, which=[m for m, f in zip(bc.which, outputs["bc"], strict=True) if not f.is_file()]
                                 or bc.which)
    stages = {"sp": sp, "noop": noop, "bc": bc, "ppo_bc": ppo_bc, "outputs": outputs}
    if cfg.population.enabled:
        extra = population_stage_configs(cfg.population, seed, sp.env, models, runs, cfg.overwrite)
        outputs.update(extra.pop("outputs"))
        stages.update(extra)
    return stages


def enabled_stages(cfg: PipelineConfig) -> tuple[str, ...]:
    return (*STAGES, *POPULATION_STAGES) if cfg.population.enabled else STAGES


def stages_to_run(cfg: PipelineConfig, stages: dict[str, Any]) -> list[str]:
    """The stages of one seed that run: those with a missing output file, or all with ``overwrite``."""
    return [s for s in enabled_stages(cfg) if cfg.overwrite or not all(f.is_file() for f in stages["outputs"][s])]


def _check_bc(cfg: BCTrainConfig, data_fetched_later: bool) -> None:
    from bnash.train.bc import check_config as check_bc

    try:
        check_bc(cfg)
    except HumanDataError:
        # Its settings passed (the data is loaded last); the data itself is checked once fetched.
        if not data_fetched_later:
            raise


def _check_stage(stage: str, cfg: Any, pending: set[str], data_fetched_later: bool) -> None:
    if stage in MULTI_MEMBER:
        for member in cfg:
            check_config(member, pending)
    elif stage == "noop":
        check_population(cfg, pending)
    elif stage == "bc":
        _check_bc(cfg, data_fetched_later)
    else:
        check_config(cfg, pending)


def _check_experiment(cfg: PipelineConfig) -> None:
    """What the experiment's settings say, without the models the training stages have yet to write."""
    from bnash.evaluate.experiment import condition_agents
    from bnash.evaluate.pairings import check_players
    from bnash.players import check_player

    exp = cfg.experiment
    tracking.check_root(exp.tracking.root)
    check_players(load_layout(cfg.layout).name, [], list(cfg.seeds), exp.episodes_per_seed)
    if not exp.partners or not exp.conditions:
        raise ValueError("experiment needs at least one partner and one condition")
    for player in [*exp.partners.values(), *(a for agents in condition_agents(exp).values() for a in agents)]:
        check_player(player)


def check_pipeline(cfg: PipelineConfig) -> None:
    """Check every stage before any work: the layout, the seeds, the data, each training stage that
    will run (a partner or starting point that an earlier stage writes is checked once it exists),
    and the experiment's settings.

    Raises:
        TrainingError, ValueError, LayoutError, HumanDataError: naming the stage, the value and what
            is allowed.
    """
    load_layout(cfg.layout)  # LayoutError lists the known layouts
    check_ray_config(cfg.ray)
    if not cfg.seeds:
        raise ValueError("seeds is empty: give at least one training seed")
    if len(set(cfg.seeds)) != len(cfg.seeds):
        raise ValueError(f"seeds repeats a seed: {cfg.seeds}")
    fetch_later = _needs_data(cfg)
    if fetch_later:
        check_layouts(_data_layouts(cfg))
    if cfg.population.enabled:
        check_population_stages(cfg.population)
    per_seed = {seed: stage_configs(cfg, seed) for seed in cfg.seeds}
    # What any seed's stages write: FCP of one seed plays with the snapshots of the others.
    pending = {str(f) for stages in per_seed.values() for s in stages_to_run(cfg, stages) for f in stages["outputs"][s]}
    for seed, stages in per_seed.items():
        run = stages_to_run(cfg, stages)
        for stage in run:
            try:
                _check_stage(stage, stages[stage], pending, fetch_later)
            except (TrainingError, ValueError, HumanDataError) as err:
                raise type(err)(f"seed {seed}, stage {stage}: {err}") from err
    try:
        _check_experiment(cfg)
    except ValueError as err:
        raise ValueError(f"stage experiment: {err}") from err


def _data_layouts(cfg: PipelineConfig) -> tuple[str, ...]:
    layout = load_layout(cfg.layout).name
    names = [load_layout(n).name for n in cfg.data.layouts]
    return tuple(names if layout in names else [*names, layout])


def _needs_data(cfg: PipelineConfig) -> bool:
    if not (cache_dir(cfg.data.data_dir) / "manifest.json").is_file():
        return True
    try:
        return load_layout(cfg.layout).name not in available_layouts(cfg.data.data_dir)
    except HumanDataError:
        return True


STAGE_TIMES = "stage_times.json"  # per seed, in run_root/<layout>/seed<s>/: wall-clock seconds of each stage run


def _record_stage_time(cfg: PipelineConfig, seed: int, stage: str, seconds: float, resumed: bool) -> None:
    """Add one run of a stage to the seed's ``stage_times.json``. A stage that runs again (resumed
    after a stop, or to train members added since) keeps its earlier runs: ``runs`` lists each run's
    seconds, whether it resumed and when it finished, and ``seconds`` is their sum."""
    path = Path(cfg.run_root) / load_layout(cfg.layout).name / f"seed{seed}" / STAGE_TIMES
    path.parent.mkdir(parents=True, exist_ok=True)
    times = json.loads(path.read_text()) if path.is_file() else {}
    earlier = times.get(stage)
    runs = (earlier.get("runs") or [{k: earlier[k] for k in ("seconds", "resumed", "finished")}]) if earlier else []
    runs.append({"seconds": round(seconds, 1), "resumed": resumed,
                 "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
    times[stage] = {"seconds": round(sum(r["seconds"] for r in runs), 1), "resumed": resumed,
                    "finished": runs[-1]["finished"], "runs": runs}
    path.write_text(json.dumps(times, indent=1))


def _train_members(cfg: PipelineConfig, kind: str, members: list[PPOTrainConfig]) -> list[dict[str, Any]]:
    """A multi-member population stage: its learners in parallel on Ray, one MLflow parent run."""
    params = {"members": [m.name for m in members], "git_commit": provenance.git_commit()}
    return train_in_parallel(members, cfg.population.cpus_per_member, f"{kind}_population_s{members[0].seed}", kind,
                             params)


def run_pipeline(cfg: PipelineConfig, log: Any = print) -> dict[str, Any]:
    """Run every stage; returns the experiment's results (empty with ``run_experiments=false``)."""
    from bnash.evaluate.experiment import experiment_command
    from bnash.train.bc import train_human_models

    check_pipeline(cfg)
    if _needs_data(cfg):
        log(f"[pipeline] fetching the human data into {cfg.data.data_dir}")
        fetch_human_data(cfg.data.data_dir, cfg.data.source_path, _data_layouts(cfg), progress=log,
                         trust_source=cfg.data.trust_source)
    runners: dict[str, Callable[[Any], Any]] = {
        "sp": train_ppo, "noop": train_population, "bc": train_human_models, "ppo_bc": train_ppo,
        "snapshots": train_ppo, "fcp": train_ppo,
        "biased": lambda members: _train_members(cfg, "ppo_bias", members),
        "br": lambda members: _train_members(cfg, "br", members),
    }
    for phase in PHASES:
        for seed in cfg.seeds:
            # Built again at each seed's turn: a stage resumes from what the stages before it wrote.
            stages = stage_configs(cfg, seed)
            run = stages_to_run(cfg, stages)
            for stage in (s for s in phase if s in enabled_stages(cfg)):
                if stage not in run:
                    log(f"[pipeline] seed {seed}: {stage} skipped, its files exist"
                        f" ({', '.join(str(f) for f in stages['outputs'][stage])}); overwrite=true trains it again,"
                        " or give another models_root")
                    continue
                members = stages[stage] if stage in MULTI_MEMBER else [stages[stage]]
                resuming = any(isinstance(m, PPOTrainConfig) and m.resume for m in members)
                log(f"[pipeline] seed {seed}: {'resuming' if resuming else 'training'} {stage}")
                started = time.time()
                runners[stage](stages[stage])
                _record_stage_time(cfg, seed, stage, time.time() - started, resuming)
    if not cfg.run_experiments:
        return {}
    # The experiment resolves the shipped names in this pipeline's models folder, seed by seed.
    experiment = dataclasses.replace(cfg.experiment, seeds=list(cfg.seeds), models_root=cfg.models_root,
                                     env=_on_layout(cfg.experiment.env, load_layout(cfg.layout).name))
    return experiment_command(experiment, log=log)
