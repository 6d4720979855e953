"""The study store: every event saved as it is given, the state rebuilt from the log after a crash
(a torn last line included), and events that do not fit the study refused before they are written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bnash.config import PlayerConfig
from bnash.study.design import PageKind, participant_order
from bnash.study.schema import EndConfig, LikertScale, PracticeConfig, QuestionConfig, QuestionKind, StudyConfig
from bnash.study.store import (
    GAME_STUDY_FIELDS,
    GameLimitError,
    StudyStore,
    StudyStoreError,
    game_study_fields,
    log_path,
    read_store,
    study_of_game,
)

A, B, C = "a" * 64, "b" * 64, "c" * 64


@pytest.fixture(scope="module")
def study() -> StudyConfig:
    return StudyConfig(
        name="s", conditions=[PlayerConfig(name="x", policy="stay"), PlayerConfig(name="y", policy="random"),
                              PlayerConfig(name="z", policy="stay", types=["ppo_sp"])],
        rounds_per_condition=1, practice=PracticeConfig(rounds=1), end=EndConfig(completion_code="C"),
        questions=[QuestionConfig(id="fluency", text="Fluent?", scale=LikertScale(1, 5)),
                   QuestionConfig(id="note", kind=QuestionKind.text, text="Notes?", max_chars=10)])


class Clock:
    def __init__(self) -> None:
        self.ms = 1_000

    def __call__(self) -> int:
        self.ms += 10
        return self.ms


def _crash(store: StudyStore) -> None:
    """What a killed server leaves: its lines flushed, its file never closed; the OS frees the lock."""
    store._lock.release()


def test_sessions_follow_the_latin_square_and_resume_where_they_were(tmp_path: Path, study: StudyConfig) -> None:
    store = StudyStore(tmp_path, study, clock_ms=Clock())
    sessions = [store.start_session(h) for h in (A, B, C)]
    assert [s.participant for s in sessions] == [0, 1, 2]
    assert [s.order for s in sessions] == [participant_order(i, 3) for i in range(3)]
    assert store.page(sessions[0]).kind == PageKind.consent
    store.advance(A, 2)
    assert store.page(store.session(A)).kind == PageKind.game  # type: ignore[arg-type]
    store.game_started(A, 0, "uid-practice")
    store.advance(A, 4)  # practice, then condition round 1's game
    store.game_started(A, 1, "uid-1")
    store.answer(A, 1, "fluency", 4)
    store.answer(A, 1, "fluency", 5)  # changed their mind: the later answer stands
    store.answer(A, 1, "note", "ok")
    store.drop(B, "no connection for 120 s")
    last = len(store.pages(store.session(C)))  # type: ignore[arg-type]
    store.advance(C, last - 1)  # the end page finishes the session
    _crash(store)
    back = StudyStore(tmp_path, study, clock_ms=Clock())
    a, b, c = (back.session(h) for h in (A, B, C))
    assert a is not None and b is not None and c is not None
    assert (a.step, a.games, a.dropped) == (4, ((0, "uid-practice"), (1, "uid-1")), False)
    assert b.dropped and b.dropped_reason == "no connection for 120 s" and not back.resume(B).dropped
    assert c.finished and not a.finished
    assert [(x.question, x.value) for x in back.answers(A)] == [("fluency", 5), ("note", "ok")]
    assert back.session("d" * 64) is None and back.next_participant == 3
    back.close()
    assert read_store(tmp_path).sessions == back.sessions


def test_a_torn_last_line_is_dropped_and_the_log_goes_on(tmp_path: Path, study: StudyConfig) -> None:
    store = StudyStore(tmp_path, study)
    store.start_session(A)
    store.answer(A, 1, "fluency", 3)
    store._file.write('{"kind":"answer","token_hash":"' + A + '","unix_ms":5,"round":1,"quest')  # the crash, mid-line
    store._file.flush()
    _crash(store)
    assert len(read_store(tmp_path).answers) == 1  # a reader skips it too
    back = StudyStore(tmp_path, study)
    assert [x.value for x in back.answers(A)] == [3]
    back.answer(A, 2, "fluency", 1)
    back.close()
    lines = log_path(tmp_path).read_text().splitlines()
    assert all(json.loads(line) for line in lines) and len(lines) == 4  # header, session, two answers
    again = StudyStore(tmp_path, study)
    assert [x.value for x in again.answers(A)] == [3, 1]
    again.close()


def test_a_whole_last_record_without_its_newline_is_kept(tmp_path: Path, study: StudyConfig) -> None:
    StudyStore(tmp_path, study).close()
    with log_path(tmp_path).open("a") as f:
        f.write(json.dumps({"kind": "session", "token_hash": A, "unix_ms": 1, "participant": 0, "order": [0, 1, 2]}))
    with StudyStore(tmp_path, study) as store:
        assert store.session(A) is not None
        store.start_session(B)
    assert read_store(tmp_path).sessions.keys() == {A, B}


def test_a_corrupt_whole_line_or_another_study_stops_the_store_in_one_line(tmp_path: Path, study: StudyConfig) -> None:
    StudyStore(tmp_path, study).close()
    with log_path(tmp_path).open("a") as f:
        f.write("not json\n")
    with pytest.raises(StudyStoreError, match="line 2 is not JSON"):
        StudyStore(tmp_path, study)
    other = tmp_path / "other"
    StudyStore(other, study).close()
    import dataclasses

    with pytest.raises(StudyStoreError, match="is study 's''s log, not 't''s"):
        StudyStore(other, dataclasses.replace(study, name="t"))


def test_a_second_store_on_one_study_is_refused(tmp_path: Path, study: StudyConfig) -> None:
    with StudyStore(tmp_path, study), pytest.raises(StudyStoreError, match="open in another process"):
        StudyStore(tmp_path, study)


def test_events_that_do_not_fit_the_study_are_refused_before_they_are_written(tmp_path: Path, study: StudyConfig) -> None:
    with StudyStore(tmp_path, study) as store:
        store.start_session(A)
        size = log_path(tmp_path).stat().st_size
        refused = [
            (lambda: store.start_session(A), "already has a session"),
            (lambda: store.answer(B, 1, "fluency", 3), "no session for that token"),
            (lambda: store.answer(A, 1, "fluency", 6), "takes an integer in 1..5, got 6"),
            (lambda: store.answer(A, 1, "fluency", True), "takes an integer in 1..5"),
            (lambda: store.answer(A, 1, "note", "x" * 11), "text of at most 10 characters"),
            (lambda: store.answer(A, 1, "mood", 3), "unknown question 'mood'; the study asks fluency, note"),
            (lambda: store.answer(A, 0, "fluency", 3), "round 0 is practice"),
            (lambda: store.answer(A, 9, "fluency", 3), "round must be in 0..3"),
            (lambda: store.advance(A, 99), "step must be in 0..9"),
        ]
        for call, message in refused:
            with pytest.raises(StudyStoreError, match=message) as err:
                call()
            assert "\n" not in str(err.value)
        assert log_path(tmp_path).stat().st_size == size  # nothing written
        store.advance(A, 3)
        with pytest.raises(StudyStoreError, match="at step 3; a step only moves on"):
            store.advance(A, 2)
        for g in range(study.max_games_per_token):
            store.game_started(A, 1, f"uid{g}")
        with pytest.raises(GameLimitError, match="started 6 games, the most a token may"):
            store.game_started(A, 1, "one too many")
        store.finish(A)
        with pytest.raises(StudyStoreError, match="is finished: no answer after it"):
            store.answer(A, 1, "fluency", 3)


def test_a_games_study_fields_are_the_documented_ones(study: StudyConfig, tmp_path: Path) -> None:
    with StudyStore(tmp_path, study) as store:
        session = store.start_session(A)
        practice, first = store.schedule(session)[:2]
        fields = game_study_fields(study, session, first)
        assert set(fields) == set(GAME_STUDY_FIELDS)
        assert fields["condition"] == study.condition_labels[session.order[0]] and fields["position"] == 0
        assert game_study_fields(study, session, practice)["condition_index"] == -1
        assert study_of_game({"study": fields}, "s") == fields and study_of_game({"study": fields}, "t") is None
        assert study_of_game({"participant": 3}, "s") is None
