"""The ``bnash play`` web server: the page, one websocket per browser tab, one game per websocket
at a time, each game on its own fixed-rate timer.

Why aiohttp: one asyncio library serves the static page, the websockets and the JSON endpoints, and
also gives the benchmarks and tests their Python websocket client. It is well kept, and already in
bnash's resolved set (Ray's dashboard depends on it), so pinning it adds nothing new to resolve.

Routes: ``GET /`` the page; ``/static/*`` its script and style; ``/ws`` the game; ``/api/setup``
the game's settings; ``/api/games`` the live games (participant, tick, positions, score);
``/api/stats`` tick lateness and agent time over the recent ticks of every game.

The websocket speaks JSON text messages. The page sends ``{"type": "start", "participant": 7}``
(a new game; ``participant`` optional) and ``{"type": "action", "action": "north"}`` (one of
``bnash.env.constants.ACTION_NAMES``); anything else is logged and ignored, and the game goes on.
The server sends ``hello`` (the settings, once), ``state`` every tick (the frame, score, time
left, the packed state row, the joint action), ``agent`` once the agent has planned (belief,
chosen type, equilibria, its compute time), ``end`` (the score and where the trial went) and
``error``. A tab that closes ends its game, and the game's trial is kept.

Timing. Ticks are scheduled at ``start + n * tick`` on the event loop's monotonic clock. The
agent plans its action for a state during the tick before it is needed, in a worker process
(:mod:`bnash.play.workers`), so a tick only steps the simulator, draws the frame and sends it; a
tick whose agent is still planning waits for it and is late by that much. A tick more than one
tick late moves the schedule on instead of bunching the ticks that follow. Finished games are
written by another worker, so recording never delays a tick either.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import json
import logging
import signal
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from aiohttp import WSMsgType, web

from bnash.env import constants as C
from bnash.env.layouts import Layout
from bnash.play.access import SharedSecret
from bnash.play.game import SEAT_COLOURS, LiveGame, warm_up
from bnash.play.latency import percentile_summary
from bnash.play.recording import FSYNC_EVERY_S, FinalizedGame, JournalWriter, journal_dir
from bnash.play.workers import AgentBuild, WorkerError, WorkerPool

log = logging.getLogger("bnash.play")

STATIC_DIR: Final = Path(__file__).resolve().parent / "static"
STATS_WINDOW_TICKS: Final = 20_000  # /api/stats summarises this many recent ticks
HEARTBEAT_S: Final = 5.0  # websocket ping period: a vanished tab is noticed within about two
MAX_MESSAGE_BYTES: Final = 4096  # a page never sends more; a larger message is dropped as malformed
# A held key repeats about 30 times a second in a browser; a client sending more is flooding, and what
# is over the rate is dropped (counted in /api/stats) so one client cannot load the event loop.
MAX_MESSAGES_PER_S: Final = 60.0
ACTIONS_BY_NAME: Final = {name: i for i, name in enumerate(C.ACTION_NAMES)}


@dataclass(frozen=True)
class PlaySettings:
    """What the server needs, typed (the command builds it from ``PlayConfig``)."""

    layout: Layout
    build: AgentBuild  # how a worker builds each game's agent
    agent_spec: dict[str, Any]  # recorded with every trial
    agent_label: str
    human_seat: int = 0
    horizon_steps: int = C.DEFAULT_HORIZON_STEPS
    tick_ms: int = 150
    tile_px: int = 64
    max_games: int = 8
    agent_processes: int = 2
    data_dir: Path = Path("data")
    seed: int | None = None
    secret: str | None = field(default=None, repr=False)  # every route asks for it (bnash.play.access)


@dataclass
class ServerStats:
    """Counters and the recent ticks of every game."""

    games_started: int = 0
    games_finished: int = 0
    ignored_messages: int = 0
    rate_limited: int = 0  # messages dropped over MAX_MESSAGES_PER_S on their connection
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


class _MessageRate:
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


def _sync_all(journals: list[JournalWriter]) -> None:
    for journal in journals:
        journal.sync()


class PlayServer:
    """The app and its games. Build with :class:`PlaySettings`, then :meth:`serve` or :meth:`app`."""

    def __init__(self, settings: PlaySettings) -> None:
        self.settings = settings
        self.stats = ServerStats()
        self.games: dict[str, LiveGame] = {}
        self._stops: dict[str, asyncio.Event] = {}
        self._tasks: set[asyncio.Task[None]] = set()
        self._workers: WorkerPool | None = None  # started by serve(), in its event loop
        # The journals' fsyncs and closes: an fsync can take a second on a busy disk, never on the loop.
        self._io = ThreadPoolExecutor(1, thread_name_prefix="bnash-play-sync")
        self._seeds = np.random.SeedSequence(settings.seed)

    @property
    def workers(self) -> WorkerPool:
        assert self._workers is not None, "the workers start with serve()"
        return self._workers

    # --- the app ---
    def app(self) -> web.Application:
        secret = self.settings.secret
        app = web.Application(middlewares=[SharedSecret(secret).middleware] if secret else [])
        app.add_routes([
            web.get("/", self._index), web.get("/ws", self._websocket), web.get("/api/setup", self._setup),
            web.get("/api/games", self._games), web.get("/api/stats", self._stats),
            web.static("/static", STATIC_DIR),
        ])
        app.on_shutdown.append(self._on_shutdown)
        return app

    def hello(self) -> dict[str, Any]:
        s = self.settings
        return {"type": "hello", "layout": {"name": s.layout.name, "rows": list(s.layout.rows), "width": s.layout.width,
                                            "height": s.layout.height},
                "human_seat": s.human_seat, "colour": SEAT_COLOURS[s.human_seat], "tick_ms": s.tick_ms,
                "horizon_steps": s.horizon_steps, "tile_px": s.tile_px, "agent": s.agent_label,
                "agent_spec": s.agent_spec, "actions": list(C.ACTION_NAMES)}

    async def _index(self, request: web.Request) -> web.FileResponse:
        return web.FileResponse(STATIC_DIR / "index.html")

    async def _setup(self, request: web.Request) -> web.Response:
        return web.json_response(self.hello())

    async def _games(self, request: web.Request) -> web.Response:
        return web.json_response([g.public_view() for g in self.games.values()])

    async def _stats(self, request: web.Request) -> web.Response:
        return web.json_response(self.stats.summary() | {"games_live": len(self.games)})

    # --- one tab ---
    async def _websocket(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=HEARTBEAT_S, max_msg_size=MAX_MESSAGE_BYTES)
        await ws.prepare(request)
        peer = request.remote
        await ws.send_json(self.hello())
        game: LiveGame | None = None
        task: asyncio.Task[None] | None = None
        ignored = 0
        rate = _MessageRate(MAX_MESSAGES_PER_S)
        try:
            async for msg in ws:
                if msg.type == WSMsgType.ERROR:
                    break  # the connection failed: as good as closed
                if not rate.allow(asyncio.get_running_loop().time()):
                    self.stats.rate_limited += 1
                    continue
                message = self._parse(msg, peer)
                kind = None if message is None else message.get("type")
                playing = task is not None and not task.done()
                if message is not None and kind == "start":
                    if not playing:  # a start during a game changes nothing
                        game = await self._new_game(ws, message)
                        task = None if game is None else self._spawn(self._run(game, ws))
                elif message is not None and kind == "action" and message.get("action") in ACTIONS_BY_NAME:
                    if playing and game is not None:
                        game.press(ACTIONS_BY_NAME[message["action"]])
                else:
                    if message is not None:
                        log.warning("ignored a malformed message from %s: %.200s", peer, json.dumps(message))
                    ignored += 1
                    self.stats.ignored_messages += 1
                    if game is not None:
                        game.ignored_messages += 1
        finally:
            if game is not None and task is not None and not task.done():
                stop = self._stops.get(game.uid)
                if stop is not None:
                    stop.set()  # the tab is gone: end its game, keep its trial
                await task
        log.info("connection from %s closed (%d malformed messages ignored)", peer, ignored)
        return ws

    @staticmethod
    def _parse(msg: Any, peer: str | None) -> dict[str, Any] | None:
        """The message as a dict, or None (logged) if it is not a JSON object."""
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

    async def _new_game(self, ws: web.WebSocketResponse, message: dict[str, Any]) -> LiveGame | None:
        s = self.settings
        if len(self.games) >= s.max_games:
            await ws.send_json({"type": "error", "message": f"the server is full ({s.max_games} games); try again later"})
            return None
        participant = message.get("participant")
        if not isinstance(participant, int) or isinstance(participant, bool):
            if participant is not None:
                log.warning("ignored a participant id that is not an integer: %.100r", participant)
            participant = -1
        game = LiveGame(s.layout, s.agent_spec, s.human_seat, s.horizon_steps, s.tick_ms, participant=participant,
                        tile_px=s.tile_px)
        game.journal = JournalWriter(journal_dir(s.data_dir) / f"{game.uid}.jsonl", game.header(), background_sync=True)
        self.games[game.uid] = game
        self._stops[game.uid] = asyncio.Event()
        self.stats.games_started += 1
        log.info("game %s started: participant %d in seat %d with %s", game.uid, participant, s.human_seat, s.agent_label)
        return game

    def _spawn(self, coro: Any) -> asyncio.Task[None]:
        task = asyncio.ensure_future(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    # --- one game's timer ---
    async def _run(self, game: LiveGame, ws: web.WebSocketResponse) -> None:
        loop = asyncio.get_running_loop()
        stop = self._stops[game.uid]
        tick_s = game.tick_ms / 1000.0
        ended = "finished"
        seed = int(self._seeds.spawn(1)[0].generate_state(1)[0])
        try:
            game.apply(await self.workers.new_game(game.uid, game.agent_seat, seed, game.state.data[0].tolist()))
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
        if not ws.closed:
            with contextlib.suppress(ConnectionResetError, RuntimeError):
                await ws.send_json(self._end_message(game, ended, finalized))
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
        await asyncio.get_running_loop().run_in_executor(self._io, lambda: journal.close(ended, steps=game.t, score=game.score))
        try:
            finalized: FinalizedGame | None = await self.workers.record(self.settings.data_dir, game.journal.path)
        except WorkerError as err:
            log.error("game %s: could not add the game to the play split; its journal %s is kept\n%s", game.uid,
                      game.journal.path, err)
            return None
        log.info("game %s %s after %d steps, score %d%s", game.uid, ended, game.t, game.score,
                 f": play game {finalized.game} of {finalized.layout}" if finalized else " (no step: not recorded)")
        return finalized

    def _end_message(self, game: LiveGame, ended: str, finalized: FinalizedGame | None) -> dict[str, Any]:
        return {"type": "end", "uid": game.uid, "ended": ended, "steps": game.t, "score": game.score,
                "recorded": finalized is not None, "game": None if finalized is None else finalized.game,
                "split": "play", "data_dir": str(self.settings.data_dir)}

    async def _on_shutdown(self, app: web.Application) -> None:
        for stop in self._stops.values():
            stop.set()
        if self._tasks:
            await asyncio.gather(*self._tasks, return_exceptions=True)

    async def _sync_journals(self) -> None:
        """fsync every live game's journal every ``FSYNC_EVERY_S``, in the sync thread."""
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(FSYNC_EVERY_S)
            journals = [g.journal for g in self.games.values() if g.journal is not None]
            await loop.run_in_executor(self._io, _sync_all, journals)

    def close(self) -> None:
        if self._workers is not None:
            self._workers.close()
        self._io.shutdown(wait=True)

    # --- running it ---
    async def serve(self, host: str, port: int, ready: Callable[[str], None] | None = None) -> None:
        """Serve until SIGINT or SIGTERM, then end every game (keeping its trial) and return."""
        self._workers = WorkerPool(self.settings.build, self.settings.agent_processes)
        try:
            await self._workers.ready()
            for g in await self._workers.recover(self.settings.data_dir):
                log.info("recovered an unfinished game of a previous server: play game %d of %s (%d steps)", g.game,
                         g.layout, g.steps)
            warm_up(self.settings.layout, self.settings.tile_px)
            runner = web.AppRunner(self.app(), handle_signals=False, access_log=None)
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
                await runner.cleanup()  # runs _on_shutdown: every game ends and is recorded
                syncing.cancel()
        finally:
            self.close()
