"""The main job, bnash experiment, in a smoke mode on the shipped models."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bnash import tracking
from bnash.cli import main

pytestmark = pytest.mark.slow


def test_main_job_smoke_mode_writes_the_figure_table_and_json(tmp_path: Path, capsys) -> None:
    main(["experiment", "experiment=smoke", "parallel=false",
        f"output_dir={tmp_path / 'out'}", f"tracking.root={tmp_path / 'mlruns'}", f"hydra.run.dir={tmp_path / 'h'}"])
    lines = capsys.readouterr().out.strip().splitlines()
    results = json.loads(lines[-1])
    for exp in ("exp1_ppo_sp", "exp2_h_proxy"):
        for condition, agents in (("without_human_data", ("PPO_SP", "PPO_noop0.75", "Bayes-Nash")),
                                  ("with_human_data", ("PPO_BC", "PPO_noop0.75", "Bayes-Nash"))):
            for agent in agents:
                entry = results[f"{exp}/{condition}/{agent}"]
                assert set(entry) == {"mean", "stderr"}
        assert (tmp_path / "out" / f"figure2_{exp}.png").stat().st_size > 5000
    assert results["model_seeds"] == [0]  # one seed, which is shipped
    written = json.loads((tmp_path / "out" / "results.json").read_text())
    for key, entry in results.items():  # the JSON line is the results file's, entry by entry
        if key.count("/") == 2:
            exp, condition, agent = key.split("/")
            assert entry["mean"] == written[exp][condition][agent]["mean"]
            assert entry["mean"] == pytest.approx(np.mean(list(written[exp][condition][agent]["per_seed"].values())))
    for condition in written["exp2_h_proxy"].values():
        for entry in condition.values():  # both seats, and their mean is the pairing's (one seed)
            seats = entry["by_position"]
            assert set(seats) == {"agent_first", "agent_second"}
            assert entry["mean"] == pytest.approx((seats["agent_first"] + seats["agent_second"]) / 2)
    info = json.loads((tmp_path / "out" / "run_info.json").read_text())
    assert info["bayes_nash"] == {"k": 2, "plan_steps": 4}  # what experiment=smoke sets ...
    resolved = info["bayes_nash_resolved"]  # ... and every setting as the agents ran, defaults included
    assert (resolved["k"], resolved["plan_steps"], resolved["planning"], resolved["leaf_value"]) == (2, 4, "batched", "critic")
    table = (tmp_path / "out" / "results_table.md").read_text()
    assert "Episode seed s plays the models of training seed s." in table  # (one seed: no tests to show)
    assert "| exp2_h_proxy | with_human_data | Bayes-Nash |" in table and "Paper's claims" in table
    tracking.configure(tmp_path / "mlruns")
    runs = tracking.search_runs("bnash-experiments", root=tmp_path / "mlruns")
    parents = [r for r in runs if r.data.tags.get("kind") == "experiment"]
    children = [r for r in runs if r.data.tags.get("kind") == "experiment_pairing"]
    assert len(parents) == 2 and len(children) == 12
    assert all(r.info.status == "FINISHED" for r in runs)
    bayes = [r for r in children if r.data.params["agent.name"] == "Bayes-Nash"]
    assert len(bayes) == 4 and all("bnash/fallback_rate" in r.data.metrics for r in bayes)
    assert all("bnash/constant_game_share" in r.data.metrics for r in bayes)
    # Every decision has an equilibrium but the fallbacks', and a 2 x 2 game (the smoke k = 2) has at most 4.
    for r in bayes:
        found = r.data.metrics["bnash/mean_num_equilibria"]
        assert 1 - r.data.metrics["bnash/fallback_rate"] <= found <= 4
    # Every child carries its agent's settings as flat params, the Bayes-Nash ones only on Bayes-Nash.
    for r in bayes:
        p = r.data.params
        assert (p["agent.bayes_nash.k"], p["agent.bayes_nash.plan_steps"]) == ("2", "4")
        for key in ("stay_prob", "floor", "leaf_value", "leaf_discount", "type_selection", "ablation"):
            assert f"agent.bayes_nash.{key}" in p, key
        assert "ppo_noop0.75" in p["agent.types"] and p["env.layout"] == "cramped_room" and p["model_seeds"] == "[0]"
    for r in children:
        assert r.data.params["partner.name"] in ("PPO_SP", "H_proxy") and "env.horizon_steps" in r.data.params
        if r not in bayes:
            assert not any(k.startswith("agent.bayes_nash.") for k in r.data.params), r.data.params
