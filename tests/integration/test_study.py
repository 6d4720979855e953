"""``bnash study run`` end to end: the real command in its own process (bound to every interface,
reached through 127.0.0.1 only), six scripted participants at once in real headless Chromium (one
browser, a user context each: six cookie jars) from their token links to the completion code, a
SIGKILL of the server mid-study and a restart from which every session resumes where it was, the
data of the study (store, play split, ``bnash study export``, ``bnash study analyze``), and the bad
inputs: bad and reused tokens, a second browser on the same link, a flood of messages, the games
per token, another participant's data, and a server beyond loopback without tokens or a secret.

The edge cases go through :class:`bnash.study.client.StudyClient`, which makes the page's requests
from Python; the six participants are the page itself, driven by ``study_participant.js``.
"""

from __future__ import annotations

import asyncio
import csv
import json
import os
import signal
import time
from collections import Counter
from collections.abc import Callable, Iterator
from concurrent.futures import Future
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import aiohttp
import numpy as np
import pytest
from browsers import NOT_INSTALLED, chromium_in_background, get_no_redirect, handshake_status, wait_until
from yarl import URL

from bnash.cli import main
from bnash.data.replay import replay
from bnash.data.trials import load_play_games, load_trials
from bnash.play.quirky_cook import QuirkyCook
from bnash.study.client import StudyClient, study_server_process
from bnash.study.design import williams_square
from bnash.study.store import STUDY_META_KEY, read_store
from bnash.study.tokens import token_hash

pytestmark = pytest.mark.slow

TICK_MS, HORIZON = 40, 40  # a game of 1.6 s
PARTICIPANTS = 6  # in Chromium, at once
EDGE_TOKENS = 4  # for the Python clients: a second browser, a flood, the games per token, a stranger
STARTUP_S = 180  # the machine's two cores are shared: imports can be slow
DONE_S = 150  # the six participants' whole study, kill and restart included
CODE = "ITEST-CODE"
STUDY_YAML = f"""
name: itest
conditions:
  - {{name: sp, kind: policy, policy: ppo_sp}}
  - {{name: noop, kind: policy, policy: "noop(ppo_sp,0.5)"}}
rounds_per_condition: 1
horizon_steps: {HORIZON}
tick_ms: {TICK_MS}
practice: {{rounds: 1}}
questions:
  - {{id: fluency, kind: likert, text: "The team worked fluently together.",
      scale: {{min: 1, max: 5, labels: [Disagree, Agree]}}}}
  - {{id: comments, kind: text, text: "Anything you noticed?", required: false, max_chars: 200}}
end: {{completion_code: {CODE}}}
"""
BOT = (Path(__file__).parent / "study_participant.js").read_text()
# Background pages must keep their timers: every participant's window runs at once.
BROWSER_FLAGS = ("--disable-background-timer-throttling", "--disable-renderer-backgrounding",
                 "--disable-backgrounding-occluded-windows")


@dataclass
class Run:
    """The study's files, its tokens and secret, and the server now serving it."""

    tmp: Path
    tokens: list[str]
    secret: str
    stack: ExitStack = field(default_factory=ExitStack)
    url: str = ""  # through 127.0.0.1, with its trailing /
    pid: int = 0
    logs: list[Path] = field(default_factory=list)

    @property
    def overrides(self) -> list[str]:
        return [f"hydra.searchpath=[file://{self.tmp / 'conf'}]", "study=itest", f"study_dir={self.tmp / 'study'}",
                f"data_dir={self.tmp / 'data'}"]

    @property
    def study_dir(self) -> Path:
        return self.tmp / "study"

    @property
    def data_dir(self) -> Path:
        return self.tmp / "data"

    def start(self, host: str) -> None:
        log = self.tmp / f"server{len(self.logs)}.log"
        self.logs.append(log)
        url, self.pid = self.stack.enter_context(study_server_process(
            [*self.overrides, f"host={host}", "agent_processes=1", "seed=0"], log, STARTUP_S))
        self.url = url.replace("0.0.0.0", "127.0.0.1")

    def kill(self) -> None:
        os.kill(self.pid, signal.SIGKILL)
        wait_until(lambda: _gone(self.pid), 30, "the killed server to be gone")

    def get(self, path: str, headers: dict[str, str] | None = None,
            method: str = "GET", body: bytes | None = None) -> tuple[int, dict[str, str], bytes]:
        """The status, headers and body of ``path``, without following a redirect."""
        return get_no_redirect(self.url + path.lstrip("/"), headers, method, body)

    @property
    def bearer(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.secret}"}

    def progress(self) -> dict[str, Any]:
        status, _, body = self.get("/api/researcher/progress", self.bearer)
        assert status == 200, body
        return json.loads(body)


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1].startswith("Z")  # reaped later by its Popen
    except (FileNotFoundError, IndexError):
        return True


