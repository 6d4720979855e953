"""Hydra multirun sweeps tracked in MLflow: one parent run per sweep, one child run per job.

:class:`MlflowSweepCallback` is a Hydra callback (``hydra.callbacks`` in ``conf/sweep/*.yaml``).
On multirun start it opens the sweep's parent run and exports its id as
``BNASH_SWEEP_PARENT_RUN_ID``; every job (in process, or in a Ray task of the bnash Ray launcher,
which forwards ``BNASH_*`` variables) opens its run as a child of it. Job runs are tagged with
their overrides, so ``skip_finished=true`` can skip a job whose run already FINISHED.

A re-run with ``skip_finished=true`` continues the same sweep: the parent of the last run of the
same sweep (its name, its swept params and its other overrides) is reopened, so one sweep stays
under one parent even if it was killed partway (its stale runs are healed to KILLED first, see
:func:`bnash.tracking.heal`).
"""

from __future__ import annotations

import atexit
import hashlib
import os
import sys
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import OmegaConf

from bnash import tracking

PARENT_ENV = "BNASH_SWEEP_PARENT_RUN_ID"
JOB_KEY_TAG = "sweep_job_key"  # the readable key
JOB_HASH_TAG = "sweep_job_hash"  # its hash: safe inside an MLflow filter string, whatever the quotes
SWEEP_HASH_TAG = "sweep_hash"  # a sweep's identity on its parent run: name, swept params, other overrides


class MlflowSweepCallback(Callback):
    """Hydra callback: the parent MLflow run of a sweep.

    Args:
        experiment: the MLflow experiment of the sweep's runs.
        root: the tracking folder.
        name: the parent run's name (default: the sweep folder's name).
    """

    def __init__(self, experiment: str = "bnash-sweeps", root: str = "mlruns", name: str | None = None) -> None:
        self.experiment = experiment
        self.root = root
        self.name = name
        # Only the run id is kept: Hydra ships its callbacks to the launcher's workers, so this
        # object must stay picklable.
        self.run_id: str | None = None

    def on_multirun_start(self, config: Any, **kwargs: Any) -> None:
        name = self.name or os.path.basename(str(config.hydra.sweep.dir))
        params = {"sweep.params": str(dict(config.hydra.sweeper.get("params") or {}))}
        identity = "\n".join([name, params["sweep.params"], job_key(list(config.hydra.overrides.task))])
        digest = hashlib.sha1(identity.encode()).hexdigest()
        # Hydra turns a callback's exception into a mere warning: a bad setting ends the sweep here,
        # before its parent run opens.
        try:
            tracking.check_root(self.root)
        except tracking.TrackingError as err:
            sys.exit(f"bnash sweep: {err}")
        launcher = OmegaConf.select(config, "hydra.launcher")
        if launcher is not None and str(launcher.get("_target_", "")).endswith(".BnashRayLauncher"):
            from hydra.utils import instantiate

            problem = instantiate(launcher).problem()
            if problem:
                sys.exit(f"hydra.launcher: {problem}")
        tracking.configure(self.root)  # heals the runs a killed earlier attempt left RUNNING
        resume = None
        if OmegaConf.select(config, "skip_finished", default=False):
            resume = previous_parent(self.experiment, digest, self.root)
        self.run_id = tracking.open_run(self.experiment, f"sweep/{name}", params=params, root=self.root,
                                        tags={"kind": "sweep", "sweep_name": name, SWEEP_HASH_TAG: digest},
                                        resume_run_id=resume)
        os.environ[PARENT_ENV] = self.run_id
        # Hydra skips on_multirun_end when a job failed (it re-raises that failure): the parent
        # run is then closed as FAILED when the process exits.
        atexit.register(self._close, "FAILED")

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        atexit.unregister(self._close)
        self._close("FINISHED")

    def _close(self, status: str) -> None:
        if self.run_id is not None:
            tracking.close_run(self.run_id, status)
            self.run_id = None
            os.environ.pop(PARENT_ENV, None)


#: Overrides that do not change what a job computes, left out of its key.
NON_SEMANTIC_KEYS = ("skip_finished", "output_dir", "tracking.root", "tracking.experiment", "parallel", "gif",
                     "sweep_name", "ray.")


def job_key(task_overrides: list[str]) -> str:
    """A job's identity across re-runs: its sorted task overrides, less the non-semantic ones."""
    kept = [o for o in task_overrides if not o.lstrip("+~").startswith(NON_SEMANTIC_KEYS)]
    return ",".join(sorted(kept))


def parent_run_id() -> str | None:
    """The sweep's parent run id inside a sweep job, else None."""
    return os.environ.get(PARENT_ENV) or None


def job_tags(job_key: str) -> dict[str, str]:
    """The tags that identify a sweep job's run."""
    return {JOB_KEY_TAG: job_key, JOB_HASH_TAG: hashlib.sha1(job_key.encode()).hexdigest()}


def previous_parent(experiment: str, sweep_hash: str, root: str) -> str | None:
    """The parent run of the latest earlier run of the sweep ``sweep_hash``, if there is one."""
    runs = tracking.search_runs(experiment, f"tags.kind = 'sweep' and tags.{SWEEP_HASH_TAG} = '{sweep_hash}'", root)
    return max(runs, key=lambda r: r.info.start_time).info.run_id if runs else None


def finished_job(experiment: str, job_key: str, root: str) -> str | None:
    """The id of a FINISHED run of the job ``job_key`` in ``experiment``, if there is one."""
    digest = job_tags(job_key)[JOB_HASH_TAG]
    runs = tracking.search_runs(experiment, f"tags.{JOB_HASH_TAG} = '{digest}' and attributes.status = 'FINISHED'", root)
    return runs[0].info.run_id if runs else None
