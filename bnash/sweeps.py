"""Hydra multirun sweeps tracked in MLflow: one parent run per sweep, one child run per job.

:class:`MlflowSweepCallback` is a Hydra callback (``hydra.callbacks`` in ``conf/sweep/*.yaml``).
On multirun start it opens the sweep's parent run and exports its id as
``BNASH_SWEEP_PARENT_RUN_ID``; every job (in process, or in a Ray task of the bnash Ray launcher,
which forwards ``BNASH_*`` variables) opens its run as a child of it. Job runs are tagged with
their overrides, so ``skip_finished=true`` can skip a job whose run already FINISHED.

A re-run with ``skip_finished=true`` continues the same sweep: the parent of the last run of the
same sweep (its name, its swept params and its other overrides) is reopened, so one sweep stays
under one parent even if it was killed partway (its stale runs are healed to KILLED first, see
:func:`bnash.tracking.heal`).

At its end (or when it fails) the sweep writes its results: the table of its jobs, one row each
with the swept values, ``eval/sparse_return`` (mean ± SE across seeds), the episodes, the job's
time and the ``bnash/*`` diagnostics (``results.md``, ``results.csv``, ``results.json``, with the
sweep's wall-clock time), and the figure of the return over the swept axes
(``sparse_return.png``, drawn by :func:`bnash.plots.sweep_figure_png`). They go to the callback's
``results_dir`` (default: ``<hydra.sweep.dir>/results``) and to the parent run's artifacts
(``results/``). A job that failed or never ran is a row with blank cells.
"""

from __future__ import annotations

import ast
import atexit
import csv
import hashlib
import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import OmegaConf

from bnash import tracking
from bnash.tables import markdown_table

PARENT_ENV = "BNASH_SWEEP_PARENT_RUN_ID"
JOB_KEY_TAG = "sweep_job_key"  # the readable key
JOB_HASH_TAG = "sweep_job_hash"  # its hash: safe inside an MLflow filter string, whatever the quotes
ATTEMPT_TAG = "bnash.attempt"  # on a job's run: which attempt of the job last opened it (1, 2, ...)
SWEEP_HASH_TAG = "sweep_hash"  # a sweep's identity on its parent run: name, swept params, other overrides
RETURN_METRIC = "eval/sparse_return"  # what the sweep's figure and table show, with its _stderr
DIAGNOSTIC_PREFIX = "bnash/"  # the jobs' diagnostics the table carries (one level: not .../<type name>)
RESULTS_ARTIFACT_DIR = "results"  # the parent run's artifact folder of the results
FIGURE_FILE = "sparse_return.png"


