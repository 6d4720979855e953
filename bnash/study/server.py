"""The study's web server, ``bnash study run``: a participant's session from consent to completion code.

It serves the games through ``bnash play``'s :class:`~bnash.play.host.GameHost` (the timers, the
worker pool with one agent build per condition, layout and the practice partner, the journals, the
play split), and around them the pages of :func:`bnash.study.design.participant_pages`, kept in the
study's store (:mod:`bnash.study.store`).

A session. A participant opens ``/study?token=<token>``: the token is checked
(:meth:`~bnash.study.tokens.TokenList.check`, constant time), the session starts (or resumes, if the
token has one that is not finished), the answer sets a session cookie (an HMAC of the token's hash
under the server's cookie key, HttpOnly, SameSite=Strict) and redirects to ``/study`` without the
token, so the token leaves the address bar. From then on the cookie is the session: the page asks
``/api/study/page`` where the session is, and every page turn (``/api/study/advance``), answer
(``/api/study/answer``) and game (``/study/ws``) acts on the session's current page only. The client
never names a participant, a round or a condition: the server takes them from the session's step.

- Answers are written to the store and fsynced (in the sync thread) before the page gets its
  acknowledgement; a page turn likewise.
- A game's round is the one its page shows; when it finishes the session moves on to the next page
  before the ``end`` message goes out. A game that ends early (the tab closed or reloaded, the
  server stopped) leaves the session on the game's page: the page plays the round again, within
  the study's games per token (``GameLimitError``: the page says so).
- One tab per session: a second connection of the same session (a second browser that opened the
  same link, or a reload) takes over; the first is told (``taken_over``) and closed, and its game
  ends as disconnected.
- A session whose tab closed during a game, or idle for ``drop_after_s``, is marked dropped; any
  later event of it resumes it.

Access (:meth:`StudyServer._access`): every route asks for a session cookie, except ``/study``
itself (which checks the token, or starts a session under open enrolment) and the researcher's
routes, which ask for the researcher's secret (:class:`bnash.play.access.KeyGate`: a bearer token or
the ``?key=`` link, which sets a cookie). A participant's cookie opens only their own session: no
route takes a session's id. Nothing logs a raw token or secret, nor a participant's address;
aiohttp's access log is off.

Routes: ``GET /study`` the page; ``GET /api/study/page`` the current page; ``POST
/api/study/advance`` ``{"step"}``; ``POST /api/study/answer`` ``{"step", "question", "value"}``;
``/study/ws`` the game (``bnash play``'s messages, and ``start`` without a participant);
``GET /researcher`` the progress table; ``GET /api/researcher/progress`` the same as JSON.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import hmac
import json
import logging
import secrets
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from aiohttp import web

from bnash.env import constants as C
from bnash.env.layouts import Layout
from bnash.files import write_text_whole
from bnash.play.access import Handler, KeyGate
from bnash.play.command import PlayAgent
from bnash.play.game import SEAT_COLOURS, LiveGame
from bnash.play.host import HEARTBEAT_S, GameHost, MessageRate
from bnash.play.recording import STUDY_META_KEY, FinalizedGame
from bnash.play.server import STATIC_DIR as PLAY_STATIC_DIR
from bnash.play.server import layout_view
from bnash.study.design import Page, PageKind, Round
from bnash.study.export import game_rows
from bnash.study.schema import QuestionConfig, QuestionKind, StudyConfig
from bnash.study.store import GameLimitError, Session, StudyStore, StudyStoreError, game_study_fields
from bnash.study.tokens import PRIVATE_FILE_MODE, TokenList, check_researcher_secret, new_token, token_hash

log = logging.getLogger("bnash.study")

STATIC_DIR: Final = Path(__file__).resolve().parent / "static"
SESSION_COOKIE: Final = "bnash_study"
RESEARCHER_COOKIE: Final = "bnash_researcher"
COOKIE_KEY_FILE: Final = "cookie_key"  # under study_dir, mode 0600: the server's HMAC key for its cookies
COOKIE_KEY_BYTES: Final = 32
PRACTICE_BUILD: Final = "practice"
DROP_SWEEP_S: Final = 30.0  # how often idle sessions are looked for
# Every page: nothing cached, no referrer (the token link redirects, but never leaks), no framing,
# scripts and styles from this server only, frames as data: URLs.
SECURITY_HEADERS: Final = {
    "Cache-Control": "no-store", "Referrer-Policy": "no-referrer", "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "DENY",
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self';"
                               " frame-ancestors 'none'",
}


def build_key(rnd: Round) -> str:
    """The name of the agent build a round's game plays with: the practice partner's, or its
    condition's on its layout (models are per layout)."""
    return PRACTICE_BUILD if rnd.practice else f"condition{rnd.condition}@{rnd.layout}"


