"""Experiment tracking with MLflow: the only module that imports mlflow.

The backend is a SQLite database, ``<root>/mlflow.db``, with artifacts under ``<root>/artifacts``
(MLflow 3.18 refuses the plain file store). ``root`` defaults to the project's ``mlruns/``; it may
also be the URL of an ``mlflow server`` (``http://127.0.0.1:5000``), e.g. one serving that folder.

:func:`run` is a context manager: the run is marked FINISHED on success and FAILED on any
exception, Ctrl-C or SIGTERM, so a killed job never stays RUNNING. Params are flattened to
``group.key`` names so the MLflow compare view lines runs up.
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import mlflow
from mlflow.tracking import MlflowClient

PROJECT_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_ROOT = PROJECT_ROOT / "mlruns"
_MAX_PARAM_CHARS = 6000  # MLflow's limit on one param value


def _is_server(root: str | Path) -> bool:
    return str(root).startswith(("http://", "https://"))


def tracking_uri(root: str | Path = DEFAULT_ROOT) -> str:
    """The SQLite tracking URI for a tracking folder, or ``root`` itself if it is a server URL."""
    if _is_server(root):
        return str(root)
    root = Path(root).resolve()
    root.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{root / 'mlflow.db'}"


def configure(root: str | Path = DEFAULT_ROOT) -> str:
    """Point MLflow at ``root``; returns the tracking URI."""
    uri = tracking_uri(root)
    mlflow.set_tracking_uri(uri)
    return uri


def experiment_id(name: str, root: str | Path = DEFAULT_ROOT) -> str:
    """The id of experiment ``name``, created with its artifacts under ``<root>/artifacts``."""
    configure(root)
    client = MlflowClient()
    found = client.get_experiment_by_name(name)
    if found is not None:
        return str(found.experiment_id)
    # A tracking server keeps artifacts where it was told to; a local folder keeps them in it.
    location = None if _is_server(root) else (Path(root).resolve() / "artifacts" / name).as_uri()
    try:
        return str(client.create_experiment(name, artifact_location=location))
    except mlflow.exceptions.MlflowException:  # created meanwhile by a parallel job
        found = client.get_experiment_by_name(name)
        assert found is not None
        return str(found.experiment_id)


def git_commit() -> str:
    """The project's git commit, with ``-dirty`` if the work tree has changes; ``unknown`` outside git."""
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=PROJECT_ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=PROJECT_ROOT, capture_output=True, text=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return sha + ("-dirty" if dirty else "")


def flatten(config: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": "1"}``; lists become their repr."""
    flat: dict[str, str] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, prefix=f"{name}."))
        else:
            flat[name] = str(value)[:_MAX_PARAM_CHARS]
    return flat


class _TerminatedError(Exception):
    """SIGTERM arrived: unwind so the run is marked FAILED."""


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    try:
        previous = signal.getsignal(signal.SIGTERM)

        def handler(signum: int, frame: Any) -> None:
            raise _TerminatedError(f"terminated by signal {signum}")

        signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread (a Ray worker): Ray handles termination there
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def open_run(
    experiment: str,
    run_name: str,
    params: Mapping[str, Any] | None = None,
    tags: Mapping[str, str] | None = None,
    root: str | Path = DEFAULT_ROOT,
    parent_run_id: str | None = None,
    resume_run_id: str | None = None,
) -> str:
    """Create a RUNNING run (or reopen ``resume_run_id``) with params and the git commit; its id.

    Prefer :func:`run`; this is for callers that open and close a run in different calls.
    """
    exp = experiment_id(experiment, root)
    all_tags = {"git_commit": git_commit(), **(tags or {})}
    if parent_run_id is not None:
        all_tags["mlflow.parentRunId"] = parent_run_id
    client = MlflowClient()
    if resume_run_id is not None:
        client.update_run(resume_run_id, status="RUNNING")
        for key, value in all_tags.items():
            client.set_tag(resume_run_id, key, value)
        return resume_run_id
    run_id = str(client.create_run(exp, run_name=run_name, tags=all_tags).info.run_id)
    if params:
        log_params(run_id, params)
    return run_id


def close_run(run_id: str, status: str = "FINISHED") -> None:
    """End a run with ``status`` (FINISHED, FAILED or KILLED)."""
    _retry(lambda: MlflowClient().set_terminated(run_id, status=status))


@contextlib.contextmanager
def run(
    experiment: str,
    run_name: str,
    params: Mapping[str, Any] | None = None,
    tags: Mapping[str, str] | None = None,
    root: str | Path = DEFAULT_ROOT,
    parent_run_id: str | None = None,
    resume_run_id: str | None = None,
) -> Iterator[str]:
    """Open an MLflow run (or reopen ``resume_run_id``) and yield its id.

    Params (flattened) and the git commit are logged on open. The run ends FINISHED, or FAILED if
    the body raises, is interrupted or is terminated.
    """
    run_id = open_run(experiment, run_name, params, tags, root, parent_run_id, resume_run_id)
    status = "FAILED"
    try:
        with _sigterm_raises():
            yield run_id
        status = "FINISHED"
    finally:
        close_run(run_id, status)


def log_params(run_id: str, params: Mapping[str, Any]) -> None:
    flat = flatten(params)
    client = MlflowClient()
    items = list(flat.items())
    for i in range(0, len(items), 100):  # MLflow takes at most 100 params per batch
        batch = [mlflow.entities.Param(k, v) for k, v in items[i : i + 100]]
        _retry(lambda b=batch: client.log_batch(run_id, params=b))


def log_metrics(run_id: str, metrics: Mapping[str, float], step: int) -> None:
    """Log finite numeric metrics at ``step``; others are skipped."""
    now = int(time.time() * 1000)
    batch = [
        mlflow.entities.Metric(k, float(v), now, int(step))
        for k, v in metrics.items()
        if isinstance(v, int | float) and v == v and abs(v) != float("inf")
    ]
    if batch:
        _retry(lambda: MlflowClient().log_batch(run_id, metrics=batch))


def log_artifact(run_id: str, path: str | Path, artifact_path: str | None = None) -> None:
    _retry(lambda: MlflowClient().log_artifact(run_id, str(path), artifact_path))


def get_run(run_id: str) -> Any:
    return MlflowClient().get_run(run_id)


def search_runs(experiment: str, filter_string: str = "", root: str | Path = DEFAULT_ROOT) -> list[Any]:
    exp = experiment_id(experiment, root)
    return list(MlflowClient().search_runs([exp], filter_string=filter_string, max_results=10_000))


def _retry(call: Any, attempts: int = 8) -> Any:
    """Retry a tracking call: parallel jobs share one SQLite file and may find it locked."""
    for attempt in range(attempts):
        try:
            return call()
        except mlflow.exceptions.MlflowException as err:
            if "locked" not in str(err).lower() or attempt == attempts - 1:
                raise
            time.sleep(0.2 * 2**attempt)
    return None
