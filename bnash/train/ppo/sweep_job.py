"""A training run as one job of a sweep: keyed, under the sweep's parent run, and run once.

A sweep's job is keyed by its overrides (:func:`bnash.sweeps.job_key`). When the bnash Ray launcher
runs a job again because its worker or node died (:func:`bnash.sweeps.job_attempt` is 2 or more),
:func:`plan_job` finds the run the earlier attempt opened and:

- skips the job if that run FINISHED;
- else resumes it from that run's last checkpoint, in the same MLflow run: from ``run_dir`` if this
  node holds it, else fetched from the tracking server, where every checkpoint was shared, signed
  (:mod:`bnash.train.ppo.shared_checkpoint`);
- else (the attempt died before its first checkpoint, or did not share it) starts over in a new
  run, tagged ``bnash.replaces`` with the old run's id, and ends the old run KILLED.

Either way the job leaves one FINISHED run.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bnash import sweeps, tracking
from bnash.config import PPOTrainConfig
from bnash.train.ppo.checkpoint import PROGRESS_FILE
from bnash.train.ppo.checks import check_config
from bnash.train.ppo.shared_checkpoint import fetch_checkpoint

REPLACES_TAG = "bnash.replaces"  # on a job's run: the earlier attempt's run it replaced (that one had no checkpoint)


@dataclass
class JobPlan:
    """What a training job of a sweep does: train ``cfg`` with ``tags``, or nothing (``done_run_id``)."""

    cfg: PPOTrainConfig
    tags: dict[str, str] = field(default_factory=dict)
    done_run_id: str | None = None  # the FINISHED run of an earlier attempt: nothing left to do
    replaced_run_id: str | None = None  # an earlier attempt's run, without a checkpoint, to end KILLED


def plan_job(cfg: PPOTrainConfig, job_key: str, parent_run_id: str, log: Any = print) -> JobPlan:
    """The plan of job ``job_key`` (module docstring), with ``cfg`` checked as it will run.

    Raises:
        TrainingError: ``cfg`` is not valid, or the earlier attempt's checkpoint is refused.
    """
    tags = sweeps.job_tags(job_key)
    earlier = sweeps.job_run(cfg.tracking.experiment, parent_run_id, job_key, cfg.tracking.root)
    if earlier is not None and earlier.status == "FINISHED":
        return JobPlan(cfg, tags, done_run_id=earlier.run_id)
    if earlier is None:
        check_config(cfg)
        return JobPlan(cfg, tags)
    tags[sweeps.ATTEMPT_TAG] = str(int(earlier.tags.get(sweeps.ATTEMPT_TAG, "1")) + 1)
    if _holds_run(Path(cfg.run_dir), earlier.run_id):
        where = "this node's run_dir"
    elif fetch_checkpoint(cfg, earlier.run_id):
        where = "the tracking server"
    else:
        log(f"[{cfg.name}] the earlier attempt's run {earlier.run_id} left no checkpoint: starting over")
        fresh = dataclasses.replace(cfg, overwrite=True)  # what is in run_dir is that attempt's, and unusable
        check_config(fresh)
        return JobPlan(fresh, tags | {REPLACES_TAG: earlier.run_id}, replaced_run_id=earlier.run_id)
    resumed = dataclasses.replace(cfg, resume=True)
    check_config(resumed)  # the checkpoint's files against their hashes, and the MLflow run's record of them
    log(f"[{cfg.name}] attempt {tags[sweeps.ATTEMPT_TAG]}: resuming run {earlier.run_id} from its checkpoint in {where}")
    return JobPlan(resumed, tags)


def end_replaced(plan: JobPlan) -> None:
    """End the earlier attempt's run the plan replaces (if any) KILLED, saying why."""
    if plan.replaced_run_id is not None:
        tracking.set_tag(plan.replaced_run_id, tracking.END_REASON_TAG, "its node was lost before its first checkpoint;"
                         " a later attempt of the job started over in another run")
        tracking.close_run(plan.replaced_run_id, "KILLED")


def _holds_run(run_dir: Path, run_id: str) -> bool:
    """Whether ``run_dir`` holds a checkpointed state of MLflow run ``run_id``."""
    try:
        return json.loads((run_dir / PROGRESS_FILE).read_text()).get("mlflow_run_id") == run_id
    except (OSError, ValueError):
        return False
