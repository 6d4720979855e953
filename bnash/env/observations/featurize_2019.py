"""The 2019 hand-designed features (``featurize_state``), as a batched encoding of bnash states.

This is the observation the human models of Carroll et al. (2019) were cloned on: the reference's
``OvercookedGridworld.featurize_state(state, mlam, num_pots=2)`` with the medium-level action
manager of ``OvercookedEnv`` (``NO_COUNTERS_PARAMS``: no counter is a motion goal). It is proven
equal to the reference, value for value, by ``tests/integration/test_featurize_differential.py``.

**Layout of one player's observation**, ``(B, 2, 96)`` float32; ``[:, i]`` is player i's view.
Player i's block (46) is followed by the other player's own block (46), computed from *their*
point of view, then ``other - self`` (2) and self's absolute ``(x, y)`` (2):

===== ==== ==========================================================================
index size meaning (within a block; deltas are ``(x_target - x, y_target - y)``, raw cells)
===== ==== ==========================================================================
0     4    orientation one-hot N, S, E, W
4     4    held object one-hot in the reference's order onion, soup, dish, tomato
           (all zero when empty-handed)
8     2    closest onion: onion dispensers, then onions on counters; (0, 0) if held or
           none reachable
10    2    closest tomato: always (0, 0) on the 2019 layouts, kept so the vector is the
           reference's 96
12    2    closest dish: dish dispensers, then dishes on counters
14    2    closest soup on a counter
16    1    onions in that soup (in the held soup when one is held), else 0
17    1    tomatoes in it: always 0
18    2    closest serving location
20    2    closest empty counter
22    10   closest pot: exists, empty, full, cooking, ready, onions, tomatoes (0),
           cook ticks left (0 when idle or ready), (dx, dy)
32    10   second closest pot, the same; all zero when it does not exist or cannot be
           reached
42    4    wall indicators N, S, E, W: 1 unless the adjacent tile is floor
===== ==== ==========================================================================

**Closest** is by the reference motion planner's cost: the fewest actions from the player's
(cell, orientation) to a standable cell facing the target, moves and in-place turns costing one
each (a move into a non-floor tile turns the player). Candidates are taken in the reference's
order (dispensers row-major, then counter objects row-major) and the first one with the smallest
cost wins, as in the reference's strict ``<``. With ``counter_goals="none"``, the 2019 setting,
counters are never motion goals, so objects on counters and empty counters are never "closest";
``counter_goals="all"`` lets every counter be one.

The layout-only work (breadth-first search over every (cell, orientation) pair and the cost from
each to every feature tile) happens once per layout in :class:`Featurizer2019`; encoding a batch is
one numba call.
"""

from __future__ import annotations

from collections import deque
from typing import Final, Literal

import numba
import numpy as np

from bnash.env import constants as C
from bnash.env.layouts import Layout, LayoutError
from bnash.env.state import CELL, COUNTERS, DIR, HELD, BatchState

CounterGoals = Literal["none", "all"]
COUNTER_GOAL_CHOICES: Final = ("none", "all")

BLOCK_SIZE: Final = 46  # one player's features: 4 + 4 + 6*2 + 2 + 2*10 + 4
NUM_FEATURES_2019: Final = 2 * BLOCK_SIZE + 2 + 2  # both blocks, relative and absolute position
NUM_POT_SLOTS: Final = 2  # the reference's default num_pots
UNREACHABLE: Final = np.iinfo(np.int32).max

# Block offsets (see the table above).
_ORIENT, _HELD, _ONION, _TOMATO, _DISH, _SOUP, _SOUP_ONIONS, _SOUP_TOMATOES = 0, 4, 8, 10, 12, 14, 16, 17
_SERVING, _EMPTY_COUNTER, _POT0, _POT_SIZE, _WALL = 18, 20, 22, 10, 42
# bnash object code -> slot of the reference's held one-hot (onion, soup, dish, tomato); -1 nothing.
_HELD_SLOT = np.array([-1, 0, 2, 1], dtype=np.int64)


