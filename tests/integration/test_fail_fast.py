"""Every command checks every stage before the first one starts, refuses to overwrite a model or a
checkpoint without overwrite=true, and ends a bad value with one line, before Ray or MLflow start."""

from __future__ import annotations

from pathlib import Path

import pytest
from budgets import TINY_PPO
from refusals import fails_in_one_line as _fails

from bnash.policies.registry import shipped_path


def test_train_partners_checks_the_population_before_training_ppo_sp(tmp_path: Path) -> None:
    _fails(["train", "partners", "noop.noop_probs=[1.5]", f"models_dir={tmp_path / 'models'}",
            f"sp.run_dir={tmp_path / 'sp'}", f"noop.run_dir={tmp_path / 'noop'}", f"hydra.run.dir={tmp_path / 'h'}"],
           "bnash train partners: noop rate 1.5 in noop_probs is outside [0, 1]")
    assert not (tmp_path / "sp").exists() and not (tmp_path / "models").exists()


def test_a_shipped_model_is_not_overwritten_without_overwrite(tmp_path: Path) -> None:
    shipped = shipped_path("ppo_sp", "cramped_room")
    before = shipped.stat().st_mtime_ns
    _fails(["train", "partners", f"sp.run_dir={tmp_path / 'sp'}", f"noop.run_dir={tmp_path / 'noop'}",
            f"hydra.run.dir={tmp_path / 'h'}"],
           "export_path bnash/models/cramped_room/ppo_sp_s0.pt exists: overwrite=true replaces it")
    assert shipped.stat().st_mtime_ns == before
    _fails(["train", "sp", *TINY_PPO, f"export_path={shipped}", f"run_dir={tmp_path / 'run'}", f"hydra.run.dir={tmp_path}"],
           f"export_path {shipped} exists")


def test_pipeline_checks_every_stage_before_the_first(tmp_path: Path) -> None:
    common = [f"models_root={tmp_path / 'models'}", f"run_root={tmp_path / 'runs'}",
              f"data.data_dir={tmp_path / 'data'}", f"hydra.run.dir={tmp_path / 'h'}"]
    _fails(["pipeline", *common, "noop.noop_probs=[1.5]"],
           "bnash pipeline: seed 0, stage noop: noop rate 1.5 in noop_probs is outside [0, 1]")
    _fails(["pipeline", *common, "ppo_bc.train.minibatch_size=0"],
           "seed 0, stage ppo_bc: train.minibatch_size must be positive, got 0")
    _fails(["pipeline", *common, "experiment.episodes_per_seed=3"], "stage experiment: episodes_per_seed must be an even")
    _fails(["pipeline", *common, "data.layouts=[nowhere]"], "unknown layout 'nowhere'")
    assert not (tmp_path / "runs").exists() and not (tmp_path / "data").exists()  # no stage started


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["evaluate", "env.horizon_steps=0"], "bnash evaluate: env.horizon_steps must be a positive number of steps, got 0"),
        (["experiment", "env.horizon_steps=0"], "bnash experiment: env.horizon_steps must be a positive number"),
        # Missing models, with and without a fallback model seed: the files and the command that trains them.
        (["experiment", "models_root=/nonexistent/models"], "bnash experiment: PPO_SP: model seed 0 on cramped_room is"
         " missing /nonexistent/models/cramped_room/ppo_sp_s0.pt; train it with `bnash pipeline layout=cramped_room"
         " seeds=[0]`, or set fallback_model_seed=<seed>"),
        (["experiment", "models_root=/nonexistent/models", "fallback_model_seed=0"],
         "ppo_sp_s0.pt; train it with `bnash pipeline layout=cramped_room seeds=[0]` (fallback_model_seed=0)"),
        (["train", "sp", "env.horizon_steps=-1"], "bnash train sp: env.horizon_steps must be a positive number"),
        (["train", "sp", "checkpoint_every_iterations=0"], "checkpoint_every_iterations must be at least 1"),
        (["data", "replay", "layouts=[nowhere]"], "bnash data replay: unknown layout 'nowhere'"),
        (["data", "replay", "splits=[valid]"], "bnash data replay: splits must list some of train, test"),
        (["data", "fetch", "layouts=[nowhere]"], "bnash data fetch: unknown layout 'nowhere'"),
        (["train", "sp", "train.lr=-1"], "bnash train sp: train.lr must be a positive number, got -1.0"),
        (["train", "sp", "ray.num_cpus=0"], "ray.num_cpus must be at least 1"),
        (["evaluate", "tracking.root=http://127.0.0.1:9"], "no MLflow server answers at http://127.0.0.1:9/health"),
        (["evaluate", "+sweep=smoke", "hydra.launcher.num_cpus=0"], "hydra.launcher: num_cpus must be at least 1"),
        # Kinds are enums: Hydra refuses a bad one while composing, and bnash says so in one line.
        (["evaluate", "agent.kind=magic"],
         "bnash evaluate: Error merging override agent.kind=magic: Invalid value 'magic', expected one of [policy, bayes_nash]"),
        (["experiment", "bayes_nash.leaf_value=oracle"], "Invalid value 'oracle', expected one of [none, critic]"),
        (["experiment", "bayes_nash.depth=3"], "Key 'depth' not in 'BayesNashOverrides'"),
        (["train", "sp", "snapshot_at=[600,-1]"], "bnash train sp: snapshot_at must list env steps >= 0, got [600, -1]"),
        (["train", "sp", "partner.kind=both"], "Invalid value 'both', expected one of [self_play, fixed, population]"),
        (["evaluate", "episodes_per_seed=many"], "Value 'many' of type 'str' could not be converted to Integer"),
        (["evaluate", "seeds=[-1]"], "bnash evaluate: seeds [-1] has negative seeds [-1]: seeds are integers >= 0"),
        # A spec typed as a user would, unquoted: Hydra's grammar takes noop(...) for a function of its own.
        (["evaluate", "partner.policy=noop(ppo_sp,0.5)"], "bnash evaluate: cannot read the override"
         " partner.policy=noop(ppo_sp,0.5): HydraException while evaluating 'noop(ppo_sp,0.5)': Unknown function"
         " 'noop'; quote a spec with parentheses for Hydra: partner.policy='\"noop(ppo_sp,0.5)\"'"),
    ],
)
def test_a_bad_value_is_one_line_before_any_work(args: list[str], message: str, tmp_path: Path) -> None:
    root = tmp_path / "mlruns"
    where = f"data_dir={tmp_path / 'data'}" if args[0] == "data" else f"tracking.root={root}"
    hydra = f"hydra.sweep.dir={tmp_path / 'h'}" if "+sweep=smoke" in args else f"hydra.run.dir={tmp_path / 'h'}"
    _fails([*args, *([] if any(a.startswith("tracking.root=") for a in args) else [where]), hydra], message)
    assert not root.exists()  # no MLflow run was opened


def test_a_tracking_root_that_is_a_file_is_named(tmp_path: Path) -> None:
    afile = tmp_path / "afile"
    afile.write_text("")
    for args in (["evaluate"], ["train", "sp"]):
        _fails([*args, f"tracking.root={afile}", f"hydra.run.dir={tmp_path / 'h'}"], "is a file, not a folder")
