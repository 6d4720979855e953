"""``bnash study export study=<name>``: a study's data as one CSV per table, with a data dictionary.

Sources: the sessions and answers of the study's log (:mod:`bnash.study.store`), and its games from
the play split's metadata (``play_games.json`` of each layout the study plays, read by
:func:`bnash.data.trials.load_play_games`), those whose ``study`` entry names this study.

Files, in ``export_dir`` (under ``study_dir`` unless absolute):

- ``sessions.csv``: one row per session (:data:`SESSION_COLUMNS`);
- ``games.csv``: one row per game of the study, practice included (:data:`GAME_COLUMNS`);
- ``answers.csv``: one row per answer, the latest to each question after each round (:data:`ANSWER_COLUMNS`);
- ``data_dictionary.md`` and ``data_dictionary.csv``: every column of every table, with its type,
  unit and meaning.

A round may have more than one game (a reload mid-game replays the round); the game a round counts
with, in the analysis too, is its last finished one (``counted``).
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from bnash.data.trials import load_play_games
from bnash.env.layouts import load_layout
from bnash.files import write_text_whole
from bnash.study.design import order_row, participant_pages, participant_schedule
from bnash.study.schema import StudyCommandConfig, StudyConfig
from bnash.study.store import GAME_STUDY_FIELDS, Session, StoreState, StudyStoreError, read_store, study_of_game
from bnash.tables import markdown_table

FINISHED: Final = "finished"  # a game played to its last step (bnash.play.recording.ENDINGS)
EPOCH_MS: Final = "ms since 1970-01-01 UTC"


@dataclass(frozen=True)
class Column:
    """One column of an exported table."""

    name: str
    type: str  # str, int, float, bool
    unit: str  # "" if none
    meaning: str


def _study_field(name: str, unit: str = "") -> Column:
    type_, meaning = GAME_STUDY_FIELDS[name]
    return Column(name, type_, unit, meaning)


SESSION_COLUMNS: Final = (
    Column("token_hash", "str", "", "SHA-256 (hex) of the participant's token: who, pseudonymously"),
    Column("participant", "int", "", "the participant's index, from 0, in the order sessions started"),
    Column("order_row", "int", "", "the row of the balanced Latin square played: participant mod rows"),
    Column("order", "str", "", "the condition labels in the order played, separated by ';'"),
    Column("step", "int", "", "the page the session is on (index into its pages; the last is the end page)"),
    Column("pages", "int", "", "the number of pages of the session"),
    Column("page", "str", "", "the kind of page the session is on: consent, instructions, game, questions, end"),
    Column("started_unix_ms", "int", EPOCH_MS, "when the session started"),
    Column("finished_unix_ms", "int", EPOCH_MS, "when the end page was reached; empty if not"),
    Column("last_unix_ms", "int", EPOCH_MS, "the session's latest event"),
    Column("duration_s", "float", "s", "from start to finish, or to the latest event if unfinished"),
    Column("finished", "bool", "", "the session reached its end page"),
    Column("dropped", "bool", "", "the participant left unfinished and has not come back"),
    Column("dropped_reason", "str", "", "why the server marked the session dropped"),
    Column("games_started", "int", "", "games the token started, replays after a reload included"),
)
GAME_COLUMNS: Final = (
    _study_field("token_hash"), _study_field("participant"), _study_field("round"), _study_field("practice"),
    _study_field("condition"), _study_field("condition_index"), _study_field("position"), _study_field("repeat"),
    Column("layout", "str", "", "the layout's name"),
    Column("game", "int", "", "the game's id in the layout's play split (bnash.data.trials, split play)"),
    Column("uid", "str", "", "the game's journal uid (play/journal/done/<uid>.jsonl under data_dir)"),
    Column("score", "int", "points", "the team's sparse return: 20 per soup delivered"),
    Column("steps", "int", "steps", "steps played"),
    Column("horizon_steps", "int", "steps", "the game's length when played to the end"),
    Column("ended", "str", "", "how it ended: finished, disconnected, server_stopped, agent_failed, server_error,"
                               " recovered"),
    Column("counted", "bool", "", "the game its round counts with: the round's last finished game"),
    Column("human_seat", "int", "", "the participant's seat: 0 (blue) or 1 (green)"),
    Column("tick_ms", "int", "ms", "the game's tick length"),
    Column("started_utc", "str", "ISO 8601 UTC", "when the game started"),
    Column("tick_lateness_p95_ms", "float", "ms", "95th percentile of how late the game's ticks were"),
    Column("agent", "str", "", "the agent's spec as played (JSON)"),
)
ANSWER_COLUMNS: Final = (
    Column("token_hash", "str", "", "SHA-256 (hex) of the participant's token"),
    Column("participant", "int", "", "the participant's index, from 0"),
    Column("round", "int", "", "the schedule round the answer follows"),
    Column("condition", "str", "", "the round's condition label"),
    Column("condition_index", "int", "", "the condition's index in the study's conditions"),
    Column("position", "int", "", "the condition's place in the participant's order, from 0"),
    Column("question", "str", "", "the question's id (conf/study/<name>.yaml)"),
    Column("kind", "str", "", "likert or text"),
    Column("value", "str", "Likert: scale point (int); text: as typed", "the answer"),
    Column("answered_unix_ms", "int", EPOCH_MS, "when it was given (the latest answer to the question)"),
)
TABLES: Final[Mapping[str, Sequence[Column]]] = {"sessions": SESSION_COLUMNS, "games": GAME_COLUMNS,
                                                 "answers": ANSWER_COLUMNS}
DICTIONARY_COLUMNS: Final = ("table", "column", "type", "unit", "meaning")


@dataclass(frozen=True)
class StudyTables:
    """The study's data as rows (dicts keyed by column name), as the CSVs have them."""

    study: StudyConfig
    sessions: list[dict[str, Any]]
    games: list[dict[str, Any]]
    answers: list[dict[str, Any]]

    def table(self, name: str) -> list[dict[str, Any]]:
        return {"sessions": self.sessions, "games": self.games, "answers": self.answers}[name]


