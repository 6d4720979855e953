"""One decision of the Bayes-Nash agent: a k x k normal-form game over sampled action sequences.

From the current state s at timestep t, with H' = min(H, steps left in the episode):

1. **Sequences.** k joint rollouts of H' steps from s, each of a type's (robot, human) policies:
   robot sequences r_m and human sequences h_m. With ``type_selection="argmax"`` (the paper's)
   every rollout uses the most likely type θ*. With ``"expected"`` the k rollouts are split over
   the types in proportion to the belief b by systematic resampling (one uniform offset, k evenly
   spaced points on b's cumulative sum), so a type with belief b_θ draws about k·b_θ of them.
2. **Pairs.** Every (r_i, h_j) is played open-loop from s: k x k games in one batched call.
3. **Payoffs.** Robot ``A[i, j]`` = team sparse + robot's own shaped reward over the H' steps;
   human ``B[i, j]`` = team sparse + human's own shaped reward; both plus the leaf value
   ``leaf_scale · γ^H' · V(s_H')`` when ``leaf_value="critic"`` and the episode does not end within
   the plan (a finished episode is worth nothing more). V is the critic of the type's robot policy,
   evaluated on all k x k end states in one forward pass; with ``"expected"`` it is the
   belief-weighted mean of the types' critics.
4. **Choice.** ``solver="nash"``: the Pareto-optimal pure Nash equilibria, one uniformly (no pure
   equilibrium: a uniformly random sequence, counted as a fallback); in ``mixed`` mode, the
   extreme mixed equilibria (pygambit's ``enummixed``), the Pareto-optimal by expected payoff, and
   the robot's sequence drawn from its mixed strategy. ``solver="best_response"`` (an ablation)
   ignores equilibria: the robot row with the best mean payoff over the human's columns.

**The critic's scale.** PPO's critic estimates E[Σ γ^t (team sparse + f · own shaped)] with the
training γ and the shaping factor f at the end of training, 0 for bnash's shipped models: the
team's discounted sparse return-to-go, in the same units (20 per soup) as the payoffs' sparse part.
So ``leaf_scale=1`` adds it as is, discounted by ``γ^H'`` from the end of the plan, and
``leaf_discount`` defaults to the training γ (0.99). With ``leaf_value="none"`` the payoffs are the
paper's H-step sums exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Final

import numpy as np

from bnash.bayes_nash.game import mixed_nash_equilibria, select_equilibrium
from bnash.env.dynamics import rollout, step
from bnash.env.state import BatchState
from bnash.policies.base import Policy, sample_actions


class Equilibrium(StrEnum):
    """Which equilibria of the k x k game the robot picks from."""

    pure = "pure"  # the paper's: Pareto-optimal pure Nash equilibria
    mixed = "mixed"  # every equilibrium, by vertex enumeration (pygambit); the robot samples its strategy


class LeafValue(StrEnum):
    """What a sequence's payoff adds at the horizon."""

    none = "none"  # the paper's: the H-step reward sums alone
    critic = "critic"  # plus γ^H V(s_H), the type's critic


class TypeSelection(StrEnum):
    """Which types the sequences are drawn for."""

    argmax = "argmax"  # the paper's: the most likely type θ*
    expected = "expected"  # the whole belief: the k sequences split over the types by weight


EQUILIBRIUM_MODES: Final = tuple(m.value for m in Equilibrium)
LEAF_VALUES: Final = tuple(v.value for v in LeafValue)
TYPE_SELECTIONS: Final = tuple(t.value for t in TypeSelection)
SOLVERS: Final = ("nash", "best_response")


@dataclass(frozen=True)
class PlanSettings:
    """How one game is built and solved (a slice of ``BayesNashSettings``)."""

    k: int = 4
    horizon: int = 10
    equilibrium: str = "pure"
    leaf_value: str = "none"
    leaf_discount: float = 0.99
    leaf_scale: float = 1.0
    solver: str = "nash"


