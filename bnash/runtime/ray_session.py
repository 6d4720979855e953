"""Starting and stopping Ray: a local instance on a few cores, or an existing cluster by address.

A local instance (:func:`start_local_ray`) is private to this machine and to this process:

- **Loopback only.** Ray has no authentication, and by default its GCS, raylet, object manager,
  workers and agents listen on every interface. Ray's C++ servers listen on 127.0.0.1 only when
  the node's IP is 127.0.0.1, and ``ray.init(_node_ip_address="127.0.0.1")`` alone does not give
  that on Linux: Ray replaces a loopback address by the machine's outward one
  (``services.resolve_ip_for_localhost``) unless it runs in its single-machine mode, the one it uses
  on macOS and Windows. That mode is switched on for the ``ray.init`` call only, and the result is
  checked: the node's IP must come out as 127.0.0.1. The dashboard stays off.
- **Tied to the driver.** A watchdog process (:mod:`bnash.runtime.ray_watchdog`) ends every process
  of the session once the driver is gone, however it died (a SIGKILL included).

A cluster (``cfg.address``) binds where its ``ray start`` said: see ``launchers/README.md``. A
one-machine cluster on loopback (``HEAD_IP=127.0.0.1 launchers/cluster/start_head.sh``) is joined
at ``127.0.0.1:PORT`` in the same single-machine mode.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from typing import IO, Any

import ray

from bnash.config import RayConfig
from bnash.runtime.provenance import COMMIT_ENV, git_commit
from bnash.runtime.ray_watchdog import OWNER_ENV
from bnash.runtime.shipping import forwarded_env

LOOPBACK = "127.0.0.1"
_WATCHDOG_EXIT_S = 15.0  # the watchdog's own grace periods, with room to spare


class RaySessionError(RuntimeError):
    """A local Ray session could not start as bnash requires (e.g. not on loopback)."""


@dataclass
class LocalRay:
    """A running local Ray session and its watchdog; :meth:`stop` shuts both down."""

    token: str
    watchdog: subprocess.Popen[bytes]

    def stop(self) -> None:
        try:
            ray.shutdown()
        finally:
            pipe: IO[bytes] | None = self.watchdog.stdin
            if pipe is not None:
                pipe.close()  # tells the watchdog to end whatever of the session is left
            try:
                self.watchdog.wait(timeout=_WATCHDOG_EXIT_S)
            except subprocess.TimeoutExpired:
                self.watchdog.kill()


@contextlib.contextmanager
def _single_machine_mode() -> Iterator[None]:
    """Ray's single-machine mode, in which a loopback node IP stays loopback (see the module doc)."""
    from ray._private import ray_constants

    previous = ray_constants.ENABLE_RAY_CLUSTER
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = previous


def start_local_ray(num_cpus: int | None, temp_dir: str | None = None, **init_kwargs: Any) -> LocalRay:
    """Start a fresh local Ray (``address="local"``) on 127.0.0.1 only, watched on behalf of this
    process. ``init_kwargs`` go to ``ray.init`` (``runtime_env``, ``log_to_driver``, ...)."""
    token = uuid.uuid4().hex
    env = {k: v for k, v in os.environ.items() if k != OWNER_ENV}
    watchdog = subprocess.Popen(  # in a session of its own: a kill of the driver's group spares it
        [sys.executable, "-m", "bnash.runtime.ray_watchdog", token, str(os.getpid())],
        stdin=subprocess.PIPE, env=env, start_new_session=True,
    )
    session = LocalRay(token, watchdog)
    runtime_env = dict(init_kwargs.pop("runtime_env", None) or {})
    runtime_env["env_vars"] = {**runtime_env.get("env_vars", {}), OWNER_ENV: token}
    kwargs: dict[str, Any] = {
        "address": "local",  # always a fresh instance, never whatever $RAY_ADDRESS or `ray start` points at
        "num_cpus": num_cpus,
        "include_dashboard": False,
        "_node_ip_address": LOOPBACK,
        "runtime_env": runtime_env,
        **init_kwargs,
    }
    if temp_dir is not None:
        kwargs["_temp_dir"] = os.path.abspath(os.path.expanduser(temp_dir))
    outer = os.environ.get(OWNER_ENV)  # set when this process belongs to another session itself
    os.environ[OWNER_ENV] = token  # every daemon Ray spawns now inherits it, and the workers from them
    try:
        with _single_machine_mode():
            ray.init(**kwargs)
        node_ip = ray.util.get_node_ip_address()
        if node_ip != LOOPBACK:
            raise RaySessionError(f"the local Ray came up on {node_ip}, not {LOOPBACK}: refusing to run on it")
    except BaseException:
        session.stop()
        raise
    finally:
        if outer is None:
            os.environ.pop(OWNER_ENV, None)
        else:
            os.environ[OWNER_ENV] = outer
    return session


