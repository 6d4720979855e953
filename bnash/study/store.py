"""The study store: participants' sessions and answers, saved as they happen, rebuilt on start.

One file, ``<study_dir>/study_log.jsonl``, append-only JSON lines: a header line, then one line
per event. Every line is flushed when written and, by default, fsynced (the events are few: a page
turned, an answer given, a game started), so an answer the server has acknowledged survives a crash
of the server or of the machine; see ``background_sync`` for the server's event loop. On open the
store replays the log to rebuild its state with the same checks the live calls make, dropping a
torn last line (a crash mid-write) from the file before it appends again. While open it holds the
log's lock file, so a second server on the same study refuses to start. :func:`read_store` reads a
log without the lock (export, analysis, a live server's researcher tools).

Events (``kind``, then fields; every event of a session has ``token_hash`` and ``unix_ms``):

========== =====================================================================================
header     ``format``, ``version``, ``study`` (the study's name), ``created_utc``
session    a session started: ``participant`` (index from 0, in the order sessions start), ``order``
step       the session moved to page ``step`` (an index into :func:`bnash.study.design.participant_pages`)
game       a game of schedule round ``round`` started, its play-journal ``uid``
answer     question ``question`` of round ``round`` answered ``value`` (an int on a Likert scale, or text)
dropped    the participant left unfinished (``reason``)
resumed    the participant came back (a reload, a new connection); any event of the session resumes it
finished   the session reached its end page
========== =====================================================================================

A later answer to the same (round, question) replaces the earlier one in the state; the log keeps both.

Games themselves are recorded by ``bnash play``'s recording (:mod:`bnash.play.recording`) into the
play split. A study game's journal header and its entry in ``play_games.json`` carry
``STUDY_META_KEY: {...}`` with the fields of :data:`GAME_STUDY_FIELDS` (built by
:func:`game_study_fields`); the journal's ``participant`` is the session's participant index, so the
2019 format's integer ``workerid_num`` stays an integer and the token hash identifies the person.

Concurrency: a :class:`StudyStore` is not thread-safe. One writer, the study server's asyncio event
loop, calls its methods; only :meth:`StudyStore.sync` may be called from another thread.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any, Final

from filelock import FileLock, Timeout

from bnash.play.recording import STUDY_META_KEY  # a study game's entry in play_games.json and its journal header
from bnash.study.design import Page, PageKind, Round, participant_order, participant_pages, participant_schedule
from bnash.study.schema import QuestionKind, StudyConfig

STORE_FORMAT: Final = "bnash-study-log"
STORE_VERSION: Final = 1
LOG_FILE: Final = "study_log.jsonl"
EVENT_KINDS: Final = ("header", "session", "step", "game", "answer", "dropped", "resumed", "finished")

# --- a study game's fields in the play split's metadata ---
META_NAME: Final = "name"
META_TOKEN_HASH: Final = "token_hash"
META_PARTICIPANT: Final = "participant"
META_ROUND: Final = "round"
META_PRACTICE: Final = "practice"
META_CONDITION: Final = "condition"
META_CONDITION_INDEX: Final = "condition_index"
META_POSITION: Final = "position"
META_REPEAT: Final = "repeat"
#: Each field of a study game's ``STUDY_META_KEY`` entry: (type, meaning). The export's data dictionary reads it.
GAME_STUDY_FIELDS: Final[Mapping[str, tuple[str, str]]] = {
    META_NAME: ("str", "the study's name (conf/study/<name>.yaml)"),
    META_TOKEN_HASH: ("str", "SHA-256 (hex) of the participant's token: who played, pseudonymously"),
    META_PARTICIPANT: ("int", "the participant's index, from 0, in the order sessions started"),
    META_ROUND: ("int", "the game's round in the participant's schedule, from 0 (practice rounds first)"),
    META_PRACTICE: ("bool", "a practice round with the fixed partner, not a condition"),
    META_CONDITION: ("str", "the condition's label (empty for practice)"),
    META_CONDITION_INDEX: ("int", "the condition's index in the study's conditions (-1 for practice)"),
    META_POSITION: ("int", "the condition's place in the participant's order, from 0 (-1 for practice)"),
    META_REPEAT: ("int", "rounds of the same condition (or of practice) the participant played before this one"),
}


class StudyStoreError(ValueError):
    """A store that cannot open, or an event that does not fit the sessions (named, in one line)."""


class GameLimitError(StudyStoreError):
    """A token that has started as many games as the study allows (``limits.games_per_token``)."""


@dataclass(frozen=True)
class Session:
    """One participant's session, as the log has it so far."""

    token_hash: str
    participant: int  # index from 0, in the order sessions started: their row of the Latin square
    order: tuple[int, ...]  # the conditions' indices in the order played
    started_unix_ms: int
    step: int = 0  # the current page (index into participant_pages)
    games: tuple[tuple[int, str], ...] = ()  # (round, journal uid) of every game started, in order
    dropped: bool = False  # left unfinished; the next event of the session clears it
    dropped_reason: str = ""
    finished_unix_ms: int | None = None
    last_unix_ms: int = 0  # the time of the session's latest event

    @property
    def finished(self) -> bool:
        return self.finished_unix_ms is not None

    @property
    def games_started(self) -> int:
        return len(self.games)


