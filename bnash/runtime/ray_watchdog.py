"""The watchdog of a local Ray session: when its driver dies, every process of the session dies too.

Ray ties its daemons to the driver only in part: after a SIGKILL of the driver, the dashboard and
runtime-env agents (and with them whatever they spawned) were measured alive a minute later, and
``prctl(PR_SET_PDEATHSIG)`` does not survive Ray's spawn chain. So :func:`bnash.runtime.ray_session.
start_local_ray` starts this small process (standard library only) in a session of its own, with
the read end of a pipe whose write end only the driver holds, and marks the session's processes
with an environment variable, ``BNASH_RAY_OWNER=<token>``, that all of them inherit.

The watchdog waits until the pipe closes (the driver exited, however it died, or shut Ray down)
or the driver's pid is gone, then ends the session: SIGTERM, then SIGKILL after a grace period. The
session is every process marked with the token and every process it saw below a marked one while
the driver lived (Ray's agents rename themselves with ``setproctitle``, which can wipe the
environment that ``/proc`` shows, so the mark alone misses them). The token is new for every
session, so no other process is touched: neither another Ray session on the same machine nor
another child of the driver.

Usage (by ``start_local_ray`` only): ``python -m bnash.runtime.ray_watchdog TOKEN DRIVER_PID``.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import sys
import time
from pathlib import Path

from bnash.runtime import procfs

OWNER_ENV = "BNASH_RAY_OWNER"  # the variable that marks a process as part of one local Ray session
POLL_S = 0.5  # how often the driver's pid is checked while the pipe stays open
GRACE_S = 3.0  # SIGTERM, then SIGKILL after this many seconds
ROUNDS = 4  # scans after the first: processes spawned while the session goes down are caught too


def _processes() -> dict[int, tuple[int, str]]:
    """``{pid: (parent pid, start time)}`` of every live process."""
    return {pid: (int(f[procfs.PPID]), f[procfs.START_TIME]) for pid, f in procfs.live_processes().items()}


def _below(roots: set[int], table: dict[int, tuple[int, str]]) -> set[int]:
    """The pids of ``table`` that descend from one of ``roots``."""
    return procfs.descendants(roots, {pid: parent for pid, (parent, _) in table.items()})


def _marked(pids: set[int], token: str) -> set[int]:
    """Those of ``pids`` whose environment holds the session's token."""
    marker = f"{OWNER_ENV}={token}".encode()
    found = set()
    for pid in pids:
        try:
            if marker in Path(f"/proc/{pid}/environ").read_bytes().split(b"\0"):
                found.add(pid)
        except OSError:  # gone meanwhile, or not ours to read
            continue
    return found


def session_processes(token: str, exclude: set[int], seen: dict[int, str] | None = None) -> dict[int, str]:
    """``{pid: start time}`` of the live processes of the session: those marked with ``token``, those
    of ``seen`` that still run (same pid and start time), and their descendants."""
    table = _processes()
    members = {pid for pid, started in (seen or {}).items() if pid in table and table[pid][1] == started}
    members |= _marked(set(table) - members, token)
    members |= _below(members, table)
    return {pid: table[pid][1] for pid in members - exclude}


def end_session(token: str, exclude: set[int], seen: dict[int, str] | None = None, grace_s: float = GRACE_S) -> int:
    """SIGTERM every process of the session, SIGKILL those left after ``grace_s``; repeated so that
    processes spawned meanwhile go too. Returns how many processes were signalled."""
    signalled: set[int] = set()
    for _ in range(1 + ROUNDS):
        targets = session_processes(token, exclude, seen)
        if not targets:
            break
        for pid in targets:
            _signal(pid, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        while time.monotonic() < deadline and any(procfs.start_time(p) == s for p, s in targets.items()):
            time.sleep(0.1)
        for pid, started in targets.items():
            if procfs.start_time(pid) == started:  # the same process, not a new one with a reused pid
                _signal(pid, signal.SIGKILL)
        signalled |= set(targets)
        time.sleep(0.2)
    return len(signalled)


def _signal(pid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.kill(pid, sig)


def watch(token: str, driver_pid: int) -> None:
    """Wait for the end of the driver (or of its session), then end the session's processes."""
    driver_started = procfs.start_time(driver_pid)
    pipe = sys.stdin.fileno()
    me = os.getpid()
    seen: dict[int, str] = {}  # the session's processes seen so far, by pid and start time
    while True:
        ready, _, _ = select.select([pipe], [], [], POLL_S)
        if ready and not os.read(pipe, 4096):
            break  # the driver closed the pipe: it exited, or shut its Ray down
        if driver_started is None or procfs.start_time(driver_pid) != driver_started:
            break  # the driver is gone, even if some process it forked still holds the pipe
        table = _processes()
        ray_processes = _marked(_below({driver_pid}, table) - {me}, token)
        seen.update({pid: table[pid][1] for pid in ray_processes | _below(ray_processes, table)})
    end_session(token, exclude={me, driver_pid}, seen=seen)


def main(argv: list[str]) -> None:
    token, driver_pid = argv[0], int(argv[1])
    # A terminal hang-up or Ctrl-C reaches the driver's group, not this session: ignore them here
    # anyway, so that the cleanup runs to its end.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    watch(token, driver_pid)


if __name__ == "__main__":
    main(sys.argv[1:])
