"""bnash pipeline end to end with tiny budgets: every stage trains, exports, and feeds the next."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from budgets import TINY_PPO

from bnash.cli import main
from bnash.policies.artifact import load_policy

pytestmark = [pytest.mark.slow, pytest.mark.data]



def test_pipeline_trains_every_stage_then_runs_the_experiments(human_data_dir: Path, tmp_path: Path, capsys) -> None:
    mlruns = tmp_path / "mlruns"
    stages = [f"{stage}.{o}" for stage in ("sp", "noop", "ppo_bc") for o in [*TINY_PPO, f"tracking.root={mlruns}"]]
    # Two noop rates, in parallel on Ray (the experiments' types need 0.75): the five of the shipped
    # population are test_train's, and three more trainings here would add a minute to the suite.
    main(["pipeline", "seeds=[3]", f"models_root={tmp_path / 'models'}", f"run_root={tmp_path / 'runs'}",
          f"data.data_dir={human_data_dir}", *stages, "noop.noop_probs=[0.75,1.0]", "bc.max_epochs=1",
          f"bc.tracking.root={mlruns}",
          "experiment.episodes_per_seed=2", "experiment.env.horizon_steps=30", "experiment.gif=false",
          "experiment.parallel=false", "experiment.bayes_nash.k=2", "experiment.bayes_nash.plan_steps=3",
          f"experiment.tracking.root={mlruns}", f"experiment.output_dir={tmp_path / 'out'}",
          f"hydra.run.dir={tmp_path / 'h'}"])
    models = tmp_path / "models" / "cramped_room"
    names = ["ppo_sp", "ppo_noop0.75", "ppo_noop1", "bc", "h_proxy", "ppo_bc"]
    for name in names:
        assert load_policy(models / f"{name}_s3.pt").metadata["seed"] == 3, name
    assert load_policy(models / "ppo_bc_s3.pt").metadata["partner"] == "fixed"
    # The experiment ran on these seed-3 models: its models folder holds no other seed to fall back to.
    results = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(results) >= {"exp2_h_proxy/with_human_data/Bayes-Nash", "exp1_ppo_sp/without_human_data/PPO_SP"}
    assert (tmp_path / "out" / "figure2_exp2_h_proxy.png").is_file()
    times = json.loads((tmp_path / "runs" / "cramped_room" / "seed3" / "stage_times.json").read_text())
    assert set(times) == {"sp", "noop", "bc", "ppo_bc"} and all(t["seconds"] > 0 for t in times.values())
