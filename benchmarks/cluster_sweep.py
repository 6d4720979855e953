"""A 1,000-job sweep on an 8-node Ray cluster with token authentication, logging to the PostgreSQL-
backed tracking server, with one worker node killed at 40% of the way; then the tracking server
alone under 32 concurrent writers, against the SQLite default.

Every node is made as separate as one machine allows (:mod:`bnash.runtime.netns_cluster`): its own
network namespace on a private bridge, its own working and session folder, and a mount namespace
in which the checkout is hidden but for the venv, so that the jobs run on shipped code, models and
data only. Needs root and ``ip netns``.

    python benchmarks/cluster_sweep.py                 # 1,000 jobs, 7 workers + head, kill at 40%
    python benchmarks/cluster_sweep.py --jobs 40 --writers 4 --out /tmp/quick   # a quick look

Per-job overhead is each job's wall time as the driver sees it (submitted to returned, from the
launcher's ``launcher_timings.json``) minus the job's own time (its episodes, ``eval/episodes_s``).
Start-up is from the sweep's parent run opening to the first job's submission, and from the driver
process's start. Writes ``cluster_sweep.json``, ``cluster_sweep.md``, the driver's log and the JSON
line under ``--out`` (``benchmarks/results/cluster_sweep/``) and ends with that JSON line.
"""

from __future__ import annotations

import argparse
import base64
import json
import multiprocessing
import os
import re
import secrets
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from collections import Counter
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bnash.runtime.netns_cluster import NetnsCluster, Node, netns_available  # noqa: E402
from bnash.runtime.ownership import OWNER_PID_TAG  # noqa: E402
from bnash.runtime.tracking_server import PASSWORD_ENV, USERNAME_ENV, TrackingServer  # noqa: E402
from bnash.tables import markdown_table  # noqa: E402

BNASH = Path(sys.executable).with_name("bnash")
EXPERIMENT = "cluster-sweep"
USER = "bench"


def _rss_mb(pid: int) -> float:
    """Resident memory of ``pid`` and its descendants (the driver and its Ray helpers), in MB."""
    from bnash.runtime.procfs import with_descendants

    total = 0
    for p in with_descendants({pid}):
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        except OSError:
            continue
    return total / 1024


class Api:
    """MLflow's REST API with the benchmark's account."""

    def __init__(self, url: str, password: str) -> None:
        self.url, self.auth = url, base64.b64encode(f"{USER}:{password}".encode()).decode()

    def call(self, path: str, body: dict | None = None) -> dict:
        request = urllib.request.Request(f"{self.url}/api/2.0/mlflow/{path}",
                                         data=None if body is None else json.dumps(body).encode(),
                                         headers={"Content-Type": "application/json", "Authorization": f"Basic {self.auth}"})
        with urllib.request.urlopen(request, timeout=120) as response:
            return json.loads(response.read())

    def runs(self, filter_string: str) -> list[dict]:
        experiment = self.call(f"experiments/get-by-name?experiment_name={EXPERIMENT}")["experiment"]["experiment_id"]
        runs, token = [], None
        while True:
            body: dict[str, Any] = {"experiment_ids": [experiment], "filter": filter_string, "max_results": 1000}
            if token:
                body["page_token"] = token
            page = self.call("runs/search", body)
            runs += page.get("runs", [])
            token = page.get("next_page_token")
            if not token:
                return runs


def _tag(run: dict, key: str, default: str = "") -> str:
    return next((t["value"] for t in run["data"].get("tags", []) if t["key"] == key), default)


def _metric(run: dict, key: str) -> float | None:
    return next((float(m["value"]) for m in run["data"].get("metrics", []) if m["key"] == key), None)


