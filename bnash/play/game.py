"""One live game of ``bnash play``: the simulator state, the person's key press, the agent's
planned action, the frame and the journal. No web code here: the server (:mod:`bnash.play.server`)
calls these methods on its timer and sends what they return.

A tick, as the server drives it:

1. :meth:`LiveGame.advance` (microseconds): the person's last key press (STAY if none) and the
   agent's action, planned beforehand for this very state, make the joint action; the simulator
   steps and the step is journaled.
2. :meth:`LiveGame.frame`: the new state drawn by ``bnash.env.render.rgb_frame``, as a PNG data
   URL, so the page shows exactly the frames of bnash's GIFs (about 2 ms, and none when nothing
   visible changed).
3. The agent (an :class:`AgentSeat`, in a worker process of its own) observes the joint action,
   then plans its action for the new state, off the tick's critical path: it has the whole tick.
   :meth:`LiveGame.apply` takes the plan.

The order (act on the state, observe the joint action, step) is that of
``bnash.episodes.play_episodes``, so an agent plays here as it does in evaluation.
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

from bnash.bayes_nash.agent import BayesNashAgent, Planning, act_together
from bnash.env import constants as C
from bnash.env.dynamics import step
from bnash.env.layouts import Layout
from bnash.env.render import rgb_frame
from bnash.env.state import TIMESTEP, BatchState, start_state
from bnash.play.recording import JournalWriter
from bnash.policies.base import Policy

PNG_COMPRESS_LEVEL: Final = 1  # ~1.5 ms for a 320x256 frame, ~5 KB; higher levels cost more than they save
SEAT_COLOURS: Final = ("blue", "green")  # bnash.env.render.PLAYER_RGB: player 0 blue, player 1 green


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


@dataclass(frozen=True)
class Plan:
    """The agent's next action and what it thought, with how long it took (milliseconds)."""

    action: int
    view: dict[str, Any]
    agent_ms: float  # wall-clock of observe + act
    agent_cpu_ms: float  # the same in CPU time (the rest was waiting for a core)


class AgentSeat:
    """An agent in one seat of one game, with its own random generator."""

    def __init__(self, agent: Policy, seat: int, horizon_steps: int, rng: np.random.Generator) -> None:
        self.agent, self.seat, self.horizon_steps, self.rng = agent, seat, horizon_steps, rng

    def begin(self, state: BatchState) -> Plan:
        self.agent.reset()
        return self.plan(None, None, state)

    def plan(self, previous: BatchState | None, joint: np.ndarray | None, state: BatchState) -> Plan:
        """Observe ``joint`` ``(1, 2)`` taken from ``previous``, then act on ``state`` (STAY once
        the game is over)."""
        return plan_together([self], [(previous, joint, state)])[0]


PlanRequest = tuple[BatchState | None, np.ndarray | None, BatchState]  # AgentSeat.plan's (previous, joint, state)


def plan_together(seats: list[AgentSeat], requests: list[PlanRequest]) -> list[Plan]:
    """:meth:`AgentSeat.plan` for several live games at once: every game observes its joint action,
    then the batched Bayes-Nash agents among them act in one
    :func:`~bnash.bayes_nash.agent.act_together` call (one planner call for sibling agents in the
    same seat), the other agents one by one. Each game draws from its own streams, so each plays
    as it would alone. Every plan reports the whole call's time, which is what each game waited."""
    wall, cpu = time.perf_counter(), time.process_time()
    actions = [C.STAY] * len(seats)
    together: list[tuple[int, BayesNashAgent]] = []
    for i, (seat, (previous, joint, state)) in enumerate(zip(seats, requests, strict=True)):
        if previous is not None and joint is not None:
            seat.agent.observe(previous, joint, seat.seat)
        if int(state.timestep[0]) >= seat.horizon_steps:
            continue
        agent = seat.agent
        if isinstance(agent, BayesNashAgent) and agent.settings.planning == Planning.batched:
            together.append((i, agent))
        else:
            actions[i] = int(agent.act(state, seat.seat, seat.rng)[0])
    if together:
        planned = act_together([agent for _, agent in together], [requests[i][2] for i, _ in together],
                               [seats[i].seat for i, _ in together], [seats[i].rng for i, _ in together])
        for (i, _), action in zip(together, planned, strict=True):
            actions[i] = int(action[0])
    agent_ms, agent_cpu_ms = (time.perf_counter() - wall) * 1e3, (time.process_time() - cpu) * 1e3
    return [Plan(a, agent_view(seat.agent), agent_ms, agent_cpu_ms) for a, seat in zip(actions, seats, strict=True)]