class MlflowSweepCallback(Callback):
    """Hydra callback: the parent MLflow run of a sweep, and the sweep's results at its end.

    Args:
        experiment: the MLflow experiment of the sweep's runs.
        root: the tracking folder.
        name: the parent run's name (default: the sweep folder's name).
        results_dir: where the results table and figure go (default: ``<hydra.sweep.dir>/results``).
        overwrite: replace the results a ``results_dir`` already holds; otherwise the sweep is refused
            before it starts (the shipped sweeps name ``benchmarks/results/sweeps/<name>``, relative
            to where bnash runs, so a sweep from the checkout would replace the shipped results).
    """

    def __init__(self, experiment: str = "bnash-sweeps", root: str = "mlruns", name: str | None = None,
                 results_dir: str | None = None, overwrite: bool = False) -> None:
        self.experiment = experiment
        self.root = root
        self.name = name
        self.results_dir = results_dir
        self.overwrite = overwrite
        # Only plain data is kept: Hydra ships its callbacks to the launcher's workers, so this
        # object must stay picklable.
        self.run_id: str | None = None
        self.sweep_name = ""
        self.started_s = 0.0
        self.jobs: list[SweepJob] = []
        self.skip_finished = False

    def on_multirun_start(self, config: Any, **kwargs: Any) -> None:
        self.started_s = time.time()
        name = self.name or os.path.basename(str(config.hydra.sweep.dir))
        sweeper_params = {str(k): str(v) for k, v in (config.hydra.sweeper.get("params") or {}).items()}
        params = {"sweep.params": str(dict(config.hydra.sweeper.get("params") or {}))}
        identity = "\n".join([name, params["sweep.params"], job_key(list(config.hydra.overrides.task))])
        digest = hashlib.sha1(identity.encode()).hexdigest()
        # Hydra turns a callback's exception into a mere warning: a bad setting ends the sweep here,
        # before its parent run opens.
        try:
            tracking.check_root(self.root)
        except tracking.TrackingError as err:
            sys.exit(f"bnash sweep: {err}")
        if refusal := self.results_refusal():
            sys.exit(f"bnash sweep: {refusal}")
        launcher = OmegaConf.select(config, "hydra.launcher")
        if launcher is not None and str(launcher.get("_target_", "")).endswith(".BnashRayLauncher"):
            from hydra.utils import instantiate

            ray_launcher = instantiate(launcher)
            problem = ray_launcher.problem()
            if problem:
                sys.exit(f"hydra.launcher: {problem}")
            ray_launcher.join_cluster()  # a refused Ray token ends the sweep here, before its parent run
        tracking.configure(self.root)  # heals the runs a killed earlier attempt left RUNNING
        resume = None
        self.skip_finished = bool(OmegaConf.select(config, "skip_finished", default=False))
        if self.skip_finished:
            resume = previous_parent(self.experiment, digest, self.root)
        self.sweep_name = name
        self.results_dir = self.results_dir or os.path.join(str(config.hydra.sweep.dir), "results")
        try:
            self.jobs = sweep_jobs(sweeper_params, list(config.hydra.overrides.task))
        except Exception as err:  # e.g. a glob sweep, which needs Hydra's config loader: no table then
            print(f"bnash sweep {name}: its jobs are not known, the results will be empty ({err})", file=sys.stderr)
        if ignored := ignored_axes(config, self.jobs):
            sys.exit(f"bnash sweep: {ignored}")
        self.run_id = tracking.open_run(self.experiment, f"sweep/{name}", params=params, root=self.root,
                                        tags={"kind": "sweep", "sweep_name": name, SWEEP_HASH_TAG: digest},
                                        resume_run_id=resume)
        os.environ[PARENT_ENV] = self.run_id
        # Hydra skips on_multirun_end when a job failed (it re-raises that failure): the parent
        # run is then closed as FAILED when the process exits, after the results are written.
        atexit.register(self._close, "FAILED")

    def results_refusal(self) -> str:
        """Why this sweep may not write its results: its ``results_dir`` holds an earlier sweep's and
        ``overwrite`` is off; "" if it may."""
        held = results_held(self.results_dir) if self.results_dir and not self.overwrite else []
        return (f"results_dir {self.results_dir} already holds a sweep's results ({', '.join(held)}):"
                " hydra.callbacks.mlflow_sweep.overwrite=true replaces them, or give another"
                " hydra.callbacks.mlflow_sweep.results_dir") if held else ""

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        atexit.unregister(self._close)
        self._close("FINISHED")

    def _close(self, status: str) -> None:
        if self.run_id is None:
            return
        try:
            self._write_results(self.run_id, status)
        except Exception as err:  # the results are a report: they must not keep the parent run open
            print(f"bnash sweep {self.sweep_name}: no results written ({type(err).__name__}: {err})", file=sys.stderr)
        finally:
            tracking.close_run(self.run_id, status)
            self.run_id = None
            os.environ.pop(PARENT_ENV, None)

    def _write_results(self, run_id: str, status: str) -> None:
        runs = tracking.child_runs(self.experiment, run_id, self.root)
        if self.skip_finished:  # a skipped job's FINISHED run may sit under another sweep's parent
            finished = {r.tags.get(JOB_KEY_TAG) for r in runs if r.status == "FINISHED"}
            for job in self.jobs:
                if job.key not in finished:
                    runs += tracking.run_records(self.experiment, _finished_filter(job.key), self.root)[:1]
        rows = sweep_table(self.jobs, runs)
        ended_s = time.time()
        summary = {"sweep": self.sweep_name, "status": status, "parent_run_id": run_id,
                   "started": _clock(self.started_s), "ended": _clock(ended_s),
                   "wall_clock_s": round(ended_s - self.started_s, 1), **job_counts(rows)}
        out_dir = Path(self.results_dir or "results")
        for path in write_results(rows, sweep_axes(self.jobs), summary, out_dir):
            tracking.log_artifact(run_id, path, RESULTS_ARTIFACT_DIR)
        print(f"bnash sweep {self.sweep_name}: results in {out_dir} (written in {time.time() - ended_s:.1f} s)",
              file=sys.stderr)


KIND_SETTINGS = ("kind", "_target_")  # a player's settings that decide which of its others it reads


