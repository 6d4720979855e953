"""A Python player for a ``bnash play`` server: a policy presses the keys a person would.

The benchmarks and tests play real games through the real server with it: one websocket per game,
the same messages the page sends. The policy sees each state as the server sends it, and its
action goes out at once, as a key press (STAY is sent as no press at all, as on the page).
"""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass, field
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
        arrival_s: when each state arrived (monotonic clock, seconds).
        agent_ms, agent_cpu_ms: the agent's compute for each state, wall-clock and CPU.
        beliefs: the agent's belief after each state (Bayes-Nash partners).
        presses: ``(t, action)`` of every key press sent.
    """

    hello: dict[str, Any]
    end: dict[str, Any] | None = None
    lateness_ms: list[float] = field(default_factory=list)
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
) -> RemoteGame:
    """Play one game at ``ws_url`` (``ws://host:port/ws``) with ``player`` as the person.

    ``leave_after_steps`` closes the connection after that many states, as a closed tab would.
    """
    own = session is None
    session = session or aiohttp.ClientSession()
    try:
        async with session.ws_connect(ws_url, heartbeat=5.0) as ws:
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
