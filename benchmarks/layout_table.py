"""The replication on every layout: one table per layout across its training seeds, beside Carroll et al.

Inputs, per layout:
- its ``bnash experiment`` results. cramped_room's are the main job's
  (``benchmarks/results/experiment_results.json`` and ``experiment_run_info.json``); the other
  layouts' are in ``benchmarks/results/layouts/<layout>/`` (``results.json``, ``run_info.json``),
  copied from the output folder of ``bnash experiment env=<layout> bayes_nash.planning=batched``.
- the clones' pairings that ``bnash experiment`` does not play, BC + H_proxy and H_proxy +
  H_proxy. This script plays them as the experiments play their pairings: players built by
  :func:`bnash.players.build_player` (so the clones play with the 2019 unstuck rule, as their
  metadata says), the same harness, episode seeds (seed s plays training seed s's models) and
  episodes as the layout's experiment.

Statistics: mean ± standard error across training seeds of each seed's mean (both seats), the
agent-first and agent-second means beside Carroll et al.'s two player orders, and bnash's mean
over Carroll et al.'s mean of the two orders. The paper's claims are the layout experiment's own
one-sided Welch tests (its ``run_info.json``). Carroll et al.'s numbers:
:mod:`bnash.evaluate.published` (REFERENCE §7).

    python benchmarks/layout_table.py                # plays the clones' pairings, writes the tables
    python benchmarks/layout_table.py --layouts cramped_room

Writes ``benchmarks/results/layouts.md`` and ``layouts.json``; ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from bnash.config import PlayerConfig
from bnash.env.constants import DEFAULT_HORIZON_STEPS
from bnash.env.layouts import STUDY_LAYOUTS
from bnash.episodes import mean_and_stderr
from bnash.evaluate.harness import POSITIONS
from bnash.evaluate.pairings import run_pairing
from bnash.evaluate.published import carroll_mean, carroll_text
from bnash.players import Player
from bnash.tables import markdown_table

RESULTS = Path("benchmarks/results")
MAIN_JOB = "cramped_room"  # its experiment is the main job, whose files are the README's first table

#: (label, Carroll et al.'s pairing or None, where in an experiment's results: (experiment, condition, agent)).
EXPERIMENT_ROWS: list[tuple[str, str | None, tuple[str, str, str]]] = [
    ("PPO_SP + PPO_SP", "PPO_SP + PPO_SP", ("exp1_ppo_sp", "without_human_data", "PPO_SP")),
    ("Bayes-Nash (no human data) + PPO_SP", None, ("exp1_ppo_sp", "without_human_data", "Bayes-Nash")),
    ("PPO_SP + H_proxy", "PPO_SP + H_proxy", ("exp2_h_proxy", "without_human_data", "PPO_SP")),
    ("PPO_noop^0.75 + H_proxy", None, ("exp2_h_proxy", "without_human_data", "PPO_noop0.75")),
    ("Bayes-Nash (no human data) + H_proxy", None, ("exp2_h_proxy", "without_human_data", "Bayes-Nash")),
    ("PPO_BC + H_proxy", "PPO_BC + H_proxy", ("exp2_h_proxy", "with_human_data", "PPO_BC")),
    ("Bayes-Nash (human data) + H_proxy", None, ("exp2_h_proxy", "with_human_data", "Bayes-Nash")),
]
#: The clones' pairings this script plays: (label, Carroll et al.'s pairing, agent spec, partner spec).
CLONE_ROWS = [("BC + H_proxy", "BC + H_proxy", "bc", "h_proxy"),
              ("H_proxy + H_proxy", "H_proxy + H_proxy", "h_proxy", "h_proxy")]
#: The issue's targets: (pairing, what bnash's mean must be against Carroll et al.'s mean).
TARGETS = [("PPO_SP + PPO_SP", "at or above"), ("PPO_BC + H_proxy", "at or above"),
           ("BC + H_proxy", "within 10%"), ("H_proxy + H_proxy", "within 10%")]


def experiment_files(layout: str) -> tuple[Path, Path]:
    if layout == MAIN_JOB:
        return RESULTS / "experiment_results.json", RESULTS / "experiment_run_info.json"
    return RESULTS / "layouts" / layout / "results.json", RESULTS / "layouts" / layout / "run_info.json"


def across_seeds(per_seed: dict[str, float]) -> dict[str, Any]:
    values = np.array([per_seed[s] for s in sorted(per_seed, key=int)])
    mean, stderr = mean_and_stderr(values) if len(values) > 1 else (float(values[0]), None)
    return {"mean": float(mean), "stderr": stderr, "per_seed": per_seed}


def clone_pairings(layout: str, seeds: list[int], episodes_per_seed: int, horizon_steps: int) -> dict[str, Any]:
    """BC + H_proxy and H_proxy + H_proxy on ``layout``, played as the experiments play."""
    out = {}
    for label, _, agent, partner in CLONE_ROWS:
        result = run_pairing(Player(PlayerConfig(policy=agent)), Player(PlayerConfig(policy=partner)), layout,
                             seeds, episodes_per_seed, horizon_steps, parallel=False, gif=False)
        out[label] = {**across_seeds({str(s): m for s, m in result.per_seed_means().items()}),
                      "by_position": {p: m for p, (m, _) in result.by_position().items()}}
    return out


def layout_rows(layout: str, results: dict[str, Any], clones: dict[str, Any]) -> list[dict[str, Any]]:
    """The layout's rows: bnash's figures, Carroll et al.'s beside them where they have one."""
    rows = []
    for label, carroll, (experiment, condition, agent) in EXPERIMENT_ROWS:
        entry = results[experiment][condition][agent]
        rows.append({"pairing": label, "carroll_pairing": carroll, **across_seeds(entry["per_seed"]),
                     "by_position": entry.get("by_position")})
    for label, carroll, _, _ in CLONE_ROWS:
        rows.append({"pairing": label, "carroll_pairing": carroll, **clones[label]})
    for row in rows:
        if row["carroll_pairing"]:
            row["carroll"] = carroll_text(layout, row["carroll_pairing"])
            row["over_carroll"] = row["mean"] / carroll_mean(layout, row["carroll_pairing"])
    return rows