def run_sweep(cluster: NetnsCluster, server: TrackingServer, password: str, jobs: int, concurrent: int,
              kill_at: float, sweep_dir: Path) -> dict[str, Any]:
    """The sweep, its node kill and its driver's memory; returns the raw figures."""
    horizons = jobs // 4  # 2 agents x 2 partners x this many horizons
    args = [str(BNASH), "evaluate", "--multirun", "+sweep=smoke", f"hydra.launcher.address={cluster.address}",
            "hydra.launcher.num_cpus_per_job=1", f"hydra.launcher.max_concurrent={concurrent}",
            f"hydra.sweep.dir={sweep_dir}", "hydra.callbacks.mlflow_sweep.name=cluster-sweep",
            f"tracking.root={server.url}", f"tracking.experiment={EXPERIMENT}", "agent.kind=policy",
            "agent.policy=random,stay", "partner.policy=random,stay", f"env.horizon_steps=range(20,{20 + horizons})",
            "seeds=[0]", "episodes_per_seed=2"]
    env = {k: v for k, v in os.environ.items() if not k.startswith(("RAY_", "MLFLOW_"))}
    env |= {"RAY_AUTH_TOKEN_PATH": str(cluster.token_file), USERNAME_ENV: USER, PASSWORD_ENV: password,
            "RAY_USAGE_STATS_ENABLED": "0"}
    started = time.time()
    log = open(sweep_dir.parent / "driver.log", "w")  # noqa: SIM115 - the driver writes it while it runs
    driver = subprocess.Popen(cluster.in_netns(cluster.head, args), env=env, cwd=REPO, stdout=log,
                              stderr=subprocess.STDOUT)
    memory: list[tuple[float, float]] = []
    killed: dict[str, Any] = {}

    def watch_memory() -> None:
        while driver.poll() is None:
            memory.append((time.time() - started, _rss_mb(driver.pid)))
            time.sleep(2.0)

    threading.Thread(target=watch_memory, daemon=True).start()
    node_of: dict[int, Node] = {}  # pid -> worker node, refreshed every few seconds: the kill must be quick
    refreshed = 0.0
    while driver.poll() is None:
        time.sleep(0.2)
        if killed:
            continue
        if time.time() - refreshed > 3.0:
            node_of = {pid: n for n in cluster.nodes if not n.head for pid in cluster.node_pids(n)}
            refreshed = time.time()
        # Straight from the database: a search through the tracking server twice a second would
        # load it with every finished run's params.
        counted = server.query("SELECT count(*) FROM runs WHERE status = 'FINISHED' AND name NOT LIKE 'sweep/%'")
        finished = int(counted) if counted.isdigit() else 0
        if finished < kill_at * jobs:
            continue
        # The victim is a worker node with a job in flight (its run open, held by a process of the
        # node), so that a job is lost and must run again elsewhere.
        owners = server.query("SELECT t.value FROM tags t JOIN runs r ON r.run_uuid = t.run_uuid WHERE"
                              f" r.status = 'RUNNING' AND t.key = '{OWNER_PID_TAG}' AND r.name NOT LIKE 'sweep/%'")
        busy = [node_of[int(pid)] for pid in owners.split() if pid.isdigit() and int(pid) in node_of]
        if busy:
            victim = busy[0]
            killed = {"node": victim.name, "ip": victim.ip, "raylet_pid": cluster.kill_node(victim),
                      "at_finished": finished, "at_s": round(time.time() - started, 1)}
            print(f"killed node {victim.name} ({victim.ip}), a job in flight, after {finished} finished jobs", flush=True)
    log.close()
    ended = time.time()
    return {"returncode": driver.returncode, "wall_s": ended - started, "started": started, "killed": killed,
            "memory_mb": memory}


# Where a job's overhead goes, as the launcher's timings file tells: from its submission to its
# worker starting it, from there to Hydra's run_job, run_job less the job's own episodes (Hydra's
# bookkeeping, the command's checks and its tracking calls), and from run_job's end to the driver.
PHASES = ("dispatch", "worker set-up", "run_job outside the episodes", "return")