@pytest.fixture(scope="module")
def chromium() -> Iterator[Future[Any] | None]:
    """Chromium, launched in a thread while the server starts; user contexts (BiDi) give each
    participant a cookie jar of its own in one browser."""
    yield from chromium_in_background(BROWSER_FLAGS, bidi=True)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory, chromium: Future[Any] | None) -> Iterator[Run]:
    tmp = tmp_path_factory.mktemp("study")
    (tmp / "conf" / "study").mkdir(parents=True)
    (tmp / "conf" / "study" / "itest.yaml").write_text(STUDY_YAML)
    made = Run(tmp, [], "")
    main(["study", "tokens", *made.overrides, f"n={PARTICIPANTS + EDGE_TOKENS}"])
    with (made.study_dir / "private" / "links.csv").open(newline="") as f:
        made.tokens = [row["link"].split("token=")[1] for row in csv.DictReader(f)]
    made.secret = (made.study_dir / "private" / "researcher_secret.txt").read_text().strip()
    with made.stack:
        made.start("0.0.0.0")
        yield made


@pytest.fixture(scope="module")
def browser(chromium: Future[Any] | None) -> Any:
    if chromium is None:
        pytest.skip(NOT_INSTALLED)
    return chromium.result(timeout=STARTUP_S)


def _client_run(coro: Callable[[], Any]) -> Any:
    return asyncio.run(coro())


# --- access: beyond loopback, nothing answers without a participant's cookie or the researcher's secret ---


def test_beyond_loopback_no_page_or_api_answers_without_a_token_or_the_secret(run: Run) -> None:
    for path in ("/", "/study", "/study?token=", "/static/game.js", "/study-static/study.js", "/api/study/page",
                 "/api/games", "/api/stats", "/api/setup", "/ws", "/researcher", "/api/researcher/progress"):
        status, _, _ = run.get(path)
        assert status in (401, 403), path
        assert run.get(path, {"Authorization": "Bearer not-the-secret-at-all"})[0] in (401, 403), path
    assert run.get("/api/study/advance", method="POST", body=b'{"step": 0}')[0] == 401

    assert handshake_status(run.url.replace("http://", "ws://") + "study/ws") == 401
    # The researcher's secret opens the researcher's routes; bnash play's API does not exist here.
    assert run.get("/api/researcher/progress", run.bearer)[0] == 200
    assert run.get("/api/games", run.bearer)[0] == 404 and run.get("/api/stats", run.bearer)[0] == 404
    status, headers, _ = run.get(f"/researcher?key={run.secret}")
    assert status == 303 and headers["Location"] == "/researcher"
    cookie = headers["Set-Cookie"]
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie and run.secret not in cookie
    assert run.get("/researcher", {"Cookie": cookie.split(";")[0]})[0] == 200


def test_bad_and_reused_tokens_are_refused_and_a_second_browser_takes_over(run: Run) -> None:
    token = run.tokens[PARTICIPANTS]

    async def scenario() -> dict[str, Any]:
        async with StudyClient(run.url) as first, StudyClient(run.url) as second, StudyClient(run.url) as third:
            bad = [await first.open_link(t) for t in ("x" * 43, "not a token", token[:-1] + ("A" if token[-1] != "A" else "B"))]
            assert await first.open_link(token) == 200
            assert first.http.cookie_jar.filter_cookies(URL(run.url))["bnash_study"].value
            page = await first.page()
            assert page["kind"] == "consent" and "participant" not in page and "token_hash" not in json.dumps(page)
            await first.advance(page["step"])
            _, page = await first.advance(page["step"] + 1)
            assert page["kind"] == "game" and page["round"]["practice"]
            # The first browser plays; the second opens the same link: it takes over, the first is told.
            ws = await first.http.ws_connect(first.ws_url)
            assert (await ws.receive_json())["round"]["index"] == 0
            await ws.send_json({"type": "start"})
            assert (await ws.receive_json())["type"] == "state"
            assert await second.open_link(token) == 200
            assert (await second.page())["step"] == page["step"]  # the same session, where it was
            walk_task = asyncio.ensure_future(second.walk(QuirkyCook(), np.random.default_rng(0),
                                                          answer=lambda q, r: 2 if q["kind"] == "likert" else "again"))
            told = None
            async for msg in ws:
                data = json.loads(msg.data)
                if data["type"] in ("taken_over", "end"):
                    told = told or data["type"]
            walk = await walk_task
            reused = await third.open_link(token)  # the session is finished: its link is spent
            return {"bad": bad, "told": told, "walk": walk, "reused": reused, "closed": ws.closed,
                    "end_page": (await second.page())["kind"]}

    out = _client_run(scenario)
    assert out["bad"] == [403, 403, 403]
    assert out["told"] == "taken_over" and out["closed"]
    assert out["walk"].completion_code == CODE and out["end_page"] == "end"
    assert out["reused"] == 403
    session = read_store(run.study_dir).sessions[token_hash(token)]
    assert session.finished and not session.dropped and session.games_started == 4  # the game taken over, then 3