@dataclass(frozen=True)
class StudyServerSettings:
    """What the server needs, typed (:func:`bnash.study.run.check_study_run` builds it)."""

    study: StudyConfig
    study_dir: Path
    data_dir: Path
    agents: Mapping[str, PlayAgent]  # by build_key
    layouts: Mapping[str, Layout]  # each round's layout by its name in the study
    tokens: TokenList | None  # None: no token list (loopback, open enrolment only)
    researcher: bool  # the study has a researcher's secret
    tile_px: int = 64
    max_games: int = 8
    agent_processes: int = 2
    seed: int | None = None
    drop_after_s: float = 900.0
    secure_cookie: bool = False  # cookies only over https (TLS in front)
    texts: Mapping[str, str] = field(default_factory=dict)  # the pages' texts (StudyConfig.read_texts)


def cookie_key(study_dir: Path) -> bytes:
    """The server's key for its cookies' HMACs: read from ``<study_dir>/cookie_key`` (made once, mode
    0600), so a participant's cookie still opens their session after a restart."""
    path = study_dir / COOKIE_KEY_FILE
    if not path.is_file():
        write_text_whole(path, secrets.token_hex(COOKIE_KEY_BYTES) + "\n", mode=PRIVATE_FILE_MODE)
    return bytes.fromhex(path.read_text().strip())


