"""A Python player for a ``bnash play`` server: a policy presses the keys a person would.

The benchmarks and tests play real games through the real server with it: one websocket per game,
the same messages the page sends. The policy sees each state as the server sends it, and its
action goes out at once, as a key press (STAY is sent as no press at all, as on the page).
:func:`server_process` runs the real ``bnash play`` command in a process of its own.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import aiohttp
import numpy as np

from bnash.env import constants as C
from bnash.env.layouts import parse_grid
from bnash.env.state import BatchState
from bnash.policies.base import Policy


@dataclass
class RemoteGame:
    """What a client saw of one game.

    Attributes:
        end: the server's ``end`` message (score, steps, how it ended, the play game id), or None
            if the client left first.
        lateness_ms: the server's lateness of every tick, as sent with each state.
        agent_late: whether each tick waited for an agent's plan that overran the tick before.
        arrival_s: when each state arrived (monotonic clock, seconds).
        agent_ms, agent_cpu_ms: the agent's compute for each state, wall-clock and CPU.
        beliefs: the agent's belief after each state (Bayes-Nash partners).
        presses: ``(t, action)`` of every key press sent.
    """

    hello: dict[str, Any]
    end: dict[str, Any] | None = None
    lateness_ms: list[float] = field(default_factory=list)
    agent_late: list[bool] = field(default_factory=list)
    arrival_s: list[float] = field(default_factory=list)
    agent_ms: list[float] = field(default_factory=list)
    agent_cpu_ms: list[float] = field(default_factory=list)
    beliefs: list[list[float]] = field(default_factory=list)
    presses: list[tuple[int, int]] = field(default_factory=list)

    def interval_jitter_ms(self, tick_ms: float) -> np.ndarray:
        """``|interval - tick|`` between consecutive states as the client received them."""
        gaps = np.diff(np.asarray(self.arrival_s)) * 1e3
        return np.abs(gaps - tick_ms)


async def play_remote(
    ws_url: str,
    player: Policy,
    rng: np.random.Generator,
    participant: int | None = None,
    leave_after_steps: int | None = None,
    session: aiohttp.ClientSession | None = None,
    headers: dict[str, str] | None = None,
) -> RemoteGame:
    """Play one game at ``ws_url`` (``ws://host:port/ws``) with ``player`` as the person.

    ``leave_after_steps`` closes the connection after that many states, as a closed tab would.
    ``headers`` go with the websocket's handshake, e.g. ``Authorization: Bearer <secret>``.
    """
    own = session is None
    session = session or aiohttp.ClientSession()
    try:
        async with session.ws_connect(ws_url, heartbeat=5.0, headers=headers) as ws:
            hello = await ws.receive_json()
            layout = parse_grid(hello["layout"]["rows"], hello["layout"]["name"])
            seat = int(hello["human_seat"])
            game = RemoteGame(hello)
            player.reset()
            await ws.send_json({"type": "start", "participant": participant})
            previous: BatchState | None = None
            states = 0
            async for msg in ws:
                if msg.type != aiohttp.WSMsgType.TEXT:
                    break
                data = json.loads(msg.data)
                if data["type"] == "state":
                    game.arrival_s.append(time.monotonic())
                    game.lateness_ms.append(float(data["lateness_ms"]))
                    game.agent_late.append(bool(data.get("agent_late")))
                    state = BatchState(layout, np.array([data["row"]], dtype=np.int32))
                    if previous is not None and data["joint_action"] is not None:
                        player.observe(previous, np.array([data["joint_action"]]), seat)
                    previous, states = state, states + 1
                    if leave_after_steps is not None and states > leave_after_steps:
                        break
                    if data["t"] < data["horizon_steps"]:
                        action = int(player.act(state, seat, rng)[0])
                        if action != C.STAY:
                            game.presses.append((int(data["t"]), action))
                            await ws.send_json({"type": "action", "action": C.ACTION_NAMES[action]})
                elif data["type"] == "agent":
                    if data.get("agent_ms") is not None:
                        game.agent_ms.append(float(data["agent_ms"]))
                        game.agent_cpu_ms.append(float(data["agent_cpu_ms"]))
                    if data.get("belief") is not None:
                        game.beliefs.append(data["belief"])
                elif data["type"] == "end":
                    game.end = data
                    break
                elif data["type"] == "error":
                    raise RuntimeError(f"bnash play server: {data['message']}")
            return game
    finally:
        if own:
            await session.close()


def play_remote_games(ws_url: str, players: list[Policy], seed: int = 0, **kwargs: Any) -> list[RemoteGame]:
    """Play one game per player at once (each its own websocket), and wait for all of them."""

    async def run() -> list[RemoteGame]:
        async with aiohttp.ClientSession() as session:
            rngs = [np.random.default_rng([seed, i]) for i in range(len(players))]
            return list(await asyncio.gather(*(play_remote(ws_url, p, r, session=session, **kwargs)
                                               for p, r in zip(players, rngs, strict=True))))

    return asyncio.run(run())


@contextlib.contextmanager
def server_process(overrides: list[str], log_path: Path, startup_s: float = 180.0,
                   nice: int = 0, env: dict[str, str] | None = None,
                   command: tuple[str, ...] = ("play",)) -> Iterator[tuple[str, int]]:
    """Run ``bnash play port=0 <overrides>`` (or another serving ``command``, e.g. ``("study", "run")``)
    in its own process, its output in ``log_path``; yield its URL and pid once it serves, and stop it
    with SIGINT on exit (every live game is recorded) unless it has stopped already.

    ``nice`` (negative needs root) puts the server ahead of the machine's other jobs: it gets a
    session of its own, and so a scheduler autogroup of its own where the kernel has them, whose
    niceness is set too (with autogroups a process's own niceness only ranks it within its group).
    ``env`` is added to this process's environment for the server (e.g. ``BNASH_PLAY_SECRET``).
    """

    def prioritise() -> None:
        os.nice(nice)
        with contextlib.suppress(OSError):
            Path("/proc/self/autogroup").write_text(str(nice))

    log_path.parent.mkdir(parents=True, exist_ok=True)
    with log_path.open("wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", "bnash.cli", *command, "port=0", *overrides], stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=bool(nice),
                                preexec_fn=prioritise if nice else None, env={**os.environ, **(env or {})})
    try:
        end = time.monotonic() + startup_s
        while True:
            found = re.search(r"serving (http://[\d.]+:\d+/)", log_path.read_text())
            if found:
                break
            if proc.poll() is not None or time.monotonic() > end:
                raise RuntimeError(f"bnash {' '.join(command)} did not start (exit code {proc.poll()}):\n"
                                   f"{log_path.read_text()}")
            time.sleep(0.1)
        yield found.group(1), proc.pid
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
