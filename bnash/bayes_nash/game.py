"""Normal-form (bimatrix) games between the robot and the human, and their Nash equilibria.

At each step the Bayes-Nash agent builds a k_r x k_h game: row i is the robot's i-th candidate
policy, column j the human's j-th candidate policy (under the believed type), and ``A[i, j]`` and
``B[i, j]`` are the estimated returns to the robot and to the human. It then plays a Pareto-optimal
pure Nash equilibrium, chosen uniformly at random among them; with no pure equilibrium (fewer than
0.1% of steps in the paper) the caller falls back to a random trajectory.

Everything here is a pure function on arrays, as in Nashpy; ``select_equilibrium`` is the one
entry point the agent needs. ``mixed_nash_equilibria`` is the optional mixed mode, by pygambit's
vertex enumeration, complete on the degenerate games that tied reward values make.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

class EquilibriumChoice(NamedTuple):
    """The equilibrium the agent plays at one step.

    Attributes:
        robot_index: row i of the chosen pure equilibrium, or None on fallback.
        human_index: column j of the chosen pure equilibrium, or None on fallback.
        num_equilibria: number of pure Nash equilibria of the game.
        num_pareto: how many of them are Pareto-optimal among the equilibria.
        fallback: True when the game has no pure equilibrium; the caller then plays a random
            trajectory.
    """

    robot_index: int | None
    human_index: int | None
    num_equilibria: int
    num_pareto: int
    fallback: bool


class MixedEquilibrium(NamedTuple):
    """A mixed-strategy Nash equilibrium: ``(k_r,)`` robot and ``(k_h,)`` human distributions."""

    robot: FloatArray
    human: FloatArray


def _as_payoffs(A: ArrayLike, B: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Validate a bimatrix game: both 2-D, equal shapes, at least 1 x 1, finite."""
    a = np.asarray(A, dtype=np.float64)
    b = np.asarray(B, dtype=np.float64)
    for name, m in (("A", a), ("B", b)):
        if m.ndim != 2:
            raise ValueError(f"{name} must be a 2-D payoff matrix, got shape {m.shape}")
        if min(m.shape) < 1:
            raise ValueError(f"{name} must be at least 1 x 1, got shape {m.shape}")
        if not np.all(np.isfinite(m)):
            raise ValueError(f"{name} must be finite, got {m.tolist()}")
    if a.shape != b.shape:
        raise ValueError(f"A and B must have the same shape, got {a.shape} and {b.shape}")
    return a, b


def pure_nash_equilibria(A: ArrayLike, B: ArrayLike) -> IntArray:
    """All pure Nash equilibria of the bimatrix game (A, B).

    Cell (i, j) is an equilibrium when neither player gains by deviating alone:
    ``A[i, j] >= A[:, j].max()`` (row i is a best response to column j) and
    ``B[i, j] >= B[i, :].max()`` (column j is a best response to row i). The inequalities are weak,
    so ties count, and comparisons are exact (no tolerance).

    Args:
        A: ``(k_r, k_h)`` payoffs of the row player (the robot).
        B: ``(k_r, k_h)`` payoffs of the column player (the human).

    Returns:
        ``(n, 2)`` int64 array of (i, j), sorted row-major; n may be 0.
    """
    a, b = _as_payoffs(A, B)
    row_best = a >= a.max(axis=0, keepdims=True)
    col_best = b >= b.max(axis=1, keepdims=True)
    return np.argwhere(row_best & col_best).astype(np.int64).reshape(-1, 2)


