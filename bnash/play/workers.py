"""The server's worker processes: the agents plan in them, and finished games are recorded by one.

Why processes and not threads: on a shared 2-core machine the OS preempts a thread that is
planning while it holds the GIL, and the server's event loop then waits for that thread to run
again before its next tick: measured here, ticks went late by hundreds of milliseconds. In
processes of their own the agents never stall the timer, and two of them use both cores.

Each game's agent lives in one worker for the whole game (its belief is state); the Bayes-Nash
agents of one worker share their type policies, and the plans the worker finds waiting together
are made in one batched call. Requests go down a pipe and replies come back in order; the event
loop reads them when the pipe is readable, so no thread waits on a worker. The workers are forked
before the server starts any thread, so they start with the code the server has loaded
(``bnash play`` serves after 7 s here, 14 s with ``spawn``), and build their agents from
:class:`AgentBuild`, one torch thread each. A server may play several agents: the pool takes a
mapping of builds by name (``bnash play`` has one; ``bnash study run`` one per condition, layout and
the practice partner), and each game names the build its agent comes from.
"""

from __future__ import annotations

import asyncio
import gc
import multiprocessing
import multiprocessing.connection
import traceback
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from bnash.bayes_nash.agent import BayesNashAgent
from bnash.config import PlayerConfig
from bnash.env.layouts import Layout, load_layout
from bnash.env.state import BatchState
from bnash.play.game import AgentSeat, Plan, plan_together
from bnash.players import build_player
from bnash.policies.base import Policy


class WorkerError(RuntimeError):
    """A worker failed a request; the message holds its traceback."""


@dataclass(frozen=True)
class AgentBuild:
    """How a worker builds a game's agent: the agent's config and where its models are."""

    player: PlayerConfig
    models_root: str | None
    layout: str
    model_seed: int
    horizon_steps: int

    def make(self) -> Policy:
        return build_player(self.player, self.layout, self.model_seed, self.models_root, self.horizon_steps)


def _serve(conn: multiprocessing.connection.Connection, builds: Mapping[str, AgentBuild],
           server_ends: list[multiprocessing.connection.Connection]) -> None:
    """A worker's loop until the pipe closes: it takes every request waiting, makes the plans among
    them together (:func:`_plan_waiting`), handles the rest one by one, and replies to each in order."""
    import signal

    import torch

    for end in server_ends:
        end.close()  # forked copies of the server's pipe ends: the worker must see EOF when the server goes
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the server's: it ends the games, then the workers

    torch.set_num_threads(1)
    worker = _WorkerGames(builds)
    while True:
        try:
            requests = [conn.recv()]
            while conn.poll():  # every request already waiting: their plans are made together
                requests.append(conn.recv())
        except EOFError:
            return
        planned = _plan_waiting(requests, worker.seats, worker.game_layouts)
        for i, (kind, key, payload) in enumerate(requests):
            if i in planned:
                conn.send(planned[i])
                continue
            conn.send(_handle(kind, key, payload, worker))


class _AgentMaker:
    """Builds a worker's agents: the first from its :class:`AgentBuild`, the next Bayes-Nash ones as
    its siblings (:meth:`~bnash.bayes_nash.agent.BayesNashAgent.sibling`), sharing its type
    policies, so that one planner call serves every game the worker plans at once."""

    def __init__(self, build: AgentBuild) -> None:
        self.build = build
        self.first: Policy | None = None

    def make(self) -> Policy:
        if isinstance(self.first, BayesNashAgent):
            return self.first.sibling()
        agent = self.build.make()
        self.first = self.first or agent
        return agent


class _WorkerGames:
    """A worker's live games (their agents' seats and layouts, by game uid), and an agent maker per
    build: Bayes-Nash siblings share type policies only within one build."""

    def __init__(self, builds: Mapping[str, AgentBuild]) -> None:
        self.builds = dict(builds)
        self.layouts = {name: load_layout(b.layout) for name, b in self.builds.items()}
        self.makers = {name: _AgentMaker(b) for name, b in self.builds.items()}
        self.seats: dict[str, AgentSeat] = {}
        self.game_layouts: dict[str, Layout] = {}

    def new(self, uid: str, seat: int, seed: int, build: str) -> None:
        if build not in self.builds:
            raise ValueError(f"unknown agent build {build!r}; this server has {', '.join(self.builds)}")
        self.seats[uid] = AgentSeat(self.makers[build].make(), seat, self.builds[build].horizon_steps,
                                    np.random.default_rng(seed))
        self.game_layouts[uid] = self.layouts[build]

    def state(self, uid: str, row: list[int]) -> BatchState:
        return BatchState(self.game_layouts[uid], np.array([row], dtype=np.int32))

    def end(self, uid: str) -> None:
        self.seats.pop(uid, None)
        self.game_layouts.pop(uid, None)


