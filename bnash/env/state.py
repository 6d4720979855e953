"""The state of B independent games, packed into one ``(B, state_size)`` int32 array.

One row is one game. Packing everything into one contiguous row makes a branch a row copy, hands
the numba kernels a single array, and keeps a batch of 1024 games within the L2 cache.

Row layout, for a layout with ``nc`` counters and ``np`` pots (``StateSpec`` holds the offsets):

========================== ======================================================================
columns                    meaning
========================== ======================================================================
``0, 1``                   cell of player 0, 1 (``y * width + x``)
``2, 3``                   direction player 0, 1 faces (``constants.NORTH`` ... ``WEST``)
``4, 5``                   object player 0, 1 holds (``constants.NOTHING`` ... ``SOUP``)
``6``                      timestep
``7 : 7+nc``               object on each counter, in ``Layout.counter_cells`` order
``7+nc : 7+nc+np``         onions in each pot, in ``Layout.pot_cells`` order
``7+nc+np : 7+nc+2np``     cook tick of each pot; ``constants.POT_IDLE`` (-1) while not cooking,
                           ready at ``constants.COOK_TIME_TICKS``
========================== ======================================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from bnash.env import constants as C
from bnash.env.layouts import Layout

CELL, DIR, HELD, TIMESTEP, COUNTERS = 0, 2, 4, 6, 7


@dataclass(frozen=True)
class StateSpec:
    """Column offsets of the packed state for one layout."""

    num_counters: int
    num_pots: int

    @property
    def pot_onions(self) -> int:
        return COUNTERS + self.num_counters

    @property
    def pot_tick(self) -> int:
        return COUNTERS + self.num_counters + self.num_pots

    @property
    def size(self) -> int:
        return COUNTERS + self.num_counters + 2 * self.num_pots

    @staticmethod
    def of(layout: Layout) -> StateSpec:
        return StateSpec(layout.num_counters, layout.num_pots)


@dataclass(frozen=True, eq=False)
class BatchState:
    """B games on one layout. Treat ``data`` as immutable: every function returns a new state.

    Attributes:
        layout: the kitchen all B games are played in.
        data: ``(B, StateSpec.of(layout).size)`` int32, the packed rows described above.
    """

    layout: Layout
    data: np.ndarray

    def __post_init__(self) -> None:
        spec = StateSpec.of(self.layout)
        if self.data.ndim != 2 or self.data.shape[1] != spec.size or self.data.dtype != np.int32:
            raise ValueError(
                f"state data for layout {self.layout.name!r} must be int32 of shape (B, {spec.size}),"
                f" got {self.data.dtype} {self.data.shape}"
            )

    # --- named views, all (B, ...) ---
    @property
    def spec(self) -> StateSpec:
        return StateSpec.of(self.layout)

    @property
    def num_games(self) -> int:
        return int(self.data.shape[0])

    @property
    def player_cell(self) -> np.ndarray:
        return self.data[:, CELL : CELL + 2]

    @property
    def player_xy(self) -> np.ndarray:
        """``(B, 2, 2)`` (x, y) of each player."""
        cell = self.player_cell
        return np.stack([cell % self.layout.width, cell // self.layout.width], axis=-1)

    @property
    def player_dir(self) -> np.ndarray:
        return self.data[:, DIR : DIR + 2]

    @property
    def held(self) -> np.ndarray:
        return self.data[:, HELD : HELD + 2]

    @property
    def timestep(self) -> np.ndarray:
        return self.data[:, TIMESTEP]

    @property
    def counter_objects(self) -> np.ndarray:
        return self.data[:, COUNTERS : self.spec.pot_onions]

    @property
    def pot_onions(self) -> np.ndarray:
        return self.data[:, self.spec.pot_onions : self.spec.pot_tick]

    @property
    def pot_tick(self) -> np.ndarray:
        return self.data[:, self.spec.pot_tick : self.spec.size]

    # --- batch operations ---
    def copy(self) -> BatchState:
        return BatchState(self.layout, self.data.copy())

    def branch(self, num_branches: int) -> BatchState:
        """Each game repeated ``num_branches`` times, consecutively: ``(B * num_branches, S)``."""
        return BatchState(self.layout, np.repeat(self.data, num_branches, axis=0))

    def select(self, index: Any) -> BatchState:
        """The games at ``index`` (an int, slice or index array), as a new batch."""
        rows = self.data[index]
        return BatchState(self.layout, np.ascontiguousarray(rows.reshape(-1, self.data.shape[1])))

    @staticmethod
    def concat(states: list[BatchState]) -> BatchState:
        return BatchState(states[0].layout, np.concatenate([s.data for s in states], axis=0))

    def equal_games(self, other: BatchState, ignore_timestep: bool = False) -> np.ndarray:
        """``(B,)`` bool, whether each game equals the other batch's game."""
        same = self.data == other.data
        if ignore_timestep:
            same[:, TIMESTEP] = True
        return same.all(axis=1)

    # --- readable form of one game ---
    def to_dict(self, game: int = 0) -> dict[str, Any]:
        """Game ``game`` as plain Python: positions as (x, y), objects by name."""
        lay, row = self.layout, self.data[game]
        spec = self.spec
        players = [
            {
                "position": lay.xy(row[CELL + i]),
                "orientation": C.DIRECTION_DELTAS[row[DIR + i]],
                "held_object": _object_name(row[HELD + i]),
            }
            for i in range(C.NUM_PLAYERS)
        ]
        counters = {
            lay.xy(cell): C.OBJECT_NAMES[row[COUNTERS + k]]
            for k, cell in enumerate(lay.counter_cells)
            if row[COUNTERS + k] != C.NOTHING
        }
        pots = {
            lay.xy(cell): {"onions": int(row[spec.pot_onions + k]), "cook_tick": int(row[spec.pot_tick + k])}
            for k, cell in enumerate(lay.pot_cells)
            if row[spec.pot_onions + k] > 0
        }
        return {"players": players, "counters": counters, "pots": pots, "timestep": int(row[TIMESTEP])}

    def __repr__(self) -> str:
        return f"BatchState({self.layout.name!r}, num_games={self.num_games})"


