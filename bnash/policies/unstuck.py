"""The 2019 "unstuck" rule for human models (BC, H_proxy), as a wrapper around any policy.

Carroll et al. (2019) played their BC and H_proxy agents with a rule that keeps a cloned human from
freezing in place (``ImitationAgentFromPolicy.unblock_if_stuck`` in HumanCompatibleAI/human_aware_rl,
``stuck_time=3``). bnash reproduces it exactly, per game of the batch:

- **History.** Each :meth:`UnstuckPolicy.act` records, for the player in ``seat``, its (cell,
  orientation) in the state it acts *from* and the action it took, keeping the last ``window``.
- **Stuck.** A player is stuck when the history is full and its (cell, orientation) in the current
  state equals the recorded one in each of the last ``window`` states, i.e. its last ``window``
  actions changed neither its position nor its orientation (``window + 1`` identical (pos, dir)).
- **Unstick.** Every action it took in those ``window`` steps (one action if it repeated the same
  one, as a stuck human usually does; each distinct action otherwise, as the 2019 code does) gets
  probability 0, and the rest of the base distribution is renormalised before sampling. If the
  base puts no mass on what remains (a greedy base whose argmax was removed), the remaining
  actions are played uniformly; if nothing would remain (``window >= 6``), the base is kept.

:meth:`UnstuckPolicy.action_probs` stays the base's pure distribution (the HMM and the planner
read that), and :meth:`UnstuckPolicy.unstuck_probs` is the distribution ``act`` samples from.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bnash.env import constants as C
from bnash.env.state import BatchState
from bnash.policies.artifact import HUMAN_MODEL_KINDS, TorchPolicy, load_policy
from bnash.policies.base import Policy, sample_actions

DEFAULT_STUCK_WINDOW = 3  # the 2019 ``stuck_time``: steps without a change of position or orientation


class StuckHistory:
    """The last ``window`` steps of one seat in each of ``B`` games, and what the rule removes next.

    :class:`UnstuckPolicy` keeps one per seat it plays, recording its own actions; the Bayes-Nash
    filter keeps one for the partner it watches (``emission=played``), recording what it saw.
    """

    def __init__(self, window: int, num_games: int) -> None:
        shape = (window, num_games)
        self.window = window
        self.cells = np.zeros(shape, np.int64)  # oldest row first, the newest step in the last row
        self.dirs = np.zeros(shape, np.int64)
        self.actions = np.zeros(shape, np.int64)
        self.filled = np.zeros(num_games, np.int64)  # steps recorded per game since its start, capped at window

    @property
    def num_games(self) -> int:
        return int(self.filled.shape[0])

    def removed(self, state: BatchState, seat: int) -> np.ndarray:
        """``(B, 6)`` bool, the actions the rule removes in each game's ``state`` (all False where not stuck)."""
        self._check_batch(state)
        cell = state.player_cell[:, seat]
        direction = state.player_dir[:, seat]
        stuck = ((self.cells == cell) & (self.dirs == direction)).all(axis=0) & (self.filled >= self.window)  # (B,)
        removed = np.zeros((state.num_games, C.NUM_ACTIONS), dtype=bool)
        for row in self.actions:  # window rows of (B,) actions
            removed[np.arange(state.num_games), row] |= stuck
        return removed

    def record(self, state: BatchState, seat: int, actions: np.ndarray) -> None:
        """Add the step each game took ``actions`` from ``state`` in."""
        self._check_batch(state)
        newest = ((self.cells, state.player_cell[:, seat]), (self.dirs, state.player_dir[:, seat]), (self.actions, actions))
        for arr, new in newest:
            arr[:-1] = arr[1:]
            arr[-1] = new
        self.filled = np.minimum(self.filled + 1, self.window)

    def select(self, games: np.ndarray) -> StuckHistory:
        """A copy holding only ``games``, in that order."""
        games = np.asarray(games, dtype=np.int64)
        out = StuckHistory(self.window, len(games))
        out.cells, out.dirs, out.actions = self.cells[:, games], self.dirs[:, games], self.actions[:, games]
        out.filled = self.filled[games]
        return out

    def branch(self, copies: int) -> StuckHistory:
        """Each game's history ``copies`` times, game b's copy m at ``b * copies + m``, as
        :meth:`~bnash.env.state.BatchState.branch` orders rollouts."""
        return self.select(np.repeat(np.arange(self.num_games), copies))

    @staticmethod
    def concat(histories: Sequence[StuckHistory]) -> StuckHistory:
        """The games of ``histories`` (one window) one after the other."""
        windows = {h.window for h in histories}
        if len(windows) != 1:
            raise ValueError(f"StuckHistory.concat: histories of windows {sorted(windows)}; give one window")
        out = StuckHistory(windows.pop(), sum(h.num_games for h in histories))
        out.cells = np.concatenate([h.cells for h in histories], axis=1)
        out.dirs = np.concatenate([h.dirs for h in histories], axis=1)
        out.actions = np.concatenate([h.actions for h in histories], axis=1)
        out.filled = np.concatenate([h.filled for h in histories])
        return out

    def restart(self, games: np.ndarray) -> None:
        """Forget the steps of ``games`` (they started a new episode)."""
        self.filled[np.asarray(games, dtype=np.int64)] = 0

    def _check_batch(self, state: BatchState) -> None:
        if self.num_games != state.num_games:
            raise ValueError(f"the unstuck history holds {self.num_games} games, this state {state.num_games};"
                             " call reset() before playing a batch of another size")


