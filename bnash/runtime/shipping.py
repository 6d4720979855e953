"""What travels with a job to a node of a cluster: code, plug-ins, the human data, the tracking account.

A node needs only the same pinned install (the same ``pip install``); everything else comes from
the driver:

- **Code and files**, through Ray's ``runtime_env`` (:func:`job_runtime_env`): the driver's working
  folder as ``working_dir`` (Ray leaves out what ``.gitignore`` lists: the venv, ``data/``,
  ``mlruns/``, outputs), so the job runs in a copy of it, where relative paths mean what they mean
  on the driver, and the ``bnash`` package and the launcher plug-in as ``py_modules``, which go
  before the node's own install on ``sys.path``. The shipped models are files of the ``bnash``
  package. A user's plug-in module (``partner._target_=lazy_cook.LazyCook``) reaches the job through
  the driver's ``PYTHONPATH``: an entry inside the working folder becomes the same relative entry in
  the job; any other folder ships as a ``py_modules`` entry of its own. Ray uploads each package
  once (by content hash) and caches it on every node.
- **The human data**: the job *receives* it (:class:`DataBundle`). The cache is 1.2 MB of ``.npz``
  arrays and a manifest, read without unpickling: the driver packs its own cache once, and each
  node unpacks it, after checking its sha256, into a folder of its own, which the job's
  ``BNASH_DATA_DIR`` names. So every node reads the same bytes as the driver, with no internet
  access and no fetch per node.
- **The tracking account** (``MLFLOW_TRACKING_USERNAME``/``_PASSWORD``) goes in the task's
  arguments, never in ``runtime_env`` (which Ray shows in its task listings and logs).

:func:`node_versions` and :func:`check_versions` refuse a node whose bnash or Ray differs from the
driver's.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import io
import os
import secrets
import sys
import tarfile
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import bnash
from bnash.runtime.tracking_server import DB_URI_ENV, PASSWORD_ENV, USERNAME_ENV

DATA_ENV = "BNASH_DATA_DIR"
ATTEMPT_ENV = "BNASH_JOB_ATTEMPT"  # in a sweep job's process: which attempt of the job this is (1, 2, ...)
CHECKPOINT_KEY_ENV = "BNASH_CHECKPOINT_KEY"  # signs the checkpoints a sweep's training jobs share (hex)
# What jobs get in their task arguments and never in a runtime_env, which Ray lists: the tracking
# account, as MLflow's client reads it, and the checkpoint key.
SECRET_ENV = (USERNAME_ENV, PASSWORD_ENV, CHECKPOINT_KEY_ENV)
BNASH_PACKAGE = Path(bnash.__file__).resolve().parent
# Left out of every shipped folder, beside what .gitignore lists (Ray's own rule).
SHIP_EXCLUDES = ["**/__pycache__", "**/.mypy_cache", "**/.ruff_cache", "**/.pytest_cache", "**/.hypothesis", ".git",
                 "*.egg-info", "benchmarks/results", "docs"]  # the last two: figures and pages no job reads
_MANIFEST = "human_trials/v1/manifest.json"  # the cache's manifest, relative to a data_dir


_unpacked: dict[str, Path] = {}  # sha256 -> the folder this process unpacked it to
_shared: dict[str, Any] = {}  # in a Ray worker: the objects of shared_objects(), by object ref


class ShippingError(ValueError):
    """What a job needs cannot be shipped: a plug-in folder that does not exist, a node of another version."""


@dataclass(frozen=True)
class DataBundle:
    """The driver's human-data cache as one tar archive, and the sha256 it must match on the node."""

    archive: bytes
    sha256: str

    @classmethod
    def pack(cls, data_dir: str | Path) -> DataBundle | None:
        """The cache under ``data_dir`` (its manifest and arrays), or None if it holds none."""
        root = Path(data_dir).resolve()
        if not (root / _MANIFEST).is_file():
            return None
        buffer = io.BytesIO()
        with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
            for path in sorted((root / "human_trials").rglob("*")):
                if path.is_file() and path.suffix in (".json", ".npz"):
                    tar.add(path, arcname=str(path.relative_to(root)), recursive=False)
        archive = buffer.getvalue()
        return cls(archive, hashlib.sha256(archive).hexdigest())

    def unpack(self, parent: str | Path | None = None) -> Path:
        """Unpack into ``<parent>/bnash_data_<sha256 prefix>`` once per node (parent: the node's temp
        folder); returns that folder. Raises ShippingError if the archive does not match its sha256."""
        from filelock import FileLock

        target = Path(parent or tempfile.gettempdir()) / f"bnash_data_{self.sha256[:16]}"
        if _unpacked.get(self.sha256) == target and (target / _MANIFEST).is_file():  # checked here for an earlier job
            return target
        if hashlib.sha256(self.archive).hexdigest() != self.sha256:
            raise ShippingError("the human data shipped with this job does not match its sha256: refusing it")
        with FileLock(str(target) + ".lock"):
            if not (target / _MANIFEST).is_file():
                staging = Path(tempfile.mkdtemp(prefix=target.name + ".", dir=target.parent))
                with tarfile.open(fileobj=io.BytesIO(self.archive), mode="r:gz") as tar:
                    tar.extractall(staging, filter="data")  # no links, no paths out of staging
                staging.rename(target)
        _unpacked[self.sha256] = target
        return target


