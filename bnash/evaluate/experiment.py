"""The evaluation commands: one pairing (``bnash evaluate``) and the paper's experiments
(``bnash experiment``), tracked in MLflow and summarised in a figure, a table and a JSON line.

Experiment 1 pairs every agent with PPO_SP, experiment 2 with H_proxy. Each experiment is one
MLflow parent run with a child run per (condition, agent).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Collection
from pathlib import Path
from typing import Any

import numpy as np

from bnash import sweeps, tracking
from bnash.config import EvaluateConfig, ExperimentConfig, PlayerConfig
from bnash.env.layouts import load_layout
from bnash.evaluate.harness import MissingModelError, PairingResult, evaluate_pairing, model_seed_for
from bnash.evaluate.parallel import ray_unit_runner, use_ray
from bnash.evaluate.published import carroll_text
from bnash.evaluate.report import format_table, log_pairing, pairing_metrics, write_pairing_artifacts
from bnash.players import Player, check_player, is_bayes_nash, player_params, used_settings
from bnash.plots import results_bar_chart

#: The paper's claims and Carroll et al.'s numbers (REFERENCE §3), printed beside the results.
PAPER_CLAIMS = {
    "exp2_h_proxy/without_human_data": "Bayes-Nash > 40% above PPO_SP and PPO_noop",
    "exp2_h_proxy/with_human_data": "Bayes-Nash about 5% above PPO_BC",
    "exp1_ppo_sp/without_human_data": "Bayes-Nash slightly above PPO_SP",
    "exp1_ppo_sp/with_human_data": "",
}
#: (experiment, agent) -> its pairing in Carroll et al.'s tables (bnash.evaluate.published), by layout.
CARROLL_PAIRINGS = {
    ("exp1_ppo_sp", "PPO_SP"): "PPO_SP + PPO_SP",
    ("exp2_h_proxy", "PPO_SP"): "PPO_SP + H_proxy",
    ("exp2_h_proxy", "PPO_BC"): "PPO_BC + H_proxy",
}


#: The Bayes-Nash diagnostics each result entry carries: the fallback rate and the game's degeneracy.
DIAGNOSTIC_COLUMNS = ("fallback_rate", "constant_game_share", "identical_rows_share", "mean_payoff_spread",
                      "mean_distinct_robot_sequences")


class EvaluationConfigError(ValueError):
    """A bad evaluation config value, found before any episode runs."""


def check_players(layout: str, players: list[Player], seeds: list[int], episodes_per_seed: int) -> None:
    """Build every player once and check the counts: all errors come before any episode."""
    load_layout(layout)
    if not seeds:
        raise EvaluationConfigError("seeds is empty: give at least one seed")
    if negative := [s for s in seeds if s < 0]:
        raise EvaluationConfigError(f"seeds {list(seeds)} has negative seeds {negative}: seeds are integers >= 0")
    if episodes_per_seed < 2 or episodes_per_seed % 2:
        raise EvaluationConfigError(
            f"episodes_per_seed must be an even number >= 2 (half in each position), got {episodes_per_seed}"
        )
    for player in players:
        try:
            check_player(player.config)  # a bad kind, class or number before any model file is looked for
        except ValueError as err:
            raise EvaluationConfigError(str(err)) from err
        try:
            model_seeds = sorted({model_seed_for(player, layout, s) for s in seeds})
        except MissingModelError as err:
            raise EvaluationConfigError(str(err)) from err
        for model_seed in model_seeds:
            try:
                player.build(layout, model_seed)
            except (ValueError, FileNotFoundError) as err:
                raise EvaluationConfigError(f"{player.name}: {err}") from err


EPISODES_TIME_METRIC = "eval/episodes_s"  # seconds the pairing's episodes took, without set-up and tracking


def _runner(parallel: bool) -> Callable[..., Any] | None:
    return ray_unit_runner() if use_ray(parallel) else None


def run_pairing(agent: Player, partner: Player, layout: str, seeds: list[int], episodes_per_seed: int,
                horizon_steps: int, parallel: bool, gif: bool) -> PairingResult:
    return evaluate_pairing(agent, partner, layout, seeds, episodes_per_seed // 2, horizon_steps, _runner(parallel),
                            keep_first_states=gif)


def evaluate_players(cfg: EvaluateConfig) -> tuple[Player, Player]:
    """``bnash evaluate``'s agent and partner, their models where ``cfg`` says."""
    return (Player(cfg.agent, cfg.models_root, cfg.fallback_model_seed),
            Player(cfg.partner, cfg.models_root, cfg.fallback_model_seed))


