"""A Python participant for a ``bnash study run`` server: the requests the page makes, in the same
order, with a policy pressing the keys in the games (``bnash play``'s :func:`~bnash.play.client.play_remote`).

Benchmarks and tests go through the whole study path with it: the token link (whose cookie the
client keeps), the pages, the answers and the games. :func:`make_study` writes a study's config in a
folder of its own and its links (what ``bnash study tokens`` writes); :func:`study_server_process`
runs the real command in a process of its own; :func:`walk_participants` takes many participants
through it at once; :func:`researcher_progress` reads the researcher's progress JSON.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import aiohttp
import numpy as np
from omegaconf import OmegaConf

from bnash.config import TrackingConfig
from bnash.play.client import RemoteGame, play_remote, server_process
from bnash.policies.base import Policy
from bnash.study.schema import StudyCommandConfig, StudyConfig
from bnash.study.tokens import LINKS_FILE, SECRET_FILE, private_dir, tokens_command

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
                         env: dict[str, str] | None = None, nice: int = 0) -> Iterator[tuple[str, int]]:
    """Run ``bnash study run port=0 <overrides>`` in its own process (see
    :func:`bnash.play.client.server_process`, whose ``nice`` puts it ahead of the machine's other
    jobs); yield its URL and pid once it serves."""
    with server_process(overrides, log_path, startup_s, nice=nice, env=env, command=("study", "run")) as served:
        yield served


@dataclass(frozen=True)
class LocalStudy:
    """A study in a folder of its own: its config as ``root/conf/study/<name>.yaml``, its files in
    ``root/study`` (tokens, the session log, the analysis), its games in the play split of ``root/data``.

    Attributes:
        command: the ``bnash study`` commands' config of it (the study typed and checked).
        tokens: the participants' raw tokens, in the order of their links.
        secret: the researcher's secret (the progress page and JSON).
    """

    root: Path
    command: StudyCommandConfig
    tokens: list[str]
    secret: str

    @property
    def study(self) -> StudyConfig:
        return self.command.study

    @property
    def overrides(self) -> list[str]:
        """The ``bnash study`` command-line overrides that name this study and its folders."""
        return [f"hydra.searchpath=[file://{self.root / 'conf'}]", f"study={self.study.name}",
                f"study_dir={self.command.study_dir}", f"data_dir={self.command.data_dir}"]


def make_study(root: Path, study_yaml: str, participants: int) -> LocalStudy:
    """Write ``study_yaml`` (a ``conf/study/<name>.yaml``) under ``root``, type and check it as the
    commands do, and write ``participants`` links and the researcher's secret (``bnash study tokens``).
    Its analysis logs to MLflow under ``root/mlruns``.

    Raises:
        ValueError: the study's one-line refusal (an unknown agent or layout, a question without a scale, ...).
    """
    raw = OmegaConf.create(study_yaml)
    study = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(StudyConfig), raw))
    assert isinstance(study, StudyConfig)
    (root / "conf" / "study").mkdir(parents=True, exist_ok=True)
    (root / "conf" / "study" / f"{study.name}.yaml").write_text(study_yaml)
    command = StudyCommandConfig(study=study, study_dir=str(root / "study"), data_dir=str(root / "data"),
                                 n=participants, tracking=TrackingConfig(experiment="bnash-study", root=str(root / "mlruns")))
    tokens_command(command, log=lambda line: None)
    with (private_dir(command.study_dir) / LINKS_FILE).open(newline="", encoding="utf-8") as f:
        tokens = [row["link"].split("token=", 1)[1] for row in csv.DictReader(f)]
    secret = (private_dir(command.study_dir) / SECRET_FILE).read_text().strip()
    return LocalStudy(root, command, tokens, secret)


async def walk_participants(base_url: str, tokens: Sequence[str], players: Sequence[Policy],
                            rngs: Sequence[np.random.Generator], concurrency: int | None = None,
                            answer: Answerer = first_point, on_walk: Callable[[int, Walk], None] | None = None,
                            ) -> list[Walk]:
    """Participant ``i`` opens link ``tokens[i]`` and walks the study with ``players[i]`` pressing the
    keys, each with a client of their own; their walks, in the same order.

    The links are opened one after another in the order given, so on a study without sessions yet
    link i starts participant i's session (and their row of the Latin square follows); then up to
    ``concurrency`` (None: all) walk at once. ``on_walk(i, walk)`` is called as each finishes.

    Raises:
        RuntimeError: a link refused, or a page, answer or game the server refused (naming the participant).
    """
    limit = asyncio.Semaphore(concurrency or len(tokens))
    async with contextlib.AsyncExitStack() as stack:
        clients = [await stack.enter_async_context(StudyClient(base_url)) for _ in tokens]
        for i, (client, token) in enumerate(zip(clients, tokens, strict=True)):
            if (status := await client.open_link(token)) != 200:
                raise RuntimeError(f"participant {i}'s link was refused ({status})")

        async def walk(i: int) -> Walk:
            async with limit:
                try:
                    done = await clients[i].walk(players[i], rngs[i], answer)
                except RuntimeError as err:
                    raise RuntimeError(f"participant {i}: {err}") from err
            if on_walk is not None:
                on_walk(i, done)
            return done

        return list(await asyncio.gather(*(walk(i) for i in range(len(tokens)))))


async def researcher_progress(base_url: str, secret: str) -> dict[str, Any]:
    """The researcher's progress JSON (every session, and the server's counters under ``stats``)."""
    url, headers = base_url.rstrip("/") + "/api/researcher/progress", {"Authorization": f"Bearer {secret}"}
    async with aiohttp.ClientSession() as http, http.get(url, headers=headers) as r:
        if r.status != 200:
            raise RuntimeError(f"/api/researcher/progress answered {r.status}")
        data: dict[str, Any] = await r.json()
        return data
