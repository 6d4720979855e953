"""One live game of ``bnash play``: a person in one seat, an agent in the other, the simulator
state, and the game's journal. No web code here: the server (:mod:`bnash.play.server`) calls these
methods on its timer and sends what they return.

A tick, as the server drives it:

1. :meth:`LiveGame.advance` (event loop, microseconds): the person's last key press (STAY if
   none) and the agent's action, planned beforehand for this very state, make the joint action;
   the simulator steps and the step is journaled.
2. :meth:`LiveGame.frame` (frame thread): the new state drawn by ``bnash.env.render.rgb_frame``,
   as a PNG data URL, so the page shows exactly the frames of bnash's GIFs.
3. :meth:`LiveGame.think` (agent thread, off the tick's critical path): the agent observes the
   joint action, then plans its action for the new state. It has the whole tick to do so; the
   server measures how long it takes.

The order (act on the state, observe the joint action, step) is that of
``bnash.evaluate.rollout.play_episodes``, so an agent plays here as it does in evaluation.
"""

from __future__ import annotations

import base64
import io
import time
import uuid
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from PIL import Image

from bnash.bayes_nash.agent import BayesNashAgent
from bnash.env import constants as C
from bnash.env.dynamics import step
from bnash.env.layouts import Layout
from bnash.env.render import rgb_frame
from bnash.env.state import TIMESTEP, BatchState, start_state
from bnash.play.recording import JournalWriter
from bnash.policies.base import Policy

PNG_COMPRESS_LEVEL: Final = 1  # ~1.5 ms for a 320x256 frame, ~5 KB; higher levels cost more than they save
SEAT_COLOURS: Final = ("blue", "green")  # bnash.env.render.PLAYER_RGB: player 0 blue, player 1 green


@dataclass
class TickTiming:
    """What the server measured of one tick, in milliseconds."""

    lateness_ms: float  # when the tick's state went out, after its scheduled time
    agent_ms: float | None = None  # wall-clock of the agent's observe + act for this state
    agent_cpu_ms: float | None = None  # the same in the agent thread's CPU time (excludes waiting for a core)


def agent_view(agent: Policy) -> dict[str, Any]:
    """What the agent thinks, for the page: the belief over types, the type it plans with, and the
    number of equilibria and Pareto-optimal ones in its last game; ``{"kind": "policy"}`` for an
    agent without a belief."""
    if not isinstance(agent, BayesNashAgent) or not agent._games:
        return {"kind": "policy", "name": agent.name}
    record = agent._games[0]  # one game per agent here; its per-decision lists are the live figures
    belief = agent.beliefs()[0]
    return {
        "kind": "bayes_nash",
        "types": agent.type_names,
        "belief": [round(float(b), 4) for b in belief],
        "chosen": int(record.chosen_types[-1]) if record.chosen_types else int(np.argmax(belief)),
        "num_equilibria": int(record.num_equilibria[-1]) if record.num_equilibria else None,
        "num_pareto": int(record.num_pareto[-1]) if record.num_pareto else None,
        "decisions": record.decisions,
        "fallbacks": record.fallbacks,
    }