def evaluate_command(cfg: EvaluateConfig, log: Any = print, job_key: str | None = None,
                     parent_run_id: str | None = None) -> dict[str, Any]:
    """``bnash evaluate``: runs, logs and returns the summary of one pairing.

    In a sweep, ``job_key`` (the job's overrides) tags the run and ``parent_run_id`` is the
    sweep's run; with ``skip_finished`` a job whose run already FINISHED is skipped. The pair is the
    job's stable key: a job re-run under the same parent (its node died) continues the run its first
    attempt opened, or is skipped if that run FINISHED, so a job never leaves two runs.
    """
    agent, partner = evaluate_players(cfg)
    layout = load_layout(cfg.env.layout).name
    # Each player's settings as it was built: a user's class logs no policy spec, a policy no Bayes-Nash k.
    config = dataclasses.asdict(cfg) | {"agent": used_settings(cfg.agent), "partner": used_settings(cfg.partner)}
    params = {"config": config, "agent": agent.name, "partner": partner.name}
    run_name = f"{agent.name}+{partner.name}" + (f" [{job_key}]" if job_key else "")
    if cfg.skip_finished and job_key:
        done = sweeps.finished_job(cfg.tracking.experiment, job_key, cfg.tracking.root)
        if done:
            log(f"skipping {run_name}: run {done} already FINISHED")
            return {"agent": agent.name, "partner": partner.name, "skipped": True, "run_id": done}
    earlier = (sweeps.job_run(cfg.tracking.experiment, parent_run_id, job_key, cfg.tracking.root, cfg.skip_finished)
               if job_key and parent_run_id else None)
    if earlier is not None and earlier.status == "FINISHED":
        log(f"skipping {run_name}: an earlier attempt's run {earlier.run_id} FINISHED")
        return {"agent": agent.name, "partner": partner.name, "skipped": True, "run_id": earlier.run_id}
    tags = {"kind": "evaluate", "layout": layout, **(sweeps.job_tags(job_key) if job_key else {})}
    if earlier is not None:
        tags[sweeps.ATTEMPT_TAG] = str(int(earlier.tags.get(sweeps.ATTEMPT_TAG, "1")) + 1)
    start = time.time()
    # The params ride with the metrics: a sweep's evaluation jobs are short, and a round trip fewer
    # to a tracking server is a tenth of such a job's overhead.
    with tracking.run(cfg.tracking.experiment, run_name, params=params, root=cfg.tracking.root, tags=tags,
                      parent_run_id=parent_run_id, resume_run_id=earlier.run_id if earlier else None,
                      params_with_metrics=True) as run_id:
        episodes_started = time.perf_counter()
        result = run_pairing(agent, partner, layout, cfg.seeds, cfg.episodes_per_seed, cfg.env.horizon_steps, cfg.parallel,
                             cfg.gif)
        # The job's own time, apart from its set-up and tracking: what a sweep's overhead is measured against.
        episodes_s = time.perf_counter() - episodes_started
        files = write_pairing_artifacts(result, Path(cfg.output_dir) / run_id, layout, cfg.gif)
        log_pairing(run_id, result, files, {EPISODES_TIME_METRIC: episodes_s})
    mean, stderr = result.summary()
    log(f"{run_name} on {layout}: sparse return {mean:.1f} ± {stderr:.1f} over {len(cfg.seeds)} seeds"
        f" ({cfg.episodes_per_seed} episodes each), {time.time() - start:.0f} s")
    return {"agent": agent.name, "partner": partner.name, "mean": mean, "stderr": stderr, "run_id": run_id,
            **{k: v for k, v in pairing_metrics(result).items() if k.startswith("bnash/")}}


Specs = tuple[dict[str, Player], dict[str, list[Player]]]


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


