"""The study's design: Williams' balanced Latin square (each condition in each position equally often,
each following each other equally often) and the schedules and pages built on it."""

from __future__ import annotations

from collections import Counter
from itertools import pairwise

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bnash.study.design import (
    PageKind,
    build_pages,
    build_schedule,
    order_row,
    participant_order,
    williams_square,
)

conditions = st.integers(min_value=1, max_value=8)


def _expected_rows(n: int) -> int:
    return n if n % 2 == 0 or n == 1 else 2 * n


@given(conditions)
def test_every_row_is_an_order_of_all_conditions(n: int) -> None:
    rows = williams_square(n)
    assert len(rows) == _expected_rows(n)
    assert all(sorted(row) == list(range(n)) for row in rows)


@given(conditions)
def test_each_condition_takes_each_position_equally_often(n: int) -> None:
    rows = williams_square(n)
    for position in range(n):
        assert Counter(row[position] for row in rows) == {c: len(rows) // n for c in range(n)}


@given(conditions)
def test_each_condition_follows_each_other_equally_often(n: int) -> None:
    rows = williams_square(n)
    follows = Counter(pair for row in rows for pair in pairwise(row))
    once_or_twice = 1 if n % 2 == 0 else 2
    assert follows == {(a, b): once_or_twice for a in range(n) for b in range(n) if a != b}


@given(conditions, st.integers(min_value=0, max_value=1000))
def test_participant_i_plays_row_i_mod_rows(n: int, participant: int) -> None:
    rows = williams_square(n)
    assert order_row(participant, n) == participant % len(rows)
    assert participant_order(participant, n) == rows[participant % len(rows)]


def test_the_square_of_four_is_williams_own() -> None:
    assert williams_square(4) == ((0, 1, 3, 2), (1, 2, 0, 3), (2, 3, 1, 0), (3, 0, 2, 1))


def test_bad_counts_are_refused_in_one_line() -> None:
    with pytest.raises(ValueError, match="at least one condition, got n=0"):
        williams_square(0)
    with pytest.raises(ValueError, match="participant must be an index >= 0"):
        order_row(-1, 2)


@given(st.permutations(range(4)), st.integers(1, 3), st.lists(st.sampled_from(["a", "b", "c"]), min_size=1, max_size=3),
       st.integers(0, 2), st.booleans())
def test_a_schedule_is_practice_then_each_condition_in_order(order: list[int], rounds: int, layouts: list[str],
                                                             practice: int, questions: bool) -> None:
    schedule = build_schedule(order, rounds, layouts, 400, practice_rounds=practice, practice_layout="p",
                              practice_horizon_steps=100)
    assert [r.index for r in schedule] == list(range(practice + len(order) * rounds))
    assert all(r.practice and r.layout == "p" and r.horizon_steps == 100 and r.condition is None for r in schedule[:practice])
    played = schedule[practice:]
    assert [r.condition for r in played] == [c for c in order for _ in range(rounds)]  # blocked, in the order
    assert [r.position for r in played] == [p for p in range(len(order)) for _ in range(rounds)]
    assert [r.layout for r in played] == [layouts[k % len(layouts)] for _ in order for k in range(rounds)]
    assert all(not r.practice and r.horizon_steps == 400 for r in played)
    pages = build_pages(schedule, questions)
    assert pages[0].kind == PageKind.consent and pages[1].kind == PageKind.instructions and pages[-1].kind == PageKind.end
    games = [p.round for p in pages if p.kind == PageKind.game]
    asked = [p.round for p in pages if p.kind == PageKind.questions]
    assert games == list(range(len(schedule)))
    assert asked == ([r.index for r in played] if questions else [])
    for page, after in pairwise(pages):  # questions come right after their own game
        if after.kind == PageKind.questions:
            assert page.kind == PageKind.game and page.round == after.round
