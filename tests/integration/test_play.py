"""``bnash play`` end to end: the real server (the CLI, in its own process), a real browser
(Debian's headless Chromium through Debian's chromedriver), key presses that move the player in the
server's state, a finished game whose trial replays exactly, and the bad inputs of the issue."""

from __future__ import annotations

import asyncio
import json
import urllib.request
from collections.abc import Iterator
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import aiohttp
import numpy as np
import pandas as pd
import pytest
from browsers import NOT_INSTALLED, chromium_in_background, wait_until

from bnash.cli import main
from bnash.data.replay import replay
from bnash.data.trials import cache_dir, load_play_games, load_trials, parse_trials
from bnash.env import constants as C
from bnash.play.client import RemoteGame, play_remote, server_process
from bnash.play.quirky_cook import QuirkyCook
from bnash.play.recording import CSV_NAME, journal_dir

TICK_MS, HORIZON = 60, 80  # a short game at a fast tick: under 5 s
STARTUP_S = 180  # the machine's two cores are shared with training jobs: imports can be slow

EAST, NORTH = [1, 0], [0, -1]


@dataclass
class Server:
    url: str
    data_dir: Path
    log: Path

    def api(self, path: str) -> Any:
        with urllib.request.urlopen(self.url + path.lstrip("/"), timeout=10) as r:
            return json.loads(r.read())

    @property
    def ws_url(self) -> str:
        return self.url.replace("http://", "ws://") + "ws"


@pytest.fixture(scope="module")
def chromium() -> Iterator[Future[Any] | None]:
    """Chromium, launched in a thread while the server starts (both take seconds on a busy machine)."""
    yield from chromium_in_background()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory, chromium: Future[Any] | None) -> Iterator[Server]:
    tmp = tmp_path_factory.mktemp("play")
    overrides = [f"tick_ms={TICK_MS}", f"horizon_steps={HORIZON}", f"data_dir={tmp / 'data'}", "seed=0", "agent_processes=1"]
    with server_process(overrides, tmp / "server.log", STARTUP_S) as (url, _):
        yield Server(url, tmp / "data", tmp / "server.log")


@pytest.fixture(scope="module")
def browser(chromium: Future[Any] | None) -> Any:
    if chromium is None:
        pytest.skip(NOT_INSTALLED)
    return chromium.result(timeout=STARTUP_S)


def _replays_exactly(data_dir: Path, capsys: pytest.CaptureFixture[str]) -> str:
    """``bnash data replay splits=[play]`` on the recorded games: its output, after checking it passed."""
    main(["data", "replay", f"data_dir={data_dir}", "layouts=[cramped_room]", "splits=[play]"])  # exits non-zero on a mismatch
    return capsys.readouterr().out


