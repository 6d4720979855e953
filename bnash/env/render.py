"""Pictures of games: a text grid for logs and tests, RGB frames and animated GIFs for people.

Everything here is a pure function of a :class:`~bnash.env.state.BatchState` (one game of it, by
``game`` index). The frames are drawn from scratch with Pillow's ``ImageDraw``, so no sprite files
ship with bnash and a frame looks the same on every machine. GIFs are written with imageio.

* :func:`ascii_view` -- two characters per cell plus a legend; the scheme is in its docstring.
* :func:`rgb_frame` -- ``(height * tile_px, width * tile_px, 3)`` uint8, plus an optional HUD strip.
* :func:`write_gif` -- frames to an animated, looping GIF.
* :func:`episode_gif` -- render every state of an episode and write the GIF.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path
from typing import Final

import imageio.v3 as iio
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from bnash.env import constants as C
from bnash.env.layouts import TERRAIN_TO_SYMBOL, Layout, load_layout
from bnash.env.state import CELL, COUNTERS, DIR, HELD, TIMESTEP, BatchState, StateSpec

# --- Text view. ---
#: Arrow per direction, indexed by ``constants.NORTH`` ... ``WEST``.
DIRECTION_ARROWS: Final = ("^", "v", ">", "<")
#: Letter of an object lying on a counter, indexed by ``constants.NOTHING`` ... ``SOUP``.
OBJECT_LETTERS: Final = (" ", "o", "d", "s")
POT_COOKING_MARK: Final = "~"  # second character of a pot that is cooking
POT_READY_MARK: Final = "!"  # second character of a pot whose soup is ready

# --- Frames. ---
DEFAULT_TILE_PX: Final = 32
MIN_TILE_PX: Final = 8  # below this the onions and the cook bar no longer fit in a tile
DEFAULT_FPS: Final = 8
MS_PER_SECOND: Final = 1000

RGB = tuple[int, int, int]
FLOOR_RGB: Final[RGB] = (236, 228, 210)
FLOOR_LINE_RGB: Final[RGB] = (214, 204, 184)  # faint grid lines, so steps can be counted
COUNTER_RGB: Final[RGB] = (160, 114, 72)
COUNTER_TOP_RGB: Final[RGB] = (186, 140, 96)
CRATE_RGB: Final[RGB] = (104, 72, 44)  # dispensers are dark crates showing what they give
POT_RGB: Final[RGB] = (58, 58, 64)
POT_RIM_RGB: Final[RGB] = (24, 24, 28)
SERVING_RGB: Final[RGB] = (84, 96, 118)
SERVING_WINDOW_RGB: Final[RGB] = (196, 206, 224)
ONION_RGB: Final[RGB] = (238, 192, 38)
ONION_EDGE_RGB: Final[RGB] = (140, 100, 10)
DISH_RGB: Final[RGB] = (250, 250, 250)
DISH_EDGE_RGB: Final[RGB] = (130, 130, 130)
SOUP_RGB: Final[RGB] = (226, 96, 36)
BAR_BACK_RGB: Final[RGB] = (36, 36, 36)
BAR_COOKING_RGB: Final[RGB] = (245, 150, 30)
READY_RGB: Final[RGB] = (70, 200, 80)  # the bar and frame of a pot whose soup can be picked up
#: Body colour of players 0 and 1 (the blue and green chefs of the 2019 study).
PLAYER_RGB: Final[tuple[RGB, RGB]] = ((44, 96, 220), (36, 156, 64))
PLAYER_EDGE_RGB: Final[RGB] = (20, 20, 20)
ARROW_RGB: Final[RGB] = (20, 20, 20)
HUD_BACK_RGB: Final[RGB] = (30, 30, 34)
HUD_TEXT_RGB: Final[RGB] = (240, 240, 240)
MIN_HUD_PX: Final = 14  # the HUD text stays readable at small tile sizes


def _check_game(state: BatchState, game: int) -> np.ndarray:
    if not 0 <= game < state.num_games:
        raise IndexError(f"game {game} is out of range for a batch of {state.num_games} games")
    return state.data[game]


def _pot_mark(onions: int, tick: int) -> str:
    if tick >= C.COOK_TIME_TICKS:
        return POT_READY_MARK
    if tick >= 0:
        return POT_COOKING_MARK
    return str(onions) if onions > 0 else " "


def _pot_status(onions: int, tick: int) -> str:
    if tick >= C.COOK_TIME_TICKS:
        return f"{onions} onions, ready ({tick}/{C.COOK_TIME_TICKS})"
    if tick >= 0:
        return f"{onions} onions, cooking {tick}/{C.COOK_TIME_TICKS}"
    return f"{onions} onions, idle" if onions > 0 else "empty"


def ascii_view(state: BatchState, game: int = 0) -> str:
    """Game ``game`` of ``state`` as text: the grid, then a legend.

    Each cell is two characters; row ``y`` of the layout is line ``y``, cell ``x`` is columns
    ``2x, 2x+1``. The first character is the terrain symbol of ``layouts.py`` (``X`` counter,
    ``P`` pot, ``O`` onion dispenser, ``D`` dish dispenser, ``S`` serving, space floor); the
    second says what is there:

    ======== ==============================================================================
    cell     meaning
    ======== ==============================================================================
    ``"  "`` empty floor
    ``"0^"`` player 0 facing north; ``v`` south, ``>`` east, ``<`` west (``"1>"`` player 1 ...)
    ``"Xo"`` a counter with an onion on it; ``d`` dish, ``s`` soup, space for a bare counter
    ``"P2"`` a pot with 2 onions, not cooking (space for an empty pot)
    ``"P~"`` a pot that is cooking
    ``"P!"`` a pot whose soup is ready
    ======== ==============================================================================

    Players are numbered 0 and 1 as in the state (the layout grid's ``1`` and ``2``). The legend
    lines after the grid give the timestep, what each player holds, and every pot's onions and
    cook tick (out of ``constants.COOK_TIME_TICKS``), pots named by (x, y)::

        t=0 | p0 holds nothing | p1 holds onion
        pot (2, 0): 2 onions, idle

    Raises:
        IndexError: if ``game`` is not in ``0 .. state.num_games - 1``.
    """
    row = _check_game(state, game)
    lay, spec = state.layout, state.spec
    cells = [TERRAIN_TO_SYMBOL[int(code)] + " " for code in lay.terrain]
    for k, cell in enumerate(lay.counter_cells):
        cells[cell] = "X" + OBJECT_LETTERS[row[COUNTERS + k]]
    for k, cell in enumerate(lay.pot_cells):
        cells[cell] = "P" + _pot_mark(int(row[spec.pot_onions + k]), int(row[spec.pot_tick + k]))
    for i in range(C.NUM_PLAYERS):
        cells[row[CELL + i]] = f"{i}{DIRECTION_ARROWS[row[DIR + i]]}"
    w = lay.width
    lines = ["".join(cells[y * w : (y + 1) * w]) for y in range(lay.height)]
    lines.append(
        " | ".join(
            [f"t={int(row[TIMESTEP])}"]
            + [f"p{i} holds {C.OBJECT_NAMES[row[HELD + i]]}" for i in range(C.NUM_PLAYERS)]
        )
    )
    lines.append(
        " | ".join(
            f"pot {lay.xy(cell)}: {_pot_status(int(row[spec.pot_onions + k]), int(row[spec.pot_tick + k]))}"
            for k, cell in enumerate(lay.pot_cells)
        )
    )
    return "\n".join(lines)


# --- Drawing helpers: each draws into the tile whose top-left pixel is (x0, y0). ---


@lru_cache(maxsize=16)
def _font(size_px: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    # Pillow's embedded default font: no font file has to exist on the machine.
    return ImageFont.load_default(size=size_px)


def _disc(draw: ImageDraw.ImageDraw, cx: float, cy: float, r: float, fill: RGB, edge: RGB | None = None) -> None:
    draw.ellipse((cx - r, cy - r, cx + r, cy + r), fill=fill, outline=edge, width=max(1, round(r / 5)))


def _draw_object(draw: ImageDraw.ImageDraw, obj: int, cx: float, cy: float, r: float) -> None:
    """An onion, dish or soup of radius ``r`` centred at (cx, cy)."""
    if obj == C.ONION:
        _disc(draw, cx, cy, r, ONION_RGB, ONION_EDGE_RGB)
    elif obj == C.DISH:
        _disc(draw, cx, cy, r, DISH_RGB, DISH_EDGE_RGB)
    elif obj == C.SOUP:
        _disc(draw, cx, cy, r, DISH_RGB, DISH_EDGE_RGB)
        _disc(draw, cx, cy, r * 0.65, SOUP_RGB)


def _draw_counter(draw: ImageDraw.ImageDraw, x0: int, y0: int, t: int) -> None:
    draw.rectangle((x0, y0, x0 + t - 1, y0 + t - 1), fill=COUNTER_RGB)
    inset = max(1, t // 10)
    draw.rectangle((x0 + inset, y0 + inset, x0 + t - 1 - inset, y0 + t - 1 - inset), fill=COUNTER_TOP_RGB)


def _draw_dispenser(draw: ImageDraw.ImageDraw, x0: int, y0: int, t: int, obj: int) -> None:
    _draw_counter(draw, x0, y0, t)
    inset = max(1, t // 8)
    draw.rectangle((x0 + inset, y0 + inset, x0 + t - 1 - inset, y0 + t - 1 - inset), fill=CRATE_RGB)
    # Three items in the crate tell an onion crate from a dish rack at a glance.
    r = t * 0.14
    for dx, dy in ((0.34, 0.38), (0.66, 0.38), (0.5, 0.64)):
        _draw_object(draw, obj, x0 + dx * t, y0 + dy * t, r)


def _draw_serving(draw: ImageDraw.ImageDraw, x0: int, y0: int, t: int) -> None:
    draw.rectangle((x0, y0, x0 + t - 1, y0 + t - 1), fill=SERVING_RGB)
    inset = max(2, t // 5)
    draw.rectangle(
        (x0 + inset, y0 + inset, x0 + t - 1 - inset, y0 + t - 1 - inset),
        outline=SERVING_WINDOW_RGB,
        width=max(1, t // 12),
    )
    # A plate-shaped ring marks where a finished soup goes.
    _disc(draw, x0 + t / 2, y0 + t / 2, t * 0.14, SERVING_RGB, SERVING_WINDOW_RGB)


def _draw_pot(draw: ImageDraw.ImageDraw, x0: int, y0: int, t: int, onions: int, tick: int) -> None:
    _draw_counter(draw, x0, y0, t)
    ready = tick >= C.COOK_TIME_TICKS
    if ready:
        # A frame around the whole tile: the one pot state a player must react to.
        draw.rectangle((x0, y0, x0 + t - 1, y0 + t - 1), outline=READY_RGB, width=max(1, t // 12))
    cx, cy, r = x0 + t / 2, y0 + t * 0.42, t * 0.33
    _disc(draw, cx, cy, r, SOUP_RGB if ready else POT_RGB, POT_RIM_RGB)
    if not ready:
        onion_r = t * 0.09
        for j in range(onions):
            _disc(draw, cx + (j - 1) * onion_r * 2.3, cy, onion_r, ONION_RGB, ONION_EDGE_RGB)
    # The cook bar: empty while idle, filling with the cook tick, full and green when ready.
    bar_h = max(2, t // 8)
    bx0, bx1 = x0 + t * 0.12, x0 + t * 0.88
    by1 = y0 + t - 1 - max(1, t // 16)
    draw.rectangle((bx0, by1 - bar_h, bx1, by1), fill=BAR_BACK_RGB)
    if tick > 0:
        frac = min(tick, C.COOK_TIME_TICKS) / C.COOK_TIME_TICKS
        draw.rectangle(
            (bx0 + 1, by1 - bar_h + 1, bx0 + 1 + frac * (bx1 - bx0 - 2), by1 - 1),
            fill=READY_RGB if ready else BAR_COOKING_RGB,
        )


def _draw_player(draw: ImageDraw.ImageDraw, x0: int, y0: int, t: int, index: int, direction: int, held: int) -> None:
    """A disc in the player's colour, an arrowhead on its facing side, its object in the middle."""
    cx, cy = x0 + t / 2, y0 + t / 2
    body_r = t * 0.3
    _disc(draw, cx, cy, body_r, PLAYER_RGB[index], PLAYER_EDGE_RGB)
    dx, dy = C.DIRECTION_DELTAS[direction]
    px, py = -dy, dx  # perpendicular to the facing direction, for the arrowhead's base
    tip = t * 0.48
    base, half = t * 0.31, t * 0.14
    draw.polygon(
        [
            (cx + dx * tip, cy + dy * tip),
            (cx + dx * base + px * half, cy + dy * base + py * half),
            (cx + dx * base - px * half, cy + dy * base - py * half),
        ],
        fill=ARROW_RGB,
    )
    if held != C.NOTHING:
        _draw_object(draw, held, cx, cy, t * 0.17)
    # The index goes in a corner the round body leaves free; the colour says it too.
    font_px = max(6, round(t * 0.3))
    draw.text((x0 + 1, y0), str(index), fill=PLAYER_RGB[index], font=_font(font_px))


def rgb_frame(
    state: BatchState,
    game: int = 0,
    tile_px: int = DEFAULT_TILE_PX,
    *,
    hud_text: str | None = None,
) -> np.ndarray:
    """Game ``game`` of ``state`` as an RGB image.

    Tiles: floor (beige, faint grid), counters (wood), pots (a dark disc with one small onion per
    onion, a cook bar under it that fills with the cook tick; when ready the disc turns soup-orange,
    the bar turns green and a green frame surrounds the tile), dispensers (dark crates showing
    onions or dishes), serving (a slate tile with a light window). Objects on counters are drawn as
    discs: onion yellow, dish white, soup a dish with orange soup. Player 0 is blue, player 1 green;
    a black arrowhead points where a player faces, the held object sits on its body, and its index
    is written in the tile's top-left corner.

    Args:
        state: a batch of games; only game ``game`` is drawn.
        game: which game of the batch.
        tile_px: side of one grid cell in pixels, at least ``MIN_TILE_PX``.
        hud_text: if given, a dark strip with this text (e.g. timestep and score, see
            :func:`hud_line`) is added on top, ``max(tile_px // 2, MIN_HUD_PX)`` pixels high.

    Returns:
        ``(height * tile_px, width * tile_px, 3)`` uint8, taller by the HUD strip if ``hud_text``.

    Raises:
        ValueError: for ``tile_px < MIN_TILE_PX``. IndexError: for a ``game`` outside the batch.
    """
    if tile_px < MIN_TILE_PX:
        raise ValueError(f"tile_px must be at least {MIN_TILE_PX}, got {tile_px}")
    row = _check_game(state, game)
    lay, spec, t = state.layout, state.spec, tile_px
    hud_px = 0 if hud_text is None else max(t // 2, MIN_HUD_PX)
    image = Image.new("RGB", (lay.width * t, lay.height * t + hud_px), FLOOR_RGB)
    draw = ImageDraw.Draw(image)
    for cell in range(lay.num_cells):
        x, y = lay.xy(cell)
        x0, y0 = x * t, y * t + hud_px
        code = int(lay.terrain[cell])
        if code == C.FLOOR:
            draw.rectangle((x0, y0, x0 + t - 1, y0 + t - 1), outline=FLOOR_LINE_RGB)
        elif code == C.COUNTER:
            _draw_counter(draw, x0, y0, t)
            _draw_object(draw, int(row[COUNTERS + lay.cell_counter[cell]]), x0 + t / 2, y0 + t / 2, t * 0.22)
        elif code == C.POT:
            k = lay.cell_pot[cell]
            _draw_pot(draw, x0, y0, t, int(row[spec.pot_onions + k]), int(row[spec.pot_tick + k]))
        elif code == C.ONION_DISPENSER:
            _draw_dispenser(draw, x0, y0, t, C.ONION)
        elif code == C.DISH_DISPENSER:
            _draw_dispenser(draw, x0, y0, t, C.DISH)
        elif code == C.SERVING:
            _draw_serving(draw, x0, y0, t)
    for i in range(C.NUM_PLAYERS):
        x, y = lay.xy(row[CELL + i])
        _draw_player(draw, x * t, y * t + hud_px, t, i, int(row[DIR + i]), int(row[HELD + i]))
    if hud_text is not None:
        draw.rectangle((0, 0, image.width - 1, hud_px - 1), fill=HUD_BACK_RGB)
        draw.text((3, hud_px / 2), hud_text, fill=HUD_TEXT_RGB, font=_font(hud_px - 4), anchor="lm")
    return np.asarray(image, dtype=np.uint8)


def hud_line(state: BatchState, game: int = 0, score: float | None = None) -> str:
    """The default HUD text: ``"t=12"``, or ``"t=12  score=20"`` when a score is given."""
    row = _check_game(state, game)
    text = f"t={int(row[TIMESTEP])}"
    if score is not None:
        text += f"  score={score:g}"
    return text


def write_gif(frames: Sequence[np.ndarray], path: str | Path, fps: int = DEFAULT_FPS) -> Path:
    """Write ``frames`` as a GIF that loops forever, ``fps`` frames per second; return the path.

    Each frame is ``(H, W, 3)`` uint8, all of one shape. GIF stores frame delays in hundredths of a
    second, so the delay is rounded to that, and the GIF encoder folds a frame identical to the
    one before it into that one's delay: a still stretch of an episode is one longer frame.

    Raises:
        ValueError: for no frames, frames that are not ``(H, W, 3)`` uint8, frames of differing
            shapes, or ``fps < 1``.
    """
    if len(frames) == 0:
        raise ValueError("write_gif needs at least one frame, got none")
    if fps < 1:
        raise ValueError(f"fps must be a positive integer, got {fps}")
    first = np.asarray(frames[0])
    for k, frame in enumerate(frames):
        arr = np.asarray(frame)
        if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
            raise ValueError(f"frame {k} must be (H, W, 3) uint8, got {arr.dtype} {arr.shape}")
        if arr.shape != first.shape:
            raise ValueError(f"frame {k} has shape {arr.shape}, frame 0 has {first.shape}; all must match")
    path = Path(path)
    iio.imwrite(path, np.stack(frames), plugin="pillow", extension=".gif", duration=MS_PER_SECOND / fps, loop=0)
    return path


def _episode_states(
    layout: Layout, states: Sequence[BatchState] | BatchState | np.ndarray, game: int
) -> list[BatchState]:
    """One one-game-or-more BatchState per frame, with the game to draw at index ``game``."""
    if isinstance(states, BatchState):
        if game != 0:
            raise ValueError("a BatchState trajectory has one timestep per row; game must be 0")
        seq: list[BatchState] = [states.select(t) for t in range(states.num_games)]
    elif isinstance(states, np.ndarray):
        # Packed rows straight from a rollout buffer: (T, S) for one game or (T, B, S) for a batch.
        data = states[:, None, :] if states.ndim == 2 else states
        if data.ndim != 3:
            raise ValueError(f"a packed trajectory must be (T, S) or (T, B, S), got shape {states.shape}")
        seq = [BatchState(layout, np.ascontiguousarray(step, dtype=np.int32)) for step in data]
    else:
        seq = list(states)
    for t, s in enumerate(seq):
        if s.layout is not layout and s.layout.rows != layout.rows:
            raise ValueError(f"state {t} is on layout {s.layout.name!r}, not {layout.name!r}")
    return seq


def episode_gif(
    layout: Layout | str,
    states: Sequence[BatchState] | BatchState | np.ndarray,
    path: str | Path,
    game: int = 0,
    tile_px: int = DEFAULT_TILE_PX,
    fps: int = DEFAULT_FPS,
    *,
    hud: bool = True,
    scores: Sequence[float] | None = None,
) -> Path:
    """Render every state of an episode with :func:`rgb_frame` and write them as a GIF.

    Args:
        layout: the episode's layout (or its name); every state must be on it.
        states: the episode, one entry per timestep, as any of
            - a sequence of BatchStates, drawing game ``game`` of each;
            - one BatchState whose rows are the timesteps of one game (``game`` must be 0);
            - packed rows ``(T, StateSpec.size)`` or ``(T, B, StateSpec.size)`` int32.
        path: where the GIF goes.
        game: which game of each batch to draw.
        tile_px, fps: as in :func:`rgb_frame` and :func:`write_gif`.
        hud: add a strip with the timestep (and the score, if ``scores`` is given).
        scores: ``(T,)`` score to show at each frame, e.g. the cumulative sparse return.

    Raises:
        ValueError: for an empty episode, states on another layout, or ``scores`` of another length.
    """
    lay = load_layout(layout) if isinstance(layout, str) else layout
    size = StateSpec.of(lay).size
    if isinstance(states, np.ndarray) and states.shape[-1] != size:
        raise ValueError(f"packed rows for layout {lay.name!r} have {size} columns, got shape {states.shape}")
    seq = _episode_states(lay, states, game)
    if not seq:
        raise ValueError("episode_gif needs at least one state, got none")
    if scores is not None and len(scores) != len(seq):
        raise ValueError(f"got {len(scores)} scores for {len(seq)} states")
    sub = 0 if isinstance(states, BatchState) else game
    frames = [
        rgb_frame(
            s,
            sub,
            tile_px,
            hud_text=hud_line(s, sub, None if scores is None else scores[t]) if hud else None,
        )
        for t, s in enumerate(seq)
    ]
    return write_gif(frames, path, fps)
