"""Simulator speed, side by side with the reference ``overcooked==0.2.1`` in the same run.

Figures (cramped_room, uniform random joint actions, one core):
  (a) steps/s of one game, encoding included: bnash ``step`` + lossless grid vs the reference
      ``get_state_transition`` + ``lossless_state_encoding``;
  (b) steps/s of a batch of 1024 games, encoding included;
  (c) milliseconds to copy one state into 16 branches and step them 10 steps (the planner's move);
  (d) observations of 1024 states per second: bnash's compact features beside the 2019
      ``featurize_state`` features (motion-planning distances from tables built once per layout).

Prints a table, then one JSON line. ``--quick`` keeps it under a minute.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

from bnash.env.dynamics import rollout, step
from bnash.env.layouts import load_layout
from bnash.env.observations.compact_features import CompactFeatures
from bnash.env.observations.featurize_2019 import Featurizer2019
from bnash.env.observations.lossless_grid import LosslessGrid
from bnash.env.reference import reference_actions, reference_mdp, to_reference
from bnash.env.state import start_state

LAYOUT = "cramped_room"


def rate(run: Callable[[], int], seconds: float, repeats: int) -> float:
    """Median over ``repeats`` of (work units / wall time), each repeat lasting about ``seconds``."""
    rates = []
    for _ in range(repeats):
        done, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            done += run()
        rates.append(done / (time.perf_counter() - start))
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="shorter measurements (under 60 s)")
    args = parser.parse_args()
    seconds, repeats = (1.0, 3) if args.quick else (3.0, 5)

    layout = load_layout(LAYOUT)
    grid = LosslessGrid(layout)
    rng = np.random.default_rng(0)
    chunk = 400
    actions = rng.integers(0, 6, size=(chunk, 1024, 2))

    # (a) one game
    def bnash_single() -> int:
        s = start_state(layout)
        for t in range(chunk):
            s = step(s, actions[t, :1]).state
            grid.encode(s)
        return chunk

    mdp = reference_mdp(layout)
    ref_actions = reference_actions()
    ref_joint = [[ref_actions[a] for a in actions[t, 0]] for t in range(chunk)]

    def reference_single() -> int:
        s = mdp.get_standard_start_state()
        for t in range(chunk):
            s, _ = mdp.get_state_transition(s, ref_joint[t])
            mdp.lossless_state_encoding(s)
        return chunk

    # (b) 1024 games
    batch = start_state(layout, 1024)

    def bnash_batch() -> int:
        s = batch
        for t in range(50):
            s = step(s, actions[t]).state
            grid.encode(s)
        return 50 * 1024

    # (c) 16 branches x 10 steps
    root = start_state(layout)
    branch_actions = rng.integers(0, 6, size=(16, 10, 2))

    def bnash_branch() -> int:
        rollout(root.branch(16), branch_actions)
        return 1

    ref_root = to_reference(root)
    ref_branch_joint = [[[ref_actions[a] for a in branch_actions[b, t]] for t in range(10)] for b in range(16)]

    def reference_branch() -> int:
        for b in range(16):
            s = ref_root.deepcopy()
            for t in range(10):
                s, _ = mdp.get_state_transition(s, ref_branch_joint[b][t])
        return 1

    # (d) encodings of 1024 mid-game states
    mid = batch
    for t in range(200):
        mid = step(mid, actions[t]).state
    compact = CompactFeatures(layout)
    featurizer = Featurizer2019(layout)

    def compact_features() -> int:
        compact.encode(mid)
        return 1024

    def features_2019() -> int:
        featurizer.encode(mid)
        return 1024

    bnash_branch()  # compile before timing
    bnash_single()
    compact_features()
    features_2019()
    figures = {
        "single_steps_per_s": rate(bnash_single, seconds, repeats),
        "reference_single_steps_per_s": rate(reference_single, seconds, repeats),
        "batch1024_steps_per_s": rate(bnash_batch, seconds, repeats),
        "branch_16x10_ms": 1e3 / rate(bnash_branch, seconds, repeats),
        "reference_branch_16x10_ms": 1e3 / rate(reference_branch, seconds, repeats),
        "compact_features_states_per_s": rate(compact_features, seconds, repeats),
        "featurize_2019_states_per_s": rate(features_2019, seconds, repeats),
    }
    figures["single_ratio"] = figures["single_steps_per_s"] / figures["reference_single_steps_per_s"]

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, one core used")
    print(f"{'figure':<34}{'bnash':>14}{'reference':>14}{'target':>12}")
    print(f"{'(a) one game, steps/s':<34}{figures['single_steps_per_s']:>14,.0f}"
          f"{figures['reference_single_steps_per_s']:>14,.0f}{'ratio >= 5':>12}")
    print(f"{'    ratio':<34}{figures['single_ratio']:>14.1f}")
    print(f"{'(b) 1024 games, steps/s':<34}{figures['batch1024_steps_per_s']:>14,.0f}{'':>14}{'>= 1e6':>12}")
    print(f"{'(c) 16 branches x 10 steps, ms':<34}{figures['branch_16x10_ms']:>14.3f}"
          f"{figures['reference_branch_16x10_ms']:>14.3f}{'<= 0.5':>12}")
    print(f"{'(d) compact features, states/s':<34}{figures['compact_features_states_per_s']:>14,.0f}")
    print(f"{'    2019 features, states/s':<34}{figures['featurize_2019_states_per_s']:>14,.0f}")
    print(json.dumps({k: round(v, 4) for k, v in figures.items()}))


if __name__ == "__main__":
    main()
