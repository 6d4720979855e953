"""Recording the games of ``bnash play``: a journal written as the game goes, then a trial in the
human-data cache's ``play`` split and rows in the columns of the 2019 trials.

Files, for ``data_dir`` and a layout:

- ``<data_dir>/play/journal/<uid>.jsonl``: the **journal** of one game, JSON lines. A header line
  (layout, agent spec, tick length, the person's seat, ...), one line per step (packed state,
  joint action, next state, rewards, timing, the agent's belief), and an end line. Every line is
  flushed when written and the file is fsynced every ``FSYNC_EVERY_S`` seconds, so a crash of the
  server or a closed tab loses at most the step being written. Finalized journals move to
  ``journal/done/``; journals left behind by a crash are finalized by :func:`recover_journals`.
- ``<cache>/<layout>/play.npz`` (``bnash.data.trials``'s format, split ``play``): every recorded
  game of the layout, game id = the order in which games were finalized; its per-game metadata
  (the agent's spec, the tick length, the person's seat, the participant, a study game's
  ``STUDY_META_KEY`` fields, ...) in ``<cache>/<layout>/play_games.json``.
- ``<cache>/<layout>/play_trials.csv``: the same steps in the 2019 trials' columns (``state``,
  ``joint_action`` and ``next_state`` as Python repr strings of the 2019 format, ``reward`` at 5
  per soup, ``reward_norm`` at 20, ``score``, ``time_left``, ``layout_name``, ``workerid_num``,
  ``round_num``, ...), readable by pandas and by :func:`bnash.data.trials.parse_trials`; plus
  ``bnash_*`` columns. No pickles anywhere.
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import shutil
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Final

import numpy as np
from filelock import FileLock, Timeout

from bnash.data.trials import (
    PLAY_SPLIT,
    HumanDataError,
    Trials,
    cache_dir,
    load_play_games,
    load_trials,
    play_games_path,
    read_manifest,
    save_trials,
)
from bnash.env import constants as C
from bnash.env.layouts import Layout, load_layout
from bnash.env.state import CELL, COUNTERS, DIR, HELD, StateSpec
from bnash.files import write_text_whole
from bnash.play.latency import percentile_summary

JOURNAL_FORMAT: Final = "bnash-play-journal"
JOURNAL_VERSION: Final = 1
FSYNC_EVERY_S: Final = 2.0  # a machine crash loses at most this much of a game; a process crash, one step
# A study game's fields (bnash.study.store.game_study_fields): its journal header carries them under
# this key, and its play_games.json entry gets them as they are.
STUDY_META_KEY: Final = "study"
REWARD_2019_PER_SOUP: Final = 5  # the 2019 ``reward`` column counts 5 per soup (``reward_norm``: 20)
CSV_NAME: Final = "play_trials.csv"
#: The 2019 trials' columns first (REFERENCE §2), then bnash's own.
CSV_COLUMNS: Final = (
    "state", "joint_action", "next_state", "reward", "reward_norm", "score", "time_left", "time_elapsed",
    "cur_gameloop", "cur_gameloop_total", "reward_norm_total", "layout_name", "layout", "workerid_num",
    "round_num", "round_type", "datetime", "completed", "run",
    "bnash_game", "bnash_uid", "bnash_human_seat", "bnash_agent", "bnash_tick_ms", "bnash_ended",
)
#: How a game ended (its ``ended``): played to the last step, its tab closed, the server stopped, its agent
#: failed, the server failed, or finalized from the journal a crashed server left.
ENDINGS: Final = ("finished", "disconnected", "server_stopped", "agent_failed", "server_error", "recovered")

_finalize_lock = threading.Lock()  # one finalize at a time in this process; FileLock covers other processes


def journal_dir(data_dir: str | Path) -> Path:
    return Path(data_dir) / "play" / "journal"


# --- the journal ---


class JournalWriter:
    """Appends one game's journal lines, flushing each, and fsyncs them every ``FSYNC_EVERY_S``.

    Every line reaches the OS when written, so a crash of the server process loses at most the
    line being written; the fsyncs bound what a crash of the machine loses. With
    ``background_sync`` the writer never fsyncs by itself: the server calls :meth:`sync` from a
    thread of its own (an fsync can take a second on a busy disk, and must not hold up a tick),
    and :meth:`close` from a thread too. While it is open the writer holds the journal's lock file,
    so that :func:`recover_journals` (another server starting on the same data) leaves a live game
    alone.
    """

    def __init__(self, path: Path, header: dict[str, Any], background_sync: bool = False) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.background_sync = background_sync
        self._live = _journal_lock(path)
        self._live.acquire(timeout=0)
        self._sync_lock = threading.Lock()  # a sync and the close never overlap
        self._file: IO[str] = path.open("x", encoding="utf-8")  # a fresh uid: never overwrite a journal
        self._last_sync = time.monotonic()
        self._write({"kind": "header", "format": JOURNAL_FORMAT, "version": JOURNAL_VERSION, **header})

    def _write(self, record: dict[str, Any]) -> None:
        self._file.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._file.flush()
        if not self.background_sync and time.monotonic() - self._last_sync >= FSYNC_EVERY_S:
            self.sync()

    def step(self, record: dict[str, Any]) -> None:
        self._write({"kind": "step", **record})

    def sync(self) -> None:
        """fsync what was written so far (any thread)."""
        with self._sync_lock:
            if not self._file.closed:
                os.fsync(self._file.fileno())
                self._last_sync = time.monotonic()

    def close(self, ended: str, **summary: Any) -> None:
        """Write the end line, fsync, close and let go of the lock file (any thread, once the steps are written)."""
        with self._sync_lock:
            if self._file.closed:
                return
            self._file.write(json.dumps({"kind": "end", "ended": ended, **summary}, separators=(",", ":")) + "\n")
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
        self._live.release()


def _journal_lock(path: Path) -> FileLock:
    # Released from another thread than the one that took it: not thread-local.
    return FileLock(str(path) + ".lock", thread_local=False)


@dataclass(frozen=True)
class Journal:
    """A journal read back: its header, its complete step lines, and its end line (None if the game
    never ended: the server crashed or was killed)."""

    path: Path
    header: dict[str, Any]
    steps: list[dict[str, Any]]
    end: dict[str, Any] | None


def read_journal(path: Path) -> Journal:
    """Read a journal, dropping a torn last line (a crash mid-write).

    Raises:
        HumanDataError: no header, another format, or steps that do not chain (a step's state is
            not the previous step's next state).
    """
    header: dict[str, Any] | None = None
    steps: list[dict[str, Any]] = []
    end = None
    with path.open(encoding="utf-8") as f:
        for n, line in enumerate(f):
            try:
                record = json.loads(line)
            except json.JSONDecodeError:
                if line.endswith("\n"):
                    raise HumanDataError(f"{path}: line {n + 1} is not JSON") from None
                break  # the torn last line of a crash
            kind = record.get("kind")
            if kind == "header":
                header = record
            elif kind == "step":
                steps.append(record)
            elif kind == "end":
                end = record
    if header is None or header.get("format") != JOURNAL_FORMAT or header.get("version") != JOURNAL_VERSION:
        raise HumanDataError(f"{path} is not a {JOURNAL_FORMAT} v{JOURNAL_VERSION} journal")
    for a, b in itertools.pairwise(steps):
        if b["t"] != a["t"] + 1 or b["state"] != a["next_state"]:
            raise HumanDataError(f"{path}: step {b['t']} does not follow step {a['t']}")
    return Journal(path, header, steps, end)


# --- the 2019 format ---


def _object_2019(name: str, x: int, y: int) -> dict[str, Any]:
    obj: dict[str, Any] = {"name": name, "position": [x, y]}
    if name == "soup":  # a soup outside a pot is always a finished 3-onion soup
        obj["state"] = ["onion", C.ONIONS_PER_SOUP, C.COOK_TIME_TICKS]
    return obj


def state_repr_2019(layout: Layout, row: Sequence[int]) -> str:
    """One packed state row as the 2019 trials' ``state`` string (REFERENCE §2), which
    :func:`bnash.data.trials.parse_state` reads back to the same row (timestep aside).

    Players carry ``position``, ``orientation`` and, when they hold something, ``held_object``;
    ``objects`` is keyed by ``"x,y"``; a pot's soup state is ``['onion', onions, cook_time]`` with
    cook time 0 while not cooking.
    """
    spec = StateSpec.of(layout)
    players = []
    for i in range(C.NUM_PLAYERS):
        x, y = layout.xy(row[CELL + i])
        player: dict[str, Any] = {"position": [x, y], "orientation": list(C.DIRECTION_DELTAS[int(row[DIR + i])])}
        if row[HELD + i] != C.NOTHING:
            player["held_object"] = _object_2019(C.OBJECT_NAMES[int(row[HELD + i])], x, y)
        players.append(player)
    objects: dict[str, Any] = {}
    for k, cell in enumerate(layout.counter_cells):
        if row[COUNTERS + k] != C.NOTHING:
            x, y = layout.xy(cell)
            objects[f"{x},{y}"] = _object_2019(C.OBJECT_NAMES[int(row[COUNTERS + k])], x, y)
    for k, cell in enumerate(layout.pot_cells):
        onions, tick = int(row[spec.pot_onions + k]), int(row[spec.pot_tick + k])
        if onions > 0:
            x, y = layout.xy(cell)
            objects[f"{x},{y}"] = {"name": "soup", "position": [x, y],
                                   "state": ["onion", onions, 0 if tick == C.POT_IDLE else tick]}
    return repr({"players": players, "objects": objects, "order_list": None, "pot_explosion": False})


def action_2019(action: int) -> Any:
    """One action index as the 2019 log has it: ``[dx, dy]`` (STAY is ``[0, 0]``) or ``'INTERACT'``."""
    if action == C.INTERACT:
        return "INTERACT"
    if action == C.STAY:
        return [0, 0]
    return list(C.DIRECTION_DELTAS[action])


def joint_action_repr_2019(joint: Sequence[int]) -> str:
    """``"[[0, 0], 'INTERACT']"``: the 2019 ``joint_action`` string."""
    return repr([action_2019(int(a)) for a in joint])


def csv_rows_2019(layout: Layout, journal: Journal, game: int, round_num: int, ended: str) -> list[dict[str, Any]]:
    """The journal's steps in the 2019 trials' columns (:data:`CSV_COLUMNS`)."""
    head = journal.header
    tick_s = head["tick_ms"] / 1000.0
    total = sum(sum(s["sparse_reward"]) for s in journal.steps)
    rows, score = [], 0.0
    for s in journal.steps:
        team = sum(s["sparse_reward"])
        score += team * REWARD_2019_PER_SOUP / C.SOUP_DELIVERY_REWARD  # 2019: the score includes the row's reward
        rows.append({
            "state": state_repr_2019(layout, s["state"]),
            "joint_action": joint_action_repr_2019(s["joint_action"]),
            "next_state": state_repr_2019(layout, s["next_state"]),
            "reward": team * REWARD_2019_PER_SOUP / C.SOUP_DELIVERY_REWARD,
            "reward_norm": float(team),
            "score": score,
            "time_left": round((head["horizon_steps"] - s["t"]) * tick_s, 3),
            "time_elapsed": round((s["unix_ms"] - head["started_unix_ms"]) / 1000.0, 3),
            "cur_gameloop": s["t"],
            "cur_gameloop_total": len(journal.steps),
            "reward_norm_total": float(total),
            "layout_name": layout.human_data_name or layout.name,
            "layout": repr(list(layout.rows)),
            "workerid_num": head["participant"],
            "round_num": round_num,
            "round_type": "main",
            "datetime": s["unix_ms"],
            "completed": ended == "finished",
            "run": "bnash-play",
            "bnash_game": game,
            "bnash_uid": head["uid"],
            "bnash_human_seat": head["human_seat"],
            "bnash_agent": json.dumps(head["agent"], sort_keys=True),
            "bnash_tick_ms": head["tick_ms"],
            "bnash_ended": ended,
        })
    return rows


# --- the play split ---


def journal_trials(layout: Layout, journal: Journal, game: int) -> Trials:
    """The journal's steps as one game of :class:`~bnash.data.trials.Trials` (split ``play``)."""
    steps = journal.steps
    state = np.array([s["state"] for s in steps], dtype=np.int32)
    next_state = np.array([s["next_state"] for s in steps], dtype=np.int32)
    n = len(steps)
    if state.shape != (n, StateSpec.of(layout).size):
        raise HumanDataError(f"{journal.path}: states of shape {state.shape} do not fit layout {layout.name!r}")
    return Trials(
        layout=layout, split=PLAY_SPLIT, state=state, next_state=next_state,
        joint_action=np.array([s["joint_action"] for s in steps], dtype=np.int8),
        team_reward=np.array([sum(s["sparse_reward"]) for s in steps], dtype=np.int32),
        game=np.full(n, game, dtype=np.int32),
        worker=np.full(n, int(journal.header["participant"]), dtype=np.int32),
        step=np.array([s["t"] for s in steps], dtype=np.int32),
    )


def _concat(a: Trials, b: Trials) -> Trials:
    fields = ("state", "next_state", "joint_action", "team_reward", "game", "worker", "step")
    return Trials(a.layout, PLAY_SPLIT, **{f: np.concatenate([getattr(a, f), getattr(b, f)]) for f in fields})


def _existing_play(data_dir: Path, layout: Layout) -> Trials | None:
    try:
        entry = read_manifest(data_dir)["layouts"].get(layout.name, {}).get(PLAY_SPLIT)
    except HumanDataError:
        return None  # no cache yet: the first play game creates it
    return None if entry is None else load_trials(data_dir, layout.name, PLAY_SPLIT)


@dataclass(frozen=True)
class FinalizedGame:
    """Where a finalized game went: its id in the layout's play split, and its metadata entry."""

    layout: str
    game: int
    steps: int
    meta: dict[str, Any]


def finalize_journal(data_dir: str | Path, path: Path, ended: str | None = None) -> FinalizedGame | None:
    """Add the game of the journal at ``path`` to the play split of its layout, append its 2019 rows
    to the layout's CSV, and move the journal to ``journal/done/``. Returns None for a game without
    a single step (nothing to keep; its journal is moved all the same).

    ``ended`` is how the game ended when the journal has no end line (default ``"recovered"``).
    Idempotent: a journal whose uid is already in the play split is only moved.
    """
    data_dir = Path(data_dir)
    journal = read_journal(path)
    layout = load_layout(journal.header["layout"])
    ended = journal.end["ended"] if journal.end else (ended or "recovered")
    done = path if path.parent.name == "done" else path.parent / "done" / path.name
    done.parent.mkdir(parents=True, exist_ok=True)
    result = None
    if journal.steps:
        folder = cache_dir(data_dir) / layout.name
        folder.mkdir(parents=True, exist_ok=True)
        with _finalize_lock, FileLock(str(folder / ".play.lock"), timeout=120):
            result = _add_game(data_dir, layout, journal, ended)
    if done != path:
        shutil.move(str(path), str(done))
    Path(str(path) + ".lock").unlink(missing_ok=True)
    return result


def _study_name(record: dict[str, Any]) -> str | None:
    """The study a journal header or metadata entry belongs to; None for a game of ``bnash play``."""
    study = record.get(STUDY_META_KEY)
    return study.get("name") if isinstance(study, dict) else None


def _add_game(data_dir: Path, layout: Layout, journal: Journal, ended: str) -> FinalizedGame:
    head, steps = journal.header, journal.steps
    existing = _existing_play(data_dir, layout)
    num_games = 0 if existing is None else existing.num_games
    games = load_play_games(data_dir, layout.name)[:num_games]  # a crash may have left an entry without data
    for meta in games:
        if meta["uid"] == head["uid"]:
            return FinalizedGame(layout.name, int(meta["game"]), int(meta["steps"]), meta)
    game = num_games
    # The person's games before this one (a study's participant is an index of its own: its games only).
    round_num = sum(1 for g in games if g["participant"] == head["participant"] and _study_name(g) == _study_name(head))
    meta = {
        "game": game, "uid": head["uid"], "participant": head["participant"], "round_num": round_num,
        "agent": head["agent"], "tick_ms": head["tick_ms"], "human_seat": head["human_seat"],
        "horizon_steps": head["horizon_steps"], "steps": len(steps), "ended": ended,
        "score": int(sum(sum(s["sparse_reward"]) for s in steps)), "started_utc": head["started_utc"],
        "tick_lateness_ms": percentile_summary([s["lateness_ms"] for s in steps]),
        "agent_ms": percentile_summary([s["agent_ms"] for s in steps if s.get("agent_ms") is not None]),
        "journal": str(Path("play") / "journal" / "done" / journal.path.name),
    }
    if STUDY_META_KEY in head:
        meta[STUDY_META_KEY] = head[STUDY_META_KEY]
    new = journal_trials(layout, journal, game)
    merged = new if existing is None else _concat(existing, new)
    # The metadata first: a crash before the data leaves an entry that the next game replaces.
    write_text_whole(play_games_path(data_dir, layout.name),
                     json.dumps({"layout": layout.name, "games": [*games, meta]}, indent=1, sort_keys=True))
    source = {"kind": "bnash play", "games_file": f"{layout.name}/play_games.json"}
    save_trials(data_dir, [merged], source)
    csv_path = cache_dir(data_dir) / layout.name / CSV_NAME
    fresh = not csv_path.is_file()
    with csv_path.open("a", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(CSV_COLUMNS))
        if fresh:
            writer.writeheader()
        writer.writerows(csv_rows_2019(layout, journal, game, round_num, ended))
    return FinalizedGame(layout.name, game, len(steps), meta)


def recover_journals(data_dir: str | Path) -> list[FinalizedGame]:
    """Finalize every journal a crashed or killed server left unfinished (ended ``"recovered"``)."""
    found = []
    for path in sorted(journal_dir(data_dir).glob("*.jsonl")):
        lock = _journal_lock(path)
        try:
            lock.acquire(timeout=0)
        except Timeout:
            continue  # a live game of another server
        try:
            game = finalize_journal(data_dir, path, ended="recovered")
        finally:
            lock.release()
        if game is not None:
            found.append(game)
    return found

