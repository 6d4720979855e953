"""Past one machine: a 3-node Ray cluster with token authentication, each worker in its own network
and mount namespaces (the checkout hidden from it), logging to a real PostgreSQL-backed MLflow
server with basic auth; a worker node killed mid-sweep (:mod:`bnash.runtime.netns_cluster`).

Needs root and ``ip netns``, as CI has; elsewhere the module is skipped, saying why.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest

from bnash.runtime.netns_cluster import NetnsCluster, netns_available
from bnash.runtime.tracking_server import PASSWORD_ENV, USERNAME_ENV, TrackingServer

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
BNASH = Path(sys.executable).with_name("bnash")
WHY_NOT = netns_available()
if WHY_NOT is not None:
    pytest.skip(f"network namespaces unavailable here ({WHY_NOT})", allow_module_level=True)

USER, PASSWORD = "bnash-test", "pw-" + secrets.token_hex(12)  # made here, never in a file in git


class Setup:
    def __init__(self, cluster: NetnsCluster, url: str) -> None:
        self.cluster, self.url = cluster, url

    def env(self, **changes: str | None) -> dict[str, str]:
        """A driver's environment: the cluster's token and the tracking account, unless changed."""
        env = {k: v for k, v in os.environ.items() if not k.startswith(("RAY_", "MLFLOW_"))}
        env |= {"RAY_AUTH_TOKEN_PATH": str(self.cluster.token_file), USERNAME_ENV: USER, PASSWORD_ENV: PASSWORD,
                "RAY_USAGE_STATS_ENABLED": "0", "PYTHONUNBUFFERED": "1"}
        for key, value in changes.items():
            if value is None:
                env.pop(key, None)
            else:
                env[key] = value
        return env

    def in_head(self, command: list[str], env: dict[str, str], timeout_s: float) -> subprocess.CompletedProcess[str]:
        """Run ``command`` as a driver in the head's namespace, from the checkout (the driver's machine)."""
        return subprocess.run(self.cluster.in_netns(self.cluster.head, command), env=env, cwd=REPO,
                              capture_output=True, text=True, timeout=timeout_s)

    def api(self, path: str, body: dict | None = None) -> dict:
        """One call of MLflow's REST API with the test's account, from this machine's namespace."""
        request = urllib.request.Request(f"{self.url}/api/2.0/mlflow/{path}",
                                         data=None if body is None else json.dumps(body).encode(),
                                         headers={"Content-Type": "application/json"})
        request.add_header("Authorization", "Basic " + base64.b64encode(f"{USER}:{PASSWORD}".encode()).decode())
        with urllib.request.urlopen(request, timeout=60) as response:
            return json.loads(response.read())

    def runs(self, experiment: str, filter_string: str = "") -> list[dict]:
        found = self.api(f"experiments/get-by-name?experiment_name={experiment}")
        body = {"experiment_ids": [found["experiment"]["experiment_id"]], "filter": filter_string,
                "max_results": 1000}
        return self.api("runs/search", body).get("runs", [])


@pytest.fixture(scope="module")
def setup() -> Iterator[Setup]:
    base = Path("/tmp") / f"bnso_{secrets.token_hex(3)}"  # short (Ray's socket paths), and open to PostgreSQL's user
    cluster = NetnsCluster(workers=2, base_dir=base, head_cpus=0, worker_cpus=1)
    os.environ[USERNAME_ENV], os.environ[PASSWORD_ENV] = USER, PASSWORD  # for the server's start only
    server = TrackingServer(base / "tracking", host=cluster.head.ip, port=5000,
                            netns=cluster.head.netns)
    try:
        with cluster:
            url = server.start()
            os.environ.pop(USERNAME_ENV), os.environ.pop(PASSWORD_ENV)
            yield Setup(cluster, url)
    finally:
        os.environ.pop(USERNAME_ENV, None), os.environ.pop(PASSWORD_ENV, None)
        server.stop()
        shutil.rmtree(base, ignore_errors=True)


