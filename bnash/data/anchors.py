"""Human-human anchors: the sparse team return of the 2019 human-human games of a layout.

The 2019 games ran on a clock, not a step count: a logged game is 1,132 to 1,204 joint steps long,
about three 400-step episodes, and a few end early. So every game gives three figures:

- ``full``: its whole team return, as played (whatever its length);
- ``first_400``: the return of its first 400 steps, the window of Carroll et al.'s "human-human,
  first 400 steps" (97.5 on cramped_room's test games, REFERENCE §3);
- ``per_400``: its whole return x 400 / its steps, a rate per 400-step episode that every game of
  every length counts in at its own pace.

``first_400`` and ``per_400`` are the ones to set beside a 400-step agent episode. Each is a mean ±
standard error (ddof = 1) across games. Pure: numpy arrays in, numbers out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from bnash.env import constants as C

MEASURES = ("full", "first_400", "per_400")


@dataclass(frozen=True)
class GameReturns:
    """Per-game sparse team returns, ``(G,)`` arrays in game order.

    Attributes:
        steps: joint steps the game lasted.
        full: its whole return.
        first_400: the return of its first ``episode_steps`` steps.
        per_400: ``full x episode_steps / steps``.
    """

    steps: np.ndarray
    full: np.ndarray
    first_400: np.ndarray
    per_400: np.ndarray

    @staticmethod
    def concat(parts: Sequence[GameReturns]) -> GameReturns:
        """The games of several splits together (each keeps its own figures)."""
        return GameReturns(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("steps", *MEASURES)))


def game_returns(team_reward: np.ndarray, game: np.ndarray, step: np.ndarray,
                 episode_steps: int = C.DEFAULT_HORIZON_STEPS) -> GameReturns:
    """Each game's returns from the logged rows.

    Args:
        team_reward: ``(N,)`` sparse team reward of each row (20 per soup).
        game: ``(N,)`` the game each row belongs to.
        step: ``(N,)`` the row's index within its game, from 0.
        episode_steps: the episode length the ``first_400`` window and the ``per_400`` rate use.
    """
    ids = np.unique(game)
    full = np.array([team_reward[game == g].sum() for g in ids], dtype=np.float64)
    first = np.array([team_reward[(game == g) & (step < episode_steps)].sum() for g in ids], dtype=np.float64)
    steps = np.array([np.count_nonzero(game == g) for g in ids], dtype=np.int64)
    return GameReturns(steps, full, first, full * episode_steps / steps)


def anchor_summary(returns: GameReturns) -> dict[str, object]:
    """``{"games", "steps_min", "steps_max", <measure>: {"mean", "stderr"}}`` across the games."""
    summary: dict[str, object] = {"games": int(returns.steps.size), "steps_min": int(returns.steps.min()),
                                  "steps_max": int(returns.steps.max())}
    for measure in MEASURES:
        values = getattr(returns, measure)
        stderr = float(stats.sem(values)) if values.size > 1 else 0.0
        summary[measure] = {"mean": float(values.mean()), "stderr": stderr}
    return summary
