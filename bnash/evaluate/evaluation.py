"""``bnash evaluate``: one pairing, tracked in MLflow as one run; in a sweep, one keyed job.

A job re-run under the same sweep parent (its node died) continues the run its first attempt
opened, or is skipped if that run FINISHED (:mod:`bnash.sweeps`), so a job never leaves two runs.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

from bnash import sweeps, tracking
from bnash.config import EvaluateConfig
from bnash.env.layouts import load_layout
from bnash.evaluate.pairings import EPISODES_TIME_METRIC, run_pairing
from bnash.evaluate.report import log_pairing, pairing_metrics, write_pairing_artifacts
from bnash.players import Player, used_settings


def evaluate_players(cfg: EvaluateConfig) -> tuple[Player, Player]:
    """``bnash evaluate``'s agent and partner, their models where ``cfg`` says."""
    return (Player(cfg.agent, cfg.models_root, cfg.fallback_model_seed),
            Player(cfg.partner, cfg.models_root, cfg.fallback_model_seed))


def evaluate_command(cfg: EvaluateConfig, log: Any = print, job_key: str | None = None,
                     parent_run_id: str | None = None) -> dict[str, Any]:
    """``bnash evaluate``: runs, logs and returns the summary of one pairing.

    In a sweep, ``job_key`` (the job's overrides) tags the run and ``parent_run_id`` is the
    sweep's run; with ``skip_finished`` a job whose run already FINISHED is skipped. The pair is the
    job's stable key: a job re-run under the same parent (its node died) continues the run its first
    attempt opened, or is skipped if that run FINISHED, so a job never leaves two runs.
    """
    agent, partner = evaluate_players(cfg)
    layout = load_layout(cfg.env.layout).name
    # Each player's settings as it was built: a user's class logs no policy spec, a policy no Bayes-Nash k.
    config = dataclasses.asdict(cfg) | {"agent": used_settings(cfg.agent), "partner": used_settings(cfg.partner)}
    params = {"config": config, "agent": agent.name, "partner": partner.name}
    run_name = f"{agent.name}+{partner.name}" + (f" [{job_key}]" if job_key else "")
    if cfg.skip_finished and job_key:
        done = sweeps.finished_job(cfg.tracking.experiment, job_key, cfg.tracking.root)
        if done:
            log(f"skipping {run_name}: run {done} already FINISHED")
            return {"agent": agent.name, "partner": partner.name, "skipped": True, "run_id": done}
    earlier = (sweeps.job_run(cfg.tracking.experiment, parent_run_id, job_key, cfg.tracking.root, cfg.skip_finished)
               if job_key and parent_run_id else None)
    if earlier is not None and earlier.status == "FINISHED":
        log(f"skipping {run_name}: an earlier attempt's run {earlier.run_id} FINISHED")
        return {"agent": agent.name, "partner": partner.name, "skipped": True, "run_id": earlier.run_id}
    tags = {"kind": "evaluate", "layout": layout, **(sweeps.job_tags(job_key) if job_key else {})}
    if earlier is not None:
        tags[sweeps.ATTEMPT_TAG] = str(int(earlier.tags.get(sweeps.ATTEMPT_TAG, "1")) + 1)
    start = time.time()
    # A sweep's job on a tracking server sends its params with its metrics: four round trips, not
    # five, a tenth of its overhead. Elsewhere a run shows its params from its start.
    batched_params = job_key is not None and tracking.is_server(cfg.tracking.root)
    with tracking.run(cfg.tracking.experiment, run_name, params=params, root=cfg.tracking.root, tags=tags,
                      parent_run_id=parent_run_id, resume_run_id=earlier.run_id if earlier else None,
                      params_with_metrics=batched_params) as run_id:
        episodes_started = time.perf_counter()
        result = run_pairing(agent, partner, layout, cfg.seeds, cfg.episodes_per_seed, cfg.env.horizon_steps, cfg.parallel,
                             cfg.gif)
        # The job's own time, apart from its set-up and tracking: what a sweep's overhead is measured against.
        episodes_s = time.perf_counter() - episodes_started
        files = write_pairing_artifacts(result, Path(cfg.output_dir) / run_id, layout, cfg.gif)
        log_pairing(run_id, result, files, {EPISODES_TIME_METRIC: episodes_s})
    mean, stderr = result.summary()
    log(f"{run_name} on {layout}: sparse return {mean:.1f} ± {stderr:.1f} over {len(cfg.seeds)} seeds"
        f" ({cfg.episodes_per_seed} episodes each), {time.time() - start:.0f} s")
    return {"agent": agent.name, "partner": partner.name, "mean": mean, "stderr": stderr, "run_id": run_id,
            **{k: v for k, v in pairing_metrics(result).items() if k.startswith("bnash/")}}