@dataclass
class LiveGame:
    """One game. ``advance`` runs on the event loop; ``begin``, ``think`` and ``frame`` in threads,
    never two of them at once for the same game (the server awaits each before the next tick).

    Attributes:
        layout, agent, human_seat, horizon_steps, tick_ms: the game's settings.
        agent_spec: the agent's config as recorded with the trial.
        participant: the participant id the page gave (``workerid_num``), -1 if none.
        journal: where the steps go as they happen (None: not recorded).
    """

    layout: Layout
    agent: Policy
    agent_spec: dict[str, Any]
    human_seat: int
    horizon_steps: int
    tick_ms: int
    rng: np.random.Generator
    participant: int = -1
    tile_px: int = 64
    journal: JournalWriter | None = None
    uid: str = field(default_factory=lambda: time.strftime("%Y%m%d-%H%M%S-") + uuid.uuid4().hex[:8])
    state: BatchState = field(init=False)
    score: int = 0
    last_joint: tuple[int, int] | None = None
    ignored_messages: int = 0
    _pressed: int | None = None
    _robot_action: int = C.STAY
    _previous: BatchState | None = None
    _last_frame_key: bytes | None = None
    _timing: TickTiming | None = None

    def __post_init__(self) -> None:
        if self.human_seat not in (0, 1):
            raise ValueError(f"human_seat must be 0 or 1, got {self.human_seat}")
        self.state = start_state(self.layout)
        self.agent_seat = 1 - self.human_seat
        self.started_unix_ms = int(time.time() * 1000)

    @property
    def t(self) -> int:
        return int(self.state.timestep[0])

    @property
    def timing(self) -> TickTiming | None:
        """How long the agent took to plan the action it plays next."""
        return self._timing

    @property
    def done(self) -> bool:
        return self.t >= self.horizon_steps

    def header(self) -> dict[str, Any]:
        """The journal's header: everything needed to read the steps back."""
        return {
            "uid": self.uid, "layout": self.layout.name, "layout_rows": list(self.layout.rows),
            "human_seat": self.human_seat, "agent": self.agent_spec, "tick_ms": self.tick_ms,
            "horizon_steps": self.horizon_steps, "participant": self.participant,
            "started_unix_ms": self.started_unix_ms,
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(self.started_unix_ms / 1000)),
        }

    # --- input ---
    def press(self, action: int) -> None:
        """The person's key press: it becomes their action at the next tick (the last press wins)."""
        if not 0 <= action < C.NUM_ACTIONS:
            raise ValueError(f"action must be in 0..{C.NUM_ACTIONS - 1}, got {action}")
        self._pressed = action

    # --- the tick ---
    def begin(self) -> None:
        """Reset the agent and plan its first action (thread)."""
        self.agent.reset()
        self._think_timed(None)

    def advance(self, lateness_ms: float) -> None:
        """Step the game with the person's press (STAY if none) and the agent's planned action."""
        pressed, self._pressed = self._pressed, None
        human = C.STAY if pressed is None else pressed
        joint = [0, 0]
        joint[self.human_seat], joint[self.agent_seat] = human, self._robot_action
        before = self.state
        result = step(before, np.array([joint]))
        self.state, self._previous = result.state, before
        self.score += int(result.sparse_reward.sum())
        self.last_joint = (joint[0], joint[1])
        if self.journal is not None:
            timing = self._timing
            view = agent_view(self.agent)
            self.journal.step({
                "t": int(before.timestep[0]), "state": before.data[0].tolist(), "joint_action": joint,
                "next_state": self.state.data[0].tolist(), "sparse_reward": result.sparse_reward[0].tolist(),
                "shaped_reward": result.shaped_reward[0].tolist(), "unix_ms": int(time.time() * 1000),
                "human_pressed": pressed is not None, "lateness_ms": round(lateness_ms, 3),
                "agent_ms": None if timing is None or timing.agent_ms is None else round(timing.agent_ms, 3),
                "belief": view.get("belief"),
            })

    def think(self) -> None:
        """The agent observes the last joint action and plans for the new state (thread)."""
        self._think_timed(self.last_joint)

    def _think_timed(self, joint: tuple[int, int] | None) -> None:
        wall, cpu = time.perf_counter(), time.thread_time()
        if joint is not None and self._previous is not None:
            self.agent.observe(self._previous, np.array([joint]), self.agent_seat)
        if not self.done:
            self._robot_action = int(self.agent.act(self.state, self.agent_seat, self.rng)[0])
        self._timing = TickTiming(0.0, (time.perf_counter() - wall) * 1e3, (time.thread_time() - cpu) * 1e3)

    def frame(self) -> str | None:
        """The state as a PNG data URL, or None if it looks as the last frame did (thread)."""
        row = self.state.data[0].copy()
        row[TIMESTEP] = 0  # the picture does not show the clock
        key = row.tobytes()
        if key == self._last_frame_key:
            return None
        self._last_frame_key = key
        buffer = io.BytesIO()
        Image.fromarray(rgb_frame(self.state, 0, self.tile_px)).save(buffer, format="PNG", compress_level=PNG_COMPRESS_LEVEL)
        return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")

    # --- what the page gets ---
    def state_message(self, frame: str | None, lateness_ms: float) -> dict[str, Any]:
        return {
            "type": "state", "t": self.t, "horizon_steps": self.horizon_steps, "score": self.score,
            "time_left_s": round((self.horizon_steps - self.t) * self.tick_ms / 1000.0, 2), "frame": frame,
            "row": self.state.data[0].tolist(), "joint_action": list(self.last_joint) if self.last_joint else None,
            "lateness_ms": round(lateness_ms, 2), "ignored_messages": self.ignored_messages,
        }

    def agent_message(self) -> dict[str, Any]:
        timing = self._timing
        return {"type": "agent", "t": self.t, **agent_view(self.agent),
                "agent_ms": None if timing is None else round(timing.agent_ms or 0.0, 3),
                "agent_cpu_ms": None if timing is None else round(timing.agent_cpu_ms or 0.0, 3)}

    def public_view(self) -> dict[str, Any]:
        """The game as ``/api/games`` lists it: who plays, where everyone is, the score."""
        s = self.state.to_dict(0)
        players = [{"position": list(p["position"]), "orientation": list(p["orientation"]), "held_object": p["held_object"]}
                   for p in s["players"]]
        return {"uid": self.uid, "participant": self.participant, "t": self.t, "score": self.score,
                "human_seat": self.human_seat, "players": players, "agent": self.agent_spec.get("name")}
