"""The bnash_ray Hydra launcher: sweeps of a tiny app on a local Ray, in-process, and on a two-node cluster.

Every Ray here gets its own short temp dir (Ray's socket paths must stay under 108 characters)
and is stopped by process group, never with a bare ``ray stop``, which would stop every Ray on
the machine.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

HERE = Path(__file__).resolve().parent
SWEEP_APP = HERE / "sweep_app.py"
TMP_PREFIX = "bnash_test_"  # Ray temp dirs are /tmp/<prefix>XXXX: short, and easy to tell from other Rays
RAY_CLI = Path(sys.executable).with_name("ray")
START_TIMEOUT_S = 60.0


def _short_tmp(tag: str) -> Path:
    return Path(tempfile.mkdtemp(prefix=f"{TMP_PREFIX}{tag}_", dir="/tmp"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _env() -> dict[str, str]:
    """The environment of the subprocesses: no inherited RAY_ADDRESS, no usage stats."""
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _pids_using(path: Path) -> list[int]:
    """Live processes whose command line names ``path`` or that hold a file under it open.

    The open files catch Ray's agents and workers too, which rename themselves (ray::...) and so
    no longer show their temp dir on their command line.
    """
    text = str(path)
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            uses = text in cmdline or any(os.readlink(fd).startswith(text) for fd in (entry / "fd").iterdir())
        except OSError:
            continue
        if uses:
            pids.append(int(entry.name))
    return pids


def _kill_leftovers(path: Path) -> list[int]:
    """SIGKILL whatever still uses ``path`` (a Ray temp dir of this test); returns those pids."""
    leftovers = _pids_using(path)
    for pid in leftovers:
        with contextlib.suppress(OSError):  # it may have exited since
            os.kill(pid, signal.SIGKILL)
    return leftovers


def _group_members(pgid: int) -> list[int]:
    members = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if os.getpgid(int(entry.name)) == pgid:
                    members.append(int(entry.name))
            except OSError:
                continue
    return members


def _run_sweep(args: list[str], cwd: Path, timeout_s: float = 90.0) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, str(SWEEP_APP), "--multirun", "hydra/launcher=bnash_ray", *args]
    return subprocess.run(cmd, cwd=cwd, env=_env(), capture_output=True, text=True, timeout=timeout_s)


def _job_results(sweep_dir: Path) -> dict[int, dict | None]:
    """job number -> its result.json (None when the job wrote none), for every job folder."""
    results: dict[int, dict | None] = {}
    for job_dir in sweep_dir.iterdir():
        if job_dir.is_dir() and job_dir.name.isdigit():
            result = job_dir / "result.json"
            results[int(job_dir.name)] = json.loads(result.read_text()) if result.is_file() else None
    return results


def test_local_sweep_survives_failing_jobs(tmp_path: Path) -> None:
    """3 x values x fail=false,true on a local 2-CPU Ray: the 3 good jobs write, the 3 bad ones fail alone."""
    ray_tmp = _short_tmp("local")
    sweep_dir = tmp_path / "sweep"
    try:
        proc = _run_sweep(
            [
                "hydra.launcher.num_cpus=2",
                f"hydra.launcher.temp_dir={ray_tmp}",
                f"hydra.sweep.dir={sweep_dir}",
                "x=1,2,3",
                "fail=false,true",
            ],
            cwd=tmp_path,
        )
        # Hydra's sweeper re-raises the first failure, but only once the whole batch has run.
        assert proc.returncode != 0, proc.stdout + proc.stderr
        assert "JobFailedOnPurposeError: job x=1 asked to fail" in proc.stderr
        results = _job_results(sweep_dir)
        # The sweep order is x-major: job 2k is x=k+1 with fail=false, job 2k+1 the same x failing.
        assert sorted(results) == list(range(6))
        for num, result in results.items():
            if num % 2 == 1:
                assert result is None
            else:
                assert result is not None
                assert (result["x"], result["fail"], result["job_num"]) == (num // 2 + 1, False, num)
                assert result["omp_num_threads"] == "1"  # runtime_env_vars reached the worker
        assert (sweep_dir / "1" / "sweep_app.log").read_text().count("asked to fail") >= 1
        # The launcher started this Ray, so it stopped it too.
        deadline = time.monotonic() + 10.0
        while _pids_using(ray_tmp) and time.monotonic() < deadline:
            time.sleep(0.5)
        assert _pids_using(ray_tmp) == []
    finally:
        _kill_leftovers(ray_tmp)
        shutil.rmtree(ray_tmp, ignore_errors=True)


@pytest.fixture
def running_ray() -> Iterator[None]:
    """A local 2-CPU Ray started by the test itself, so the launcher must reuse it and leave it running."""
    from bnash.runtime.ray_session import start_local_ray

    ray_tmp = _short_tmp("inproc")
    session = start_local_ray(2, str(ray_tmp), log_to_driver=False)
    try:
        yield
    finally:
        session.stop()
        _kill_leftovers(ray_tmp)
        shutil.rmtree(ray_tmp, ignore_errors=True)


def test_launch_returns_job_returns_in_order(running_ray: None, tmp_path: Path) -> None:
    """launch() on an already running Ray: JobReturns in sweep order, a raise and a dead worker FAILED alone,
    a job whose first worker died re-run as attempt 2."""
    import ray
    from hydra import initialize_config_dir
    from hydra._internal.callbacks import Callbacks
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from hydra.core.plugins import Plugins
    from hydra.core.utils import JobStatus
    from hydra.types import HydraContext, RunMode
    from ray import cloudpickle

    sys.path.insert(0, str(HERE))
    try:
        import sweep_app
    finally:
        sys.path.remove(str(HERE))
    # The workers cannot import this test-only module: ship the task function by value.
    cloudpickle.register_pickle_by_value(sweep_app)
    try:
        with initialize_config_dir(config_dir=str(HERE / "sweep_conf"), version_base="1.3", job_name="sweep_app"):
            hydra = GlobalHydra.instance().hydra
            assert hydra is not None
            overrides = ["hydra/launcher=bnash_ray", "hydra.launcher.max_concurrent=1", "hydra.launcher.max_retries=1",
                         f"hydra.sweep.dir={tmp_path}"]
            cfg = hydra.compose_config("sweep", overrides, run_mode=RunMode.MULTIRUN, with_log_configuration=False)
            HydraConfig.instance().set_config(cfg)
            context = HydraContext(config_loader=hydra.config_loader, callbacks=Callbacks(cfg))
            launcher = Plugins.instance().instantiate_launcher(hydra_context=context, task_function=sweep_app.run, config=cfg)
            jobs = [["x=1"], ["x=2", "fail=true"], ["x=3", "crash=true"], ["x=4", "crash_first=true"]]
            returns = launcher.launch(jobs, initial_job_idx=10)
    finally:
        cloudpickle.unregister_pickle_by_value(sweep_app)

    assert ray.is_initialized()  # the launcher did not start this Ray, so it left it running
    assert [r.overrides for r in returns] == jobs
    assert [r.status for r in returns] == [JobStatus.COMPLETED, JobStatus.FAILED, JobStatus.FAILED, JobStatus.COMPLETED]
    assert [returns[0].return_value, returns[3].return_value] == [10, 40]
    assert type(returns[1]._return_value).__name__ == "JobFailedOnPurposeError"
    assert isinstance(returns[2]._return_value, ray.exceptions.RayError)  # the task's process died
    # A failed job keeps its config, for its report; a completed one's is dropped, to spare the driver's memory.
    assert [r.hydra_cfg.hydra.job.num for r in returns if r.hydra_cfg is not None] == [11, 12]
    assert sorted(int(p.parent.name) for p in tmp_path.glob("*/result.json")) == [10, 13]
    attempts = {int(p.parent.name): json.loads(p.read_text())["attempt"] for p in tmp_path.glob("*/result.json")}
    assert attempts == {10: "1", 13: "2"}
    timings = json.loads((tmp_path / "launcher_timings.json").read_text())["jobs"]
    assert [t["attempts"] for t in timings] == [1, 1, 2, 2]  # the crash: its one re-run, then FAILED


class _RayNode:
    """One ``ray start --block`` in its own process group: stopping the group stops exactly this node."""

    def __init__(self, args: list[str], log_path: Path) -> None:
        self.log_path = log_path
        with open(log_path, "w") as log:
            self.proc = subprocess.Popen(
                [str(RAY_CLI), "start", "--block", *args],
                stdout=log,
                stderr=subprocess.STDOUT,
                env=_env(),
                start_new_session=True,
            )

    def wait_started(self) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S
        while "Ray runtime started" not in self.log_path.read_text():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"ray start did not come up:\n{self.log_path.read_text()[-3000:]}")
            time.sleep(0.5)

    def stop(self, grace_s: float = 5.0) -> None:
        """SIGTERM the node's process group, then SIGKILL what is left after grace_s (the head drains for 30 s)."""
        pgid = self.proc.pid
        for sig in (signal.SIGTERM, signal.SIGKILL):
            if not _group_members(pgid):
                break
            os.killpg(pgid, sig)
            deadline = time.monotonic() + grace_s
            while _group_members(pgid) and time.monotonic() < deadline:
                self.proc.poll()  # reap the leader, whose zombie would otherwise stay in the group
                time.sleep(0.25)
        self.proc.wait(timeout=grace_s)


