"""Pure Nash equilibria, Pareto filtering and selection in bimatrix games, checked by brute force,
by hand-worked classic games, and (for the optional mixed solver) by the best-response property."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from bnash.bayes_nash.game import (
    mixed_nash_equilibria,
    non_dominated,
    pareto_optimal,
    pure_nash_equilibria,
    select_equilibrium,
)


@st.composite
def games(draw: st.DrawFn, max_payoff: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Integer bimatrix games up to 6 x 6 with payoffs in 0..max_payoff: ties and degenerate games
    are common. A third of them are common-payoff (B == A)."""
    shape = (draw(st.integers(1, 6)), draw(st.integers(1, 6)))
    payoffs = arrays(np.int64, shape, elements=st.integers(0, max_payoff))
    A = draw(payoffs)
    B = A.copy() if draw(st.integers(0, 2)) == 0 else draw(payoffs)
    return A, B


def brute_force_pure_nash(A: np.ndarray, B: np.ndarray) -> list[tuple[int, int]]:
    """Every cell from which no unilateral deviation pays strictly, by a double loop."""
    found = []
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            row_ok = all(A[i, j] >= A[k, j] for k in range(A.shape[0]))
            col_ok = all(B[i, j] >= B[i, m] for m in range(A.shape[1]))
            if row_ok and col_ok:
                found.append((i, j))
    return found


def dominates(A: np.ndarray, B: np.ndarray, p: tuple[int, int], q: tuple[int, int]) -> bool:
    """Whether cell p Pareto-dominates cell q."""
    ge = A[p] >= A[q] and B[p] >= B[q]
    return bool(ge and (A[p] > A[q] or B[p] > B[q]))


@given(games())
def test_pure_nash_matches_brute_force(game: tuple[np.ndarray, np.ndarray]) -> None:
    A, B = game
    eq = pure_nash_equilibria(A, B)
    assert eq.shape[1] == 2 and eq.dtype == np.int64
    assert [tuple(e) for e in eq.tolist()] == brute_force_pure_nash(A, B)


@given(arrays(np.int64, st.tuples(st.integers(1, 6), st.integers(1, 6)), elements=st.integers(-3, 3)))
def test_common_payoff_games_have_the_argmax_as_pareto_equilibrium(A: np.ndarray) -> None:
    best = np.unravel_index(np.argmax(A), A.shape)
    eq = pure_nash_equilibria(A, A)
    assert tuple(best) in {tuple(e) for e in eq.tolist()}
    pareto = pareto_optimal(A, A, eq)
    assert tuple(best) in {tuple(e) for e in pareto.tolist()}
    # With common payoffs the Pareto-optimal equilibria are exactly the maximal cells.
    assert all(A[tuple(e)] == A.max() for e in pareto.tolist())


@given(games())
def test_pareto_filter_is_exact(game: tuple[np.ndarray, np.ndarray]) -> None:
    A, B = game
    eq = [tuple(e) for e in pure_nash_equilibria(A, B).tolist()]
    kept = [tuple(e) for e in pareto_optimal(A, B, eq).tolist()]
    assert set(kept) <= set(eq)
    assert (len(kept) == 0) == (len(eq) == 0)
    for p in kept:
        assert not any(dominates(A, B, q, p) for q in eq)
    for p in set(eq) - set(kept):
        assert any(dominates(A, B, q, p) for q in kept)


@given(games(), st.integers(0, 2**32 - 1))
def test_selection_never_returns_a_dominated_equilibrium(game: tuple[np.ndarray, np.ndarray], seed: int) -> None:
    A, B = game
    choice = select_equilibrium(A, B, np.random.default_rng(seed))
    eq = brute_force_pure_nash(A, B)
    assert choice.num_equilibria == len(eq)
    assert choice.fallback == (len(eq) == 0)
    if choice.fallback:
        assert choice.robot_index is None and choice.human_index is None and choice.num_pareto == 0
        return
    assert choice.robot_index is not None and choice.human_index is not None
    cell = (choice.robot_index, choice.human_index)
    assert cell in eq
    assert not any(dominates(A, B, q, cell) for q in eq)
    assert 1 <= choice.num_pareto <= choice.num_equilibria


