"""A Python participant for a ``bnash study run`` server: the requests the page makes, in the same
order, with a policy pressing the keys in the games (``bnash play``'s :func:`~bnash.play.client.play_remote`).

Benchmarks and tests go through the whole study path with it: the token link (whose cookie the
client keeps), the pages, the answers and the games. :func:`study_server_process` runs the real
command in a process of its own.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import aiohttp
import numpy as np

from bnash.play.client import RemoteGame, play_remote, server_process
from bnash.policies.base import Policy

#: Answers a scripted participant gives: (the question as the page has it, the round) -> a value.
Answerer = Callable[[dict[str, Any], dict[str, Any]], int | str]


def first_point(question: dict[str, Any], rnd: dict[str, Any]) -> int | str:
    """The lowest point of a Likert item, an empty text."""
    return question["points"][0]["value"] if question["kind"] == "likert" else ""


@dataclass
class Walk:
    """What one participant saw: the pages (kinds) in order, the games, and the completion code."""

    pages: list[str] = field(default_factory=list)
    games: list[RemoteGame] = field(default_factory=list)
    completion_code: str | None = None


class StudyClient:
    """One participant: an aiohttp session with its own cookie jar, on the server at ``base_url``."""

    def __init__(self, base_url: str) -> None:
        self.base_url = base_url.rstrip("/")
        # aiohttp's default jar refuses cookies from an IP address such as 127.0.0.1
        self.http = aiohttp.ClientSession(cookie_jar=aiohttp.CookieJar(unsafe=True))

    async def __aenter__(self) -> StudyClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.http.close()

    @property
    def ws_url(self) -> str:
        return self.base_url.replace("http://", "ws://").replace("https://", "wss://") + "/study/ws"

    async def open_link(self, token: str) -> int:
        """Open the participant's link; the status of the page it lands on (200, or a refusal)."""
        async with self.http.get(f"{self.base_url}/study", params={"token": token}) as r:
            return r.status

    async def _json(self, method: str, path: str, body: dict[str, Any] | None = None) -> tuple[int, dict[str, Any]]:
        async with self.http.request(method, self.base_url + path, json=body) as r:
            return r.status, await r.json(content_type=None)

    async def page(self) -> dict[str, Any]:
        status, data = await self._json("GET", "/api/study/page")
        if status != 200:
            raise RuntimeError(f"/api/study/page answered {status}: {data}")
        return data

    async def advance(self, step: int) -> tuple[int, dict[str, Any]]:
        return await self._json("POST", "/api/study/advance", {"step": step})

    async def answer(self, step: int, question: str, value: int | str) -> tuple[int, dict[str, Any]]:
        return await self._json("POST", "/api/study/answer", {"step": step, "question": question, "value": value})

    async def play(self, player: Policy, rng: np.random.Generator, **kwargs: Any) -> RemoteGame:
        """Play the current page's game (the server picks its round)."""
        return await play_remote(self.ws_url, player, rng, session=self.http, **kwargs)

    async def walk(self, player: Policy, rng: np.random.Generator, answer: Answerer = first_point,
                   max_pages: int = 1000) -> Walk:
        """Go through every page from where the session is to the end page, as the page does."""
        walk = Walk()
        page = await self.page()
        for _ in range(max_pages):
            walk.pages.append(page["kind"])
            if page["kind"] == "end":
                walk.completion_code = page["completion_code"]
                return walk
            if page["kind"] == "game":
                walk.games.append(await self.play(player, rng))
                page = await self.page()
                continue
            if page["kind"] == "questions":
                for q in page["questions"]:
                    status, data = await self.answer(page["step"], q["id"], answer(q, page["round"]))
                    if status != 200:
                        raise RuntimeError(f"answer {q['id']!r} refused ({status}): {data}")
            status, page = await self.advance(page["step"])
            if status != 200:
                raise RuntimeError(f"advance refused ({status}): {page}")
        raise RuntimeError(f"no end page after {max_pages} pages")


@contextlib.contextmanager
def study_server_process(overrides: list[str], log_path: Path, startup_s: float = 180.0,
                         env: dict[str, str] | None = None) -> Iterator[tuple[str, int]]:
    """Run ``bnash study run port=0 <overrides>`` in its own process (see
    :func:`bnash.play.client.server_process`); yield its URL and pid once it serves."""
    with server_process(overrides, log_path, startup_s, env=env, command=("study", "run")) as served:
        yield served
