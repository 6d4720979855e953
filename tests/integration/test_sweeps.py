"""Sweeps: Hydra multirun jobs on the bnash Ray launcher, tracked as MLflow child runs, checked
through a real `mlflow server`'s REST API; failing jobs and skip_finished; the results table and
figure each sweep writes at its end."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import mlflow
import pytest

from bnash import tracking

pytestmark = pytest.mark.slow
HERE = Path(__file__).resolve().parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _sweep(tmp_path: Path, *overrides: str, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": f"{HERE}{os.pathsep}{os.environ.get('PYTHONPATH', '')}", "RAY_DEDUP_LOGS": "0"}
    # Ray's socket paths must stay under 108 bytes: a short folder of its own, not tmp_path.
    ray_dir = tempfile.mkdtemp(prefix="bnash_test_", dir="/tmp")
    cmd = [sys.executable, "-m", "bnash.cli", "evaluate", "+sweep=smoke", "hydra.launcher.num_cpus=2",
           f"hydra.launcher.temp_dir={ray_dir}", f"hydra.sweep.dir={tmp_path / 'multirun'}",
           f"+hydra.launcher.runtime_env_vars.PYTHONPATH={HERE}", f"output_dir={tmp_path / 'out'}", *overrides]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    finally:
        shutil.rmtree(ray_dir, ignore_errors=True)
    if check:
        assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return out


def _results(folder: Path) -> dict:
    """The sweep's results.json, after checking that its other files are there and the figure is drawn."""
    assert (folder / "sparse_return.png").stat().st_size > 10_000
    assert (folder / "results.md").is_file() and (folder / "results.csv").is_file()
    return json.loads((folder / "results.json").read_text())


def _post(base: str, path: str, body: dict) -> dict:
    request = urllib.request.Request(f"{base}{path}", data=json.dumps(body).encode(),
                                     headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=30) as response:
        return json.loads(response.read())


def _get(base: str, path: str) -> dict:
    with urllib.request.urlopen(f"{base}{path}", timeout=30) as response:
        return json.loads(response.read())


