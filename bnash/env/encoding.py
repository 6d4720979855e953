"""Ego-centric observations: a lossless grid for CNNs and compact features for MLPs.

**Lossless grid**, ``(B, 2, NUM_GRID_CHANNELS, height, width)`` uint8; ``[:, a]`` is agent a's view,
with agent a as "self". It is the reference's ``lossless_state_encoding`` without its four tomato
planes, channels first (the reference is ``(width, height, channels)``):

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

**Compact features**, ``(B, 2, num_features(layout))`` float32, for agent a (self first):

====================== ==== ==================================================================
block                  size meaning
====================== ==== ==================================================================
self orientation       4    one-hot N, S, E, W
self held              4    one-hot nothing, onion, dish, soup
self position          2    x / width, y / height
other orientation      4    as above, for the other player
other held             4
other relative pos     2    (x_other - x_self) / width, (y_other - y_self) / height
per pot (each)         5    onions / 3, idle-with-onions, cooking, ready,
                            cook ticks remaining / 20
per pot (each)         2    (x_pot - x_self) / width, (y_pot - y_self) / height
nearest-object blocks  3x6  for onion dispenser, dish dispenser, serving, onion on a counter,
                            dish on a counter, soup on a counter: (dx / width, dy / height,
                            present) of the closest one by Manhattan distance
time left              1    (horizon - t) / horizon, clipped to [0, 1]
====================== ==== ==================================================================
"""

from __future__ import annotations

import numba
import numpy as np

from bnash.env import constants as C
from bnash.env.layouts import Layout
from bnash.env.state import CELL, COUNTERS, DIR, HELD, TIMESTEP, BatchState, StateSpec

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

_PER_POT = 7
_NEAREST_KINDS = 6
_FIXED_FEATURES = 4 + 4 + 2 + 4 + 4 + 2 + 3 * _NEAREST_KINDS + 1


def num_features(layout: Layout) -> int:
    """Length of the compact feature vector for ``layout``."""
    return _FIXED_FEATURES + _PER_POT * layout.num_pots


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