def ignored_axes(config: Any, jobs: Sequence[SweepJob]) -> str:
    """Why the sweep varies a player setting that its player never reads (``partner.policy`` beside a
    ``partner._target_``, say): each value would run the same job again. "" if it varies none."""
    from bnash.config import PlayerConfig
    from bnash.players import used_settings

    axes = [(axis, *axis.lstrip("+~").partition(".")[::2]) for axis in sweep_axes(jobs)]
    for seat in ("agent", "partner"):
        node = OmegaConf.select(config, seat)
        if node is None or OmegaConf.get_type(node) is not PlayerConfig:
            continue
        player = OmegaConf.to_object(node)
        assert isinstance(player, PlayerConfig)
        used = used_settings(player)
        settings = [(axis, rest.split(".")[0]) for axis, owner, rest in axes if owner == seat and rest]
        if any(setting in KIND_SETTINGS for _, setting in settings):
            continue  # what builds the player varies with the job: each job reads its own settings
        for axis, setting in settings:
            if setting not in used:
                built_by = f"{seat}._target_={player._target_}" if player._target_ else f"{seat}.kind={player.kind}"
                return (f"the sweep varies {axis}, which a player built by {built_by} never reads: its values would"
                        f" run the same job; leave {axis} out of the sweep")
    return ""


RESULT_FILES = ("results.json", "results.md", "results.csv", FIGURE_FILE)


def results_held(results_dir: str) -> list[str]:
    """The result files of an earlier sweep in ``results_dir``."""
    return [name for name in RESULT_FILES if (Path(results_dir) / name).exists()]


#: Overrides that do not change what a job computes, left out of its key.
NON_SEMANTIC_KEYS = ("skip_finished", "output_dir", "tracking.root", "tracking.experiment", "parallel", "gif",
                     "sweep_name", "ray.")


def job_key(task_overrides: list[str]) -> str:
    """A job's identity across re-runs: its sorted task overrides, less the non-semantic ones."""
    kept = [o for o in task_overrides if not o.lstrip("+~").startswith(NON_SEMANTIC_KEYS)]
    return ",".join(sorted(kept))


def parent_run_id() -> str | None:
    """The sweep's parent run id inside a sweep job, else None."""
    return os.environ.get(PARENT_ENV) or None


def job_attempt() -> int | None:
    """Which attempt of its job this sweep job is, when its launcher says (the bnash Ray launcher
    does); None when not known, e.g. under Hydra's basic launcher."""
    from bnash.runtime.shipping import ATTEMPT_ENV

    value = os.environ.get(ATTEMPT_ENV, "")
    return int(value) if value.isdigit() else None


def job_tags(job_key: str) -> dict[str, str]:
    """The tags that identify a sweep job's run."""
    return {JOB_KEY_TAG: job_key, JOB_HASH_TAG: hashlib.sha1(job_key.encode()).hexdigest()}


def previous_parent(experiment: str, sweep_hash: str, root: str) -> str | None:
    """The parent run of the latest earlier run of the sweep ``sweep_hash``, if there is one."""
    runs = tracking.search_runs(experiment, f"tags.kind = 'sweep' and tags.{SWEEP_HASH_TAG} = '{sweep_hash}'", root)
    return max(runs, key=lambda r: r.info.start_time).info.run_id if runs else None


def finished_job(experiment: str, job_key: str, root: str) -> str | None:
    """The id of a FINISHED run of the job ``job_key`` in ``experiment``, if there is one."""
    runs = tracking.search_runs(experiment, _finished_filter(job_key), root)
    return runs[0].info.run_id if runs else None


def job_run(experiment: str, parent_run_id: str, job_key: str, root: str,
            continuing: bool = False) -> tracking.RunRecord | None:
    """The run of job ``job_key`` under the sweep's parent run, if an attempt opened one: the newest,
    FINISHED first. A job re-run after its node died finds its first attempt's run here.

    The first attempt of a job (:func:`job_attempt` is 1) of a new sweep has none and does not ask;
    one of a sweep ``continuing`` an earlier one (``skip_finished``, which reopens its parent) asks.
    """
    if job_attempt() == 1 and not continuing:
        return None
    runs = tracking.run_records(experiment, f"tags.`mlflow.parentRunId` = '{parent_run_id}' and"
                                f" tags.{JOB_HASH_TAG} = '{job_tags(job_key)[JOB_HASH_TAG]}'", root)
    return max(runs, key=lambda r: (r.status == "FINISHED", r.start_s)) if runs else None


