"""The tracking module: runs end FINISHED, or FAILED when the body raises or the job is killed."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from bnash import tracking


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


def test_flatten_names_nested_params() -> None:
    assert tracking.flatten({"agent": {"bayes_nash": {"k": 4}}, "seeds": [0, 1]}) == {
        "agent.bayes_nash.k": "4",
        "seeds": "[0, 1]",
    }
