"""A shared MLflow tracking server on PostgreSQL, for sweeps whose jobs run on several machines.

:class:`TrackingServer` starts, in this order:

1. **PostgreSQL** (Debian's ``postgresql`` package), unless ``db_uri`` names a database the lab
   already runs. bnash's own cluster lives in ``<state_dir>/postgres``: it listens on a Unix socket
   in a folder only its owner and root can open, and on no TCP port at all, so the database itself
   needs no password. PostgreSQL refuses to run as root: as root, its processes run as the
   ``postgres`` system user (``pg_user``).
2. **MLflow's server** with its basic-auth app (``--app-name basic-auth``) and proxied artifacts
   (``--serve-artifacts``): clients on any node log runs and artifacts over HTTP, and need no
   shared filesystem. The admin account is ``MLFLOW_TRACKING_USERNAME`` /
   ``MLFLOW_TRACKING_PASSWORD`` of this process, the variables every MLflow client reads, so the
   password lives in the environment only: never in a file in git, on a command line (``ps``) or in
   a log. It binds 127.0.0.1 unless told another host.

Secrets travel to the child processes by environment: the backend URI (which for a lab's database
may hold a password) as ``MLFLOW_BACKEND_STORE_URI``, the admin account as
``MLFLOW_AUTH_ADMIN_USERNAME``/``_PASSWORD``. The auth app's config file (``basic_auth.ini``,
mode 0600) holds the auth database's URI and the default permission, nothing secret for bnash's own
database.
"""

from __future__ import annotations

import contextlib
import os
import pwd
import secrets
import shutil
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path

USERNAME_ENV, PASSWORD_ENV = "MLFLOW_TRACKING_USERNAME", "MLFLOW_TRACKING_PASSWORD"
DB_URI_ENV = "BNASH_TRACKING_DB_URI"  # a lab's own PostgreSQL, kept off the command line
_DEBIAN_PG_ROOT = Path("/usr/lib/postgresql")  # Debian's versioned PostgreSQL binaries: <version>/bin
_DB_ROLE = "bnash"  # the superuser of bnash's own PostgreSQL cluster (initdb -U)
_TRACKING_DB, _AUTH_DB = "mlflow", "mlflow_auth"
_START_TIMEOUT_S = 240.0  # ~12 s on free cores; 70 s seen with training on both cores
_STOP_GRACE_S = 15.0
_AUTH_CACHE_TTL_S = 60  # how long a server worker trusts a checked password (see _auth_ini)
_MIN_PASSWORD_CHARS = 12  # MLflow's basic auth refuses a shorter admin password
# MLflow serves on uvicorn by default, its Flask app behind an ASGI-to-WSGI bridge. Under gunicorn's
# threaded workers the same Flask app answered 3-6 ms sooner per call here (create a run 12 ms, not
# 17; log 10 metrics 11, not 16; five calls 67, not 92: benchmarks/results/tracking_latency.md),
# and a sweep job makes four to five calls. What gunicorn does not serve is MLflow's FastAPI-only
# routes (GenAI tracing ingest and job execution), which bnash does not use.
_GUNICORN_THREADS = 4
# gunicorn restarts a worker that has not checked in for this long: its 30 s default is tight for a
# server sharing 2 cores with training.
_GUNICORN_TIMEOUT_S = 120
_HTTP_SERVERS = ("gunicorn", "uvicorn")
# MLflow 3's clients and server send usage telemetry to MLflow's own servers unless this is set: a
# research tool sends nothing anywhere it was not told to (and each event costs CPU on every call).
NO_TELEMETRY = {"MLFLOW_DISABLE_TELEMETRY": "true"}


class TrackingServerError(RuntimeError):
    """The tracking server cannot start: a missing credential, binary or folder, or a child that died."""


@dataclass(frozen=True)
class Credentials:
    """An MLflow account, read from the environment; the password is never part of a repr."""

    username: str
    password: str

    def __repr__(self) -> str:
        return f"Credentials(username={self.username!r}, password=<hidden>)"

    @classmethod
    def from_env(cls, what: str = "the tracking server") -> Credentials:
        username, password = os.environ.get(USERNAME_ENV, ""), os.environ.get(PASSWORD_ENV, "")
        if not username or not password:
            missing = [name for name, value in ((USERNAME_ENV, username), (PASSWORD_ENV, password)) if not value]
            raise TrackingServerError(f"{what} needs an account: set {' and '.join(missing)} in the environment"
                                      " (never in a config file)")
        return cls(username, password)


