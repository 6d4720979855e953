"""Every shipped model with its training partner, per layout and training seed, beside the layout's
human-human anchor.

For each ``bnash/models/<layout>/<name>_s<seed>.pt`` of the replication's stages: PPO_SP with itself, PPO_noop^p with PPO_SP of
the same seed at noop rate p, PPO_BC with BC of the same seed, BC and H_proxy with themselves. 20
episodes of 400 steps each, 10 in each seat (a model trained in both seats; in some kitchens one
seat of a player beside a staying partner cannot score). The anchor is the mean return of the
layout's 2019 human-human games over their first 400 steps (``benchmarks/human_anchors.py``).

Every player is built as the experiments build it (:func:`bnash.players.build_player`), so the
clones play with the 2019 unstuck rule where their metadata says so (REFERENCE §4). For the clones
a second column plays the bare files (:func:`bnash.policies.artifact.load_policy`, no rule), which
is how this table was made before.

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

from bnash.config import PlayerConfig
from bnash.env.layouts import load_layout
from bnash.episodes import mean_and_stderr, sparse_returns_in_both_seats
from bnash.players import build_player
from bnash.policies.artifact import load_policy
from bnash.policies.base import Policy
from bnash.tables import markdown_table

MODELS, RESULTS = Path("bnash/models"), Path("benchmarks/results")
FILE = re.compile(r"(?P<name>.+)_s(?P<seed>\d+)\.pt$")


CLONES = ("bc", "h_proxy")
#: The replication's stages (bnash pipeline). The population stages (fcp, ppo_sp_at<steps>, ppo_bias_*,
#: br_*) have other partners and their own tables.
STAGES = ("ppo_sp", "ppo_noop0", "ppo_noop0.25", "ppo_noop0.5", "ppo_noop0.75", "ppo_noop1", "ppo_bc", *CLONES)


def training_partner_spec(name: str) -> str:
    """The policy spec of the partner ``name`` trained with (itself for self-play and the clones)."""
    if name.startswith("ppo_noop"):
        return f"noop(ppo_sp,{name.removeprefix('ppo_noop')})"
    return "bc" if name == "ppo_bc" else name


def as_played(spec: str, layout: str, seed: int) -> Policy:
    """``spec`` for training seed ``seed``, as experiments play it (the clones with their unstuck rule)."""
    return build_player(PlayerConfig(policy=spec), layout, model_seed=seed, models_root=str(MODELS))


def mean_return(layout: str, agent: Policy, partner: Policy, episodes: int, seed: int) -> float:
    return float(sparse_returns_in_both_seats(load_layout(layout), agent, partner, episodes,
                                              np.random.default_rng(seed)).mean())


def across_seeds(by_seed: dict[int, float]) -> tuple[float, float]:
    """Mean and standard error across training seeds (NaN error for one seed)."""
    values = np.array([by_seed[s] for s in sorted(by_seed)])
    return mean_and_stderr(values) if len(values) > 1 else (float(values[0]), float("nan"))


def summarise(rows: dict[tuple[str, str], dict[int, float]], bare: dict[tuple[str, str], dict[int, float]]) -> dict[str, Any]:
    """The figures saved as JSON, per ``<layout>/<name>`` (returns rounded to 0.1)."""
    summary: dict[str, Any] = {}
    for (layout, name), by_seed in sorted(rows.items()):
        seeds = sorted(by_seed)
        mean, stderr = across_seeds(by_seed)
        summary[f"{layout}/{name}"] = {"seeds": seeds, "mean": round(mean, 1),
                                       "stderr_across_seeds": None if np.isnan(stderr) else round(stderr, 1),
                                       "per_seed": {str(s): round(by_seed[s], 1) for s in seeds}}
        if (layout, name) in bare:
            summary[f"{layout}/{name}"]["without_unstuck_mean"] = round(across_seeds(bare[layout, name])[0], 1)
    return summary


def models_table(rows: dict[tuple[str, str], dict[int, float]], bare: dict[tuple[str, str], dict[int, float]]) -> str:
    """A row per (layout, model): its return with its training partner across seeds, the clones' also without the rule."""
    columns = ["layout", "model", "with", "training seeds", "mean over seeds", "SE across seeds", "per seed",
               "clones without the unstuck rule: mean (SE)"]
    table_rows = []
    for (layout, name), by_seed in sorted(rows.items()):
        seeds = sorted(by_seed)
        mean, stderr = across_seeds(by_seed)
        without = ""
        if (layout, name) in bare:
            bare_mean, bare_stderr = across_seeds(bare[layout, name])
            without = f"{bare_mean:.1f}" + ("" if np.isnan(bare_stderr) else f" ({bare_stderr:.1f})")
        partner = {"ppo_bc": "BC", "ppo_sp": "itself", "bc": "itself", "h_proxy": "itself"}.get(
            name, f"PPO_SP, noop {name.removeprefix('ppo_noop')}")
        table_rows.append(dict(zip(columns, [layout, name, partner, len(seeds), f"{mean:.1f}",
                                             "" if np.isnan(stderr) else f"{stderr:.1f}",
                                             ", ".join(f"{by_seed[s]:.0f}" for s in seeds), without], strict=True)))
    return markdown_table(table_rows, columns)


