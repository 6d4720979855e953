"""A sweep's results: its jobs from the swept params, its runs as a table (blank where a job failed
or never ran), the grid the figure draws, and the files."""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from bnash import sweeps
from bnash.config import register_configs
from bnash.plots import colour_scales, pivot_cells, sweep_figure_png
from bnash.tracking import RunRecord

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"

SWEEPER_PARAMS = {"agent.bayes_nash.k": "1,4", "agent.bayes_nash.plan_steps": "5,10", "partner.policy": "ppo_sp"}
COMMAND_LINE = ["+sweep=k_horizon", "partner.policy=ppo_sp,h_proxy", "seeds=[0,1]"]


def _run(job: sweeps.SweepJob, status: str = "FINISHED", mean: float = 100.0, start_s: float = 0.0,
         **metrics: float) -> RunRecord:
    return RunRecord(run_id=f"{job.key}@{start_s}", status=status, start_s=start_s, end_s=start_s + 30.0,
                     tags={sweeps.JOB_KEY_TAG: job.key}, params={"config.seeds": "[0, 1]", "config.episodes_per_seed": "4"},
                     metrics={sweeps.RETURN_METRIC: mean, f"{sweeps.RETURN_METRIC}_stderr": 2.0, **metrics})


def test_the_jobs_are_the_product_of_the_config_and_command_line_sweeps_with_typed_values() -> None:
    jobs = sweeps.sweep_jobs(SWEEPER_PARAMS, COMMAND_LINE)
    assert len(jobs) == 8  # the command line's partner.policy sweep replaces the config's single value
    assert sweeps.sweep_axes(jobs) == {"agent.bayes_nash.k": [1, 4], "agent.bayes_nash.plan_steps": [5, 10],
                                       "partner.policy": ["ppo_sp", "h_proxy"]}
    # A job's key is what the job itself computes from its overrides, so its run is found by it.
    assert jobs[0].key == sweeps.job_key(["+sweep=k_horizon", "agent.bayes_nash.k=1", "agent.bayes_nash.plan_steps=5",
                                          "partner.policy=ppo_sp", "seeds=[0,1]"])
    (types_job,) = sweeps.sweep_jobs({"agent.types": "[ppo_sp,ppo_noop0.75]", "+ablation": "k1"}, [])
    assert types_job.values == {}  # nothing is swept: single values are not axes
    types = sweeps.sweep_jobs({"agent.types": "[ppo_sp,ppo_noop0.75],[ppo_bc]", "+ablation": "k1,default"}, [])
    assert sweeps.sweep_axes(types) == {"agent.types": ["[ppo_sp,ppo_noop0.75]", "[ppo_bc]"],
                                        "ablation": ["k1", "default"]}


def test_the_table_has_a_row_per_job_blank_where_a_job_failed_or_is_missing() -> None:
    jobs = sweeps.sweep_jobs(SWEEPER_PARAMS, [])
    assert [j.values for j in jobs] == [{"agent.bayes_nash.k": k, "agent.bayes_nash.plan_steps": h}
                                        for k in (1, 4) for h in (5, 10)]
    runs = [
        _run(jobs[0], mean=150.0, **{"bnash/constant_game_share": 0.25, "bnash/final_belief/ppo_sp": 0.5}),
        _run(jobs[1], status="FAILED", start_s=0.0),
        _run(jobs[2], status="FAILED", start_s=0.0),  # failed first, then finished by a re-run
        _run(jobs[2], mean=170.0, start_s=100.0),
        # jobs[3] never ran
    ]
    rows = sweeps.sweep_table(jobs, runs)
    assert [r["status"] for r in rows] == ["FINISHED", "FAILED", "FINISHED", "missing"]
    assert [r["mean"] for r in rows[::2]] == [150.0, 170.0]
    assert all(math.isnan(rows[i][c]) for i in (1, 3) for c in ("mean", "stderr", "episodes"))
    assert rows[0]["episodes"] == 8.0 and rows[0]["job_s"] == 30.0 and rows[2]["run_id"] == runs[3].run_id
    # Every row has the same columns: the one-level diagnostics, NaN where a job has none.
    assert all(list(r) == list(rows[0]) for r in rows)
    assert rows[0]["bnash/constant_game_share"] == 0.25 and math.isnan(rows[2]["bnash/constant_game_share"])
    assert "bnash/final_belief/ppo_sp" not in rows[0]
    assert sweeps.job_counts(rows) == {"jobs": 4, "finished": 2, "failed": 1, "missing": 1, "job_seconds_total": 90.0}

    grid = pivot_cells(rows, sweeps.sweep_axes(jobs), "mean")
    np.testing.assert_array_equal(grid, [[150.0, np.nan], [170.0, np.nan]])
    np.testing.assert_array_equal(pivot_cells(rows, {"agent.bayes_nash.plan_steps": [5, 10]}, "mean",
                                              fixed={"agent.bayes_nash.k": 4}), [170.0, np.nan])