def experiment_command(cfg: ExperimentConfig, log: Any = print, specs: Specs | None = None) -> dict[str, Any]:
    """``bnash experiment``: every (experiment, condition, agent); returns the results dict.

    ``specs`` are :func:`experiment_specs`' result when the caller has checked them already.
    """
    layout = load_layout(cfg.env.layout).name
    partners, conditions = experiment_specs(cfg) if specs is None else specs
    out_dir = Path(cfg.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[str, dict[str, dict[str, Any]]]] = {}
    rows = []
    start = time.time()
    for exp_name, partner in partners.items():
        params = {"config": dataclasses.asdict(cfg), "partner": partner.name}
        with tracking.run(cfg.tracking.experiment, f"{cfg.name}/{exp_name}", params=params, root=cfg.tracking.root,
                          tags={"kind": "experiment", "layout": layout}) as parent_id:
            chart: dict[str, dict[str, tuple[float, float]]] = {}
            for condition, agents in conditions.items():
                for agent in agents:
                    t0 = time.time()
                    child_params = {"experiment": exp_name, "condition": condition, "agent": player_params(agent.config),
                                    "partner": player_params(partner.config), "env": dataclasses.asdict(cfg.env),
                                    "seeds": str(cfg.seeds), "episodes_per_seed": cfg.episodes_per_seed,
                                    "model_seeds": str(sorted({model_seed_for(agent, layout, s) for s in cfg.seeds}))}
                    with tracking.run(cfg.tracking.experiment, f"{exp_name}/{condition}/{agent.name}",
                                      params=child_params, root=cfg.tracking.root, parent_run_id=parent_id,
                                      tags={"kind": "experiment_pairing", "condition": condition}) as run_id:
                        result = run_pairing(agent, partner, layout, cfg.seeds, cfg.episodes_per_seed,
                                             cfg.env.horizon_steps, cfg.parallel, cfg.gif)
                        files = write_pairing_artifacts(result, out_dir / exp_name / condition / agent.name, layout,
                                                        cfg.gif)
                        log_pairing(run_id, result, files)
                    mean, stderr = result.summary()
                    chart.setdefault(condition, {})[agent.name] = (mean, stderr)
                    diag = result.diagnostics_summary()
                    entry = {"mean": mean, "stderr": stderr, "per_seed": result.per_seed_means(),
                             # the agent in seat 0 or 1: Carroll et al. report the two orders apart
                             "by_position": {p: m for p, (m, _) in result.by_position().items()},
                             "model_seeds": [model_seed_for(agent, layout, s) for s in cfg.seeds],
                             **({k: diag[k] for k in DIAGNOSTIC_COLUMNS} if diag else {})}
                    results.setdefault(exp_name, {}).setdefault(condition, {})[agent.name] = entry
                    rows.append({
                        "experiment": exp_name, "condition": condition, "agent": agent.name,
                        "sparse return": f"{mean:.1f} ± {stderr:.1f}",
                        "vs. best baseline": "",
                        "p (one-sided Welch)": "",
                        "fallback rate": f"{diag['fallback_rate']:.2%}" if diag else "",
                        "constant games": f"{diag['constant_game_share']:.1%}" if diag else "",
                        "distinct robot sequences": f"{diag['mean_distinct_robot_sequences']:.2f}" if diag else "",
                        "Carroll et al.": carroll_text(layout, CARROLL_PAIRINGS.get((exp_name, agent.name), "")),
                    })
                    log(f"{exp_name:>13} | {condition:>18} | {agent.name:>14} | {mean:6.1f} ± {stderr:4.1f}"
                        f" | {time.time() - t0:5.0f} s")
            figure = results_bar_chart(chart, out_dir / f"figure2_{exp_name}.png",
                                       f"{exp_name}: agents paired with {partner.name} on {layout}")
            tracking.log_artifact(parent_id, figure)
    bayes_nash = {a.name for agents in conditions.values() for a in agents if a.is_bayes_nash}
    _fill_relative_gains(rows, results, bayes_nash)
    tests = claim_tests(results, bayes_nash)
    for row in rows:
        test = tests.get(f"{row['experiment']}/{row['condition']}")
        if test and row["agent"] in bayes_nash:
            row["p (one-sided Welch)"] = "; ".join(f"{t['claim']}: p = {t['p']:.3g}" for t in test)
    table = format_table(rows, ["experiment", "condition", "agent", "sparse return", "vs. best baseline",
                                "p (one-sided Welch)", "fallback rate", "constant games", "distinct robot sequences",
                                "Carroll et al."])
    seeds_used = sorted({m for exp in results.values() for cond in exp.values() for e in cond.values()
                         for m in e["model_seeds"]})
    note = (f"Mean ± standard error across {len(cfg.seeds)} seeds of each seed's mean over {cfg.episodes_per_seed}"
            " episodes (half in each player position); the one-sided Welch t-tests (scipy) compare those per-seed"
            " means. ")
    note += ("Episode seed s plays the models of training seed s." if seeds_used == sorted(cfg.seeds) else
             f"Model seeds used: {seeds_used} (fallback_model_seed={cfg.fallback_model_seed}): the seeds vary the"
             " episodes, not the training, so the errors and tests are not across training seeds.")
    claims = "\n".join(f"- {k}: {v}" for k, v in PAPER_CLAIMS.items() if v)
    table = f"{note}\n\n{table}"
    (out_dir / "results_table.md").write_text(f"{table}\n\nPaper's claims:\n{claims}\n")
    (out_dir / "results.json").write_text(json.dumps(results, indent=2))
    # What the README's wall-clock and setting figures rest on.
    (out_dir / "run_info.json").write_text(json.dumps({
        "wall_clock_s": round(time.time() - start, 1), "seeds": list(cfg.seeds), "model_seeds_used": seeds_used,
        "episodes_per_seed": cfg.episodes_per_seed, "layout": layout, "git_commit": tracking.git_commit(),
        "bayes_nash": cfg.bayes_nash.given(), "claim_tests": tests,
    }, indent=2))
    log("\n" + table + "\n\nPaper's claims:\n" + claims)
    log(f"figures and table in {out_dir} ({time.time() - start:.0f} s)")
    return results