def _finished_filter(job_key: str) -> str:
    return f"tags.{JOB_HASH_TAG} = '{job_tags(job_key)[JOB_HASH_TAG]}' and attributes.status = 'FINISHED'"


# --- the sweep's results: its jobs, their runs as a table, the files ---


@dataclass(frozen=True)
class SweepJob:
    """One job of a sweep: its key (see :func:`job_key`) and its value on each swept axis."""

    key: str
    values: dict[str, Any]  # axis (the override's key, without + or ~) -> int, float, bool, str or None


def sweep_jobs(sweeper_params: Mapping[str, str], task_overrides: Sequence[str]) -> list[SweepJob]:
    """The jobs of a sweep, in launch order, as Hydra's basic sweeper expands them: the swept
    params of the config (``hydra.sweeper.params``) and of the command line (which win)."""
    # The basic sweeper's own expansion (a private module: hydra-core is pinned in pyproject.toml).
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parser = OverridesParser.create()
    overrides = parser.parse_overrides([f"{k}={v}" for k, v in sweeper_params.items()] + list(task_overrides))
    swept = {o.get_key_element() for o in overrides if o.is_sweep_override()}
    jobs = []
    for batch in BasicSweeper.split_arguments(overrides, None):
        for job_overrides in batch:
            values = {o.get_key_element().lstrip("+~"): _axis_value(o.value(), o.get_value_element_as_str())
                      for o in parser.parse_overrides(job_overrides) if o.get_key_element() in swept}
            jobs.append(SweepJob(job_key(job_overrides), values))
    return jobs


def _axis_value(value: Any, text: str) -> Any:
    """A swept value as a table cell: scalars as they are, lists and dicts as their override text."""
    return value if value is None or isinstance(value, bool | int | float | str) else text


def sweep_axes(jobs: Sequence[SweepJob]) -> dict[str, list[Any]]:
    """Each swept axis with its values, in sweep order."""
    axes: dict[str, list[Any]] = {}
    for job in jobs:
        for name, value in job.values.items():
            if value not in axes.setdefault(name, []):
                axes[name].append(value)
    return axes


def sweep_table(jobs: Sequence[SweepJob], runs: Sequence[tracking.RunRecord]) -> list[dict[str, Any]]:
    """One row per job, in sweep order: its swept values, then ``status``, ``mean`` and ``stderr``
    of ``eval/sparse_return``, ``episodes``, ``job_s`` (the run's seconds), each ``bnash/<name>``
    diagnostic and ``run_id``.

    A job's run is its latest FINISHED run among ``runs`` (matched by the job-key tag), else its
    latest run. The numbers of a job without a FINISHED run are NaN; one without a run has the
    status ``missing``. Every row has the same keys.
    """
    by_key: dict[str, list[tracking.RunRecord]] = {}
    for run in runs:
        by_key.setdefault(run.tags.get(JOB_KEY_TAG, ""), []).append(run)
    rows = []
    for job in jobs:
        candidates = sorted(by_key.get(job.key, []), key=lambda r: (r.status == "FINISHED", r.start_s))
        rows.append({**job.values, **_job_results(candidates[-1] if candidates else None)})
    diagnostics = sorted({k for row in rows for k in row if k.startswith(DIAGNOSTIC_PREFIX)})
    return [{**{k: v for k, v in row.items() if k != "run_id"}, **{d: row.get(d, math.nan) for d in diagnostics},
             "run_id": row["run_id"]} for row in rows]


def _job_results(run: tracking.RunRecord | None) -> dict[str, Any]:
    nan = math.nan
    if run is None:
        return {"status": "missing", "mean": nan, "stderr": nan, "episodes": nan, "job_s": nan, "run_id": ""}
    metrics = run.metrics if run.status == "FINISHED" else {}
    return {"status": run.status, "mean": metrics.get(RETURN_METRIC, nan),
            "stderr": metrics.get(f"{RETURN_METRIC}_stderr", nan),
            "episodes": _episodes(run.params) if metrics else nan,
            "job_s": nan if run.end_s is None else round(run.end_s - run.start_s, 1),
            **{k: v for k, v in metrics.items() if k.startswith(DIAGNOSTIC_PREFIX) and k.count("/") == 1},
            "run_id": run.run_id}


def _episodes(params: Mapping[str, str]) -> float:
    """Episodes a job played: seeds x episodes_per_seed, from its logged config."""
    try:
        return float(len(ast.literal_eval(params["config.seeds"])) * int(params["config.episodes_per_seed"]))
    except (KeyError, ValueError, SyntaxError, TypeError):
        return math.nan


