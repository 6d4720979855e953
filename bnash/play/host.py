"""The games a web server runs: each on its own fixed-rate timer, its agent in a worker process, its
steps journalled and the finished game added to the play split.

``bnash play`` (:mod:`bnash.play.server`) and ``bnash study run`` (:mod:`bnash.study.server`) each
have their own app, pages and protocol around the games, and both run the games through one
:class:`GameHost`: the worker pool (:mod:`bnash.play.workers`, one agent build per name), the game
loop, the journals' background fsyncs, the recording, and serving until SIGINT or SIGTERM.

Timing. Ticks are scheduled at ``start + n * tick`` on the event loop's monotonic clock. The
agent plans its action for a state during the tick before it is needed, in a worker process, so a
tick only steps the simulator, draws the frame and sends it; a tick whose agent is still planning
waits for it and is late by that much. A tick more than one tick late moves the schedule on instead
of bunching the ticks that follow. Finished games are written by another worker, so recording never
delays a tick either.

The websocket messages of a game, as both servers send them: ``state`` every tick (the frame,
score, time left, the packed state row, the joint action), ``agent`` once the agent has planned
(belief, chosen type, equilibria, its compute time) and ``end`` (the score and where the trial
went). A client's own messages are parsed by :func:`parse_message` and rate-limited by
:class:`MessageRate`.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import json
import logging
import signal
import sys
from collections import deque
from collections.abc import Awaitable, Callable, Coroutine, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from aiohttp import WSMsgType, web

from bnash.env import constants as C
from bnash.env.layouts import Layout
from bnash.play.game import LiveGame, warm_up
from bnash.play.latency import percentile_summary
from bnash.play.recording import FSYNC_EVERY_S, FinalizedGame, JournalWriter, journal_dir
from bnash.play.workers import AgentBuild, WorkerError, WorkerPool

log = logging.getLogger("bnash.play")

STATS_WINDOW_TICKS: Final = 20_000  # the statistics summarise this many recent ticks
HEARTBEAT_S: Final = 5.0  # websocket ping period: a vanished tab is noticed within about two
ACTIONS_BY_NAME: Final = {name: i for i, name in enumerate(C.ACTION_NAMES)}

#: Extra fields of a game's ``end`` message, from the server that started it, once the game is recorded.
EndHook = Callable[[LiveGame, str, FinalizedGame | None], Awaitable[dict[str, Any]]]


@dataclass
class ServerStats:
    """Counters and the recent ticks of every game."""

    games_started: int = 0
    games_finished: int = 0
    ignored_messages: int = 0
    rate_limited: int = 0  # messages dropped over the rate on their connection (MessageRate)
    overruns: int = 0  # ticks more than one tick late (the schedule moved on)
    agent_late_ticks: int = 0  # ticks that waited for the agent's plan
    errors: int = 0  # games ended by a failed worker or a server error
    lateness_ms: deque[float] = field(default_factory=lambda: deque(maxlen=STATS_WINDOW_TICKS))
    agent_ms: deque[float] = field(default_factory=lambda: deque(maxlen=STATS_WINDOW_TICKS))
    agent_cpu_ms: deque[float] = field(default_factory=lambda: deque(maxlen=STATS_WINDOW_TICKS))

    def summary(self) -> dict[str, Any]:
        return {"games_started": self.games_started, "games_finished": self.games_finished,
                "ignored_messages": self.ignored_messages, "rate_limited": self.rate_limited, "overruns": self.overruns,
                "agent_late_ticks": self.agent_late_ticks, "errors": self.errors, "ticks": len(self.lateness_ms),
                "lateness_ms": percentile_summary(self.lateness_ms), "agent_ms": percentile_summary(self.agent_ms),
                "agent_cpu_ms": percentile_summary(self.agent_cpu_ms)}


class MessageRate:
    """A token bucket: ``per_s`` messages a second, in bursts of up to ``per_s``."""

    def __init__(self, per_s: float) -> None:
        self.per_s = per_s
        self.tokens = per_s
        self.last: float | None = None

    def allow(self, now: float) -> bool:
        if self.last is not None:
            self.tokens = min(self.per_s, self.tokens + (now - self.last) * self.per_s)
        self.last = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


def parse_message(msg: Any, peer: str | None) -> dict[str, Any] | None:
    """A websocket message as a dict, or None (logged) if it is not a JSON object."""
    if msg.type != WSMsgType.TEXT:
        log.warning("ignored a %s websocket message from %s", msg.type.name, peer)
        return None
    try:
        message = json.loads(msg.data)
    except json.JSONDecodeError as err:
        log.warning("ignored a malformed message from %s (%s): %.200r", peer, err, msg.data)
        return None
    if not isinstance(message, dict):
        log.warning("ignored a malformed message from %s (not an object): %.200r", peer, msg.data)
        return None
    return message


def _sync_all(journals: list[JournalWriter], others: list[Callable[[], None]]) -> None:
    for journal in journals:
        journal.sync()
    for sync in others:
        sync()


class GameHost:
    """The live games of one server and the workers their agents plan in.

    ``builds`` names every agent the server plays (:class:`~bnash.play.workers.AgentBuild`); a game
    says which one its agent comes from. Start a game with :meth:`open` (its journal) and
    :meth:`play` (its timer), end it early with :meth:`stop`; :meth:`serve` runs an app until stopped.
    """

    def __init__(self, builds: Mapping[str, AgentBuild], *, data_dir: Path, max_games: int, agent_processes: int,
                 seed: int | None = None, tile_px: int = 64, warm_layouts: tuple[Layout, ...] = ()) -> None:
        self.builds = dict(builds)
        self.data_dir, self.max_games, self.agent_processes = data_dir, max_games, agent_processes
        self.tile_px, self.warm_layouts = tile_px, warm_layouts
        self.stats = ServerStats()
        self.games: dict[str, LiveGame] = {}
        self._stops: dict[str, asyncio.Event] = {}
        self._tasks: set[asyncio.Task[None]] = set()
        self._workers: WorkerPool | None = None  # started by serve(), in its event loop
        # The journals' fsyncs and closes: an fsync can take a second on a busy disk, never on the loop.
        self.io = ThreadPoolExecutor(1, thread_name_prefix="bnash-play-sync")
        self.syncs: list[Callable[[], None]] = []  # more files fsynced with the journals (a study's log)
        self._seeds = np.random.SeedSequence(seed)

    @property
    def workers(self) -> WorkerPool:
        assert self._workers is not None, "the workers start with serve()"
        return self._workers

    @property
    def full(self) -> bool:
        return len(self.games) >= self.max_games

    # --- one game ---
    def open(self, game: LiveGame, header: Mapping[str, Any] | None = None) -> None:
        """Open ``game``'s journal (its header plus ``header``) and count it live."""
        path = journal_dir(self.data_dir) / f"{game.uid}.jsonl"
        game.journal = JournalWriter(path, {**game.header(), **(header or {})}, background_sync=True)
        self.games[game.uid] = game
        self._stops[game.uid] = asyncio.Event()
        self.stats.games_started += 1

    def play(self, game: LiveGame, ws: web.WebSocketResponse, build: str, on_end: EndHook | None = None) -> asyncio.Task[None]:
        """Run an :meth:`open` game on its timer against the agent of ``builds[build]``, sending to ``ws``."""
        task = asyncio.ensure_future(self._run(game, ws, build, on_end))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    async def tab(self, ws: web.WebSocketResponse, who: str, allow: Callable[[], bool],
                  start: Callable[[dict[str, Any]], Awaitable[tuple[LiveGame, asyncio.Task[None]] | None]]) -> int:
        """One tab's messages until it closes: ``start`` begins a game when none is under way (the
        game and its :meth:`play` task, or None), ``action`` presses a key in the game under way,
        anything else is logged (naming ``who``) and ignored; a message ``allow()`` refuses is
        dropped. The game under way ends, and is kept, when the tab goes. Returns how many messages
        were ignored as malformed."""
        game: LiveGame | None = None
        task: asyncio.Task[None] | None = None
        ignored = 0
        try:
            async for msg in ws:
                if msg.type == WSMsgType.ERROR:
                    break  # the connection failed: as good as closed
                if not allow():
                    continue
                message = parse_message(msg, who)
                kind = None if message is None else message.get("type")
                playing = task is not None and not task.done()
                if message is not None and kind == "start":
                    if not playing:  # a start during a game changes nothing
                        game, task = await start(message) or (None, None)
                elif message is not None and kind == "action" and message.get("action") in ACTIONS_BY_NAME:
                    if playing and game is not None:
                        game.press(ACTIONS_BY_NAME[message["action"]])
                else:
                    if message is not None:
                        log.warning("ignored a malformed message from %s: %.200s", who, json.dumps(message))
                    ignored += 1
                    self.stats.ignored_messages += 1
                    if game is not None:
                        game.ignored_messages += 1
        finally:
            if game is not None and task is not None and not task.done():
                self.stop(game.uid)  # the tab is gone: its game ends, and is kept
                await task
        return ignored

    def stop(self, uid: str) -> None:
        """End a live game before its last step (its trial is kept); nothing if it is not live."""
        stop = self._stops.get(uid)
        if stop is not None:
            stop.set()

    async def _run(self, game: LiveGame, ws: web.WebSocketResponse, build: str, on_end: EndHook | None) -> None:
        loop = asyncio.get_running_loop()
        stop = self._stops[game.uid]
        tick_s = game.tick_ms / 1000.0
        ended = "finished"
        seed = int(self._seeds.spawn(1)[0].generate_state(1)[0])
        try:
            game.apply(await self.workers.new_game(game.uid, game.agent_seat, seed, game.state.data[0].tolist(), build))
            await ws.send_json(game.state_message(game.frame(), 0.0))
            await ws.send_json(game.agent_message())
            start, n, agent_late = loop.time(), 0, False
            while not game.done:
                n += 1
                deadline = start + n * tick_s
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(stop.wait(), timeout=max(0.0, deadline - loop.time()))
                if stop.is_set():
                    ended = "disconnected" if ws.closed else "server_stopped"
                    break
                game.advance(lateness_ms=(loop.time() - deadline) * 1e3)
                assert game.previous is not None and game.last_joint is not None
                thinking = asyncio.ensure_future(self.workers.plan(
                    game.uid, game.previous.data[0].tolist(), game.last_joint, game.state.data[0].tolist()))
                frame = game.frame()  # here, not in a thread: no hand-over on the tick's critical path
                lateness = loop.time() - deadline
                await ws.send_json(game.state_message(frame, lateness * 1e3, agent_late))
                self.stats.lateness_ms.append(lateness * 1e3)
                if lateness > tick_s:
                    self.stats.overruns += 1
                    start += lateness  # the schedule moves on: no burst of catch-up ticks
                game.apply(await thinking)  # the agent's plan for the new state
                agent_late = loop.time() > start + (n + 1) * tick_s  # it overran the tick: the next one is late
                self.stats.agent_late_ticks += agent_late
                self._record_agent_time(game)
                await ws.send_json(game.agent_message())
        except WorkerError as err:
            ended = "agent_failed"
            self.stats.errors += 1
            log.error("game %s: its agent failed; the game ends and is kept\n%s", game.uid, err)
        except (ConnectionResetError, RuntimeError) as err:  # aiohttp raises these for a socket that closed mid-send
            ended = "disconnected"
            log.info("game %s: connection lost (%s)", game.uid, err)
        except Exception:
            ended = "server_error"
            self.stats.errors += 1
            log.exception("game %s failed; the game ends and is kept", game.uid)
        finally:
            with contextlib.suppress(WorkerError):
                await self.workers.end_game(game.uid)
            finalized = await self._finish(game, ended)
            self.games.pop(game.uid, None)
            self._stops.pop(game.uid, None)
            self.stats.games_finished += 1
        extra = {} if on_end is None else await on_end(game, ended, finalized)
        if not ws.closed:
            with contextlib.suppress(ConnectionResetError, RuntimeError):
                await ws.send_json(self._end_message(game, ended, finalized) | extra)
                if ended == "server_stopped":
                    await ws.close()  # the server is going: the tab learns it now

    def _record_agent_time(self, game: LiveGame) -> None:
        if game.plan is not None:
            self.stats.agent_ms.append(game.plan.agent_ms)
            self.stats.agent_cpu_ms.append(game.plan.agent_cpu_ms)

    async def _finish(self, game: LiveGame, ended: str) -> FinalizedGame | None:
        """Close the journal and add the game to the play split (in the recorder worker); the
        journal stays for recovery if that fails."""
        if game.journal is None:
            return None
        journal = game.journal
        await asyncio.get_running_loop().run_in_executor(self.io, lambda: journal.close(ended, steps=game.t, score=game.score))
        try:
            finalized: FinalizedGame | None = await self.workers.record(self.data_dir, game.journal.path)
        except WorkerError as err:
            log.error("game %s: could not add the game to the play split; its journal %s is kept\n%s", game.uid,
                      game.journal.path, err)
            return None
        log.info("game %s %s after %d steps, score %d%s", game.uid, ended, game.t, game.score,
                 f": play game {finalized.game} of {finalized.layout}" if finalized else " (no step: not recorded)")
        return finalized

    @staticmethod
    def _end_message(game: LiveGame, ended: str, finalized: FinalizedGame | None) -> dict[str, Any]:
        return {"type": "end", "uid": game.uid, "ended": ended, "steps": game.t, "score": game.score,
                "recorded": finalized is not None, "game": None if finalized is None else finalized.game}

    # --- the server's life ---
    async def on_shutdown(self, app: web.Application) -> None:
        """End every live game (each is recorded) and wait for their tasks: the app's on_shutdown."""
        for stop in self._stops.values():
            stop.set()
        if self._tasks:
            await asyncio.gather(*self._tasks, return_exceptions=True)

    async def _sync_journals(self) -> None:
        """fsync every live game's journal (and :attr:`syncs`) every ``FSYNC_EVERY_S``, in the sync thread."""
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(FSYNC_EVERY_S)
            journals = [g.journal for g in self.games.values() if g.journal is not None]
            await loop.run_in_executor(self.io, _sync_all, journals, list(self.syncs))

    def close(self) -> None:
        if self._workers is not None:
            self._workers.close()
        self.io.shutdown(wait=True)

    async def serve(self, make_app: Callable[[], web.Application], host: str, port: int,
                    ready: Callable[[str], None] | None = None) -> None:
        """Start the workers (forked first, before any thread or open lock of the server), finalize
        the journals a previous server left, then serve ``make_app()`` on ``host:port`` until SIGINT
        or SIGTERM; then end every game (keeping its trial) and return."""
        self._workers = WorkerPool(self.builds, self.agent_processes)
        try:
            await self._workers.ready()
            for g in await self._workers.recover(self.data_dir):
                log.info("recovered an unfinished game of a previous server: play game %d of %s (%d steps)", g.game,
                         g.layout, g.steps)
            for layout in self.warm_layouts:
                warm_up(layout, self.tile_px)
            runner = web.AppRunner(make_app(), handle_signals=False, access_log=None)
            await runner.setup()
            # Everything imported so far (torch, numba, ...) leaves the garbage collector's reach: a
            # full collection over it took 0.3 s here, a stalled tick for every live game.
            gc.collect()
            gc.freeze()
            site = web.TCPSite(runner, host, port)
            await site.start()
            bound = runner.addresses[0][1] if runner.addresses else port
            if ready is not None:
                ready(f"http://{host}:{bound}/")
            syncing = asyncio.ensure_future(self._sync_journals())
            done = asyncio.Event()
            loop = asyncio.get_running_loop()
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, done.set)
            try:
                await done.wait()
            finally:
                log.info("stopping: ending %d live game(s)", len(self.games))
                await runner.cleanup()  # runs the app's on_shutdown: every game ends and is recorded
                syncing.cancel()
        finally:
            self.close()


def serve_until_stopped(command: str, serve: Callable[[str, int, Callable[[str], None]], Coroutine[Any, Any, None]], host: str,
                        port: int, ready: Callable[[str], None]) -> None:
    """Run ``serve(host, port, ready)`` until SIGINT or SIGTERM; a port that is taken, or a host that
    is not this machine's, ends ``command`` in one line."""
    try:
        asyncio.run(serve(host, port, ready))
    except OSError as err:
        sys.exit(f"{command}: cannot serve on {host}:{port}: {err}")
