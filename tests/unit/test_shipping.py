"""What ships with a cluster job (bnash.runtime.shipping): the runtime_env, the human data, the versions."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from bnash.runtime.shipping import (
    BNASH_PACKAGE,
    DataBundle,
    JobContext,
    ShippingError,
    check_versions,
    job_runtime_env,
    node_versions,
)
from bnash.runtime.tracking_server import Credentials, TrackingServer, TrackingServerError, mask_uri


def _cache(root: Path) -> Path:
    trials = root / "human_trials" / "v1"
    (trials / "cramped_room").mkdir(parents=True)
    (trials / "manifest.json").write_text(json.dumps({"format": "bnash-human-trials"}))
    (trials / "cramped_room" / "train.npz").write_bytes(b"arrays")
    (trials / "cramped_room" / "notes.txt").write_text("not part of the cache")
    return root


def test_data_bundle_round_trip(tmp_path: Path) -> None:
    bundle = DataBundle.pack(_cache(tmp_path / "data"))
    assert bundle is not None and bundle.sha256 == hashlib.sha256(bundle.archive).hexdigest()
    target = bundle.unpack(tmp_path / "node")
    assert (target / "human_trials/v1/cramped_room/train.npz").read_bytes() == b"arrays"
    assert not (target / "human_trials/v1/cramped_room/notes.txt").exists()  # only the manifest and arrays travel
    assert bundle.unpack(tmp_path / "node") == target  # once per node


def test_data_bundle_refuses_a_changed_archive(tmp_path: Path) -> None:
    bundle = DataBundle.pack(_cache(tmp_path / "data"))
    assert bundle is not None
    tampered = DataBundle(bundle.archive + b"x", bundle.sha256)
    with pytest.raises(ShippingError, match="sha256"):
        tampered.unpack(tmp_path / "node")


def test_no_cache_no_bundle(tmp_path: Path) -> None:
    assert DataBundle.pack(tmp_path) is None


def test_job_context_never_shows_its_secrets() -> None:
    context = JobContext(secrets={"MLFLOW_TRACKING_PASSWORD": "hunter2-hunter2"})
    assert "hunter2" not in repr(context) and "MLFLOW_TRACKING_PASSWORD" in repr(context)
    assert "hunter2" not in repr(Credentials("alice", "hunter2-hunter2"))


def test_runtime_env_inside_the_working_dir(tmp_path: Path) -> None:
    plugins = tmp_path / "plugins"
    plugins.mkdir()
    env = job_runtime_env(BNASH_PACKAGE.parent, env_vars={"PYTHONPATH": "/somewhere/else", "X": "1"},
                          pythonpath=str(BNASH_PACKAGE.parent / "examples"))
    assert env["working_dir"] == str(BNASH_PACKAGE.parent)
    assert "py_modules" not in env  # bnash and the launcher are inside the working dir: no second upload
    paths = env["env_vars"]["PYTHONPATH"].split(":")
    assert paths == [".", "launchers", "examples"]  # relative: they resolve in the job's copy
    assert env["env_vars"]["X"] == "1"


def test_runtime_env_ships_what_lies_outside(tmp_path: Path) -> None:
    outside = tmp_path / "mine"
    (outside / "pkg").mkdir(parents=True)
    (outside / "pkg" / "__init__.py").write_text("")
    (outside / "cook.py").write_text("")
    (outside / "data.csv").write_text("")
    work = tmp_path / "work"
    work.mkdir()
    env = job_runtime_env(work, pythonpath=str(outside))
    shipped = set(env["py_modules"])
    assert {str(outside / "pkg"), str(outside / "cook.py"), str(BNASH_PACKAGE)} <= shipped
    assert str(outside / "data.csv") not in shipped
    assert "PYTHONPATH" not in env["env_vars"]  # an absolute path of the driver means nothing elsewhere


def test_runtime_env_names_a_missing_entry(tmp_path: Path) -> None:
    with pytest.raises(ShippingError, match="missing"):
        job_runtime_env(tmp_path, pythonpath=str(tmp_path / "missing"))
    with pytest.raises(ShippingError, match=r"gone\.py"):
        job_runtime_env(tmp_path, extra_py_modules=[str(tmp_path / "gone.py")], pythonpath="")


def test_versions_must_match() -> None:
    ours = node_versions()
    assert set(ours) == {"bnash", "ray", "python"}
    check_versions(ours, {"10.0.0.2": dict(ours)})
    with pytest.raises(ShippingError) as refused:
        check_versions(ours, {"10.0.0.2": dict(ours), "10.0.0.3": {**ours, "bnash": "0.0.1"}})
    message = str(refused.value)
    assert "10.0.0.3" in message and "bnash 0.0.1" in message and f"bnash {ours['bnash']}" in message


@pytest.mark.parametrize(("uri", "shown"), [
    ("postgresql://bob:hunter2@db:5432/mlflow", "postgresql://bob:***@db:5432/mlflow"),
    ("postgresql://bob@db/mlflow", "postgresql://bob@db/mlflow"),
    ("http://host:5000", "http://host:5000"),
])
def test_mask_uri(uri: str, shown: str) -> None:
    assert mask_uri(uri) == shown


def test_an_unknown_http_server_is_refused_before_anything_starts(tmp_path: Path) -> None:
    with pytest.raises(TrackingServerError, match="http_server 'nginx' is not one of gunicorn, uvicorn"):
        TrackingServer(tmp_path / "tracking", http_server="nginx")
    assert not (tmp_path / "tracking").exists()
