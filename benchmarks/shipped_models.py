"""Every shipped model with its training partner, per layout and training seed, beside the layout's
human-human anchor.

For each ``bnash/models/<layout>/<name>_s<seed>.pt``: PPO_SP with itself, PPO_noop^p with PPO_SP of
the same seed at noop rate p, PPO_BC with BC of the same seed, BC and H_proxy with themselves. 20
episodes of 400 steps each, 10 in each seat (a model trained in both seats; in some kitchens one
seat of a player beside a staying partner cannot score). The anchor is the mean return of the
layout's 2019 human-human games over their first 400 steps (``benchmarks/human_anchors.py``).

Writes ``benchmarks/results/shipped_models.md`` and ``.json``; ends with one JSON line:
``{"<layout>/<name>": {"seeds": [...], "mean": ..., "stderr_across_seeds": ...}, ...}``.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from bnash.env.layouts import load_layout
from bnash.episodes import mean_and_stderr, sparse_returns_in_both_seats
from bnash.policies.artifact import load_policy
from bnash.policies.base import NoopPartner, Policy

MODELS, RESULTS = Path("bnash/models"), Path("benchmarks/results")
FILE = re.compile(r"(?P<name>.+)_s(?P<seed>\d+)\.pt$")


def training_partner(name: str, folder: Path, seed: int) -> Policy:
    """The partner ``name`` trained with (itself for self-play and the clones)."""
    if name.startswith("ppo_noop"):
        return NoopPartner(load_policy(folder / f"ppo_sp_s{seed}.pt"), float(name.removeprefix("ppo_noop")))
    if name == "ppo_bc":
        return load_policy(folder / f"bc_s{seed}.pt")
    return load_policy(folder / f"{name}_s{seed}.pt")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=20, help="episodes per model, half in each seat")
    args = parser.parse_args()
    anchors = json.loads((RESULTS / "human_anchors.json").read_text())
    files = sorted(p for p in MODELS.glob("*/*.pt") if FILE.match(p.name))
    rows: dict[tuple[str, str], dict[int, float]] = {}
    for path in tqdm(files, desc="shipped models"):
        match = FILE.match(path.name)
        assert match is not None
        name, seed, layout = match["name"], int(match["seed"]), path.parent.name
        returns = sparse_returns_in_both_seats(load_layout(layout), load_policy(path),
                                               training_partner(name, path.parent, seed), args.episodes,
                                               np.random.default_rng(seed))
        rows.setdefault((layout, name), {})[seed] = float(returns.mean())
    summary: dict[str, Any] = {}
    lines = ["| layout | model | with | training seeds | mean over seeds | SE across seeds | per seed |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for (layout, name), by_seed in sorted(rows.items()):
        seeds = sorted(by_seed)
        values = np.array([by_seed[s] for s in seeds])
        mean, stderr = mean_and_stderr(values) if len(values) > 1 else (float(values[0]), float("nan"))
        summary[f"{layout}/{name}"] = {"seeds": seeds, "mean": round(mean, 1),
                                       "stderr_across_seeds": None if np.isnan(stderr) else round(stderr, 1),
                                       "per_seed": {str(s): round(by_seed[s], 1) for s in seeds}}
        partner = {"ppo_bc": "BC", "ppo_sp": "itself", "bc": "itself", "h_proxy": "itself"}.get(
            name, f"PPO_SP, noop {name.removeprefix('ppo_noop')}")
        lines.append(f"| {layout} | {name} | {partner} | {len(seeds)} | {mean:.1f} | "
                     f"{'' if np.isnan(stderr) else f'{stderr:.1f}'} | "
                     + ", ".join(f"{by_seed[s]:.0f}" for s in seeds) + " |")
    lines += ["", "PPO_SP in self-play against the layout's human-human games (first 400 steps, mean ± SE across games):", "",
              "| layout | PPO_SP + PPO_SP | human + human | above the anchor |", "| --- | --- | --- | --- |"]
    for layout, anchor in sorted(anchors["anchors"].items()):
        sp = summary.get(f"{layout}/ppo_sp")
        human = anchor["all"]["first_400"]
        sp_text = f"{sp['mean']:.1f}" if sp else "not trained"
        verdict = ("yes" if sp["mean"] > human["mean"] else "**no**") if sp else ""
        lines.append(f"| {layout} | {sp_text} | {human['mean']:.1f} ± {human['stderr']:.1f} | {verdict} |")
    text = "\n".join(lines)
    print(text)
    (RESULTS / "shipped_models.md").write_text(text + "\n")
    (RESULTS / "shipped_models.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
