"""Issue 22's partners: a population partner inside GameBatch (one member per game and episode),
a bias reward reported apart, PPO_SP snapshots, and the pipeline's population stages end to end."""

from __future__ import annotations

import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from budgets import TINY_PPO
from refusals import fails_in_one_line as _fails

from bnash.cli import main
from bnash.env import constants as C
from bnash.env.layouts import load_layout
from bnash.env.observations.compact_features import num_features
from bnash.policies.artifact import EncodingSpec, load_policy, save_policy
from bnash.policies.nets import NetSpec, PolicyNet
from bnash.train.game_batch import GameBatch

LAYOUT = "cramped_room"
SHIPPED = Path(__file__).resolve().parents[2] / "bnash" / "models"


def _always(tmp_path: Path, action: int) -> str:
    """A policy file that plays ``action`` (almost) always."""
    net = PolicyNet(NetSpec("features", (num_features(load_layout(LAYOUT)),)))
    with torch.no_grad():
        net.pi_head.weight.zero_()
        net.pi_head.bias.fill_(-30.0)
        net.pi_head.bias[action] = 30.0
    path = tmp_path / f"always{action}.pt"
    save_policy(path, net, EncodingSpec("features", LAYOUT), name=path.stem, kind="test")
    return str(path)


def test_each_game_draws_one_member_per_episode_by_the_weights(tmp_path: Path) -> None:
    stay, interact = _always(tmp_path, C.STAY), _always(tmp_path, C.INTERACT)
    config = {"layout": LAYOUT, "horizon_steps": 5, "partner_population": [stay, interact]}
    only_second = GameBatch({**config, "partner_weights": [0.0, 2.0]}, 8, seed=0)
    only_second.reset()
    assert (only_second.partner_member == 1).all()
    batch = GameBatch(config, 64, seed=1)
    draws = []
    for _ in range(4):
        batch.reset()
        draws.append(batch.partner_member.copy())
        # The partner seat of each game plays its own member's action.
        actions = batch._partner_actions()
        expected = np.where(batch.partner_member == 0, C.STAY, C.INTERACT)
        np.testing.assert_array_equal(actions, expected)
    draws_all = np.concatenate(draws)
    assert 0.3 < draws_all.mean() < 0.7  # equal weights
    assert any((a != b).any() for a, b in itertools.pairwise(draws))  # drawn again per episode


def test_a_bias_reward_is_added_to_the_seat_that_earns_it_and_reported_apart() -> None:
    config = {"layout": LAYOUT, "horizon_steps": 10, "shuffle_positions": False, "bias": {"onion_pickup": 5.0}}
    batch = GameBatch(config, 2, seed=0)
    batch.reset()
    rewards, biases = [], []
    for a0 in (C.NORTH, C.WEST, C.INTERACT):  # seat 0 of each game fetches an onion
        step = batch.step(np.array([a0 if s == 0 else C.STAY for s in batch.seat_index]))
        rewards.append(step.rewards.copy())
        biases.append(step.bias.copy())
    seat0 = batch.seat_index == 0
    assert (biases[2][seat0] == 5.0).all() and (biases[2][~seat0] == 0.0).all()
    assert (rewards[2] == biases[2]).all()  # no sparse or shaped reward this step: only the bias
    assert sum(b.sum() for b in biases[:2]) == 0.0
    plain = GameBatch({"layout": LAYOUT}, 2)
    plain.reset()
    assert plain.step(np.zeros(4, dtype=np.int64)).bias is None


def test_bad_population_input_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"partner_weights' \[1.0, -1.0\] must be numbers >= 0 with a positive sum"):
        GameBatch({"layout": LAYOUT, "partner_population": ["a", "b"], "partner_weights": [1.0, -1.0]}, 2)


def test_train_sp_refuses_bad_members_and_weights_in_one_line(tmp_path: Path) -> None:
    sp = str(SHIPPED / LAYOUT / "ppo_sp_s0.pt")
    other = str(SHIPPED / "asymmetric_advantages" / "ppo_sp_s0.pt")
    common = ["train", "sp", "partner.kind=population", f"run_dir={tmp_path / 'run'}",
              f"tracking.root={tmp_path / 'mlruns'}", f"hydra.run.dir={tmp_path / 'h'}"]
    _fails([*common, f"partner.population=[{sp},{tmp_path / 'gone.pt'}]"],
           f"partner.population member {tmp_path / 'gone.pt'}: policy file")
    _fails([*common, f"partner.population=[{sp},{other}]"],
           f"partner.population member {other} was trained on layout 'asymmetric_advantages', this run is on"
           " 'cramped_room'")
    _fails([*common, f"partner.population=[{sp},{sp}]", "partner.weights=[1,-2]"],
           "partner.weights [1.0, -2.0] must be numbers >= 0 with a positive sum")
    _fails([*common, f"partner.population=[{sp}]", "partner.weights=[0]"], "partner.weights [0.0] must be numbers")
    _fails([*common, f"partner.population=[{sp}]", "train.runner=rllib"],
           "partner.kind=population needs train.runner=batched")
    _fails([*common[:2], "bias=server", "train.runner=rllib", *common[3:]], "bias 'server' needs train.runner=batched")
    assert not (tmp_path / "run").exists()


