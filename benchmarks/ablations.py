"""What each part of the Bayes-Nash agent adds: ablations against H_proxy and PPO_SP on cramped_room.

Every agent plays the same (seed, position) units as ``bnash evaluate`` (episodes seeded by the
unit, both player positions; episode seed s plays the models of training seed s, all five shipped
for cramped_room), so the rows are paired and comparable:

- the single policies: PPO_SP, PPO_noop^0.75 (the ingredients of the paper's type set without
  human data; the better of the two is "best single"), PPO_BC (built from human data);
- Bayes-Nash {PPO_SP, PPO_noop^0.75} in its default setting (leaf values from the critic), and
  with one part removed or changed at a time: the paper's game without leaf values, k = 1 (type
  switching, no game), best response instead of equilibria, type selection over the whole
  belief, each type alone through the planner;
- with partners that are one of the types (PPO_SP, and PPO_SP with noop rate 0.75), the oracle
  that knows the true type, and the belief's accuracy: how often and how soon the HMM puts the
  true type on top (``belief_accuracy.png``);
- the partner-population types (``bnash pipeline population.enabled=true``): FCP, each new type's
  robot alone (the best of them on each partner is "best new type", an upper bound for picking
  one), Bayes-Nash over the population's types without human data (``conf/types/population.yaml``:
  one type per member, with PPO_SP and PPO_noop^0.75) and with PPO_BC added
  (``population_human_data``), and the population agent with one thing changed: one mixture type
  per family instead of one type per member (``population_mixture``), and each family left out
  (``population_without_skills``, ``_biases``, ``_noop``).

Each training seed's models differ in quality (one seed's PPO_SP and PPO_noop^0.75 score half of
the others' with H_proxy), so the standard errors across seeds are wide while the rows move
together. The paired table compares every Bayes-Nash row with the best single policy and with
PPO_BC, and the default agent with each ablation, seed by seed: the mean of the per-seed
differences, its standard error, and a one-sided paired t-test (scipy).

Writes ``benchmarks/results/ablations.{json,md}`` and the plot; ends with one JSON line
(``bayes_nash``, ``k1``, ``best_single``, ``ppo_bc``, ``constant_game_share`` for the default agent
with H_proxy, and more; with the population rows ``fcp``, ``bayes_nash_population``,
``bayes_nash_population_human_data``, ``bayes_nash_population_minus_ppo_bc_paired`` and its ``_p``,
``bayes_nash_population_over_fcp_ratio``, ...). ``--quick``: 2 seeds x 2 episodes. ``--from-results`` rewrites the tables
and the JSON line from the saved ``ablations.json`` without playing; ``--only REGEX --merge`` plays only
the rows whose name REGEX finds (``re.search``) and adds them to it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf

from bnash.bayes_nash.agent import BayesNashSettings
from bnash.bayes_nash.type_set import TypeSpec
from bnash.config import PlayerConfig, PlayerKind, RayConfig
from bnash.evaluate.claims import paired_seed_difference
from bnash.evaluate.harness import PairingResult, evaluate_pairing
from bnash.evaluate.parallel import ray_unit_runner
from bnash.players import Player
from bnash.plots import belief_accuracy_png
from bnash.runtime.ray_session import ray_session
from bnash.tables import markdown_table

LAYOUT = "cramped_room"
RESULTS = Path(__file__).resolve().parent / "results"
PAPER_TYPES = ["ppo_sp", "ppo_noop0.75"]
DEFAULT = BayesNashSettings()
DEFAULT_ROW = "Bayes-Nash (default: leaf values)"
SINGLES = ("PPO_SP", "PPO_noop0.75")  # the type set's own policies: the best of them is "best single"
CONF_TYPES = Path(__file__).resolve().parent.parent / "conf" / "types"
POPULATION_ROW = "Bayes-Nash population (no human data)"
POPULATION_HUMAN_DATA_ROW = "Bayes-Nash population + PPO_BC (human data)"
POPULATION_ABLATIONS = {  # row -> its conf/types set: the population with one thing changed
    "  population, one mixture type per family": "population_mixture",
    "  population without the skill levels": "population_without_skills",
    "  population without the biased partners": "population_without_biases",
    "  population without the noop type": "population_without_noop",
}
CEILING_NOOP = "  PPO_noop0.75 type, H_proxy as its human model"
CEILING_SP = "  PPO_SP type, H_proxy as its human model"
HUMAN_DATA_ROW = "  with human data {PPO_BC, PPO_noop0.75}"
HUMAN_DATA_TYPES: list[str | TypeSpec] = ["ppo_bc", "ppo_noop0.75"]
PLAYED_SUFFIX = ", played with its unstuck rule"  # bayes_nash.human_rule=played
NEW_TYPE_PREFIX = "new type alone: "  # a population type's robot played alone (the best is "best new type")


# Episode seed s plays training seed s's models (cramped_room ships seeds 0-4 of every model); a
# missing model is an error, not a silent stand-in.
MODEL_SEED = None


def bayes_nash(name: str, types: list[str | TypeSpec] | None = None, **settings: Any) -> Player:
    config = PlayerConfig(name=name, kind=PlayerKind.bayes_nash, types=list(types or PAPER_TYPES),
                          bayes_nash=dataclasses.replace(DEFAULT, **settings))
    return Player(config, fallback_model_seed=MODEL_SEED)


def policy(name: str, spec: str) -> Player:
    return Player(PlayerConfig(name=name, policy=spec), fallback_model_seed=MODEL_SEED)


def type_set(name: str) -> list[str | TypeSpec]:
    """The type set of ``conf/types/<name>.yaml`` (the configs ``bnash evaluate +types=<name>`` reads)."""
    types = OmegaConf.to_container(OmegaConf.load(CONF_TYPES / f"{name}.yaml")["types"])
    assert isinstance(types, list)
    return [t if isinstance(t, str) else TypeSpec(**t) for t in types]


def population_rows(true_type: str | None) -> list[Player]:
    """The population-types rows (issue 22): FCP and each new type's robot alone, Bayes-Nash over the
    population's types without and with human data, and the population's ablations by family."""
    robots = [t.robot for t in type_set("population") if isinstance(t, TypeSpec)] + ["br_skills", "br_biased"]
    rows = [policy("FCP", "fcp"), *(policy(f"{NEW_TYPE_PREFIX}{robot}", robot) for robot in robots)]
    rows.append(bayes_nash(POPULATION_ROW, types=type_set("population"), true_type=true_type))
    for label, name in POPULATION_ABLATIONS.items():
        rows.append(bayes_nash(label, types=type_set(name)))
    rows.append(bayes_nash(POPULATION_HUMAN_DATA_ROW, types=type_set("population_human_data"), true_type=true_type))
    return rows


def agents_against(partner: str) -> list[Player]:
    """The rows of the table for one partner."""
    rows = [policy("PPO_SP", "ppo_sp"), policy("PPO_noop0.75", "ppo_noop0.75"), policy("PPO_BC", "ppo_bc"),
            bayes_nash(DEFAULT_ROW),
            bayes_nash("  without leaf values (the paper's game)", leaf_value="none"),
            bayes_nash("  k = 1 (type switching, no game)", ablation="k1"),
            bayes_nash("  best response, no equilibria", ablation="best_response"),
            bayes_nash("  expected over the belief", type_selection="expected"),
            bayes_nash("  PPO_SP type alone", types=["ppo_sp"]),
            bayes_nash("  PPO_noop0.75 type alone", types=["ppo_noop0.75"])]
    if partner == "h_proxy":  # ceilings: the planner told the partner's own policy, and the planner on PPO_BC
        rows += [bayes_nash(CEILING_NOOP, types=[TypeSpec("ppo_noop0.75_h_proxy", "ppo_noop0.75", "h_proxy")]),
                 bayes_nash(CEILING_SP, types=[TypeSpec("ppo_sp_h_proxy", "ppo_sp", "h_proxy")]),
                 bayes_nash("  PPO_BC type alone (human data)", types=["ppo_bc"])]
        # human_rule=played: the ceilings' rollouts, and the filter, with H_proxy as it plays (its unstuck
        # rule); and the paper's agent with human data, whose PPO_BC type's human model is BC, both ways.
        rows += [bayes_nash(f"{CEILING_NOOP}{PLAYED_SUFFIX}", types=[TypeSpec("ppo_noop0.75_h_proxy", "ppo_noop0.75", "h_proxy")],
                            human_rule="played"),
                 bayes_nash(f"{CEILING_SP}{PLAYED_SUFFIX}", types=[TypeSpec("ppo_sp_h_proxy", "ppo_sp", "h_proxy")],
                            human_rule="played"),
                 bayes_nash(HUMAN_DATA_ROW, types=HUMAN_DATA_TYPES),
                 bayes_nash(f"{HUMAN_DATA_ROW}{PLAYED_SUFFIX}", types=HUMAN_DATA_TYPES, human_rule="played")]
    true_type = {"ppo_sp": "ppo_sp", "noop(ppo_sp,0.75)": "ppo_noop0.75"}.get(partner)
    if true_type:
        rows.append(bayes_nash(f"  oracle type ({true_type})", ablation="oracle", true_type=true_type))
        rows[3] = bayes_nash(DEFAULT_ROW, true_type=true_type)
    return rows + population_rows(true_type)


def belief_top_curve(result: PairingResult, true_type: str) -> np.ndarray:
    """``(T,)`` share of episodes whose belief has ``true_type`` on top after each step."""
    traces = [d["belief_trace"] for u in result.units for d in u.diagnostics]
    index = result.units[0].diagnostics[0]["type_names"].index(true_type)
    return np.mean([trace[1:].argmax(axis=1) == index for trace in traces], axis=0)


def best_single(rows: dict[str, dict[str, Any]]) -> str | None:
    """The name of the better-scoring single policy of the type set among ``rows``, if any ran."""
    return max((n for n in SINGLES if n in rows), key=lambda n: rows[n]["mean"], default=None)


def paired_difference(rows: dict[str, dict[str, Any]], agent: str, reference: str) -> dict[str, Any]:
    """``agent`` minus ``reference`` seed by seed: mean, SE, ratio of means, one-sided p of agent > reference."""
    paired = paired_seed_difference(rows[agent]["per_seed"], rows[reference]["per_seed"])
    return {"agent": agent, "reference": reference, "diff": paired["diff"], "stderr": paired["stderr"],
            "ratio": rows[agent]["mean"] / rows[reference]["mean"], "p": paired["p_greater"]}


def best_new_type(rows: dict[str, dict[str, Any]]) -> str | None:
    """The best-scoring population type's robot played alone, if any ran (chosen on this partner's
    own result: an upper bound for choosing one new type)."""
    return max((n for n in rows if n.startswith(NEW_TYPE_PREFIX)), key=lambda n: rows[n]["mean"], default=None)


def paired_comparisons(rows: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Every Bayes-Nash row against the best single policy and PPO_BC; the default against each of
    its ablations; the population rows against FCP, the best new type and today's default, and the
    population agent against each of its ablations by family."""
    agents = [n for n, row in rows.items() if "constant_game_share" in row]  # the Bayes-Nash rows
    population = [n for n in (POPULATION_ROW, *(a.strip() for a in POPULATION_ABLATIONS), POPULATION_HUMAN_DATA_ROW)
                  if n in rows]
    best = best_single(rows)
    references = ([best] if best else []) + (["PPO_BC"] if "PPO_BC" in rows else [])
    out = [paired_difference(rows, a, ref) for ref in references for a in agents]
    # What each part adds: the default minus the agent with that part removed or changed.
    out += [paired_difference(rows, DEFAULT_ROW, a) for a in agents if a != DEFAULT_ROW and a not in population]
    new = best_new_type(rows)
    population_refs = [r for r in ("FCP", new, DEFAULT_ROW) if r and r in rows]
    out += [paired_difference(rows, a, ref) for ref in population_refs for a in population]
    if POPULATION_ROW in rows:  # what each family adds to the population's types
        out += [paired_difference(rows, POPULATION_ROW, a) for a in population[1:] if a != POPULATION_HUMAN_DATA_ROW]
    # The population's single robots against human data, and the best new one against FCP.
    out += [paired_difference(rows, a, "PPO_BC") for a in ("FCP", new) if a and a in rows and "PPO_BC" in rows]
    if new and "FCP" in rows:
        out.append(paired_difference(rows, new, "FCP"))
    # What reading the human model as it plays changes (human_rule=played against base).
    for base in (row.strip() for row in (CEILING_NOOP, CEILING_SP, HUMAN_DATA_ROW)):
        if base in rows and f"{base}{PLAYED_SUFFIX}" in rows:
            out.append(paired_difference(rows, f"{base}{PLAYED_SUFFIX}", base))
    return out


