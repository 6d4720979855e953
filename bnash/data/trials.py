"""The 2019 human-human trials as bnash data: parsing the logged states and the portable cache.

The public trials (Carroll et al. 2019) log one row per joint step, with ``state``, ``joint_action``
and ``next_state`` as Python repr strings in the 2019 format. :func:`parse_trials` turns the rows of
one layout into bnash's packed states and action indices; :func:`save_trials` and
:func:`load_trials` keep them in a versioned cache of ``.npz`` files (no pickles) plus a JSON
manifest, one file per layout and split:

``<data_dir>/human_trials/v1/manifest.json`` and ``<data_dir>/human_trials/v1/<layout>/<split>.npz``

Saving merges: the layouts written replace their own entries, the others in the manifest stay. Files
are written whole (to a temporary name, then renamed) and the manifest is updated under a file lock.

Besides the 2019 ``train`` and ``test`` splits, the cache holds a ``play`` split: the games people
played with an agent in ``bnash play`` (one person per game, in seat ``human_seat``). Its games'
metadata (the agent's spec, the tick length, the person's seat, ...) sit beside it in
``<layout>/play_games.json``, one entry per game id (:func:`load_play_games`).
"""

from __future__ import annotations

import ast
import functools
import json
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import IO, Any, Final

import numpy as np
from filelock import FileLock

from bnash.env import constants as C
from bnash.env.layouts import HUMAN_DATA_NAMES, STUDY_LAYOUTS, Layout, LayoutError, load_layout
from bnash.env.state import BatchState, StateSpec, state_from_dict
from bnash.files import write_text_whole, write_whole

CACHE_FORMAT = "bnash-human-trials"
CACHE_VERSION = 1


class Split(StrEnum):
    """The splits of the cache."""

    train = "train"  # the 2019 study's train split (BC's people), fetched by `bnash data fetch`
    test = "test"  # the 2019 study's test split (other people: H_proxy's, for evaluation only), fetched too
    play = "play"  # games recorded by `bnash play`: one person with an agent


SPLITS: Final = (Split.train.value, Split.test.value)  # the 2019 study's splits, fetched by `bnash data fetch`
PLAY_SPLIT: Final = Split.play.value
ALL_SPLITS: Final = tuple(split.value for split in Split)
BOTH_SEATS = -1  # human_seats() of a row whose two players were both people (the 2019 trials)

_DIRECTION_TO_ACTION = {delta: i for i, delta in enumerate(C.DIRECTION_DELTAS)} | {(0, 0): C.STAY}


class HumanDataError(RuntimeError):
    """The human data is missing, corrupt, or lacks what was asked for."""


@dataclass(frozen=True)
class Trials:
    """The logged transitions of one layout and split.

    Attributes:
        layout: the kitchen.
        split: ``"train"``, ``"test"`` or ``"play"``.
        state, next_state: ``(N, S)`` int32 packed states before and after each joint step.
        joint_action: ``(N, 2)`` int8 action index of player 0 and player 1.
        team_reward: ``(N,)`` int32 logged sparse team reward of the step (20 per soup).
        game: ``(N,)`` int32 index of the game (one worker's round) the row belongs to.
        worker: ``(N,)`` int32 the logged ``workerid_num``.
        step: ``(N,)`` int32 index of the row within its game.
    """

    layout: Layout
    split: str
    state: np.ndarray
    next_state: np.ndarray
    joint_action: np.ndarray
    team_reward: np.ndarray
    game: np.ndarray
    worker: np.ndarray
    step: np.ndarray

    @property
    def num_transitions(self) -> int:
        return int(self.state.shape[0])

    @property
    def num_games(self) -> int:
        return int(np.unique(self.game).size)

    def states(self) -> BatchState:
        return BatchState(self.layout, self.state)

    def next_states(self) -> BatchState:
        return BatchState(self.layout, self.next_state)


# --- parsing the 2019 format ---


def parse_action(action: Any) -> int:
    """One player's logged action, ``[dx, dy]`` or ``'INTERACT'``, as an index 0..5."""
    if action == "INTERACT" or action == "interact":
        return C.INTERACT
    try:
        return _DIRECTION_TO_ACTION[tuple(action)]
    except (KeyError, TypeError) as err:
        raise HumanDataError(f"unknown logged action {action!r}") from err


def _soup_contents(obj: dict[str, Any], where: str) -> tuple[int, int]:
    ingredient, onions, cook_time = obj["state"]
    if ingredient != "onion":
        raise HumanDataError(f"{where}: soup of {ingredient!r}; the 2019 study used onions only")
    # The 2019 format counts cook time from 0 = "not cooking"; the reference maps it the same way.
    tick = C.POT_IDLE if cook_time == 0 else min(int(cook_time), C.COOK_TIME_TICKS)
    return int(onions), tick


