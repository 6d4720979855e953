"""Tests of bnash.env.render: the text grid, RGB frames, and GIF writing."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from bnash.env import constants as C
from bnash.env.dynamics import step
from bnash.env.layouts import load_layout
from bnash.env.render import ascii_view, episode_gif, hud_line, rgb_frame, write_gif
from bnash.env.state import BatchState, start_state, state_from_dict

TILE_PX = 16  # small tiles keep the tests fast; the drawing scales with tile_px


def _cell_text(view: str, x: int, y: int) -> str:
    """The two characters of cell (x, y) in an ascii_view."""
    return view.splitlines()[y][2 * x : 2 * x + 2]


def _tile(frame: np.ndarray, x: int, y: int, tile_px: int = TILE_PX) -> np.ndarray:
    return frame[y * tile_px : (y + 1) * tile_px, x * tile_px : (x + 1) * tile_px]


def _cramped_game(**overrides: object) -> dict:
    game: dict = {
        "players": [
            {"position": (1, 2), "orientation": (0, -1), "held_object": None},
            {"position": (3, 1), "orientation": (0, -1), "held_object": None},
        ],
        "counters": {},
        "pots": {},
        "timestep": 0,
    }
    game.update(overrides)
    return game


# --- ascii_view ---


def test_ascii_view_start_state_shows_grid_and_players() -> None:
    lay = load_layout("cramped_room")
    view = ascii_view(start_state(lay))
    lines = view.splitlines()
    grid = lines[: lay.height]
    assert all(len(line) == 2 * lay.width for line in grid)
    # The first characters of the cells are the layout rows, where the grid's start symbols 1 and 2
    # become the index of the player standing there, 0 and 1.
    for y, row in enumerate(lay.rows):
        assert grid[y][0::2] == row.replace("1", "0").replace("2", "1")
    assert _cell_text(view, 1, 2) == "0^"
    assert _cell_text(view, 3, 1) == "1^"
    assert lines[lay.height] == "t=0 | p0 holds nothing | p1 holds nothing"
    assert lines[lay.height + 1] == "pot (2, 0): empty"


def test_ascii_view_shows_counter_objects_pots_and_held() -> None:
    lay = load_layout("cramped_room")
    game = _cramped_game(
        counters={(0, 2): "onion", (4, 2): "soup"},
        pots={(2, 0): {"onions": 2, "cook_tick": C.POT_IDLE}},
        timestep=17,
    )
    game["players"][0].update(orientation=(1, 0), held_object="dish")
    game["players"][1].update(orientation=(0, 1))
    view = ascii_view(state_from_dict(lay, game))
    assert _cell_text(view, 0, 2) == "Xo"
    assert _cell_text(view, 4, 2) == "Xs"
    assert _cell_text(view, 2, 0) == "P2"
    assert _cell_text(view, 1, 2) == "0>"
    assert _cell_text(view, 3, 1) == "1v"
    assert "t=17 | p0 holds dish | p1 holds nothing" in view
    assert "pot (2, 0): 2 onions, idle" in view


@pytest.mark.parametrize(
    ("onions", "tick", "mark", "status"),
    [(3, 5, "P~", "cooking 5/20"), (3, C.COOK_TIME_TICKS, "P!", "ready")],
)
def test_ascii_view_pot_cooking_and_ready(onions: int, tick: int, mark: str, status: str) -> None:
    lay = load_layout("cramped_room")
    view = ascii_view(state_from_dict(lay, _cramped_game(pots={(2, 0): {"onions": onions, "cook_tick": tick}})))
    assert _cell_text(view, 2, 0) == mark
    assert status in view.splitlines()[-1]


def test_ascii_view_picks_the_game_of_a_batch() -> None:
    lay = load_layout("cramped_room")
    moved = step(start_state(lay, 2), np.array([[C.STAY, C.STAY], [C.EAST, C.STAY]])).state
    assert _cell_text(ascii_view(moved, game=0), 1, 2) == "0^"
    assert _cell_text(ascii_view(moved, game=1), 2, 2) == "0>"
    with pytest.raises(IndexError):
        ascii_view(moved, game=2)


# --- rgb_frame ---


@pytest.mark.parametrize("name", ["cramped_room", "counter_circuit"])
def test_rgb_frame_shape_and_dtype(name: str) -> None:
    lay = load_layout(name)
    frame = rgb_frame(start_state(lay), tile_px=TILE_PX)
    assert frame.shape == (lay.height * TILE_PX, lay.width * TILE_PX, 3)
    assert frame.dtype == np.uint8
    hud = rgb_frame(start_state(lay), tile_px=TILE_PX, hud_text="t=0")
    assert hud.shape[1:] == frame.shape[1:] and hud.shape[0] > frame.shape[0]


def test_rgb_frame_rejects_tiny_tiles() -> None:
    with pytest.raises(ValueError, match="tile_px"):
        rgb_frame(start_state(load_layout("cramped_room")), tile_px=2)


def test_rgb_frame_player_changes_its_tile() -> None:
    lay = load_layout("cramped_room")
    here = rgb_frame(start_state(lay), tile_px=TILE_PX)
    game = _cramped_game()
    game["players"][0]["position"] = (2, 2)
    away = rgb_frame(state_from_dict(lay, game), tile_px=TILE_PX)
    centre = TILE_PX // 2
    assert not np.array_equal(_tile(here, 1, 2)[centre, centre], _tile(away, 1, 2)[centre, centre])
    # The player now drawn at (2, 2) changes that tile the other way round.
    assert not np.array_equal(_tile(here, 2, 2), _tile(away, 2, 2))
    # Players 0 and 1 have distinct body colours.
    assert not np.array_equal(_tile(here, 1, 2)[centre, centre], _tile(here, 3, 1)[centre, centre])


def test_rgb_frame_player_direction_and_held_object_show() -> None:
    lay = load_layout("cramped_room")
    base = rgb_frame(start_state(lay), tile_px=TILE_PX)
    turned = _cramped_game()
    turned["players"][0]["orientation"] = (0, 1)
    holding = _cramped_game()
    holding["players"][0]["held_object"] = "onion"
    assert not np.array_equal(_tile(base, 1, 2), _tile(rgb_frame(state_from_dict(lay, turned), tile_px=TILE_PX), 1, 2))
    assert not np.array_equal(_tile(base, 1, 2), _tile(rgb_frame(state_from_dict(lay, holding), tile_px=TILE_PX), 1, 2))


def test_rgb_frame_pot_states_differ() -> None:
    lay = load_layout("cramped_room")

    def pot_tile(onions: int, tick: int) -> np.ndarray:
        pots = {(2, 0): {"onions": onions, "cook_tick": tick}} if onions else {}
        return _tile(rgb_frame(state_from_dict(lay, _cramped_game(pots=pots)), tile_px=TILE_PX), 2, 0)

    empty, two, cooking, ready = pot_tile(0, -1), pot_tile(2, -1), pot_tile(3, 10), pot_tile(3, C.COOK_TIME_TICKS)
    tiles = [empty, two, cooking, ready]
    for i in range(len(tiles)):
        for j in range(i + 1, len(tiles)):
            assert not np.array_equal(tiles[i], tiles[j]), (i, j)


def test_rgb_frame_counter_object_shows() -> None:
    lay = load_layout("cramped_room")
    bare = rgb_frame(start_state(lay), tile_px=TILE_PX)
    with_onion = rgb_frame(state_from_dict(lay, _cramped_game(counters={(0, 2): "onion"})), tile_px=TILE_PX)
    assert not np.array_equal(_tile(bare, 0, 2), _tile(with_onion, 0, 2))
    # Only that tile changed.
    mask = np.ones(bare.shape[:2], dtype=bool)
    mask[2 * TILE_PX : 3 * TILE_PX, 0:TILE_PX] = False
    assert np.array_equal(bare[mask], with_onion[mask])


# --- write_gif and episode_gif ---


def _distinct_frames(n: int) -> list[np.ndarray]:
    return [np.full((12, 20, 3), 40 * k, dtype=np.uint8) for k in range(n)]


def test_write_gif_round_trip(tmp_path: Path) -> None:
    out = write_gif(_distinct_frames(3), tmp_path / "three.gif", fps=5)
    assert out == tmp_path / "three.gif" and out.is_file()
    back = iio.imread(out, index=None, plugin="pillow")
    assert back.shape[0] == 3
    assert back.shape[1:3] == (12, 20)


def test_write_gif_rejects_bad_input(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="at least one frame"):
        write_gif([], tmp_path / "empty.gif")
    frames = [*_distinct_frames(2), np.zeros((10, 20, 3), dtype=np.uint8)]
    with pytest.raises(ValueError, match="shape"):
        write_gif(frames, tmp_path / "mixed.gif")
    with pytest.raises(ValueError, match="uint8"):
        write_gif([np.zeros((12, 20, 3), dtype=np.float64)], tmp_path / "float.gif")
    assert not (tmp_path / "mixed.gif").exists()


def _random_rollout(num_steps: int, num_games: int = 1, seed: int = 0) -> list[BatchState]:
    rng = np.random.default_rng(seed)
    states = [start_state(load_layout("cramped_room"), num_games)]
    for _ in range(num_steps):
        states.append(step(states[-1], rng.integers(0, C.NUM_ACTIONS, size=(num_games, 2))).state)
    return states


def test_episode_gif_random_rollout(tmp_path: Path) -> None:
    lay = load_layout("cramped_room")
    states = _random_rollout(6)
    out = episode_gif(lay, states, tmp_path / "episode.gif", tile_px=TILE_PX, fps=10, scores=[0] * len(states))
    back = iio.imread(out, index=None, plugin="pillow")
    # The HUD shows the timestep, so no two frames are alike and none is folded into another.
    assert back.shape[0] == len(states)
    assert back.shape[2] == lay.width * TILE_PX
    assert back.shape[1] > lay.height * TILE_PX


def test_episode_gif_accepts_batch_trajectory_and_game_index(tmp_path: Path) -> None:
    lay = load_layout("cramped_room")
    batches = _random_rollout(4, num_games=3)
    from_list = episode_gif("cramped_room", batches, tmp_path / "list.gif", game=2, tile_px=TILE_PX, hud=False)
    trajectory = BatchState.concat([b.select(2) for b in batches])
    from_rows = episode_gif(lay, trajectory, tmp_path / "rows.gif", tile_px=TILE_PX, hud=False)
    packed = np.stack([b.data for b in batches])
    from_packed = episode_gif(lay, packed, tmp_path / "packed.gif", game=2, tile_px=TILE_PX, hud=False)
    frames = [iio.imread(p, index=None, plugin="pillow") for p in (from_list, from_rows, from_packed)]
    assert np.array_equal(frames[0], frames[1]) and np.array_equal(frames[0], frames[2])
    assert frames[0].shape[1:3] == (lay.height * TILE_PX, lay.width * TILE_PX)


def test_episode_gif_rejects_mismatches(tmp_path: Path) -> None:
    states = _random_rollout(2)
    with pytest.raises(ValueError, match="layout"):
        episode_gif(load_layout("counter_circuit"), states, tmp_path / "other.gif", tile_px=TILE_PX)
    with pytest.raises(ValueError, match="scores"):
        episode_gif(states[0].layout, states, tmp_path / "scores.gif", tile_px=TILE_PX, scores=[0])
    with pytest.raises(ValueError, match="at least one state"):
        episode_gif(states[0].layout, [], tmp_path / "none.gif")


def test_hud_line() -> None:
    state = state_from_dict(load_layout("cramped_room"), _cramped_game(timestep=12))
    assert hud_line(state) == "t=12"
    assert hud_line(state, score=20) == "t=12  score=20"