@dataclass(frozen=True)
class Answer:
    """One answer: a point of a Likert scale (int) or free text (str)."""

    token_hash: str
    participant: int
    round: int  # the schedule round it follows
    question: str  # the question's id
    value: int | str
    unix_ms: int


@dataclass
class StoreState:
    """Sessions by token hash and the latest answer of each (token hash, round, question)."""

    study: str
    sessions: dict[str, Session] = field(default_factory=dict)
    answers: dict[tuple[str, int, str], Answer] = field(default_factory=dict)

    def check(self, event: Mapping[str, Any]) -> None:
        """Raise StudyStoreError if ``event`` does not fit the sessions; change nothing."""
        kind = event.get("kind")
        if kind not in EVENT_KINDS or kind == "header":
            raise StudyStoreError(f"unknown event kind {kind!r}; kinds are {', '.join(EVENT_KINDS[1:])}")
        hash_ = event.get("token_hash")
        if not isinstance(hash_, str) or not isinstance(event.get("unix_ms"), int):
            raise StudyStoreError(f"a {kind} event needs token_hash (str) and unix_ms (int)")
        session = self.sessions.get(hash_)
        if kind == "session":
            if session is not None:
                raise StudyStoreError(f"participant {session.participant} already has a session for that token")
            order = event.get("order")
            if event.get("participant") != len(self.sessions) or not isinstance(order, list) \
                    or sorted(order) != list(range(len(order))):
                raise StudyStoreError(f"a new session must be participant {len(self.sessions)} with an order of"
                                      f" 0..n-1, got {event.get('participant')!r}, {order!r}")
            return
        if session is None:
            raise StudyStoreError(f"a {kind} event for a token without a session")
        if session.finished:
            raise StudyStoreError(f"participant {session.participant}'s session is finished: no {kind} after it")
        if kind == "step" and (not isinstance(event.get("step"), int) or event["step"] < session.step):
            raise StudyStoreError(f"participant {session.participant} is at step {session.step}; a step only moves"
                                  f" on, got {event.get('step')!r}")
        if kind in ("game", "answer") and (not isinstance(event.get("round"), int) or event["round"] < 0):
            raise StudyStoreError(f"a {kind} needs a round index >= 0, got {event.get('round')!r}")
        if kind == "game" and not isinstance(event.get("uid"), str):
            raise StudyStoreError(f"a game needs its journal uid, got {event.get('uid')!r}")
        if kind == "answer":
            value = event.get("value")
            if not isinstance(event.get("question"), str) or isinstance(value, bool) or not isinstance(value, int | str):
                raise StudyStoreError(f"an answer needs a question id and an int or str value, got {value!r}")

    def apply(self, event: Mapping[str, Any]) -> None:
        """Change the state by ``event`` (already checked)."""
        kind, hash_, now = event["kind"], event["token_hash"], event["unix_ms"]
        if kind == "session":
            self.sessions[hash_] = Session(hash_, event["participant"], tuple(event["order"]), now, last_unix_ms=now)
            return
        s = replace(self.sessions[hash_], dropped=False, dropped_reason="", last_unix_ms=now)  # any event resumes
        if kind == "step":
            s = replace(s, step=event["step"])
        elif kind == "game":
            s = replace(s, games=(*s.games, (event["round"], event["uid"])))
        elif kind == "answer":
            key = (hash_, event["round"], event["question"])
            self.answers[key] = Answer(hash_, s.participant, event["round"], event["question"], event["value"], now)
        elif kind == "dropped":
            s = replace(s, dropped=True, dropped_reason=str(event.get("reason", "")))
        elif kind == "finished":
            s = replace(s, finished_unix_ms=now)
        self.sessions[hash_] = s