def _standable(layout: Layout) -> np.ndarray:
    return layout.terrain == C.FLOOR


def motion_distances(layout: Layout) -> np.ndarray:
    """``(cells * 4, cells * 4)`` int32 fewest actions between (cell, orientation) nodes.

    Node ``cell * 4 + d``. Each of the four moves turns the player toward it and moves it only
    onto floor (the reference's ``_move_if_direction``); other players do not block, as in the
    reference planner. ``UNREACHABLE`` where there is no path and for non-floor cells.
    """
    n_nodes = layout.num_cells * C.NUM_DIRECTIONS
    floor = _standable(layout)
    successors = np.full((n_nodes, C.NUM_DIRECTIONS), -1, dtype=np.int64)
    for cell in np.flatnonzero(floor):
        for d in range(C.NUM_DIRECTIONS):
            for move in range(C.NUM_DIRECTIONS):
                target = layout.neighbour[cell, move]
                moved = target >= 0 and floor[target]
                successors[cell * 4 + d, move] = (target if moved else cell) * 4 + move
    dist = np.full((n_nodes, n_nodes), UNREACHABLE, dtype=np.int32)
    for cell in np.flatnonzero(floor):
        for d in range(C.NUM_DIRECTIONS):
            source = cell * 4 + d
            row = dist[source]
            row[source] = 0
            queue = deque([source])
            while queue:
                node = queue.popleft()
                for nxt in successors[node]:
                    if row[nxt] == UNREACHABLE:
                        row[nxt] = row[node] + 1
                        queue.append(nxt)
    return dist


def feature_costs(layout: Layout, counter_goals: CounterGoals = "none") -> np.ndarray:
    """``(cells * 4, cells)`` int32 fewest actions from a node to face each tile, ready to interact.

    The minimum over the tile's motion goals (a floor neighbour, facing the tile) of
    :func:`motion_distances`; ``UNREACHABLE`` for floor tiles, unreachable tiles, and counters
    unless ``counter_goals == "all"`` (the reference's ``is_valid_motion_goal``).
    """
    if counter_goals not in COUNTER_GOAL_CHOICES:
        raise ValueError(f"counter_goals must be one of {list(COUNTER_GOAL_CHOICES)}, got {counter_goals!r}")
    dist = motion_distances(layout)
    floor = _standable(layout)
    costs = np.full((dist.shape[0], layout.num_cells), UNREACHABLE, dtype=np.int32)
    opposite = (C.SOUTH, C.NORTH, C.WEST, C.EAST)
    for tile in range(layout.num_cells):
        terrain = int(layout.terrain[tile])
        if terrain == C.FLOOR or (terrain == C.COUNTER and counter_goals == "none"):
            continue
        goals = [
            int(layout.neighbour[tile, d]) * 4 + opposite[d]
            for d in range(C.NUM_DIRECTIONS)
            if layout.neighbour[tile, d] >= 0 and floor[layout.neighbour[tile, d]]
        ]
        if goals:
            costs[:, tile] = dist[:, goals].min(axis=1)
    return costs


def check_reachable(layout: Layout, costs: np.ndarray) -> None:
    """Refuse a layout where some player cannot reach every kind of tile the game needs.

    Raises:
        LayoutError: naming the layout, the player and the tile kind no path leads to.
    """
    needed = {"pot": C.POT, "onion dispenser": C.ONION_DISPENSER, "dish dispenser": C.DISH_DISPENSER,
              "serving location": C.SERVING}
    for name, code in needed.items():
        tiles = layout.cells_of(code)
        reach = [bool((costs[int(start) * 4 + C.NORTH, tiles] < UNREACHABLE).any()) for start in layout.start_cells]
        if not any(reach):
            raise LayoutError(f"layout {layout.name!r}: no player can reach any {name}, so the 2019 features cannot be computed")
    for player, start in enumerate(layout.start_cells):
        reachable = costs[int(start) * 4 + C.NORTH]
        kinds = [layout.cells_of(code) for code in needed.values()]
        if not any((reachable[tiles] < UNREACHABLE).any() for tiles in kinds):
            raise LayoutError(f"layout {layout.name!r}: player {player} cannot reach any pot, dispenser or serving location")


