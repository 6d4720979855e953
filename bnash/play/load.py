"""A game server under load, as its clients saw it: the tick figures of games played at once, and the
CPU its process tree used meanwhile.

``benchmarks/play_load.py`` (``bnash play``) and ``benchmarks/study_load.py`` (``bnash study run``)
measure with these, so their figures mean the same:

- **tick lateness**: how long after its scheduled time each tick's state went out (the server
  sends it with every state, :class:`~bnash.play.client.RemoteGame`'s ``lateness_ms``). A game's
  first state is left out: it goes out before the game's timer starts.
- **overruns**: ticks more than a whole tick late (the server then moves its schedule on).
- **waited for the agent**: ticks that waited for an agent's plan that overran the tick before.
- **client interval jitter**: ``|interval - tick|`` between consecutive states as the clients got them.
- **agent time**: the agent's observe + act per tick, wall-clock and CPU (the first plan, which
  also loads the models, left out).
- **CPU**: the server's process tree (its loop, agent workers and recorder) in cores, and the
  machine's 1-minute load average (the mean of its values at the start and the end).
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from typing import Any, Final

import numpy as np

from bnash.play.client import RemoteGame
from bnash.play.latency import percentile_summary
from bnash.runtime.procfs import tree_cpu_s

JITTER_TARGET_MS: Final = 20.0  # the tick lateness the load targets keep the 95th percentile under
DIGITS: Final = 2  # decimals of the figures, in ms


def tick_figures(games: Sequence[RemoteGame], tick_ms: float) -> dict[str, Any]:
    """The tick figures of ``games`` played at once (module docstring); ``ticks`` is 0 if none ticked."""
    late = [x for g in games for x in g.lateness_ms[1:]]
    waited = [x for g in games for x in g.agent_late[1:]]
    jitter = np.concatenate([g.interval_jitter_ms(tick_ms) for g in games]) if games else np.zeros(0)
    agent = [x for g in games for x in g.agent_ms[1:]]
    agent_cpu = [x for g in games for x in g.agent_cpu_ms[1:]]
    finished = sum(1 for g in games if g.end is not None and g.end["ended"] == "finished")
    late_arr = np.asarray(late, dtype=np.float64)
    return {
        "games": len(games), "finished": finished, "ticks": len(late),
        "lateness_ms": percentile_summary(late, digits=DIGITS),
        "share_late_over_20ms": round(float(np.mean(late_arr > JITTER_TARGET_MS)), 4) if late else 0.0,
        "overruns": int(np.sum(late_arr > tick_ms)),
        "share_waited_for_agent": round(float(np.mean(waited)), 4) if waited else 0.0,
        "client_interval_jitter_ms": percentile_summary(jitter, digits=DIGITS),
        "agent_ms": percentile_summary(agent, digits=DIGITS), "agent_cpu_ms": percentile_summary(agent_cpu, digits=DIGITS),
    }


class CpuMeter:
    """The cores a process tree used and the machine's load average, from construction to :meth:`figures`."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.cpu_s, self.wall_s, self.load = tree_cpu_s(pid), time.monotonic(), os.getloadavg()[0]

    def figures(self) -> dict[str, float]:
        """``server_cores_used`` (CPU seconds over wall seconds) and ``load_average`` since construction."""
        cores = (tree_cpu_s(self.pid) - self.cpu_s) / max(time.monotonic() - self.wall_s, 1e-9)
        return {"server_cores_used": round(cores, 3), "load_average": round((self.load + os.getloadavg()[0]) / 2, 2)}