def _sweep_args(setup: Setup, sweep_dir: Path, jobs: str) -> list[str]:
    return [str(BNASH), "evaluate", "--multirun", "+sweep=smoke", f"hydra.launcher.address={setup.cluster.address}",
            "hydra.launcher.num_cpus_per_job=1", f"hydra.sweep.dir={sweep_dir}", f"tracking.root={setup.url}",
            "tracking.experiment=scale-out", "agent.kind=policy", "partner.policy=stay", f"agent.policy={jobs}",
            "seeds=[0],[1]", "episodes_per_seed=10", "env.horizon_steps=400"]


def test_token_file_is_private(setup: Setup) -> None:
    assert setup.cluster.token_file.stat().st_mode & 0o777 == 0o600


def test_driver_without_the_token_is_refused(setup: Setup, tmp_path: Path) -> None:
    """No token, then a wrong one: the sweep ends in one line naming where the token is expected."""
    wrong = tmp_path / "wrong_token"
    wrong.write_text("0" * 64)
    wrong.chmod(0o600)
    for token_path in (str(tmp_path / "missing"), str(wrong)):
        done = setup.in_head(_sweep_args(setup, tmp_path / "sweep", "random"), setup.env(RAY_AUTH_TOKEN_PATH=token_path),
                             timeout_s=180)
        assert done.returncode != 0
        last = done.stderr.strip().splitlines()[-1]
        assert "Ray" in last and token_path in last, done.stderr[-2000:]
        assert ("does not match" in last) == (token_path == str(wrong)), last


def test_node_with_a_wrong_token_cannot_join(setup: Setup, tmp_path: Path) -> None:
    wrong = tmp_path / "wrong_token"
    wrong.write_text("1" * 64)
    wrong.chmod(0o600)
    env = setup.env(RAY_AUTH_TOKEN_PATH=str(wrong), NUM_CPUS="1", RAY_TEMP_DIR=str(tmp_path / "ray"),
                    RAY=str(Path(sys.executable).with_name("ray")))
    worker = setup.cluster.nodes[1]  # its namespace; a second raylet there uses other ports
    env |= {"NODE_MANAGER_PORT": "7380", "OBJECT_MANAGER_PORT": "7381", "RUNTIME_ENV_AGENT_PORT": "7382",
            "DASHBOARD_AGENT_GRPC_PORT": "7383", "DASHBOARD_AGENT_LISTEN_PORT": "7384", "METRICS_EXPORT_PORT": "7385",
            "MIN_WORKER_PORT": "11002", "MAX_WORKER_PORT": "11099"}
    done = subprocess.run(setup.cluster.in_netns(worker, [str(REPO / "launchers/cluster/start_worker.sh"),
                                                          setup.cluster.address]),
                          env=env, capture_output=True, text=True, timeout=180)
    assert done.returncode != 0
    assert "refused this node's Ray token" in done.stderr
    assert setup.cluster.alive_nodes() == len(setup.cluster.nodes)


def test_tracking_server_refuses_a_client_without_credentials(setup: Setup, tmp_path: Path) -> None:
    command = [str(BNASH), "evaluate", "agent.kind=policy", "agent.policy=random", "partner.policy=stay", "seeds=[0]",
               "episodes_per_seed=2", "env.horizon_steps=20", f"tracking.root={setup.url}", f"output_dir={tmp_path}"]
    wrong = "wrong-" + secrets.token_hex(8)
    for env, expected in ((setup.env(**{PASSWORD_ENV: wrong}), "refused the credentials"),
                          (setup.env(**{USERNAME_ENV: None, PASSWORD_ENV: None}), "asks for credentials")):
        done = subprocess.run(command, env=env, cwd=tmp_path, capture_output=True, text=True, timeout=180)
        assert done.returncode != 0
        last = done.stderr.strip().splitlines()[-1]
        assert expected in last and setup.url in last, last
        assert wrong not in done.stdout + done.stderr  # the password is never printed