def study_layouts(study: StudyConfig) -> list[str]:
    """The layouts' canonical names the study plays, practice included, each once."""
    return list(dict.fromkeys(load_layout(name).name for name in [*study.layouts, study.practice_layout]))


def session_row(study: StudyConfig, s: Session) -> dict[str, Any]:
    labels = study.condition_labels
    pages = participant_pages(study, s.participant)
    end = s.finished_unix_ms if s.finished_unix_ms is not None else s.last_unix_ms
    return {"token_hash": s.token_hash, "participant": s.participant, "order_row": order_row(s.participant, len(labels)),
            "order": ";".join(labels[c] for c in s.order), "step": s.step, "pages": len(pages),
            "page": pages[s.step].kind.value, "started_unix_ms": s.started_unix_ms, "finished_unix_ms": s.finished_unix_ms,
            "last_unix_ms": s.last_unix_ms, "duration_s": round((end - s.started_unix_ms) / 1000, 3),
            "finished": s.finished, "dropped": s.dropped, "dropped_reason": s.dropped_reason,
            "games_started": s.games_started}


def game_rows(study: StudyConfig, data_dir: str | Path) -> list[dict[str, Any]]:
    """The study's games in the play split of ``data_dir``, ordered by participant, round and start,
    each marked ``counted`` if it is its round's last finished game."""
    rows = []
    for layout in study_layouts(study):
        for meta in load_play_games(data_dir, layout):
            fields = study_of_game(meta, study.name)
            if fields is None:
                continue
            rows.append({**{c.name: fields.get(c.name) for c in GAME_COLUMNS if c.name in GAME_STUDY_FIELDS},
                         "layout": layout, "game": meta["game"], "uid": meta["uid"], "score": meta["score"],
                         "steps": meta["steps"], "horizon_steps": meta["horizon_steps"], "ended": meta["ended"],
                         "counted": False, "human_seat": meta["human_seat"], "tick_ms": meta["tick_ms"],
                         "started_utc": meta["started_utc"],
                         "tick_lateness_p95_ms": (meta.get("tick_lateness_ms") or {}).get("p95"),
                         "agent": json.dumps(meta["agent"], sort_keys=True)})
    rows.sort(key=lambda r: (r["participant"], r["round"], r["started_utc"], r["layout"], r["game"]))
    last: dict[tuple[str, int], dict[str, Any]] = {}
    for row in rows:
        if row["ended"] == FINISHED:
            last[row["token_hash"], row["round"]] = row
    for row in last.values():
        row["counted"] = True
    return rows


def answer_rows(study: StudyConfig, state: StoreState) -> list[dict[str, Any]]:
    kinds = {q.id: q.kind.value for q in study.questions}
    labels = study.condition_labels
    rows = []
    for a in sorted(state.answers.values(), key=lambda a: (a.participant, a.round, a.question)):
        rnd = participant_schedule(study, a.participant)[a.round]
        assert rnd.condition is not None and rnd.position is not None  # the store takes no practice answers
        rows.append({"token_hash": a.token_hash, "participant": a.participant, "round": a.round,
                     "condition": labels[rnd.condition], "condition_index": rnd.condition, "position": rnd.position,
                     "question": a.question, "kind": kinds.get(a.question, ""), "value": a.value,
                     "answered_unix_ms": a.unix_ms})
    return rows


