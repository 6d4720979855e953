"""bnash.tables.markdown_table, and the benchmark reports that write their tables with it."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

from bnash.tables import markdown_table

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


def _script(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"{name}_script", BENCHMARKS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_table_has_its_columns_in_order_and_a_missing_cell_blank() -> None:
    rows = [{"b": 2.5, "a": "x"}, {"a": "y", "unused": 0}]
    assert markdown_table(rows, ["a", "b"]).splitlines() == [
        "| a | b |",
        "| --- | --- |",
        "| x | 2.5 |",
        "| y |  |",
    ]


def test_a_table_without_rows_is_its_header() -> None:
    assert markdown_table([], ["a"]) == "| a |\n| --- |"


@pytest.fixture(scope="module")
def sweep_job_profile() -> ModuleType:
    return _script("sweep_job_profile")


def test_the_sweep_profile_has_a_column_a_sweeper_and_leaves_an_unmeasured_bucket_blank(
        sweep_job_profile: ModuleType) -> None:
    rows = [{"sweeper": "basic", "jobs": 4, "wall_s": 9.5, "outside_episodes_ms_per_job": 30.0,
             "http_calls_per_job": 6.0, "ms_per_job": {"sweeper's check of the batch": 20.0, "its episodes": 5.0}},
            {"sweeper": "bnash_basic", "jobs": 4, "wall_s": 7.25, "outside_episodes_ms_per_job": 12.0,
             "http_calls_per_job": 6.5, "ms_per_job": {"its episodes": 4.0}}]
    assert sweep_job_profile.markdown(rows).splitlines()[4:] == [
        "| ms per job | `basic` sweeper | `bnash_basic` sweeper |",
        "| --- | --- | --- |",
        "| sweeper's check of the batch | 20.0 |  |",
        "| its episodes | 5.0 | 4.0 |",
        "| a job outside its episodes (run_job) | 30.0 | 12.0 |",
        "| tracking calls per job | 6.0 | 6.5 |",
        "| sweep wall s | 9.5 | 7.25 |",
    ]


def test_a_layout_table_ends_with_the_human_human_anchor() -> None:
    layout_table = _script("layout_table")
    rows = [{"pairing": "BC + H_proxy", "mean": 96.04, "stderr": 3.9, "per_seed": {"1": 100.0, "0": 92.0},
             "by_position": {"agent_first": 93.2, "agent_second": 98.8}, "carroll": "103.5 ± 3.4",
             "over_carroll": 0.9},
             {"pairing": "one seed", "mean": 50.0, "stderr": None, "per_seed": {"0": 50.0}}]
    table = layout_table.pairings_table("cramped_room", rows, {"mean": 95.0, "stderr": 4.74})
    assert table.splitlines() == [
        "| pairing | bnash | agent first / second | per seed | Carroll et al. | bnash / Carroll |",
        "| --- | --- | --- | --- | --- | --- |",
        "| BC + H_proxy | 96.0 ± 3.9 | 93.2 / 98.8 | 92, 100 | 103.5 ± 3.4 | 0.90 |",
        "| one seed | 50.0 | not kept | 50 |  |  |",
        "| human + human (2019 games, first 400 steps) | 95.0 ± 4.7 |  |  | 97.5 ± 4.3 |  |",  # Carroll et al.'s
    ]