def test_the_page_plays_a_game_that_is_recorded_and_replays_exactly(
    server: Server, browser: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    browser.get(server.url)
    start = browser.find_element(By.ID, "start")
    wait_until(start.is_enabled, 30, "the page to say hello")
    assert "you are blue (player 0)" in browser.find_element(By.ID, "setup").text
    start.click()
    wait_until(lambda: browser.execute_script("return window.bnash.playing"), 30, "the first tick on the page")
    games = server.api("/api/games")
    assert len(games) == 1 and games[0]["players"][0]["orientation"] == NORTH  # both start facing north

    def player() -> dict[str, Any]:
        return server.api("/api/games")[0]["players"][0]

    ActionChains(browser).send_keys(Keys.ARROW_RIGHT).perform()
    wait_until(lambda: player()["orientation"] == EAST, 5, "the right arrow to turn the player east")
    ActionChains(browser).send_keys(Keys.ARROW_UP).perform()
    wait_until(lambda: player()["orientation"] == NORTH, 5, "the up arrow to turn the player north")
    # Malformed messages from the page's own socket: logged and ignored, the game goes on.
    browser.execute_script("const ws = window.bnash.ws; ws.send('{not json'); ws.send('[1, 2]');"
                           " ws.send(JSON.stringify({type: 'action', action: 'jump'}));")
    wait_until(lambda: "Game over" in browser.find_element(By.ID, "message").text, 30, "the game to end")
    assert browser.find_elements(By.CSS_SELECTOR, "#belief .type")  # the belief bar, one row per type
    assert browser.find_element(By.ID, "equilibria").text.isdigit()
    shot = tmp_path / "page.png"
    browser.save_screenshot(str(shot))
    assert shot.stat().st_size > 10_000

    log = server.log.read_text()
    assert log.count("ignored a malformed message") == 3, log
    trials = load_trials(server.data_dir, "cramped_room", "play")
    (game,) = load_play_games(server.data_dir, "cramped_room")
    assert game["ended"] == "finished" and game["steps"] == HORIZON == trials.num_transitions
    assert game["human_seat"] == 0 and game["tick_ms"] == TICK_MS and game["agent"]["kind"] == "bayes_nash"
    pressed = trials.joint_action[:, 0].tolist()
    assert C.EAST in pressed and C.NORTH in pressed  # the keys are the human's recorded actions
    assert np.unique(trials.state[:, 0]).size > 1  # and they moved the player (state column 0: its cell)
    assert (trials.state[1:] == trials.next_state[:-1]).all()
    assert f"replayed {HORIZON}/{HORIZON} transitions exactly" in _replays_exactly(server.data_dir, capsys)
    # The 2019 columns read back, through bnash's own 2019 parser, to the same trial.
    frame = pd.read_csv(cache_dir(server.data_dir) / "cramped_room" / CSV_NAME)
    assert len(frame) == HORIZON and {"state", "joint_action", "next_state", "score", "time_left"} <= set(frame.columns)
    parsed = parse_trials(frame, "cramped_room", "play")
    for name in ("state", "next_state", "joint_action", "team_reward", "step"):
        assert np.array_equal(getattr(parsed, name), getattr(trials, name)), name


def test_two_games_at_once_and_a_client_that_leaves_keeps_its_trial(server: Server) -> None:
    before = len(load_play_games(server.data_dir, "cramped_room"))

    async def two_players() -> list[RemoteGame]:
        async with aiohttp.ClientSession() as session:
            return list(await asyncio.gather(
                play_remote(server.ws_url, QuirkyCook(), np.random.default_rng(1), participant=6, session=session),
                play_remote(server.ws_url, QuirkyCook(), np.random.default_rng(2), participant=7, leave_after_steps=5,
                            session=session)))

    stayed, left = asyncio.run(two_players())
    assert stayed.end is not None and stayed.end["ended"] == "finished" and left.end is None
    def recorded() -> list[dict[str, Any]] | None:
        games = load_play_games(server.data_dir, "cramped_room")
        return games[before:] if len(games) == before + 2 else None

    games = wait_until(recorded, 30, "both games to be recorded")
    by_participant = {g["participant"]: g for g in games}
    assert by_participant[6]["ended"] == "finished" and by_participant[6]["steps"] == HORIZON
    assert by_participant[7]["ended"] == "disconnected" and 5 <= by_participant[7]["steps"] < HORIZON
    trials = load_trials(server.data_dir, "cramped_room", "play")
    assert replay(trials).exact and trials.num_games == before + 2
    assert sorted(np.unique(trials.worker[trials.game >= before]).tolist()) == [6, 7]
    assert not list(journal_dir(server.data_dir).glob("*.jsonl"))  # every journal finalized and moved to done/
    assert server.api("/api/stats")["games_finished"] == before + 2


@pytest.mark.parametrize(
    ("override", "message"),
    [("agent.policy=no_such_policy", "unknown policy 'no_such_policy'"),
     ("layout=no_such_kitchen", "unknown layout 'no_such_kitchen'")],
)
def test_an_unknown_agent_or_layout_stops_at_start(override: str, message: str, tmp_path: Path) -> None:
    args = ["play", "port=0", f"data_dir={tmp_path}", override]
    if override.startswith("agent."):
        args.append("agent.kind=policy")
    with pytest.raises(SystemExit) as err:
        main(args)
    text = str(err.value)
    assert text.startswith("bnash play: ") and message in text, text
    assert not any(tmp_path.iterdir())  # nothing was served or written
