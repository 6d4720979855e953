"""Which process owns a run: the tags that name it, and whether it still runs.

A process killed without warning (SIGKILL, a crash of the machine) leaves its run RUNNING, and the
tracking store alone cannot tell it from a live one. So while a run is open it carries its owner as
tags: the host, the pid, and the boot id with the process's start time, since a pid is reused and a
start time counts from boot. Any process on that host can then tell whether the owner still runs;
:func:`bnash.tracking.heal` asks here before it ends a run. Standard library only, ``/proc`` read
through :mod:`bnash.runtime.procfs`.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping
from pathlib import Path

from bnash.runtime import procfs

OWNER_HOST_TAG = "bnash.owner_host"  # the machine of the process that holds the run open
OWNER_PID_TAG = "bnash.owner_pid"  # its pid
OWNER_ID_TAG = "bnash.owner_id"  # boot id and start time of that process: a reused pid is not the owner


def _start_time(pid: int) -> str | None:
    """The start time of process ``pid`` in clock ticks since boot; None if it is gone or a zombie;
    "?" where there is no ``/proc`` (not Linux), if the pid exists at all."""
    if Path("/proc/self/stat").exists():
        return procfs.start_time(pid)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except PermissionError:
        pass
    return "?"


def owner_tags() -> dict[str, str]:
    """The tags that name this process as the owner of a run."""
    pid = os.getpid()
    return {OWNER_HOST_TAG: socket.gethostname(), OWNER_PID_TAG: str(pid),
            OWNER_ID_TAG: f"{procfs.boot_id()}:{_start_time(pid)}"}


def owner_alive(tags: Mapping[str, str]) -> bool | None:
    """Whether the owner a run's tags name still runs; None when this process cannot tell (no owner
    tags, as written by older bnash versions, or an owner on another host)."""
    host, pid, owner_id = tags.get(OWNER_HOST_TAG), tags.get(OWNER_PID_TAG), tags.get(OWNER_ID_TAG)
    if host is None or pid is None or owner_id is None or not pid.isdigit():
        return None
    if host != socket.gethostname():
        return None
    boot, _, started = owner_id.partition(":")
    if boot != procfs.boot_id():
        return False  # the machine has restarted since
    now = _start_time(int(pid))
    return now is not None and (now == started or "?" in (now, started))