def mask_uri(uri: str) -> str:
    """``scheme://user:secret@host/db`` -> ``scheme://user:***@host/db``, for messages."""
    scheme, sep, rest = uri.partition("://")
    if not sep or "@" not in rest:
        return uri
    userinfo, at, host = rest.rpartition("@")
    user = userinfo.split(":", 1)[0]
    return f"{scheme}://{user}{':***' if ':' in userinfo else ''}{at}{host}"


def postgres_bin_dir(given: str | None = None) -> Path:
    """The folder of ``initdb`` and ``pg_ctl``: ``given``, else Debian's newest, else the PATH's."""
    if given:
        folder = Path(given)
    elif _DEBIAN_PG_ROOT.is_dir() and any(_DEBIAN_PG_ROOT.glob("*/bin/initdb")):
        folder = max(_DEBIAN_PG_ROOT.glob("*/bin/initdb"), key=lambda p: int(p.parent.parent.name)).parent
    else:
        found = shutil.which("initdb")
        folder = Path(found).resolve().parent if found else Path("")
    if not (folder / "initdb").is_file() or not (folder / "pg_ctl").is_file():
        raise TrackingServerError(f"PostgreSQL's initdb and pg_ctl are not in {folder or 'PATH'}: install Debian's"
                                  " postgresql package (apt-get install postgresql), give postgres_bin, or give"
                                  f" a database of your own in {DB_URI_ENV}")
    return folder