class StudyServer:
    """The study's app around its games. Build with :class:`StudyServerSettings`, then :meth:`serve`."""

    def __init__(self, settings: StudyServerSettings) -> None:
        self.settings = settings
        self.study = settings.study
        self.host = GameHost({key: agent.build for key, agent in settings.agents.items()}, data_dir=settings.data_dir,
                             max_games=settings.max_games, agent_processes=settings.agent_processes, seed=settings.seed,
                             tile_px=settings.tile_px, warm_layouts=tuple(settings.layouts.values()))
        self._store: StudyStore | None = None  # opened by the app, after the workers are forked
        self._key = cookie_key(settings.study_dir)
        self._by_cookie: dict[str, str] = {}  # session cookie -> token hash
        self._rates: dict[str, MessageRate] = {}  # one per session: its tabs' messages and requests together
        self._tabs: dict[str, web.WebSocketResponse] = {}  # the session's one live connection
        self._scores: dict[str, list[dict[str, Any]]] = {}  # each session's games so far, for the researcher
        self._live: dict[str, LiveGame] = {}  # each session's game in play
        self._games: dict[str, tuple[str, int, str]] = {}  # a live game's (token hash, page step, build key) by uid
        self.researcher = KeyGate(self._is_researcher_secret, RESEARCHER_COOKIE, self._researcher_cookie(),
                                  "the researcher's page asks for the study's researcher secret: open"
                                  " /researcher?key=<secret>, or send 'Authorization: Bearer <secret>'\n")

    @property
    def store(self) -> StudyStore:
        assert self._store is not None, "the store opens with the app"
        return self._store

    # --- cookies and secrets ---
    def _mac(self, context: str, value: str) -> str:
        return hmac.new(self._key, f"bnash study {context} v1:{value}".encode(), hashlib.sha256).hexdigest()

    def session_cookie(self, token_hash_: str) -> str:
        return self._mac("session", token_hash_)

    def _researcher_cookie(self) -> str:
        path = self.settings.study_dir / "researcher_secret.sha256"
        # Without a secret no cookie can match: a value from fresh randomness, never sent.
        return self._mac("researcher", path.read_text().strip() if path.is_file() else secrets.token_hex(32))

    def _is_researcher_secret(self, presented: str) -> bool:
        return check_researcher_secret(self.settings.study_dir, presented)

    def _session_of(self, request: web.Request) -> str | None:
        cookie = request.cookies.get(SESSION_COOKIE)
        return None if cookie is None else self._by_cookie.get(cookie)

    def _set_session_cookie(self, response: web.StreamResponse, token_hash_: str) -> None:
        response.set_cookie(SESSION_COOKIE, self.session_cookie(token_hash_), httponly=True, samesite="Strict",
                            secure=self.settings.secure_cookie or None)

    # --- the app ---
    def app(self) -> web.Application:
        s = self.settings
        self._store = StudyStore(s.study_dir, self.study, background_sync=True)
        self.host.syncs.append(self.store.sync)
        for token_hash_ in self.store.sessions:
            self._by_cookie[self.session_cookie(token_hash_)] = token_hash_
        for row in game_rows(self.study, s.data_dir):
            self._scores.setdefault(row["token_hash"], []).append(_score_row(row))
        app = web.Application(middlewares=[self._access], client_max_size=self.study.limits.message_bytes)
        app.add_routes([
            web.get("/study", self._study_page), web.get("/study/ws", self._websocket),
            web.get("/api/study/page", self._page), web.post("/api/study/advance", self._advance),
            web.post("/api/study/answer", self._answer),
            web.get("/researcher", self._researcher_page), web.get("/api/researcher/progress", self._progress),
            web.static("/static", PLAY_STATIC_DIR), web.static("/study-static", STATIC_DIR),
        ])
        app.on_response_prepare.append(_security_headers)
        app.on_startup.append(self._start_sweep)
        app.on_shutdown.append(self.host.on_shutdown)
        app.on_cleanup.append(self._close_store)
        return app

    async def _start_sweep(self, app: web.Application) -> None:
        app["drop_sweep"] = asyncio.ensure_future(self._sweep_idle())

    async def _close_store(self, app: web.Application) -> None:
        app["drop_sweep"].cancel()
        self.store.close()

    @web.middleware
    async def _access(self, request: web.Request, handler: Handler) -> web.StreamResponse:
        """Who may use a route: the researcher's routes ask for the secret; ``/study`` checks its
        token itself; every other route (the API, the game, the static files) asks for a session's
        cookie, or the researcher's (for the researcher page's files)."""
        path = request.path
        if path == "/researcher" or path.startswith("/api/researcher/"):
            self.researcher.check(request)
            return await handler(request)
        if path == "/study":
            return await handler(request)
        token_hash_ = self._session_of(request)
        if token_hash_ is None and not self.researcher.presented(request):
            raise web.HTTPUnauthorized(text="open the study with your link (/study?token=...)\n")
        request["session"] = token_hash_
        return await handler(request)

    def _session(self, request: web.Request) -> Session:
        """The request's session (the cookie's), resumed if it was dropped; 401 without one."""
        token_hash_ = request.get("session")
        session = None if token_hash_ is None else self.store.session(token_hash_)
        if session is None:
            raise web.HTTPUnauthorized(text="open the study with your link (/study?token=...)\n")
        if session.dropped and not session.finished:
            session = self.store.resume(session.token_hash)
        return session

    def _allow(self, token_hash_: str) -> bool:
        """The session's rate (messages and requests a second); a refusal is counted."""
        rate = self._rates.setdefault(token_hash_, MessageRate(self.study.limits.messages_per_second))
        if rate.allow(asyncio.get_running_loop().time()):
            return True
        self.host.stats.rate_limited += 1
        return False

    async def _durable(self) -> None:
        """fsync the store's log in the sync thread: what was just written survives a machine crash."""
        await asyncio.get_running_loop().run_in_executor(self.host.io, self.store.sync)

    # --- the page ---
    async def _study_page(self, request: web.Request) -> web.StreamResponse:
        token = request.query.get("token")
        if token is not None:
            await self._follow_link(request, token)
        token_hash_ = self._session_of(request)
        if token_hash_ is None:
            if not self.study.open_enrolment:
                raise web.HTTPUnauthorized(text="open the study with your link (/study?token=...)\n")
            token_hash_ = token_hash(new_token())  # a session of its own, outside the token list
            self._begin(token_hash_)
            await self._durable()
            log.info("participant %d started a session (open enrolment)", self.store.sessions[token_hash_].participant)
            self._redirect_with_cookie(token_hash_)
        return web.FileResponse(STATIC_DIR / "study.html")

    async def _follow_link(self, request: web.Request, token: str) -> None:
        """The token link: start or resume its session, set the cookie, and redirect without the token."""
        tokens = self.settings.tokens
        token_hash_ = None if tokens is None else tokens.check(token)
        if token_hash_ is None:
            log.warning("refused a study link: not a token of this study")
            raise web.HTTPForbidden(text="This link is not valid for this study. Check that you opened the whole link.\n")
        session = self.store.session(token_hash_)
        if session is not None and session.finished:
            log.warning("refused a study link: participant %d's session is finished", session.participant)
            raise web.HTTPForbidden(text="This link has been used: its session is complete. Thank you for taking part.\n")
        if session is None:
            if tokens is not None and tokens.is_used(token_hash_):
                raise web.HTTPForbidden(text="This link has been used.\n")  # used, yet no session: refused
            self._begin(token_hash_)
            await self._durable()
            assert tokens is not None
            tokens.mark_used(token_hash_)  # after the session: the store is the record, the mark follows it
            log.info("participant %d started a session", self.store.sessions[token_hash_].participant)
        else:
            self.store.resume(token_hash_)
            await self._durable()
            log.info("participant %d opened their link again: the session resumes at page %d", session.participant,
                     session.step)
        self._redirect_with_cookie(token_hash_)

    def _begin(self, token_hash_: str) -> None:
        self.store.start_session(token_hash_)
        self._by_cookie[self.session_cookie(token_hash_)] = token_hash_

    def _redirect_with_cookie(self, token_hash_: str) -> None:
        found = web.HTTPSeeOther(location="/study")
        self._set_session_cookie(found, token_hash_)
        raise found

    async def _page(self, request: web.Request) -> web.Response:
        return web.json_response(self.page_view(self._session(request)))

    def page_view(self, session: Session) -> dict[str, Any]:
        """The session's current page, as the page script draws it (no participant, no condition)."""
        pages = self.store.pages(session)
        page = pages[session.step]
        view: dict[str, Any] = {"step": session.step, "pages": len(pages), "kind": page.kind.value,
                                "progress": f"Page {session.step + 1} of {len(pages)}"}
        if page.kind in (PageKind.consent, PageKind.instructions, PageKind.end):
            view["text"] = self.settings.texts[page.kind.value]
        if page.kind == PageKind.end:
            view["completion_code"] = self.study.end.completion_code
        if page.round is not None:
            rnd = self.store.schedule(session)[page.round]
            view["round"] = self._round_view(session, rnd)
        if page.kind == PageKind.questions:
            assert page.round is not None
            answered = {a.question: a.value for a in self.store.answers(session.token_hash) if a.round == page.round}
            view["questions"] = [_question_view(q) for q in self.study.questions]
            view["answers"] = answered
        return view

    def _round_view(self, session: Session, rnd: Round) -> dict[str, Any]:
        rounds = self.store.schedule(session)
        games = [r for r in rounds if not r.practice]
        if rnd.practice:
            label = "Practice game" if self.study.practice.rounds == 1 else f"Practice game {rnd.repeat + 1}"
        else:
            label = f"Game {games.index(rnd) + 1} of {len(games)}"
        return {"index": rnd.index, "practice": rnd.practice, "label": label,
                "games_left": max(0, self.study.max_games_per_token - session.games_started)}

    async def _json_body(self, request: web.Request) -> dict[str, Any]:
        try:
            body = await request.json()
        except (json.JSONDecodeError, UnicodeDecodeError):
            log.warning("ignored a malformed request body")
            raise web.HTTPBadRequest(text='{"error": "the request is not JSON"}', content_type="application/json") from None
        if not isinstance(body, dict):
            raise web.HTTPBadRequest(text='{"error": "the request is not a JSON object"}', content_type="application/json")
        return body

    def _at_step(self, session: Session, body: Mapping[str, Any]) -> None:
        """409 unless the request is about the session's current page (a stale tab's is refused)."""
        if body.get("step") != session.step:
            raise _json_error(web.HTTPConflict, "this page is no longer the current one; the page reloads",
                              step=session.step)

    async def _page_request(self, request: web.Request) -> tuple[Session, dict[str, Any], Page]:
        """A page turn's or an answer's session, body and current page, after the rate and the step."""
        session = self._session(request)
        if not self._allow(session.token_hash):
            raise _json_error(web.HTTPTooManyRequests, "too many requests; wait a moment")
        body = await self._json_body(request)
        self._at_step(session, body)
        return session, body, self.store.page(session)

    async def _advance(self, request: web.Request) -> web.Response:
        session, _, page = await self._page_request(request)
        if page.kind == PageKind.game:
            raise _json_error(web.HTTPConflict, "a game's page moves on when its game is finished", step=session.step)
        if page.kind == PageKind.end:
            raise _json_error(web.HTTPConflict, "this is the last page", step=session.step)
        if page.kind == PageKind.questions:
            answered = {a.question for a in self.store.answers(session.token_hash) if a.round == page.round}
            missing = [q.id for q in self.study.questions if q.required and q.id not in answered]
            if missing:
                raise _json_error(web.HTTPBadRequest, "please answer every question marked *", missing=missing)
        session = self.store.advance(session.token_hash, session.step + 1)
        await self._durable()
        if session.finished:
            log.info("participant %d finished the study", session.participant)
        return web.json_response(self.page_view(session))

    async def _answer(self, request: web.Request) -> web.Response:
        session, body, page = await self._page_request(request)
        if page.kind != PageKind.questions or page.round is None:
            raise _json_error(web.HTTPConflict, "this page asks no questions", step=session.step)
        question, value = body.get("question"), body.get("value")
        if not isinstance(question, str) or isinstance(value, bool) or not isinstance(value, int | str):
            raise _json_error(web.HTTPBadRequest, "an answer names its question and gives a number or a text")
        try:
            self.store.answer(session.token_hash, page.round, question, value)  # the store checks it fits
        except StudyStoreError as err:
            raise _json_error(web.HTTPBadRequest, str(err)) from None
        await self._durable()  # saved before it is acknowledged
        return web.json_response({"saved": True, "question": question})

    # --- the game ---
    async def _websocket(self, request: web.Request) -> web.WebSocketResponse:
        session = self._session(request)
        token_hash_ = session.token_hash
        ws = web.WebSocketResponse(heartbeat=HEARTBEAT_S, max_msg_size=self.study.limits.message_bytes)
        await ws.prepare(request)
        peer = f"participant {session.participant}"  # not their address: the study's logs keep no IP address
        before = self._tabs.get(token_hash_)
        self._tabs[token_hash_] = ws
        if before is not None and not before.closed:
            log.info("participant %d opened the session in another tab: it takes over", session.participant)
            with contextlib.suppress(ConnectionResetError, RuntimeError):
                await before.send_json({"type": "taken_over",
                                        "message": "This session is now open in another window; continue there."})
                await before.close()
        await ws.send_json(self._hello(session))

        async def start(message: dict[str, Any]) -> tuple[LiveGame, asyncio.Task[None]] | None:
            game = await self._new_game(token_hash_, ws)
            if game is None:
                return None
            return game, self.host.play(game, ws, self._games[game.uid][2], self._game_ended)

        try:
            ignored = await self.host.tab(ws, peer, lambda: self._allow(token_hash_), start)
        finally:
            if self._tabs.get(token_hash_) is ws:
                del self._tabs[token_hash_]
        log.info("participant %d's connection closed (%d malformed messages ignored)", session.participant, ignored)
        return ws

    def _hello(self, session: Session) -> dict[str, Any]:
        """The current page's game settings (the agent unnamed: the conditions are blind); ``round``
        None if the page has no game."""
        page = self.store.page(session)
        if page.kind != PageKind.game or page.round is None:
            return {"type": "hello", "round": None, "step": session.step}
        rnd = self.store.schedule(session)[page.round]
        layout = self.settings.layouts[rnd.layout]
        seat = self.study.human_seat
        return {"type": "hello", "step": session.step, "round": self._round_view(session, rnd),
                "layout": layout_view(layout), "human_seat": seat, "colour": SEAT_COLOURS[seat],
                "tick_ms": self.study.tick_ms, "horizon_steps": rnd.horizon_steps, "tile_px": self.settings.tile_px,
                "agent": "", "actions": list(C.ACTION_NAMES)}

    async def _new_game(self, token_hash_: str, ws: web.WebSocketResponse) -> LiveGame | None:
        """A game of the session's current round, or None (and the page told why)."""
        session = self.store.session(token_hash_)
        assert session is not None
        page = self.store.page(session)
        if session.finished or page.kind != PageKind.game or page.round is None:
            await ws.send_json({"type": "error", "message": "this page has no game; reload the page"})
            return None
        if self.host.full:
            await ws.send_json({"type": "error", "message": "the server is busy; try again in a minute"})
            return None
        rnd = self.store.schedule(session)[page.round]
        key = build_key(rnd)
        agent = self.settings.agents[key]
        game = LiveGame(self.settings.layouts[rnd.layout], agent.spec, self.study.human_seat, rnd.horizon_steps,
                        self.study.tick_ms, participant=session.participant, tile_px=self.settings.tile_px)
        try:
            self.store.game_started(token_hash_, rnd.index, game.uid)
        except GameLimitError:
            log.warning("participant %d: refused a game over the games per token (%d)", session.participant,
                        self.study.max_games_per_token)
            await ws.send_json({"type": "error", "limit": True,
                                "message": "This link has started as many games as it may. Please contact the"
                                           " researcher."})
            return None
        self.host.open(game, {STUDY_META_KEY: game_study_fields(self.study, session, rnd)})
        self._games[game.uid] = (token_hash_, session.step, key)
        self._live[token_hash_] = game
        what = "practice" if rnd.practice else f"condition {self.study.condition_labels[rnd.condition or 0]!r}"
        log.info("game %s started: participant %d, round %d (%s) on %s", game.uid, session.participant, rnd.index, what,
                 rnd.layout)
        return game

    async def _game_ended(self, game: LiveGame, ended: str, finalized: FinalizedGame | None) -> dict[str, Any]:
        """After a game is recorded: a finished game moves its session on; the ``end`` message's fields."""
        token_hash_, step, _ = self._games.pop(game.uid)
        if self._live.get(token_hash_) is game:
            del self._live[token_hash_]
        session = self.store.session(token_hash_)
        assert session is not None
        rnd = self.store.schedule(session)[self.store.pages(session)[step].round or 0]
        self._scores.setdefault(token_hash_, []).append(_score_row({
            "round": rnd.index, "practice": rnd.practice,
            "condition": "" if rnd.condition is None else self.study.condition_labels[rnd.condition],
            "score": game.score, "ended": ended, "steps": game.t}))
        advanced = False
        try:
            if ended == "finished" and session.step == step and not session.finished:
                self.store.advance(token_hash_, step + 1)
                await self._durable()
                advanced = True
            elif ended == "disconnected" and token_hash_ not in self._tabs and not session.finished:
                self.store.drop(token_hash_, "the tab closed during a game")
        except StudyStoreError as err:
            log.error("participant %d: the session could not record the game's end: %s", session.participant, err)
        return {"advanced": advanced}

    # --- the researcher ---
    async def _researcher_page(self, request: web.Request) -> web.FileResponse:
        return web.FileResponse(STATIC_DIR / "researcher.html")

    async def _progress(self, request: web.Request) -> web.Response:
        return web.json_response(self.progress())

    def progress(self) -> dict[str, Any]:
        """Every session: its participant, page, round, state and scores so far; and the server's counters."""
        labels = self.study.condition_labels
        rows = []
        for s in sorted(self.store.sessions.values(), key=lambda s: s.participant):
            page = self.store.page(s)
            rnd = None if page.round is None else self.store.schedule(s)[page.round]
            live = self._live.get(s.token_hash)
            rows.append({
                "participant": s.participant, "token_hash": s.token_hash[:12], "order": [labels[c] for c in s.order],
                "step": s.step, "pages": len(self.store.pages(s)), "page": page.kind.value,
                "round": None if rnd is None else rnd.index,
                "condition": None if rnd is None else ("practice" if rnd.practice else labels[rnd.condition or 0]),
                "games_started": s.games_started, "finished": s.finished, "dropped": s.dropped,
                "dropped_reason": s.dropped_reason, "connected": s.token_hash in self._tabs,
                "live": None if live is None else {"t": live.t, "horizon_steps": live.horizon_steps, "score": live.score},
                "scores": self._scores.get(s.token_hash, []),
                "started_utc": _utc(s.started_unix_ms), "last_utc": _utc(s.last_unix_ms),
            })
        tokens = self.settings.tokens
        return {"study": self.study.name, "conditions": labels, "sessions": rows,
                "tokens": None if tokens is None else {"total": len(tokens),
                                                       "used": sum(e.used_utc is not None for e in tokens.entries)},
                "stats": self.host.stats.summary() | {"games_live": len(self.host.games)}}

    async def _sweep_idle(self) -> None:
        """Mark dropped the sessions without a tab and without an event for ``drop_after_s``."""
        while True:
            await asyncio.sleep(DROP_SWEEP_S)
            now_ms = time.time() * 1000
            for s in list(self.store.sessions.values()):
                idle = not (s.finished or s.dropped or s.token_hash in self._tabs)
                if idle and now_ms - s.last_unix_ms > self.settings.drop_after_s * 1000:
                    self.store.drop(s.token_hash, f"idle for {self.settings.drop_after_s:.0f} s")
                    log.info("participant %d marked dropped: idle", s.participant)

    # --- running it ---
    async def serve(self, host: str, port: int, ready: Callable[[str], None] | None = None) -> None:
        """Serve until SIGINT or SIGTERM; every live game ends and is recorded, and the store closes."""
        await self.host.serve(self.app, host, port, ready)


def _question_view(q: QuestionConfig) -> dict[str, Any]:
    view: dict[str, Any] = {"id": q.id, "kind": q.kind.value, "text": q.text, "required": q.required}
    if q.kind == QuestionKind.likert:
        assert q.scale is not None  # the schema requires one
        view["points"] = [{"value": v, "label": q.scale.label(v)} for v in q.scale.points]
    else:
        view["max_chars"] = q.max_chars
    return view


def _score_row(row: Mapping[str, Any]) -> dict[str, Any]:
    return {k: row.get(k) for k in ("round", "practice", "condition", "score", "ended", "steps")}


def _utc(unix_ms: int) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(unix_ms / 1000))


def _json_error(kind: type[web.HTTPException], message: str, **fields: Any) -> web.HTTPException:
    return kind(text=json.dumps({"error": message, **fields}), content_type="application/json")


async def _security_headers(request: web.Request, response: web.StreamResponse) -> None:
    for name, value in SECURITY_HEADERS.items():
        response.headers.setdefault(name, value)