def sweep_figures(api: Api, sweep_dir: Path, raw: dict[str, Any], jobs: int, server_log: Path) -> dict[str, Any]:
    """Runs finished, lost, duplicated and left RUNNING; the job rate, the overhead and the start-up."""
    parents = api.runs("tags.kind = 'sweep'")
    parent = max(parents, key=lambda r: int(r["info"]["start_time"]))
    children = api.runs(f"tags.`mlflow.parentRunId` = '{parent['info']['run_id']}'")
    keys = Counter(_tag(r, "sweep_job_key") for r in children if r["info"]["status"] == "FINISHED")
    results = json.loads((sweep_dir / "results" / "results.json").read_text())
    expected = len(results["rows"])
    timings = json.loads((sweep_dir / "launcher_timings.json").read_text())
    by_run = {r["info"]["run_id"]: r for r in children}
    overhead_ms, own_s = [], []
    phases: dict[str, list[float]] = {phase: [] for phase in PHASES}
    for row, timing in zip(results["rows"], timings["jobs"], strict=True):
        run = by_run.get(row["run_id"])
        episodes_s = _metric(run, "eval/episodes_s") if run else None
        if run is None or episodes_s is None or "returned_s" not in timing:
            continue
        own_s.append(episodes_s)
        overhead_ms.append(1000 * (timing["returned_s"] - timing["submitted_s"] - episodes_s))
        if "worker_started_s" in timing:  # the last attempt's, from the worker's clock (the same machine's)
            phases["dispatch"].append(timing["worker_started_s"] - timing["submitted_s"])
            phases["worker set-up"].append(timing["run_job_s"] - timing["worker_started_s"])
            phases["run_job outside the episodes"].append(timing["run_job_end_s"] - timing["run_job_s"] - episodes_s)
            phases["return"].append(timing["returned_s"] - timing["run_job_end_s"])
    submitted = [t["submitted_s"] for t in timings["jobs"]]
    returned = [t["returned_s"] for t in timings["jobs"] if "returned_s" in t]
    steady_s = max(returned) - min(submitted)
    parent_start = int(parent["info"]["start_time"]) / 1000
    memory = raw["memory_mb"]
    errors = len(re.findall(r'HTTP/1\.1" 5\d\d', server_log.read_text(errors="replace")))
    overhead_ms.sort()
    return {
        "jobs": expected, "finished_runs": sum(keys.values()), "duplicate_runs": sum(n - 1 for n in keys.values()),
        "lost_runs": expected - len(keys), "running_runs": sum(r["info"]["status"] == "RUNNING" for r in children),
        "other_runs": sum(r["info"]["status"] not in ("RUNNING", "FINISHED") for r in children),
        "parent_runs": len(parents), "parent_status": parent["info"]["status"], "sweep_exit_code": raw["returncode"],
        "reruns": sum(_tag(r, "bnash.attempt", "1") != "1" for r in children),
        "jobs_resubmitted": sum(t.get("attempts", 1) > 1 for t in timings["jobs"]),
        "overhead_phases_ms_median": {k: round(1000 * statistics.median(v), 1) for k, v in phases.items() if v},
        "jobs_per_minute": round(60 * expected / steady_s, 1), "jobs_per_minute_with_start_up": round(
            60 * expected / raw["wall_s"], 1),
        "overhead_ms_median": round(statistics.median(overhead_ms), 1),
        "overhead_ms_p95": round(overhead_ms[int(0.95 * (len(overhead_ms) - 1))], 1),
        "job_own_ms_median": round(1000 * statistics.median(own_s), 1),
        "start_up_s": round(min(submitted) - parent_start, 1),
        "start_up_from_driver_start_s": round(min(submitted) - raw["started"], 1),
        "launcher_milestones_s": {k: round(v - parent_start, 1) for k, v in timings["milestones"].items()},
        "driver_memory_mb_start": round(memory[min(2, len(memory) - 1)][1], 1) if memory else None,
        "driver_memory_mb_end": round(memory[-1][1], 1) if memory else None,
        "driver_memory_mb_max": round(max(m for _, m in memory), 1) if memory else None,
        "tracking_server_errors": errors, "wall_s": round(raw["wall_s"], 1), "killed": raw["killed"],
    }


# --- 32 concurrent writers ---