def paired_tables(results: dict[str, dict[str, Any]]) -> tuple[str, dict[str, list[dict[str, Any]]]]:
    """The paired comparisons per partner, as markdown and as data."""
    paired = {partner: paired_comparisons(rows) for partner, rows in results.items()
              if DEFAULT_ROW in rows and best_single(rows)}
    table = [{"partner": partner, "agent": r["agent"], "minus": r["reference"],
              "paired difference": f"{r['diff']:+.1f} ± {r['stderr']:.1f}", "ratio": f"{r['ratio']:.3f}",
              "p (one-sided, >)": f"{r['p']:.3g}"} for partner, rs in paired.items() for r in rs]
    return markdown_table(table, ["partner", "agent", "minus", "paired difference", "ratio", "p (one-sided, >)"]), paired


def summary_line(results: dict[str, dict[str, Any]], paired: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """The JSON line: the default agent and its ablations with H_proxy, and the PPO_SP check."""
    h = results.get("h_proxy", {})
    bn = h.get(DEFAULT_ROW, {})
    best = best_single(h)

    def mean(name: str) -> float:
        return round(h.get(name, {}).get("mean", float("nan")), 2)

    line: dict[str, Any] = {
        "bayes_nash": mean(DEFAULT_ROW),
        "bayes_nash_no_leaf": mean("without leaf values (the paper's game)"),
        "k1": mean("k = 1 (type switching, no game)"),
        "best_response": mean("best response, no equilibria"),
        "expected": mean("expected over the belief"),
        "best_single": mean(best) if best else None,
        "ppo_bc": mean("PPO_BC"),
        "constant_game_share": round(bn.get("constant_game_share", float("nan")), 4),
        "constant_game_share_no_leaf": round(h.get("without leaf values (the paper's game)", {}).get("constant_game_share",
                                                                                                 float("nan")), 4),
    }
    for r in paired.get("h_proxy", []):
        if r["agent"] == DEFAULT_ROW and r["reference"] in (best, "PPO_BC"):
            key = "ppo_bc" if r["reference"] == "PPO_BC" else "best_single"
            line[f"bayes_nash_over_{key}_ratio"] = round(r["ratio"], 3)
            line[f"bayes_nash_minus_{key}_paired"] = round(r["diff"], 2)
            line[f"bayes_nash_minus_{key}_p"] = round(r["p"], 4)
    if "ppo_sp" in results:
        line["bayes_nash_with_ppo_sp"] = round(results["ppo_sp"][DEFAULT_ROW]["mean"], 2)
        line["ppo_sp_with_ppo_sp"] = round(results["ppo_sp"]["PPO_SP"]["mean"], 2)
    if POPULATION_ROW in h:
        line |= population_summary(results, paired.get("h_proxy", []))
    return line


def population_summary(results: dict[str, dict[str, Any]], paired_h: list[dict[str, Any]]) -> dict[str, Any]:
    """The population rows' keys of the JSON line (issue 22): with H_proxy, and the PPO_SP check."""
    h = results["h_proxy"]
    new = best_new_type(h)
    line: dict[str, Any] = {
        "fcp": round(h["FCP"]["mean"], 2) if "FCP" in h else None,
        "best_new_type": round(h[new]["mean"], 2) if new else None,
        "best_new_type_name": new[len(NEW_TYPE_PREFIX):] if new else None,
        "bayes_nash_population": round(h[POPULATION_ROW]["mean"], 2),
        "bayes_nash_population_human_data": round(h.get(POPULATION_HUMAN_DATA_ROW, {}).get("mean", float("nan")), 2),
    }
    for r in paired_h:
        if r["agent"] == POPULATION_ROW and r["reference"] == "PPO_BC":
            line["bayes_nash_population_minus_ppo_bc_paired"] = round(r["diff"], 2)
            line["bayes_nash_population_minus_ppo_bc_p"] = round(r["p"], 4)
        if r["agent"] == POPULATION_ROW and r["reference"] == "FCP":
            line["bayes_nash_population_over_fcp_ratio"] = round(r["ratio"], 3)
            line["bayes_nash_population_minus_fcp_paired"] = round(r["diff"], 2)
            line["bayes_nash_population_minus_fcp_p"] = round(r["p"], 4)
    for label, type_set_name in POPULATION_ABLATIONS.items():  # keyed by the row's conf/types set
        line[f"bayes_nash_{type_set_name}"] = round(h.get(label.strip(), {}).get("mean", float("nan")), 2)
    if "ppo_sp" in results and POPULATION_ROW in results["ppo_sp"]:
        line["bayes_nash_population_with_ppo_sp"] = round(results["ppo_sp"][POPULATION_ROW]["mean"], 2)
    return line


def rewrite_from_results() -> None:
    """The tables and the JSON line again from the saved ablations.json (new columns, no new episodes)."""
    saved = json.loads((RESULTS / "ablations.json").read_text())
    paired_md, paired = paired_tables(saved["results"])
    line = summary_line(saved["results"], paired)
    write_markdown(saved["results"], paired_md, len(saved["seeds"]), saved["episodes_per_seed"])
    (RESULTS / "ablations.json").write_text(json.dumps({**saved, "paired": paired, "summary": line}, indent=1,
                                                        default=float))
    print(paired_md)
    print(json.dumps(line))


def write_markdown(results: dict[str, dict[str, Any]], paired_md: str, num_seeds: int, episodes: int) -> None:
    (RESULTS / "ablations.md").write_text(
        f"`benchmarks/ablations.py`: cramped_room, {num_seeds} seeds x {episodes} episodes per pairing; mean ±"
        " standard error across seeds.\n\n" + results_table(results) + "\n\nPaired by seed (the rows share their"
        " models and episode seeds): each Bayes-Nash row minus the best single policy of the type set and minus PPO_BC,"
        " and the default agent minus each ablation (what that part adds); mean ± SE of the per-seed differences, the"
        " ratio of the means, a one-sided paired t-test.\n\n" + paired_md + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="2 seeds x 2 episodes per pairing")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--episodes-per-seed", type=int, default=10, help="even: half in each position")
    parser.add_argument("--partners", default="h_proxy;ppo_sp;noop(ppo_sp,0.75)", help="separated by ;")
    parser.add_argument("--num-cpus", type=int, default=2)
    parser.add_argument("--from-results", action="store_true", help="rewrite the tables from ablations.json")
    parser.add_argument("--only", default="", help="run only the rows whose name this regular expression finds (re.search)")
    parser.add_argument("--merge", action="store_true",
                        help="add the rows run to the saved ablations.json (same seeds and episodes) instead of replacing it")
    args = parser.parse_args()
    if args.from_results:
        rewrite_from_results()
        return
    seeds = list(range(2 if args.quick else args.seeds))
    per_unit = 1 if args.quick else args.episodes_per_seed // 2
    with ray_session(RayConfig(num_cpus=args.num_cpus)):
        run(args, seeds, per_unit)


def run(args: argparse.Namespace, seeds: list[int], per_unit: int) -> None:
    runner = ray_unit_runner() if args.num_cpus > 1 else None
    start = time.time()
    saved: dict[str, Any] = saved_results(seeds, 2 * per_unit) if args.merge else {"results": {}, "wall_clock_s": 0.0}
    results: dict[str, dict[str, Any]] = saved["results"]
    curves: dict[str, np.ndarray] = {}
    for partner_spec in args.partners.split(";"):
        partner = policy(partner_spec, partner_spec)
        agents = agents_against(partner_spec)
        rows = results.setdefault(partner_spec, {})
        for agent in (a for a in agents if re.search(args.only, a.name)):
            t0 = time.time()
            result = evaluate_pairing(agent, partner, LAYOUT, seeds, per_unit, 400, runner)
            mean, stderr = result.summary()
            rows[agent.name.strip()] = {"mean": mean, "stderr": stderr, "per_seed": result.per_seed_means(),
                                        **result.diagnostics_summary()}
            print(f"{partner_spec:>18} | {agent.name:<48} | {mean:6.1f} ± {stderr:4.1f} | {time.time() - t0:5.0f} s",
                  flush=True)
            if not args.quick:  # as it goes: a long run that is stopped keeps its finished rows
                RESULTS.mkdir(exist_ok=True)
                (RESULTS / "ablations_partial.json").write_text(json.dumps(results, indent=1, default=float))
            true_type = agent.config.bayes_nash.true_type if agent.is_bayes_nash else None
            if agent.name.strip() == DEFAULT_ROW and true_type:  # the plot follows the default agent
                curves[f"{partner_spec} (true type {true_type})"] = belief_top_curve(result, true_type)
        order = [a.name.strip() for a in agents]  # merged rows in the table's order
        results[partner_spec] = dict(sorted(rows.items(), key=lambda kv: order.index(kv[0]) if kv[0] in order else 99))
    md = results_table(results)
    print("\n" + md)
    paired_md, paired = paired_tables(results)
    print("\n" + paired_md)
    line = summary_line(results, paired)
    if not args.quick:
        RESULTS.mkdir(exist_ok=True)
        write_markdown(results, paired_md, len(seeds), 2 * per_unit)
        (RESULTS / "ablations.json").write_text(json.dumps(
            {"seeds": seeds, "episodes_per_seed": 2 * per_unit, "wall_clock_s": saved["wall_clock_s"] + time.time() - start,
             "results": results, "paired": paired, "summary": line}, indent=1, default=float))
        if curves:
            belief_accuracy_png(curves, RESULTS / "belief_accuracy.png")
        (RESULTS / "ablations_partial.json").unlink(missing_ok=True)
    print(json.dumps(line))


def saved_results(seeds: list[int], episodes_per_seed: int) -> dict[str, Any]:
    """The saved run that ``--merge`` adds rows to; its seeds and episodes must be this run's, so the
    rows stay paired."""
    path = RESULTS / "ablations.json"
    if not path.is_file():
        raise SystemExit(f"--merge: {path} does not exist; run without --merge first")
    saved: dict[str, Any] = json.loads(path.read_text())
    if saved["seeds"] != seeds or saved["episodes_per_seed"] != episodes_per_seed:
        raise SystemExit(f"--merge: {path} has seeds {saved['seeds']} x {saved['episodes_per_seed']} episodes, this run"
                         f" {seeds} x {episodes_per_seed}; pass the same --seeds and --episodes-per-seed")
    for rows in saved["results"].values():  # JSON keys are strings: back to the int seeds a new row has
        for row in rows.values():
            row["per_seed"] = {int(k): v for k, v in row["per_seed"].items()}
    return saved


def results_table(results: dict[str, dict[str, Any]]) -> str:
    """The main table: one row per (partner, agent), the Bayes-Nash variants indented under the default."""
    table = []
    for partner, rows in results.items():
        for name, row in rows.items():
            shown = name if name.startswith("Bayes-Nash") or "constant_game_share" not in row else f"  {name}"
            table.append({"partner": partner, "agent": shown, "sparse return": f"{row['mean']:.1f} ± {row['stderr']:.1f}",
                          "constant games": f"{row['constant_game_share']:.1%}" if "constant_game_share" in row else "",
                          "distinct robot sequences": f"{row['mean_distinct_robot_sequences']:.2f}"
                          if "mean_distinct_robot_sequences" in row else "",
                          "true type on top": f"{row['true_type_top_share']:.1%}" if "true_type_top_share" in row else ""})
    return markdown_table(table, ["partner", "agent", "sparse return", "constant games", "distinct robot sequences",
                                "true type on top"])


if __name__ == "__main__":
    main()