def pareto_optimal(A: ArrayLike, B: ArrayLike, equilibria: ArrayLike) -> IntArray:
    """The equilibria that no other equilibrium Pareto-dominates.

    Dominance is checked *among the given equilibria*, not over all cells, as the paper keeps the
    Pareto-optimal equilibria: (i, j) is dominated when some listed (k, l) has
    ``A[k, l] >= A[i, j]`` and ``B[k, l] >= B[i, j]``, with at least one strict. Equilibria with
    equal payoff pairs do not dominate each other, so all of them are kept.

    Args:
        A, B: ``(k_r, k_h)`` payoff matrices.
        equilibria: ``(n, 2)`` cells (i, j), e.g. from ``pure_nash_equilibria``.

    Returns:
        ``(m, 2)`` int64 subset of ``equilibria``, in their given order; m >= 1 when n >= 1.
    """
    a, b = _as_payoffs(A, B)
    eq = np.asarray(equilibria)
    if eq.size == 0:  # an empty list has no dtype or shape to check
        eq = eq.astype(np.int64).reshape(0, 2)
    if eq.ndim != 2 or eq.shape[1] != 2 or not np.issubdtype(eq.dtype, np.integer):
        raise ValueError(f"equilibria must be an (n, 2) integer array, got shape {eq.shape} dtype {eq.dtype}")
    eq = eq.astype(np.int64)
    if eq.size and (eq.min() < 0 or np.any(eq.max(axis=0) >= np.array(a.shape))):
        raise ValueError(f"equilibria must index into a game of shape {a.shape}, got {eq.tolist()}")
    return eq[non_dominated(np.stack([a[eq[:, 0], eq[:, 1]], b[eq[:, 0], eq[:, 1]]], axis=1))]


def non_dominated(values: ArrayLike) -> IntArray:
    """The indices, in order, of the rows of ``values`` ``(n, 2)`` (the robot's and the human's
    payoff of each equilibrium, pure or expected under a mixed one) that no other row
    Pareto-dominates: at least as good for both players and better for one. Equal rows are all kept."""
    v = np.asarray(values, dtype=np.float64).reshape(-1, 2)
    pa, pb = v[:, 0], v[:, 1]
    # weakly[k, l]: row l is at least as good as row k for both players.
    weakly = (pa[None, :] >= pa[:, None]) & (pb[None, :] >= pb[:, None])
    strictly = (pa[None, :] > pa[:, None]) | (pb[None, :] > pb[:, None])
    return np.flatnonzero(~np.any(weakly & strictly, axis=1)).astype(np.int64)


def select_equilibrium(A: ArrayLike, B: ArrayLike, rng: np.random.Generator) -> EquilibriumChoice:
    """Pick a Pareto-optimal pure Nash equilibrium uniformly at random.

    Args:
        A, B: ``(k_r, k_h)`` payoffs of the robot and the human.
        rng: the source of the uniform draw.

    Returns:
        The chosen cell with the counts behind it, or ``fallback=True`` and indices None when the
        game has no pure equilibrium.
    """
    equilibria = pure_nash_equilibria(A, B)
    if len(equilibria) == 0:
        return EquilibriumChoice(None, None, 0, 0, True)
    pareto = pareto_optimal(A, B, equilibria)
    i, j = pareto[int(rng.integers(len(pareto)))]
    return EquilibriumChoice(int(i), int(j), len(equilibria), len(pareto), False)


def mixed_nash_equilibria(A: ArrayLike, B: ArrayLike) -> list[MixedEquilibrium]:
    """The extreme Nash equilibria in mixed strategies of the bimatrix game (A, B).

    pygambit's ``enummixed_solve`` (Gambit, McKelvey, McLennan & Turocy; the vertex enumeration of
    Avis & Fukuda's lrs on the two best-response polytopes, von Stengel 2007, "Equilibrium
    computation for two-player games in strategic and extensive form", §3.5), in floating point.
    Unlike support enumeration it is complete on degenerate games: when equilibria form a
    continuum (as in a game of tied payoffs), it returns the vertices of every component, so every
    equilibrium is a convex combination within a component of the ones returned.

    Args:
        A, B: ``(k_r, k_h)`` payoffs of the robot and the human.

    Returns:
        The extreme equilibria: robot ``(k_r,)`` and human ``(k_h,)`` probability vectors.
    """
    import pygambit

    a, b = _as_payoffs(A, B)
    game = pygambit.StrategicGame.from_arrays(a, b)
    result = pygambit.nash.enummixed_solve(game, rational=False)
    players = list(game.players)
    return [
        MixedEquilibrium(*(np.array([float(p) for _, p in eq[player]], dtype=np.float64) for player in players))
        for eq in result.equilibria
    ]