def test_selection_is_uniform_over_the_pareto_set() -> None:
    # Three coordination equilibria on the diagonal; (2, 2), worth (1, 1), is dominated by both
    # (0, 0), worth (3, 2), and (1, 1), worth (2, 3), which do not dominate each other.
    A = np.array([[3, 0, 0], [0, 2, 0], [0, 0, 1]])
    B = np.array([[2, 0, 0], [0, 3, 0], [0, 0, 1]])
    rng = np.random.default_rng(12345)
    draws = 3000
    picks: Counter[tuple[int | None, int | None]] = Counter()
    for _ in range(draws):
        choice = select_equilibrium(A, B, rng)
        assert (choice.num_equilibria, choice.num_pareto, choice.fallback) == (3, 2, False)
        picks[(choice.robot_index, choice.human_index)] += 1
    assert set(picks) == {(0, 0), (1, 1)}
    # Binomial(3000, 1/2) has a standard deviation of about 27; allow 4 of them.
    assert abs(picks[(0, 0)] - draws / 2) < 110


def test_matching_pennies_falls_back() -> None:
    A = np.array([[1, -1], [-1, 1]])
    assert pure_nash_equilibria(A, -A).shape == (0, 2)
    assert pareto_optimal(A, -A, pure_nash_equilibria(A, -A)).shape == (0, 2)
    choice = select_equilibrium(A, -A, np.random.default_rng(0))
    assert choice == (None, None, 0, 0, True)
    (mixed,) = mixed_nash_equilibria(A, -A)
    np.testing.assert_allclose(mixed.robot, [0.5, 0.5])
    np.testing.assert_allclose(mixed.human, [0.5, 0.5])


def test_prisoners_dilemma() -> None:
    # Actions (cooperate, defect); defecting dominates, so (defect, defect) is the only equilibrium
    # even though (cooperate, cooperate) is better for both.
    A = np.array([[3, 0], [5, 1]])
    eq = pure_nash_equilibria(A, A.T)
    np.testing.assert_array_equal(eq, [[1, 1]])
    np.testing.assert_array_equal(pareto_optimal(A, A.T, eq), [[1, 1]])
    assert select_equilibrium(A, A.T, np.random.default_rng(0))[:2] == (1, 1)


def test_stag_hunt() -> None:
    # Actions (stag, hare): both (stag, stag) and (hare, hare) are equilibria; only the first is
    # Pareto-optimal, so it is always selected.
    A = np.array([[4, 0], [3, 3]])
    eq = pure_nash_equilibria(A, A.T)
    np.testing.assert_array_equal(eq, [[0, 0], [1, 1]])
    np.testing.assert_array_equal(pareto_optimal(A, A.T, eq), [[0, 0]])
    rng = np.random.default_rng(1)
    assert {select_equilibrium(A, A.T, rng)[:2] for _ in range(50)} == {(0, 0)}


def test_battle_of_the_sexes() -> None:
    # Both equilibria are Pareto-optimal: each player prefers a different one.
    A = np.array([[3, 0], [0, 2]])
    B = np.array([[2, 0], [0, 3]])
    eq = pure_nash_equilibria(A, B)
    np.testing.assert_array_equal(eq, [[0, 0], [1, 1]])
    np.testing.assert_array_equal(pareto_optimal(A, B, eq), [[0, 0], [1, 1]])
    # Mixed: the robot's (3/5, 2/5) leaves the human indifferent (2 * 3/5 = 3 * 2/5), and the
    # human's (2/5, 3/5) leaves the robot indifferent (3 * 2/5 = 2 * 3/5).
    mixed = sorted(mixed_nash_equilibria(A, B), key=lambda m: -m.robot[0])
    assert len(mixed) == 3
    np.testing.assert_allclose(mixed[0].robot, [1, 0])
    np.testing.assert_allclose(mixed[0].human, [1, 0])
    np.testing.assert_allclose(mixed[1].robot, [3 / 5, 2 / 5])
    np.testing.assert_allclose(mixed[1].human, [2 / 5, 3 / 5])
    np.testing.assert_allclose(mixed[2].human, [0, 1])


