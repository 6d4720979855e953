"""The lossless grid: ego-centric planes for CNNs, ``(B, 2, NUM_GRID_CHANNELS, height, width)`` uint8.

``[:, a]`` is agent a's view, with agent a as "self". It is the reference's
``lossless_state_encoding`` without its four tomato planes, channels first (the reference is
``(width, height, channels)``); :data:`REFERENCE_CHANNELS` maps the reference's planes to these:

== ===================== ======================================================================
ch name                  value at a cell
== ===================== ======================================================================
0  self_loc              1 where self stands
1  other_loc             1 where the other player stands
2  self_dir_north ...    1 at self's cell in the plane of its facing (2..5: N, S, E, W)
6  other_dir_north ...   the same for the other player (6..9)
10 pot                   1 on pots
11 counter               1 on counters
12 onion_dispenser       1 on onion dispensers
13 dish_dispenser        1 on dish dispensers
14 serving               1 on serving locations
15 onions_in_pot         onions in a pot that is not cooking
16 onions_in_soup        onions in a cooking or ready soup: in its pot, on a counter, or held
17 cook_time_remaining   20 - cook tick in a cooking pot, 0 when ready
18 soup_done             1 for a ready soup anywhere
19 dishes                1 for a dish on a counter or held
20 onions                1 for an onion on a counter or held
21 urgency               1 everywhere in the last 40 steps of the horizon
== ===================== ======================================================================
"""

from __future__ import annotations

import numba
import numpy as np

from bnash.env import constants as C
from bnash.env.layouts import Layout
from bnash.env.state import CELL, COUNTERS, DIR, HELD, TIMESTEP, BatchState

NUM_GRID_CHANNELS = 22
GRID_CHANNEL_NAMES: tuple[str, ...] = (
    "self_loc",
    "other_loc",
    "self_dir_north",
    "self_dir_south",
    "self_dir_east",
    "self_dir_west",
    "other_dir_north",
    "other_dir_south",
    "other_dir_east",
    "other_dir_west",
    "pot",
    "counter",
    "onion_dispenser",
    "dish_dispenser",
    "serving",
    "onions_in_pot",
    "onions_in_soup",
    "cook_time_remaining",
    "soup_done",
    "dishes",
    "onions",
    "urgency",
)
_TERRAIN_CHANNEL0 = 10
_TERRAIN_ORDER = (C.POT, C.COUNTER, C.ONION_DISPENSER, C.DISH_DISPENSER, C.SERVING)
_CH_ONIONS_IN_POT, _CH_ONIONS_IN_SOUP, _CH_COOK_LEFT, _CH_DONE, _CH_DISHES, _CH_ONIONS, _CH_URGENCY = range(15, 22)

# Indices into the reference's 26 planes that bnash keeps, in bnash order (tomato planes dropped).
REFERENCE_CHANNELS: tuple[int, ...] = (*range(0, 10), 10, 11, 12, 14, 15, 16, 18, 20, 21, 22, 23, 25)


def grid_shape(layout: Layout) -> tuple[int, int, int]:
    """``(channels, height, width)`` of one agent's lossless grid."""
    return (NUM_GRID_CHANNELS, layout.height, layout.width)


def _terrain_planes(layout: Layout) -> np.ndarray:
    planes = np.zeros((len(_TERRAIN_ORDER), layout.num_cells), dtype=np.uint8)
    for k, code in enumerate(_TERRAIN_ORDER):
        planes[k, layout.terrain == code] = 1
    return planes


@numba.njit(cache=True, nogil=True, inline="always")
def _mark_object(o: np.ndarray, cell: int, obj: int) -> None:
    """Planes of an object outside a pot, held or on a counter: a soup there is always done."""
    if obj == C.ONION:
        o[_CH_ONIONS, cell] += 1
    elif obj == C.DISH:
        o[_CH_DISHES, cell] += 1
    elif obj == C.SOUP:
        o[_CH_ONIONS_IN_SOUP, cell] += C.ONIONS_PER_SOUP
        o[_CH_DONE, cell] += 1


@numba.njit(cache=True, nogil=True)
def encode_grid_inplace(
    data: np.ndarray,
    terrain_planes: np.ndarray,
    counter_cells: np.ndarray,
    pot_cells: np.ndarray,
    horizon: int,
    out: np.ndarray,
) -> None:
    """Write the lossless grid of every game into ``out`` ``(B, 2, 22, num_cells)`` uint8."""
    n_counters = counter_cells.shape[0]
    n_pots = pot_cells.shape[0]
    pot_on = COUNTERS + n_counters
    pot_tk = pot_on + n_pots
    n_cells = out.shape[3]
    for b in range(data.shape[0]):
        row = data[b]
        for a in range(2):
            o = out[b, a]
            o[:] = 0
            for k in range(terrain_planes.shape[0]):
                o[_TERRAIN_CHANNEL0 + k, :] = terrain_planes[k]
            for rel in range(2):
                p = a if rel == 0 else 1 - a
                cell = row[CELL + p]
                o[rel, cell] = 1
                o[2 + 4 * rel + row[DIR + p], cell] = 1
                _mark_object(o, cell, row[HELD + p])
            for k in range(n_counters):
                _mark_object(o, counter_cells[k], row[COUNTERS + k])
            for k in range(n_pots):
                onions = row[pot_on + k]
                tick = row[pot_tk + k]
                cell = pot_cells[k]
                if tick < 0:
                    o[_CH_ONIONS_IN_POT, cell] = onions
                else:
                    o[_CH_ONIONS_IN_SOUP, cell] = onions
                    o[_CH_COOK_LEFT, cell] = C.COOK_TIME_TICKS - tick if tick < C.COOK_TIME_TICKS else 0
                    if tick >= C.COOK_TIME_TICKS:
                        o[_CH_DONE, cell] = 1
            if horizon - row[TIMESTEP] < C.URGENCY_STEPS:
                for c in range(n_cells):
                    o[_CH_URGENCY, c] = 1


class LosslessGrid:
    """Encodes batches of one layout as lossless grids; holds the layout's terrain planes.

    Args:
        layout: the kitchen.
        horizon_steps: episode length, for the urgency plane.

    Attributes:
        shape: one agent's observation shape, ``(NUM_GRID_CHANNELS, height, width)``.
    """

    def __init__(self, layout: Layout, horizon_steps: int = C.DEFAULT_HORIZON_STEPS) -> None:
        if horizon_steps < 1:
            raise ValueError(f"horizon_steps must be >= 1, got {horizon_steps}")
        self.layout = layout
        self.horizon_steps = horizon_steps
        self.shape = grid_shape(layout)
        self._terrain_planes = _terrain_planes(layout)

    def encode(self, state: BatchState, out: np.ndarray | None = None) -> np.ndarray:
        """``(B, 2, 22, height, width)`` uint8 lossless grids; writes into ``out`` if given."""
        b = state.num_games
        if out is None:
            out = np.empty((b, 2, *self.shape), dtype=np.uint8)
        flat = out.reshape(b, 2, NUM_GRID_CHANNELS, self.layout.num_cells)
        encode_grid_inplace(
            state.data, self._terrain_planes, self.layout.counter_cells, self.layout.pot_cells, self.horizon_steps, flat
        )
        return out