def test_a_flood_is_rate_limited_a_bad_message_ignored_and_the_games_per_token_kept(run: Run) -> None:
    flood_token, limit_token = run.tokens[PARTICIPANTS + 1], run.tokens[PARTICIPANTS + 2]
    before = run.progress()["stats"]

    async def flood() -> tuple[int, int]:
        async with StudyClient(run.url) as client:
            assert await client.open_link(flood_token) == 200
            async with client.http.ws_connect(client.ws_url) as ws:
                await ws.receive_json()  # hello
                await ws.send_str("{not json")
                for _ in range(2000):
                    await ws.send_str(json.dumps({"type": "action", "action": "north"}))
                await asyncio.sleep(1.5)  # the bucket refills
                await ws.send_str("x" * 20_000)  # over limits.message_bytes: the server drops the connection
                closed = await ws.receive()
            return closed.type, (await client.page())["step"]  # the session goes on

    start = time.monotonic()
    closed, step = _client_run(flood)
    assert closed in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.ERROR) and step == 0
    stats = run.progress()["stats"]
    assert stats["rate_limited"] - before["rate_limited"] > 1000  # at 40 a second, most of 2,000 are dropped
    assert stats["ignored_messages"] > before["ignored_messages"]
    assert time.monotonic() - start < 30  # and the server kept answering

    async def limit() -> str:
        async with StudyClient(run.url) as client:
            assert await client.open_link(limit_token) == 200
            page = await client.page()
            for _ in range(2):
                _, page = await client.advance(page["step"])
            allowed = 3 + 2  # the schedule's games plus two for reloads
            for _ in range(allowed):  # each game left after two steps: the round is played again
                game = await client.play(QuirkyCook(), np.random.default_rng(0), leave_after_steps=2)
                assert game.end is None and (await client.page())["step"] == page["step"]
            with pytest.raises(RuntimeError, match="as many games as it may"):
                await client.play(QuirkyCook(), np.random.default_rng(0))
            return (await client.page())["kind"]

    assert _client_run(limit) == "game"
    session = read_store(run.study_dir).sessions[token_hash(limit_token)]
    assert session.games_started == 5 and not session.finished


def test_a_participant_sees_only_their_own_session(run: Run) -> None:
    mine, theirs = run.tokens[PARTICIPANTS + 3], run.tokens[PARTICIPANTS]
    their_hash = token_hash(theirs)

    async def stranger() -> dict[str, Any]:
        async with StudyClient(run.url) as client:
            assert await client.open_link(mine) == 200
            cookie = client.http.cookie_jar.filter_cookies(URL(run.url))["bnash_study"].value
            # No route takes a session's id: naming another's is ignored, and only the researcher sees everyone.
            async with client.http.get(f"{run.url}api/study/page", params={"participant": "0", "token_hash": their_hash}) as r:
                page = await r.json()
            async with client.http.get(f"{run.url}api/researcher/progress") as r:
                researcher = r.status
            async with client.http.get(f"{run.url}researcher") as r:
                researcher_page = r.status
            forged = [run.get("/api/study/page", {"Cookie": f"bnash_study={value}"})[0]
                      for value in (their_hash, token_hash(theirs + "x"), cookie[:-1] + ("0" if cookie[-1] != "0" else "1"))]
            return {"page": page, "researcher": researcher, "researcher_page": researcher_page, "forged": forged}

    out = _client_run(stranger)
    assert out["page"]["kind"] == "consent" and out["page"]["step"] == 0  # my own session (theirs is finished)
    assert out["researcher"] == 401 and out["researcher_page"] == 401
    assert out["forged"] == [401, 401, 401]