def collect(cfg: StudyCommandConfig) -> StudyTables:
    """The study's three tables from its log (``study_dir``) and the play split (``data_dir``).

    Raises:
        StudyStoreError: the log is another study's, or corrupt.
        HumanDataError: a corrupt ``play_games.json``.
    """
    study = cfg.study
    state = read_store(cfg.study_dir)
    if state.study and state.study != study.name:
        raise StudyStoreError(f"{cfg.study_dir} holds study {state.study!r}'s log, not {study.name!r}'s")
    sessions = [session_row(study, s) for s in sorted(state.sessions.values(), key=lambda s: s.participant)]
    return StudyTables(study, sessions, game_rows(study, cfg.data_dir), answer_rows(study, state))


def csv_text(rows: Sequence[Mapping[str, Any]], columns: Sequence[Column]) -> str:
    """``rows`` as CSV in ``columns`` order; None is an empty cell."""
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=[c.name for c in columns], lineterminator="\n")
    writer.writeheader()
    writer.writerows({c.name: "" if r.get(c.name) is None else r[c.name] for c in columns} for r in rows)
    return out.getvalue()


def dictionary_rows() -> list[dict[str, str]]:
    return [{"table": f"{table}.csv", "column": c.name, "type": c.type, "unit": c.unit, "meaning": c.meaning}
            for table, columns in TABLES.items() for c in columns]


def dictionary_markdown(study: StudyConfig) -> str:
    parts = [f"# Data dictionary: study {study.name!r}", "",
             "One row per session, per game and per answer. Token hashes are SHA-256 of the participants'"
             " tokens; the raw tokens are only in the researcher's links file. Empty cell: no value.", ""]
    for table, columns in TABLES.items():
        rows = [{"column": f"`{c.name}`", "type": c.type, "unit": c.unit, "meaning": c.meaning} for c in columns]
        parts += [f"## {table}.csv", "", markdown_table(rows, ["column", "type", "unit", "meaning"]), ""]
    questions = [{"id": f"`{q.id}`", "kind": q.kind.value, "scale": f"{q.scale.min}..{q.scale.max}" if q.scale else "",
                  "text": q.text} for q in study.questions]
    parts += ["## Questions (answers.csv `question`)", "", markdown_table(questions, ["id", "kind", "scale", "text"]), ""]
    conditions = [{"index": i, "label": label} for i, label in enumerate(study.condition_labels)]
    parts += ["## Conditions (`condition_index`, `condition`)", "", markdown_table(conditions, ["index", "label"]), ""]
    return "\n".join(parts)


def refuse_overwrite(paths: Sequence[Path], overwrite: bool) -> None:
    """Raise FileExistsError, in one line, if one of ``paths`` exists and ``overwrite`` is false."""
    existing = [str(p) for p in paths if p.exists()]
    if existing and not overwrite:
        raise FileExistsError(f"{existing[0]} exists{f' (and {len(existing) - 1} more)' if len(existing) > 1 else ''};"
                              " overwrite=true replaces it")


def export_command(cfg: StudyCommandConfig, log: Callable[[str], Any] = print) -> dict[str, Path]:
    """``bnash study export``: the three tables and the dictionary into ``export_dir``; their paths by name."""
    tables = collect(cfg)
    out = cfg.under_study_dir(cfg.export_dir)
    files = {name: out / f"{name}.csv" for name in TABLES} | {"data_dictionary": out / "data_dictionary.md",
                                                              "data_dictionary_csv": out / "data_dictionary.csv"}
    refuse_overwrite(list(files.values()), cfg.overwrite)
    out.mkdir(parents=True, exist_ok=True)
    for name, columns in TABLES.items():
        write_text_whole(files[name], csv_text(tables.table(name), columns))
    write_text_whole(files["data_dictionary"], dictionary_markdown(cfg.study))
    write_text_whole(files["data_dictionary_csv"], csv_text(dictionary_rows(), [Column(c, "", "", "") for c in
                                                                                  DICTIONARY_COLUMNS]))
    log(f"bnash study export: {len(tables.sessions)} sessions, {len(tables.games)} games"
        f" ({sum(g['counted'] for g in tables.games)} counted), {len(tables.answers)} answers of study"
        f" {cfg.study.name!r} in {out}")
    return files

