"""Episodes of two policies: the seat split of an evaluation."""

from __future__ import annotations

import numpy as np

from bnash.env.layouts import load_layout
from bnash.env.state import BatchState
from bnash.episodes import sparse_returns_in_both_seats
from bnash.policies.base import StayPolicy


class SeatRecorder(StayPolicy):
    """Stays, and counts the games it is asked to act for in each seat."""

    def __init__(self) -> None:
        self.games_by_seat = {0: 0, 1: 0}

    def action_probs(self, state: BatchState, seat: int) -> np.ndarray:
        if state.timestep[0] == 0:
            self.games_by_seat[seat] += state.num_games
        return super().action_probs(state, seat)


def test_an_odd_number_of_episodes_puts_the_extra_one_in_seat_0() -> None:
    policy = SeatRecorder()
    returns = sparse_returns_in_both_seats(load_layout("cramped_room"), policy, StayPolicy(), 7, np.random.default_rng(0))
    assert returns.shape == (7,) and (returns == 0).all()
    assert policy.games_by_seat == {0: 4, 1: 3}