def _object_name(code: int) -> str | None:
    return None if code == C.NOTHING else C.OBJECT_NAMES[code]


def start_state(layout: Layout, num_games: int = 1) -> BatchState:
    """The standard start: players on their start cells facing north, nothing anywhere, t = 0."""
    spec = StateSpec.of(layout)
    data = np.zeros((num_games, spec.size), dtype=np.int32)
    data[:, CELL : CELL + 2] = layout.start_cells
    data[:, DIR : DIR + 2] = C.NORTH
    data[:, spec.pot_tick : spec.size] = C.POT_IDLE
    return BatchState(layout, data)


def state_from_dict(layout: Layout, game: dict[str, Any]) -> BatchState:
    """Inverse of :meth:`BatchState.to_dict`, for one game. Checks that objects sit where allowed.

    Raises:
        ValueError: naming the object or position that cannot be.
    """
    spec = StateSpec.of(layout)
    row = np.zeros(spec.size, dtype=np.int32)
    row[spec.pot_tick : spec.size] = C.POT_IDLE
    for i, player in enumerate(game["players"]):
        x, y = player["position"]
        if not (0 <= x < layout.width and 0 <= y < layout.height) or layout.terrain[layout.cell(x, y)] != C.FLOOR:
            raise ValueError(f"player {i} at {(x, y)} is not on floor of layout {layout.name!r}")
        row[CELL + i] = layout.cell(x, y)
        row[DIR + i] = C.DIRECTION_DELTAS.index(tuple(player["orientation"]))
        row[HELD + i] = _object_code(player["held_object"])
    for (x, y), name in game.get("counters", {}).items():
        k = layout.cell_counter[layout.cell(x, y)]
        if k < 0:
            raise ValueError(f"object {name!r} at {(x, y)} is not on a counter of layout {layout.name!r}")
        row[COUNTERS + k] = _object_code(name)
    for (x, y), pot in game.get("pots", {}).items():
        k = layout.cell_pot[layout.cell(x, y)]
        if k < 0:
            raise ValueError(f"soup at {(x, y)} is not in a pot of layout {layout.name!r}")
        onions, tick = int(pot["onions"]), int(pot["cook_tick"])
        if not 0 <= onions <= C.ONIONS_PER_SOUP or not C.POT_IDLE <= tick <= C.COOK_TIME_TICKS:
            raise ValueError(f"pot at {(x, y)} holds {onions} onions at cook tick {tick}, which cannot be")
        row[spec.pot_onions + k], row[spec.pot_tick + k] = onions, tick
    row[TIMESTEP] = int(game.get("timestep", 0))
    return BatchState(layout, row[None, :])


def _object_code(name: str | None) -> int:
    if name is None:
        return C.NOTHING
    if name not in C.OBJECT_NAMES[1:]:
        raise ValueError(f"unknown object {name!r}; known: {list(C.OBJECT_NAMES[1:])}")
    return C.OBJECT_NAMES.index(name)