def parse_state(layout: Layout, text: str) -> np.ndarray:
    """One logged 2019 state string as a packed ``(S,)`` int32 row."""
    raw = ast.literal_eval(text)
    pot_cells = {layout.xy(c) for c in layout.pot_cells}
    game: dict[str, Any] = {"players": [], "counters": {}, "pots": {}, "timestep": 0}
    for i, player in enumerate(raw["players"]):
        held = player.get("held_object")
        name = None
        if held is not None:
            name = held["name"]
            if name == "soup":
                onions, tick = _soup_contents(held, f"player {i}'s soup")
                if onions != C.ONIONS_PER_SOUP or tick < C.COOK_TIME_TICKS:
                    raise HumanDataError(f"player {i} holds an unfinished soup {held!r}")
        game["players"].append(
            {"position": tuple(player["position"]), "orientation": tuple(player["orientation"]), "held_object": name}
        )
    for obj in raw["objects"].values():
        pos = tuple(obj["position"])
        if pos in pot_cells:
            onions, tick = _soup_contents(obj, f"pot at {pos}")
            game["pots"][pos] = {"onions": onions, "cook_tick": tick}
        else:
            if obj["name"] == "soup":
                onions, tick = _soup_contents(obj, f"soup at {pos}")
                if onions != C.ONIONS_PER_SOUP or tick < C.COOK_TIME_TICKS:
                    raise HumanDataError(f"an unfinished soup lies on the counter at {pos}: {obj!r}")
            game["counters"][pos] = obj["name"]
    try:
        return state_from_dict(layout, game).data[0]
    except ValueError as err:
        raise HumanDataError(f"logged state does not fit layout {layout.name!r}: {err}") from err


def parse_trials(frame: Any, layout_name: str, split: str) -> Trials:
    """The rows of one layout from a trials DataFrame (pandas), parsed into :class:`Trials`.

    Raises:
        HumanDataError: if the layout has no rows, its logged grid differs from bnash's, or a row
            does not parse.
    """
    layout = load_layout(layout_name)
    data_name = HUMAN_DATA_NAMES.get(layout.name)
    if data_name is None:
        raise HumanDataError(f"layout {layout.name!r} has no human data; layouts with data: {', '.join(STUDY_LAYOUTS)}")
    rows = frame[frame["layout_name"] == data_name]
    if len(rows) == 0:
        raise HumanDataError(f"the {split} trials have no rows for layout {data_name!r}")
    logged_grid = tuple(ast.literal_eval(rows["layout"].iloc[0]))
    if logged_grid != layout.rows:
        raise HumanDataError(f"logged grid of {data_name!r} {logged_grid} differs from bnash's {layout.rows}")
    # Stable order: by game, then by the logged game clock.
    rows = rows.sort_values(["workerid_num", "round_num", "cur_gameloop"], kind="stable")
    game_keys = list(zip(rows["workerid_num"], rows["round_num"], strict=True))
    key_to_game = {key: i for i, key in enumerate(dict.fromkeys(game_keys))}
    game = np.array([key_to_game[k] for k in game_keys], dtype=np.int32)
    step = np.zeros_like(game)
    for g in range(len(key_to_game)):
        idx = np.flatnonzero(game == g)
        step[idx] = np.arange(idx.size, dtype=np.int32)
    state = np.stack([parse_state(layout, s) for s in rows["state"]])
    next_state = np.stack([parse_state(layout, s) for s in rows["next_state"]])
    state[:, 6] = step
    next_state[:, 6] = step + 1
    joint = np.array([[parse_action(a) for a in ast.literal_eval(j)] for j in rows["joint_action"]], dtype=np.int8)
    team_reward = rows["reward_norm"].to_numpy().astype(np.int32)
    worker = rows["workerid_num"].to_numpy().astype(np.int32)
    return Trials(layout, split, state, next_state, joint, team_reward, game, worker, step)


# --- the cache ---


def _save_arrays(file: IO[bytes], arrays: dict[str, np.ndarray]) -> None:
    np.savez_compressed(file, **arrays)  # type: ignore[arg-type]  # the stub takes **arrays for its allow_pickle: bool


def cache_dir(data_dir: str | Path) -> Path:
    return Path(data_dir) / "human_trials" / f"v{CACHE_VERSION}"


def save_trials(data_dir: str | Path, trials: list[Trials], source: dict[str, Any]) -> Path:
    """Write the cache for ``trials`` and merge them into the manifest; returns the manifest path.

    Layouts and splits already in the cache and not in ``trials`` keep their entries.
    """
    root = cache_dir(data_dir)
    root.mkdir(parents=True, exist_ok=True)
    layouts: dict[str, dict[str, Any]] = {}
    for t in trials:
        path = root / t.layout.name / f"{t.split}.npz"
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {"state": t.state, "next_state": t.next_state, "joint_action": t.joint_action,
                  "team_reward": t.team_reward, "game": t.game, "worker": t.worker, "step": t.step}
        write_whole(path, functools.partial(_save_arrays, arrays=arrays))
        layouts.setdefault(t.layout.name, {})[t.split] = {
            "file": str(path.relative_to(root)),
            "transitions": t.num_transitions,
            "games": t.num_games,
            "state_size": StateSpec.of(t.layout).size,
            "source": source,
        }
    manifest_path = root / "manifest.json"
    with FileLock(str(root / ".manifest.lock"), timeout=120):
        try:
            kept = read_manifest(data_dir)["layouts"] if manifest_path.is_file() else {}
        except HumanDataError:  # a corrupt or older manifest: what it listed cannot be trusted
            kept = {}
        for name, splits in layouts.items():
            kept[name] = {**kept.get(name, {}), **splits}
        manifest = {"format": CACHE_FORMAT, "version": CACHE_VERSION, "source": source, "layouts": kept}
        write_text_whole(manifest_path, json.dumps(manifest, indent=2, sort_keys=True))
    return manifest_path


