"""Behaviour cloning on the real human trials: dataset, validation split, fit, export, the CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from bnash import tracking
from bnash.cli import main
from bnash.data.trials import HumanDataError, load_trials
from bnash.env import constants as C
from bnash.env.layouts import load_layout
from bnash.env.observations import Observer
from bnash.env.observations.compact_features import CompactFeatures
from bnash.env.state import BatchState, start_state
from bnash.policies.artifact import EncodingSpec, load_policy, save_policy
from bnash.policies.nets import NetSpec, PolicyNet
from bnash.policies.unstuck import UnstuckPolicy, load_human_model
from bnash.train.bc import BCDataset, fit_bc, human_dataset, score, split_validation

pytestmark = pytest.mark.data

LAYOUT = "cramped_room"


@pytest.fixture(autouse=True)
def _one_thread() -> None:
    torch.set_num_threads(1)  # the machine's 2 cores are shared with training jobs


@pytest.fixture(scope="module")
def train_data(human_data_dir: Path) -> BCDataset:
    return human_dataset(load_trials(human_data_dir, LAYOUT, "train"))


def test_dataset_holds_both_seats_with_ego_centric_observations(human_data_dir: Path, train_data: BCDataset) -> None:
    trials = load_trials(human_data_dir, LAYOUT, "train")
    n = trials.num_transitions
    assert len(train_data) == 2 * n and (train_data.seat[:n] == 0).all() and (train_data.seat[n:] == 1).all()
    assert np.array_equal(train_data.actions[:n], trials.joint_action[:, 0])
    assert np.array_equal(train_data.actions[n:], trials.joint_action[:, 1])
    feats = Observer(trials.layout, "featurize_2019").encode(trials.states())  # the default: the 2019 features
    assert train_data.obs.shape[1] == 96
    assert np.array_equal(train_data.obs[:n], feats[:, 0]) and np.array_equal(train_data.obs[n:], feats[:, 1])
    assert 0.65 < (train_data.actions == C.STAY).mean() < 0.8  # humans mostly wait (~72%)
    compact = human_dataset(trials, observation="features")
    early = np.flatnonzero(trials.step < C.DEFAULT_HORIZON_STEPS)  # unfolded timestep: the plain encoding
    feats = CompactFeatures(trials.layout).encode(trials.states().select(early))
    assert np.array_equal(compact.obs[early], feats[:, 0]) and np.array_equal(compact.obs[n + early], feats[:, 1])


def test_prev_action_history_appends_the_own_previous_action(human_data_dir: Path, train_data: BCDataset) -> None:
    trials = load_trials(human_data_dir, LAYOUT, "train")
    n = trials.num_transitions
    data = human_dataset(trials, history="prev_action")
    assert data.obs.shape[1] == train_data.obs.shape[1] + C.NUM_ACTIONS
    assert np.array_equal(data.obs[:, :96], train_data.obs)
    prev = data.obs[:, 96:].argmax(axis=1)
    first = np.flatnonzero(trials.step == 0)
    assert (prev[first] == C.STAY).all() and (prev[n + first] == C.STAY).all()
    later = np.flatnonzero(trials.step > 0)
    assert np.array_equal(prev[later], trials.joint_action[later - 1, 0])
    assert np.array_equal(prev[n + later], trials.joint_action[later - 1, 1])


def test_a_history_policy_reads_its_own_last_action_and_cannot_be_a_type(tmp_path: Path) -> None:
    layout = load_layout(LAYOUT)
    torch.manual_seed(0)
    net = PolicyNet(NetSpec("featurize_2019", (96 + C.NUM_ACTIONS,)))
    path = save_policy(tmp_path / "h.pt", net, EncodingSpec("featurize_2019", LAYOUT, history="prev_action"),
                       name="h", kind="h_proxy")
    policy = load_policy(path)
    assert not policy.history_free
    state = BatchState(layout, np.repeat(start_state(layout).data, 2, axis=0))
    before = policy.observations(state, 0)
    assert (before[:, 96:].argmax(axis=1) == C.STAY).all()
    policy.observe(state, np.array([[C.NORTH, C.STAY], [C.INTERACT, C.STAY]]), 0)
    assert policy.observations(state, 0)[:, 96:].argmax(axis=1).tolist() == [C.NORTH, C.INTERACT]
    policy.reset()
    assert (policy.observations(state, 0)[:, 96:].argmax(axis=1) == C.STAY).all()
    from bnash.bayes_nash.type_set import TypeSpec, load_types

    with pytest.raises(ValueError, match="history-free"):
        load_types([TypeSpec("t", "ppo_sp", str(path))], LAYOUT)


def test_one_epoch_lowers_the_training_loss_and_the_export_loads_back_identically(
    train_data: BCDataset, tmp_path: Path
) -> None:
    small = train_data.select(train_data.step < 150)  # 8 games x 150 steps x 2 seats
    parts = split_validation(small, 0.15, seed=0)
    torch.manual_seed(0)  # fit_bc seeds the same way: these are its initial weights
    start = PolicyNet(NetSpec("featurize_2019", (small.obs.shape[1],), hidden=(64, 64)))
    fit = fit_bc(parts.train, parts.val, max_epochs=1, seed=0)
    assert fit.epochs == 1 and fit.best_epoch == 1 and len(fit.history) == 1
    assert score(fit.net, parts.train).loss < score(start, parts.train).loss - 0.05

    path = save_policy(tmp_path / "bc.pt", fit.net, EncodingSpec("featurize_2019", LAYOUT), name="bc", kind="bc",
                       metadata={"unstuck": True})
    loaded = load_policy(path)
    with torch.no_grad():
        expected = fit.net.logits(torch.from_numpy(parts.val.obs)).double().numpy()
    assert np.array_equal(loaded.logits(parts.val.obs), expected)


@pytest.mark.parametrize("split", ["train", "test"])
def test_the_validation_split_holds_out_whole_games(human_data_dir: Path, split: str) -> None:
    data = human_dataset(load_trials(human_data_dir, LAYOUT, split))
    games = set(np.unique(data.game).tolist())
    parts = split_validation(data, 0.15, seed=0)
    train_games, val_games = set(np.unique(parts.train.game).tolist()), set(np.unique(parts.val.game).tolist())
    assert parts.by == "game" and val_games == set(parts.val_games)
    assert not train_games & val_games and train_games | val_games == games
    assert len(val_games) == max(1, round(0.15 * len(games)))
    assert len(parts.train) + len(parts.val) == len(data)
    # Both seats of a held-out game are held out together.
    assert (parts.val.seat == 0).sum() == (parts.val.seat == 1).sum()
    again = split_validation(data, 0.15, seed=0)
    assert again.val_games == parts.val_games  # seeded


def test_few_games_split_by_rows_and_an_empty_side_is_an_error() -> None:
    steps = np.tile(np.arange(100, dtype=np.int32), 2)
    data = BCDataset(np.zeros((200, 3), np.float32), np.zeros(200, np.int64), np.repeat(np.array([0, 1], np.int32), 100),
                     steps, np.zeros(200, np.int8))
    parts = split_validation(data, 0.2, seed=0)
    assert parts.by == "rows" and len(parts.val) == 40 and (parts.val.step >= 80).all()
    tiny = data.select(data.step < 3)
    with pytest.raises(HumanDataError, match="leaves no validation data"):
        split_validation(tiny, 0.1, seed=0, where="the train split of layout 'x'")


def test_train_bc_logs_runs_and_exports_loadable_bc_and_h_proxy(human_data_dir: Path, tmp_path: Path) -> None:
    root, export = tmp_path / "mlruns", tmp_path / "models"
    main(["train", "bc", "max_epochs=2", f"data_dir={human_data_dir}", f"tracking.root={root}", f"export_dir={export}",
          f"run_dir={tmp_path / 'run'}", f"hydra.run.dir={tmp_path / 'hydra'}"])
    tracking.configure(root)
    runs = {r.info.run_name: r for r in tracking.search_runs("bnash-train", root=root)}
    assert set(runs) == {"bc", "h_proxy"}
    for name, split in (("bc", "train"), ("h_proxy", "test")):
        run = runs[name]
        assert run.info.status == "FINISHED" and run.data.tags["kind"] == name
        assert run.data.params["config.layout"] == LAYOUT and run.data.params["split"] == split
        assert "git_commit" in run.data.params
        for metric in ("bc/train_loss", "bc/val_loss", "bc/val_accuracy", "bc/val_accuracy_non_stay", "bc/stay_share",
                       "bc/final_val_accuracy"):
            assert metric in run.data.metrics, metric
        assert 0.65 < run.data.metrics["bc/stay_share"] < 0.8
        policy = load_policy(export / f"{name}_s0.pt")
        meta = policy.metadata
        assert policy.kind == name and meta["split"] == split and meta["epochs"] == 2 and meta["unstuck"] is True
        assert meta["layout"] == LAYOUT and meta["seed"] == 0 and 0 < meta["val_accuracy"] <= 1 and meta["git_commit"]
        assert policy.encoding.observation == "featurize_2019" and meta["observation"] == "featurize_2019"
        assert isinstance(load_human_model(export / f"{name}_s0.pt"), UnstuckPolicy)
        out = tmp_path / "run" / name
        for artifact in ("learning_curve.png", "confusion.png", "confusion.json", "policy.pt"):
            assert (out / artifact).stat().st_size > 0, artifact
    logged = {p.name for p in (root / "artifacts").rglob("*") if p.is_file()}
    assert {"learning_curve.png", "confusion.png", "confusion.json", "policy.pt"} <= logged
    state = BatchState(load_layout(LAYOUT), load_trials(human_data_dir, LAYOUT, "test").state[:5])
    probs = load_policy(export / "h_proxy_s0.pt").action_probs(state, 1)
    assert probs.shape == (5, C.NUM_ACTIONS) and np.allclose(probs.sum(axis=1), 1.0)


def _exit_message(args: list[str], tmp_path: Path) -> str:
    with pytest.raises(SystemExit) as err:
        main(["train", "bc", *args, f"run_dir={tmp_path / 'run'}", f"tracking.root={tmp_path / 'mlruns'}",
              f"hydra.run.dir={tmp_path / 'hydra'}"])
    return str(err.value)


def test_missing_human_data_says_how_to_fetch_it(tmp_path: Path) -> None:
    message = _exit_message([f"data_dir={tmp_path / 'nowhere'}"], tmp_path)
    assert message.startswith("bnash train bc: ") and "bnash data fetch" in message
    assert not (tmp_path / "run").exists()  # nothing was started


def test_a_layout_without_human_data_lists_those_with_data(human_data_dir: Path, tmp_path: Path) -> None:
    kitchen = tmp_path / "my_kitchen.layout"
    kitchen.write_text("\n".join(load_layout(LAYOUT).rows) + "\n")
    message = _exit_message([f"data_dir={human_data_dir}", f"layout={kitchen}"], tmp_path)
    assert "no human data for layout 'my_kitchen'" in message and "layouts with data: " in message and LAYOUT in message


@pytest.mark.parametrize(("override", "message"), [
    ("max_epochs=0", "max_epochs must be a positive integer, got 0"),
    ("batch_size=-1", "batch_size must be a positive integer"),
    ("lr=0", "lr must be a positive number"),
    ("val_fraction=1.5", "val_fraction must be in (0, 1), got 1.5"),
    ("hidden=[64,0]", "hidden must list positive layer widths"),
    ("which=[bc,ppo]", "which must list distinct models among ['bc', 'h_proxy']"),
    ("layout=nowhere", "unknown layout 'nowhere'; known layouts: "),
    ("observation=pixels", "observation must be one of"),
    ("observation=grid", "observation must be one of ['featurize_2019', 'featurize_2019_counters', 'features']"),
    ("history=lstm", "history must be one of ['none', 'prev_action'], got 'lstm'"),
])
def test_bad_values_name_the_key(human_data_dir: Path, tmp_path: Path, override: str, message: str) -> None:
    assert message in _exit_message([f"data_dir={human_data_dir}", override], tmp_path)


def test_an_existing_export_is_not_overwritten(human_data_dir: Path, tmp_path: Path) -> None:
    export = tmp_path / "models"
    export.mkdir()
    (export / "bc_s0.pt").write_bytes(b"keep me")
    message = _exit_message([f"data_dir={human_data_dir}", f"export_dir={export}", "which=[bc]"], tmp_path)
    assert "bc_s0.pt exists; pass overwrite=true" in message
    assert (export / "bc_s0.pt").read_bytes() == b"keep me"
