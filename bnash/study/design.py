"""The design of a study: each participant's order of conditions, their rounds, and their pages.

The orders are the rows of a balanced Latin square, Williams' design (E. J. Williams, "Experimental
designs balanced for the estimation of residual effects of treatments", Australian Journal of
Scientific Research A 2, 149-168, 1949). For ``n`` conditions:

- even ``n``: ``n`` rows. The first is ``0, 1, n-1, 2, n-2, 3, ...`` and row ``r`` adds ``r`` to
  each entry (mod ``n``). Each condition takes each position once, and each condition follows each
  other condition exactly once (first-order carryover balance).
- odd ``n``: those ``n`` rows and their reverses, ``2n`` rows. Each condition takes each position
  twice, and follows each other condition exactly twice. (``n = 1``: the one order ``(0,)``.)

Participant ``i`` (from 0, in the order sessions start) plays row ``i mod rows``, so the design is
balanced whenever the number of participants is a multiple of the rows.

A participant's **schedule** is their rounds: the practice rounds, then each condition's rounds one
after another in their order, round ``r`` of a condition on ``layouts[r % len(layouts)]``. Their
**pages** are what the browser shows, in order: consent, instructions, then each round's game and,
after a condition's round, its questions, then the end page. A session's ``step`` (in
:mod:`bnash.study.store`) is an index into its pages.

Pure functions of integers, strings and the study config; nothing here reads or writes a file.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from functools import lru_cache
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from bnash.study.schema import StudyConfig


@lru_cache(maxsize=32)
def williams_square(n: int) -> tuple[tuple[int, ...], ...]:
    """The balanced Latin square of ``n`` conditions: ``n`` rows (even ``n``) or ``2n`` (odd ``n > 1``),
    each a permutation of ``0..n-1`` (Williams 1949; see the module docstring).

    Raises:
        ValueError: ``n < 1``.
    """
    if n < 1:
        raise ValueError(f"a Latin square needs at least one condition, got n={n}")
    first, low, high = [0], 1, n - 1
    while len(first) < n:  # 0, 1, n-1, 2, n-2, ...: the differences of neighbours are all distinct mod n
        if len(first) % 2:
            first.append(low)
            low += 1
        else:
            first.append(high)
            high -= 1
    rows = [tuple((c + r) % n for c in first) for r in range(n)]
    if n % 2 and n > 1:
        rows += [row[::-1] for row in rows]
    return tuple(rows)


def order_row(participant: int, n: int) -> int:
    """The row of :func:`williams_square` participant ``participant`` (from 0) plays: ``participant mod rows``."""
    if participant < 0:
        raise ValueError(f"participant must be an index >= 0, got {participant}")
    return participant % len(williams_square(n))


def participant_order(participant: int, n: int) -> tuple[int, ...]:
    """The order of the ``n`` conditions (indices) for participant ``participant`` (from 0)."""
    return williams_square(n)[order_row(participant, n)]


@dataclass(frozen=True)
class Round:
    """One game of a participant's schedule."""

    index: int  # its place in the schedule, from 0 (practice rounds first)
    practice: bool  # a practice round: the fixed partner, not a condition
    condition: int | None  # the condition's index in the study's conditions; None for practice
    position: int | None  # the condition's place in the participant's order, from 0; None for practice
    repeat: int  # how many rounds of this condition (or of practice) came before it
    layout: str  # the layout's name as the study gives it
    horizon_steps: int  # the game's length in steps


def build_schedule(order: Sequence[int], rounds_per_condition: int, layouts: Sequence[str], horizon_steps: int, *,
                   practice_rounds: int = 0, practice_layout: str | None = None,
                   practice_horizon_steps: int | None = None) -> tuple[Round, ...]:
    """The rounds of one participant: ``practice_rounds`` practice games on ``practice_layout``
    (default ``layouts[0]``), then for each condition of ``order`` its ``rounds_per_condition`` rounds,
    round ``r`` on ``layouts[r % len(layouts)]``."""
    if rounds_per_condition < 1 or practice_rounds < 0 or not layouts:
        raise ValueError(f"need rounds_per_condition >= 1, practice_rounds >= 0 and a layout, got {rounds_per_condition},"
                         f" {practice_rounds}, {list(layouts)}")
    rounds = [Round(i, True, None, None, i, practice_layout or layouts[0], practice_horizon_steps or horizon_steps)
              for i in range(practice_rounds)]
    for position, condition in enumerate(order):
        for r in range(rounds_per_condition):
            rounds.append(Round(len(rounds), False, condition, position, r, layouts[r % len(layouts)], horizon_steps))
    return tuple(rounds)


def participant_schedule(study: StudyConfig, participant: int) -> tuple[Round, ...]:
    """The rounds of participant ``participant`` (from 0) in ``study``: :func:`build_schedule` of their
    :func:`participant_order`."""
    return build_schedule(participant_order(participant, len(study.conditions)), study.rounds_per_condition,
                          study.layouts, study.horizon_steps, practice_rounds=study.practice.rounds,
                          practice_layout=study.practice_layout, practice_horizon_steps=study.practice_horizon_steps)


class PageKind(StrEnum):
    """A page of a session, in the order they come."""

    consent = "consent"  # the consent text; agreeing goes on
    instructions = "instructions"  # how to play
    game = "game"  # one round's game
    questions = "questions"  # the post-round questions of one condition round
    end = "end"  # the end page with the completion code


@dataclass(frozen=True)
class Page:
    """One page of a session: its kind and, for a game or its questions, the round (:attr:`Round.index`)."""

    kind: PageKind
    round: int | None = None


def build_pages(rounds: Sequence[Round], has_questions: bool) -> tuple[Page, ...]:
    """A session's pages: consent, instructions, each round's game (followed by its questions if the
    round is a condition's and the study asks any), the end page."""
    pages = [Page(PageKind.consent), Page(PageKind.instructions)]
    for rnd in rounds:
        pages.append(Page(PageKind.game, rnd.index))
        if has_questions and not rnd.practice:
            pages.append(Page(PageKind.questions, rnd.index))
    pages.append(Page(PageKind.end))
    return tuple(pages)


def participant_pages(study: StudyConfig, participant: int) -> tuple[Page, ...]:
    """The pages of participant ``participant`` in ``study``; a session's ``step`` indexes them."""
    return build_pages(participant_schedule(study, participant), bool(study.questions))