@numba.njit(cache=True, nogil=True, inline="always")
def _closest(costs_row: np.ndarray, fixed: np.ndarray, row: np.ndarray, counter_cells: np.ndarray, want: int) -> int:
    """First candidate with the least cost: tiles in ``fixed``, then counters holding ``want``.

    ``want`` -1 takes no counters, 0 (``NOTHING``) takes the empty counters. Returns the tile or -1.
    """
    best, best_cost = -1, UNREACHABLE
    for j in range(fixed.shape[0]):
        c = costs_row[fixed[j]]
        if c < best_cost:
            best, best_cost = fixed[j], c
    if want >= 0:
        for k in range(counter_cells.shape[0]):
            if row[COUNTERS + k] == want:
                c = costs_row[counter_cells[k]]
                if c < best_cost:
                    best, best_cost = counter_cells[k], c
    return best


@numba.njit(cache=True, nogil=True, inline="always")
def _delta(f: np.ndarray, at: int, tile: int, x: int, y: int, width: int) -> None:
    if tile >= 0:
        f[at] = tile % width - x
        f[at + 1] = tile // width - y


@numba.njit(cache=True, nogil=True)
def _player_block(
    row: np.ndarray,
    p: int,
    width: int,
    costs: np.ndarray,
    wall: np.ndarray,
    counter_cells: np.ndarray,
    pot_cells: np.ndarray,
    onion_disp: np.ndarray,
    dish_disp: np.ndarray,
    serving: np.ndarray,
    none_fixed: np.ndarray,
    f: np.ndarray,
) -> None:
    """Write player ``p``'s 46 features of game ``row`` into ``f`` (zeroed by the caller)."""
    n_counters = counter_cells.shape[0]
    n_pots = pot_cells.shape[0]
    pot_on = COUNTERS + n_counters
    pot_tk = pot_on + n_pots
    cell = row[CELL + p]
    x = cell % width
    y = cell // width
    costs_row = costs[cell * 4 + row[DIR + p]]
    held = row[HELD + p]
    f[_ORIENT + row[DIR + p]] = 1.0
    if held != C.NOTHING:
        f[_HELD + _HELD_SLOT[held]] = 1.0
    if held != C.ONION:
        _delta(f, _ONION, _closest(costs_row, onion_disp, row, counter_cells, C.ONION), x, y, width)
    if held != C.DISH:
        _delta(f, _DISH, _closest(costs_row, dish_disp, row, counter_cells, C.DISH), x, y, width)
    if held == C.SOUP:
        f[_SOUP_ONIONS] = C.ONIONS_PER_SOUP
    else:
        soup = _closest(costs_row, none_fixed, row, counter_cells, C.SOUP)
        if soup >= 0:
            _delta(f, _SOUP, soup, x, y, width)
            f[_SOUP_ONIONS] = C.ONIONS_PER_SOUP  # a soup off its pot is always a 3-onion soup
    _delta(f, _SERVING, _closest(costs_row, serving, row, counter_cells, -1), x, y, width)
    _delta(f, _EMPTY_COUNTER, _closest(costs_row, none_fixed, row, counter_cells, C.NOTHING), x, y, width)
    # The two closest pots, the closest removed before looking for the next.
    taken = -1
    for slot in range(NUM_POT_SLOTS):
        best, best_cost = -1, UNREACHABLE
        for k in range(n_pots):
            if k != taken and costs_row[pot_cells[k]] < best_cost:
                best, best_cost = k, costs_row[pot_cells[k]]
        if best < 0:
            break
        taken = best
        at = _POT0 + slot * _POT_SIZE
        onions = row[pot_on + best]
        tick = row[pot_tk + best]
        f[at] = 1.0
        f[at + 1] = 1.0 if onions == 0 else 0.0
        cooking = tick >= 0 and tick < C.COOK_TIME_TICKS
        ready = tick >= C.COOK_TIME_TICKS
        f[at + 2] = 1.0 if (tick >= 0 or onions == C.ONIONS_PER_SOUP) else 0.0
        f[at + 3] = 1.0 if cooking else 0.0
        f[at + 4] = 1.0 if ready else 0.0
        f[at + 5] = onions
        f[at + 7] = C.COOK_TIME_TICKS - tick if cooking else 0.0
        _delta(f, at + 8, pot_cells[best], x, y, width)
    for d in range(C.NUM_DIRECTIONS):
        f[_WALL + d] = wall[cell, d]