@dataclass(frozen=True)
class GameStats:
    """How much information the game carried.

    Attributes:
        constant: every cell has the same payoffs for both players (all k² cells are equilibria).
        identical_rows: the robot's rows of A are all equal (its choice does not matter to it).
        spread: ``max - min`` of the robot's payoffs A.
        distinct_robot_sequences: how many of the k robot sequences differ.
    """

    constant: bool
    identical_rows: bool
    spread: float
    distinct_robot_sequences: int


@dataclass(frozen=True)
class Decision:
    """The outcome of one planning step.

    Attributes:
        robot_sequence: ``(H',)`` the chosen robot action sequence.
        num_equilibria, num_pareto: equilibria found, and how many of them are Pareto-optimal.
        fallback: no equilibrium was found; a random sequence was played.
        robot_payoff, human_payoff: ``(k, k)`` the game.
        stats: the game's degeneracy diagnostics.
        sequence_types: ``(k,)`` the type index each rollout was drawn from.
    """

    robot_sequence: np.ndarray
    num_equilibria: int
    num_pareto: int
    fallback: bool
    robot_payoff: np.ndarray
    human_payoff: np.ndarray
    stats: GameStats
    sequence_types: np.ndarray


def game_stats(A: np.ndarray, B: np.ndarray, robot_seq: np.ndarray) -> GameStats:
    """The degeneracy diagnostics of the game ``(A, B)`` built from ``robot_seq`` ``(k, H)``."""
    constant = bool(np.all(A.flat[0] == A) and np.all(B.flat[0] == B))
    identical_rows = bool(np.all(A[0:1] == A))
    distinct = int(np.unique(robot_seq, axis=0).shape[0])
    return GameStats(constant, identical_rows, float(A.max() - A.min()), distinct)


