"""``bnash experiment``: the paper's experiments, tracked in MLflow and summarised in a figure, a
table and a JSON line.

Experiment 1 pairs every agent with PPO_SP, experiment 2 with H_proxy. Each experiment is one MLflow
parent run with a child run per (condition, agent). The data flows one way: the pairings
(:func:`play_experiment`) give the results, the results the statistics
(:mod:`bnash.evaluate.claims`), and both the report (:func:`result_rows`, :func:`write_report`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Collection
from pathlib import Path
from typing import Any

from bnash import tracking
from bnash.bayes_nash.agent import BayesNashSettings
from bnash.config import ExperimentConfig, PlayerConfig
from bnash.env.layouts import load_layout
from bnash.evaluate.claims import PAPER_CLAIMS, claim_tests, relative_gains
from bnash.evaluate.harness import PairingResult, model_seed_for
from bnash.evaluate.pairings import EvaluationConfigError, check_players, run_pairing
from bnash.evaluate.published import carroll_text
from bnash.evaluate.report import log_pairing, write_pairing_artifacts
from bnash.players import Player, is_bayes_nash, player_params
from bnash.plots import results_bar_chart
from bnash.runtime import provenance
from bnash.tables import markdown_table

#: (experiment, agent) -> its pairing in Carroll et al.'s tables (bnash.evaluate.published), by layout.
CARROLL_PAIRINGS = {
    ("exp1_ppo_sp", "PPO_SP"): "PPO_SP + PPO_SP",
    ("exp2_h_proxy", "PPO_SP"): "PPO_SP + H_proxy",
    ("exp2_h_proxy", "PPO_BC"): "PPO_BC + H_proxy",
}
#: The Bayes-Nash diagnostics each result entry carries: the fallback rate and the game's degeneracy.
DIAGNOSTIC_COLUMNS = ("fallback_rate", "constant_game_share", "identical_rows_share", "mean_payoff_spread",
                      "mean_distinct_robot_sequences")
TABLE_COLUMNS = ["experiment", "condition", "agent", "sparse return", "vs. best baseline", "p (one-sided Welch)",
                 "fallback rate", "constant games", "distinct robot sequences", "Carroll et al."]

Specs = tuple[dict[str, Player], dict[str, list[Player]]]
#: experiment -> condition -> agent -> its entry (:func:`pairing_entry`)
Results = dict[str, dict[str, dict[str, dict[str, Any]]]]


def condition_agents(cfg: ExperimentConfig) -> dict[str, list[PlayerConfig]]:
    """The agents of every condition, each Bayes-Nash one with the experiment's ``bayes_nash`` settings."""
    return {c: [dataclasses.replace(a, bayes_nash=cfg.bayes_nash.apply(a.bayes_nash)) if is_bayes_nash(a) else a
                for a in condition.agents]
            for c, condition in cfg.conditions.items()}


def experiment_specs(cfg: ExperimentConfig) -> Specs:
    """The partners and the agents of every condition, checked (models load) before any episode."""
    layout = load_layout(cfg.env.layout).name
    partners = {name: Player(p, cfg.models_root, cfg.fallback_model_seed) for name, p in cfg.partners.items()}
    conditions = {c: [Player(a, cfg.models_root, cfg.fallback_model_seed) for a in agents]
                  for c, agents in condition_agents(cfg).items()}
    if not partners or not conditions:
        raise EvaluationConfigError("an experiment needs at least one partner and one condition")
    check_players(layout, [*partners.values(), *(a for agents in conditions.values() for a in agents)],
                  cfg.seeds, cfg.episodes_per_seed)
    return partners, conditions


def pairing_entry(result: PairingResult, agent: Player, layout: str, seeds: list[int]) -> dict[str, Any]:
    """One pairing's entry in the results: its statistics, per-seed and per-seat means, model seeds, diagnostics."""
    mean, stderr = result.summary()
    diag = result.diagnostics_summary()
    return {"mean": mean, "stderr": stderr, "per_seed": result.per_seed_means(),
            # the agent in seat 0 or 1: Carroll et al. report the two orders apart
            "by_position": {p: m for p, (m, _) in result.by_position().items()},
            "model_seeds": [model_seed_for(agent, layout, s) for s in seeds],
            **({k: diag[k] for k in DIAGNOSTIC_COLUMNS} if diag else {})}


