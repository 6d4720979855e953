"""bnash evaluate: pairings over seeds and positions, user partners, MLflow, determinism."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from bnash import tracking
from bnash.cli import main
from bnash.config import PlayerConfig
from bnash.evaluate.harness import MissingModelError, evaluate_pairing, model_seed_for, run_unit
from bnash.players import Player
from bnash.policies.registry import shipped_path

FAST = ["env.horizon_steps=30", "seeds=[0,1]", "episodes_per_seed=2", "parallel=false", "gif=false"]


def _run_evaluate(tmp_path: Path, *overrides: str, capsys) -> dict:
    main(["evaluate", *FAST, f"tracking.root={tmp_path / 'mlruns'}", f"output_dir={tmp_path / 'out'}",
          f"hydra.run.dir={tmp_path / 'h'}", *overrides])
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_user_partner_by_import_path_is_evaluated(tmp_path: Path, capsys) -> None:
    from user_partner import AlwaysInteract

    AlwaysInteract.calls = 0
    summary = _run_evaluate(tmp_path, "agent.kind=policy", "agent.policy=random", "agent.name=random",
                            "partner._target_=user_partner.AlwaysInteract", "partner.params={bias:2.0}",
                            capsys=capsys)
    # No "+" needed, and the label carries the params so that two settings never log as one.
    assert summary["partner"] == "AlwaysInteract(bias=2.0)" and summary["agent"] == "random"
    assert AlwaysInteract.calls >= 30 * 2  # it played every step of every unit
    tracking.configure(tmp_path / "mlruns")
    runs = tracking.search_runs("bnash-eval", root=tmp_path / "mlruns")
    assert len(runs) == 1 and runs[0].info.status == "FINISHED"
    assert "eval/sparse_return" in runs[0].data.metrics and "eval/seed1/sparse_return" in runs[0].data.metrics


def test_bad_evaluation_config_fails_before_any_episode(tmp_path: Path) -> None:
    cases = [
        (["agent.kind=policy", "agent.policy=no_such_agent"], "unknown policy 'no_such_agent'"),
        (["agent.kind=bayes_nash", "agent.bayes_nash.k=0"], "k must be >= 1, got 0"),
        (["agent.kind=bayes_nash", "agent.bayes_nash.plan_steps=0"], "plan_steps (H) must be >= 1, got 0"),
        (["agent.kind=bayes_nash", "agent.bayes_nash.horizon=5"], "bayes_nash.horizon is now bayes_nash.plan_steps"),
        (["episodes_per_seed=0"], "episodes_per_seed must be an even number >= 2"),
        (["env.layout=atlantis"], "unknown layout 'atlantis'"),
        (["partner.policy=/nowhere/model.pt"], "policy file '/nowhere/model.pt' does not exist"),
        # An empty models folder: the shipped one may come to hold every seed.
        (["partner.policy=h_proxy", "fallback_model_seed=null", f"models_root={tmp_path / 'models'}"],
         "cramped_room/h_proxy_s0.pt; train it with `bnash pipeline layout=cramped_room seeds=[0]`"),
    ]
    for overrides, message in cases:
        with pytest.raises(SystemExit) as err:
            main(["evaluate", *FAST, "agent.kind=policy", "agent.policy=random", *overrides,
                  f"hydra.run.dir={tmp_path}", f"tracking.root={tmp_path / 'mlruns'}"])
        assert message in str(err.value), (overrides, str(err.value))
    assert not (tmp_path / "mlruns" / "mlflow.db").exists()  # nothing ran, nothing was logged


def test_the_fallback_seed_plays_only_if_its_own_models_exist(tmp_path: Path) -> None:
    folder = tmp_path / "cramped_room"
    folder.mkdir()
    shutil.copy(shipped_path("ppo_sp", "cramped_room", 1), folder)
    player = Player(PlayerConfig(name="SP", policy="ppo_sp"), str(tmp_path), fallback_model_seed=0)
    assert model_seed_for(player, "cramped_room", 1) == 1  # its own seed's models exist
    with pytest.raises(MissingModelError) as err:
        model_seed_for(player, "cramped_room", 2)
    assert str(err.value) == (f"SP: model seed 0 on cramped_room is missing {folder / 'ppo_sp_s0.pt'}; train it with"
                              " `bnash pipeline layout=cramped_room seeds=[0]` (fallback_model_seed=0, played where"
                              " episode seed 2's models are missing)")
    with pytest.raises(MissingModelError, match=r"seeds=\[0\]` \(fallback_model_seed=0\)$"):
        model_seed_for(player, "cramped_room", 0)  # the fallback is the seed asked for
    shutil.copy(shipped_path("ppo_sp", "cramped_room", 0), folder)
    assert model_seed_for(player, "cramped_room", 2) == 0
    strict = Player(player.config, str(tmp_path))
    with pytest.raises(MissingModelError, match=r"model seed 2 on cramped_room is missing .*ppo_sp_s2.pt; train it"
                                                r" with `bnash pipeline layout=cramped_room seeds=\[2\]`, or set"):
        model_seed_for(strict, "cramped_room", 2)


def test_results_do_not_depend_on_how_units_are_run() -> None:
    agent, partner = Player(PlayerConfig(policy="random")), Player(PlayerConfig(name="noop", policy="noop(random,0.5)"))
    serial = evaluate_pairing(agent, partner, "cramped_room", [0, 1, 2], 2, 25)

    def reversed_runner(a, p, layout, todo, n, horizon):  # another worker order
        out = [run_unit(a, p, layout, s, pos, n, horizon) for s, pos in reversed(todo)]
        return list(reversed(out))

    shuffled = evaluate_pairing(agent, partner, "cramped_room", [0, 1, 2], 2, 25, reversed_runner)
    assert [u.sparse_returns for u in serial.units] == [u.sparse_returns for u in shuffled.units]
    assert serial.summary() == shuffled.summary()
    assert {u.position for u in serial.units} == {"agent_first", "agent_second"}
    means = serial.per_seed_means()
    assert serial.summary()[0] == pytest.approx(np.mean(list(means.values())))


def test_the_episode_gif_is_readable_and_shows_the_score(tmp_path: Path, capsys) -> None:
    import imageio.v3 as iio

    from bnash.evaluate.harness import run_unit

    ppo_sp = Player(PlayerConfig(policy="ppo_sp"))
    unit = run_unit(ppo_sp, ppo_sp, "cramped_room", 0, "agent_first", 1, 60, keep_states=True)
    assert unit.states is not None and unit.scores is not None and len(unit.scores) == len(unit.states) == 61
    assert unit.scores[-1] == unit.sparse_returns[0] and unit.scores == sorted(unit.scores)
    main(["evaluate", *[o for o in FAST if o != "gif=false"], "gif=true", "agent.kind=policy", "agent.policy=ppo_sp",
          "partner.policy=ppo_sp", f"tracking.root={tmp_path / 'mlruns'}", f"output_dir={tmp_path / 'out'}",
          f"hydra.run.dir={tmp_path / 'h'}"])
    (gif,) = (tmp_path / "out").rglob("episode.gif")
    frames = iio.imread(gif, index=None)
    assert frames.shape[2] >= 400  # wide enough to read: (frames, height, width, channels)
    assert frames.shape[1] > 4 * frames.shape[2] // 5  # cramped_room's 4 x 5 tiles plus the HUD strip on top


def test_the_readme_scripted_partner_acts_and_cannot_be_a_type(tmp_path: Path, capsys, monkeypatch) -> None:
    examples = str(Path(__file__).resolve().parents[2] / "examples")
    monkeypatch.syspath_prepend(examples)
    from lazy_cook import LazyCook

    from bnash.bayes_nash.type_set import TypeSpec, load_types

    summary = _run_evaluate(tmp_path, "agent.kind=policy", "agent.policy=h_proxy", "partner._target_=lazy_cook.LazyCook",
                            "partner.params={laziness:0.25}", capsys=capsys)
    assert summary["partner"] == "LazyCook(laziness=0.25)"
    direct = evaluate_pairing(Player(PlayerConfig(policy="h_proxy")),
                              Player(PlayerConfig(_target_="lazy_cook.LazyCook", params={"laziness": 0.25})),
                              "cramped_room", [0, 1], 1, 30)  # FAST's seeds, episodes and horizon
    assert summary["mean"] == pytest.approx(direct.summary()[0])  # the command plays the pairing it names
    assert not LazyCook("cramped_room").has_action_probs
    with pytest.raises(ValueError, match="defines no action_probs"):
        load_types([TypeSpec("lazy", "ppo_sp", "lazy_cook.LazyCook")], "cramped_room")


def test_claim_tests_are_one_sided_welch_tests_on_the_per_seed_means() -> None:
    from scipy import stats

    from bnash.evaluate.claims import claim_tests

    def entry(values):
        return {"per_seed": dict(enumerate(values))}

    results = {"exp2_h_proxy": {"without_human_data": {
        "PPO_SP": entry([100.0, 110, 105]), "PPO_noop0.75": entry([150.0, 160, 155]), "Bayes-Nash": entry([160.0, 170, 168])}}}
    tests = {t["claim"]: t["p"] for t in claim_tests(results, {"Bayes-Nash"})["exp2_h_proxy/without_human_data"]}
    expected = stats.ttest_ind([160, 170, 168], [150, 160, 155], equal_var=False, alternative="greater").pvalue
    assert tests["> PPO_noop0.75"] == pytest.approx(expected)
    assert tests["> PPO_SP"] < 0.01 and tests["> 1.4 x PPO_SP"] < 0.05  # 1.4 x 105 = 147, well below 166
    assert tests["> 1.4 x PPO_noop0.75"] > 0.5  # 1.4 x 155 = 217: far above


def test_a_user_partner_with_params_plays_in_ray_workers(tmp_path: Path, capsys, monkeypatch) -> None:
    here = str(Path(__file__).resolve().parent)  # user_partner.py, for this process and the Ray workers
    monkeypatch.setenv("PYTHONPATH", here + os.pathsep + os.environ.get("PYTHONPATH", ""))
    monkeypatch.syspath_prepend(here)
    pids = tmp_path / "pids"
    pids.mkdir()
    main(["evaluate", "env.horizon_steps=30", "seeds=[0,1]", "episodes_per_seed=2", "parallel=true", "gif=false",
          "agent.kind=policy", "agent.policy=h_proxy", "partner._target_=user_partner.WhereItRuns",
          f"partner.params={{pid_dir:'{pids}'}}", f"tracking.root={tmp_path / 'mlruns'}",
          f"output_dir={tmp_path / 'out'}", f"hydra.run.dir={tmp_path / 'h'}"])
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["partner"].startswith("WhereItRuns(")
    # The check before any episode builds the partner here; the 4 units (2 seeds x 2 seats) build it in Ray workers.
    built_in = {int(p.name) for p in pids.iterdir()}
    assert os.getpid() in built_in and len(built_in - {os.getpid()}) >= 1, built_in