def test_the_files_show_blank_cells_and_the_figure_draws_every_shape(tmp_path: Path) -> None:
    jobs = sweeps.sweep_jobs({**SWEEPER_PARAMS, "partner.policy": "ppo_sp,h_proxy"}, [])
    rows = sweeps.sweep_table(jobs, [_run(j, mean=100.0 + i) for i, j in enumerate(jobs) if i != 5])
    summary = {"sweep": "tiny", "status": "FINISHED", "parent_run_id": "p", "started": "t0", "ended": "t1",
               "wall_clock_s": 90.0, **sweeps.job_counts(rows)}
    files = sweeps.write_results(rows, sweeps.sweep_axes(jobs), summary, tmp_path)
    assert [f.name for f in files] == ["sparse_return.png", "results.md", "results.csv", "results.json"]
    with open(tmp_path / "results.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 8 and table[5]["status"] == "missing" and table[5]["mean"] == ""
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["wall_clock_s"] == 90.0 and saved["missing"] == 1 and saved["rows"][5]["mean"] is None
    markdown = (tmp_path / "results.md").read_text()
    assert "| 1 | 5 | ppo_sp | FINISHED | 100.0 ± 2.0 | 8 | 30 |" in markdown and "| missing |  |" in markdown
    # Redrawn from results.json alone, the files come out the same.
    before = {f.name: f.read_bytes() for f in files if f.suffix != ".png"}
    (tmp_path / "results.md").unlink()
    redrawn = sweeps.redraw_results(tmp_path)
    assert {f.name: f.read_bytes() for f in redrawn if f.suffix != ".png"} == before
    # A sweep whose only job failed still has its files, all blank.
    failed = sweeps.sweep_table(jobs[:1], [_run(jobs[0], status="FAILED")])
    saved = sweeps.write_results(failed, sweeps.sweep_axes(jobs[:1]), {**summary, **sweeps.job_counts(failed)},
                                 tmp_path / "failed")
    assert json.loads(saved[-1].read_text())["rows"][0]["mean"] is None and saved[0].stat().st_size > 5000
    # One numeric axis: a line per facet; none numeric, or nothing swept: bars.
    for axes in ({"agent.bayes_nash.k": [1, 4], "partner.policy": ["ppo_sp", "h_proxy"]},
                 {"partner.policy": ["ppo_sp", "h_proxy"]}, {}):
        kept = [r for r in rows if r["agent.bayes_nash.plan_steps"] == 5 and (axes or r["agent.bayes_nash.k"] == 1)]
        path = sweep_figure_png(kept[:len(kept) if axes else 1], axes, tmp_path / f"{len(axes)}.png", "t")
        assert path.stat().st_size > 5000


@pytest.mark.parametrize("name", ["k_horizon", "hmm", "types", "ablations"])
def test_each_shipped_sweep_states_its_size_and_writes_into_its_own_folder(name: str) -> None:
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=[f"+sweep={name}"], return_hydra_config=True)
    jobs = sweeps.sweep_jobs({str(k): str(v) for k, v in cfg.hydra.sweeper.params.items()}, [f"+sweep={name}"])
    header = (CONF_DIR / "sweep" / f"{name}.yaml").read_text()
    stated = re.search(r"= (\d+) jobs of (\d+) seeds x (\d+) episodes", header)
    assert stated, f"conf/sweep/{name}.yaml does not state its size"
    assert [int(g) for g in stated.groups()] == [len(jobs), len(cfg.seeds), cfg.episodes_per_seed]
    # Not into benchmarks/results/sweeps/<name>, where its shipped results are: a sweep run from the
    # checkout would replace them (the callback refuses a results_dir that holds results anyway).
    assert cfg.hydra.callbacks.mlflow_sweep.results_dir is None
    assert f"results_dir=benchmarks/results/sweeps/{name}" in header  # how the shipped results were made


