"""Experiment tracking: the facade over MLflow, and the only module that imports mlflow.

The backend is a SQLite database, ``<root>/mlflow.db``, with artifacts under ``<root>/artifacts``
(MLflow 3.18 refuses the plain file store). ``root`` defaults to the project's ``mlruns/``; it may
also be the URL of an ``mlflow server`` (``http://127.0.0.1:5000``), e.g. one serving that folder.

:func:`run` is a context manager: the run is marked FINISHED on success and FAILED on any
exception, Ctrl-C or SIGTERM (which :mod:`bnash.runtime.signals` turns into an exception). Params
are flattened to ``group.key`` names so the MLflow compare view lines runs up, and every run is
tagged with the code's commit (:mod:`bnash.runtime.provenance`).

Runs heal. A SIGKILL (or a crash of the machine) leaves no chance to close a run, so every run
carries its owner as tags while it is RUNNING (:mod:`bnash.runtime.ownership` writes them and tells
whether that owner still runs), and every bnash process that opens a tracking store first marks the
RUNNING runs whose owner on this host is gone as KILLED, with a ``bnash.healed`` tag saying why
(:func:`heal`). The first use of a local store happens under a file lock, so parallel jobs on a
fresh root do not race to create the tables, and calls that find SQLite locked are retried.
"""

from __future__ import annotations

import base64
import contextlib
import os
import time
import urllib.error
import urllib.request
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bnash.runtime import ownership, provenance
from bnash.runtime.signals import sigterm_raises
from bnash.runtime.tracking_server import NO_TELEMETRY, PASSWORD_ENV, USERNAME_ENV, mask_uri

# Before mlflow is imported: MLflow 3 sends usage telemetry from every client unless told not to.
os.environ.update({k: v for k, v in NO_TELEMETRY.items() if k not in os.environ})

import mlflow
from filelock import FileLock
from mlflow.tracking import MlflowClient

DEFAULT_ROOT = provenance.PROJECT_ROOT / "mlruns"
_MAX_PARAM_CHARS = 6000  # MLflow's limit on one param value
_MAX_RUN_NAME_CHARS = 250  # the width of MLflow's runs.name column
HEALED_TAG = "bnash.healed"  # why heal() ended the run
END_REASON_TAG = "bnash.end_reason"  # why a run ended FAILED: the exception, the signal or Ctrl-C
_LOCK_TIMEOUT_S = 120  # waiting longer for another process's first use of the store means it is stuck
_AUTH_TIMEOUT_S = 30.0  # its first password check is a slow hash, slower still on busy cores
_HEALTH_TIMEOUT_S = 5.0  # a tracking server that does not answer /health in this time is taken as down
_MAX_SEARCH = 50_000  # MLflow's largest page of a search
_ready: set[str] = set()  # tracking URIs this process has created (if needed) and healed
_servers_checked: set[str] = set()  # tracking servers that answered this process, with its credentials
_experiment_ids: dict[tuple[str, str], str] = {}  # (server URI, experiment name) -> id, found or made here
# run id -> artifact URI, for the runs this process created: MLflow's client would ask the server
# for each run once (a GET per job of a sweep) to learn what create_run already said.
_artifact_uris: dict[str, str] = {}
# run id -> the params of a run opened with params_with_metrics, until its first metrics carry them
_pending_params: dict[str, list[mlflow.entities.Param]] = {}
_MAX_BATCH_PARAMS = 100  # MLflow takes at most 100 params in one log_batch


def is_server(root: str | Path) -> bool:
    """Whether ``root`` is the URL of a tracking server (else a folder)."""
    return str(root).startswith(("http://", "https://"))


def tracking_uri(root: str | Path = DEFAULT_ROOT) -> str:
    """The SQLite tracking URI for a tracking folder, or ``root`` itself if it is a server URL."""
    if is_server(root):
        return str(root)
    root = Path(root).resolve()
    root.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{root / 'mlflow.db'}"