def log_path(study_dir: str | Path) -> Path:
    return Path(study_dir) / LOG_FILE


def _parse_log(path: Path) -> tuple[dict[str, Any], list[dict[str, Any]], int]:
    """The header, the events, and the byte length of the log's whole lines (a torn last line after it).

    Raises:
        StudyStoreError: a whole line that is not JSON, or no header of this format.
    """
    data = path.read_bytes()
    whole = data.rfind(b"\n") + 1
    lines = data[:whole].splitlines()
    tail = data[whole:]
    records = []
    for n, line in enumerate(lines):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            raise StudyStoreError(f"{path}: line {n + 1} is not JSON (a whole line: not a crash's torn last line)") from None
    if tail.strip():
        try:
            records.append(json.loads(tail))  # all but its newline was written: keep it
            whole = len(data)
        except json.JSONDecodeError:
            pass  # the torn last line of a crash
    if not records or records[0].get("kind") != "header" or records[0].get("format") != STORE_FORMAT \
            or records[0].get("version") != STORE_VERSION:
        raise StudyStoreError(f"{path} is not a {STORE_FORMAT} v{STORE_VERSION} log")
    return records[0], records[1:], whole


def _replay(path: Path, header: dict[str, Any], events: list[dict[str, Any]]) -> StoreState:
    state = StoreState(str(header["study"]))
    for n, event in enumerate(events):
        try:
            state.check(event)
        except StudyStoreError as err:
            raise StudyStoreError(f"{path}: event {n + 1}: {err}") from None
        state.apply(event)
    return state


def read_store(study_dir: str | Path) -> StoreState:
    """The state of the study's log, read without its lock and without touching the file (a torn
    last line is skipped); an empty state if there is no log yet."""
    path = log_path(study_dir)
    if not path.is_file():
        return StoreState(study="")
    header, events, _ = _parse_log(path)
    return _replay(path, header, events)


def _now_ms() -> int:
    return int(time.time() * 1000)


