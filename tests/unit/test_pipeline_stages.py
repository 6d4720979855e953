"""Which stages a pipeline runs, and with what, given the models already written."""

from __future__ import annotations

import json
from pathlib import Path

from bnash.config import PipelineConfig
from bnash.pipeline import STAGE_TIMES, _record_stage_time, stage_configs, stages_to_run


def test_a_human_model_stage_cut_short_trains_only_the_model_still_missing(tmp_path: Path) -> None:
    cfg = PipelineConfig(models_root=str(tmp_path / "models"), run_root=str(tmp_path / "runs"))
    folder = tmp_path / "models" / "cramped_room"
    folder.mkdir(parents=True)
    (folder / "bc_s0.pt").write_bytes(b"")  # BC was written, then the stage was killed before H_proxy
    stages = stage_configs(cfg, 0)
    assert "bc" in stages_to_run(cfg, stages) and stages["bc"].which == ["h_proxy"]
    (folder / "h_proxy_s0.pt").write_bytes(b"")
    stages = stage_configs(cfg, 0)
    assert "bc" not in stages_to_run(cfg, stages)
    cfg.overwrite = True
    assert stage_configs(cfg, 0)["bc"].which == ["bc", "h_proxy"]  # overwrite retrains both


def test_a_stage_run_again_keeps_its_earlier_runs_time(tmp_path: Path) -> None:
    """A stage run a second time (members added, or resumed) adds its time; it does not replace it."""
    cfg = PipelineConfig(run_root=str(tmp_path), layout="cramped_room")
    _record_stage_time(cfg, 2, "br", 290.0, resumed=False)
    _record_stage_time(cfg, 2, "fcp", 190.0, resumed=False)
    _record_stage_time(cfg, 2, "br", 72.5, resumed=False)
    times = json.loads((tmp_path / "cramped_room" / "seed2" / STAGE_TIMES).read_text())
    assert times["br"]["seconds"] == 362.5 and [r["seconds"] for r in times["br"]["runs"]] == [290.0, 72.5]
    assert times["fcp"]["seconds"] == 190.0 and len(times["fcp"]["runs"]) == 1
