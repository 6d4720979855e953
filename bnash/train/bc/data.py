"""The cloning data: every human player's logged (observation, action) rows, and the held-out games.

Data preparation follows the 2019 pipeline (HumanCompatibleAI/human_aware_rl, both the NeurIPS code
and its RLlib port) where it is documented:

- **Which trials.** The public ``clean_*_trials`` are already the cleaned 2019 games (the port
  dropped trials with fewer than 0.25 non-STAY presses per step; the 2019 notebook dropped games
  below a per-layout score, and every game in the clean files clears those thresholds). Whole
  games are used, not their first 400 steps.
- **Both players.** Each joint step gives two rows, one per seat, each from its player's own view.
- **Nothing filtered.** Neither version drops STAY or idle steps or weights the classes; bnash
  does not either, so the clone keeps the humans' 72% STAY.
- **Validation.** The 2019 code held out 15% of random *rows* and the port the last 15% of rows;
  bnash holds out whole games (see :func:`split_validation`), since rows of one game are
  near-copies of each other and a row split scores the model on its own training data.

An optional ``history="prev_action"`` appends the one-hot of the player's own previous action
(STAY at a game's first step): humans repeat key presses, and this is beyond the 2019 models.

Games played in ``bnash play`` (the ``play`` split) have one person and one agent: only the
person's rows are kept (``human_seat``), and splits can be mixed (:func:`concat_datasets`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np

from bnash.data.trials import BOTH_SEATS, HumanDataError, Trials
from bnash.env import constants as C
from bnash.env.observations import Observer
from bnash.env.state import TIMESTEP, BatchState
from bnash.policies.artifact import History, check_history

#: Below this many games a split holds out rows (the tail of every game) instead of whole games.
MIN_GAMES_FOR_GAME_SPLIT: Final = 3


@dataclass(frozen=True)
class BCDataset:
    """Human (observation, action) rows: one per logged step and seat.

    Attributes:
        obs: ``(N, F)`` float32 ego-centric observation of the player in ``seat`` (plus 6 for the
            previous action with ``history="prev_action"``).
        actions: ``(N,)`` int64 the action that player logged (0..5).
        game: ``(N,)`` int32 the game the row comes from (``Trials.game``).
        step: ``(N,)`` int32 the row's step within its game.
        seat: ``(N,)`` int8 the player position, 0 or 1.
    """

    obs: np.ndarray
    actions: np.ndarray
    game: np.ndarray
    step: np.ndarray
    seat: np.ndarray

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    def select(self, mask_or_index: np.ndarray | slice) -> BCDataset:
        arrays = (self.obs, self.actions, self.game, self.step, self.seat)
        return BCDataset(*(np.ascontiguousarray(a[mask_or_index]) for a in arrays))


def previous_actions(trials: Trials) -> np.ndarray:
    """``(N, 2)`` each player's action at the row before, within the same game; STAY at a game's start."""
    prev = np.full(trials.joint_action.shape, C.STAY, dtype=np.int64)
    same_game = trials.game[1:] == trials.game[:-1]
    prev[1:][same_game] = trials.joint_action[:-1][same_game]
    return prev


def human_dataset(
    trials: Trials, horizon_steps: int = C.DEFAULT_HORIZON_STEPS, observation: str = "featurize_2019",
    history: str = "none", human_seat: np.ndarray | None = None,
) -> BCDataset:
    """Every player's transitions of ``trials`` from both positions: ``2 N`` rows, seat 0 first.

    ``human_seat`` ``(N,)`` (``bnash.data.trials.human_seats``) keeps, in each row, only the seat a
    person played (``BOTH_SEATS``: both): the play split's agent is not a human to clone.

    The 2019 games last about 1,200 steps, three of bnash's 400-step episodes. The logged step is
    folded modulo ``horizon_steps`` before encoding, so a time-left feature (compact features) takes
    the values the policy meets in play rather than sitting at 0 for two thirds of the data.
    """
    history = check_history(history)
    data = trials.state.copy()
    data[:, TIMESTEP] = trials.step % horizon_steps
    obs = Observer(trials.layout, observation, horizon_steps).encode(BatchState(trials.layout, data))  # (N, 2, F)
    seats = [obs[:, 0], obs[:, 1]]
    if history == History.prev_action:
        onehot = np.eye(C.NUM_ACTIONS, dtype=np.float32)[previous_actions(trials)]  # (N, 2, 6)
        seats = [np.concatenate([seats[i], onehot[:, i]], axis=1) for i in range(2)]
    n = trials.num_transitions
    rows = BCDataset(
        obs=np.ascontiguousarray(np.concatenate(seats)),
        actions=np.concatenate([trials.joint_action[:, 0], trials.joint_action[:, 1]]).astype(np.int64),
        game=np.concatenate([trials.game, trials.game]).astype(np.int32),
        step=np.concatenate([trials.step, trials.step]).astype(np.int32),
        seat=np.repeat(np.array([0, 1], dtype=np.int8), n),
    )
    if human_seat is None or (human_seat == BOTH_SEATS).all():
        return rows
    seat = np.concatenate([human_seat, human_seat])
    return rows.select((seat == BOTH_SEATS) | (seat == rows.seat))


def concat_datasets(parts: Sequence[BCDataset]) -> BCDataset:
    """Rows of several splits as one set; each part's games are renumbered after the previous
    part's, so that games stay distinct for the validation split."""
    offset, games = 0, []
    for part in parts:
        games.append(part.game + offset)
        offset += int(part.game.max()) + 1 if len(part) else 0
    return BCDataset(
        obs=np.ascontiguousarray(np.concatenate([p.obs for p in parts])),
        actions=np.concatenate([p.actions for p in parts]),
        game=np.concatenate(games).astype(np.int32),
        step=np.concatenate([p.step for p in parts]),
        seat=np.concatenate([p.seat for p in parts]),
    )