class TrackingError(ValueError):
    """The tracking store cannot be used: the folder is a file, the server does not answer, ..."""


_DATABASE_SCHEMES = ("postgresql", "postgres", "mysql", "mssql", "sqlite")


def _check_server(root: str) -> None:
    """The server answers /health, and takes this process's credentials (MLflow's basic auth)."""
    base = root.rstrip("/")
    try:
        with urllib.request.urlopen(f"{base}/health", timeout=_HEALTH_TIMEOUT_S):
            pass
    except (OSError, ValueError) as err:
        raise TrackingError(f"tracking.root {root}: no MLflow server answers at {base}/health ({err}); start it"
                            " (`bnash tracking serve`) or give a folder") from err
    request = urllib.request.Request(f"{base}/api/2.0/mlflow/experiments/search?max_results=1")
    user, password = os.environ.get(USERNAME_ENV), os.environ.get(PASSWORD_ENV)
    if user and password:
        request.add_header("Authorization", "Basic " + base64.b64encode(f"{user}:{password}".encode()).decode())
    try:
        with urllib.request.urlopen(request, timeout=_AUTH_TIMEOUT_S):
            return
    except urllib.error.HTTPError as err:
        if err.code not in (401, 403):
            raise TrackingError(f"tracking.root {root}: the server answered {err.code} {err.reason}") from err
        if not (user and password):
            raise TrackingError(f"tracking.root {root}: the server asks for credentials; set {USERNAME_ENV} and"
                                f" {PASSWORD_ENV}") from err
        raise TrackingError(f"tracking.root {root}: the server refused the credentials of {USERNAME_ENV}={user}"
                            " (the password is not shown)") from err
    except (OSError, ValueError) as err:
        raise TrackingError(f"tracking.root {root}: the server stopped answering ({err})") from err


def check_root(root: str | Path) -> None:
    """Raise TrackingError, naming ``root`` and what is wrong, unless runs can be written there:
    a folder that is or can be made, or a server that answers and takes this process's credentials
    (checked in a few seconds, where MLflow's own client would retry for minutes). A database URI
    is refused: bnash logs to a database through a server, which proxies the artifacts too."""
    if is_server(root):
        if str(root) not in _servers_checked:  # once a process: a sweep's worker runs many jobs
            _check_server(str(root))
            _servers_checked.add(str(root))
        return
    scheme = str(root).partition("://")[0].split("+")[0].lower()
    if "://" in str(root) and scheme in _DATABASE_SCHEMES:
        raise TrackingError(f"tracking.root {mask_uri(str(root))} is a database: start a tracking server on it"
                            " (`bnash tracking serve`, with the database's URI in BNASH_TRACKING_DB_URI) and give"
                            " the server's URL, e.g. tracking.root=http://HOST:5000")
    path = Path(root).expanduser().resolve()
    if path.exists() and not path.is_dir():
        raise TrackingError(f"tracking.root {str(root)!r} is a file, not a folder")
    existing = next(p for p in (path, *path.parents) if p.exists())  # the folder that will hold it
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise TrackingError(f"tracking.root {str(root)!r} cannot be written: {existing} is not a writable folder")


def _store_lock(root: str | Path) -> contextlib.AbstractContextManager[Any]:
    """A file lock beside a local store (none for a server, which serialises its own writes). It stays
    here, a few lines over the filelock package: where it lies and when it is needed are the store's."""
    if is_server(root):
        return contextlib.nullcontext()
    return FileLock(str(Path(root).resolve() / ".mlflow.db.lock"), timeout=_LOCK_TIMEOUT_S)


def configure(root: str | Path = DEFAULT_ROOT) -> str:
    """Point MLflow at ``root``; returns the tracking URI.

    The first call for a root in a process creates the store's tables under a file lock (two
    processes that start together on a fresh root would otherwise both try, and one would fail with
    ``table ... already exists``) and heals the runs of dead owners.
    """
    uri = tracking_uri(root)
    mlflow.set_tracking_uri(uri)
    if uri not in _ready:
        with _store_lock(root):
            _retry(lambda: MlflowClient().search_experiments(max_results=1))  # creates the tables if needed
            _retry(lambda: _heal(root))
        _ready.add(uri)
    return uri