def _plan_waiting(requests: list[tuple[str, str, Any]], seats: Mapping[str, AgentSeat],
                  layout: Layout | Mapping[str, Layout]) -> dict[int, tuple[str, Any]]:
    """The replies to the ``plan`` requests among ``requests`` that come before any other kind (so
    no game is planned before a request it was sent after), for distinct games, planned together
    (:func:`bnash.play.game.plan_together`); the rest are left to :func:`_handle`, in order.
    ``layout``: every game's, or each game's by its key."""
    index: list[int] = []
    for i, (kind, key, _) in enumerate(requests):
        if kind != "plan" or key not in seats or any(requests[j][1] == key for j in index):
            break
        index.append(i)
    if len(index) < 2:
        return {}  # one plan: _handle makes it, as before
    def state(key: str, row: list[int]) -> BatchState:
        return BatchState(layout if isinstance(layout, Layout) else layout[key], np.array([row], dtype=np.int32))

    try:
        plans = plan_together([seats[requests[i][1]] for i in index],
                              [(state(requests[i][1], requests[i][2][0]), np.array([requests[i][2][1]]),
                                state(requests[i][1], requests[i][2][2])) for i in index])
    except Exception:
        failure = traceback.format_exc()  # the games may have observed already: none is planned again
        return {i: ("error", failure) for i in index}
    return {i: ("ok", plan) for i, plan in zip(index, plans, strict=True)}


def _handle(kind: str, key: str, payload: Any, worker: _WorkerGames) -> tuple[str, Any]:
    """One request's reply: ``("ok", value)`` or ``("error", traceback)``."""
    from bnash.play.recording import finalize_journal, recover_journals

    try:
        if kind == "new":
            seat, seed, build = payload
            worker.new(key, seat, seed, build)
            reply: Any = None
        elif kind == "begin":
            reply = worker.seats[key].begin(worker.state(key, payload))
        elif kind == "plan":
            previous, joint, row = payload
            reply = worker.seats[key].plan(worker.state(key, previous), np.array([joint]), worker.state(key, row))
        elif kind == "end":
            worker.end(key)
            reply = None
        elif kind == "finalize":
            data_dir, path = payload
            reply = finalize_journal(data_dir, Path(path))
        elif kind == "recover":
            reply = recover_journals(payload)
        elif kind == "warm_up":
            for name, build in worker.builds.items():
                _warm_up(build, worker.layouts[name])
            gc.collect()
            gc.freeze()  # the loaded code and models leave the collector's reach: no plan stalls on a full collection
            reply = None
        elif kind == "ping":
            reply = "pong"
        else:
            raise ValueError(f"unknown request {kind!r}")
        return ("ok", reply)
    except Exception:
        return ("error", traceback.format_exc())


def _warm_up(build: AgentBuild, layout: Layout) -> None:
    """Plan, observe and plan again once with a throwaway agent, so that the first tick of the first
    game does not pay for loading code and compiling kernels (about a second)."""
    from bnash.env.state import start_state

    state = start_state(layout)
    seat = AgentSeat(build.make(), 1, build.horizon_steps, np.random.default_rng(0))
    first = seat.begin(state)
    seat.plan(state, np.array([[4, first.action]]), state)