# --- six participants in Chromium, through a SIGKILL of the server ---


def _window(browser: Any) -> str:
    return browser.browsing_context.create(type="window", user_context=browser.browser.create_user_context())


def _bots(browser: Any, windows: list[str], script: str) -> list[Any]:
    out = []
    for w in windows:
        browser.switch_to.window(w)
        out.append(browser.execute_script(script))
    return out


def _start_bots(browser: Any, windows: list[str]) -> None:
    for i, w in enumerate(windows):
        browser.switch_to.window(w)
        wait_until(lambda: browser.execute_script("return !!(window.bnashStudy && window.bnashStudy.page)"), 30,
              "the study page to load")
        browser.execute_script(BOT, i)


def test_six_participants_in_chromium_through_a_server_kill(run: Run, browser: Any) -> None:
    tokens = run.tokens[:PARTICIPANTS]
    windows = [_window(browser) for _ in tokens]
    for w, token in zip(windows, tokens, strict=True):
        browser.switch_to.window(w)
        browser.get(f"{run.url}study?token={token}")
        assert browser.current_url == f"{run.url}study"  # the token left the address bar
    _start_bots(browser, windows)
    hashes = {token_hash(t) for t in tokens}

    def mid_study() -> bool:  # some have answered questions while others are in a game
        sessions = [s for s in run.progress()["sessions"] if s["token_hash"] in {h[:12] for h in hashes}]
        playing = any(s["live"] and 1 <= s["live"]["t"] < HORIZON - 10 for s in sessions)  # a step journalled
        return playing and sum((s["round"] or 0) >= 2 for s in sessions) >= 2

    wait_until(mid_study, DONE_S, "the participants to be mid-study")
    run.kill()
    acked = _bots(browser, windows, "return window.bnashStudy.acked")
    before = read_store(run.study_dir)
    games_before = {g["uid"]: g for g in load_play_games(run.data_dir, "cramped_room")}
    for token, answers in zip(tokens, acked, strict=True):  # every acknowledged answer is in the store
        saved = {(a.round, a.question): a.value for a in before.answers.values() if a.token_hash == token_hash(token)}
        assert all(saved[a["round"], a["question"]] == a["value"] for a in answers), (answers, saved)
    assert sum(map(len, acked)) >= 2

    run.start("127.0.0.1")  # the default host; the browsers' cookies still hold (127.0.0.1, the same key)
    for w, token in zip(windows, tokens, strict=True):
        browser.switch_to.window(w)
        browser.get(f"{run.url}study")
        wait_until(lambda: browser.execute_script("return !!(window.bnashStudy && window.bnashStudy.page)"), 30,
              "the study page to load")
        assert browser.execute_script("return window.bnashStudy.page.step") == before.sessions[token_hash(token)].step
    after = read_store(run.study_dir)
    assert {k: v.value for k, v in after.answers.items()} == {k: v.value for k, v in before.answers.items()}
    games_after = {g["uid"]: g for g in load_play_games(run.data_dir, "cramped_room")}
    assert all(games_after[uid] == g for uid, g in games_before.items())  # every game played is kept
    assert any(g["ended"] == "recovered" for g in games_after.values())  # the games the kill cut, from their journals
    _start_bots(browser, windows)

    # A reload during a game: that game ends as disconnected and the round is played again.
    browser.switch_to.window(windows[0])
    wait_until(lambda: browser.execute_script("return window.bnash.playing || window.bnashBot.done"), DONE_S,
          "participant 0 to play")
    if not browser.execute_script("return window.bnashBot.done"):
        step = browser.execute_script("return window.bnashStudy.page.step")
        browser.refresh()
        wait_until(lambda: browser.execute_script("return !!(window.bnashStudy && window.bnashStudy.page)"), 30, "the reload")
        assert browser.execute_script("return window.bnashStudy.page.step") == step
        browser.execute_script(BOT, 0)

    def codes() -> list[str] | None:
        done = _bots(browser, windows, "return window.bnashBot.done ? window.bnashBot.code : null")
        return done if all(done) else None

    assert wait_until(codes, DONE_S, "every participant's completion code") == [CODE] * PARTICIPANTS
    # The researcher's page draws every session.
    page = _window(browser)
    browser.switch_to.window(page)
    browser.get(f"{run.url}researcher?key={run.secret}")
    assert browser.current_url == f"{run.url}researcher"
    rows = wait_until(lambda: browser.execute_script("return document.querySelectorAll('#rows tr').length"), 15, "the table")
    assert rows == len(read_store(run.study_dir).sessions)


