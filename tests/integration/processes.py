"""Process helpers for the fault-injection tests: a driver's process tree, what is still alive of it,
and the sockets it listens on. Everything is found from a pid the test started itself, never by
name, so other Ray sessions on the machine are left alone."""

from __future__ import annotations

import ipaddress
import re
import subprocess
import time
from pathlib import Path

from bnash.runtime import procfs


def descendants(root: int) -> dict[int, str]:
    """``{pid: start time}`` of every live process below ``root`` (the start time tells a process
    from a later one that reuses its pid)."""
    table = procfs.live_processes()
    below = procfs.descendants({root}, {pid: int(f[procfs.PPID]) for pid, f in table.items()})
    return {pid: table[pid][procfs.START_TIME] for pid in below if pid in table}


def alive(processes: dict[int, str]) -> list[int]:
    """The pids of ``processes`` that still run (zombies count as gone)."""
    return [pid for pid, started in processes.items() if procfs.start_time(pid) == started]


def seconds_until_gone(processes: dict[int, str], start: float, timeout_s: float) -> float:
    """Wait until none of ``processes`` runs; seconds since ``start`` (inf after ``timeout_s``)."""
    while alive(processes):
        if time.monotonic() - start > timeout_s:
            return float("inf")
        time.sleep(0.1)
    return time.monotonic() - start


def listening_sockets(pids: set[int]) -> list[tuple[str, str]]:
    """``(local address, ss line)`` of every TCP or UDP socket on which one of ``pids`` listens."""
    out = subprocess.run(["ss", "-H", "-l", "-t", "-u", "-n", "-p"], capture_output=True, text=True, check=True).stdout
    found = []
    for line in out.splitlines():
        owners = {int(p) for p in re.findall(r"pid=(\d+)", line)}
        if owners & pids:
            found.append((line.split()[4], line))
    return found


def is_loopback(address: str) -> bool:
    """Whether an ``ss`` local address (``127.0.0.1:80``, ``[::ffff:127.0.0.1]:80``, ``*:80``, ...)
    is reachable only from this machine."""
    host = address.rsplit(":", 1)[0].strip("[]").split("%")[0]
    if host in ("*", "0.0.0.0", "::"):
        return False
    ip = ipaddress.ip_address(host)
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


def describe(pids: list[int]) -> str:
    """What the processes ``pids`` are, for an assertion message."""
    lines = []
    for pid in pids:
        cmd = procfs.cmdline(pid)[:150]
        try:
            marked = b"BNASH_RAY_OWNER=" in Path(f"/proc/{pid}/environ").read_bytes()
        except OSError:
            continue
        lines.append(f"{pid} ({'marked' if marked else 'not marked'}): {cmd}")
    return "\n".join(lines)
