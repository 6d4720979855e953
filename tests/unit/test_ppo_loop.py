"""The PPO loop's pieces without Ray: the generator of iterations and its callbacks (checkpoints,
MLflow, progress), on a stand-in for the RLlib algorithm."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from mlflow.tracking import MlflowClient

from bnash import tracking
from bnash.config import PartnerConfig, PPOSettings, PPOTrainConfig
from bnash.train.ppo import PROGRESS_FILE, Progress, ppo_iterations, verified_checkpoint
from bnash.train.ppo.loop import Checkpoints, Iteration, MlflowMetrics, progress_bar

STEPS_PER_ITERATION = 400


class _Runners:
    """The env runner group: records what each ``foreach_env_runner`` call set."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, float]] = []

    def foreach_env_runner(self, fn: Any) -> None:
        self.calls.append((fn.func.__name__, fn.keywords["value"]))


class _Algo:
    """Samples STEPS_PER_ITERATION env steps per ``train()``; a checkpoint is one file."""

    def __init__(self, env_steps: int = 0) -> None:
        self.env_runner_group = _Runners()
        self.env_steps = env_steps

    def train(self) -> dict[str, Any]:
        self.env_steps += STEPS_PER_ITERATION
        return {"env_runners": {"num_env_steps_sampled_lifetime": self.env_steps, "sparse_return": self.env_steps / 100},
                "learners": {"shared": {"entropy": 1.5}, "learner": {"entropy": 1.2}, "default_policy": {"entropy": 1.8}}}

    def save_to_path(self, path: str) -> None:
        Path(path).mkdir(parents=True)
        (Path(path) / "state.pkl").write_text(str(self.env_steps))


def _cfg(tmp_path: Path, **train: Any) -> PPOTrainConfig:
    cfg = PPOTrainConfig(run_dir=str(tmp_path / "run"), checkpoint_every_iterations=2)
    cfg.tracking.root = str(tmp_path / "mlruns")
    cfg.train = dataclasses.replace(PPOSettings(), **train)
    Path(cfg.run_dir).mkdir(parents=True, exist_ok=True)
    return cfg


def test_the_loop_sets_the_anneal_before_each_iteration_and_yields_its_metrics(tmp_path: Path) -> None:
    cfg = _cfg(tmp_path, total_env_steps=1200, shaping_anneal_env_steps=800)
    algo = _Algo()
    its = list(ppo_iterations(algo, cfg, Progress()))
    assert [(it.number, it.env_steps) for it in its] == [(1, 400), (2, 800), (3, 1200)]
    assert algo.env_runner_group.calls == [("set_shaping_factor_on_runner", f) for f in (1.0, 0.5, 0.0)]
    assert [it.metrics["train/shaping_factor"] for it in its] == [1.0, 0.5, 0.0]
    assert its[-1].metrics["train/env_steps"] == 1200.0 and its[-1].metrics["train/entropy"] == 1.8  # batched: one module
    assert its[0].metrics["train/env_steps_per_s"] > 0 and "train/partner_share" not in its[0].metrics
    assert its[0].history_entry()["env_steps"] == 400.0 and "elapsed_s" in its[0].history_entry()


def test_a_resumed_loop_goes_on_counting_and_a_partner_schedule_reaches_the_runners(tmp_path: Path) -> None:
    cfg = _cfg(tmp_path, total_env_steps=1200, runner="rllib")
    cfg.partner = PartnerConfig(kind="fixed", share_schedule=[[0, 0.0], [1600, 1.0]])
    algo = _Algo(env_steps=800)
    (it,) = ppo_iterations(algo, cfg, Progress(iteration=2, env_steps=800, elapsed_s=60.0))
    assert (it.number, it.env_steps) == (3, 1200) and it.elapsed_s >= 60.0
    assert ("set_partner_share_on_runner", 0.5) in algo.env_runner_group.calls
    assert it.metrics["train/partner_share"] == 0.5 and it.metrics["train/entropy"] == 1.2  # stock: the learner


def _iteration(number: int) -> Iteration:
    steps = number * STEPS_PER_ITERATION
    return Iteration(number, steps, float(number), {"train/env_steps": float(steps), "train/sparse_return": 1.0})


def test_mlflow_gets_each_committed_iteration_once_and_a_resume_heals_what_it_lacks(tmp_path: Path) -> None:
    cfg = _cfg(tmp_path, total_env_steps=5 * STEPS_PER_ITERATION)
    client = MlflowClient(tracking.tracking_uri(cfg.tracking.root))

    def logged(run_id: str) -> list[int]:
        return sorted(m.step for m in client.get_metric_history(run_id, "train/env_steps"))

    with tracking.run("t", "ppo", root=cfg.tracking.root) as run_id:
        checkpoints = Checkpoints(_Algo(), cfg, Progress(), run_id)
        metrics = MlflowMetrics(run_id, checkpoints)
        seen = []
        for number in (1, 2, 3):
            for callback in (checkpoints, metrics):
                callback(_iteration(number))
            seen.append(logged(run_id))
    # Iteration 1 waits for the checkpoint of iteration 2; iteration 3 is not in a checkpoint yet.
    assert seen == [[], [400, 800], [400, 800]]
    progress = json.loads((Path(cfg.run_dir) / PROGRESS_FILE).read_text())
    assert progress["iteration"] == 2 and len(progress["history"]) == 2 and progress["mlflow_run_id"] == run_id

    # Killed after iteration 4's checkpoint but before MLflow heard of it: the resume logs 1200 and
    # 1600 from the checkpoint's history, then redoes nothing twice.
    start = Progress.read(cfg.run_dir)
    checkpoints = Checkpoints(_Algo(), cfg, start, run_id)
    checkpoints(_iteration(3))
    checkpoints(_iteration(4))
    cfg.resume = True
    assert verified_checkpoint(cfg) == Path(cfg.run_dir) / "checkpoint"  # its hashes match, MLflow vouches
    with tracking.run("t", "ppo", root=cfg.tracking.root, resume_run_id=run_id):
        resumed = Checkpoints(_Algo(), cfg, Progress.read(cfg.run_dir), run_id)
        metrics = MlflowMetrics(run_id, resumed)
        assert logged(run_id) == [400, 800, 1200, 1600]
        for callback in (resumed, metrics):
            callback(_iteration(5))  # the last iteration always checkpoints
    assert logged(run_id) == [400, 800, 1200, 1600, 2000]
    assert resumed.progress.env_steps == 2000 and len(resumed.history) == 5


def test_the_progress_bar_counts_env_steps_from_where_the_run_stands(tmp_path: Path, capsys) -> None:
    cfg = _cfg(tmp_path, total_env_steps=1200)
    with progress_bar(cfg, Progress(iteration=1, env_steps=400)) as update:
        update(Iteration(2, 800, 1.0, {"train/sparse_return": 20.0, "train/shaped_return": 3.0,
                                       "train/shaping_factor": 0.5, "train/env_steps_per_s": 900.0}))
    err = capsys.readouterr().err
    assert "[ppo_sp]" in err and "800/1.20k" in err
    assert "it 2 | sparse 20.0 | shaped 3.0 | shaping 0.50 | 900 steps/s" in err
