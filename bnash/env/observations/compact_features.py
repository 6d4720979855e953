"""bnash's compact features: an ego-centric vector for MLPs, ``(B, 2, num_features(layout))`` float32.

``[:, a]`` is agent a's view, self first. Distances are Manhattan on the grid and positions are
fractions of the layout's width and height, so every entry lies in [-1, 1]:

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
from bnash.env.state import CELL, COUNTERS, DIR, HELD, TIMESTEP, BatchState

_PER_POT = 7
_NEAREST_KINDS = 6
_FIXED_FEATURES = 4 + 4 + 2 + 4 + 4 + 2 + 3 * _NEAREST_KINDS + 1


def num_features(layout: Layout) -> int:
    """Length of the compact feature vector for ``layout``."""
    return _FIXED_FEATURES + _PER_POT * layout.num_pots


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


class CompactFeatures:
    """Encodes batches of one layout as compact features; holds the layout's fixed-object tables.

    Args:
        layout: the kitchen.
        horizon_steps: episode length, for the time-left feature.

    Attributes:
        shape: one agent's observation shape, ``(num_features(layout),)``.
    """

    def __init__(self, layout: Layout, horizon_steps: int = C.DEFAULT_HORIZON_STEPS) -> None:
        if horizon_steps < 1:
            raise ValueError(f"horizon_steps must be >= 1, got {horizon_steps}")
        self.layout = layout
        self.horizon_steps = horizon_steps
        self.num_features = num_features(layout)
        self.shape: tuple[int, ...] = (self.num_features,)
        kinds = {C.ONION_DISPENSER: 0, C.DISH_DISPENSER: 1, C.SERVING: 2}
        terrain = [int(t) for t in layout.terrain]
        fixed = [(cell, kinds[t]) for cell, t in enumerate(terrain) if t in kinds]
        self._fixed_cells = np.array([c for c, _ in fixed], dtype=np.int32)
        self._fixed_kind = np.array([k for _, k in fixed], dtype=np.int32)

    def encode(self, state: BatchState, out: np.ndarray | None = None) -> np.ndarray:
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
