"""``bnash tracking serve`` as a lab starts it: a real process, PostgreSQL and MLflow's basic-auth server.

Needs Debian's PostgreSQL (CI installs it); elsewhere the module is skipped, saying why.
"""

from __future__ import annotations

import base64
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from bnash.runtime.tracking_server import PASSWORD_ENV, USERNAME_ENV, TrackingServerError, postgres_bin_dir

pytestmark = pytest.mark.slow

try:
    postgres_bin_dir()
except TrackingServerError as missing:
    pytest.skip(f"PostgreSQL is not installed here ({missing})", allow_module_level=True)

BNASH = Path(sys.executable).with_name("bnash")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _status(url: str, auth: tuple[str, str] | None) -> int:
    request = urllib.request.Request(url)
    if auth is not None:
        request.add_header("Authorization", "Basic " + base64.b64encode(":".join(auth).encode()).decode())
    try:
        with urllib.request.urlopen(request, timeout=10) as answer:
            return int(answer.status)
    except urllib.error.HTTPError as err:
        return int(err.code)


def test_tracking_serve_serves_with_credentials_refuses_without_and_stops_on_sigterm() -> None:
    # Not pytest's tmp_path: PostgreSQL runs as its own user when the tests run as root, and must reach it.
    state = Path("/tmp") / f"bnash_serve_{secrets.token_hex(4)}"
    port, user, password = _free_port(), "lab-admin", "pw-" + secrets.token_hex(12)
    env = {**os.environ, USERNAME_ENV: user, PASSWORD_ENV: password}
    server = subprocess.Popen([str(BNASH), "tracking", "serve", f"state_dir={state}", f"port={port}", "workers=1",
                               f"hydra.run.dir={state / 'hydra'}"], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        assert server.stdout is not None
        lines = []
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            line = server.stdout.readline()
            if not line:
                break
            lines.append(line)
            if line.startswith("bnash tracking server at"):
                break
        assert lines and lines[-1].startswith(f"bnash tracking server at http://127.0.0.1:{port}"), "".join(lines)
        assert password not in "".join(lines)  # the password is never printed
        api = f"http://127.0.0.1:{port}/api/2.0/mlflow/experiments/search?max_results=1"
        assert _status(api, (user, password)) == 200
        assert _status(api, None) == 401 and _status(api, (user, "wrong-" + password)) == 401
        server.send_signal(signal.SIGTERM)
        assert server.wait(timeout=60) == 0
        with pytest.raises(OSError):  # nothing listens on the port any more
            socket.create_connection(("127.0.0.1", port), timeout=2).close()
    finally:
        if server.poll() is None:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait()
        shutil.rmtree(state, ignore_errors=True)