def test_the_pipeline_refuses_an_undefined_bias_listing_the_defined_ones(tmp_path: Path) -> None:
    _fails(["pipeline", f"models_root={tmp_path / 'models'}", f"run_root={tmp_path / 'runs'}",
            "population.enabled=true", "population.biases=[server,lazy]", f"hydra.run.dir={tmp_path / 'h'}"],
           "bnash pipeline: population.biases names undefined bias(es) ['lazy']; defined (conf/bias/): dish_fetcher,"
           " first_pot, no_potting, onion_fetcher, server")


@pytest.mark.slow
def test_pipeline_population_stages_train_skip_and_name_their_partners(tmp_path: Path, capsys) -> None:
    models = tmp_path / "models" / LAYOUT
    models.mkdir(parents=True)
    for name in ("ppo_sp", "ppo_noop0", "ppo_noop0.25", "ppo_noop0.5", "ppo_noop0.75", "ppo_noop1", "bc", "h_proxy",
                 "ppo_bc"):
        for seed in (0, 1):
            shutil.copy(SHIPPED / LAYOUT / f"{name}_s{seed}.pt", models)
    mlruns = tmp_path / "mlruns"
    tiny = [f"population.{stage}.{o}" for stage in ("snapshots", "fcp", "biased", "br")
            for o in [*TINY_PPO, f"tracking.root={mlruns}"]]
    args = ["pipeline", "seeds=[1]", f"models_root={tmp_path / 'models'}", f"run_root={tmp_path / 'runs'}",
            "run_experiments=false", "population.enabled=true", "population.snapshot_at=[0,400]",
            "population.fcp_seeds=[0,1]", "population.biases=[server]", "population.cpus_per_member=1",
            "population.br_clusters=[{name:skill,members:[ppo_sp_at0,ppo_sp_at400]},"
            "{name:ppo_bias_server,members:[ppo_bias_server]}]",
            *tiny, f"hydra.run.dir={tmp_path / 'h'}"]
    # FCP of seed 1 plays with seed 0's levels too, which this pipeline does not train: one line first.
    _fails(args, f"partner.population member {models / 'ppo_sp_at0_s0.pt'}: policy file")
    args[args.index("population.fcp_seeds=[0,1]")] = "population.fcp_seeds=[1]"
    main(args)
    at0, at400 = load_policy(models / "ppo_sp_at0_s1.pt"), load_policy(models / "ppo_sp_at400_s1.pt")
    assert (at0.metadata["snapshot_at"], at400.metadata["snapshot_at"]) == (0, 400)
    assert at400.metadata["env_steps"] == 400 and at0.metadata["env_steps"] == 0
    assert not torch.equal(at0.net.pi_head.weight, at400.net.pi_head.weight)  # one SGD pass apart
    fcp = load_policy(models / "fcp_s1.pt").metadata
    assert fcp["partner"] == "population" and fcp["partners"] == ["ppo_sp_at0_s1", "ppo_sp_at400_s1", "ppo_sp_s1"]
    assert fcp["partner_weights"] == pytest.approx([1 / 3] * 3) and fcp["init_from"] == "ppo_sp_s1"
    biased = load_policy(models / "ppo_bias_server_s1.pt").metadata
    assert biased["bias"]["name"] == "server" and biased["partner"] == "self_play"
    history = json.loads((tmp_path / "runs" / LAYOUT / "seed1" / "ppo_bias_server" / "history.json").read_text())
    assert "train/bias_return" in history[-1] and "train/sparse_return" in history[-1]
    skill = load_policy(models / "br_skill_s1.pt").metadata
    assert skill["partners"] == ["ppo_sp_at0_s1", "ppo_sp_at400_s1"]
    assert load_policy(models / "br_ppo_bias_server_s1.pt").metadata["partners"] == ["ppo_bias_server_s1"]
    times = json.loads((tmp_path / "runs" / LAYOUT / "seed1" / "stage_times.json").read_text())
    assert set(times) == {"snapshots", "fcp", "biased", "br"}  # the shipped stages were skipped
    capsys.readouterr()
    main(args)  # everything exists: every stage is skipped
    out = capsys.readouterr().out
    assert f"seed 1: fcp skipped, its files exist ({models / 'fcp_s1.pt'}); overwrite=true trains it again" in out
    assert "training" not in out