@dataclass(frozen=True)
class JobContext:
    """What a sweep job receives beside its config, in the task's arguments (so never in a listing).

    Attributes:
        secrets: environment variables to set in the job's process (the tracking account).
        data: the human data, when the driver has it and ships code.
        shipped: whether the code shipped: the job then runs in its copy of the driver's folder (else
            in the driver's folder itself, as on one machine).
    """

    secrets: dict[str, str] = field(default_factory=dict)
    data: DataBundle | None = None
    shipped: bool = False

    def __repr__(self) -> str:  # never the secrets' values
        return f"JobContext(secrets={sorted(self.secrets)}, data={self.data is not None}, shipped={self.shipped})"

    def apply(self) -> None:
        """In the job's process: set the secrets, and point ``BNASH_DATA_DIR`` at the unpacked data."""
        os.environ.update(self.secrets)
        if self.data is not None:
            os.environ[DATA_ENV] = str(self.data.unpack())


def shared_objects(refs: Sequence[Any]) -> list[Any]:
    """In a Ray worker: the objects behind ``refs``, fetched once per process.

    What every job of a sweep shares (Hydra's globals above all, 30 ms to unpickle) would otherwise
    be fetched and unpickled again for every job. The cache lives here, in a module the worker
    imports, because Ray sends the launcher's job function by value, with fresh globals each time.
    """
    import ray

    missing = [ref for ref in refs if ref.hex() not in _shared]
    if missing:
        if len(_shared) > 16:  # the objects of earlier sweeps this worker served
            _shared.clear()
        _shared.update(zip((ref.hex() for ref in missing), ray.get(list(missing)), strict=True))
    return [_shared[ref.hex()] for ref in refs]