@numba.njit(cache=True, nogil=True)
def featurize_inplace(
    data: np.ndarray,
    width: int,
    costs: np.ndarray,
    wall: np.ndarray,
    counter_cells: np.ndarray,
    pot_cells: np.ndarray,
    onion_disp: np.ndarray,
    dish_disp: np.ndarray,
    serving: np.ndarray,
    out: np.ndarray,
) -> None:
    """Write the 2019 features of every game into ``out`` ``(B, 2, 96)`` float32."""
    none_fixed = np.empty(0, dtype=counter_cells.dtype)
    for b in range(data.shape[0]):
        row = data[b]
        out[b] = 0.0
        for p in range(2):
            _player_block(row, p, width, costs, wall, counter_cells, pot_cells, onion_disp, dish_disp, serving,
                          none_fixed, out[b, p, :BLOCK_SIZE])
        for p in range(2):
            out[b, p, BLOCK_SIZE : 2 * BLOCK_SIZE] = out[b, 1 - p, :BLOCK_SIZE]
            me = row[CELL + p]
            other = row[CELL + 1 - p]
            out[b, p, 2 * BLOCK_SIZE] = other % width - me % width
            out[b, p, 2 * BLOCK_SIZE + 1] = other // width - me // width
            out[b, p, 2 * BLOCK_SIZE + 2] = me % width
            out[b, p, 2 * BLOCK_SIZE + 3] = me // width


class Featurizer2019:
    """The 2019 features of one layout; holds the layout's motion-planning tables.

    Args:
        layout: the kitchen.
        counter_goals: ``"none"`` (the 2019 setting, ``NO_COUNTERS_PARAMS``) or ``"all"``.

    Raises:
        LayoutError: at set-up, when a player cannot reach a pot, dispenser or serving location.
    """

    num_features: int = NUM_FEATURES_2019
    shape: tuple[int, ...] = (NUM_FEATURES_2019,)  # one player's observation shape

    def __init__(self, layout: Layout, counter_goals: CounterGoals = "none") -> None:
        self.layout = layout
        self.counter_goals = counter_goals
        self.costs = feature_costs(layout, counter_goals)
        # Counter goals change only the counters' costs, not those of the tiles this checks.
        check_reachable(layout, self.costs)
        floor = _standable(layout)
        wall = np.ones((layout.num_cells, C.NUM_DIRECTIONS), dtype=np.float32)
        has = layout.neighbour >= 0
        wall[has] = np.where(floor[layout.neighbour[has]], 0.0, 1.0)
        self.wall = wall
        self._onion = layout.cells_of(C.ONION_DISPENSER)
        self._dish = layout.cells_of(C.DISH_DISPENSER)
        self._serving = layout.cells_of(C.SERVING)

    def encode(self, state: BatchState, out: np.ndarray | None = None) -> np.ndarray:
        """``(B, 2, 96)`` float32, player i's view at ``[:, i]``; writes into ``out`` if given."""
        if state.layout is not self.layout and state.layout.name != self.layout.name:
            raise ValueError(f"state of layout {state.layout.name!r} given to the featurizer of {self.layout.name!r}")
        if out is None:
            out = np.empty((state.num_games, 2, NUM_FEATURES_2019), dtype=np.float32)
        featurize_inplace(state.data, self.layout.width, self.costs, self.wall, self.layout.counter_cells,
                          self.layout.pot_cells, self._onion, self._dish, self._serving, out)
        return out
