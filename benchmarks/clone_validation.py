"""The clones' early stopping, tried three ways: does a steadier validation bring them to Carroll et al.?

``benchmarks/not_learning.py`` found that a clone's return with itself follows the epoch its early
stopping kept (Spearman rho 0.60 across the 50 shipped clones): each seed validates on the one or
two games ``val_fraction`` of a split's few games holds out, and stops 10 epochs (``patience``)
after that game's loss last fell. This script trains BC (train split) and H_proxy (test split)
again for every layout and training seed with other settings, into a temporary folder (the
shipped models are not touched), and plays them as the experiments do (with the unstuck rule):

- ``shipped``: the shipped files (``val_fraction=0.15``, ``patience=10``), played here again;
- ``val 30%``: twice the validation games (``val_fraction=0.3``);
- ``patience 30``: the same games, three times the patience.

For each: BC + H_proxy and H_proxy + H_proxy, mean ± SE across the 5 training seeds of each seed's
mean over ``--episodes`` episodes (half in each seat), beside Carroll et al. (REFERENCE §7), with
the mean epoch kept and validation accuracy.

    python benchmarks/clone_validation.py
    python benchmarks/clone_validation.py --layouts coordination_ring --seeds 0 1

Writes ``benchmarks/results/clone_validation.md`` and ``.json``; ends with one JSON line.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from bnash.config import BCTrainConfig, PlayerConfig, TrackingConfig
from bnash.env.constants import DEFAULT_HORIZON_STEPS
from bnash.env.layouts import STUDY_LAYOUTS
from bnash.episodes import mean_and_stderr
from bnash.evaluate.pairings import run_pairing
from bnash.evaluate.published import carroll_mean
from bnash.players import Player
from bnash.policies.artifact import load_policy
from bnash.tables import markdown_table
from bnash.train.bc.command import train_human_models

MODELS, RESULTS = Path("bnash/models"), Path("benchmarks/results")
SETTINGS: dict[str, dict[str, Any] | None] = {"shipped": None, "val 30%": {"val_fraction": 0.3},
                                              "patience 30": {"patience": 30}}
PAIRINGS = {"BC + H_proxy": ("bc", "h_proxy"), "H_proxy + H_proxy": ("h_proxy", "h_proxy")}


def clones(layout: str, seed: int, setting: dict[str, Any] | None, scratch: Path, data_dir: str) -> dict[str, Path]:
    """The BC and H_proxy files of ``setting`` for (layout, seed): shipped, or trained into ``scratch``."""
    if setting is None:
        return {m: MODELS / layout / f"{m}_s{seed}.pt" for m in ("bc", "h_proxy")}
    folder = scratch / layout / f"s{seed}_{'_'.join(f'{k}{v}' for k, v in setting.items())}"
    cfg = dataclasses.replace(BCTrainConfig(), layout=layout, data_dir=data_dir, seed=seed, export_dir=str(folder),
                              run_dir=str(folder / "run"), tracking=TrackingConfig(root=str(scratch / "mlruns")),
                              **setting)
    with contextlib.redirect_stdout(io.StringIO()):
        train_human_models(cfg, log=lambda _: None)
    return {m: folder / f"{m}_s{seed}.pt" for m in ("bc", "h_proxy")}


def play(agent: Path, partner: Path, layout: str, seed: int, episodes: int) -> float:
    result = run_pairing(Player(PlayerConfig(policy=str(agent))), Player(PlayerConfig(policy=str(partner))), layout,
                         [seed], episodes, DEFAULT_HORIZON_STEPS, parallel=False, gif=False)
    return result.per_seed_means()[seed]


def measure(layouts: list[str], seeds: list[int], episodes: int, data_dir: str, scratch: Path) -> dict[str, Any]:
    out: dict[str, Any] = {}
    jobs = [(layout, name, setting) for layout in layouts for name, setting in SETTINGS.items()]
    for layout, name, setting in tqdm(jobs, desc="layouts x settings"):
        per_seed: dict[str, dict[int, float]] = {p: {} for p in PAIRINGS}
        kept, accuracy = [], []
        for seed in seeds:
            files = clones(layout, seed, setting, scratch, data_dir)
            for pairing, (agent, partner) in PAIRINGS.items():
                per_seed[pairing][seed] = play(files[agent], files[partner], layout, seed, episodes)
            meta = load_policy(files["h_proxy"]).metadata
            kept.append(meta["best_epoch"])
            accuracy.append(meta["val_accuracy"])
        entry: dict[str, Any] = {"h_proxy_best_epoch_mean": float(np.mean(kept)),
                                 "h_proxy_val_accuracy_mean": float(np.mean(accuracy))}
        for pairing, values in per_seed.items():
            mean, stderr = mean_and_stderr(np.array([values[s] for s in seeds]))
            entry[pairing] = {"mean": mean, "stderr": stderr, "per_seed": {str(s): v for s, v in values.items()},
                              "over_carroll": mean / carroll_mean(layout, pairing)}
        out.setdefault(layout, {})[name] = entry
    return out


def markdown(results: dict[str, Any], seeds: list[int], episodes: int) -> str:
    columns = ["layout", "setting", *(c for p in PAIRINGS for c in (p, f"{p} / Carroll")), "epoch kept", "val acc"]
    rows = []
    for layout, settings in results.items():
        for name, e in settings.items():
            row = {"layout": layout, "setting": name, "epoch kept": f"{e['h_proxy_best_epoch_mean']:.1f}",
                   "val acc": f"{e['h_proxy_val_accuracy_mean']:.3f}"}
            for pairing in PAIRINGS:
                row[pairing] = f"{e[pairing]['mean']:.1f} ± {e[pairing]['stderr']:.1f}"
                row[f"{pairing} / Carroll"] = f"{e[pairing]['over_carroll']:.2f}"
            rows.append(row)
    lines = ["# The clones' early stopping, three ways (`benchmarks/clone_validation.py`)", "",
             f"BC and H_proxy of training seeds {seeds} per setting, played with the unstuck rule, {episodes} episodes"
             " a seed (half in each seat): mean ± SE across seeds, and over Carroll et al.'s mean of the two orders"
             " (REFERENCE §7). `epoch kept` and `val acc` are H_proxy's means over seeds.", "",
             markdown_table(rows, columns)]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--layouts", nargs="+", default=list(STUDY_LAYOUTS), choices=list(STUDY_LAYOUTS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--episodes", type=int, default=20, help="episodes a seed and pairing, half in each seat")
    parser.add_argument("--data-dir", default=os.environ.get("BNASH_DATA_DIR", "data"), help="the human-data cache")
    args = parser.parse_args()
    if args.episodes < 2 or args.episodes % 2:
        parser.error(f"--episodes {args.episodes} must be an even number >= 2 (half in each seat)")
    scratch = Path(tempfile.mkdtemp(prefix="bnash_clones_"))
    try:
        results = measure(args.layouts, args.seeds, args.episodes, args.data_dir, scratch)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    text = markdown(results, args.seeds, args.episodes)
    print(text)
    (RESULTS / "clone_validation.md").write_text(text)
    (RESULTS / "clone_validation.json").write_text(json.dumps(results, indent=1) + "\n")
    print(json.dumps({f"{layout}/{name}/{pairing}": round(e[pairing]["over_carroll"], 2)
                      for layout, settings in results.items() for name, e in settings.items() for pairing in PAIRINGS}))


if __name__ == "__main__":
    main()