def systematic_types(belief: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """``(k,)`` type indices in proportion to ``belief`` (systematic resampling, sorted)."""
    cdf = np.cumsum(belief / belief.sum())
    points = (rng.random() + np.arange(k)) / k
    return np.minimum(np.searchsorted(cdf, points, side="right"), len(belief) - 1).astype(np.int64)


def sample_joint_sequences(
    state: BatchState, robot_seat: int, pairs: Sequence[tuple[Policy, Policy]], sequence_types: np.ndarray,
    horizon: int, rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Joint rollouts of ``horizon`` steps from game 0 of ``state``, rollout m with the (robot,
    human) policies ``pairs[sequence_types[m]]``: robot and human sequences ``(k, H)``."""
    k = len(sequence_types)
    human_seat = 1 - robot_seat
    games = state.select(0).branch(k)
    robot_seq = np.empty((k, horizon), dtype=np.int64)
    human_seq = np.empty((k, horizon), dtype=np.int64)
    joint = np.empty((k, 2), dtype=np.int64)
    groups = [(theta, np.flatnonzero(sequence_types == theta)) for theta in np.unique(sequence_types)]
    for t in range(horizon):
        for theta, rows in groups:
            robot, human = pairs[theta]
            sub = games if len(rows) == k else games.select(rows)
            robot_seq[rows, t] = sample_actions(robot.action_probs(sub, robot_seat), rng)
            human_seq[rows, t] = sample_actions(human.action_probs(sub, human_seat), rng)
        joint[:, robot_seat], joint[:, human_seat] = robot_seq[:, t], human_seq[:, t]
        games = step(games, joint).state
    return robot_seq, human_seq


def payoff_matrices(
    state: BatchState, robot_seat: int, robot_seq: np.ndarray, human_seq: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, BatchState]:
    """``(k_r, k_h)`` payoffs of every (robot sequence i, human sequence j) pair, in one batched
    call, and the ``k_r * k_h`` end states (row-major in (i, j)).

    A[i, j] = team sparse + robot's shaped return; B[i, j] = team sparse + human's shaped return.
    """
    k_r, horizon = robot_seq.shape
    k_h = human_seq.shape[0]
    actions = np.empty((k_r * k_h, horizon, 2), dtype=np.int64)
    actions[:, :, robot_seat] = np.repeat(robot_seq, k_h, axis=0)
    actions[:, :, 1 - robot_seat] = np.tile(human_seq, (k_r, 1))
    out = rollout(state.select(0).branch(k_r * k_h), actions)
    team = out.sparse_return.sum(axis=1)
    robot_payoff = (team + out.shaped_return[:, robot_seat]).reshape(k_r, k_h).astype(np.float64)
    human_payoff = (team + out.shaped_return[:, 1 - robot_seat]).reshape(k_r, k_h).astype(np.float64)
    return robot_payoff, human_payoff, out.state


def leaf_values(end_states: BatchState, robot_seat: int, critics: Sequence[Policy], weights: np.ndarray) -> np.ndarray:
    """``(n,)`` the weighted mean over ``critics`` of each one's value of the end states."""
    values = np.zeros(end_states.num_games)
    for critic, weight in zip(critics, weights, strict=True):
        if weight > 0:
            values += weight * critic.value(end_states, robot_seat)  # type: ignore[attr-defined]
    return values


def decide(
    state: BatchState,
    robot_seat: int,
    pairs: Sequence[tuple[Policy, Policy]],
    belief: np.ndarray,
    settings: PlanSettings,
    rng: np.random.Generator,
    steps_left: int,
    type_selection: str = "argmax",
) -> Decision:
    """Plan from game 0 of ``state``; see the module docstring.

    Args:
        pairs: each type's (robot, human) policies.
        belief: ``(T,)`` the belief over the types (``argmax`` uses only its most likely type;
            a one-hot belief pins a type).
        steps_left: steps until the episode ends; the plan and its rewards stop there.
    """
    s = settings
    horizon = max(1, min(s.horizon, steps_left))
    if type_selection == "argmax":
        weights = np.zeros(len(pairs))
        weights[int(np.argmax(belief))] = 1.0
        sequence_types = np.full(s.k, int(np.argmax(belief)), dtype=np.int64)
    else:
        weights = np.asarray(belief, dtype=np.float64) / np.sum(belief)
        sequence_types = systematic_types(weights, s.k, rng)
    robot_seq, human_seq = sample_joint_sequences(state, robot_seat, pairs, sequence_types, horizon, rng)
    A, B, end_states = payoff_matrices(state, robot_seat, robot_seq, human_seq)
    if s.leaf_value == "critic" and steps_left > horizon:
        leaf = s.leaf_scale * s.leaf_discount**horizon * leaf_values(end_states, robot_seat, [p[0] for p in pairs], weights)
        A = A + leaf.reshape(A.shape)
        B = B + leaf.reshape(B.shape)
    stats = game_stats(A, B, robot_seq)
    k = s.k
    if s.solver == "best_response":
        means = A.mean(axis=1)
        best = np.flatnonzero(means == means.max())
        i = int(best[rng.integers(len(best))])
        return Decision(robot_seq[i], 0, 0, False, A, B, stats, sequence_types)
    if s.equilibrium == "pure":
        choice = select_equilibrium(A, B, rng)
        if choice.fallback or choice.robot_index is None:
            return Decision(robot_seq[rng.integers(k)], 0, 0, True, A, B, stats, sequence_types)
        return Decision(robot_seq[choice.robot_index], choice.num_equilibria, choice.num_pareto, False, A, B, stats,
                        sequence_types)
    mixed = mixed_nash_equilibria(A, B)
    if not mixed:  # cannot happen for a finite game (Nash 1951); kept as the pure path's fallback
        return Decision(robot_seq[rng.integers(k)], 0, 0, True, A, B, stats, sequence_types)
    values = np.array([[x @ A @ y, x @ B @ y] for x, y in ((m.robot, m.human) for m in mixed)])
    keep = [
        e for e in range(len(mixed))
        if not np.any(np.all(values >= values[e], axis=1) & np.any(values > values[e], axis=1))
    ]
    chosen = mixed[keep[rng.integers(len(keep))]]
    i = int(rng.choice(k, p=chosen.robot / chosen.robot.sum()))
    return Decision(robot_seq[i], len(mixed), len(keep), False, A, B, stats, sequence_types)
