"""Reading Linux's ``/proc``: one process's ``stat`` fields, the table of every live process, the CPU
time of a process tree, and the boot id.

Standard library only: the Ray watchdog (:mod:`bnash.runtime.ray_watchdog`) runs it in a bare
``python -m`` process, and the benchmarks measure process trees with it.

``stat`` is ``pid (comm) state ppid ...``; the command name may hold spaces and parentheses, so the
fields are those after the *last* ``)``. The indices below count from ``state`` (field 3 of
``proc_pid_stat(5)``) as 0.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

STATE, PPID, UTIME, STIME, START_TIME = 0, 1, 11, 12, 19  # stat fields 3, 4, 14, 15 and 22 of proc_pid_stat(5)
GONE_STATES = ("Z", "X")  # a zombie or a dead process: it runs no more


def stat_fields(pid: int | str) -> list[str] | None:
    """The ``stat`` fields of ``pid`` after its command name, or None if it is gone (or unreadable)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def start_time(pid: int) -> str | None:
    """The start time of ``pid`` (clock ticks since boot), None if it is gone or a zombie: with the
    pid it tells a process from a later one that reuses the pid."""
    fields = stat_fields(pid)
    return None if fields is None or fields[STATE] in GONE_STATES else fields[START_TIME]


def boot_id() -> str:
    """This boot's id (``/proc/sys/kernel/random/boot_id``, new at every boot), "" if there is none: a
    start time counts from boot, so a pid and its start time name one process within one boot only."""
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return ""


def live_processes() -> dict[int, list[str]]:
    """``{pid: stat fields}`` of every live process (zombies left out)."""
    table = {}
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            fields = stat_fields(entry.name)
            if fields is not None and fields[STATE] not in GONE_STATES:
                table[int(entry.name)] = fields
    return table


def cmdline(pid: int) -> str:
    """The command line of ``pid``, its arguments joined by spaces; "" if it is gone (or unreadable)."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def descendants(roots: set[int], parents: Mapping[int, int]) -> set[int]:
    """The pids of ``parents`` (``{pid: parent pid}``, a snapshot) that descend from one of ``roots``."""
    children: dict[int, list[int]] = {}
    for pid, parent in parents.items():
        children.setdefault(parent, []).append(pid)
    found: set[int] = set()
    todo = list(roots)
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def with_descendants(roots: set[int]) -> set[int]:
    """``roots`` and every live process below them."""
    return set(roots) | descendants(roots, {pid: int(f[PPID]) for pid, f in live_processes().items()})


def tree_cpu_s(root: int) -> float:
    """CPU seconds (user + system) of ``root`` and every live process below it (0.0 if it is gone)."""
    table = live_processes()
    tree = {root} | descendants({root}, {pid: int(f[PPID]) for pid, f in table.items()})
    ticks = sum(int(table[pid][UTIME]) + int(table[pid][STIME]) for pid in tree if pid in table)
    return ticks / os.sysconf("SC_CLK_TCK")