class StudyStore:
    """The study's sessions and answers: look-ups, and one method per event, each saved when it returns.

    Open one per study (``StudyStore(study_dir, study)``) and :meth:`close` it at shutdown. The live
    calls check what they are given against the study (a known question, a value on its scale, a
    step within the pages, the games a token may start) and raise :class:`StudyStoreError`, in one
    line, before writing anything.

    With ``background_sync`` the store never fsyncs by itself (an fsync can take a second on a busy
    disk, and must not hold up a game's tick): the server calls :meth:`sync` from a thread of its own,
    as it does for the play journals, and each line still reaches the OS when written, so only a
    crash of the machine can lose the events since the last sync.
    """

    def __init__(self, study_dir: str | Path, study: StudyConfig, *, background_sync: bool = False,
                 clock_ms: Callable[[], int] = _now_ms) -> None:
        self.study, self.background_sync, self._clock_ms = study, background_sync, clock_ms
        self.path = log_path(study_dir)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = FileLock(str(self.path) + ".lock", thread_local=False)
        try:
            self._lock.acquire(timeout=0)
        except Timeout:
            raise StudyStoreError(f"{self.path} is open in another process (a study server on this study?)") from None
        try:
            self.state = self._open_log()
        except BaseException:
            self._lock.release()
            raise
        self._sync_lock = threading.Lock()  # a sync and the close never overlap
        self._file: IO[str] = self.path.open("a", encoding="utf-8")

    def _open_log(self) -> StoreState:
        if not self.path.is_file() or self.path.stat().st_size == 0:
            header = {"kind": "header", "format": STORE_FORMAT, "version": STORE_VERSION, "study": self.study.name,
                      "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
            with self.path.open("w", encoding="utf-8") as f:
                f.write(json.dumps(header, separators=(",", ":")) + "\n")
                f.flush()
                os.fsync(f.fileno())
            return StoreState(self.study.name)
        header, events, whole = _parse_log(self.path)
        if header["study"] != self.study.name:
            raise StudyStoreError(f"{self.path} is study {header['study']!r}'s log, not {self.study.name!r}'s")
        state = _replay(self.path, header, events)
        with self.path.open("r+b") as f:
            size = f.seek(0, os.SEEK_END)
            if whole < size:
                f.truncate(whole)  # the torn last line: the next event must start on a line of its own
            else:
                f.seek(size - 1)
                if f.read(1) != b"\n":
                    f.write(b"\n")  # a whole last record whose newline the crash cut off
            f.flush()
            os.fsync(f.fileno())
        return state

    # --- look-ups ---
    @property
    def sessions(self) -> Mapping[str, Session]:
        """Every session by token hash (read-only)."""
        return self.state.sessions

    def session(self, token_hash: str) -> Session | None:
        """The session of ``token_hash``, where it was (a reload resumes it); None if it has none."""
        return self.state.sessions.get(token_hash)

    @property
    def next_participant(self) -> int:
        """The participant index the next session gets."""
        return len(self.state.sessions)

    def answers(self, token_hash: str | None = None) -> list[Answer]:
        """The latest answer to each (round, question), of one session or of all, in the order given."""
        found = [a for a in self.state.answers.values() if token_hash is None or a.token_hash == token_hash]
        return sorted(found, key=lambda a: a.unix_ms)

    def schedule(self, session: Session) -> tuple[Round, ...]:
        """The session's rounds (:func:`bnash.study.design.participant_schedule`)."""
        return participant_schedule(self.study, session.participant)

    def pages(self, session: Session) -> tuple[Page, ...]:
        """The session's pages; ``session.step`` indexes them."""
        return participant_pages(self.study, session.participant)

    def page(self, session: Session) -> Page:
        """The page the session is on."""
        return self.pages(session)[session.step]

    # --- events: each is checked, written and fsynced before it returns ---
    def start_session(self, token_hash: str) -> Session:
        """A new session for ``token_hash``: the next participant index, and its row of the Latin square."""
        participant = self.next_participant
        order = list(participant_order(participant, len(self.study.conditions)))
        return self._event("session", token_hash, participant=participant, order=order)

    def advance(self, token_hash: str, step: int) -> Session:
        """The session moves on to page ``step`` (the end page's step also records :meth:`finish`)."""
        session = self._session(token_hash)
        pages = self.pages(session)
        if not 0 <= step < len(pages):
            raise StudyStoreError(f"step must be in 0..{len(pages) - 1} (the session's pages), got {step}")
        session = self._event("step", token_hash, step=step)
        return self.finish(token_hash) if pages[step].kind == PageKind.end else session

    def game_started(self, token_hash: str, round_index: int, uid: str) -> Session:
        """A game of schedule round ``round_index`` started, with journal ``uid``.

        Raises:
            GameLimitError: the token has started ``study.max_games_per_token`` games already.
        """
        session = self._session(token_hash)
        limit = self.study.max_games_per_token
        if session.games_started >= limit:
            raise GameLimitError(f"participant {session.participant} has started {session.games_started} games, the"
                                 f" most a token may (limits.games_per_token: {limit})")
        self._round(session, round_index)
        return self._event("game", token_hash, round=round_index, uid=uid)

    def answer(self, token_hash: str, round_index: int, question: str, value: int | str) -> Answer:
        """Save the answer ``value`` to question ``question`` (its id) after round ``round_index``."""
        session = self._session(token_hash)
        rnd = self._round(session, round_index)
        if rnd.practice:
            raise StudyStoreError(f"round {round_index} is practice: it has no questions")
        asked = {q.id: q for q in self.study.questions}
        q = asked.get(question)
        if q is None:
            raise StudyStoreError(f"unknown question {question!r}; the study asks {', '.join(asked) or 'none'}")
        if q.kind == QuestionKind.likert:
            assert q.scale is not None  # the schema requires one
            if isinstance(value, bool) or not isinstance(value, int) or value not in q.scale.points:
                raise StudyStoreError(f"question {question!r} takes an integer in {q.scale.min}..{q.scale.max},"
                                      f" got {value!r}")
        elif not isinstance(value, str) or len(value) > q.max_chars:
            raise StudyStoreError(f"question {question!r} takes text of at most {q.max_chars} characters")
        self._event("answer", token_hash, round=round_index, question=question, value=value)
        return self.state.answers[(token_hash, round_index, question)]

    def drop(self, token_hash: str, reason: str = "") -> Session:
        """The participant left unfinished (e.g. no connection for a while); any later event resumes them."""
        return self._event("dropped", token_hash, reason=reason[:200])

    def resume(self, token_hash: str) -> Session:
        """The participant is back (their token presented again): clears ``dropped``; the session is where it was."""
        return self._event("resumed", token_hash)

    def finish(self, token_hash: str) -> Session:
        """The session is complete (the end page was reached)."""
        return self._event("finished", token_hash)

    # --- the file ---
    def sync(self) -> None:
        """fsync what was written so far (any thread)."""
        with self._sync_lock:
            if not self._file.closed:
                os.fsync(self._file.fileno())

    def close(self) -> None:
        """fsync, close the log and let go of its lock (once)."""
        with self._sync_lock:
            if self._file.closed:
                return
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
        self._lock.release()

    def __enter__(self) -> StudyStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _session(self, token_hash: str) -> Session:
        session = self.state.sessions.get(token_hash)
        if session is None:
            raise StudyStoreError("no session for that token")
        return session

    def _round(self, session: Session, round_index: int) -> Round:
        rounds = self.schedule(session)
        if not 0 <= round_index < len(rounds):
            raise StudyStoreError(f"round must be in 0..{len(rounds) - 1} (the session's schedule), got {round_index}")
        return rounds[round_index]

    def _event(self, kind: str, token_hash: str, **fields: Any) -> Session:
        event = {"kind": kind, "token_hash": token_hash, "unix_ms": int(self._clock_ms()), **fields}
        self.state.check(event)  # nothing is written that the replay would refuse
        self._file.write(json.dumps(event, separators=(",", ":")) + "\n")
        self._file.flush()
        if not self.background_sync:
            self.sync()
        self.state.apply(event)
        return self.state.sessions[token_hash]


def game_study_fields(study: StudyConfig, session: Session, rnd: Round) -> dict[str, Any]:
    """The ``STUDY_META_KEY`` entry of the game ``session`` plays in round ``rnd``: put it in the game's
    journal header (and its ``play_games.json`` entry) as ``{STUDY_META_KEY: game_study_fields(...)}``."""
    return {
        META_NAME: study.name, META_TOKEN_HASH: session.token_hash, META_PARTICIPANT: session.participant,
        META_ROUND: rnd.index, META_PRACTICE: rnd.practice,
        META_CONDITION: "" if rnd.condition is None else study.condition_labels[rnd.condition],
        META_CONDITION_INDEX: -1 if rnd.condition is None else rnd.condition,
        META_POSITION: -1 if rnd.position is None else rnd.position, META_REPEAT: rnd.repeat,
    }


def study_of_game(meta: Mapping[str, Any], study_name: str) -> dict[str, Any] | None:
    """A play-split game's study fields if it is a game of ``study_name``, else None."""
    fields = meta.get(STUDY_META_KEY)
    return fields if isinstance(fields, dict) and fields.get(META_NAME) == study_name else None
