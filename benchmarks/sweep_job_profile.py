"""Where a sweep job's time goes, outside its own episodes: a profile of an in-process sweep.

Starts the PostgreSQL-backed tracking server on 127.0.0.1, then runs ``bnash evaluate`` sweeps of
short jobs (random or stay, with random or stay, 2 episodes) in this process under cProfile, on
Hydra's basic launcher, so that every step of a job is in one profile: the sweeper's check of the
batch, each job's composition, Hydra's bookkeeping around the command (``run_job``), the command's
checks, its tracking calls and its episodes. The same sweep runs twice, side by side: with Hydra's
``basic`` sweeper and with ``bnash_basic`` (one composition per choice of config groups before the
first job, see ``launchers/hydra_plugins/bnash_sweeper``).

cProfile slows Python code by about half again, so the figures are shares and counts more than
timings; ``cluster_sweep.py`` times the real thing. Writes ``sweep_job_profile.json`` and
``sweep_job_profile.md`` under ``--out`` and ends with one JSON line.

    python benchmarks/sweep_job_profile.py            # 200 jobs a sweep
    python benchmarks/sweep_job_profile.py --jobs 40  # a quick look
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import io
import json
import os
import pstats
import secrets
import shutil
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bnash.runtime.tracking_server import PASSWORD_ENV, USERNAME_ENV, TrackingServer  # noqa: E402
from bnash.tables import markdown_table  # noqa: E402

# bucket -> the functions whose cumulative time it is, as (file suffix, function name).
BUCKETS = {
    "sweeper's check of the batch": [("hydra/plugins/sweeper.py", "validate_batch_is_legal"),
                                     ("bnash_sweeper/sweeper.py", "validate_batch_is_legal")],
    "Hydra's run_job around the command": [("hydra/core/utils.py", "run_job")],
    "the command (bnash evaluate)": [("bnash/cli.py", "evaluate")],
    "its checks before any work": [("bnash/cli.py", "_fail_fast")],
    "its episodes": [("bnash/evaluate/pairings.py", "run_pairing")],
    "its artifact files": [("bnash/evaluate/report.py", "write_pairing_artifacts")],
    "tracking calls over HTTP": [("mlflow/utils/rest_utils.py", "http_request")],
}


def _cumulative(stats: pstats.Stats, functions: list[tuple[str, str]]) -> tuple[float, int]:
    """Cumulative seconds and primitive calls of ``functions`` ((file suffix, name) pairs)."""
    seconds = calls = 0
    for (filename, _, function), (primitive, _, _, cumulative, _) in stats.stats.items():  # type: ignore[attr-defined]
        if any(function == name and filename.endswith(suffix) for suffix, name in functions):
            seconds += cumulative
            calls += primitive
    return seconds, calls


def profile_sweep(url: str, jobs: int, sweeper: str, folder: Path) -> dict[str, Any]:
    """One in-process sweep of ``jobs`` jobs under cProfile; its per-job figures."""
    from bnash import cli

    argv = ["evaluate", "--multirun", "+sweep=smoke", "hydra/launcher=basic", f"hydra/sweeper={sweeper}",
            f"hydra.sweep.dir={folder}", f"tracking.root={url}", f"tracking.experiment=profile-{sweeper}",
            "agent.kind=policy", "agent.policy=random,stay", "partner.policy=random,stay",
            f"env.horizon_steps=range(20,{20 + jobs // 4})", "seeds=[0]", "episodes_per_seed=2"]
    profile = cProfile.Profile()
    started = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):  # a JSON line per job
        profile.enable()
        try:
            cli.main(argv)
        except SystemExit as stop:
            if stop.code not in (None, 0):
                raise
        finally:
            profile.disable()
    wall = time.perf_counter() - started
    stats = pstats.Stats(profile)
    raw = {bucket: _cumulative(stats, functions) for bucket, functions in BUCKETS.items()}
    n = jobs // 4 * 4
    per_job = {bucket: round(1000 * seconds / n, 1) for bucket, (seconds, _) in raw.items() if seconds}
    run_job, command = raw["Hydra's run_job around the command"][0], raw["the command (bnash evaluate)"][0]
    per_job["Hydra's run_job around the command"] = round(1000 * (run_job - command) / n, 1)
    episodes = raw["its episodes"][0]
    return {"sweeper": sweeper, "jobs": n, "wall_s": round(wall, 1), "ms_per_job": per_job,
            "outside_episodes_ms_per_job": round(1000 * (run_job - episodes) / n, 1),
            "http_calls_per_job": round(raw["tracking calls over HTTP"][1] / n, 2)}


def markdown(rows: list[dict[str, Any]]) -> str:
    """The report's heading, note and table, from the sweeps' figures (``profile_sweep``; the JSON's ``sweeps``)."""
    columns = {r["sweeper"]: f"`{r['sweeper']}` sweeper" for r in rows}
    table = [{"ms per job": bucket, **{columns[r["sweeper"]]: r["ms_per_job"].get(bucket, "") for r in rows}}
             for bucket in BUCKETS if any(bucket in r["ms_per_job"] for r in rows)]
    for label, key in (("a job outside its episodes (run_job)", "outside_episodes_ms_per_job"),
                       ("tracking calls per job", "http_calls_per_job"), ("sweep wall s", "wall_s")):
        table.append({"ms per job": label, **{columns[r["sweeper"]]: r[key] for r in rows}})
    lines = ["# Where a sweep job's time goes (`benchmarks/sweep_job_profile.py`)", "",
             f"In-process sweeps of {rows[0]['jobs']} `bnash evaluate` jobs (random or stay, with random or stay, 2"
             " episodes) on Hydra's basic launcher, logging to the PostgreSQL-backed tracking server on 127.0.0.1,"
             " under cProfile (which slows Python code by about half again: read shares, not timings). Milliseconds"
             " per job, each sweep's total divided by its jobs.", "",
             markdown_table(table, ["ms per job", *columns.values()])]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=200)
    parser.add_argument("--note", default="", help="what else ran on the machine")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results")
    args = parser.parse_args()
    base = Path("/tmp") / f"bnprof_{secrets.token_hex(3)}"
    os.environ[USERNAME_ENV], os.environ[PASSWORD_ENV] = "profile", "profile-" + secrets.token_hex(12)
    os.environ["MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT"] = "true"  # as the Ray launcher sets for its jobs
    server = TrackingServer(base / "tracking", host="127.0.0.1", port=5099, workers=2)
    try:
        url = server.start()
        rows = [profile_sweep(url, args.jobs, sweeper, base / sweeper) for sweeper in ("basic", "bnash_basic")]
    finally:
        server.stop()
        shutil.rmtree(base, ignore_errors=True)
    args.out.mkdir(parents=True, exist_ok=True)
    text = markdown(rows) + (f"\nRun on {time.strftime('%Y-%m-%d')}; {args.note or 'nothing else noted.'}\n")
    (args.out / "sweep_job_profile.json").write_text(json.dumps({"note": args.note, "sweeps": rows}, indent=1) + "\n")
    (args.out / "sweep_job_profile.md").write_text(text)
    print(text)
    print(json.dumps({"jobs": rows[0]["jobs"], **{f"{r['sweeper']}_{k}": r[k] for r in rows
                                                 for k in ("outside_episodes_ms_per_job", "http_calls_per_job")},
                      **{f"{r['sweeper']}_check_ms_per_job": r["ms_per_job"].get("sweeper's check of the batch")
                         for r in rows}}))


if __name__ == "__main__":
    main()