def _writer(args: tuple[str, int, Any, Any, str]) -> tuple[int, int, float]:
    """One writer process: a run with 10 params, 10 metric steps and a small artifact; (writes, errors, seconds)."""
    root, index, barrier, _, password = args
    os.environ[USERNAME_ENV], os.environ[PASSWORD_ENV] = USER, password
    from mlflow.tracking import MlflowClient

    from bnash import tracking

    tracking.configure(root)
    experiment = tracking.experiment_id("writers", root)
    client = MlflowClient()
    barrier.wait()
    writes = errors = 0
    started = time.perf_counter()
    try:
        run = client.create_run(experiment, run_name=f"writer-{index}").info.run_id
        writes += 1
        for k in range(10):
            client.log_param(run, f"p{k}", k)
            writes += 1
        for step in range(10):
            client.log_metric(run, "m", float(step), step=step)
            writes += 1
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "small.txt"
            path.write_text("x" * 1024)
            client.log_artifact(run, str(path))
            writes += 1
        client.set_terminated(run)
        writes += 1
    except Exception as err:  # counted, not raised: the figure is how many fail
        errors += 1
        print(f"writer {index}: {type(err).__name__}: {str(err)[:200]}", file=sys.stderr)
    return writes, errors, time.perf_counter() - started


def concurrent_writers(root: str, writers: int, password: str) -> dict[str, Any]:
    context = multiprocessing.get_context("spawn")
    with context.Manager() as manager:
        barrier = manager.Barrier(writers)
        with context.Pool(writers) as pool:
            started = time.perf_counter()
            results = pool.map(_writer, [(root, i, barrier, None, password) for i in range(writers)])
            wall = time.perf_counter() - started
    writes = sum(r[0] for r in results)
    slowest = max(r[2] for r in results)
    return {"writers": writers, "writes": writes, "errors": sum(r[1] for r in results),
            "writes_per_s": round(writes / slowest, 1), "slowest_writer_s": round(slowest, 2), "wall_s": round(wall, 1)}