@pytest.fixture
def mlflow_server(tmp_path: Path):
    """A real `mlflow server` on 127.0.0.1 with the project's backend: SQLite plus an artifact folder."""
    port = _free_port()
    root = tmp_path / "mlruns"
    root.mkdir()
    server = subprocess.Popen(
        [sys.executable, "-m", "mlflow", "server", "--backend-store-uri", f"sqlite:///{root / 'mlflow.db'}",
         "--default-artifact-root", str(root / "artifacts"), "--host", "127.0.0.1", "--port", str(port),
         "--workers", "1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.time() + 90
        while time.time() < deadline:
            try:
                with urllib.request.urlopen(f"{base}/health", timeout=2):
                    break
            except OSError:
                time.sleep(0.5)
        else:
            pytest.fail("mlflow server did not become healthy in 90 s")
        yield base
    finally:
        server.terminate()
        server.wait(timeout=30)


def test_sweep_jobs_are_child_runs_with_params_and_metrics_on_the_server(tmp_path: Path, mlflow_server: str) -> None:
    _sweep(tmp_path, f"tracking.root={mlflow_server}")
    experiment = _get(mlflow_server, "/api/2.0/mlflow/experiments/get-by-name?experiment_name=bnash-sweeps")
    exp_id = experiment["experiment"]["experiment_id"]
    runs = _post(mlflow_server, "/api/2.0/mlflow/runs/search", {"experiment_ids": [exp_id], "max_results": 100})["runs"]
    tags = [{t["key"]: t["value"] for t in r["data"].get("tags", [])} for r in runs]
    parents = [r for r, t in zip(runs, tags, strict=True) if t.get("kind") == "sweep"]
    jobs = [(r, t) for r, t in zip(runs, tags, strict=True) if t.get("kind") == "evaluate"]
    assert len(parents) == 1 and len(jobs) == 3
    parent_id = parents[0]["info"]["run_id"]
    policies = set()
    for run, t in jobs:
        assert run["info"]["status"] == "FINISHED"
        assert t["mlflow.parentRunId"] == parent_id
        params = {p["key"]: p["value"] for p in run["data"]["params"]}
        metrics = {m["key"]: m["value"] for m in run["data"]["metrics"]}
        # What built the player, not what its kind ignores: a policy logs no Bayes-Nash settings.
        assert params["config.agent.kind"] == "policy" and "config.agent.bayes_nash.k" not in params
        assert "config.agent.types" not in params and "config.agent._target_" not in params
        assert "eval/sparse_return" in metrics and "eval/sparse_return_stderr" in metrics
        policies.add(params["config.agent.policy"])
    assert policies == {"random", "stay", "noop(random,0.5)"}
    # The results: a row per job with its swept value, written under the sweep folder (smoke names
    # no results_dir) and logged to the parent run.
    results = _results(tmp_path / "multirun" / "results")
    assert results["status"] == "FINISHED" and results["jobs"] == results["finished"] == 3
    assert results["axes"] == {"agent.policy": ["random", "stay", "noop(random,0.5)"]} and results["wall_clock_s"] > 0
    by_run = {r["info"]["run_id"]: r for r, _ in jobs}
    for row in results["rows"]:
        metrics = {m["key"]: m["value"] for m in by_run[row["run_id"]]["data"]["metrics"]}
        assert row["mean"] == metrics["eval/sparse_return"] and row["episodes"] == 4  # 2 seeds x 2 episodes
        assert {p["key"]: p["value"] for p in by_run[row["run_id"]]["data"]["params"]}["config.agent.policy"] == row[
            "agent.policy"]
    listed = _get(mlflow_server, f"/api/2.0/mlflow/artifacts/list?run_id={parent_id}&path=results")
    sizes = {Path(f["path"]).name: int(f.get("file_size", 0)) for f in listed["files"]}
    assert set(sizes) == {"sparse_return.png", "results.md", "results.csv", "results.json"}
    assert sizes["sparse_return.png"] > 10_000


def test_a_failing_job_is_marked_failed_and_the_others_finish(tmp_path: Path) -> None:
    root = tmp_path / "mlruns"
    out = _sweep(tmp_path, f"tracking.root={root}", "agent.policy=random",
                 "partner._target_=user_partner.AlwaysInteract,user_partner.Exploding",
                 "+partner.params.bias=1.0", f"hydra.callbacks.mlflow_sweep.results_dir={tmp_path / 'results'}",
                 check=False)
    assert out.returncode != 0 and "explodes at step 5" in out.stdout + out.stderr
    tracking.configure(root)
    jobs = [r for r in tracking.search_runs("bnash-sweeps", root=root) if r.data.tags.get("kind") == "evaluate"]
    by_partner: dict[str, list[str]] = {}
    for r in jobs:
        by_partner.setdefault(r.data.params["config.partner._target_"], []).append(r.info.status)
        assert "config.partner.policy" not in r.data.params  # a user's class: its policy spec was never used
    assert by_partner["user_partner.Exploding"] and set(by_partner["user_partner.Exploding"]) == {"FAILED"}
    assert by_partner["user_partner.AlwaysInteract"] and set(by_partner["user_partner.AlwaysInteract"]) == {"FINISHED"}
    parents = [r for r in tracking.search_runs("bnash-sweeps", root=root) if r.data.tags.get("kind") == "sweep"]
    assert [r.info.status for r in parents] == ["FAILED"]  # the sweep as a whole failed; nothing left RUNNING
    # Its results are still written, to the results_dir it names, the failed job a blank row.
    results = _results(tmp_path / "results")
    assert results["status"] == "FAILED" and (results["finished"], results["failed"]) == (1, 1)
    rows = {row["partner._target_"]: row for row in results["rows"]}
    assert rows["user_partner.Exploding"]["status"] == "FAILED" and rows["user_partner.Exploding"]["mean"] is None
    assert rows["user_partner.AlwaysInteract"]["mean"] is not None
    assert len(tracking.child_runs("bnash-sweeps", parents[0].info.run_id, root)) == 2
    assert {Path(a.path).name for a in mlflow.MlflowClient().list_artifacts(parents[0].info.run_id, "results")} == {
        "sparse_return.png", "results.md", "results.csv", "results.json"}


def test_a_sweep_killed_partway_is_finished_under_the_same_parent_by_skip_finished(tmp_path: Path) -> None:
    """SIGKILL the sweep's driver while its second job runs; the re-run with skip_finished=true
    skips the finished job, reruns the killed one, and closes the same parent FINISHED."""
    from processes import alive, descendants, describe, seconds_until_gone

    root, hold = tmp_path / "mlruns", tmp_path / "hold"
    hold.touch()
    jobs = ["agent.policy=random", "partner._target_=user_partner.Holding", f"+partner.params.hold={hold}",
            "+partner.params.block=false,true", f"tracking.root={root}", f"output_dir={tmp_path / 'out'}"]
    env = {**os.environ, "PYTHONPATH": f"{HERE}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    ray_dir = tempfile.mkdtemp(prefix="bnash_test_", dir="/tmp")
    sweep = [sys.executable, "-m", "bnash.cli", "evaluate", "+sweep=smoke", f"hydra.sweep.dir={tmp_path / 'multirun'}"]
    cmd = [*sweep, "hydra.launcher.num_cpus=2", "hydra.launcher.max_concurrent=1", f"hydra.launcher.temp_dir={ray_dir}",
           f"+hydra.launcher.runtime_env_vars.PYTHONPATH={HERE}", *jobs]
    client = mlflow.MlflowClient(tracking.tracking_uri(root))  # a plain client: reading heals nothing

    def evaluate_runs() -> list:
        exp = client.get_experiment_by_name("bnash-sweeps")
        runs = [] if exp is None else client.search_runs([exp.experiment_id])
        return [r for r in runs if r.data.tags.get("kind") == "evaluate"]

    driver = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        # The second job holds (its partner waits on the file) once its run is open with its params.
        while sorted((r.info.status, "config.partner.params.block" in r.data.params) for r in evaluate_runs()) \
                != [("FINISHED", True), ("RUNNING", True)]:
            assert driver.poll() is None and time.monotonic() < deadline, "the sweep did not reach its second job"
            time.sleep(0.2)
        session = descendants(driver.pid)
        killed_at = time.monotonic()
        driver.kill()
        driver.wait()
        gone_s = seconds_until_gone(session, killed_at, timeout_s=30)
        assert gone_s <= 10, describe(alive(session))  # the job's Ray worker went too
    finally:
        if driver.poll() is None:
            driver.kill()
        shutil.rmtree(ray_dir, ignore_errors=True)
    first = {r.info.run_id: r for r in evaluate_runs()}
    hold.unlink()
    # The re-run on Hydra's in-process launcher: a job's identity is its task overrides, not where it runs.
    rerun = subprocess.run([*sweep, "hydra/launcher=basic", *jobs, "skip_finished=true"], env=env, capture_output=True,
                           text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stdout[-3000:] + rerun.stderr[-3000:]

    exp = client.get_experiment_by_name("bnash-sweeps")
    runs = client.search_runs([exp.experiment_id])
    (parent,) = [r for r in runs if r.data.tags.get("kind") == "sweep"]
    jobs_runs = [r for r in runs if r.data.tags.get("kind") == "evaluate"]
    assert parent.info.status == "FINISHED"
    assert {r.data.tags["mlflow.parentRunId"] for r in jobs_runs} == {parent.info.run_id}
    by_block: dict[str, list[str]] = {}
    for r in jobs_runs:
        by_block.setdefault(r.data.params["config.partner.params.block"], []).append(r.info.status)
    assert by_block["False"] == ["FINISHED"], by_block  # the finished job was skipped, not run again
    # The killed job's run: closed FAILED by the SIGTERM of the watchdog that ended its worker, or
    # healed to KILLED by the re-run if the worker died without a chance to close it; then continued
    # by the re-run (the job's key under the same parent), so the job has one run, FINISHED.
    (killed,) = [r for r in jobs_runs if r.data.params["config.partner.params.block"] == "True"]
    assert killed.info.run_id in first and first[killed.info.run_id].info.status in ("RUNNING", "FAILED", "KILLED")
    assert "terminated by signal" in killed.data.tags.get(tracking.END_REASON_TAG, "") or (
        "ended without closing it" in killed.data.tags.get(tracking.HEALED_TAG, ""))
    assert by_block["True"] == ["FINISHED"], by_block
    assert killed.data.tags.get("bnash.attempt") == "2"
    done = next(r for r in first.values() if r.info.status == "FINISHED")
    assert client.get_run(done.info.run_id).info.end_time == done.info.end_time
    # The re-run's table has both jobs, the skipped one as the run the first attempt finished.
    rows = {row["partner.params.block"]: row for row in _results(tmp_path / "multirun" / "results")["rows"]}
    assert rows[False]["run_id"] == done.info.run_id and rows[True]["status"] == "FINISHED"


def test_a_sweep_does_not_replace_the_results_a_folder_holds(tmp_path: Path) -> None:
    """The shipped sweeps write into benchmarks/results/sweeps/<name>: a sweep run again from the
    checkout is refused before it starts, unless overwrite=true."""
    held = tmp_path / "results"
    held.mkdir()
    (held / "results.json").write_text('{"sweep": "shipped"}')
    root = tmp_path / "mlruns"
    out = _sweep(tmp_path, f"tracking.root={root}", "agent.policy=random,stay",
                 f"hydra.callbacks.mlflow_sweep.results_dir={held}", check=False)
    assert out.returncode != 0
    last = out.stderr.strip().splitlines()[-1]
    assert last == (f"bnash sweep: results_dir {held} already holds a sweep's results (results.json):"
                    " hydra.callbacks.mlflow_sweep.overwrite=true replaces them, or give another"
                    " hydra.callbacks.mlflow_sweep.results_dir"), last
    assert (held / "results.json").read_text() == '{"sweep": "shipped"}'
    assert not (root / "mlflow.db").exists()  # refused before the parent run, or any job, opened
    # With overwrite=true the same folder is taken (tests/unit/test_sweep_results.py: results_refusal).