def without_stuck(probs: np.ndarray, removed: np.ndarray) -> np.ndarray:
    """``(B, 6)`` ``probs`` with the ``removed`` actions at 0 and the rest renormalised, per game.

    Where the rest has no mass (a greedy base whose argmax was removed) the remaining actions are
    uniform; where nothing remains, ``probs`` is kept (see the module docstring).
    """
    probs = np.array(probs, dtype=np.float64)
    if not removed.any():
        return probs
    keep = ~removed
    edited = np.where(keep, probs, 0.0)
    mass = edited.sum(axis=1, keepdims=True)
    uniform = keep / np.maximum(keep.sum(axis=1, keepdims=True), 1)
    edited = np.where(mass > 0, edited / np.where(mass > 0, mass, 1.0), uniform)
    nothing_left = ~keep.any(axis=1)
    edited[nothing_left] = probs[nothing_left]
    return edited


class UnstuckPolicy(Policy):
    """``base`` with the 2019 unstuck rule applied in :meth:`act` (see the module docstring).

    Args:
        base: the human model; its ``action_probs`` is the distribution the rule edits. The wrapper
            samples itself, so ``base.act`` is not called; ``observe`` and ``reset`` are forwarded.
        window: steps without a change of (position, orientation) that count as stuck (2019: 3).
    """

    def __init__(self, base: Policy, window: int = DEFAULT_STUCK_WINDOW) -> None:
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self.base = base
        self.window = int(window)
        self.name = base.name
        self.layout_name = base.layout_name
        self.history_free = base.history_free
        self._history: dict[int, StuckHistory] = {}

    def reset(self) -> None:
        self._history.clear()
        self.base.reset()

    def action_probs(self, state: BatchState, seat: int) -> np.ndarray:
        """``(B, 6)`` the base's distribution: pure, the rule is not applied."""
        return self.base.action_probs(state, seat)

    def stuck_actions(self, state: BatchState, seat: int) -> np.ndarray:
        """``(B, 6)`` bool, the actions the rule removes in each game (all False where not stuck)."""
        hist = self._history.get(seat)
        if hist is None:
            return np.zeros((state.num_games, C.NUM_ACTIONS), dtype=bool)
        return hist.removed(state, seat)

    def is_stuck(self, state: BatchState, seat: int) -> np.ndarray:
        """``(B,)`` bool, whether the player in ``seat`` is stuck in each game."""
        return np.asarray(self.stuck_actions(state, seat).any(axis=1))

    def unstuck_probs(self, state: BatchState, seat: int) -> np.ndarray:
        """``(B, 6)`` the distribution :meth:`act` samples from: the base with stuck actions removed."""
        return without_stuck(self.base.action_probs(state, seat), self.stuck_actions(state, seat))

    def act(self, state: BatchState, seat: int, rng: np.random.Generator) -> np.ndarray:
        actions = sample_actions(self.unstuck_probs(state, seat), rng)
        if seat not in self._history:
            self._history[seat] = StuckHistory(self.window, state.num_games)
        self._history[seat].record(state, seat, actions)
        return actions

    def observe(self, state: BatchState, joint_actions: np.ndarray, seat: int) -> None:
        self.base.observe(state, joint_actions, seat)


def load_human_model(
    path: str | Path, unstuck: bool | None = None, window: int = DEFAULT_STUCK_WINDOW, greedy: bool = False
) -> TorchPolicy | UnstuckPolicy:
    """Load a human model (BC or H_proxy) file, wrapped in :class:`UnstuckPolicy` or not.

    Args:
        path: a policy file written by :func:`bnash.policies.artifact.save_policy`.
        unstuck: apply the unstuck rule; None takes the file's ``metadata["unstuck"]`` (on for BC and
            H_proxy, as in the 2019 study, unless training set ``unstuck=false``).
        window: the rule's window, see :class:`UnstuckPolicy`.
        greedy: play the base's most likely action instead of sampling.
    """
    policy = load_policy(path, greedy=greedy)
    if unstuck is None:
        # The human models play with the rule unless their file says otherwise.
        unstuck = bool(policy.metadata.get("unstuck", policy.kind in HUMAN_MODEL_KINDS))
    return UnstuckPolicy(policy, window) if unstuck else policy
