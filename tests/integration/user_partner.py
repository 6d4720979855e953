"""A user's own partner class, named by import path in the evaluation tests."""

from __future__ import annotations

import numpy as np

from bnash.env import constants as C
from bnash.policies.base import Policy


class AlwaysInteract(Policy):
    """Presses INTERACT every step; counts its calls so a test can see it really played."""

    name = "always_interact"
    calls = 0

    def __init__(self, layout: str, bias: float = 1.0) -> None:
        self.layout_name = layout
        self.bias = bias

    def action_probs(self, state, seat):
        type(self).calls += 1
        probs = np.zeros((state.num_games, C.NUM_ACTIONS))
        probs[:, C.INTERACT] = self.bias
        return probs / probs.sum(axis=1, keepdims=True)


class Exploding(AlwaysInteract):
    """Raises partway through an episode: a sweep job that fails."""

    name = "exploding"

    def action_probs(self, state, seat):
        if state.timestep[0] >= 5:
            raise RuntimeError("this partner explodes at step 5")
        return super().action_probs(state, seat)


class Holding(AlwaysInteract):
    """With ``block=True``, waits before its first move for as long as the file ``hold`` exists: a
    sweep job that stays RUNNING until the test lets it go (or kills the sweep)."""

    name = "holding"

    def __init__(self, layout: str, hold: str = "", block: bool = False) -> None:
        super().__init__(layout)
        self.hold, self.block = hold, block

    def action_probs(self, state, seat):
        import os
        import time

        while self.block and self.hold and os.path.exists(self.hold):
            time.sleep(0.1)
        return super().action_probs(state, seat)


class WhereItRuns(AlwaysInteract):
    """Writes the id of the process that builds it into the folder ``pid_dir``: where a unit ran."""

    name = "where_it_runs"

    def __init__(self, layout: str, pid_dir: str = ".", bias: float = 1.0) -> None:
        super().__init__(layout, bias)
        import os
        from pathlib import Path

        (Path(pid_dir) / str(os.getpid())).touch()