_MAX_SOCKET_PATH = 107  # bytes of a Unix socket path (sun_path), which Ray's raylet and plasma store use
_SOCKET_SUFFIX = len("/session_2026-01-01_00-00-00_000000_1234567/sockets/plasma_store")


def check_ray_config(cfg: RayConfig, key: str = "ray") -> None:
    """Raise ValueError naming a bad Ray setting and what is allowed, before Ray starts."""
    if cfg.address is not None and not cfg.address.strip():
        raise ValueError(f"{key}.address is empty: give HEAD_IP:6379, auto, or null for a local Ray")
    if cfg.address is None and cfg.num_cpus is not None and cfg.num_cpus < 1:
        raise ValueError(f"{key}.num_cpus must be at least 1 (or null: all of the machine's), got {cfg.num_cpus}")
    if cfg.address is None and cfg.temp_dir is not None:
        room = _MAX_SOCKET_PATH - _SOCKET_SUFFIX
        path = os.path.abspath(os.path.expanduser(cfg.temp_dir))
        if len(path.encode()) > room:
            raise ValueError(f"{key}.temp_dir {path!r} is {len(path.encode())} bytes long; Ray puts Unix sockets under"
                             f" it, whose paths must stay within {_MAX_SOCKET_PATH} bytes: give one of at most {room}")


TOKEN_PATH_ENV = "RAY_AUTH_TOKEN_PATH"  # Ray's own: the token file of a cluster with token authentication


def token_location() -> str:
    """Where Ray looks for this driver's token: ``RAY_AUTH_TOKEN_PATH``, else ``~/.ray/auth_token``."""
    return os.environ.get(TOKEN_PATH_ENV) or os.path.expanduser("~/.ray/auth_token")


def connect_ray(address: str, **init_kwargs: Any) -> None:
    """``ray.init(address=...)``; a loopback address is kept loopback (see the module doc).

    Raises:
        RaySessionError: in one line, when the cluster refuses this driver's token or it has none.
    """
    from ray.exceptions import AuthenticationError

    host = address.rsplit(":", 1)[0].strip("[]")
    loopback = host in ("localhost", "::1") or host.startswith("127.")
    try:
        with _single_machine_mode() if loopback else contextlib.nullcontext():
            ray.init(address=address, **init_kwargs)
    except AuthenticationError as err:
        ray.shutdown()
        refused = "InvalidAuthToken" in str(err) or "incorrect" in str(err)
        why = "refused this driver's Ray token: it does not match the head's" if refused else \
            "uses token authentication, and this driver has no token"
        raise RaySessionError(f"the Ray cluster at {address} {why}; the token file is expected at {token_location()}"
                              f" (a 0600 copy of the head's; {TOKEN_PATH_ENV} moves it)") from None


@contextlib.contextmanager
def ray_session(cfg: RayConfig, torch_threads: int = 1) -> Iterator[None]:
    """``ray.init`` as ``cfg`` says, shut down afterwards (unless Ray was already running).

    Workers inherit ``OMP_NUM_THREADS``/``MKL_NUM_THREADS`` so torch in every actor keeps to
    ``torch_threads`` threads: Ray, torch and the tests share the same few cores.
    """
    if ray.is_initialized():
        yield
        return
    env_vars = {"OMP_NUM_THREADS": str(torch_threads), "MKL_NUM_THREADS": str(torch_threads)}
    # BNASH_* settings of this process (e.g. BNASH_DATA_DIR) hold in every worker, and so does its
    # PYTHONPATH, so that a user's partner module (partner._target_=...) imports in the workers too.
    env_vars |= forwarded_env() | ({"PYTHONPATH": os.environ["PYTHONPATH"]} if "PYTHONPATH" in os.environ else {})
    runtime_env: dict[str, Any] = {"env_vars": env_vars}
    if cfg.address is not None:
        from bnash.runtime.shipping import job_runtime_env

        # Another node has none of this machine's files: the code and plug-ins travel with the tasks
        # (and the commit they are, which their copy, without .git, cannot tell).
        runtime_env = job_runtime_env(os.getcwd(), env_vars=env_vars | {COMMIT_ENV: git_commit()})
        connect_ray(cfg.address, include_dashboard=False, runtime_env=runtime_env, log_to_driver=True)
        try:
            yield
        finally:
            ray.shutdown()
        return
    local = start_local_ray(cfg.num_cpus, cfg.temp_dir, runtime_env=runtime_env, log_to_driver=True)
    try:
        yield
    finally:
        local.stop()