def markdown(figures: dict[str, Any], writers: dict[str, Any], setup: dict[str, Any]) -> str:
    """The report, from what ``cluster_sweep.json`` keeps: the sweep's figures, the writers' and the setup."""
    kill = figures["killed"]
    figure_keys = ("jobs", "finished_runs", "duplicate_runs", "lost_runs", "running_runs", "other_runs", "parent_runs",
                   "parent_status", "reruns", "jobs_per_minute", "jobs_per_minute_with_start_up", "overhead_ms_median",
                   "overhead_ms_p95", "job_own_ms_median", "start_up_s", "start_up_from_driver_start_s",
                   "driver_memory_mb_start", "driver_memory_mb_end", "driver_memory_mb_max", "tracking_server_errors",
                   "wall_s")
    writer_rows = [{"store": name, "writers": row["writers"], "writes": row["writes"], "errors": row["errors"],
                    "writes/s": row["writes_per_s"], "slowest writer s": row["slowest_writer_s"]}
                   for name, row in writers.items()]
    lines = [
        "# Cluster sweep (`benchmarks/cluster_sweep.py`)", "",
        f"{setup['nodes']} Ray nodes with token authentication on this {os.cpu_count()}-core machine: the head"
        f" (no jobs; the driver and the tracking server beside it) and {setup['nodes'] - 1} workers of"
        f" {setup['worker_cpus']} logical CPU each, every one in its own network namespace, working folder and mount"
        " namespace (the checkout hidden but for its venv). MLflow's basic-auth server on PostgreSQL, artifacts"
        f" proxied. {figures['jobs']} `bnash evaluate` jobs (random or stay, with random or stay, 2 episodes),"
        f" {setup['concurrent']} in flight. Node {kill.get('node')} ({kill.get('ip')}), with a job in flight, SIGKILLed"
        " (its raylet, then every other process of the node) after"
        f" {kill.get('at_finished')} jobs had finished. Run on {setup['date']}; {setup['note']}", "",
        markdown_table([{"figure": key, "value": figures[key]} for key in figure_keys], ["figure", "value"]),
        "", f"Launcher milestones (s after the parent run opened): {figures['launcher_milestones_s']}.", "",
        "Where the overhead goes, median ms per job (from the launcher's `launcher_timings.json`):"
        f" {figures['overhead_phases_ms_median']}. Jobs submitted again after their node was lost:"
        f" {figures['jobs_resubmitted']}.", "",
        "## 32 concurrent writers", "",
        "Each writer process: a run, 10 params, 10 metric steps, a 1 KB artifact, the run ended (23 writes), all"
        " released at once by a barrier.", "",
        markdown_table(writer_rows, ["store", "writers", "writes", "errors", "writes/s", "slowest writer s"]),
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=7, help="worker nodes besides the head")
    parser.add_argument("--concurrent", type=int, default=4, help="jobs in flight at once")
    parser.add_argument("--kill-at", type=float, default=0.4, help="share of jobs finished when a node is killed")
    parser.add_argument("--writers", type=int, default=32)
    parser.add_argument("--note", default="", help="what else ran on the machine")
    parser.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "cluster_sweep")
    parser.add_argument("--keep-timings", type=Path, default=None, help="copy the launcher's per-job timings here")
    args = parser.parse_args()
    why_not = netns_available()
    if why_not is not None:
        sys.exit(f"cluster_sweep: network namespaces cannot be made here ({why_not}); this benchmark needs root and"
                 " iproute2")
    password = "bench-" + secrets.token_hex(12)
    base = Path("/tmp") / f"bncs_{secrets.token_hex(3)}"
    cluster = NetnsCluster(workers=args.workers, base_dir=base, head_cpus=0, worker_cpus=1)
    os.environ[USERNAME_ENV], os.environ[PASSWORD_ENV] = USER, password
    server = TrackingServer(base / "tracking", host=cluster.head.ip, port=5000, netns=cluster.head.netns, workers=2)
    setup = {"nodes": args.workers + 1, "worker_cpus": 1, "concurrent": args.concurrent,
             "date": time.strftime("%Y-%m-%d"), "note": args.note or "nothing else noted."}
    try:
        t0 = time.time()
        with cluster:
            print(f"cluster of {len(cluster.nodes)} nodes up in {time.time() - t0:.0f} s", flush=True)
            url = server.start()
            print(f"tracking server at {url}", flush=True)
            sweep_dir = base / "sweep" / "jobs"
            sweep_dir.parent.mkdir(parents=True)
            raw = run_sweep(cluster, server, password, args.jobs, args.concurrent, args.kill_at, sweep_dir)
            figures = sweep_figures(Api(url, password), sweep_dir, raw, args.jobs, base / "tracking" / "mlflow_server.log")
            if args.keep_timings:
                shutil.copy(sweep_dir / "launcher_timings.json", args.keep_timings)
            print(json.dumps(figures, indent=1), flush=True)
            writers = {"tracking server (PostgreSQL)": concurrent_writers(url, args.writers, password)}
            writers["SQLite folder (the default)"] = concurrent_writers(str(base / "sqlite_store"), args.writers,
                                                                        password)
    finally:
        server.stop()
        if (base / "sweep" / "driver.log").is_file():
            args.out.mkdir(parents=True, exist_ok=True)
            shutil.copy(base / "sweep" / "driver.log", args.out / "driver.log")
        shutil.rmtree(base, ignore_errors=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "cluster_sweep.json").write_text(json.dumps({"setup": setup, "sweep": figures, "writers": writers},
                                                            indent=1) + "\n")
    (args.out / "cluster_sweep.md").write_text(markdown(figures, writers, setup))
    print(markdown(figures, writers, setup))
    line = {k: figures[k] for k in ("jobs", "finished_runs", "duplicate_runs", "lost_runs", "running_runs",
                                    "jobs_per_minute", "overhead_ms_median", "overhead_ms_p95", "start_up_s")}
    line |= {"nodes": setup["nodes"], "nodes_killed": 1 if figures["killed"] else 0,
             "tracking_server_errors": figures["tracking_server_errors"],
             "writers_errors_server": writers["tracking server (PostgreSQL)"]["errors"],
             "writers_errors_sqlite": writers["SQLite folder (the default)"]["errors"]}
    (args.out / "json_line.txt").write_text(json.dumps(line) + "\n")
    print(json.dumps(line))


if __name__ == "__main__":
    main()