@pytest.fixture
def two_node_cluster() -> Iterator[str]:
    """A head and a worker node on this machine, 1 CPU each; yields the head's address."""
    ray_tmp = _short_tmp("cluster")
    port = _free_port()
    address = f"127.0.0.1:{port}"
    common = ["--num-cpus=1", f"--temp-dir={ray_tmp}", "--disable-usage-stats"]
    nodes: list[_RayNode] = []
    try:
        # Each node's dashboard agent gets a free port: the default (52365) may belong to another Ray.
        head = _RayNode(
            ["--head", f"--port={port}", "--include-dashboard=false", f"--dashboard-agent-listen-port={_free_port()}", *common],
            ray_tmp / "head.log",
        )
        nodes.append(head)
        head.wait_started()
        worker = _RayNode(
            [f"--address={address}", f"--dashboard-agent-listen-port={_free_port()}", *common], ray_tmp / "worker.log"
        )
        nodes.append(worker)
        worker.wait_started()
        yield address
    finally:
        for node in reversed(nodes):
            node.stop()
        leftovers = _kill_leftovers(ray_tmp)
        shutil.rmtree(ray_tmp, ignore_errors=True)
        assert leftovers == [], f"Ray processes of {ray_tmp} still running: {leftovers}"


def test_sweep_on_two_node_cluster(two_node_cluster: str, tmp_path: Path) -> None:
    """hydra.launcher.address: 4 one-second jobs on two 1-CPU nodes all run, and both nodes take some."""
    sweep_dir = tmp_path / "sweep"
    proc = _run_sweep(
        [f"hydra.launcher.address={two_node_cluster}", f"hydra.sweep.dir={sweep_dir}", "x=1,2,3,4", "sleep_s=1"], cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    results = _job_results(sweep_dir)
    assert sorted(results) == [0, 1, 2, 3]
    assert all(r is not None for r in results.values())
    assert [results[n]["x"] for n in range(4)] == [1, 2, 3, 4]  # type: ignore[index]
    assert len({r["node_id"] for r in results.values() if r is not None}) == 2