def play_pairing_run(cfg: ExperimentConfig, names: tuple[str, str], agent: Player, partner: Player, layout: str,
                     parent_id: str) -> PairingResult:
    """One (condition, agent) of an experiment with its partner, as a child run of ``parent_id``."""
    exp_name, condition = names
    params = {"experiment": exp_name, "condition": condition, "agent": player_params(agent.config),
              "partner": player_params(partner.config), "env": dataclasses.asdict(cfg.env),
              "seeds": str(cfg.seeds), "episodes_per_seed": cfg.episodes_per_seed,
              "model_seeds": str(sorted({model_seed_for(agent, layout, s) for s in cfg.seeds}))}
    with tracking.run(cfg.tracking.experiment, f"{exp_name}/{condition}/{agent.name}", params=params,
                      root=cfg.tracking.root, parent_run_id=parent_id,
                      tags={"kind": "experiment_pairing", "condition": condition}) as run_id:
        result = run_pairing(agent, partner, layout, cfg.seeds, cfg.episodes_per_seed, cfg.env.horizon_steps,
                             cfg.parallel, cfg.gif)
        files = write_pairing_artifacts(result, Path(cfg.output_dir) / exp_name / condition / agent.name, layout,
                                        cfg.gif)
        log_pairing(run_id, result, files)
    return result


def play_experiment(cfg: ExperimentConfig, exp_name: str, partner: Player, conditions: dict[str, list[Player]],
                    layout: str, log: Any = print) -> dict[str, dict[str, dict[str, Any]]]:
    """One experiment, ``partner`` with every condition's agents, as one MLflow parent run with its
    Figure 2 bar chart: its results by condition and agent."""
    results: dict[str, dict[str, dict[str, Any]]] = {}
    params = {"config": dataclasses.asdict(cfg), "partner": partner.name}
    with tracking.run(cfg.tracking.experiment, f"{cfg.name}/{exp_name}", params=params, root=cfg.tracking.root,
                      tags={"kind": "experiment", "layout": layout}) as parent_id:
        for condition, agents in conditions.items():
            for agent in agents:
                started = time.time()
                result = play_pairing_run(cfg, (exp_name, condition), agent, partner, layout, parent_id)
                entry = pairing_entry(result, agent, layout, cfg.seeds)
                results.setdefault(condition, {})[agent.name] = entry
                log(f"{exp_name:>13} | {condition:>18} | {agent.name:>14} | {entry['mean']:6.1f} ±"
                    f" {entry['stderr']:4.1f} | {time.time() - started:5.0f} s")
        chart = {c: {a: (e["mean"], e["stderr"]) for a, e in agents.items()} for c, agents in results.items()}
        figure = results_bar_chart(chart, Path(cfg.output_dir) / f"figure2_{exp_name}.png",
                                   f"{exp_name}: agents paired with {partner.name} on {layout}")
        tracking.log_artifact(parent_id, figure)
    return results


def result_rows(results: Results, layout: str, bayes_nash: Collection[str],
                tests: dict[str, list[dict[str, Any]]]) -> list[dict[str, str]]:
    """The results table's rows: each pairing's return, and for Bayes-Nash its gain, tests and diagnostics."""
    gains = relative_gains(results, bayes_nash)
    rows = []
    for exp_name, conditions in results.items():
        for condition, agents in conditions.items():
            test = tests.get(f"{exp_name}/{condition}")
            for agent, e in agents.items():
                gain = gains.get(f"{exp_name}/{condition}/{agent}")
                diag = "fallback_rate" in e
                rows.append({
                    "experiment": exp_name, "condition": condition, "agent": agent,
                    "sparse return": f"{e['mean']:.1f} ± {e['stderr']:.1f}",
                    "vs. best baseline": f"{gain:+.0f}%" if gain is not None else "",
                    "p (one-sided Welch)": ("; ".join(f"{t['claim']}: p = {t['p']:.3g}" for t in test)
                                            if test and agent in bayes_nash else ""),
                    "fallback rate": f"{e['fallback_rate']:.2%}" if diag else "",
                    "constant games": f"{e['constant_game_share']:.1%}" if diag else "",
                    "distinct robot sequences": f"{e['mean_distinct_robot_sequences']:.2f}" if diag else "",
                    "Carroll et al.": carroll_text(layout, CARROLL_PAIRINGS.get((exp_name, agent), "")),
                })
    return rows