def class_balance(actions: np.ndarray) -> np.ndarray:
    """``(6,)`` share of each action among ``actions``."""
    counts = np.bincount(actions, minlength=C.NUM_ACTIONS).astype(np.float64)
    return counts / max(counts.sum(), 1.0)


@dataclass(frozen=True)
class ValidationSplit:
    """Training and validation rows of one split, and how they were separated.

    Attributes:
        by: ``"game"`` (whole games held out) or ``"rows"`` (the last ``val_fraction`` of the steps
            of every game, for a split with fewer than ``MIN_GAMES_FOR_GAME_SPLIT`` games).
        val_games: the held-out games (``by == "game"``), else empty.
    """

    train: BCDataset
    val: BCDataset
    by: str
    val_games: tuple[int, ...]


def validation_mask(
    game: np.ndarray, step: np.ndarray, val_fraction: float, seed: int, where: str
) -> tuple[np.ndarray, str, tuple[int, ...]]:
    """``(is_val (N,) bool, by, held-out games)`` for rows with these games and steps; see below."""
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in (0, 1), got {val_fraction}")
    games = np.unique(game)
    if game.size == 0:
        raise HumanDataError(f"{where} holds no transitions: nothing to clone")
    if games.size >= MIN_GAMES_FOR_GAME_SPLIT:
        n_val = min(max(1, round(val_fraction * games.size)), games.size - 1)
        val_games = np.sort(np.random.default_rng(seed).choice(games, size=n_val, replace=False))
        is_val = np.isin(game, val_games)
        by, held = "game", tuple(int(g) for g in val_games)
    else:
        is_val = np.zeros(game.size, dtype=bool)
        for g in games:
            rows = game == g
            last = int(step[rows].max()) + 1
            is_val |= rows & (step >= math.ceil((1.0 - val_fraction) * last))
        by, held = "rows", ()
    for side, mask in (("training", ~is_val), ("validation", is_val)):
        if not mask.any():
            raise HumanDataError(
                f"{where} leaves no {side} data: {games.size} game(s), {game.size} rows, val_fraction={val_fraction}"
                f" (split by {by}); use another val_fraction or a split with more games"
            )
    return is_val, by, held


def split_validation(data: BCDataset, val_fraction: float, seed: int, where: str = "the data") -> ValidationSplit:
    """Hold out about ``val_fraction`` of ``data`` for validation, by game.

    Rows of one game are strongly correlated (a human waits for many steps in a row), so holding out
    random rows would score the model on near-copies of its training rows. Whole games are held
    out instead: ``max(1, round(val_fraction * games))`` of them, drawn with ``seed``, and at least
    one game stays for training. With fewer than ``MIN_GAMES_FOR_GAME_SPLIT`` games, the last
    ``val_fraction`` of every game's steps is held out (a contiguous tail, both seats together).

    Raises:
        HumanDataError: if either side is left without rows; ``where`` names the layout and split.
    """
    is_val, by, held = validation_mask(data.game, data.step, val_fraction, seed, where)
    return ValidationSplit(data.select(~is_val), data.select(is_val), by, held)
