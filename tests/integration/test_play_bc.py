"""BC on the play split: only the person's seat is cloned, splits mix (``splits=[train,play]``), and
``init_from`` fine-tunes an existing model; bad values stop the command first."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from bnash.cli import main
from bnash.config import BCTrainConfig
from bnash.data.trials import load_trials, save_trials
from bnash.env.layouts import load_layout
from bnash.play.game import AgentSeat, LiveGame, play_locally
from bnash.play.quirky_cook import QuirkyCook
from bnash.play.recording import JournalWriter, finalize_journal, journal_dir
from bnash.policies.artifact import load_policy
from bnash.policies.base import StayPolicy
from bnash.policies.registry import shipped_path
from bnash.train.bc.command import check_config, prepare

pytestmark = pytest.mark.data

PLAY_GAMES, PLAY_STEPS = 3, 60


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)  # the machine's 2 cores are shared with training jobs


@pytest.fixture(scope="module")
def data_dir(human_data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache with the 2019 train split of cramped_room and three play games of a quirky cook in
    seat 0 (the agent, in seat 1, always stays)."""
    root = tmp_path_factory.mktemp("bc_play")
    save_trials(root, [load_trials(human_data_dir, "cramped_room", "train")], {"kind": "copy of the 2019 train split"})
    rng = np.random.default_rng(0)
    for g in range(PLAY_GAMES):
        game = LiveGame(load_layout("cramped_room"), {"kind": "policy", "policy": "stay"}, human_seat=0,
                        horizon_steps=PLAY_STEPS, tick_ms=150, uid=f"game{g}")
        game.journal = JournalWriter(journal_dir(root) / f"{game.uid}.jsonl", game.header())
        play_locally(game, AgentSeat(StayPolicy(), 1, PLAY_STEPS, rng), QuirkyCook(), rng)
        game.journal.close("finished")
        finalize_journal(root, game.journal.path)
    return root


def test_the_play_split_clones_only_the_person_and_mixes_with_train(data_dir: Path) -> None:
    lines: list[str] = []
    play = prepare(BCTrainConfig(data_dir=str(data_dir), splits=["play"]), "bc", lines.append)
    assert len(play.train) + len(play.val) == PLAY_GAMES * PLAY_STEPS  # one seat per row: the agent's rows are left out
    assert set(np.unique(np.concatenate([play.train.seat, play.val.seat]))) == {0}
    assert play.by == "game" and len(play.val_games) == 1
    mixed = prepare(BCTrainConfig(data_dir=str(data_dir), splits=["train", "play"]), "bc", lines.append)
    train = load_trials(data_dir, "cramped_room", "train")
    assert len(mixed.train) + len(mixed.val) == 2 * train.num_transitions + PLAY_GAMES * PLAY_STEPS
    games = np.unique(np.concatenate([mixed.train.game, mixed.val.game]))
    assert games.size == train.num_games + PLAY_GAMES  # the play games are numbered after the 2019 ones
    assert "cramped_room train+play" in lines[-1]


def test_bc_fine_tunes_an_existing_model_on_the_play_split(data_dir: Path, tmp_path: Path) -> None:
    init = shipped_path("bc", "cramped_room")
    main(["train", "bc", f"data_dir={data_dir}", "splits=[play]", "which=[bc]", f"init_from={init}", "max_epochs=1",
          "lr=1e-9", f"run_dir={tmp_path / 'run'}", f"tracking.root={tmp_path / 'mlruns'}", f"hydra.run.dir={tmp_path}"])
    tuned, start = load_policy(tmp_path / "run" / "bc" / "policy.pt"), load_policy(init)
    assert tuned.metadata["init_from"] == str(init) and tuned.metadata["split"] == "play"
    obs = np.random.default_rng(0).random((64, start.net.spec.obs_shape[0]), dtype=np.float32)
    np.testing.assert_allclose(tuned.logits(obs), start.logits(obs), atol=1e-4)  # a step of 1e-9 from the init's weights


@pytest.mark.parametrize(
    ("changes", "message"),
    [({"splits": ["train", "test"]}, "the test split's people are H_proxy's"),
     ({"splits": ["play"], "init_from": "nowhere.pt"}, "policy file 'nowhere.pt' does not exist"),
     ({"splits": ["play"], "observation": "features", "init_from": "BC"}, "was made with observation=featurize_2019")],
)
def test_bad_splits_or_init_from_stop_before_training(data_dir: Path, changes: dict, message: str) -> None:
    if changes.get("init_from") == "BC":
        changes = changes | {"init_from": str(shipped_path("bc", "cramped_room"))}
    with pytest.raises(ValueError, match=message):
        check_config(BCTrainConfig(data_dir=str(data_dir), which=["bc"], **changes))
