"""Hydra multirun sweeps tracked in MLflow: one parent run per sweep, one child run per job.

:class:`MlflowSweepCallback` is a Hydra callback (``hydra.callbacks`` in ``conf/sweep/*.yaml``).
On multirun start it opens the sweep's parent run and exports its id as
``BNASH_SWEEP_PARENT_RUN_ID``; every job (in process, or in a Ray task of the bnash Ray launcher,
which forwards ``BNASH_*`` variables) opens its run as a child of it. Job runs are tagged with
their overrides, so ``skip_finished=true`` can skip a job whose run already FINISHED.
"""

from __future__ import annotations

import os
from typing import Any

from bnash import tracking

PARENT_ENV = "BNASH_SWEEP_PARENT_RUN_ID"
JOB_KEY_TAG = "sweep_job_key"


class MlflowSweepCallback:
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
        self._run: Any = None

    def on_multirun_start(self, config: Any, **kwargs: Any) -> None:
        name = self.name or os.path.basename(str(config.hydra.sweep.dir))
        params = {"sweep.params": str(dict(config.hydra.sweeper.get("params") or {}))}
        self._run = tracking.run(self.experiment, f"sweep/{name}", params=params, root=self.root,
                                 tags={"kind": "sweep", "sweep_name": name})
        os.environ[PARENT_ENV] = self._run.__enter__()

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        if self._run is not None:
            self._run.__exit__(None, None, None)
            self._run = None
            os.environ.pop(PARENT_ENV, None)


def parent_run_id() -> str | None:
    """The sweep's parent run id inside a sweep job, else None."""
    return os.environ.get(PARENT_ENV) or None


def finished_job(experiment: str, job_key: str, root: str) -> str | None:
    """The id of a FINISHED run of the job ``job_key`` in ``experiment``, if there is one."""
    escaped = job_key.replace("'", "\\'")
    runs = tracking.search_runs(experiment, f"tags.{JOB_KEY_TAG} = '{escaped}' and attributes.status = 'FINISHED'", root)
    return runs[0].info.run_id if runs else None
