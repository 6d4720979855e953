"""Kitchen layouts as data: grid strings parsed into an immutable :class:`Layout`.

A layout file is plain text, one grid row per line, rows as y and columns as x. The symbols are:

====== ===================================================
symbol meaning
====== ===================================================
``' '`` floor, the only walkable tile
``X``  counter: holds one object
``P``  pot: takes up to three onions, then cooks by itself
``O``  onion dispenser
``D``  dish dispenser
``S``  serving location: deliver a finished soup here
``1``  floor where player 0 starts (facing north)
``2``  floor where player 1 starts (facing north)
====== ===================================================

The border must not be walkable, as in the reference implementation. The five layouts of the 2019
study ship with bnash; :func:`load_layout` also takes the 2019 names (``random0``, ``random3``) and
the path of a user's own layout file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from bnash.env import constants as C

SYMBOL_TO_TERRAIN: dict[str, int] = {
    " ": C.FLOOR,
    "X": C.COUNTER,
    "P": C.POT,
    "O": C.ONION_DISPENSER,
    "D": C.DISH_DISPENSER,
    "S": C.SERVING,
    "1": C.FLOOR,
    "2": C.FLOOR,
}
TERRAIN_TO_SYMBOL: dict[int, str] = {v: k for k, v in SYMBOL_TO_TERRAIN.items() if k not in "12"}
PLAYER_SYMBOLS = ("1", "2")

#: The five layouts of the 2019 study, by bnash name.
STUDY_LAYOUTS: tuple[str, ...] = (
    "cramped_room",
    "asymmetric_advantages",
    "coordination_ring",
    "forced_coordination",
    "counter_circuit",
)
#: Names used in the 2019 human data and code, mapped to bnash names.
LAYOUT_ALIASES: dict[str, str] = {"random0": "forced_coordination", "random3": "counter_circuit"}
#: bnash names mapped back to the names of the 2019 human data.
HUMAN_DATA_NAMES: dict[str, str] = {
    **{name: name for name in STUDY_LAYOUTS},
    **{v: k for k, v in LAYOUT_ALIASES.items()},
}


class LayoutError(ValueError):
    """A layout name is unknown or a grid is malformed."""


@dataclass(frozen=True, eq=False)
class Layout:
    """A parsed kitchen. Cells are numbered row-major: ``cell = y * width + x``.

    Attributes:
        name: the bnash name, or the file stem for a user layout.
        rows: the grid rows as given, players included.
        terrain: ``(height * width,)`` int8 terrain code per cell (``constants.FLOOR`` ...).
        start_cells: ``(2,)`` start cell of players 0 and 1.
        counter_cells, pot_cells: cells of counters and pots, row-major; a counter's index in
            ``counter_cells`` is its slot in the state (see ``state.py``).
        cell_counter, cell_pot: ``(height * width,)`` index of the counter or pot at a cell, or -1.
        neighbour: ``(height * width, 4)`` the cell one step in each direction, or -1 off the grid.
    """

    name: str
    rows: tuple[str, ...]
    width: int
    height: int
    terrain: np.ndarray = field(repr=False)
    start_cells: np.ndarray = field(repr=False)
    counter_cells: np.ndarray = field(repr=False)
    pot_cells: np.ndarray = field(repr=False)
    cell_counter: np.ndarray = field(repr=False)
    cell_pot: np.ndarray = field(repr=False)
    neighbour: np.ndarray = field(repr=False)

    @property
    def num_cells(self) -> int:
        return self.width * self.height

    @property
    def num_counters(self) -> int:
        return int(self.counter_cells.shape[0])

    @property
    def num_pots(self) -> int:
        return int(self.pot_cells.shape[0])

    def cells_of(self, terrain_code: int) -> np.ndarray:
        """Row-major cells holding ``terrain_code``."""
        return np.flatnonzero(self.terrain == terrain_code).astype(np.int32)

    def xy(self, cell: int) -> tuple[int, int]:
        return int(cell) % self.width, int(cell) // self.width

    def cell(self, x: int, y: int) -> int:
        return y * self.width + x

    @property
    def human_data_name(self) -> str | None:
        """The layout's name in the 2019 human data, or None if it has no human data."""
        return HUMAN_DATA_NAMES.get(self.name)

    def __repr__(self) -> str:
        return f"Layout({self.name!r}, {self.width}x{self.height})"


