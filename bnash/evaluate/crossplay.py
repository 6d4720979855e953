"""The cross-play matrix, ``bnash crossplay``: every agent with every partner, in both seats over seeds.

The rows are the agents; the columns are the same agents, then the extra partners (random, stay).
A cell is one pairing evaluated by the harness (:func:`bnash.evaluate.harness.evaluate_pairing`):
each episode seed's mean over its episodes in both seats, then mean ± standard error across
seeds. With ``parallel`` each cell is one Ray task (:func:`bnash.evaluate.parallel.ray_pairings`),
so the cells spread over a cluster as a sweep's jobs do; a cell's result does not depend on where
it ran.

Players are :class:`bnash.players.Player` (built by :func:`bnash.players.build_player`, as in
``bnash experiment``). A player whose models are missing for some episode seed (after
``fallback_model_seed``, whose own files must exist too) is named with the harness's
:class:`MissingModelError` message, the one ``bnash experiment`` stops with; its cells are blank
(NaN) in the heatmap and the tables, and the other cells run.

Files in the output folder, also the artifacts of one MLflow run whose params are every setting:
``crossplay.png`` (the heatmap), ``crossplay.md`` (the matrix, and by seat), ``crossplay.csv`` (one
row per cell) and ``crossplay.json`` (all of it, with each cell's per-seed means and seconds).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import re
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from bnash import tracking
from bnash.config import CrossplayConfig
from bnash.env.layouts import load_layout
from bnash.evaluate.harness import POSITIONS, MissingModelError, PairingResult, model_seed_for
from bnash.evaluate.pairings import EvaluationConfigError, check_players
from bnash.evaluate.parallel import ray_pairings, timed_pairing, use_ray
from bnash.players import Player, check_player, player_params, shipped_names
from bnash.plots import crossplay_heatmap_png
from bnash.runtime import provenance
from bnash.tables import markdown_table

OUTPUT_FILES = ("crossplay.png", "crossplay.md", "crossplay.csv", "crossplay.json")
DEFAULT_OUTPUT_ROOT = Path("outputs/crossplay")  # output_dir=None: <this>/<layout>
_METRIC_UNSAFE = re.compile(r"[^\w\-. /:]")  # characters MLflow refuses in a metric name


def missing_models(player: Player, layout: str, seeds: Sequence[int]) -> str | None:
    """The harness's :class:`MissingModelError` message for the first episode seed whose models
    are missing (the fallback seed's files included); None when every seed can play."""
    try:
        for seed in seeds:
            model_seed_for(player, layout, seed)
    except MissingModelError as err:
        return str(err)
    return None


Cell = tuple[Player, Player]  # (agent, partner)


@dataclass
class CrossplayPlan:
    """What ``bnash crossplay`` runs, checked before any episode.

    Attributes:
        layout: the kitchen's canonical name.
        agents: the rows.
        partners: the columns: the agents, then the extra partners.
        missing: player name -> the message saying which model files it lacks (its cells are blank).
        output_dir: where the files go.
    """

    layout: str
    agents: list[Player]
    partners: list[Player]
    missing: dict[str, str]
    output_dir: Path

    def cells(self) -> list[Cell]:
        """Every (agent, partner) that can run, those with the most Bayes-Nash players first: the
        slowest cells start first, so the last to finish are short."""
        cells = [(a, p) for a in self.agents for p in self.partners
                 if a.name not in self.missing and p.name not in self.missing]
        return sorted(cells, key=lambda cell: -sum(p.is_bayes_nash for p in cell))


def output_dir(cfg: CrossplayConfig, layout: str) -> Path:
    return Path(cfg.output_dir) if cfg.output_dir is not None else DEFAULT_OUTPUT_ROOT / layout


def plan_crossplay(cfg: CrossplayConfig) -> CrossplayPlan:
    """Check every setting and build every player whose models exist, before any episode.

    Raises:
        EvaluationConfigError (or the ValueError of a layout, policy or Bayes-Nash setting): naming
            the bad value and what is allowed.
    """
    layout = load_layout(cfg.env.layout).name
    check_players(layout, [], cfg.seeds, cfg.episodes_per_seed)  # the seeds and the episode count
    if not cfg.agents:
        raise EvaluationConfigError("agents is empty: give at least one player, e.g. agents=[{name:PPO_SP,policy:ppo_sp}]")
    if cfg.cpus_per_cell <= 0:
        raise EvaluationConfigError(f"cpus_per_cell must be a positive number of Ray CPUs, got {cfg.cpus_per_cell}")
    agents = [Player(p, cfg.models_root, cfg.fallback_model_seed) for p in cfg.agents]
    players = agents + [Player(p, cfg.models_root, cfg.fallback_model_seed) for p in cfg.extra_partners]
    names = [p.name for p in players]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise EvaluationConfigError(f"player names must differ, {twice} stand twice in agents and extra_partners:"
                                    " give each player its own name=")
    slashed = [n for n in names if "/" in n]
    if slashed:
        raise EvaluationConfigError(f"player names may not hold '/' (it joins agent/partner in the results): {slashed}")
    for player in players:
        check_player(player.config)  # a bad kind, class or number, even for a player whose models are missing
    missing = {p.name: m for p in players if (m := missing_models(p, layout, cfg.seeds)) is not None}
    check_players(layout, [p for p in players if p.name not in missing], cfg.seeds, cfg.episodes_per_seed)
    out = output_dir(cfg, layout)
    earlier = [f for f in OUTPUT_FILES if (out / f).exists()]
    if earlier and not cfg.overwrite:
        raise EvaluationConfigError(f"output_dir {out} already holds {', '.join(earlier)} of an earlier crossplay:"
                                    " overwrite=true replaces them, or give another output_dir")
    plan = CrossplayPlan(layout, agents, players, missing, out)
    if not plan.cells():
        raise EvaluationConfigError(f"no cell can run, every agent or partner lacks models: {'; '.join(missing.values())}")
    return plan


def run_cells(plan: CrossplayPlan, cfg: CrossplayConfig) -> Iterator[tuple[Cell, PairingResult, dict[str, float]]]:
    """Evaluate every runnable cell, one Ray task each with ``parallel`` (else in turn here);
    yields ``(cell, result, {seconds, cpu_seconds})`` as each cell finishes."""
    cells = plan.cells()
    args = (plan.layout, list(cfg.seeds), cfg.episodes_per_seed // 2, cfg.env.horizon_steps)
    done: Iterator[tuple[int, tuple[PairingResult, float, float]]]
    if use_ray(cfg.parallel):
        done = ray_pairings(cells, *args, num_cpus_per_pairing=cfg.cpus_per_cell)
    else:
        done = ((i, timed_pairing(a, p, *args)) for i, (a, p) in enumerate(cells))
    for i, (result, seconds, cpu_seconds) in done:
        yield cells[i], result, {"seconds": round(seconds, 2), "cpu_seconds": round(cpu_seconds, 2)}


def crossplay_params(cfg: CrossplayConfig, plan: CrossplayPlan) -> dict[str, Any]:
    """Every setting, nested so that tracking flattens it to one param each (``agents.3.policy``,
    ``agents.9.bayes_nash.k``, ``env.layout``, ``seeds``, ...)."""
    settings = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("agents", "extra_partners")}
    settings["output_dir"] = str(plan.output_dir)
    settings["agents"] = {str(i): player_params(p.config) for i, p in enumerate(plan.agents)}
    settings["extra_partners"] = {str(i): player_params(p.config)
                                  for i, p in enumerate(plan.partners[len(plan.agents):])}
    return settings


def _cell_entry(agent: str, partner: str, result: PairingResult | None, timing: dict[str, float],
                missing: dict[str, str]) -> dict[str, Any]:
    if result is None:
        why = "; ".join(missing[n] for n in dict.fromkeys((agent, partner)) if n in missing)
        return {"agent": agent, "partner": partner, "mean": None, "stderr": None, "missing": why}
    mean, stderr = result.summary()
    return {"agent": agent, "partner": partner, "mean": mean, "stderr": stderr,
            "by_position": {pos: m for pos, (m, _) in result.by_position().items()},
            "per_seed": {str(s): m for s, m in result.per_seed_means().items()},
            "episodes": sum(len(u.sparse_returns) for u in result.units), **timing, "missing": None}


def _note(cfg: CrossplayConfig, plan: CrossplayPlan, fallback: dict[str, list[int]]) -> str:
    note = (f"Sparse team return per {cfg.env.horizon_steps}-step episode on {plan.layout}: the agent (row) with"
            f" the partner (column), mean ± standard error across {len(cfg.seeds)} episode seeds {list(cfg.seeds)}"
            f" of each seed's mean over {cfg.episodes_per_seed} episodes ({cfg.episodes_per_seed // 2} in each seat).")
    if fallback:
        note += (f" Fallback: where an episode seed's models are not shipped, the models of training seed"
                 f" {cfg.fallback_model_seed} play (fallback_model_seed={cfg.fallback_model_seed}), for "
                 + ", ".join(f"{n} (episode seeds {s})" for n, s in fallback.items())
                 + "; for those the seeds vary the episodes, not the training.")
    else:
        note += " Episode seed s plays the models of training seed s."
    for name, why in plan.missing.items():
        note += f"\n\nBlank: the cells of {name}. {why}"
    return note


def write_crossplay(cfg: CrossplayConfig, plan: CrossplayPlan, entries: dict[tuple[str, str], dict[str, Any]],
                    info: dict[str, Any]) -> list[Path]:
    """The heatmap, the Markdown matrix (and by seat), one CSV row per cell and the JSON of all."""
    out = plan.output_dir
    out.mkdir(parents=True, exist_ok=True)
    rows, cols = [a.name for a in plan.agents], [p.name for p in plan.partners]
    mean = np.array([[entries[r, c]["mean"] if entries[r, c]["mean"] is not None else np.nan for c in cols] for r in rows])
    stderr = np.array([[entries[r, c]["stderr"] if entries[r, c]["stderr"] is not None else np.nan for c in cols]
                       for r in rows])
    heatmap = crossplay_heatmap_png(mean, stderr, rows, cols, out / "crossplay.png",
                                    f"Cross-play on {plan.layout}: sparse team return of the agent (row) with the"
                                    f" partner (column), both seats, {len(cfg.seeds)} seeds")

    def matrix(cell: Callable[[dict[str, Any]], str]) -> str:
        table = [{"agent ↓ partner →": r, **{c: cell(entries[r, c]) if entries[r, c]["mean"] is not None else ""
                                            for c in cols}} for r in rows]
        return markdown_table(table, ["agent ↓ partner →", *cols])

    both = matrix(lambda e: f"{e['mean']:.1f} ± {e['stderr']:.1f}")
    by_seat = matrix(lambda e: " / ".join(f"{e['by_position'][p]:.0f}" for p in POSITIONS))
    (out / "crossplay.md").write_text(f"{info['note']}\n\n{both}\n\nBy seat: the agent in seat 0 / in seat 1, the mean"
                                      f" of each seed's episodes in that seat.\n\n{by_seat}\n")
    with (out / "crossplay.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, ["agent", "partner", "mean", "stderr", *POSITIONS, "episodes", "seconds", "cpu_seconds",
                                    "missing"])
        writer.writeheader()
        for r in rows:
            for c in cols:
                e = entries[r, c]
                writer.writerow({**{k: e.get(k) for k in writer.fieldnames}, **e.get("by_position", {})})
    (out / "crossplay.json").write_text(json.dumps({
        **info, "agents": rows, "partners": cols,
        "mean": [[None if np.isnan(v) else v for v in row] for row in mean.tolist()],
        "cells": [entries[r, c] for r in rows for c in cols],
    }, indent=1))
    return [heatmap, out / "crossplay.md", out / "crossplay.csv", out / "crossplay.json"]