# --- healing the runs of dead owners ---


def _heal(root: str | Path) -> list[str]:
    client = MlflowClient()
    experiments = [e.experiment_id for e in client.search_experiments(max_results=_MAX_SEARCH)]
    healed = []
    for i in range(0, len(experiments), 100):
        for found in client.search_runs(experiments[i : i + 100], "attributes.status = 'RUNNING'", max_results=_MAX_SEARCH):
            run_id = found.info.run_id
            tags = client.get_run(run_id).data.tags  # fresh: its owner may have just reopened it
            if ownership.owner_alive(tags) is not False:
                continue
            owner = f"pid {tags[ownership.OWNER_PID_TAG]} on {tags[ownership.OWNER_HOST_TAG]}"
            why = (f"marked KILLED on {time.strftime('%Y-%m-%d %H:%M:%S')} by pid {os.getpid()}: its owner, {owner},"
                   " ended without closing it (SIGKILL, crash or power loss)")
            client.set_tag(run_id, HEALED_TAG, why)
            client.set_terminated(run_id, status="KILLED")
            healed.append(run_id)
    return healed


def heal(root: str | Path = DEFAULT_ROOT) -> list[str]:
    """Mark every RUNNING run of ``root`` whose owner on this host is gone as KILLED, with a
    ``bnash.healed`` tag saying why; returns their ids. Runs owned on other hosts are left alone."""
    configure(root)
    with _store_lock(root):
        return _retry(lambda: _heal(root))


#: MLflow 3's UI opens an experiment on its GenAI overview unless this tag says it holds model
#: training runs; bnash's experiments hold runs, so the UI opens on the runs table.
EXPERIMENT_KIND_TAG, EXPERIMENT_KIND = "mlflow.experimentKind", "custom_model_development"


def experiment_id(name: str, root: str | Path = DEFAULT_ROOT) -> str:
    """The id of experiment ``name``, created with its artifacts under ``<root>/artifacts`` and
    tagged so that the MLflow UI opens on its runs."""
    uri = configure(root)
    if (uri, name) in _experiment_ids:
        return _experiment_ids[uri, name]
    client = MlflowClient()
    found = client.get_experiment_by_name(name)
    if found is None:
        # A tracking server keeps artifacts where it was told to; a local folder keeps them in it.
        location = None if is_server(root) else (Path(root).resolve() / "artifacts" / name).as_uri()
        with contextlib.suppress(mlflow.exceptions.MlflowException):  # created meanwhile by a parallel job
            client.create_experiment(name, artifact_location=location, tags={EXPERIMENT_KIND_TAG: EXPERIMENT_KIND})
        found = client.get_experiment_by_name(name)
        assert found is not None
    if found.tags.get(EXPERIMENT_KIND_TAG) != EXPERIMENT_KIND:  # made by an older bnash
        client.set_experiment_tag(found.experiment_id, EXPERIMENT_KIND_TAG, EXPERIMENT_KIND)
    if is_server(root):  # one lookup a process: over HTTP it is a round trip per job of a sweep
        _experiment_ids[uri, name] = str(found.experiment_id)
    return str(found.experiment_id)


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