@dataclass
class LiveGame:
    """One game, driven by one task of the server (never two methods at once).

    Attributes:
        layout, human_seat, horizon_steps, tick_ms: the game's settings.
        agent_spec: the agent's config, recorded with the trial.
        participant: the participant id the page gave (``workerid_num``), -1 if none.
        journal: where the steps go as they happen (None: not recorded).
    """

    layout: Layout
    agent_spec: dict[str, Any]
    human_seat: int
    horizon_steps: int
    tick_ms: int
    participant: int = -1
    tile_px: int = 64
    journal: JournalWriter | None = None
    uid: str = field(default_factory=lambda: time.strftime("%Y%m%d-%H%M%S-") + uuid.uuid4().hex[:8])
    state: BatchState = field(init=False)
    previous: BatchState | None = field(init=False, default=None)
    score: int = 0
    last_joint: tuple[int, int] | None = None
    ignored_messages: int = 0
    plan: Plan | None = None
    _pressed: int | None = None
    _last_frame_key: bytes | None = None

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
    def apply(self, plan: Plan) -> None:
        """The agent's plan for the current state: its action at the next tick."""
        self.plan = plan

    def advance(self, lateness_ms: float) -> None:
        """Step the game with the person's press (STAY if none) and the agent's planned action."""
        pressed, self._pressed = self._pressed, None
        human = C.STAY if pressed is None else pressed
        robot = C.STAY if self.plan is None else self.plan.action
        joint = [0, 0]
        joint[self.human_seat], joint[self.agent_seat] = human, robot
        before = self.state
        result = step(before, np.array([joint]))
        self.state, self.previous = result.state, before
        self.score += int(result.sparse_reward.sum())
        self.last_joint = (joint[0], joint[1])
        if self.journal is not None:
            plan = self.plan
            self.journal.step({
                "t": int(before.timestep[0]), "state": before.data[0].tolist(), "joint_action": joint,
                "next_state": self.state.data[0].tolist(), "sparse_reward": result.sparse_reward[0].tolist(),
                "shaped_reward": result.shaped_reward[0].tolist(), "unix_ms": int(time.time() * 1000),
                "human_pressed": pressed is not None, "lateness_ms": round(lateness_ms, 3),
                "agent_ms": None if plan is None else round(plan.agent_ms, 3),
                "belief": None if plan is None else plan.view.get("belief"),
            })

    def frame(self) -> str | None:
        """The state as a PNG data URL, or None if it looks as the last frame did."""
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
    def state_message(self, frame: str | None, lateness_ms: float, agent_late: bool = False) -> dict[str, Any]:
        """``agent_late``: the tick waited for the agent's plan, which took longer than a tick."""
        return {
            "type": "state", "t": self.t, "horizon_steps": self.horizon_steps, "score": self.score,
            "time_left_s": round((self.horizon_steps - self.t) * self.tick_ms / 1000.0, 2), "frame": frame,
            "row": self.state.data[0].tolist(), "joint_action": list(self.last_joint) if self.last_joint else None,
            "lateness_ms": round(lateness_ms, 2), "agent_late": agent_late, "ignored_messages": self.ignored_messages,
        }

    def agent_message(self) -> dict[str, Any]:
        plan = self.plan
        if plan is None:
            return {"type": "agent", "t": self.t, "kind": "policy", "agent_ms": None, "agent_cpu_ms": None}
        return {"type": "agent", "t": self.t, **plan.view, "agent_ms": round(plan.agent_ms, 3),
                "agent_cpu_ms": round(plan.agent_cpu_ms, 3)}

    def public_view(self) -> dict[str, Any]:
        """The game as ``/api/games`` lists it: who plays, where everyone is, the score."""
        s = self.state.to_dict(0)
        players = [{"position": list(p["position"]), "orientation": list(p["orientation"]), "held_object": p["held_object"]}
                   for p in s["players"]]
        return {"uid": self.uid, "participant": self.participant, "t": self.t, "score": self.score,
                "human_seat": self.human_seat, "players": players, "agent": self.agent_spec.get("name")}


def play_locally(game: LiveGame, seat: AgentSeat, human: Policy, rng: np.random.Generator) -> None:
    """Play ``game`` to its end in this process, without timer or server: ``human`` presses the
    keys, ``seat`` plans between steps (tests, and recording games offline)."""
    game.apply(seat.begin(game.state))
    human.reset()
    while not game.done:
        action = int(human.act(game.state, game.human_seat, rng)[0])
        if action != C.STAY:
            game.press(action)
        game.advance(lateness_ms=0.0)
        assert game.previous is not None and game.last_joint is not None
        human.observe(game.previous, np.array([game.last_joint]), game.human_seat)
        game.apply(seat.plan(game.previous, np.array([game.last_joint]), game.state))


def warm_up(layout: Layout, tile_px: int = 64) -> None:
    """Step, journal-free, and draw one game once, so that the first tick of the first game does not
    load the simulator's compiled kernels or the frame's font (about 0.7 s measured here)."""
    game = LiveGame(layout, {}, human_seat=0, horizon_steps=1, tick_ms=150, tile_px=tile_px)
    game.advance(lateness_ms=0.0)
    game.frame()
