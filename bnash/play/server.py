"""The ``bnash play`` web server: the page, one websocket per browser tab, one game per websocket
at a time, each game on its own fixed-rate timer (:class:`~bnash.play.host.GameHost`).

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
``error``. A tab that closes ends its game, and the game's trial is kept. How the games keep time
is in :mod:`bnash.play.host`.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from aiohttp import web

from bnash.env import constants as C
from bnash.env.layouts import Layout
from bnash.play.access import SharedSecret
from bnash.play.game import SEAT_COLOURS, LiveGame
from bnash.play.host import HEARTBEAT_S, GameHost, MessageRate, ServerStats
from bnash.play.recording import FinalizedGame
from bnash.play.workers import AgentBuild

log = logging.getLogger("bnash.play")

STATIC_DIR: Final = Path(__file__).resolve().parent / "static"
MAX_MESSAGE_BYTES: Final = 4096  # a page never sends more; a larger message is dropped as malformed
# A held key repeats about 30 times a second in a browser; a client sending more is flooding, and what
# is over the rate is dropped (counted in /api/stats) so one client cannot load the event loop.
MAX_MESSAGES_PER_S: Final = 60.0
PLAY_BUILD: Final = "agent"  # the one agent build of a bnash play server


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
    message_bytes: int = MAX_MESSAGE_BYTES  # the largest websocket message read
    messages_per_second: float = MAX_MESSAGES_PER_S  # a connection's messages over this rate are dropped


class PlayServer:
    """The app and its games. Build with :class:`PlaySettings`, then :meth:`serve` or :meth:`app`."""

    def __init__(self, settings: PlaySettings) -> None:
        self.settings = settings
        self.host = GameHost({PLAY_BUILD: settings.build}, data_dir=settings.data_dir, max_games=settings.max_games,
                             agent_processes=settings.agent_processes, seed=settings.seed, tile_px=settings.tile_px,
                             warm_layouts=(settings.layout,))

    @property
    def stats(self) -> ServerStats:
        return self.host.stats

    @property
    def games(self) -> dict[str, LiveGame]:
        return self.host.games

    # --- the app ---
    def app(self) -> web.Application:
        secret = self.settings.secret
        app = web.Application(middlewares=[SharedSecret(secret).middleware] if secret else [])
        app.add_routes([
            web.get("/", self._index), web.get("/ws", self._websocket), web.get("/api/setup", self._setup),
            web.get("/api/games", self._games), web.get("/api/stats", self._stats),
            web.static("/static", STATIC_DIR),
        ])
        app.on_shutdown.append(self.host.on_shutdown)
        return app

    def hello(self) -> dict[str, Any]:
        s = self.settings
        return {"type": "hello", "layout": layout_view(s.layout), "human_seat": s.human_seat,
                "colour": SEAT_COLOURS[s.human_seat], "tick_ms": s.tick_ms, "horizon_steps": s.horizon_steps,
                "tile_px": s.tile_px, "agent": s.agent_label, "agent_spec": s.agent_spec,
                "actions": list(C.ACTION_NAMES)}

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
        ws = web.WebSocketResponse(heartbeat=HEARTBEAT_S, max_msg_size=self.settings.message_bytes)
        await ws.prepare(request)
        peer = request.remote
        await ws.send_json(self.hello())
        rate = MessageRate(self.settings.messages_per_second)

        def allow() -> bool:
            if rate.allow(asyncio.get_running_loop().time()):
                return True
            self.stats.rate_limited += 1
            return False

        async def start(message: dict[str, Any]) -> tuple[LiveGame, asyncio.Task[None]] | None:
            game = await self._new_game(ws, message)
            return None if game is None else (game, self.host.play(game, ws, PLAY_BUILD, self._end_fields))

        ignored = await self.host.tab(ws, str(peer), allow, start)
        log.info("connection from %s closed (%d malformed messages ignored)", peer, ignored)
        return ws

    async def _new_game(self, ws: web.WebSocketResponse, message: dict[str, Any]) -> LiveGame | None:
        s = self.settings
        if self.host.full:
            await ws.send_json({"type": "error", "message": f"the server is full ({s.max_games} games); try again later"})
            return None
        participant = message.get("participant")
        if not isinstance(participant, int) or isinstance(participant, bool):
            if participant is not None:
                log.warning("ignored a participant id that is not an integer: %.100r", participant)
            participant = -1
        game = LiveGame(s.layout, s.agent_spec, s.human_seat, s.horizon_steps, s.tick_ms, participant=participant,
                        tile_px=s.tile_px)
        self.host.open(game)
        log.info("game %s started: participant %d in seat %d with %s", game.uid, participant, s.human_seat, s.agent_label)
        return game

    async def _end_fields(self, game: LiveGame, ended: str, finalized: FinalizedGame | None) -> dict[str, Any]:
        return {"split": "play", "data_dir": str(self.settings.data_dir)}

    # --- running it ---
    async def serve(self, host: str, port: int, ready: Callable[[str], None] | None = None) -> None:
        """Serve until SIGINT or SIGTERM, then end every game (keeping its trial) and return."""
        await self.host.serve(self.app, host, port, ready)


def layout_view(layout: Layout) -> dict[str, Any]:
    """A layout as the page's ``hello`` carries it."""
    return {"name": layout.name, "rows": list(layout.rows), "width": layout.width, "height": layout.height}