class Worker:
    """One worker process and the replies it owes, oldest first."""

    _server_ends: ClassVar[list[multiprocessing.connection.Connection]] = []  # every worker's pipe end in the server

    def __init__(self, builds: Mapping[str, AgentBuild], name: str) -> None:
        ctx = multiprocessing.get_context("fork")
        self._conn, child = ctx.Pipe()
        Worker._server_ends.append(self._conn)
        self.process = ctx.Process(target=_serve, args=(child, builds, list(Worker._server_ends)), name=name, daemon=True)
        self.process.start()
        child.close()
        self._waiting: deque[asyncio.Future[Any]] = deque()
        self._loop: asyncio.AbstractEventLoop | None = None

    def _readable(self) -> None:
        # Replies are small (well under the pipe's atomic write size): a readable pipe holds a whole one.
        while self._conn.poll():
            try:
                status, value = self._conn.recv()
            except EOFError:
                self._fail(WorkerError(f"worker {self.process.name} exited (code {self.process.exitcode})"))
                return
            future = self._waiting.popleft()
            if not future.done():
                if status == "ok":
                    future.set_result(value)
                else:
                    future.set_exception(WorkerError(value))

    def _fail(self, err: Exception) -> None:
        assert self._loop is not None
        self._loop.remove_reader(self._conn.fileno())
        while self._waiting:
            future = self._waiting.popleft()
            if not future.done():
                future.set_exception(err)

    async def call(self, kind: str, key: str = "", payload: Any = None) -> Any:
        """Send one request and wait for its reply."""
        loop = asyncio.get_running_loop()
        if self._loop is None:
            self._loop = loop
            loop.add_reader(self._conn.fileno(), self._readable)
        if not self.process.is_alive():
            raise WorkerError(f"worker {self.process.name} is not running (exit code {self.process.exitcode})")
        future: asyncio.Future[Any] = loop.create_future()
        self._waiting.append(future)
        self._conn.send((kind, key, payload))
        return await future

    def close(self) -> None:
        """Close the pipe: the worker's recv ends with EOFError and it returns (see :meth:`join`)."""
        if self._conn.closed:
            return
        if self._loop is not None:
            self._loop.remove_reader(self._conn.fileno())
        self._conn.close()
        if self._conn in Worker._server_ends:
            Worker._server_ends.remove(self._conn)

    def join(self) -> None:
        self.process.join(timeout=10)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=5)


class WorkerPool:
    """``agent_processes`` workers for the agents, each game placed on the least busy, and one more
    that records finished games (so that writing a trial never delays a tick). ``builds``: the
    agents the server plays, by name; every worker can build each of them."""

    def __init__(self, builds: Mapping[str, AgentBuild], agent_processes: int) -> None:
        if not builds:
            raise ValueError("a worker pool needs at least one agent build")
        self.builds = dict(builds)
        self.agents = [Worker(self.builds, f"bnash-play-agent-{i}") for i in range(agent_processes)]
        self.recorder = Worker(self.builds, "bnash-play-recorder")
        self._games: dict[str, Worker] = {}

    async def ready(self) -> None:
        """Wait until every worker has started; the agent workers warm up their agents' code first."""
        await asyncio.gather(*(w.call("warm_up") for w in self.agents), self.recorder.call("ping"))

    async def new_game(self, uid: str, seat: int, seed: int, row: list[int], build: str) -> Plan:
        """Build the game's agent from ``builds[build]`` in the worker with the fewest games and plan
        its first action."""
        counts = {id(w): 0 for w in self.agents}
        for w in self._games.values():
            counts[id(w)] += 1
        worker = min(self.agents, key=lambda w: counts[id(w)])
        self._games[uid] = worker
        await worker.call("new", uid, (seat, seed, build))
        plan: Plan = await worker.call("begin", uid, row)
        return plan

    async def plan(self, uid: str, previous: list[int], joint: tuple[int, int], row: list[int]) -> Plan:
        plan: Plan = await self._games[uid].call("plan", uid, (previous, joint, row))
        return plan

    async def end_game(self, uid: str) -> None:
        worker = self._games.pop(uid, None)
        if worker is not None:
            await worker.call("end", uid)

    async def record(self, data_dir: Path, journal: Path) -> Any:
        return await self.recorder.call("finalize", "", (str(data_dir), str(journal)))

    async def recover(self, data_dir: Path) -> Any:
        return await self.recorder.call("recover", "", str(data_dir))

    def close(self) -> None:
        workers = [*self.agents, self.recorder]
        for w in workers:
            w.close()  # every pipe first, then wait for the workers to see EOF and return
        for w in workers:
            w.join()
