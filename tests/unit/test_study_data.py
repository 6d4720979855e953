"""A study's export (one CSV per table, every column in the data dictionary) and its analysis (paired
tests that find a known difference and none where there is none; order effects; bad input in one line),
and `bnash study analyze` end to end into a folder and MLflow."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from bnash.config import PlayerConfig
from bnash.study.analyze import StudyAnalysisError, analyze, rank_biserial
from bnash.study.export import TABLES, collect, export_command
from bnash.study.schema import (
    EndConfig,
    LikertScale,
    PracticeConfig,
    QuestionConfig,
    QuestionKind,
    StudyCommandConfig,
    StudyConfig,
)

QUESTIONS = [QuestionConfig(id="fluency", text="Fluent?", scale=LikertScale(1, 7, ["no", "yes"])),
             QuestionConfig(id="note", kind=QuestionKind.text, text="Notes?", required=False)]


def _study(conditions: int = 2) -> StudyConfig:
    agents = [PlayerConfig(name=name, policy="stay") for name in ["A", "B", "C"][:conditions]]
    return StudyConfig(name="syn", conditions=agents, rounds_per_condition=2, practice=PracticeConfig(rounds=1),
                       questions=QUESTIONS, end=EndConfig(completion_code="C"))


def _cfg(tmp_path: Path, study: StudyConfig) -> StudyCommandConfig:
    return StudyCommandConfig(study=study, study_dir=str(tmp_path / "study"), data_dir=str(tmp_path / "data"))


def _gap(gap: float) -> Callable[[int, int, np.random.Generator], float]:
    """Condition 0 scores ``gap`` more than the others, over a participant's own level, with noise."""
    levels = np.random.default_rng(7).normal(100, 30, size=64)
    return lambda p, c, rng: levels[p] + (gap if c == 0 else 0.0) + rng.normal(0, 5)