def target_met(kind: str, ratio: float) -> bool:
    return ratio >= 1.0 if kind == "at or above" else abs(ratio - 1.0) <= 0.1


def pairings_table(layout: str, rows: list[dict[str, Any]], human: dict[str, float]) -> str:
    """One layout's table: a row per pairing (:func:`layout_rows`), then the layout's human-human anchor."""
    columns = ["pairing", "bnash", "agent first / second", "per seed", "Carroll et al.", "bnash / Carroll"]
    table_rows = []
    for row in rows:
        seats = row.get("by_position")
        seat_text = " / ".join(f"{seats[p]:.1f}" for p in POSITIONS) if seats else "not kept"
        error = f" ± {row['stderr']:.1f}" if row["stderr"] is not None else ""
        per_seed = ", ".join(f"{v:.0f}" for _, v in sorted(row["per_seed"].items(), key=lambda kv: int(kv[0])))
        ratio = f"{row['over_carroll']:.2f}" if "over_carroll" in row else ""
        table_rows.append(dict(zip(columns, [row["pairing"], f"{row['mean']:.1f}{error}", seat_text, per_seed,
                                             row.get("carroll", ""), ratio], strict=True)))
    table_rows.append({"pairing": "human + human (2019 games, first 400 steps)",
                       "bnash": f"{human['mean']:.1f} ± {human['stderr']:.1f}",
                       "Carroll et al.": carroll_text(layout, "human + human")})
    return markdown_table(table_rows, columns)


def summary_table(tables: dict[str, dict[str, Any]]) -> str:
    """bnash's mean ± SE of each layout and pairing, Carroll et al.'s mean of the two orders in brackets."""
    pairings = ["PPO_SP + PPO_SP", "PPO_SP + H_proxy", "Bayes-Nash (no human data) + H_proxy", "PPO_BC + H_proxy",
                "Bayes-Nash (human data) + H_proxy", "BC + H_proxy", "H_proxy + H_proxy"]
    table_rows = []
    for layout, table in tables.items():
        by_label = {row["pairing"]: row for row in table["rows"]}
        table_row = {"layout": layout}
        for label in pairings:
            row = by_label[label]
            error = f" ± {row['stderr']:.1f}" if row["stderr"] is not None else ""
            carroll = f" ({carroll_mean(layout, row['carroll_pairing']):.1f})" if row["carroll_pairing"] else ""
            table_row[label] = f"{row['mean']:.1f}{error}{carroll}"
        table_rows.append(table_row)
    return markdown_table(table_rows, ["layout", *pairings])


