"""Playing two policies together in the batched simulator, and the mean ± standard error that
every result is given as.

All N episodes run at once as one ``BatchState`` of N games, so batched policies take one forward
pass per step for every episode. Training (a learner's evaluation with its partner), evaluation,
``bnash play``'s order of a step and the benchmarks all play episodes this way. Pure: no Ray, MLflow
or Hydra.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bnash.env import constants as C
from bnash.env.dynamics import step
from bnash.env.layouts import Layout
from bnash.env.state import BatchState, start_state
from bnash.policies.base import Policy


@dataclass(frozen=True)
class EpisodeBatch:
    """N episodes of one pairing.

    Attributes:
        sparse_return: ``(N,)`` team sparse return of each episode.
        shaped_return: ``(N, 2)`` shaped return per seat.
        joint_actions: ``(T, N, 2)`` the actions played, by seat.
        states: the ``T + 1`` states of game 0, for rendering (None unless kept).
        scores: the team's sparse return of game 0 so far, at each of those states (None unless kept).
    """

    sparse_return: np.ndarray
    shaped_return: np.ndarray
    joint_actions: np.ndarray
    states: list[BatchState] | None
    scores: list[float] | None = None

    @property
    def num_episodes(self) -> int:
        return int(self.sparse_return.shape[0])


def play_episodes(
    layout: Layout,
    seat0: Policy,
    seat1: Policy,
    num_episodes: int,
    rng: np.random.Generator,
    horizon_steps: int = C.DEFAULT_HORIZON_STEPS,
    keep_states: bool = False,
) -> EpisodeBatch:
    """Play ``num_episodes`` episodes of ``seat0`` (player 0) with ``seat1`` (player 1) in parallel."""
    if num_episodes < 1 or horizon_steps < 1:
        raise ValueError(f"num_episodes and horizon_steps must be >= 1, got {num_episodes}, {horizon_steps}")
    for policy in (seat0, seat1):
        policy.check_layout(layout.name)
        policy.reset()
    state = start_state(layout, num_episodes)
    sparse = np.zeros(num_episodes, dtype=np.int64)
    shaped = np.zeros((num_episodes, 2), dtype=np.int64)
    actions = np.empty((horizon_steps, num_episodes, 2), dtype=np.int64)
    states = [state.select(0)] if keep_states else None
    scores = [0.0] if keep_states else None
    for t in range(horizon_steps):
        actions[t, :, 0] = seat0.act(state, 0, rng)
        actions[t, :, 1] = seat1.act(state, 1, rng)
        seat0.observe(state, actions[t], 0)
        seat1.observe(state, actions[t], 1)
        result = step(state, actions[t])
        sparse += result.sparse_reward.sum(axis=1)
        shaped += result.shaped_reward
        state = result.state
        if states is not None and scores is not None:
            states.append(state.select(0))
            scores.append(float(sparse[0]))
    return EpisodeBatch(sparse, shaped, actions, states, scores)


def sparse_returns_in_both_seats(layout: Layout, policy: Policy, partner: Policy, num_episodes: int,
                                  rng: np.random.Generator) -> np.ndarray:
    """The sparse returns of ``num_episodes`` episodes of ``policy`` with ``partner``: the first half
    (rounded up) with ``policy`` in seat 0, the rest in seat 1. Seats matter: in cramped_room a
    partner that stays in seat 0 walls the other player off, so one seat can score and the other
    not."""
    first = (num_episodes + 1) // 2
    returns = [play_episodes(layout, policy, partner, first, rng).sparse_return]
    if num_episodes > first:
        returns.append(play_episodes(layout, partner, policy, num_episodes - first, rng).sparse_return)
    return np.concatenate(returns)


def mean_and_stderr(values: np.ndarray) -> tuple[float, float]:
    """Mean and standard error of the mean (ddof = 1; 0 for a single value)."""
    from scipy import stats  # scipy's standard error, the one every table uses; imported when first needed

    values = np.asarray(values, dtype=np.float64)
    if values.size < 2:
        return float(values.mean()), 0.0
    return float(values.mean()), float(stats.sem(values))