def _read(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def test_the_export_writes_every_table_with_the_columns_of_its_dictionary(tmp_path: Path, synthetic_study) -> None:
    cfg = _cfg(tmp_path, _study())
    synthetic_study(cfg.study, Path(cfg.study_dir), Path(cfg.data_dir), 4, _gap(20), unfinished=1)
    files = export_command(cfg, log=lambda _: None)
    dictionary = _read(files["data_dictionary_csv"])
    for table in TABLES:
        with files[table].open(newline="") as f:
            header = next(csv.reader(f))
        assert header == [d["column"] for d in dictionary if d["table"] == f"{table}.csv"]
        assert all(d["type"] and d["meaning"] for d in dictionary)
        assert all(f"`{column}`" in files["data_dictionary"].read_text() for column in header)
    sessions, games, answers = (_read(files[t]) for t in ("sessions", "games", "answers"))
    assert [s["finished"] for s in sessions] == ["True", "True", "True", "False"]
    assert sessions[0]["order"] == "A;B" and sessions[1]["order"] == "B;A"
    assert len(games) == 3 * 5 + 3 + 1  # three full schedules, one stopped after 3 games, one replay
    replay = [g for g in games if g["participant"] == "0" and g["round"] == "1"]
    assert [(g["ended"], g["counted"]) for g in replay] == [("disconnected", "False"), ("finished", "True")]
    assert sum(g["counted"] == "True" for g in games) == 3 * 5 + 3
    assert len(answers) == (3 * 4 + 2) * 2 and {a["kind"] for a in answers} == {"likert", "text"}
    assert any("\n" in a["value"] for a in answers)  # free text survives the CSV
    with pytest.raises(FileExistsError, match=r"sessions.csv exists .* overwrite=true replaces it"):
        export_command(cfg, log=lambda _: None)


def test_the_paired_tests_find_a_known_difference_with_its_sign(tmp_path: Path, synthetic_study) -> None:
    cfg = _cfg(tmp_path, _study())
    synthetic_study(cfg.study, Path(cfg.study_dir), Path(cfg.data_dir), 8, _gap(20))
    values, result = analyze(collect(cfg))
    assert values.returns.values.shape == (8, 2) and values.participants == list(range(8))
    test = next(r for r in result["paired_tests"] if r["measure"] == "return")
    assert (test["a"], test["b"], test["n"]) == ("A", "B", 8)
    assert test["mean_difference"] == pytest.approx(20, abs=5) and test["d_z"] > 1
    assert test["p_t"] < 0.05 and test["p_wilcoxon"] < 0.05 and test["r_rank_biserial"] == 1.0
    a, b = result["returns"]
    assert a["mean"] - b["mean"] == pytest.approx(test["mean_difference"]) and a["n"] == b["n"] == 8
    assert a["se"] == pytest.approx(np.std(values.returns.values[:, 0], ddof=1) / np.sqrt(8))
    order = result["order_effects"]
    assert order["test"] == "Wilcoxon signed-rank, position 1 vs 2" and order["n"] == 8
    assert result["participants"]["per_order_row"] == {"0": 4, "1": 4} and not result["notes"]


def test_equal_conditions_show_no_difference(tmp_path: Path, synthetic_study) -> None:
    cfg = _cfg(tmp_path, _study())
    synthetic_study(cfg.study, Path(cfg.study_dir), Path(cfg.data_dir), 8, _gap(0), seed=3)
    _, result = analyze(collect(cfg))
    test = next(r for r in result["paired_tests"] if r["measure"] == "return")
    assert test["p_t"] > 0.05 and test["p_wilcoxon"] > 0.05


def test_three_conditions_use_friedman_for_the_order(tmp_path: Path, synthetic_study) -> None:
    cfg = _cfg(tmp_path, _study(3))
    synthetic_study(cfg.study, Path(cfg.study_dir), Path(cfg.data_dir), 6, _gap(20))
    _, result = analyze(collect(cfg))
    assert [(r["a"], r["b"]) for r in result["paired_tests"] if r["measure"] == "return"] == [
        ("A", "B"), ("A", "C"), ("B", "C")]
    assert all("p_t_bh" in r for r in result["paired_tests"] if r["measure"] == "return")
    order = result["order_effects"]
    assert order["test"] == "Friedman across 3 positions" and 0 <= order["p"] <= 1 and order["df"] == 2


def test_one_condition_or_no_data_is_said_in_one_line(tmp_path: Path, synthetic_study) -> None:
    cfg = _cfg(tmp_path, _study(1))
    with pytest.raises(StudyAnalysisError, match="study 'syn' has no finished games of its conditions yet") as err:
        analyze(collect(cfg))
    assert "\n" not in str(err.value)
    synthetic_study(cfg.study, Path(cfg.study_dir), Path(cfg.data_dir), 3, _gap(0))
    _, result = analyze(collect(cfg))
    assert result["paired_tests"] == [] and result["notes"] == ["one condition: no paired test and no order effect"]
    assert result["order_effects"]["test"] == "none"


def test_the_rank_biserial_correlation_is_kerbys() -> None:
    assert rank_biserial(np.array([1.0, -2.0, 3.0, 0.0])) == pytest.approx((1 + 3 - 2) / 6)
    assert rank_biserial(np.array([2.0, 1.0])) == 1.0


@pytest.mark.slow  # MLflow's first use of a fresh store (its SQLite migrations) takes most of it
def test_bnash_study_analyze_end_to_end(tmp_path: Path, synthetic_study, capsys: pytest.CaptureFixture[str]) -> None:
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    from bnash import tracking
    from bnash.cli import CONF_DIR, main

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=CONF_DIR, version_base="1.3"):
        study = OmegaConf.to_object(compose(config_name="study")).study  # type: ignore[attr-defined]
    study_dir, data_dir, mlruns = tmp_path / "study", tmp_path / "data", tmp_path / "mlruns"
    synthetic_study(study, study_dir, data_dir, 8, _gap(20))
    args = ["study", "analyze", f"study_dir={study_dir}", f"data_dir={data_dir}", f"tracking.root={mlruns}"]
    main(args)
    printed = capsys.readouterr().out
    assert "bayes_nash − ppo_sp: +" in printed and "bnash study analyze: report in" in printed
    out = study_dir / "analysis"
    assert sorted(p.name for p in out.iterdir()) == ["analysis.json", "analysis.md", "likert.png", "returns_by_condition.png"]
    result = json.loads((out / "analysis.json").read_text())
    test = next(r for r in result["paired_tests"] if r["measure"] == "return")
    assert test["p_wilcoxon"] < 0.05 and test["mean_difference"] > 0
    assert set(result["likert"]) == {"fluency", "contribution", "trust"}
    assert "## Paired tests across participants" in (out / "analysis.md").read_text()
    tracking.configure(mlruns)
    runs = tracking.search_runs("bnash-study", root=mlruns)
    parents = [r for r in runs if r.data.tags.get("kind") == "study_analysis"]
    children = [r for r in runs if r.data.tags.get("kind") == "study_participant"]
    assert len(parents) == 1 and len(children) == 8 and all(r.info.status == "FINISHED" for r in runs)
    parent = parents[0]
    assert all(r.data.tags["mlflow.parentRunId"] == parent.info.run_id for r in children)
    assert parent.data.params["study.name"] == "example" and parent.data.metrics["study/participants"] == 8
    assert parent.data.metrics["study/p_wilcoxon/return/bayes_nash_vs_ppo_sp"] < 0.05
    assert {"participant/return/bayes_nash", "participant/fluency/ppo_sp"} <= set(children[0].data.metrics)
    with pytest.raises(SystemExit, match=r"analysis.json exists .* overwrite=true replaces it"):
        main(args)