def anchors_table(summary: dict[str, Any], anchors: dict[str, Any]) -> str:
    """Each layout's PPO_SP + PPO_SP (from :func:`summarise`) against its human-human anchor."""
    table_rows = []
    for layout, anchor in sorted(anchors.items()):
        sp = summary.get(f"{layout}/ppo_sp")
        human = anchor["all"]["first_400"]
        table_rows.append({"layout": layout, "PPO_SP + PPO_SP": f"{sp['mean']:.1f}" if sp else "not trained",
                           "human + human": f"{human['mean']:.1f} ± {human['stderr']:.1f}",
                           "above the anchor": ("yes" if sp["mean"] > human["mean"] else "**no**") if sp else ""})
    return markdown_table(table_rows, ["layout", "PPO_SP + PPO_SP", "human + human", "above the anchor"])


def markdown(rows: dict[tuple[str, str], dict[int, float]], bare: dict[tuple[str, str], dict[int, float]],
             summary: dict[str, Any], anchors: dict[str, Any]) -> str:
    """The two tables (no trailing newline): ``rows`` and ``bare`` map (layout, name) to each seed's mean return."""
    return "\n".join([models_table(rows, bare), "",
                      "PPO_SP in self-play against the layout's human-human games (first 400 steps, mean ± SE across games):",
                      "", anchors_table(summary, anchors)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=20, help="episodes per model, half in each seat")
    args = parser.parse_args()
    anchors = json.loads((RESULTS / "human_anchors.json").read_text())
    files = sorted(p for p in MODELS.glob("*/*.pt") if (m := FILE.match(p.name)) and m["name"] in STAGES)
    rows: dict[tuple[str, str], dict[int, float]] = {}
    bare: dict[tuple[str, str], dict[int, float]] = {}  # the clones' files without their unstuck rule
    for path in tqdm(files, desc="shipped models"):
        match = FILE.match(path.name)
        assert match is not None
        name, seed, layout = match["name"], int(match["seed"]), path.parent.name
        agent, partner = as_played(name, layout, seed), as_played(training_partner_spec(name), layout, seed)
        rows.setdefault((layout, name), {})[seed] = mean_return(layout, agent, partner, args.episodes, seed)
        if name in CLONES:
            bare.setdefault((layout, name), {})[seed] = mean_return(layout, load_policy(path), load_policy(path),
                                                                     args.episodes, seed)
    summary = summarise(rows, bare)
    text = markdown(rows, bare, summary, anchors["anchors"])
    print(text)
    (RESULTS / "shipped_models.md").write_text(text + "\n")
    (RESULTS / "shipped_models.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
