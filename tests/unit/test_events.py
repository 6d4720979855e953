"""The events a biased partner is rewarded for, read off one step of cramped_room."""

from __future__ import annotations

import numpy as np

from bnash.env import constants as C
from bnash.env.dynamics import kernel_args, step_inplace
from bnash.env.events import EVENTS, events
from bnash.env.layouts import load_layout
from bnash.env.state import CELL, DIR, HELD, start_state, state_from_dict

LAYOUT = load_layout("cramped_room")


def _step(state_data: np.ndarray, a0: int, a1: int, pot: int | None = None) -> dict[str, tuple[int, int]]:
    before = state_data[:, HELD:HELD + 2].copy()
    sparse = np.zeros((1, 2), dtype=np.int32)
    shaped = np.zeros((1, 2), dtype=np.int32)
    step_inplace(state_data, np.array([[a0, a1]], dtype=np.int64), *kernel_args(LAYOUT), sparse, shaped)
    counts = events(LAYOUT, before, state_data[:, HELD:HELD + 2], state_data[:, CELL:CELL + 2],
                    state_data[:, DIR:DIR + 2], sparse, shaped, pot)
    return {name: (int(counts[0, 0, i]), int(counts[0, 1, i])) for i, name in enumerate(EVENTS)}


def test_an_onion_from_the_dispenser_into_the_pot_is_a_pickup_then_a_potting() -> None:
    data = start_state(LAYOUT).data.copy()  # player 0 at (1, 2) facing north
    assert not any(any(v) for v in _step(data, C.NORTH, C.STAY).values())  # to (1, 1)
    _step(data, C.WEST, C.STAY)  # faces the onion dispenser at (0, 1)
    assert _step(data, C.INTERACT, C.STAY)["onion_pickup"] == (1, 0)
    _step(data, C.EAST, C.STAY)  # to (2, 1)
    _step(data, C.NORTH, C.STAY)  # faces the pot at (2, 0)
    assert data[0, HELD] == C.ONION
    counts = _step(data, C.INTERACT, C.STAY)
    assert counts["potting"] == (1, 0) and counts["onion_pickup"] == (0, 0)
    assert data[0, HELD] == C.NOTHING


def test_an_onion_put_on_a_counter_is_no_potting_and_taking_it_back_no_pickup() -> None:
    game = {"players": [{"position": [1, 2], "orientation": [-1, 0], "held_object": "onion"},
                        {"position": [3, 1], "orientation": [0, -1], "held_object": None}],
            "objects": {}}
    data = state_from_dict(LAYOUT, game).data.copy()  # player 0 faces the counter at (0, 2)
    counts = _step(data, C.INTERACT, C.STAY)
    assert data[0, HELD] == C.NOTHING and counts["potting"] == (0, 0)
    counts = _step(data, C.INTERACT, C.STAY)
    assert data[0, HELD] == C.ONION and counts["onion_pickup"] == (0, 0)  # from a counter: not a fetch


def test_serving_and_a_pot_restriction() -> None:
    game = {"players": [{"position": [3, 2], "orientation": [0, 1], "held_object": "soup"},
                        {"position": [2, 1], "orientation": [0, -1], "held_object": "onion"}],
            "objects": {}}
    data = state_from_dict(LAYOUT, game).data.copy()  # player 0 faces the serving tile at (3, 3)
    copy = data.copy()
    counts = _step(data, C.INTERACT, C.INTERACT)
    assert counts["serving"] == (1, 0) and counts["potting"] == (0, 1)
    assert _step(copy, C.INTERACT, C.INTERACT, pot=1)["potting"] == (0, 0)  # cramped_room's one pot is pot 0
