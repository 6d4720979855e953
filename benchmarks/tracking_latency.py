"""The tracking server's latency per call, under gunicorn (bnash's choice) and uvicorn (MLflow's default).

A sweep job talks to the tracking server four to five times: it creates its run, logs its params,
its metrics and an artifact, and ends the run. This benchmark makes those calls, one client, one
call at a time, against bnash's tracking server (PostgreSQL, basic auth, proxied artifacts) served
by each HTTP server in turn, alternating ``--rounds`` times so that both see the same machine.
Each round starts a fresh server and PostgreSQL, then times ``--jobs`` job-shaped sequences.

    python benchmarks/tracking_latency.py             # 3 rounds of 200 sequences each
    python benchmarks/tracking_latency.py --jobs 40 --rounds 1 --out /tmp/quick

Writes ``tracking_latency.json`` and ``tracking_latency.md`` under ``--out`` and ends with one
JSON line: the median milliseconds per call and per sequence for each server, and their ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shutil
import statistics
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bnash.runtime.tracking_server import NO_TELEMETRY, PASSWORD_ENV, USERNAME_ENV, TrackingServer  # noqa: E402
from bnash.tables import markdown_table  # noqa: E402

CALLS = ("create run", "log 60 params", "log 10 metrics", "log a 1 KB artifact", "end run")
SERVERS = ("gunicorn", "uvicorn")


def time_sequences(url: str, jobs: int, folder: Path) -> dict[str, list[float]]:
    """Seconds of each call of ``jobs`` job-shaped sequences against the server at ``url``."""
    import mlflow
    from mlflow import MlflowClient

    mlflow.set_tracking_uri(url)
    client = MlflowClient()
    experiment = client.create_experiment(f"latency-{secrets.token_hex(3)}")
    artifact = folder / "episodes.json"
    artifact.write_text(json.dumps({"returns": list(range(150))}))
    params = [mlflow.entities.Param(f"config.p{i}", str(i)) for i in range(60)]
    tags = {f"bnash.tag{i}": str(i) for i in range(10)}
    seconds: dict[str, list[float]] = {name: [] for name in (*CALLS, "sequence")}
    for job in range(jobs + 5):  # the first 5 warm the connection and the server's caches
        started = time.perf_counter()
        marks = [started]
        run_id = client.create_run(experiment, run_name=f"job {job}", tags=tags).info.run_id
        marks.append(time.perf_counter())
        client.log_batch(run_id, params=params)
        marks.append(time.perf_counter())
        now = int(time.time() * 1000)
        client.log_batch(run_id, metrics=[mlflow.entities.Metric(f"m{i}", float(i), now, 0) for i in range(10)])
        marks.append(time.perf_counter())
        client.log_artifact(run_id, str(artifact))
        marks.append(time.perf_counter())
        client.set_terminated(run_id)
        marks.append(time.perf_counter())
        if job >= 5:
            for name, begin, end in zip(CALLS, marks, marks[1:], strict=False):
                seconds[name].append(end - begin)
            seconds["sequence"].append(marks[-1] - started)
    return seconds


def measure(rounds: int, jobs: int, base: Path) -> dict[str, dict[str, list[float]]]:
    """Every server's call times, rounds alternating between the servers."""
    times: dict[str, dict[str, list[float]]] = {s: {n: [] for n in (*CALLS, "sequence")} for s in SERVERS}
    for round_ in range(rounds):
        for server_name in SERVERS:
            folder = base / f"{server_name}{round_}"
            server = TrackingServer(folder / "tracking", host="127.0.0.1", port=5089, workers=2,
                                    http_server=server_name)
            try:
                url = server.start()
                for name, values in time_sequences(url, jobs, folder).items():
                    times[server_name][name] += values
            finally:
                server.stop()
            print(f"round {round_ + 1}/{rounds} {server_name}: sequence median "
                  f"{1000 * statistics.median(times[server_name]['sequence']):.1f} ms", flush=True)
    return times


def summary(times: dict[str, dict[str, list[float]]]) -> dict[str, dict[str, float]]:
    return {s: {name: round(1000 * statistics.median(v), 2) for name, v in calls.items()} for s, calls in times.items()}


def markdown(medians: dict[str, dict[str, float]], rounds: int, jobs: int, note: str) -> str:
    columns = ["call", "gunicorn (4 threads a worker)", "uvicorn (MLflow's default)", "uvicorn / gunicorn"]
    rows = []
    for name in (*CALLS, "sequence"):
        g, u = medians["gunicorn"][name], medians["uvicorn"][name]
        label = "the whole sequence (a job's calls)" if name == "sequence" else name
        rows.append(dict(zip(columns, [label, g, u, f"{u / g:.2f}"], strict=True)))
    lines = ["# Tracking-server latency per call (`benchmarks/tracking_latency.py`)", "",
             f"bnash's tracking server (PostgreSQL, basic auth, proxied artifacts, 2 workers) under each HTTP server,"
             f" {rounds} alternating rounds of {jobs} job-shaped call sequences, one client, one call at a time."
             " Median milliseconds per call.", "",
             markdown_table(rows, columns),
             "", f"Run on {time.strftime('%Y-%m-%d')}; {note or 'nothing else noted.'}"]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=200, help="job-shaped call sequences a round and server")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--note", default="", help="what else ran on the machine")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results")
    args = parser.parse_args()
    if args.jobs < 1 or args.rounds < 1:
        parser.error(f"--jobs {args.jobs} and --rounds {args.rounds} must both be at least 1")
    os.environ[USERNAME_ENV], os.environ[PASSWORD_ENV] = "latency", "latency-" + secrets.token_hex(12)
    os.environ["MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT"] = "true"
    os.environ.update(NO_TELEMETRY)
    base = Path("/tmp") / f"bnlat_{secrets.token_hex(3)}"  # not mkdtemp: PostgreSQL runs as another user
    try:
        medians = summary(measure(args.rounds, args.jobs, base))
    finally:
        shutil.rmtree(base, ignore_errors=True)
    args.out.mkdir(parents=True, exist_ok=True)
    text = markdown(medians, args.rounds, args.jobs, args.note)
    (args.out / "tracking_latency.json").write_text(json.dumps({"rounds": args.rounds, "jobs": args.jobs,
                                                                 "note": args.note, "median_ms": medians}, indent=1) + "\n")
    (args.out / "tracking_latency.md").write_text(text)
    print(text)
    line: dict[str, Any] = {f"{s}_sequence_ms": medians[s]["sequence"] for s in SERVERS}
    line["uvicorn_over_gunicorn"] = round(medians["uvicorn"]["sequence"] / medians["gunicorn"]["sequence"], 2)
    print(json.dumps(line))


if __name__ == "__main__":
    main()