def test_the_data_are_complete_and_counterbalanced(run: Run, capsys: pytest.CaptureFixture[str]) -> None:
    state = read_store(run.study_dir)
    labels = ["sp", "noop"]
    browsers = [state.sessions[token_hash(t)] for t in run.tokens[:PARTICIPANTS]]
    assert all(s.finished for s in browsers)
    square = williams_square(2)
    assert all(s.order == square[s.participant % len(square)] for s in state.sessions.values())
    assert Counter(s.order for s in browsers) == {(0, 1): 3, (1, 0): 3}  # six participants in turn: each row 3 times
    games = load_play_games(run.data_dir, "cramped_room")
    fields = [g[STUDY_META_KEY] for g in games]
    assert all(f["name"] == "itest" for f in fields)
    for s in browsers:
        mine = [(g, g[STUDY_META_KEY]) for g in games if g[STUDY_META_KEY]["token_hash"] == s.token_hash]
        assert all(g["participant"] == s.participant == f["participant"] for g, f in mine)  # the journal's participant
        counted = {f["round"]: (g, f) for g, f in mine if g["ended"] == "finished"}
        assert sorted(counted) == [0, 1, 2]  # practice, then both conditions
        assert counted[0][1]["practice"] and counted[0][1]["condition"] == ""
        assert [counted[r][1]["condition"] for r in (1, 2)] == [labels[c] for c in s.order]  # the Latin square's order
        assert [counted[r][1]["position"] for r in (1, 2)] == [0, 1]
        answers = {(a.round, a.question) for a in state.answers.values() if a.token_hash == s.token_hash}
        assert answers == {(r, q) for r in (1, 2) for q in ("fluency", "comments")}
    assert replay(load_trials(run.data_dir, "cramped_room", "play")).exact  # every recorded game replays exactly

    main(["study", "export", *run.overrides])
    out = run.study_dir / "export"
    tables = {name: list(csv.DictReader((out / f"{name}.csv").open(newline=""))) for name in ("sessions", "games", "answers")}
    assert len(tables["sessions"]) == len(state.sessions)
    assert len(tables["games"]) == len(games)
    assert len(tables["answers"]) == len(state.answers)
    assert any("\n" in a["value"] for a in tables["answers"])  # the comments' newlines survive the CSV
    assert (out / "data_dictionary.md").is_file()
    capsys.readouterr()


def test_bnash_study_analyze_writes_its_report_with_a_child_run_per_participant(run: Run) -> None:
    from bnash import tracking

    mlruns = run.tmp / "mlruns"
    main(["study", "analyze", *run.overrides, f"tracking.root={mlruns}"])
    out = run.study_dir / "analysis"
    assert {"analysis.json", "analysis.md", "returns_by_condition.png", "likert.png"} <= {p.name for p in out.iterdir()}
    result = json.loads((out / "analysis.json").read_text())
    tracking.configure(mlruns)
    runs = tracking.search_runs("bnash-study", root=mlruns)
    children = [r for r in runs if r.data.tags.get("kind") == "study_participant"]
    assert len([r for r in runs if r.data.tags.get("kind") == "study_analysis"]) == 1
    assert len(children) == result["participants"]["analysed"] == PARTICIPANTS + 1  # the six and the second browser's


# --- before serving, and the logs ---


@pytest.mark.parametrize("missing", ["tokens", "secret"])
def test_beyond_loopback_it_refuses_to_start_without_tokens_or_the_secret(run: Run, missing: str, tmp_path: Path) -> None:
    study_dir = tmp_path / "study"
    study_dir.mkdir()
    if missing == "secret":  # the token list alone
        (study_dir / "tokens.json").write_text((run.study_dir / "tokens.json").read_text())
    overrides = [o for o in run.overrides if not o.startswith("study_dir=")]
    with pytest.raises(SystemExit) as err:
        main(["study", "run", *overrides, f"study_dir={study_dir}", "host=0.0.0.0", "port=0"])
    text = str(err.value)
    what = "has no participant tokens and no researcher's secret" if missing == "tokens" else "has no researcher's secret"
    assert text.startswith("bnash study run: host=0.0.0.0 serves beyond this machine") and what in text, text
    assert "\n" not in text


def test_no_raw_token_or_secret_is_logged(run: Run) -> None:
    logs = "".join(p.read_text() for p in run.logs)
    assert "bnash study run: serving" in logs
    assert not any(t in logs for t in run.tokens) and run.secret not in logs