def parse_grid(grid: str | list[str] | tuple[str, ...], name: str = "custom") -> Layout:
    """Parse grid rows into a :class:`Layout`, checking every rule of the symbol table.

    Raises:
        LayoutError: naming the row (0-based y) and character that break a rule.
    """
    rows = tuple(grid.splitlines()) if isinstance(grid, str) else tuple(grid)
    while rows and not rows[-1].strip():
        rows = rows[:-1]
    if not rows:
        raise LayoutError(f"layout {name!r}: the grid is empty")
    width, height = len(rows[0]), len(rows)
    players: dict[str, tuple[int, int]] = {}
    for y, row in enumerate(rows):
        if len(row) != width:
            raise LayoutError(
                f"layout {name!r}: row {y} ({row!r}) has {len(row)} characters, row 0 has {width}"
            )
        for x, ch in enumerate(row):
            if ch not in SYMBOL_TO_TERRAIN:
                raise LayoutError(
                    f"layout {name!r}: row {y} ({row!r}) has unknown character {ch!r} at column {x};"
                    f" allowed: {sorted(SYMBOL_TO_TERRAIN)}"
                )
            on_border = x in (0, width - 1) or y in (0, height - 1)
            if on_border and SYMBOL_TO_TERRAIN[ch] == C.FLOOR:
                raise LayoutError(
                    f"layout {name!r}: row {y} ({row!r}) has walkable {ch!r} on the border at"
                    f" column {x}; the border must be counters, pots, dispensers or serving"
                )
            if ch in PLAYER_SYMBOLS:
                if ch in players:
                    raise LayoutError(f"layout {name!r}: row {y} repeats player start {ch!r}")
                players[ch] = (x, y)
    for ch in PLAYER_SYMBOLS:
        if ch not in players:
            raise LayoutError(f"layout {name!r}: the grid has no start {ch!r} for player {int(ch) - 1}")
    terrain = np.array([SYMBOL_TO_TERRAIN[ch] for row in rows for ch in row], dtype=np.int8)
    for code, symbol in ((C.POT, "P"), (C.ONION_DISPENSER, "O"), (C.DISH_DISPENSER, "D"), (C.SERVING, "S")):
        if not (terrain == code).any():
            raise LayoutError(f"layout {name!r}: the grid needs at least one {symbol!r}")

    counter_cells = np.flatnonzero(terrain == C.COUNTER).astype(np.int32)
    pot_cells = np.flatnonzero(terrain == C.POT).astype(np.int32)
    cell_counter = np.full(width * height, -1, dtype=np.int32)
    cell_counter[counter_cells] = np.arange(counter_cells.size, dtype=np.int32)
    cell_pot = np.full(width * height, -1, dtype=np.int32)
    cell_pot[pot_cells] = np.arange(pot_cells.size, dtype=np.int32)
    neighbour = np.full((width * height, C.NUM_DIRECTIONS), -1, dtype=np.int32)
    for cell in range(width * height):
        x, y = cell % width, cell // width
        for d, (dx, dy) in enumerate(C.DIRECTION_DELTAS):
            if 0 <= x + dx < width and 0 <= y + dy < height:
                neighbour[cell, d] = (y + dy) * width + (x + dx)
    start_cells = np.array([players[ch][1] * width + players[ch][0] for ch in PLAYER_SYMBOLS], dtype=np.int32)
    for arr in (terrain, start_cells, counter_cells, pot_cells, cell_counter, cell_pot, neighbour):
        arr.setflags(write=False)
    return Layout(
        name=name,
        rows=rows,
        width=width,
        height=height,
        terrain=terrain,
        start_cells=start_cells,
        counter_cells=counter_cells,
        pot_cells=pot_cells,
        cell_counter=cell_counter,
        cell_pot=cell_pot,
        neighbour=neighbour,
    )


def known_layouts() -> list[str]:
    """Names :func:`load_layout` accepts besides file paths: shipped layouts and 2019 aliases."""
    files = resources.files("bnash.env.layout_files").iterdir()
    shipped = sorted(p.name[: -len(".layout")] for p in files if p.name.endswith(".layout"))
    return shipped + sorted(LAYOUT_ALIASES)


def load_layout(name_or_path: str) -> Layout:
    """Load a shipped layout by name (2019 aliases accepted) or a user's layout file by path.

    Shipped layouts are parsed once and shared.

    Raises:
        LayoutError: for an unknown name (listing the known ones) or a malformed grid.
    """
    return _load_layout(LAYOUT_ALIASES.get(name_or_path, name_or_path))


@lru_cache(maxsize=64)
def _load_layout(canonical: str) -> Layout:
    name_or_path = canonical
    shipped = resources.files("bnash.env.layout_files").joinpath(f"{canonical}.layout")
    if shipped.is_file():
        return parse_grid(shipped.read_text(), name=canonical)
    path = Path(name_or_path)
    if path.suffix == ".layout" or path.is_file():
        if not path.is_file():
            raise LayoutError(f"layout file {str(path)!r} does not exist")
        return parse_grid(path.read_text(), name=path.stem)
    raise LayoutError(
        f"unknown layout {name_or_path!r}; known layouts: {', '.join(known_layouts())},"
        " or the path of a .layout file"
    )
