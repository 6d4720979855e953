"""``bnash play`` beyond loopback: it refuses to start without a secret, and with one every page and
API asks for it; a flood of messages is dropped over the rate. The real server, in its own process,
bound to every interface and reached here through 127.0.0.1 only."""

from __future__ import annotations

import asyncio
import json
import secrets
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import aiohttp
import numpy as np
import pytest
from browsers import get_no_redirect, handshake_status

from bnash.cli import main
from bnash.play.access import COOKIE, SECRET_ENV
from bnash.play.client import play_remote, server_process
from bnash.play.quirky_cook import QuirkyCook

TICK_MS, HORIZON = 60, 40
STARTUP_S = 180


@dataclass
class Served:
    url: str  # through 127.0.0.1
    secret: str
    log: Path

    def get(self, path: str, headers: dict[str, str] | None = None) -> tuple[int, dict[str, str], bytes]:
        """The status, headers and body of GET ``path``, without following a redirect."""
        return get_no_redirect(self.url + path.lstrip("/"), headers)

    @property
    def bearer(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.secret}"}


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    tmp = tmp_path_factory.mktemp("play_access")
    secret = secrets.token_urlsafe(32)
    overrides = ["host=0.0.0.0", f"tick_ms={TICK_MS}", f"horizon_steps={HORIZON}", f"data_dir={tmp / 'data'}",
                 "seed=0", "agent_processes=1", "agent.kind=policy", "agent.policy=ppo_sp"]
    with server_process(overrides, tmp / "server.log", STARTUP_S, env={SECRET_ENV: secret}) as (url, _):
        yield Served(url.replace("0.0.0.0", "127.0.0.1"), secret, tmp / "server.log")


def test_without_the_secret_no_page_or_api_answers(served: Served) -> None:
    for path in ("/", "/static/play.js", "/api/games", "/api/stats", "/api/setup"):
        status, _, _ = served.get(path)
        assert status == 401, path
        assert served.get(path, {"Authorization": "Bearer not-the-secret-at-all"})[0] == 401, path

    assert handshake_status(served.url.replace("http://", "ws://") + "ws") == 401


def test_the_secret_opens_every_route_and_the_link_sets_a_cookie_without_the_key(served: Served) -> None:
    assert served.get("/api/games", served.bearer)[0] == 200
    assert served.get("/", served.bearer)[0] == 200
    assert served.get(f"/?key={served.secret[:-1]}x")[0] == 401  # a wrong key is no key
    status, headers, _ = served.get(f"/?key={served.secret}&participant=3")
    assert status == 303 and headers["Location"] == "/?participant=3"  # the key leaves the address bar
    cookie = headers["Set-Cookie"]
    assert cookie.startswith(f"{COOKIE}=") and "HttpOnly" in cookie and "SameSite=Strict" in cookie
    assert served.secret not in cookie  # the cookie proves the secret, it does not carry it
    value = cookie.split(";")[0]
    assert served.get("/static/play.js", {"Cookie": value})[0] == 200
    assert json.loads(served.get("/api/setup", {"Cookie": value})[2])["horizon_steps"] == HORIZON


def test_a_game_plays_with_the_secret_and_a_flood_is_dropped_over_the_rate(served: Served) -> None:
    ws_url = served.url.replace("http://", "ws://") + "ws"
    game = asyncio.run(play_remote(ws_url, QuirkyCook(), np.random.default_rng(0), headers=served.bearer))
    assert game.end is not None and game.end["ended"] == "finished" and game.end["recorded"]

    async def flood() -> None:
        async with aiohttp.ClientSession() as session, session.ws_connect(ws_url, headers=served.bearer) as ws:
            await ws.receive_json()  # hello
            for _ in range(2000):
                await ws.send_str(json.dumps({"type": "action", "action": "north"}))
            await asyncio.sleep(0.5)

    before = json.loads(served.get("/api/stats", served.bearer)[2])["rate_limited"]
    start = time.monotonic()
    asyncio.run(flood())
    stats = json.loads(served.get("/api/stats", served.bearer)[2])
    assert stats["rate_limited"] - before > 1000  # at 60 a second, most of 2,000 sent at once are dropped
    assert time.monotonic() - start < 30  # and the server kept answering


def test_the_secret_is_never_logged(served: Served) -> None:
    served.get(f"/?key={served.secret}")
    assert served.secret not in served.log.read_text()


@pytest.mark.parametrize(("secret", "message"), [
    (None, "host=0.0.0.0 serves beyond this machine: set BNASH_PLAY_SECRET"),
    ("short", "BNASH_PLAY_SECRET must be at least 16 characters, got 5"),
])
def test_beyond_loopback_it_refuses_to_start_without_a_long_enough_secret(
        secret: str | None, message: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    if secret is None:
        monkeypatch.delenv(SECRET_ENV, raising=False)
    else:
        monkeypatch.setenv(SECRET_ENV, secret)
    with pytest.raises(SystemExit) as err:
        main(["play", "host=0.0.0.0", "port=0", f"data_dir={tmp_path}"])
    text = str(err.value)
    assert text.startswith("bnash play: ") and message in text and "\n" not in text, text
    assert not any(tmp_path.iterdir())