def job_counts(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """How many jobs the table has, by status, and the sum of their run times."""
    statuses = [str(r["status"]) for r in rows]
    return {"jobs": len(rows), "finished": statuses.count("FINISHED"), "missing": statuses.count("missing"),
            "failed": len(rows) - statuses.count("FINISHED") - statuses.count("missing"),
            "job_seconds_total": round(sum(r["job_s"] for r in rows if r["job_s"] == r["job_s"]), 1)}


def _clock(seconds: float) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(seconds))


def write_results(rows: Sequence[Mapping[str, Any]], axes: Mapping[str, Sequence[Any]], summary: Mapping[str, Any],
                  out_dir: Path) -> list[Path]:
    """The sweep's files in ``out_dir``: the figure, and the table as Markdown, CSV and JSON (with
    ``summary``: the sweep, its status, its times and job counts). NaN is a blank cell (JSON null)."""
    from bnash.plots import sweep_figure_png

    out_dir.mkdir(parents=True, exist_ok=True)
    title = f"sweep {summary['sweep']}: {RETURN_METRIC} (mean ± SE across seeds)"
    figure = sweep_figure_png(rows, axes, out_dir / FIGURE_FILE, title)
    columns = list(rows[0]) if rows else []
    with open(out_dir / "results.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, columns)
        writer.writeheader()
        writer.writerows([{k: "" if _blank(v) else v for k, v in row.items()} for row in rows])
    plain = [{k: None if _blank(v) else v for k, v in row.items()} for row in rows]
    (out_dir / "results.json").write_text(json.dumps({**summary, "axes": axes, "rows": plain}, indent=1) + "\n")
    (out_dir / "results.md").write_text(_markdown(rows, axes, summary))
    return [figure, out_dir / "results.md", out_dir / "results.csv", out_dir / "results.json"]


def redraw_results(out_dir: Path) -> list[Path]:
    """Write ``out_dir``'s figure and tables again from its ``results.json`` (say, after a change to
    the figure), without running a job: the same rows, axes and summary."""
    saved = json.loads((out_dir / "results.json").read_text())
    axes = saved.pop("axes")
    rows = [{k: math.nan if v is None else v for k, v in row.items()} for row in saved.pop("rows")]
    return write_results(rows, axes, saved, out_dir)


def _blank(value: Any) -> bool:
    return isinstance(value, float) and math.isnan(value)


def _markdown(rows: Sequence[Mapping[str, Any]], axes: Mapping[str, Sequence[Any]], summary: Mapping[str, Any]) -> str:
    episodes = sorted({int(r["episodes"]) for r in rows if not _blank(r["episodes"])})
    lines = [f"# Sweep `{summary['sweep']}`: {RETURN_METRIC}", "",
             f"{summary['status']}: {summary['jobs']} jobs, {summary['finished']} finished, {summary['failed']} failed,"
             f" {summary['missing']} missing; episodes a job: {', '.join(map(str, episodes)) or '-'}.",
             f"Wall clock of this run of the sweep {summary['wall_clock_s'] / 60:.1f} min ({summary['started']} to"
             f" {summary['ended']}); the jobs' own times add up to {summary['job_seconds_total'] / 60:.1f} min. MLflow"
             f" parent run `{summary['parent_run_id']}`. Written by `bnash.sweeps.MlflowSweepCallback`.", "",
             f"![{RETURN_METRIC}]({FIGURE_FILE})", ""]
    diagnostics = [c for c in (rows[0] if rows else {}) if c.startswith(DIAGNOSTIC_PREFIX)]
    columns = [*axes, "status", "sparse return (mean ± SE)", "episodes", "job s", *diagnostics]
    cells = [{**{a: row[a] for a in axes}, "status": row["status"],
              "sparse return (mean ± SE)": "" if _blank(row["mean"]) else f"{row['mean']:.1f} ± {row['stderr']:.1f}",
              "episodes": _number(row["episodes"], "{:.0f}"), "job s": _number(row["job_s"], "{:.0f}"),
              **{d: _number(row[d], "{:.3g}") for d in diagnostics}} for row in rows]
    return "\n".join([*lines, markdown_table(cells, columns)]) + "\n"


def _number(value: Any, fmt: str) -> str:
    return "" if _blank(value) else fmt.format(value)
