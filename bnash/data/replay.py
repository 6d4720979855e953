"""Conformance: replay every logged human transition through the simulator.

Each logged ``(state, joint_action)`` is stepped in one batched call and compared with the logged
``next_state`` (positions, orientations, held objects, counters, pot contents and cook ticks; the
timestep is bnash's own bookkeeping and is left out) and with the logged sparse team reward.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bnash.data.trials import Trials
from bnash.env.dynamics import step


@dataclass(frozen=True)
class ReplayReport:
    """How many transitions of one layout and split the simulator reproduced exactly."""

    layout: str
    split: str
    matched: int
    total: int
    mismatched_rows: np.ndarray
    first_mismatch: str | None

    @property
    def exact(self) -> bool:
        return self.matched == self.total

    def line(self) -> str:
        return f"{self.layout:>22} {self.split:>5}: replayed {self.matched}/{self.total} transitions exactly"


def replay(trials: Trials) -> ReplayReport:
    """Step every logged transition of ``trials`` and compare with the log."""
    result = step(trials.states(), trials.joint_action)
    same_state = result.state.equal_games(trials.next_states(), ignore_timestep=True)
    same_reward = result.sparse_reward.sum(axis=1) == trials.team_reward
    ok = same_state & same_reward
    bad = np.flatnonzero(~ok)
    first = None
    if bad.size:
        i = int(bad[0])
        first = (
            f"row {i} (game {trials.game[i]}, step {trials.step[i]}), actions {trials.joint_action[i].tolist()}:\n"
            f"  from     {trials.states().to_dict(i)}\n"
            f"  logged   {trials.next_states().to_dict(i)} reward {trials.team_reward[i]}\n"
            f"  bnash    {result.state.to_dict(i)} reward {int(result.sparse_reward[i].sum())}"
        )
    return ReplayReport(trials.layout.name, trials.split, int(ok.sum()), trials.num_transitions, bad, first)