def test_heatmaps_share_a_colour_scale_within_a_column_not_across_partners() -> None:
    strong, weak = np.array([[250.0, 260.0]]), np.array([[150.0, np.nan], [160.0, 155.0]])
    # Two facets: panels 0 and 2 are one column (one partner), 1 and 3 the other.
    scales = colour_scales([strong, weak, strong - 10, weak + 5], [0, 1, 0, 1])
    assert scales == [(240.0, 260.0), (150.0, 165.0), (240.0, 260.0), (150.0, 165.0)]
    assert colour_scales([np.full((2, 2), np.nan)], [0]) == [(0.0, 1.0)]


@pytest.mark.parametrize(("overrides", "ignored"), [
    (["partner._target_=lazy_cook.LazyCook"], "partner.policy, which a player built by partner._target_=lazy_cook"),
    (["agent.kind=policy"], "agent.bayes_nash.k, which a player built by agent.kind=policy never reads"),
    ([], ""),  # k_horizon as shipped: every swept setting is read
])
def test_a_swept_setting_its_player_never_reads_is_named(overrides: list[str], ignored: str) -> None:
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=["+sweep=k_horizon", *overrides], return_hydra_config=True)
    jobs = sweeps.sweep_jobs({str(k): str(v) for k, v in cfg.hydra.sweeper.params.items()}, ["+sweep=k_horizon"])
    found = sweeps.ignored_axes(cfg, jobs)
    assert (ignored in found) if ignored else found == ""


def test_a_sweep_of_what_builds_the_player_is_not_refused() -> None:
    """Sweeping partner._target_ itself changes what builds each job's partner: nothing is ignored."""
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("evaluate", overrides=["+sweep=smoke"], return_hydra_config=True)
    overrides = ["+sweep=smoke", "partner._target_=user_partner.AlwaysInteract,user_partner.Exploding"]
    jobs = sweeps.sweep_jobs({str(k): str(v) for k, v in cfg.hydra.sweeper.params.items()}, overrides)
    assert {job.values["partner._target_"] for job in jobs} == {"user_partner.AlwaysInteract", "user_partner.Exploding"}
    assert sweeps.ignored_axes(cfg, jobs) == ""


def test_a_results_dir_that_holds_results_is_refused_unless_overwrite(tmp_path: Path) -> None:
    held = tmp_path / "results"
    held.mkdir()
    assert sweeps.MlflowSweepCallback(results_dir=str(held)).results_refusal() == ""  # an empty folder is fine
    (held / "results.json").write_text("{}")
    (held / "sparse_return.png").write_bytes(b"")
    refusal = sweeps.MlflowSweepCallback(results_dir=str(held)).results_refusal()
    assert refusal.startswith(f"results_dir {held} already holds a sweep's results (results.json, sparse_return.png)")
    assert sweeps.MlflowSweepCallback(results_dir=str(held), overwrite=True).results_refusal() == ""
    assert sweeps.MlflowSweepCallback().results_refusal() == ""  # the default: a folder of the sweep's own