def _metric_name(agent: str, partner: str, what: str) -> str:
    return f"crossplay/{_METRIC_UNSAFE.sub('_', agent)}/{_METRIC_UNSAFE.sub('_', partner)}/{what}"


def crossplay_command(cfg: CrossplayConfig, plan: CrossplayPlan, log: Callable[[str], None] = tqdm.write) -> dict[str, Any]:
    """``bnash crossplay`` on a checked plan (:func:`plan_crossplay`): runs every cell, writes the
    files, logs one MLflow run; returns the command's JSON line."""
    start = time.time()
    for name, why in plan.missing.items():
        blank = sum(name in (a.name, p.name) for a in plan.agents for p in plan.partners)
        log(f"bnash crossplay: {why} (its {blank} cells stay blank)")
    seeds = list(cfg.seeds)
    with_models = [p for p in plan.partners if p.name not in plan.missing and shipped_names(p.config)]  # not random, stay
    played = {p.name: [model_seed_for(p, plan.layout, seed) for seed in seeds] for p in with_models}
    fallback = {n: [s for s, m in zip(seeds, ms, strict=True) if m != s] for n, ms in played.items()}
    fallback = {n: s for n, s in fallback.items() if s}
    done: dict[tuple[str, str], dict[str, Any]] = {}
    with tracking.run(cfg.tracking.experiment, f"{cfg.name}/{plan.layout}", params=crossplay_params(cfg, plan),
                      root=cfg.tracking.root, tags={"kind": "crossplay", "layout": plan.layout}) as run_id:
        cells = plan.cells()
        with tqdm(total=len(cells), desc=f"crossplay {plan.layout}", unit="cell") as bar:
            for (agent, partner), result, timing in run_cells(plan, cfg):
                done[agent.name, partner.name] = _cell_entry(agent.name, partner.name, result, timing, plan.missing)
                mean, stderr = result.summary()
                log(f"{agent.name:>18} + {partner.name:<18} {mean:6.1f} ± {stderr:5.1f}  {timing['seconds']:6.1f} s"
                    f" ({timing['cpu_seconds']:.1f} s CPU)")
                bar.update()
        entries = {(a.name, p.name): done.get((a.name, p.name)) or _cell_entry(a.name, p.name, None, {}, plan.missing)
                   for a in plan.agents for p in plan.partners}  # in the matrix's order, blanks included
        wall_clock = round(time.time() - start, 1)
        info = {"note": _note(cfg, plan, fallback), "layout": plan.layout, "seeds": seeds,
                "episodes_per_seed": cfg.episodes_per_seed, "horizon_steps": cfg.env.horizon_steps,
                "fallback_model_seed": cfg.fallback_model_seed, "model_seeds_played": played, "fallback": fallback,
                "missing": plan.missing, "wall_clock_s": wall_clock,
                "cells_cpu_s": round(sum(e["cpu_seconds"] for e in done.values()), 1), "git_commit": provenance.git_commit()}
        files = write_crossplay(cfg, plan, entries, info)
        metrics = {"crossplay/cells_run": len(cells), "crossplay/cells_blank": len(entries) - len(cells),
                   "crossplay/wall_clock_s": wall_clock}
        for (a, p), e in entries.items():
            if e["mean"] is not None:
                metrics[_metric_name(a, p, "sparse_return")] = e["mean"]
                metrics[_metric_name(a, p, "sparse_return_stderr")] = e["stderr"]
        tracking.log_metrics(run_id, metrics, step=0)
        for f in files:
            tracking.log_artifact(run_id, f)
    log(f"crossplay on {plan.layout}: {len(cells)} cells in {wall_clock:.0f} s; files in {plan.output_dir}")
    line: dict[str, Any] = {"layout": plan.layout}
    line |= {f"{a}/{p}": None if e["mean"] is None else {"mean": round(e["mean"], 2), "stderr": round(e["stderr"], 2)}
             for (a, p), e in entries.items()}
    return line | {"model_seeds": sorted({m for ms in played.values() for m in ms}), "fallback": fallback,
                   "missing": sorted(plan.missing), "run_id": run_id, "wall_clock_s": wall_clock}
