"""The README's picture of ``bnash play``: the page in Debian's headless Chromium, mid-game.

Starts the real server (150 ms ticks, Bayes-Nash k = 4, H = 10 with types PPO_SP and
PPO_noop^0.75), opens the page, and plays through the browser's own keyboard: the scripted cook
(:class:`bnash.play.quirky_cook.QuirkyCook`) picks each key from the state the page last received.
After ``--steps`` steps it saves the page with the kitchen, the belief bar and its trace to
``benchmarks/results/play_page.png``, then prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from bnash.env import constants as C
from bnash.env.layouts import parse_grid
from bnash.env.state import BatchState
from bnash.play.client import server_process
from bnash.play.quirky_cook import QuirkyCook

RESULTS = Path(__file__).resolve().parent / "results"
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--window-size=1000,680", "--hide-scrollbars")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=150, help="steps played before the picture")
    parser.add_argument("--out", type=Path, default=RESULTS / "play_page.png")
    args = parser.parse_args()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    keys = {C.NORTH: Keys.ARROW_UP, C.SOUTH: Keys.ARROW_DOWN, C.EAST: Keys.ARROW_RIGHT, C.WEST: Keys.ARROW_LEFT,
            C.INTERACT: Keys.SPACE}
    work = Path(tempfile.mkdtemp(prefix="bnash-play-shot-"))
    options = webdriver.ChromeOptions()
    options.binary_location = "/usr/bin/chromium"
    for flag in (*CHROMIUM_FLAGS, f"--user-data-dir={work / 'chromium'}"):
        options.add_argument(flag)
    with server_process([f"data_dir={work / 'data'}", "seed=0"], work / "server.log") as (url, _):
        driver = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=options)
        try:
            driver.get(url)
            while not driver.find_element(By.ID, "start").is_enabled():
                time.sleep(0.1)
            hello = driver.execute_script("return window.bnash.hello")
            layout, seat = parse_grid(hello["layout"]["rows"], hello["layout"]["name"]), hello["human_seat"]
            driver.find_element(By.ID, "start").click()
            cook, rng, last_t = QuirkyCook(), np.random.default_rng(0), -1
            while last_t < args.steps:
                msg = driver.execute_script("return window.bnash.lastState || null")
                if msg is None or msg["t"] == last_t:
                    time.sleep(0.01)
                    continue
                last_t = msg["t"]
                action = int(cook.act(BatchState(layout, np.array([msg["row"]], dtype=np.int32)), seat, rng)[0])
                if action in keys:
                    ActionChains(driver).send_keys(keys[action]).perform()
            args.out.parent.mkdir(parents=True, exist_ok=True)
            driver.save_screenshot(str(args.out))
            belief = driver.execute_script("return window.bnash.trace[window.bnash.trace.length - 1]")
            score = driver.find_element(By.ID, "score").text
        finally:
            driver.quit()
    print(json.dumps({"screenshot": str(args.out), "step": last_t, "score": int(score), "belief": belief}))


if __name__ == "__main__":
    main()
