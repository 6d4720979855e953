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

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bnash.env import constants as C
from bnash.env.state import BatchState
from bnash.policies.artifact import HUMAN_MODEL_KINDS, TorchPolicy, load_policy
from bnash.policies.base import Policy, sample_actions

DEFAULT_STUCK_WINDOW = 3  # the 2019 ``stuck_time``: steps without a change of position or orientation


@dataclass
class _SeatHistory:
    """The last ``window`` steps of one seat in every game: ``(window, B)`` cells, dirs, actions."""

    cells: np.ndarray
    dirs: np.ndarray
    actions: np.ndarray
    filled: int = 0  # steps recorded so far, capped at window; all games step together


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
        self._history: dict[int, _SeatHistory] = {}

    def reset(self) -> None:
        self._history.clear()
        self.base.reset()

    def action_probs(self, state: BatchState, seat: int) -> np.ndarray:
        """``(B, 6)`` the base's distribution: pure, the rule is not applied."""
        return self.base.action_probs(state, seat)

    def stuck_actions(self, state: BatchState, seat: int) -> np.ndarray:
        """``(B, 6)`` bool, the actions the rule removes in each game (all False where not stuck)."""
        removed = np.zeros((state.num_games, C.NUM_ACTIONS), dtype=bool)
        hist = self._history.get(seat)
        if hist is None or hist.filled < self.window:
            return removed
        self._check_batch(hist, state)
        cell = state.player_cell[:, seat]
        direction = state.player_dir[:, seat]
        stuck = ((hist.cells == cell) & (hist.dirs == direction)).all(axis=0)  # (B,)
        for row in hist.actions:  # window rows of (B,) actions
            removed[np.arange(state.num_games), row] |= stuck
        return removed

    def is_stuck(self, state: BatchState, seat: int) -> np.ndarray:
        """``(B,)`` bool, whether the player in ``seat`` is stuck in each game."""
        return np.asarray(self.stuck_actions(state, seat).any(axis=1))

    def unstuck_probs(self, state: BatchState, seat: int) -> np.ndarray:
        """``(B, 6)`` the distribution :meth:`act` samples from: the base with stuck actions removed."""
        probs = np.array(self.base.action_probs(state, seat), dtype=np.float64)
        removed = self.stuck_actions(state, seat)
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

    def act(self, state: BatchState, seat: int, rng: np.random.Generator) -> np.ndarray:
        actions = sample_actions(self.unstuck_probs(state, seat), rng)
        self._record(state, seat, actions)
        return actions

    def observe(self, state: BatchState, joint_actions: np.ndarray, seat: int) -> None:
        self.base.observe(state, joint_actions, seat)

    def _check_batch(self, hist: _SeatHistory, state: BatchState) -> None:
        if hist.cells.shape[1] != state.num_games:
            raise ValueError(
                f"{self.name}: the unstuck history holds {hist.cells.shape[1]} games, this state {state.num_games};"
                " call reset() before playing a batch of another size"
            )

    def _record(self, state: BatchState, seat: int, actions: np.ndarray) -> None:
        hist = self._history.get(seat)
        if hist is None:
            shape = (self.window, state.num_games)
            hist = _SeatHistory(np.zeros(shape, np.int64), np.zeros(shape, np.int64), np.zeros(shape, np.int64))
            self._history[seat] = hist
        self._check_batch(hist, state)
        # Oldest row first; roll so the newest step is always the last row.
        newest = ((hist.cells, state.player_cell[:, seat]), (hist.dirs, state.player_dir[:, seat]), (hist.actions, actions))
        for arr, new in newest:
            arr[:-1] = arr[1:]
            arr[-1] = new
        hist.filled = min(hist.filled + 1, self.window)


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
