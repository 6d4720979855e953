"""The 2019 human trials: the cache, the replay conformance check (100% exact), bad input."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from bnash.cli import main
from bnash.data import fetch
from bnash.data.replay import replay
from bnash.data.trials import SPLITS, HumanDataError, cache_dir, load_trials, read_manifest
from bnash.env import constants as C
from bnash.env.layouts import STUDY_LAYOUTS

# Rows per layout in the public trials (REFERENCE §2), train / test.
PUBLISHED_ROWS = {
    "cramped_room": (9564, 9626),
    "asymmetric_advantages": (10768, 9617),
    "coordination_ring": (9619, 9562),
    "forced_coordination": (7151, 7224),
    "counter_circuit": (9627, 8344),
}

pytestmark = pytest.mark.data


@pytest.mark.parametrize("split", SPLITS)
@pytest.mark.parametrize("layout", STUDY_LAYOUTS)
def test_every_logged_transition_replays_exactly(human_data_dir: Path, layout: str, split: str) -> None:
    trials = load_trials(human_data_dir, layout, split)
    assert trials.num_transitions == PUBLISHED_ROWS[layout][SPLITS.index(split)]
    report = replay(trials)
    assert report.exact, report.first_mismatch
    assert report.line().endswith(f"replayed {trials.num_transitions}/{trials.num_transitions} transitions exactly")


def test_cache_holds_the_published_shape_of_the_data(human_data_dir: Path) -> None:
    trials = load_trials(human_data_dir, "cramped_room", "train")
    assert sorted(np.unique(trials.worker).tolist()) == [1, 3, 4, 10, 11, 12, 18, 22]
    assert sorted(np.unique(load_trials(human_data_dir, "cramped_room", "test").worker).tolist()) == [
        2, 13, 14, 15, 17, 19, 20, 23,
    ]
    stay_share = (trials.joint_action == C.STAY).mean()
    assert 0.6 < stay_share < 0.8  # humans mostly wait: about 72% STAY
    assert (trials.team_reward % C.SOUP_DELIVERY_REWARD == 0).all() and trials.team_reward.sum() > 0
    manifest = read_manifest(human_data_dir)
    assert manifest["version"] == 1 and set(manifest["layouts"]) == set(STUDY_LAYOUTS)


def test_bnash_data_replay_command_reports_every_layout(human_data_dir: Path, capsys) -> None:
    main(["data", "replay", f"data_dir={human_data_dir}", "layouts=[cramped_room,random0]", "splits=[test]"])
    out = capsys.readouterr().out
    assert "cramped_room  test: replayed 9626/9626 transitions exactly" in out
    assert "forced_coordination  test: replayed 7224/7224 transitions exactly" in out


def test_a_mismatch_makes_replay_exit_non_zero(human_data_dir: Path, tmp_path: Path, capsys) -> None:
    copy = tmp_path / "data"
    shutil.copytree(human_data_dir, copy)
    path = cache_dir(copy) / "cramped_room" / "train.npz"
    with np.load(path) as f:
        arrays = dict(f)
    arrays["team_reward"][0] += 20  # a logged reward the simulator cannot reproduce
    np.savez_compressed(path, **arrays)
    with pytest.raises(SystemExit, match="did not replay exactly"):
        main(["data", "replay", f"data_dir={copy}", "layouts=[cramped_room]", "splits=[train]"])
    assert "replayed 9563/9564" in capsys.readouterr().out


def test_corrupt_cache_file_gives_a_clear_error(human_data_dir: Path, tmp_path: Path) -> None:
    copy = tmp_path / "data"
    shutil.copytree(human_data_dir, copy)
    (cache_dir(copy) / "cramped_room" / "test.npz").write_bytes(b"not a numpy file")
    with pytest.raises(HumanDataError, match=r"corrupt human-data file .*test\.npz"):
        load_trials(copy, "cramped_room", "test")


def test_missing_data_says_how_to_fetch(tmp_path: Path) -> None:
    with pytest.raises(HumanDataError, match="run `bnash data fetch"):
        load_trials(tmp_path, "cramped_room", "train")
    with pytest.raises(SystemExit, match="bnash data fetch"):
        main(["data", "replay", f"data_dir={tmp_path}"])


def test_layout_without_data_lists_those_with_data(human_data_dir: Path, tmp_path: Path) -> None:
    own = tmp_path / "own.layout"
    own.write_text("XXPXX\nO1 2D\nXXSXX\n")
    with pytest.raises(HumanDataError, match="layouts with data: asymmetric_advantages, "):
        load_trials(human_data_dir, str(own), "train")


def test_corrupt_archive_and_missing_source_are_named(tmp_path: Path) -> None:
    bad = tmp_path / "overcooked_ai-1.1.0.tar.gz"
    bad.write_bytes(b"\x1f\x8b garbage")
    with pytest.raises(HumanDataError, match="corrupt archive"):
        fetch.read_frames(bad)
    with pytest.raises(HumanDataError, match="does not exist"):
        fetch.read_frames(tmp_path / "nowhere.tar.gz")


@pytest.mark.parametrize("damage", ["truncated", "bit-flipped"])
def test_a_damaged_cache_file_is_one_line_in_replay_and_in_train_bc(human_data_dir: Path, tmp_path: Path,
                                                                    damage: str) -> None:
    copy = tmp_path / "data"
    shutil.copytree(human_data_dir, copy)
    for split in SPLITS:
        path = cache_dir(copy) / "cramped_room" / f"{split}.npz"
        data = bytearray(path.read_bytes())
        if damage == "truncated":
            data = data[: len(data) // 2]
        else:
            data[len(data) // 2] ^= 0x10
        path.write_bytes(bytes(data))
    for args in (["data", "replay", "layouts=[cramped_room]"], ["train", "bc", f"run_dir={tmp_path / 'bc'}"]):
        with pytest.raises(SystemExit) as err:
            main([*args, f"data_dir={copy}", f"hydra.run.dir={tmp_path / 'h'}"])
        message = str(err.value)
        assert "corrupt human-data file" in message and "cramped_room" in message and "\n" not in message, message


def test_fetching_some_layouts_merges_them_into_the_cache(human_data_dir: Path, tmp_path: Path) -> None:
    from bnash.data.trials import save_trials

    source = {"requirement": fetch.SDIST_REQUIREMENT}
    full = tmp_path / "full"
    shutil.copytree(human_data_dir, full)
    save_trials(full, [load_trials(human_data_dir, "cramped_room", s) for s in SPLITS], source)
    assert set(read_manifest(full)["layouts"]) == set(STUDY_LAYOUTS)  # the other layouts stay reachable
    for layout in STUDY_LAYOUTS:
        assert load_trials(full, layout, "test").num_transitions == PUBLISHED_ROWS[layout][1]
    fresh = tmp_path / "fresh"
    save_trials(fresh, [load_trials(human_data_dir, "cramped_room", "train")], source)
    save_trials(fresh, [load_trials(human_data_dir, "random0", "test")], source)
    manifest = read_manifest(fresh)["layouts"]
    assert {k: sorted(v) for k, v in manifest.items()} == {"cramped_room": ["train"], "forced_coordination": ["test"]}