def secrets_from_env(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    env = os.environ if environ is None else environ
    return {name: env[name] for name in SECRET_ENV if env.get(name)}


def sweep_secrets(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """What every job of a sweep receives in its task arguments: the tracking account, and the key
    that signs the checkpoints its training jobs share (this process's ``BNASH_CHECKPOINT_KEY``, else
    one made now, for this sweep alone)."""
    found = secrets_from_env(environ)
    found.setdefault(CHECKPOINT_KEY_ENV, secrets.token_hex(32))
    return found


def forwarded_env(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """This process's ``BNASH_*`` settings, which every job and Ray worker gets in its runtime_env
    (e.g. ``BNASH_DATA_DIR``): never a secret, nor a lab database's URI, which may hold a password."""
    env = os.environ if environ is None else environ
    return {k: v for k, v in env.items() if k.startswith("BNASH_") and k not in SECRET_ENV and k != DB_URI_ENV}


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def job_runtime_env(working_dir: str | Path, extra_py_modules: Sequence[str] = (),
                    env_vars: Mapping[str, str] | None = None, pythonpath: str | None = None) -> dict[str, Any]:
    """Ray's ``runtime_env`` that ships the code: ``working_dir``, the ``bnash`` package and the
    launcher plug-in (unless inside it already), the driver's ``PYTHONPATH`` entries and
    ``extra_py_modules``.

    Raises:
        ShippingError: naming a ``PYTHONPATH`` entry or module that does not exist.
    """
    work = Path(working_dir).resolve()
    if not work.is_dir():
        raise ShippingError(f"working_dir {work} is not a folder")
    py_modules: list[str] = []
    relative_path: list[str] = []
    for module in [BNASH_PACKAGE, *_plugin_dirs()]:
        if _inside(module.parent, work):  # importable from the job's copy of working_dir: no second upload
            relative_path.append(str(module.parent.relative_to(work)))  # "." for work itself
        else:
            py_modules.append(str(module))
    for entry in filter(None, (pythonpath if pythonpath is not None else os.environ.get("PYTHONPATH", "")).split(":")):
        folder = Path(entry).resolve()
        if not folder.is_dir():
            raise ShippingError(f"PYTHONPATH entry {entry!r} is not a folder: it cannot ship with the jobs")
        if _inside(folder, work):
            relative_path.append(str(folder.relative_to(work)))
        else:
            py_modules += [str(p) for p in sorted(folder.iterdir()) if _is_module(p)]
    for extra in extra_py_modules:
        path = Path(extra).resolve()
        if not path.exists():
            raise ShippingError(f"py_modules entry {extra!r} does not exist")
        py_modules.append(str(path))
    variables = dict(env_vars or {})
    if relative_path:
        # The job's process starts in the unpacked working_dir, where these relative entries resolve
        # (Ray puts working_dir itself first); absolute_sys_path() pins them once the job starts.
        variables["PYTHONPATH"] = ":".join(dict.fromkeys(relative_path))
    else:
        variables.pop("PYTHONPATH", None)  # a driver's absolute path means nothing on another node
    env: dict[str, Any] = {"working_dir": str(work), "excludes": list(SHIP_EXCLUDES), "env_vars": variables}
    if py_modules:
        env["py_modules"] = sorted(set(py_modules))
    return env


def absolute_sys_path() -> None:
    """Make this process's relative ``sys.path`` entries absolute, from its start folder: a job that
    changes folder must still import its shipped plug-ins."""
    sys.path[:] = [p if not p or os.path.isabs(p) else os.path.abspath(p) for p in sys.path]


def _is_module(path: Path) -> bool:
    return (path.is_dir() and (path / "__init__.py").is_file()) or (path.is_file() and path.suffix == ".py")


def _plugin_dirs() -> list[Path]:
    """The ``hydra_plugins`` folder that holds bnash's launcher (a namespace package: its folder ships)."""
    try:
        from hydra_plugins import bnash_ray_launcher
    except ImportError:
        return []
    return [Path(next(iter(bnash_ray_launcher.__path__))).resolve().parent]


def node_versions() -> dict[str, str]:
    """This process's installed bnash, Ray and Python versions (of the install, not the shipped code)."""
    def installed(name: str) -> str:
        try:
            return importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            return "not installed"

    return {"bnash": installed("bnash"), "ray": installed("ray"), "python": ".".join(map(str, sys.version_info[:2]))}


def check_versions(driver: Mapping[str, str], nodes: Mapping[str, Mapping[str, str]]) -> None:
    """Raise ShippingError naming the first node whose versions differ from the driver's, and both."""
    for node, versions in sorted(nodes.items()):
        different = [k for k in driver if versions.get(k) != driver[k]]
        if different:
            theirs = ", ".join(f"{k} {versions.get(k)}" for k in different)
            ours = ", ".join(f"{k} {driver[k]}" for k in different)
            raise ShippingError(f"node {node} has {theirs}, the driver {ours}: install the same pinned versions on"
                                " every node")