#: Each claim of the paper as one-sided tests: (condition key, baseline agent, factor): Bayes-Nash's
#: per-seed means against ``factor`` x the baseline's.
CLAIM_TESTS = {
    "exp2_h_proxy/without_human_data": [("PPO_SP", 1.4), ("PPO_noop0.75", 1.4), ("PPO_SP", 1.0), ("PPO_noop0.75", 1.0)],
    "exp2_h_proxy/with_human_data": [("PPO_BC", 1.0)],
    "exp1_ppo_sp/without_human_data": [("PPO_SP", 1.0)],
}


def claim_tests(results: dict[str, Any], bayes_nash: Collection[str]) -> dict[str, list[dict[str, Any]]]:
    """Welch's t-test (one-sided, scipy) of each claim: Bayes-Nash > factor x baseline, per-seed means.

    ``bayes_nash`` names the Bayes-Nash agents; each condition's first one is tested."""
    from scipy import stats

    out: dict[str, list[dict[str, Any]]] = {}
    for key, checks in CLAIM_TESTS.items():
        exp, cond = key.split("/")
        agents = results.get(exp, {}).get(cond, {})
        bayes = next((v for a, v in agents.items() if a in bayes_nash), None)
        for baseline, factor in checks:
            if bayes is None or baseline not in agents or len(bayes["per_seed"]) < 2:
                continue
            mine = np.array(list(bayes["per_seed"].values()))
            theirs = factor * np.array(list(agents[baseline]["per_seed"].values()))
            if np.ptp(mine) == 0 and np.ptp(theirs) == 0:  # no spread: the test is undefined
                p = 0.0 if mine.mean() > theirs.mean() else 1.0
            else:
                p = float(stats.ttest_ind(mine, theirs, equal_var=False, alternative="greater").pvalue)
            label = f"> {baseline}" if factor == 1.0 else f"> {factor:g} x {baseline}"
            out.setdefault(key, []).append({"claim": label, "p": p})
    return out


def _fill_relative_gains(rows: list[dict[str, Any]], results: dict[str, Any], bayes_nash: Collection[str]) -> None:
    """Each Bayes-Nash agent's gain over the best other agent of its condition, in percent."""
    for row in rows:
        if row["agent"] not in bayes_nash:
            continue
        others = [v["mean"] for a, v in results[row["experiment"]][row["condition"]].items() if a not in bayes_nash]
        if others and max(others) > 0:
            mine = results[row["experiment"]][row["condition"]][row["agent"]]["mean"]
            row["vs. best baseline"] = f"{100 * (mine / max(others) - 1):+.0f}%"