def open_run(
    experiment: str,
    run_name: str,
    params: Mapping[str, Any] | None = None,
    tags: Mapping[str, str] | None = None,
    root: str | Path = DEFAULT_ROOT,
    parent_run_id: str | None = None,
    resume_run_id: str | None = None,
    params_with_metrics: bool = False,
) -> str:
    """Create a RUNNING run (or reopen ``resume_run_id``) with params and the git commit; its id.

    With ``params_with_metrics`` the params wait for the run's first :func:`log_metrics` and travel
    in its batch, or go when the run ends if that comes first: one round trip fewer, for the short
    jobs of a sweep on a tracking server. Prefer :func:`run`; this is for callers that open and close
    a run in different calls.
    """
    exp = experiment_id(experiment, root)
    all_tags = {"git_commit": provenance.git_commit(), **(tags or {}), **ownership.owner_tags()}
    if parent_run_id is not None:
        all_tags["mlflow.parentRunId"] = parent_run_id
    client = MlflowClient()
    if resume_run_id is not None:
        # Under the store's lock, owner first: a heal() in another process must not see the run
        # RUNNING under its dead previous owner.
        with _store_lock(root):
            for key, value in all_tags.items():
                client.set_tag(resume_run_id, key, value)
            client.update_run(resume_run_id, status="RUNNING")
        if params and params_with_metrics:
            # The attempt before may have died before its first metrics, its params unsent; the same
            # values again are a no-op for MLflow where it did send them.
            _pending_params[resume_run_id] = _param_entities(params)
        return resume_run_id
    # MLflow's runs table holds 250 characters of a name: SQLite lets more through, PostgreSQL refuses them.
    info = client.create_run(exp, run_name=run_name[:_MAX_RUN_NAME_CHARS], tags=all_tags).info
    run_id = str(info.run_id)
    _artifact_uris[run_id] = str(info.artifact_uri)
    if params and params_with_metrics:
        _pending_params[run_id] = _param_entities(params)
    elif params:
        log_params(run_id, params)
    return run_id


def close_run(run_id: str, status: str = "FINISHED") -> None:
    """End a run with ``status`` (FINISHED, FAILED or KILLED), first sending any params it still holds."""
    _artifact_uris.pop(run_id, None)
    pending = _pending_params.pop(run_id, [])
    if pending:
        _log_batch(run_id, pending, [])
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
    params_with_metrics: bool = False,
) -> Iterator[str]:
    """Open an MLflow run (or reopen ``resume_run_id``) and yield its id.

    Params (flattened) and the git commit are logged on open, or the params with the first metrics
    (``params_with_metrics``, see :func:`open_run`). The run ends FINISHED, or FAILED if the body
    raises, is interrupted or is terminated.
    """
    run_id = open_run(experiment, run_name, params, tags, root, parent_run_id, resume_run_id, params_with_metrics)
    status = "FAILED"
    try:
        with sigterm_raises():
            yield run_id
        status = "FINISHED"
    except BaseException as err:
        why = "interrupted (Ctrl-C)" if isinstance(err, KeyboardInterrupt) else f"{type(err).__name__}: {err}"
        _retry(lambda: MlflowClient().set_tag(run_id, END_REASON_TAG, why[:_MAX_PARAM_CHARS]))
        raise
    finally:
        close_run(run_id, status)


def log_params(run_id: str, params: Mapping[str, Any]) -> None:
    _log_batch(run_id, _param_entities(params), [])


def _param_entities(params: Mapping[str, Any]) -> list[mlflow.entities.Param]:
    return [mlflow.entities.Param(k, v) for k, v in flatten(params).items()]


def _log_batch(run_id: str, params: list[mlflow.entities.Param], metrics: list[mlflow.entities.Metric]) -> None:
    """``params`` and ``metrics`` in as few batches as MLflow allows: the metrics go with the first."""
    client = MlflowClient()
    for start in range(0, max(len(params), 1), _MAX_BATCH_PARAMS):
        chunk, with_metrics = params[start : start + _MAX_BATCH_PARAMS], metrics if start == 0 else []
        if chunk or with_metrics:
            _retry(lambda c=chunk, m=with_metrics: client.log_batch(run_id, metrics=m, params=c))


