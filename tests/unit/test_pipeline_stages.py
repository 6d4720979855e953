"""Which stages a pipeline runs, and with what, given the models already written."""

from __future__ import annotations

from pathlib import Path

from bnash.config import PipelineConfig
from bnash.pipeline import stage_configs, stages_to_run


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
