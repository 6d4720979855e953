"""Fixtures of the unit tests: a synthetic user study (its log and its games in a play split)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bnash.data.trials import play_games_path
from bnash.env.layouts import load_layout
from bnash.study.schema import QuestionKind, StudyConfig
from bnash.study.store import StudyStore, game_study_fields
from bnash.study.tokens import token_hash

Score = Callable[[int, int, np.random.Generator], float]  # (participant, condition index, rng) -> a game's score


def write_synthetic_study(study: StudyConfig, study_dir: Path, data_dir: Path, participants: int, score: Score,
                          seed: int = 0, unfinished: int = 0) -> list[str]:
    """``participants`` sessions of ``study`` played to the end (but the last ``unfinished``, which stop
    after their first condition round), their games in the play split of ``data_dir`` with the study's
    fields, and Likert answers that follow the score. Participant 0 replays their first condition
    round: a disconnected game first, then the finished one. Returns the token hashes."""
    rng = np.random.default_rng(seed)
    games: dict[str, list[dict[str, Any]]] = {}
    clock = iter(range(1_000, 10**9, 1_000))
    hashes = []
    with StudyStore(study_dir, study, clock_ms=lambda: next(clock)) as store:
        for p in range(participants):
            h = token_hash(f"participant-{p}")
            hashes.append(h)
            session = store.start_session(h)
            for rnd in store.schedule(session):
                stop = p >= participants - unfinished and rnd.position is not None and rnd.position > 0
                if stop:
                    break
                tries = ["disconnected", "finished"] if p == 0 and rnd.position == 0 and rnd.repeat == 0 else ["finished"]
                value = 60.0 if rnd.condition is None else score(p, rnd.condition, rng)
                for ended in tries:
                    uid = f"p{p}r{rnd.index}{ended[0]}"
                    store.game_started(h, rnd.index, uid)
                    layout = games.setdefault(load_layout(rnd.layout).name, [])
                    layout.append({
                        "game": len(layout), "uid": uid, "participant": p, "round_num": rnd.index,
                        "agent": {"kind": "policy", "policy": "stay"}, "tick_ms": study.tick_ms, "human_seat": 0,
                        "horizon_steps": rnd.horizon_steps, "steps": rnd.horizon_steps if ended == "finished" else 10,
                        "ended": ended, "score": round(value) if ended == "finished" else 0,
                        "started_utc": f"2025-01-01T{p:02d}:{rnd.index:02d}:{len(layout) % 60:02d}Z",
                        "tick_lateness_ms": {"p95": 1.5}, "agent_ms": {}, "journal": f"play/journal/done/{uid}.jsonl",
                        "study": game_study_fields(study, session, rnd)})
                if rnd.practice:
                    continue
                for q in study.questions:
                    if q.kind == QuestionKind.likert:
                        assert q.scale is not None
                        point = int(np.clip(round(q.scale.min + (value / 200) * (q.scale.max - q.scale.min)), q.scale.min,
                                            q.scale.max))
                        store.answer(h, rnd.index, q.id, point)
                    else:
                        store.answer(h, rnd.index, q.id, f"round {rnd.index}, with commas, and\na new line")
            else:
                store.advance(h, len(store.pages(session)) - 1)
    for layout, entries in games.items():
        path = play_games_path(data_dir, layout)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"layout": layout, "games": entries}))
    return hashes


@pytest.fixture
def synthetic_study() -> Callable[..., list[str]]:
    """:func:`write_synthetic_study`."""
    return write_synthetic_study
