"""A scripted stand-in for a person, for the benchmarks and tests of ``bnash play``.

:class:`QuirkyCook` is bnash's greedy cook (:mod:`bnash.env.greedy_cook`) with habits of its own, so
that it plays unlike the 2019 humans (who take STAY about 72% of the time and rarely act in a fixed
rhythm): after every interact it waits ``pause_steps`` steps, and with probability ``noise`` it
presses a random key instead. A model cloned from the 2019 trials predicts it poorly; a model
fine-tuned on a few of its games should predict it, and play with it, better.
"""

from __future__ import annotations

import numpy as np

from bnash.env import constants as C
from bnash.env.greedy_cook import greedy_action
from bnash.env.state import BatchState
from bnash.policies.base import Policy

DEFAULT_PAUSE_STEPS = 2  # steps of STAY after each interact: the cook's habit
DEFAULT_NOISE = 0.1  # share of steps with a random key press (STAY included)


class QuirkyCook(Policy):
    """The greedy cook that pauses after every interact, with a little noise. Acts only (no
    ``action_probs``), in any seat and any number of games at once."""

    name = "quirky_cook"
    history_free = False

    def __init__(self, pause_steps: int = DEFAULT_PAUSE_STEPS, noise: float = DEFAULT_NOISE) -> None:
        if pause_steps < 0 or not 0.0 <= noise <= 1.0:
            raise ValueError(f"pause_steps must be >= 0 and noise in [0, 1], got {pause_steps}, {noise}")
        self.pause_steps, self.noise = int(pause_steps), float(noise)
        self._pause = np.zeros(0, dtype=np.int64)  # steps of pause left, per game

    def reset(self) -> None:
        self._pause = np.zeros(0, dtype=np.int64)

    def act(self, state: BatchState, seat: int, rng: np.random.Generator) -> np.ndarray:
        if self._pause.shape[0] != state.num_games:
            self._pause = np.zeros(state.num_games, dtype=np.int64)
        actions = np.empty(state.num_games, dtype=np.int64)
        for g in range(state.num_games):
            if self._pause[g] > 0:
                self._pause[g] -= 1
                actions[g] = C.STAY
                continue
            action = int(rng.integers(C.NUM_ACTIONS)) if rng.random() < self.noise else greedy_action(state, g, seat)
            if action == C.INTERACT:
                self._pause[g] = self.pause_steps
            actions[g] = action
        return actions
