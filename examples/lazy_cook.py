"""A scripted partner in 20 lines: the README's worked example of a user's own partner.

A cook that follows bnash's greedy script (shortest paths to the next useful object, 10% noise) but, with
probability ``laziness``, waits instead. It only acts, so it needs ``act`` (and may keep
``reset``/``observe`` as the base class has them): no ``action_probs``, which only a Bayes-Nash
type's model needs. Evaluate it with:

    PYTHONPATH=examples bnash evaluate partner._target_=lazy_cook.LazyCook "partner.params={laziness:0.5}"
"""

import numpy as np

from bnash.env import constants as C
from bnash.env.greedy_cook import noisy_greedy_actions
from bnash.policies.base import Policy


class LazyCook(Policy):
    def __init__(self, layout: str, laziness: float = 0.5) -> None:
        self.layout_name, self.laziness = layout, laziness
        self.name = f"lazy_cook({laziness:g})"

    def act(self, state, seat: int, rng: np.random.Generator) -> np.ndarray:
        greedy = noisy_greedy_actions(state, rng, noise=0.1)[:, seat]  # a little noise: no deadlocks
        return np.where(rng.random(state.num_games) < self.laziness, C.STAY, greedy)
