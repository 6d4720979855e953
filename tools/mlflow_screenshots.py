"""Screenshots of the MLflow UI in a real browser: the runs table of an experiment, and the compare
view of a sweep's child runs. Checks that bnash's experiments open on their runs, not on MLflow 3's
GenAI overview.

Starts ``mlflow ui`` on 127.0.0.1 against a tracking folder (default ``mlruns``), drives Debian's
headless Chromium through Selenium and its chromedriver, and writes PNGs (default
``benchmarks/results/``). Ends with one JSON line: the files written and whether the runs table
was the page that opened.

MLflow 3.18's UI picks an experiment's page from a global "GenAI / Model training" switch, kept in
the browser's local storage (``mlflow.workflowType``), before it reads the experiment's
``mlflow.experimentKind`` tag (which bnash also sets). The link ``...?workflowType=machine_learning``
sets the switch, so this is the link the README gives and the one opened here.

    .venv/bin/python tools/mlflow_screenshots.py --experiment bnash-experiments --sweep-experiment bnash-sweeps
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from selenium import webdriver
from selenium.common.exceptions import TimeoutException
from selenium.webdriver.chrome.options import Options
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
from selenium.webdriver.support import expected_conditions
from selenium.webdriver.support.ui import WebDriverWait

from bnash import tracking

CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--window-size=1600,1000")


# The runs table's column header; MLflow 3.18 labels it "Run Name".
RUNS_TABLE_XPATH = "//*[contains(text(), 'Run Name') or contains(text(), 'Run name')]"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_ui(root: Path, port: int) -> subprocess.Popen[bytes]:
    uri = tracking.tracking_uri(root)
    command = [str(Path(sys.executable).parent / "mlflow"), "ui", "--backend-store-uri", uri,
               "--default-artifact-root", str((root / "artifacts").resolve()), "--host", "127.0.0.1",
               "--port", str(port), "--workers", "1"]
    server = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for _ in range(120):
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=1) as response:
                if response.status == 200:
                    return server
        except OSError:
            time.sleep(0.5)
    server.kill()
    raise RuntimeError(f"mlflow ui did not answer on 127.0.0.1:{port} within 60 s")


def browser(profile: str) -> webdriver.Chrome:
    options = Options()
    options.binary_location = "/usr/bin/chromium"
    for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={profile}"):
        options.add_argument(flag)
    return webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=options)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", default="mlruns", help="the tracking folder")
    parser.add_argument("--experiment", default="bnash-experiments")
    parser.add_argument("--sweep-experiment", default=None, help="an experiment holding a sweep (compare view)")
    parser.add_argument("--out", default="benchmarks/results")
    args = parser.parse_args()
    root, out = Path(args.root), Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    exp_id = tracking.experiment_id(args.experiment, root=root)  # also (re)tags it for the UI
    port = free_port()
    server = start_ui(root, port)
    written, opened_on_runs = [], False
    try:
        with tempfile.TemporaryDirectory() as profile:
            driver = browser(profile)
            try:
                driver.get(f"http://127.0.0.1:{port}/#/experiments/{exp_id}?workflowType=machine_learning")
                wait = WebDriverWait(driver, 60)
                try:
                    wait.until(expected_conditions.presence_of_element_located((By.XPATH, RUNS_TABLE_XPATH)))
                except TimeoutException:
                    driver.save_screenshot(str(out / "mlflow_timeout.png"))
                    raise RuntimeError(f"the runs table did not appear; the page is in {out / 'mlflow_timeout.png'}") from None
                time.sleep(3)  # let the table fill in
                opened_on_runs = "Send your first trace" not in driver.page_source
                path = out / "mlflow_runs_table.png"
                driver.save_screenshot(str(path))
                written.append(str(path))
                if args.sweep_experiment:
                    sweep_id = tracking.experiment_id(args.sweep_experiment, root=root)
                    runs = tracking.search_runs(args.sweep_experiment, root=root)
                    children = [r.info.run_id for r in runs if r.data.tags.get("mlflow.parentRunId")][:12]
                    if children:
                        ids = json.dumps(children).replace(" ", "")
                        driver.get(f"http://127.0.0.1:{port}/#/compare-runs?runs={ids}&experiments=[\"{sweep_id}\"]")
                        wait.until(expected_conditions.presence_of_element_located(
                            (By.XPATH, "//*[contains(text(), 'Parallel Coordinates') or contains(text(), 'Parameters')]")))
                        time.sleep(4)
                        path = out / "mlflow_sweep_compare.png"
                        driver.save_screenshot(str(path))
                        written.append(str(path))
            finally:
                driver.quit()
    finally:
        server.terminate()
        server.wait(timeout=20)
    print(json.dumps({"screenshots": written, "opened_on_runs": opened_on_runs}))


if __name__ == "__main__":
    main()