def read_manifest(data_dir: str | Path) -> dict[str, Any]:
    path = cache_dir(data_dir) / "manifest.json"
    if not path.is_file():
        raise HumanDataError(f"no human data at {path.parent}: run `bnash data fetch data_dir={data_dir}` first")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise HumanDataError(f"corrupt manifest {path}: {err}; run `bnash data fetch` again") from err
    if manifest.get("format") != CACHE_FORMAT or manifest.get("version") != CACHE_VERSION:
        raise HumanDataError(
            f"{path} is format {manifest.get('format')!r} v{manifest.get('version')}, this bnash reads"
            f" {CACHE_FORMAT!r} v{CACHE_VERSION}; run `bnash data fetch` again"
        )
    return manifest


def available_layouts(data_dir: str | Path) -> list[str]:
    return sorted(read_manifest(data_dir)["layouts"])


def load_trials(data_dir: str | Path, layout_name: str, split: str) -> Trials:
    """Load one layout and split from the cache.

    Raises:
        HumanDataError: the cache is missing (says how to fetch it), the layout or split has no
            data (lists those that do), or a file is corrupt.
    """
    if split not in ALL_SPLITS:
        raise HumanDataError(f"unknown split {split!r}; splits: {', '.join(ALL_SPLITS)}")
    try:
        layout = load_layout(layout_name)
    except LayoutError as err:
        raise HumanDataError(f"{err}; layouts with human data: {', '.join(STUDY_LAYOUTS)}") from err
    manifest = read_manifest(data_dir)
    entry = manifest["layouts"].get(layout.name, {}).get(split)
    if entry is None:
        raise HumanDataError(
            f"no human data for layout {layout.name!r} ({split}); layouts with data: {', '.join(sorted(manifest['layouts']))}"
        )
    path = cache_dir(data_dir) / entry["file"]
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in ("state", "next_state", "joint_action", "team_reward", "game", "worker", "step")}
    except Exception as err:  # a damaged zip raises BadZipFile, zlib.error, EOFError, ValueError, ...
        raise HumanDataError(f"corrupt human-data file {path} ({type(err).__name__}: {err}); run"
                             f" `bnash data fetch data_dir={data_dir} layouts=[{layout.name}]` again") from err
    if arrays["state"].shape != (entry["transitions"], StateSpec.of(layout).size):
        raise HumanDataError(f"{path} holds {arrays['state'].shape} states, the manifest says {entry['transitions']}")
    return Trials(layout=layout, split=split, **arrays)


# --- the play split's games ---


def play_games_path(data_dir: str | Path, layout_name: str) -> Path:
    """Where the play split's per-game metadata lives: ``<cache>/<layout>/play_games.json``."""
    return cache_dir(data_dir) / load_layout(layout_name).name / "play_games.json"


def load_play_games(data_dir: str | Path, layout_name: str) -> list[dict[str, Any]]:
    """The play split's games of one layout, entry ``g`` for game id ``g``: ``agent`` (its spec),
    ``tick_ms``, ``human_seat``, ``participant``, ``steps``, ``score``, ``ended``, ...; empty if none."""
    path = play_games_path(data_dir, layout_name)
    if not path.is_file():
        return []
    try:
        games = json.loads(path.read_text())["games"]
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise HumanDataError(f"corrupt play-game list {path}: {err}") from err
    return list(games)


def human_seats(data_dir: str | Path, trials: Trials) -> np.ndarray:
    """``(N,)`` int8 the seat a person played in each row of ``trials``: ``BOTH_SEATS`` in the 2019
    splits, and in the play split each game's ``human_seat`` (the other seat was the agent)."""
    seats = np.full(trials.num_transitions, BOTH_SEATS, dtype=np.int8)
    if trials.split != PLAY_SPLIT:
        return seats
    games = load_play_games(data_dir, trials.layout.name)
    for g in np.unique(trials.game):
        if g >= len(games):
            raise HumanDataError(f"play game {g} of layout {trials.layout.name!r} is missing from"
                                 f" {play_games_path(data_dir, trials.layout.name)}")
        seats[trials.game == g] = int(games[g]["human_seat"])
    return seats
