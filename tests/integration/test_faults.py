"""Fault injection with real processes and tiny budgets: a training driver SIGKILLed between
checkpoints, crafted checkpoints, and two evaluations that start together on a fresh tracking root.

Every process looked at is one this test started (found from its driver's pid), never another Ray
session on the machine.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mlflow
import pytest
from budgets import TINY_PPO
from processes import descendants, is_loopback, listening_sockets, seconds_until_gone

from bnash import tracking
from bnash.cli import main
from bnash.runtime import ownership

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[2]
TINY = [*TINY_PPO, "ray.num_cpus=2"]


class _Marker:
    """Unpickling this creates ``path``: the proof that code in a pickle ran."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _bnash(*args: str) -> list[str]:
    return [sys.executable, "-m", "bnash.cli", *args]


def _client(root: Path) -> mlflow.MlflowClient:
    """A plain MLflow client: reading the store this way heals nothing."""
    return mlflow.MlflowClient(tracking.tracking_uri(root))


def _runs(root: Path, experiment: str) -> list:
    client = _client(root)
    exp = client.get_experiment_by_name(experiment)
    return [] if exp is None else client.search_runs([exp.experiment_id])


def test_a_sigkilled_training_run_is_healed_its_ray_ends_and_resume_logs_each_step_once(tmp_path: Path) -> None:
    root, run_dir = tmp_path / "mlruns", tmp_path / "run"
    common = [*TINY, "train.total_env_steps=1600", "checkpoint_every_iterations=2", f"tracking.root={root}",
              f"hydra.run.dir={tmp_path / 'h'}"]
    ray_dir = tempfile.mkdtemp(prefix="bnash_t_", dir="/tmp")  # Ray's socket paths must stay short
    log_path = tmp_path / "driver.log"
    with log_path.open("w") as log:
        driver = subprocess.Popen(_bnash("train", "sp", *common, f"run_dir={run_dir}", f"ray.temp_dir={ray_dir}"),
                                  stdout=log, stderr=subprocess.STDOUT, cwd=REPO, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        # Kill after iteration 3: the checkpoint is iteration 2's, so iteration 3 is lost and redone.
        deadline = time.monotonic() + 300
        while "it 3 | sparse" not in log_path.read_text():  # the progress bar after iteration 3
            assert driver.poll() is None, log_path.read_text()[-3000:]
            assert time.monotonic() < deadline, "no third iteration in 300 s"
            time.sleep(0.1)
        session = descendants(driver.pid)
        sockets = listening_sockets({driver.pid, *session})
        assert sockets, "the Ray session listens nowhere?"
        assert [line for address, line in sockets if not is_loopback(address)] == []  # loopback only
        killed_at = time.monotonic()
        driver.kill()
        driver.wait()
        gone_s = seconds_until_gone(session, killed_at, timeout_s=30)
    finally:
        if driver.poll() is None:
            driver.kill()
        shutil.rmtree(ray_dir, ignore_errors=True)
    assert gone_s <= 10, f"processes of the killed driver's Ray still alive after {gone_s:.1f} s"
    print(f"Ray session of the SIGKILLed driver: {len(session)} processes, all gone after {gone_s:.1f} s")

    (run,) = _runs(root, "bnash-train")
    assert run.info.status == "RUNNING" and run.data.tags[ownership.OWNER_PID_TAG] == str(driver.pid)
    assert json.loads((run_dir / "progress.json").read_text())["iteration"] == 2

    # A crafted checkpoint is refused before anything is unpickled, and the command that refuses it
    # (it opens the tracking store) marks the killed run KILLED.
    marker = tmp_path / "pwned"
    evil = tmp_path / "evil"
    shutil.copytree(run_dir, evil)
    (evil / "checkpoint" / "algorithm_state.pkl").write_bytes(pickle.dumps(_Marker(marker)))
    with pytest.raises(SystemExit, match=r"is not the one bnash wrote: algorithm_state\.pkl has sha256"):
        main(["train", "sp", *common, f"run_dir={evil}", "resume=true"])
    progress = json.loads((evil / "progress.json").read_text())
    from bnash.train.ppo import checkpoint_digest, checkpoint_hashes

    progress["checkpoint"] = {"files": checkpoint_hashes(evil / "checkpoint")}
    progress["checkpoint"]["sha256"] = checkpoint_digest(progress["checkpoint"]["files"])
    (evil / "progress.json").write_text(json.dumps(progress))  # the attacker rewrites the hashes too
    with pytest.raises(SystemExit, match=r"are not the ones MLflow run \w+ recorded"):
        main(["train", "sp", *common, f"run_dir={evil}", "resume=true"])
    assert not marker.exists()
    (run,) = _runs(root, "bnash-train")
    assert run.info.status == "KILLED" and "ended without closing it" in run.data.tags[tracking.HEALED_TAG]

    # A plain re-run does not delete the checkpoint.
    with pytest.raises(SystemExit, match=rf"run_dir {run_dir} already holds a training run .*overwrite=true"):
        main(["train", "sp", *common, f"run_dir={run_dir}"])

    # resume=true continues the same run, and every step reaches MLflow once.
    main(["train", "sp", *common, f"run_dir={run_dir}", "resume=true"])
    (run,) = _runs(root, "bnash-train")
    assert run.info.status == "FINISHED"
    client = _client(root)
    for metric in ("train/env_steps", "train/sparse_return"):
        steps = [m.step for m in client.get_metric_history(run.info.run_id, metric)]
        assert sorted(steps) == [400, 800, 1200, 1600], (metric, steps)


def test_two_evaluations_that_start_together_on_a_fresh_root_both_finish(tmp_path: Path) -> None:
    root = tmp_path / "mlruns"
    args = ["evaluate", "agent.kind=policy", "agent.policy=stay", "partner.policy=random", "seeds=[0]",
            "episodes_per_seed=2", "env.horizon_steps=10", "parallel=false", "gif=false", f"tracking.root={root}"]
    procs = [subprocess.Popen(_bnash(*args, f"output_dir={tmp_path / f'out{i}'}", f"hydra.run.dir={tmp_path / f'h{i}'}"),
                              cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for i in range(2)]
    outputs = [p.communicate(timeout=300)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], "\n".join(o[-2000:] for o in outputs)
    runs = _runs(root, "bnash-eval")
    assert len(runs) == 2 and {r.info.status for r in runs} == {"FINISHED"}