def test_mixed_equilibria_of_a_degenerate_game_include_every_vertex() -> None:
    # A game of tied payoffs, as the planner meets: every cell is an equilibrium, and the
    # equilibria form one continuum whose vertices are the 2 x 3 pure profiles.
    zeros = np.zeros((2, 3))
    found = {(int(np.argmax(x)), int(np.argmax(y))) for x, y in mixed_nash_equilibria(zeros, zeros)}
    assert found == {(i, j) for i in range(2) for j in range(3)}
    # A weakly dominated row with ties: whatever the continuum, every vertex returned is an equilibrium.
    A = np.array([[1.0, 2.0], [1.0, 0.0]])
    B = np.array([[0.0, 1.0], [1.0, 1.0]])
    for x, y in mixed_nash_equilibria(A, B):
        assert (A @ y).max() <= x @ A @ y + 1e-9 and (x @ B).max() <= x @ B @ y + 1e-9


def test_ties_count_as_equilibria() -> None:
    zeros = np.zeros((2, 3))
    assert len(pure_nash_equilibria(zeros, zeros)) == 6
    assert len(pareto_optimal(zeros, zeros, pure_nash_equilibria(zeros, zeros))) == 6


@given(games(max_payoff=4))
def test_mixed_equilibria_are_best_responses_and_include_the_pure_ones(game: tuple[np.ndarray, np.ndarray]) -> None:
    A, B = game
    if max(A.shape) > 4:  # vertex enumeration grows fast; keep the property test quick
        A, B = A[:4, :4], B[:4, :4]
    found = mixed_nash_equilibria(A, B)
    for x, y in found:
        assert x.shape == (A.shape[0],) and y.shape == (A.shape[1],)
        np.testing.assert_allclose([x.sum(), y.sum()], 1.0)
        assert x.min() >= 0.0 and y.min() >= 0.0
        assert (A @ y).max() <= x @ A @ y + 1e-7
        assert (x @ B).max() <= x @ B @ y + 1e-7
    pure = {(int(np.argmax(x)), int(np.argmax(y))) for x, y in found if x.max() == 1.0 and y.max() == 1.0}
    assert pure == set(brute_force_pure_nash(A, B))


@pytest.mark.parametrize(
    ("A", "B", "pattern"),
    [
        (np.zeros(3), np.zeros(3), r"A must be a 2-D payoff matrix, got shape \(3,\)"),
        (np.zeros((2, 2)), np.zeros((2, 3)), r"A and B must have the same shape, got \(2, 2\) and \(2, 3\)"),
        (np.zeros((0, 2)), np.zeros((0, 2)), r"A must be at least 1 x 1"),
        (np.zeros((2, 2)), np.array([[0.0, np.nan], [0.0, 0.0]]), r"B must be finite"),
    ],
)
def test_bad_games_raise(A: np.ndarray, B: np.ndarray, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        pure_nash_equilibria(A, B)
    with pytest.raises(ValueError, match=pattern):
        select_equilibrium(A, B, np.random.default_rng(0))


def test_bad_equilibria_raise() -> None:
    A = np.zeros((2, 2))
    with pytest.raises(ValueError, match="must index into a game of shape"):
        pareto_optimal(A, A, [[0, 2]])
    with pytest.raises(ValueError, match=r"\(n, 2\) integer array"):
        pareto_optimal(A, A, [[0.5, 1.0]])


def test_non_dominated_keeps_the_pareto_front_and_ties() -> None:
    values = np.array([[2.0, 2.0], [1.0, 1.0], [3.0, 0.0], [2.0, 2.0], [2.0, 1.0]])
    np.testing.assert_array_equal(non_dominated(values), [0, 2, 3])  # (1, 1) and (2, 1) are dominated by (2, 2)
    assert non_dominated(np.zeros((0, 2))).size == 0


def test_the_mixed_path_keeps_only_the_pareto_optimal_equilibria_by_expected_payoff() -> None:
    # A coordination game: two pure equilibria, (2, 2) and (1, 1), and one mixed worth 2/3 each. Only
    # (2, 2) is Pareto-optimal, so the robot always plays its first row.
    from bnash.bayes_nash.planner import _mixed_choice

    A = np.array([[2.0, 0.0], [0.0, 1.0]])
    for seed in range(20):
        row, num_equilibria, num_pareto, fallback = _mixed_choice(A, A.copy(), 0.5, np.random.default_rng(seed))
        assert (row, num_equilibria, num_pareto, fallback) == (0, 3, 1, False)