def log_metrics(run_id: str, metrics: Mapping[str, float], step: int) -> None:
    """Log finite numeric metrics at ``step``; others are skipped."""
    now = int(time.time() * 1000)
    batch = [
        mlflow.entities.Metric(k, float(v), now, int(step))
        for k, v in metrics.items()
        if isinstance(v, int | float) and v == v and abs(v) != float("inf")
    ]
    _log_batch(run_id, _pending_params.pop(run_id, []), batch)


def set_tag(run_id: str, key: str, value: str) -> None:
    _retry(lambda: MlflowClient().set_tag(run_id, key, value))


def last_step(run_id: str, metric: str) -> int:
    """The largest step at which ``metric`` was logged in the run, -1 if never."""
    history = _retry(lambda: MlflowClient().get_metric_history(run_id, metric))
    return max((int(m.step) for m in history), default=-1)


def log_artifact(run_id: str, path: str | Path, artifact_path: str | None = None) -> None:
    uri = _artifact_uris.get(run_id)
    if uri is None or Path(path).is_dir():
        _retry(lambda: MlflowClient().log_artifact(run_id, str(path), artifact_path))
        return
    from mlflow.store.artifact.artifact_repository_registry import get_artifact_repository

    repository = get_artifact_repository(uri, tracking_uri=mlflow.get_tracking_uri())
    _retry(lambda: repository.log_artifact(str(path), artifact_path))


def download_artifact(run_id: str, path: str, destination: str | Path) -> Path | None:
    """The run's artifact ``path`` downloaded into the folder ``destination``; None if the run has none."""
    try:
        found = _retry(lambda: MlflowClient().download_artifacts(run_id, path, str(destination)))
    except (mlflow.exceptions.MlflowException, OSError):  # no such artifact (a server answers 404)
        return None
    return Path(found) if found and Path(found).exists() else None


def get_run(run_id: str) -> Any:
    return MlflowClient().get_run(run_id)


def search_runs(experiment: str, filter_string: str = "", root: str | Path = DEFAULT_ROOT) -> list[Any]:
    exp = experiment_id(experiment, root)
    return list(MlflowClient().search_runs([exp], filter_string=filter_string, max_results=10_000))


@dataclass(frozen=True)
class RunRecord:
    """A run as plain data, for code that reads runs without touching MLflow's classes."""

    run_id: str
    status: str  # RUNNING, FINISHED, FAILED or KILLED
    start_s: float  # seconds since the epoch
    end_s: float | None  # None while it runs
    tags: dict[str, str]
    params: dict[str, str]
    metrics: dict[str, float]  # the last value of each metric


def run_records(experiment: str, filter_string: str = "", root: str | Path = DEFAULT_ROOT) -> list[RunRecord]:
    """The runs of ``experiment`` that match ``filter_string``, as :class:`RunRecord`."""
    return [RunRecord(run_id=r.info.run_id, status=r.info.status, start_s=r.info.start_time / 1000,
                      end_s=None if r.info.end_time is None else r.info.end_time / 1000, tags=dict(r.data.tags),
                      params=dict(r.data.params), metrics=dict(r.data.metrics))
            for r in search_runs(experiment, filter_string, root)]


def child_runs(experiment: str, parent_run_id: str, root: str | Path = DEFAULT_ROOT) -> list[RunRecord]:
    """The runs of ``experiment`` whose parent run is ``parent_run_id``."""
    return run_records(experiment, f"tags.`mlflow.parentRunId` = '{parent_run_id}'", root)


def _retry(call: Any, attempts: int = 8) -> Any:
    """Retry a tracking call: parallel jobs share one SQLite file and may find it locked.

    A loop, not a retry library: it backs off on one error (SQLite's "database is locked"), which
    nothing in the pinned install offers (tenacity is not among its packages; urllib3's Retry and
    MLflow's own retries are for HTTP, and a tracking server's calls go through those already).
    """
    for attempt in range(attempts):
        try:
            return call()
        except mlflow.exceptions.MlflowException as err:
            if "locked" not in str(err).lower() or attempt == attempts - 1:
                raise
            time.sleep(0.2 * 2**attempt)
    return None
