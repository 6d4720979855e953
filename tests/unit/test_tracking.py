"""The tracking module: runs end FINISHED, or FAILED when the body raises or the job is killed."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from bnash import tracking
from bnash.runtime import ownership


def test_runs_end_finished_or_failed(tmp_path: Path) -> None:
    root = tmp_path / "mlruns"
    before = signal.getsignal(signal.SIGTERM)
    with tracking.run("t", "ok", params={"a": {"b": 1}}, root=root) as ok_id:
        tracking.log_metrics(ok_id, {"train/x": 1.0, "train/nan": float("nan")}, step=3)
    with pytest.raises(RuntimeError), tracking.run("t", "boom", root=root) as boom_id:
        raise RuntimeError("boom")
    with pytest.raises(Exception, match="terminated by signal"), tracking.run("t", "killed", root=root) as killed_id:
        os.kill(os.getpid(), signal.SIGTERM)
    ok, boom, killed = (tracking.get_run(i) for i in (ok_id, boom_id, killed_id))
    assert ok.info.status == "FINISHED" and ok.data.params["a.b"] == "1"
    assert ok.data.metrics == {"train/x": 1.0} and "git_commit" in ok.data.tags
    assert boom.info.status == "FAILED" and killed.info.status == "FAILED"
    assert (root / "mlflow.db").is_file()
    assert signal.getsignal(signal.SIGTERM) is before  # the handler is restored after each run


def test_params_with_metrics_ride_in_the_first_metrics_batch_or_go_as_the_run_ends(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = tmp_path / "mlruns"
    params = {"config": {f"p{i}": i for i in range(150)}}  # more than one batch holds
    batches: list[tuple[int, int]] = []
    log_batch = MlflowClient.log_batch

    def counted(self: MlflowClient, run_id: str, metrics: list = (), params: list = (), **kw: object) -> None:
        batches.append((len(params), len(metrics)))
        log_batch(self, run_id, metrics=list(metrics), params=list(params), **kw)

    monkeypatch.setattr(MlflowClient, "log_batch", counted)
    with tracking.run("t", "with", params=params, root=root, params_with_metrics=True) as with_id:
        assert batches == [] and tracking.get_run(with_id).data.params == {}  # nothing sent yet
        tracking.log_metrics(with_id, {"eval/x": 2.0}, step=0)
    assert batches == [(100, 1), (50, 0)]  # the metric went with the first 100 params
    batches.clear()
    with pytest.raises(RuntimeError), tracking.run("t", "none", params=params, root=root,
                                                   params_with_metrics=True) as failed_id:
        raise RuntimeError("before any metric")
    assert batches == [(100, 0), (50, 0)]
    for run_id in (with_id, failed_id):
        assert tracking.get_run(run_id).data.params["config.p149"] == "149"
    assert tracking.get_run(with_id).data.metrics == {"eval/x": 2.0}
    assert tracking.get_run(failed_id).info.status == "FAILED"


def test_a_resumed_run_sends_the_params_its_dead_attempt_held_back(tmp_path: Path) -> None:
    root = tmp_path / "mlruns"
    params = {"config": {"k": 4, "seeds": [0, 1]}}
    first = tracking.open_run("t", "job", params=params, root=root, params_with_metrics=True)
    tracking._pending_params.clear()  # the first attempt's process died here: its params went with it
    assert tracking.get_run(first).data.params == {}
    with tracking.run("t", "job", params=params, root=root, resume_run_id=first, params_with_metrics=True) as again:
        tracking.log_metrics(again, {"eval/x": 1.0}, step=0)
    run = tracking.get_run(first)
    assert again == first and run.info.status == "FINISHED"
    assert run.data.params == {"config.k": "4", "config.seeds": "[0, 1]"} and run.data.metrics == {"eval/x": 1.0}


def test_flatten_names_nested_params() -> None:
    assert tracking.flatten({"agent": {"bayes_nash": {"k": 4}}, "seeds": [0, 1]}) == {
        "agent.bayes_nash.k": "4",
        "seeds": "[0, 1]",
    }


def test_heal_ends_only_the_runs_whose_owner_on_this_host_is_gone(tmp_path: Path) -> None:
    root = tmp_path / "mlruns"
    dead = subprocess.Popen(["true"])
    dead.wait()  # its pid names no process any more
    mine = ownership.owner_tags()
    gone = {**mine, ownership.OWNER_PID_TAG: str(dead.pid)}
    reused = {**mine, ownership.OWNER_ID_TAG: mine[ownership.OWNER_ID_TAG] + "0"}  # a live pid, another process
    elsewhere = {**gone, ownership.OWNER_HOST_TAG: "another-host"}
    ids = {}
    for name, tags in {"alive": mine, "gone": gone, "reused": reused, "elsewhere": elsewhere, "legacy": {}}.items():
        ids[name] = tracking.open_run("t", name, root=root)
        client = MlflowClient(tracking.tracking_uri(root))
        for key in (ownership.OWNER_HOST_TAG, ownership.OWNER_PID_TAG, ownership.OWNER_ID_TAG):
            if key in tags:
                client.set_tag(ids[name], key, tags[key])
            else:
                client.delete_tag(ids[name], key)
    assert sorted(tracking.heal(root)) == sorted([ids["gone"], ids["reused"]])
    status = {name: tracking.get_run(i).info.status for name, i in ids.items()}
    assert status == {"alive": "RUNNING", "gone": "KILLED", "reused": "KILLED", "elsewhere": "RUNNING", "legacy": "RUNNING"}
    assert f"pid {dead.pid} on" in tracking.get_run(ids["gone"]).data.tags[tracking.HEALED_TAG]
    assert tracking.heal(root) == []  # nothing left to heal


def test_a_failed_run_says_why(tmp_path: Path) -> None:
    with pytest.raises(ValueError), tracking.run("t", "boom", root=tmp_path / "mlruns") as run_id:
        raise ValueError("bad value 3")
    assert tracking.get_run(run_id).data.tags[tracking.END_REASON_TAG] == "ValueError: bad value 3"


def test_experiments_are_tagged_to_open_on_their_runs(tmp_path: Path) -> None:
    import mlflow

    root = tmp_path / "mlruns"
    tracking.experiment_id("bnash-test", root=root)
    client = mlflow.MlflowClient(tracking.tracking_uri(root))
    exp = client.get_experiment_by_name("bnash-test")
    assert exp.tags["mlflow.experimentKind"] == "custom_model_development"
    client.set_experiment_tag(exp.experiment_id, "mlflow.experimentKind", "genai_development")  # an old experiment
    tracking.experiment_id("bnash-test", root=root)
    assert client.get_experiment_by_name("bnash-test").tags["mlflow.experimentKind"] == "custom_model_development"


def test_first_use_of_a_fresh_store_by_processes_at_the_same_instant(tmp_path: Path) -> None:
    """Without the lock, two processes that create the tables at once collide ("duplicate column
    name", "table ... already exists": one of two failed in every try); with it, both log."""
    import sys
    import time

    start = time.time() + 5  # after both have imported mlflow
    code = ("import sys, time\nfrom bnash import tracking\nwhile time.time() < float(sys.argv[2]): time.sleep(0.001)\n"
            "tracking.open_run('t', 'x', root=sys.argv[1])\n")
    procs = [subprocess.Popen([sys.executable, "-c", code, str(tmp_path / "mlruns"), str(start)],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for _ in range(2)]
    outputs = [p.communicate(timeout=120)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], "\n".join(o[-1500:] for o in outputs)
    client = MlflowClient(tracking.tracking_uri(tmp_path / "mlruns"))
    experiment = client.get_experiment_by_name("t")
    assert experiment is not None and len(client.search_runs([experiment.experiment_id])) == 2


@pytest.mark.parametrize("root", ["postgresql://bob:hunter2@db/mlflow", "postgresql+psycopg2://bob:hunter2@db/mlflow",
                                  "sqlite:///tmp/mlflow.db"])
def test_a_database_uri_is_refused_naming_the_server_to_start(root: str) -> None:
    with pytest.raises(tracking.TrackingError) as refused:
        tracking.check_root(root)
    message = str(refused.value)
    assert "bnash tracking serve" in message and "hunter2" not in message and "\n" not in message


def test_a_sweep_job_finds_its_earlier_attempt(tmp_path: Path) -> None:
    """A job re-run under the same parent finds the run its first attempt opened; another parent's
    run of the same job is not it."""
    from bnash import sweeps

    parent = tracking.open_run("e", "sweep/x", root=tmp_path)
    other_parent = tracking.open_run("e", "sweep/y", root=tmp_path)
    key = "agent.policy=random,seeds=[0]"
    assert sweeps.job_run("e", parent, key, str(tmp_path)) is None
    tracking.open_run("e", "job", tags=sweeps.job_tags(key), root=tmp_path, parent_run_id=other_parent)
    assert sweeps.job_run("e", parent, key, str(tmp_path)) is None
    first = tracking.open_run("e", "job", tags=sweeps.job_tags(key), root=tmp_path, parent_run_id=parent)
    found = sweeps.job_run("e", parent, key, str(tmp_path))
    assert found is not None and found.run_id == first and found.status == "RUNNING"
    tracking.close_run(first)
    found = sweeps.job_run("e", parent, key, str(tmp_path))
    assert found is not None and found.status == "FINISHED"