def test_sweep_survives_a_lost_node(setup: Setup, tmp_path: Path) -> None:
    """6 jobs on 2 worker nodes, one node's raylet SIGKILLed while both hold a job: every job ends
    FINISHED exactly once, under one parent run, none left RUNNING; the workers see none of the
    checkout, so the jobs ran on shipped code, models and data."""
    jobs = "ppo_sp,ppo_noop0.5,ppo_noop0.75"
    # The partner holds every job before its first move while the file exists, so that both nodes
    # are surely busy when one is killed (free cores run these jobs in a second or two). Its module
    # ships from the driver's PYTHONPATH, as a user's plug-in does.
    hold = tmp_path / "hold"
    hold.touch()
    args = [*_sweep_args(setup, tmp_path / "sweep", jobs), "partner._target_=user_partner.Holding",
            f"+partner.params.hold={hold}", "+partner.params.block=true"]
    driver = subprocess.Popen(setup.cluster.in_netns(setup.cluster.head, args), env=setup.env(PYTHONPATH=str(HERE)),
                              cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    killed = None
    deadline = time.monotonic() + 600
    try:
        while killed is None and time.monotonic() < deadline and driver.poll() is None:
            time.sleep(1.0)
            try:
                statuses = [r["info"]["status"] for r in setup.runs("scale-out", "tags.kind = 'evaluate'")]
            except OSError:
                continue  # the experiment does not exist yet
            # Both worker nodes busy (the head takes no jobs): the one killed has a job in flight.
            if statuses.count("RUNNING") == 2:
                killed = setup.cluster.kill_node(setup.cluster.nodes[2])
                hold.unlink()  # the other jobs may go on
        output, _ = driver.communicate(timeout=max(deadline - time.monotonic(), 1))
    finally:
        if driver.poll() is None:
            driver.kill()
    assert killed is not None, f"the sweep ended before a node could be killed mid-way:\n{output[-3000:]}"
    assert driver.returncode == 0, output[-4000:]
    parents = setup.runs("scale-out", "tags.kind = 'sweep'")
    assert len(parents) == 1 and parents[0]["info"]["status"] == "FINISHED"
    children = setup.runs("scale-out", f"tags.`mlflow.parentRunId` = '{parents[0]['info']['run_id']}'")
    keys = [next(t["value"] for t in r["data"]["tags"] if t["key"] == "sweep_job_key") for r in children]
    assert len(keys) == 6 and len(set(keys)) == 6, keys  # every job once: no duplicate, none lost
    assert {r["info"]["status"] for r in children} == {"FINISHED"}
    # The launcher ran the job that was in flight on the killed node again, on the other node, where
    # it continued the run its first attempt had opened (attempt 2): the job has one run.
    assert "was lost" in output, output[-3000:]
    attempts = [_tag(r, "bnash.attempt", "1") for r in children]
    assert "2" in attempts, (attempts, output[-3000:])
    # Each with its config, the re-run one too: its first attempt died holding its params back for
    # the metrics it never logged (params_with_metrics).
    for r in children:
        params = {p["key"] for p in r["data"].get("params", [])}
        assert {"config.seeds", "agent", "partner"} <= params, (_tag(r, "bnash.attempt"), sorted(params)[:10])


def _tag(run: dict, key: str, default: str | None = None) -> str | None:
    return next((t["value"] for t in run["data"].get("tags", []) if t["key"] == key), default)


# PPO_SP in 60 short iterations of 1,200 env steps (3 games x 400), a checkpoint after each.
TRAIN_ITERATIONS, TRAIN_BATCH = 60, 1200
TRAINING = [f"train.total_env_steps={TRAIN_ITERATIONS * TRAIN_BATCH}", f"train.train_batch_size={TRAIN_BATCH}",
            "train.minibatch_size=600", "train.num_epochs=1", "train.num_envs_per_env_runner=3",
            "checkpoint_every_iterations=1", "eval_episodes=1"]


def _output_within(driver: subprocess.Popen[str], deadline: float) -> str:
    """The driver's output once it ends; a test failure with its last lines if it outlives ``deadline``."""
    try:
        return driver.communicate(timeout=max(deadline - time.monotonic(), 1))[0]
    except subprocess.TimeoutExpired:
        driver.kill()
        pytest.fail(f"the driver did not end in time:\n{driver.communicate()[0][-4000:]}")


def test_training_job_resumes_on_another_node(setup: Setup, tmp_path: Path) -> None:
    """A training job of a sweep whose node is killed once it has shared a checkpoint: the launcher
    runs it again on the other node, which fetches the signed checkpoint from the tracking server
    and resumes the same MLflow run. The run ends FINISHED, the job's only one, every iteration
    logged once and the last one reached."""
    setup.cluster.revive_workers()  # both workers: the one the job is not killed on runs it again
    experiment = "scale-out-train"
    args = [str(BNASH), "train", "sp", "+sweep=train", f"hydra.launcher.address={setup.cluster.address}",
            "hydra.launcher.num_cpus_per_job=1", f"hydra.sweep.dir={tmp_path / 'sweep'}", f"tracking.root={setup.url}",
            f"tracking.experiment={experiment}", "seed=0", *TRAINING]
    driver = subprocess.Popen(setup.cluster.in_netns(setup.cluster.head, args), env=setup.env(), cwd=REPO,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    killed_at = None
    deadline = time.monotonic() + 600
    try:
        while killed_at is None and time.monotonic() < deadline and driver.poll() is None:
            time.sleep(0.5)
            try:
                runs = setup.runs(experiment, "tags.kind = 'ppo_sp' and attributes.status = 'RUNNING'")
            except OSError:
                continue  # the experiment does not exist yet
            shared = [r for r in runs if _tag(r, "bnash.checkpoint_sha256")]
            if shared:
                owner = int(_tag(shared[0], "bnash.owner_pid") or 0)
                node = next(n for n in setup.cluster.nodes if owner in setup.cluster.node_pids(n))
                setup.cluster.kill_node(node)
                killed_at = len(setup.api(f"metrics/get-history?run_id={shared[0]['info']['run_id']}"
                                          "&metric_key=train/env_steps").get("metrics", []))
        output = _output_within(driver, deadline)
    finally:
        if driver.poll() is None:
            driver.kill()
    assert killed_at is not None, f"the job ended before its node could be killed:\n{output[-3000:]}"
    assert driver.returncode == 0, output[-4000:]
    assert "resuming run" in output and "from its checkpoint in the tracking server" in output, output[-3000:]
    runs = setup.runs(experiment, "tags.kind = 'ppo_sp'")
    assert len(runs) == 1, [(r["info"]["run_id"], r["info"]["status"]) for r in runs]
    run = runs[0]
    assert run["info"]["status"] == "FINISHED" and _tag(run, "bnash.attempt") == "2"
    steps = [int(m["step"]) for m in setup.api(f"metrics/get-history?run_id={run['info']['run_id']}"
                                                "&metric_key=train/env_steps")["metrics"]]
    assert sorted(steps) == [TRAIN_BATCH * (i + 1) for i in range(TRAIN_ITERATIONS)]  # each iteration once
    assert killed_at < TRAIN_ITERATIONS  # the first attempt had not finished when its node died


def test_a_shared_checkpoint_is_restored_only_as_signed(setup: Setup, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """A checkpoint shared through the tracking server comes back byte for byte with the sweep's
    key; a manifest changed on the server, an archive swapped there, or another sweep's key are
    refused before anything is unpacked."""
    from bnash import tracking
    from bnash.config import PPOTrainConfig, TrackingConfig
    from bnash.runtime.shipping import CHECKPOINT_KEY_ENV
    from bnash.train.ppo import TrainingError
    from bnash.train.ppo.shared_checkpoint import MANIFEST, RESUME_ARTIFACT_DIR, SharedCheckpoints, fetch_checkpoint

    monkeypatch.setenv(USERNAME_ENV, USER)
    monkeypatch.setenv(PASSWORD_ENV, PASSWORD)
    monkeypatch.setenv(CHECKPOINT_KEY_ENV, secrets.token_hex(32))
    tracking.configure(setup.url)
    run_id = tracking.open_run("scale-out-checkpoints", "shared", root=setup.url)
    written = tmp_path / "written"
    (written / "checkpoint" / "learner").mkdir(parents=True)
    (written / "checkpoint" / "learner" / "state.pkl").write_bytes(secrets.token_bytes(2048))
    (written / "progress.json").write_text(json.dumps({"iteration": 3, "mlflow_run_id": run_id}))
    SharedCheckpoints(run_id, bytes.fromhex(os.environ[CHECKPOINT_KEY_ENV]))(written)

    def fetched(name: str) -> Path:
        cfg = PPOTrainConfig(run_dir=str(tmp_path / name), tracking=TrackingConfig(root=setup.url))
        assert fetch_checkpoint(cfg, run_id)
        return Path(cfg.run_dir)

    restored = fetched("restored")
    assert (restored / "checkpoint/learner/state.pkl").read_bytes() == (
        written / "checkpoint/learner/state.pkl").read_bytes()
    assert json.loads((restored / "progress.json").read_text())["iteration"] == 3

    with monkeypatch.context() as other:
        other.setenv(CHECKPOINT_KEY_ENV, secrets.token_hex(32))
        with pytest.raises(TrainingError, match="not signed with this sweep's checkpoint key"):
            fetched("other_key")
    # The server's side of things changed by someone without the key: the manifest, then the archive.
    found = tracking.download_artifact(run_id, f"{RESUME_ARTIFACT_DIR}/{MANIFEST}", tmp_path / "download")
    assert found is not None
    manifest = json.loads(found.read_text())
    changed = tmp_path / "changed" / MANIFEST
    changed.parent.mkdir()
    changed.write_text(json.dumps(manifest | {"progress": manifest["progress"] | {"iteration": 99}}))
    tracking.log_artifact(run_id, changed, RESUME_ARTIFACT_DIR)
    with pytest.raises(TrainingError, match="not signed"):
        fetched("changed_manifest")
    tracking.log_artifact(run_id, found, RESUME_ARTIFACT_DIR)  # the signed manifest back ...
    swapped = tmp_path / "swapped" / manifest["archive"]
    swapped.parent.mkdir()
    swapped.write_bytes(secrets.token_bytes(512))
    tracking.log_artifact(run_id, swapped, RESUME_ARTIFACT_DIR)  # ... with another archive in its slot
    with pytest.raises(TrainingError, match="not the one its signed manifest names"):
        fetched("swapped_archive")
    assert not (tmp_path / "swapped_archive" / "checkpoint").exists()
    tracking.close_run(run_id)


def test_a_node_of_another_bnash_version_is_refused(setup: Setup, tmp_path: Path) -> None:
    """A node whose installed bnash is another version (its metadata first on the node's path):
    the sweep stops before any job, naming the node and both versions."""
    from bnash.runtime.shipping import node_versions

    other = tmp_path / "other_install"
    (other / "bnash-0.0.1.dist-info").mkdir(parents=True)
    (other / "bnash-0.0.1.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: bnash\nVersion: 0.0.1\n")
    temp = Path("/tmp") / f"bnso_v{secrets.token_hex(2)}"  # short: Ray's socket paths
    env = setup.env(NUM_CPUS="1", RAY_TEMP_DIR=str(temp), RAY=str(Path(sys.executable).with_name("ray")),
                    PYTHONPATH=str(other), NODE_IP=setup.cluster.nodes[1].ip)
    env |= {"NODE_MANAGER_PORT": "7390", "OBJECT_MANAGER_PORT": "7391", "RUNTIME_ENV_AGENT_PORT": "7392",
            "DASHBOARD_AGENT_GRPC_PORT": "7393", "DASHBOARD_AGENT_LISTEN_PORT": "7394", "METRICS_EXPORT_PORT": "7395",
            "MIN_WORKER_PORT": "11102", "MAX_WORKER_PORT": "11199"}
    node = setup.cluster.nodes[1]
    joined = subprocess.run(setup.cluster.in_netns(node, [str(REPO / "launchers/cluster/start_worker.sh"),
                                                          setup.cluster.address]),
                            env=env, capture_output=True, text=True, timeout=180)
    assert joined.returncode == 0, joined.stderr[-2000:]
    before = len(setup.runs("scale-out", "tags.kind = 'evaluate'"))
    try:
        done = setup.in_head(_sweep_args(setup, tmp_path / "sweep", "random"), setup.env(), timeout_s=600)
        assert done.returncode != 0
        last = done.stderr.strip().splitlines()[-1]
        assert "bnash 0.0.1" in last and f"bnash {node_versions()['bnash']}" in last and node.ip in last, last
        assert len(setup.runs("scale-out", "tags.kind = 'evaluate'")) == before  # no job ran
    finally:
        for pid in setup.cluster.pids_under(temp):
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        shutil.rmtree(temp, ignore_errors=True)