class LocalPostgres:
    """bnash's own PostgreSQL cluster in ``folder``: made on first use, started, stopped.

    It listens on a Unix socket in ``<folder>/run`` (mode 0700) and on no TCP port.
    """

    def __init__(self, folder: Path, bin_dir: Path, pg_user: str = "postgres") -> None:
        self.folder = folder.resolve()
        self.data = self.folder / "data"
        self.socket_dir = self.folder / "run"
        self.log = self.folder / "postgres.log"
        self.bin_dir = bin_dir
        # PostgreSQL will not run as root: drop to pg_user then (Debian's package makes `postgres`).
        self.run_as = pg_user if os.geteuid() == 0 else None

    def _command(self, args: list[str]) -> list[str]:
        return ["runuser", "-u", self.run_as, "--", *args] if self.run_as else args

    def _run(self, args: list[str]) -> None:
        done = subprocess.run(self._command(args), capture_output=True, text=True, cwd="/")
        if done.returncode != 0:
            raise TrackingServerError(f"{Path(args[0]).name} failed ({done.returncode}): "
                                      f"{(done.stderr or done.stdout).strip().splitlines()[-1:]} (log: {self.log})")

    def _own(self, path: Path) -> None:
        if self.run_as:
            entry = pwd.getpwnam(self.run_as)
            os.chown(path, entry.pw_uid, entry.pw_gid)

    def _check_reachable(self) -> None:
        """The server's user must be able to walk down to the folder (``/root`` is 0700, say)."""
        if not self.run_as:
            return
        try:
            entry = pwd.getpwnam(self.run_as)
        except KeyError as err:
            raise TrackingServerError(f"no system user {self.run_as!r} to run PostgreSQL as (it refuses root):"
                                      " install Debian's postgresql package, which makes it, or give pg_user") from err
        for parent in [*reversed(self.folder.parents)]:
            mode = parent.stat().st_mode
            if parent.stat().st_uid != entry.pw_uid and not mode & 0o001:
                raise TrackingServerError(f"state_dir {self.folder.parent}: PostgreSQL runs as {self.run_as!r}, who"
                                          f" cannot enter {parent} (mode {oct(mode & 0o777)}); give a state_dir"
                                          " it can reach, e.g. under /var/lib or /tmp")

    def start(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        self._check_reachable()
        self._own(self.folder)
        self.socket_dir.mkdir(mode=0o700, exist_ok=True)
        self._own(self.socket_dir)
        if not (self.data / "PG_VERSION").is_file():
            self._run([str(self.bin_dir / "initdb"), "-D", str(self.data), "-U", _DB_ROLE, "--auth-local=trust",
                       "--auth-host=reject", "-E", "UTF8", "--no-instructions"])
        options = f"-k {self.socket_dir} -c listen_addresses='' -c max_connections=200"
        self._run([str(self.bin_dir / "pg_ctl"), "-D", str(self.data), "-l", str(self.log), "-o", options,
                   "-w", "-t", "60", "start"])
        for database in (_TRACKING_DB, _AUTH_DB):
            self._ensure_database(database)

    def query(self, database: str, sql: str) -> str:
        """``sql``'s result in ``database``, unaligned (psql -tA), e.g. ``"1"``; "" if it failed."""
        psql = [str(self.bin_dir / "psql"), "-h", str(self.socket_dir), "-U", _DB_ROLE, "-d", database, "-tAc", sql]
        return subprocess.run(self._command(psql), capture_output=True, text=True, cwd="/").stdout.strip()

    def _ensure_database(self, name: str) -> None:
        if self.query("postgres", f"SELECT 1 FROM pg_database WHERE datname = '{name}'") != "1":
            psql = [str(self.bin_dir / "psql"), "-h", str(self.socket_dir), "-U", _DB_ROLE, "-d", "postgres", "-tAc"]
            self._run([*psql, f"CREATE DATABASE {name}"])

    def uri(self, database: str) -> str:
        return f"postgresql+psycopg2://{_DB_ROLE}@/{database}?host={self.socket_dir}"

    def stop(self) -> None:
        if (self.data / "postmaster.pid").is_file():
            with contextlib.suppress(TrackingServerError):
                self._run([str(self.bin_dir / "pg_ctl"), "-D", str(self.data), "-m", "fast", "-w", "stop"])


def _auth_ini(path: Path, database_uri: str, default_permission: str) -> None:
    """The basic-auth app's config file, written 0600: where it keeps users, and their default right."""
    text = "\n".join(["[mlflow]", f"default_permission = {default_permission}", f"database_uri = {database_uri}",
                      "authorization_function = mlflow.server.auth:authenticate_request_basic_auth",
                      "grant_default_workspace_access = false",
                      # Each request's password check is a PBKDF2 hash, hundreds of ms of CPU: cached for a
                      # minute per worker, a changed password may still open that worker for up to 60 s.
                      f"auth_cache_ttl_seconds = {_AUTH_CACHE_TTL_S}", ""])
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.chmod(path, 0o600)


def _last_line(log: Path) -> str:
    with contextlib.suppress(OSError):
        lines = [line for line in log.read_text(errors="replace").splitlines() if line.strip()]
        return lines[-1].strip() if lines else ""
    return ""


def wait_healthy(url: str, timeout_s: float, process: subprocess.Popen[bytes] | None = None,
                 log: Path | None = None) -> None:
    """Wait until ``url``/health answers; raise if ``process`` dies first or time runs out."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process is not None and process.poll() is not None:
            said = _last_line(log) if log is not None else ""
            raise TrackingServerError(f"the MLflow server exited with {process.returncode} before it answered"
                                      + (f": {said} (log: {log})" if said else ""))
        with contextlib.suppress(OSError, urllib.error.URLError), urllib.request.urlopen(f"{url}/health", timeout=2):
            return
        time.sleep(0.3)
    raise TrackingServerError(f"the MLflow server at {url} did not answer /health within {timeout_s:.0f} s")


@dataclass
class TrackingServer:
    """PostgreSQL plus MLflow's basic-auth server; :meth:`start` returns its URL, :meth:`stop` ends both.

    Args:
        state_dir: bnash's PostgreSQL cluster (``postgres/``), the artifacts (``artifacts/``), the
            auth app's config file and the server's log.
        host, port: where MLflow's server listens (127.0.0.1 unless told otherwise).
        db_uri: a PostgreSQL database the lab runs, for the runs; None: bnash's own in state_dir.
            The auth app keeps its users in a second database beside it (``<db>_auth``).
        workers: the server's worker processes.
        default_permission: what a signed-in user may do with others' experiments (MLflow's basic auth:
            READ, EDIT, MANAGE or NO_PERMISSIONS; ``bnash tracking serve``'s schema checks it).
        pg_user: the system user bnash's PostgreSQL runs as when this process is root.
        postgres_bin: the folder of initdb and pg_ctl; None: Debian's.
        netns: a network namespace to run MLflow's server in (``ip netns``; the tests' clusters);
            PostgreSQL answers on a Unix socket, which every namespace reaches.
        http_server: ``gunicorn`` (threaded workers, ``threads`` each), or ``uvicorn``, MLflow's
            default, which serves its FastAPI routes too.
        threads: request threads per gunicorn worker.
    """

    state_dir: Path
    host: str = "127.0.0.1"
    port: int = 5000
    db_uri: str | None = None
    workers: int = 2
    default_permission: str = "READ"
    pg_user: str = "postgres"
    postgres_bin: str | None = None
    netns: str | None = None
    http_server: str = "gunicorn"
    threads: int = _GUNICORN_THREADS

    def __post_init__(self) -> None:
        self.state_dir = Path(self.state_dir).resolve()
        self._postgres: LocalPostgres | None = None
        self._mlflow: subprocess.Popen[bytes] | None = None
        if self.http_server not in _HTTP_SERVERS:
            raise TrackingServerError(f"http_server {self.http_server!r} is not one of {', '.join(_HTTP_SERVERS)}")
        if self.db_uri is not None and not self.db_uri.startswith(("postgresql://", "postgresql+psycopg2://")):
            raise TrackingServerError(f"db_uri {mask_uri(self.db_uri)} is not a PostgreSQL URI (postgresql://...)")

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}"

    def _backend_uris(self) -> tuple[str, str]:
        if self.db_uri is not None:
            base, _, query = self.db_uri.partition("?")
            return self.db_uri, f"{base}_auth" + (f"?{query}" if query else "")
        self._postgres = LocalPostgres(self.state_dir / "postgres", postgres_bin_dir(self.postgres_bin), self.pg_user)
        self._postgres.start()
        return self._postgres.uri(_TRACKING_DB), self._postgres.uri(_AUTH_DB)

    def start(self, timeout_s: float = _START_TIMEOUT_S) -> str:
        """Start PostgreSQL (unless ``db_uri``) and the MLflow server; returns the server's URL."""
        account = Credentials.from_env()
        if len(account.password) < _MIN_PASSWORD_CHARS:  # MLflow's own rule, checked before anything starts
            raise TrackingServerError(f"{PASSWORD_ENV} is {len(account.password)} characters long: MLflow's basic auth"
                                      f" needs at least {_MIN_PASSWORD_CHARS}")
        self.state_dir.mkdir(parents=True, exist_ok=True)
        try:
            tracking_db, auth_db = self._backend_uris()
            auth_ini = self.state_dir / "basic_auth.ini"
            _auth_ini(auth_ini, auth_db, self.default_permission)
            env = {k: v for k, v in os.environ.items() if k not in (USERNAME_ENV, PASSWORD_ENV, DB_URI_ENV)}
            env |= {"MLFLOW_BACKEND_STORE_URI": tracking_db, "MLFLOW_AUTH_CONFIG_PATH": str(auth_ini),
                    "MLFLOW_AUTH_ADMIN_USERNAME": account.username, "MLFLOW_AUTH_ADMIN_PASSWORD": account.password,
                    "MLFLOW_FLASK_SERVER_SECRET_KEY": secrets.token_hex(32),
                    "MLFLOW_ENABLE_REMOTE_ASSISTANT": "false",  # no tool of the server host for remote users
                    # The server's job runner (GenAI evaluation jobs: four more processes) has no use here.
                    "MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false", **NO_TELEMETRY}
            mlflow_cli = Path(sys.executable).with_name("mlflow")
            command = ["ip", "netns", "exec", self.netns] if self.netns else []
            # gunicorn's bind is host:port as one string, so an IPv6 host needs its brackets there.
            host = f"[{self.host}]" if self.http_server == "gunicorn" and ":" in self.host else self.host
            command += [str(mlflow_cli), "server", "--app-name", "basic-auth", "--serve-artifacts",
                       "--artifacts-destination", str(self.state_dir / "artifacts"), "--host", host,
                       "--port", str(self.port), "--workers", str(self.workers)]
            if self.http_server == "gunicorn":
                command += ["--gunicorn-opts", f"--threads {self.threads} --timeout {_GUNICORN_TIMEOUT_S}"]
            log_path = self.state_dir / "mlflow_server.log"
            with open(log_path, "ab") as log:
                self._mlflow = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT,
                                                start_new_session=True, cwd=self.state_dir)
            wait_healthy(self.url, timeout_s, self._mlflow, log_path)
        except BaseException:
            self.stop()
            raise
        return self.url

    def query(self, sql: str) -> str:
        """``sql``'s result in bnash's own tracking database (psql -tA), for figures that would
        otherwise take a search of every run through the server; "" if it failed.

        Raises:
            TrackingServerError: the server runs on a lab's database (``db_uri``), not its own.
        """
        if self._postgres is None:
            raise TrackingServerError("query() reads bnash's own PostgreSQL only; this server runs on db_uri")
        return self._postgres.query(_TRACKING_DB, sql)

    def exited(self) -> bool:
        """Whether the MLflow server has exited since :meth:`start`."""
        return self._mlflow is None or self._mlflow.poll() is not None

    def stop(self) -> None:
        """Stop the MLflow server (its whole process group) and bnash's PostgreSQL."""
        if self._mlflow is not None and self._mlflow.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self._mlflow.pid, signal.SIGTERM)
            try:
                self._mlflow.wait(timeout=_STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self._mlflow.pid, signal.SIGKILL)
                self._mlflow.wait()
        self._mlflow = None
        if self._postgres is not None:
            self._postgres.stop()
            self._postgres = None

    def __enter__(self) -> TrackingServer:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