@numba.njit(cache=True, nogil=True)
def encode_features_inplace(
    data: np.ndarray,
    width: int,
    height: int,
    counter_cells: np.ndarray,
    pot_cells: np.ndarray,
    fixed_cells: np.ndarray,
    fixed_kind: np.ndarray,
    horizon: int,
    out: np.ndarray,
) -> None:
    """Write the compact features of every game into ``out`` ``(B, 2, num_features)`` float32.

    ``fixed_cells``/``fixed_kind`` list the dispenser and serving cells with their nearest-object
    block (0 onion dispenser, 1 dish dispenser, 2 serving).
    """
    n_counters = counter_cells.shape[0]
    n_pots = pot_cells.shape[0]
    pot_on = COUNTERS + n_counters
    pot_tk = pot_on + n_pots
    inv_w = 1.0 / width
    inv_h = 1.0 / height
    best = np.empty(_NEAREST_KINDS, dtype=np.int64)
    best_dx = np.empty(_NEAREST_KINDS, dtype=np.int64)
    best_dy = np.empty(_NEAREST_KINDS, dtype=np.int64)
    for b in range(data.shape[0]):
        row = data[b]
        for a in range(2):
            f = out[b, a]
            f[:] = 0.0
            me = row[CELL + a]
            mx = me % width
            my = me // width
            other = row[CELL + 1 - a]
            f[row[DIR + a]] = 1.0
            f[4 + row[HELD + a]] = 1.0
            f[8] = mx * inv_w
            f[9] = my * inv_h
            f[10 + row[DIR + 1 - a]] = 1.0
            f[14 + row[HELD + 1 - a]] = 1.0
            f[18] = (other % width - mx) * inv_w
            f[19] = (other // width - my) * inv_h
            i = 20
            for k in range(n_pots):
                onions = row[pot_on + k]
                tick = row[pot_tk + k]
                f[i] = onions / C.ONIONS_PER_SOUP
                if tick < 0:
                    f[i + 1] = 1.0 if onions > 0 else 0.0
                elif tick < C.COOK_TIME_TICKS:
                    f[i + 2] = 1.0
                    f[i + 4] = (C.COOK_TIME_TICKS - tick) / C.COOK_TIME_TICKS
                else:
                    f[i + 3] = 1.0
                f[i + 5] = (pot_cells[k] % width - mx) * inv_w
                f[i + 6] = (pot_cells[k] // width - my) * inv_h
                i += _PER_POT
            for kind in range(_NEAREST_KINDS):
                best[kind] = 1 << 30
            for j in range(fixed_cells.shape[0]):
                cell = fixed_cells[j]
                dx = cell % width - mx
                dy = cell // width - my
                dist = abs(dx) + abs(dy)
                kind = fixed_kind[j]
                if dist < best[kind]:
                    best[kind] = dist
                    best_dx[kind] = dx
                    best_dy[kind] = dy
            for k in range(n_counters):
                obj = row[COUNTERS + k]
                if obj == C.NOTHING:
                    continue
                kind = 2 + obj  # onion 3, dish 4, soup 5
                cell = counter_cells[k]
                dx = cell % width - mx
                dy = cell // width - my
                dist = abs(dx) + abs(dy)
                if dist < best[kind]:
                    best[kind] = dist
                    best_dx[kind] = dx
                    best_dy[kind] = dy
            for kind in range(_NEAREST_KINDS):
                if best[kind] < (1 << 30):
                    f[i] = best_dx[kind] * inv_w
                    f[i + 1] = best_dy[kind] * inv_h
                    f[i + 2] = 1.0
                i += 3
            left = (horizon - row[TIMESTEP]) / horizon
            f[i] = min(max(left, 0.0), 1.0)


class Encoder:
    """Encodes batches of one layout; holds the layout's precomputed tables.

    Args:
        layout: the kitchen.
        horizon_steps: episode length, for the urgency plane and the time-left feature.
    """

    def __init__(self, layout: Layout, horizon_steps: int = C.DEFAULT_HORIZON_STEPS) -> None:
        if horizon_steps < 1:
            raise ValueError(f"horizon_steps must be >= 1, got {horizon_steps}")
        self.layout = layout
        self.horizon_steps = horizon_steps
        self.spec = StateSpec.of(layout)
        self.grid_shape = grid_shape(layout)
        self.num_features = num_features(layout)
        self._terrain_planes = _terrain_planes(layout)
        kinds = {C.ONION_DISPENSER: 0, C.DISH_DISPENSER: 1, C.SERVING: 2}
        terrain = [int(t) for t in layout.terrain]
        fixed = [(cell, kinds[t]) for cell, t in enumerate(terrain) if t in kinds]
        self._fixed_cells = np.array([c for c, _ in fixed], dtype=np.int32)
        self._fixed_kind = np.array([k for _, k in fixed], dtype=np.int32)

    def grid(self, state: BatchState, out: np.ndarray | None = None) -> np.ndarray:
        """``(B, 2, 22, height, width)`` uint8 lossless grids; writes into ``out`` if given."""
        b = state.num_games
        if out is None:
            out = np.empty((b, 2, *self.grid_shape), dtype=np.uint8)
        flat = out.reshape(b, 2, NUM_GRID_CHANNELS, self.layout.num_cells)
        encode_grid_inplace(
            state.data, self._terrain_planes, self.layout.counter_cells, self.layout.pot_cells, self.horizon_steps, flat
        )
        return out

    def features(self, state: BatchState, out: np.ndarray | None = None) -> np.ndarray:
        """``(B, 2, num_features)`` float32 compact features; writes into ``out`` if given."""
        if out is None:
            out = np.empty((state.num_games, 2, self.num_features), dtype=np.float32)
        encode_features_inplace(
            state.data,
            self.layout.width,
            self.layout.height,
            self.layout.counter_cells,
            self.layout.pot_cells,
            self._fixed_cells,
            self._fixed_kind,
            self.horizon_steps,
            out,
        )
        return out