def table_note(cfg: ExperimentConfig, seeds_used: list[int]) -> str:
    """What the table's errors and tests are across."""
    note = (f"Mean ± standard error across {len(cfg.seeds)} seeds of each seed's mean over {cfg.episodes_per_seed}"
            " episodes (half in each player position); the one-sided Welch t-tests (scipy) compare those per-seed"
            " means. ")
    return note + ("Episode seed s plays the models of training seed s." if seeds_used == sorted(cfg.seeds) else
                   f"Model seeds used: {seeds_used} (fallback_model_seed={cfg.fallback_model_seed}): the seeds vary"
                   " the episodes, not the training, so the errors and tests are not across training seeds.")


def write_report(cfg: ExperimentConfig, layout: str, results: Results, rows: list[dict[str, str]],
                 tests: dict[str, list[dict[str, Any]]], wall_clock_s: float) -> str:
    """``results_table.md``, ``results.json`` and ``run_info.json`` in the output folder; the table's text."""
    out_dir = Path(cfg.output_dir)
    seeds_used = sorted({m for exp in results.values() for cond in exp.values() for e in cond.values()
                         for m in e["model_seeds"]})
    claims = "\n".join(f"- {k}: {v}" for k, v in PAPER_CLAIMS.items() if v)
    table = f"{table_note(cfg, seeds_used)}\n\n{markdown_table(rows, TABLE_COLUMNS)}"
    (out_dir / "results_table.md").write_text(f"{table}\n\nPaper's claims:\n{claims}\n")
    (out_dir / "results.json").write_text(json.dumps(results, indent=2))
    # What the README's wall-clock and setting figures rest on.
    (out_dir / "run_info.json").write_text(json.dumps({
        "wall_clock_s": round(wall_clock_s, 1), "seeds": list(cfg.seeds), "model_seeds_used": seeds_used,
        "episodes_per_seed": cfg.episodes_per_seed, "layout": layout, "git_commit": provenance.git_commit(),
        "bayes_nash": cfg.bayes_nash.given(), "claim_tests": tests,
        # Every setting as the agents ran it, defaults included (a default can change: planning did).
        "bayes_nash_resolved": dataclasses.asdict(cfg.bayes_nash.apply(BayesNashSettings())),
    }, indent=2))
    return f"{table}\n\nPaper's claims:\n{claims}"


def experiment_command(cfg: ExperimentConfig, log: Any = print, specs: Specs | None = None) -> Results:
    """``bnash experiment``: every (experiment, condition, agent); returns the results.

    ``specs`` are :func:`experiment_specs`' result when the caller has checked them already.
    """
    layout = load_layout(cfg.env.layout).name
    partners, conditions = experiment_specs(cfg) if specs is None else specs
    Path(cfg.output_dir).mkdir(parents=True, exist_ok=True)
    start = time.time()
    results = {exp_name: play_experiment(cfg, exp_name, partner, conditions, layout, log)
               for exp_name, partner in partners.items()}
    bayes_nash = {a.name for agents in conditions.values() for a in agents if a.is_bayes_nash}
    tests = claim_tests(results, bayes_nash)
    report = write_report(cfg, layout, results, result_rows(results, layout, bayes_nash, tests), tests,
                          time.time() - start)
    log("\n" + report)
    log(f"figures and table in {cfg.output_dir} ({time.time() - start:.0f} s)")
    return results
