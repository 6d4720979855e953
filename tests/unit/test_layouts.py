"""Layouts parse from grid strings; bad names and malformed grids give precise errors."""

from __future__ import annotations

import numpy as np
import pytest

from bnash.env import constants as C
from bnash.env.layouts import STUDY_LAYOUTS, LayoutError, known_layouts, load_layout, parse_grid


def test_cramped_room_parses_as_in_the_2019_study() -> None:
    lay = load_layout("cramped_room")
    assert (lay.width, lay.height) == (5, 4)
    assert lay.rows == ("XXPXX", "O  2O", "X1  X", "XDXSX")
    assert [lay.xy(c) for c in lay.start_cells] == [(1, 2), (3, 1)]
    assert [lay.xy(c) for c in lay.pot_cells] == [(2, 0)]
    assert lay.terrain[lay.cell(0, 1)] == C.ONION_DISPENSER
    assert lay.terrain[lay.cell(1, 3)] == C.DISH_DISPENSER
    assert lay.terrain[lay.cell(3, 3)] == C.SERVING
    assert lay.num_counters == 9
    # The neighbour table points north from (1, 2) to (1, 1) and off the grid from the corner.
    assert lay.neighbour[lay.cell(1, 2), C.NORTH] == lay.cell(1, 1)
    assert lay.neighbour[lay.cell(0, 0), C.WEST] == -1


@pytest.mark.parametrize("name", STUDY_LAYOUTS)
def test_every_study_layout_loads(name: str) -> None:
    lay = load_layout(name)
    assert lay.name == name
    assert lay.num_pots >= 1 and lay.human_data_name is not None


def test_2019_names_are_aliases() -> None:
    assert load_layout("random0") is load_layout("forced_coordination")
    assert load_layout("random3").name == "counter_circuit"
    assert load_layout("counter_circuit").human_data_name == "random3"


def test_unknown_layout_lists_the_known_ones() -> None:
    with pytest.raises(LayoutError) as err:
        load_layout("kitchen_of_doom")
    for name in (*STUDY_LAYOUTS, "random0", "random3"):
        assert name in str(err.value)
    assert set(STUDY_LAYOUTS) <= set(known_layouts())


def test_user_layout_file(tmp_path) -> None:
    path = tmp_path / "mine.layout"
    path.write_text("XXPXX\nO1 2D\nXXSXX\n")
    lay = load_layout(str(path))
    assert lay.name == "mine" and (lay.width, lay.height) == (5, 3)
    with pytest.raises(LayoutError, match="does not exist"):
        load_layout(str(tmp_path / "missing.layout"))


@pytest.mark.parametrize(
    ("rows", "fragment"),
    [
        (("XXPXX", "O 1 2Q", "XDXSX"), "row 1"),
        (("XXPXX", "O1 2Q", "XDXSX"), "unknown character 'Q' at column 4"),
        (("XXPXX", "1  2O", "XDXSX"), "row 1 ('1  2O') has walkable '1' on the border at column 0"),
        (("XXPXX", "O1 1O", "XDXSX"), "repeats player start '1'"),
        (("XXPXX", "O1  O", "XDXSX"), "no start '2'"),
        (("XXXXX", "O1 2O", "XDXSX"), "needs at least one 'P'"),
        ((), "empty"),
    ],
)
def test_malformed_grid_names_row_and_character(rows: tuple[str, ...], fragment: str) -> None:
    with pytest.raises(LayoutError, match=None) as err:
        parse_grid(rows, name="bad")
    assert fragment in str(err.value)


def test_layout_tables_are_read_only() -> None:
    lay = load_layout("cramped_room")
    with pytest.raises(ValueError):
        lay.terrain[0] = C.FLOOR
    assert isinstance(lay.counter_cells, np.ndarray)