def targets_table(tables: dict[str, dict[str, Any]]) -> str:
    """Each layout's bnash / Carroll on each of the issue's targets, and whether it meets it."""
    columns = {pairing: f"{pairing} {kind} Carroll" for pairing, kind in TARGETS}
    table_rows = []
    for layout, table in tables.items():
        by_label = {row["pairing"]: row for row in table["rows"]}
        table_row = {"layout": layout}
        for pairing, kind in TARGETS:
            ratio = by_label[pairing]["over_carroll"]
            table_row[columns[pairing]] = f"{ratio:.2f}: {'met' if target_met(kind, ratio) else '**missed**'}"
        table_rows.append(table_row)
    return markdown_table(table_rows, ["layout", *columns.values()])


def markdown(tables: dict[str, dict[str, Any]], anchors: dict[str, Any]) -> str:
    lines = ["# The replication on every layout (`benchmarks/layout_table.py`)", "",
             "Sparse team reward per 400-step episode: mean ± standard error across training seeds of each seed's mean"
             " (both seats; episode seed s plays training seed s's models), the agent-first / agent-second means,"
             " and Carroll et al. 2019 (REFERENCE §7; two entries are their two player orders). `bnash / Carroll` is"
             " bnash's mean over the mean of Carroll et al.'s orders. The clones play with the 2019 unstuck rule.", ""]
    for layout, table in tables.items():
        info = table["run_info"]
        # Runs from before the resolved settings were recorded gave only the settings set, and planned per game by default.
        planning = info.get("bayes_nash_resolved", info.get("bayes_nash", {})).get("planning", "per_game")
        lines += [f"## {layout}", "",
                  f"{len(info['seeds'])} training seeds, {info['episodes_per_seed']} episodes a seed and pairing"
                  f" (half in each seat); Bayes-Nash planning `{planning}`; experiment commit"
                  f" `{info['git_commit'][:12]}`.", "",
                  pairings_table(layout, table["rows"], anchors[layout]["all"]["first_400"])]
        claims = info.get("claim_tests", {})
        if claims:
            lines += ["", "The paper's claims, one-sided Welch tests across seeds (Bayes-Nash's per-seed means against"
                      " the factor times the baseline's):", ""]
            for key, tests in claims.items():
                lines.append(f"- {key}: " + "; ".join(f"Bayes-Nash {t['claim']}: p = {t['p']:.3g}" for t in tests))
        lines.append("")
    lines += ["## All layouts", "", "bnash's mean ± SE across training seeds; Carroll et al.'s mean of the two orders in"
              " brackets.", "", summary_table(tables), "", "## The targets", "", targets_table(tables)]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--layouts", nargs="+", default=list(STUDY_LAYOUTS), choices=list(STUDY_LAYOUTS))
    parser.add_argument("--from-results", action="store_true",
                        help="redraw layouts.md from the saved layouts.json, playing nothing")
    args = parser.parse_args()
    anchors = json.loads((RESULTS / "human_anchors.json").read_text())["anchors"]
    tables: dict[str, dict[str, Any]] = {}
    if args.from_results:
        tables = json.loads((RESULTS / "layouts.json").read_text())
    for layout in [] if args.from_results else args.layouts:
        results_path, info_path = experiment_files(layout)
        if not results_path.is_file():
            print(f"{layout}: no experiment results at {results_path}: run bnash experiment env={layout}"
                  " bayes_nash.planning=batched and copy its results.json and run_info.json there")
            continue
        results, info = json.loads(results_path.read_text()), json.loads(info_path.read_text())
        clones = clone_pairings(layout, info["seeds"], info["episodes_per_seed"], DEFAULT_HORIZON_STEPS)
        tables[layout] = {"run_info": info, "rows": layout_rows(layout, results, clones)}
        print(f"{layout}: done", flush=True)
    text = markdown(tables, anchors)
    print(text)
    (RESULTS / "layouts.md").write_text(text)
    (RESULTS / "layouts.json").write_text(json.dumps(tables, indent=1) + "\n")
    print(json.dumps({f"{layout}/{row['pairing']}": round(row["mean"], 1)
                      for layout, table in tables.items() for row in table["rows"]}))


if __name__ == "__main__":
    main()
