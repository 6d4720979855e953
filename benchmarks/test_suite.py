"""The test suite's time, counted by the script that ran it: README's test command, timed, with the
slowest tests named.

Runs ``python -m pytest -q --durations=N`` in this checkout with the interpreter running this script
(the README's command plus pytest's duration report, which changes nothing about what runs), and
writes ``benchmarks/results/test_suite.txt``: the commit, the load average before and after, the
wall-clock time, pytest's summary line and its slowest tests. Run it on a fresh clone with nothing
else on the machine, as the README's figure is meant. Ends with one JSON line.

    .venv/bin/python benchmarks/test_suite.py
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

from bnash.runtime.provenance import git_commit

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
SUMMARY = re.compile(r"^=*\s*(?P<summary>(?:\d+ \w+(?:, )?)+) in (?P<seconds>[\d.]+)s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--durations", type=int, default=30, help="how many of the slowest tests to list")
    parser.add_argument("pytest_args", nargs="*", help="more pytest arguments (e.g. a path, for a partial run)")
    args = parser.parse_args()
    sha, dirty, _ = git_commit().partition("-dirty")
    commit = sha[:7] + dirty  # the short form, "-dirty" kept
    load_before = os.getloadavg()
    start = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", f"--durations={args.durations}", *args.pytest_args],
                          cwd=ROOT, capture_output=True, text=True, check=False)
    wall = time.monotonic() - start
    load_after = os.getloadavg()
    lines = proc.stdout.splitlines()
    start_durations = next((i for i, line in enumerate(lines) if "slowest" in line and "durations" in line), len(lines))
    durations = [line for line in lines[start_durations + 1:] if re.match(r"^\d+\.\d+s ", line)]
    failures = [line for line in lines if line.startswith(("FAILED", "ERROR", "SKIPPED"))]
    match = next((m for line in reversed(lines) if (m := SUMMARY.match(line.strip("= ")))), None)
    summary = match["summary"] if match else (lines[-1] if lines else "no output")
    pytest_seconds = float(match["seconds"]) if match else float("nan")
    header = [f"# `python -m pytest -q --durations={args.durations}` {' '.join(args.pytest_args)} at commit {commit},"
              f" written by benchmarks/test_suite.py on {time.strftime('%Y-%m-%d %H:%M')} ({os.cpu_count()} cores)",
              f"# load average (1 min) before {load_before[0]:.2f}, after {load_after[0]:.2f}",
              f"wall clock: {wall:.1f} s ({wall / 60:.1f} min); pytest's clock: {pytest_seconds:.1f} s",
              f"summary: {summary}", "", *failures, "", f"slowest {len(durations)}:", *durations]
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "test_suite.txt").write_text("\n".join(header) + "\n")
    print("\n".join(header))
    print(json.dumps({"commit": commit, "wall_clock_s": round(wall, 1), "pytest_s": pytest_seconds, "summary": summary,
                      "returncode": proc.returncode}))
    sys.exit(proc.returncode)


if __name__ == "__main__":
    main()
