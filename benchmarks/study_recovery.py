"""Whether a ``bnash study`` recovers a known difference between two agents: Bayes-Nash against
PPO_SP with two kinds of scripted participant, a lazy cook and a greedy one, through the whole study
path, beside the same pairings measured directly.

- **The participants.** ``--participants`` of each kind: the README's lazy cook
  (``examples/lazy_cook.LazyCook``: the greedy script with 10% noise, waiting with probability
  ``--laziness``, 0.75 by default, the rate of the Bayes-Nash agent's noop type, where the gap to
  PPO_SP is wide: about 40 points directly, against about 13 at 0.5) and the greedy cook
  (:class:`bnash.play.quirky_cook.QuirkyCook` without pauses: :mod:`bnash.env.greedy_cook`'s
  shortest-path script, 10% random keys; a gap of a few points). Each one's policy has its own
  seeded generator.
- **The study path.** A study made in a temporary folder: two conditions, the Bayes-Nash agent
  (its default types ``[ppo_sp, ppo_noop0.75]``, k = 4, H = 10) and PPO_SP, one round each in the
  participant's row of the balanced Latin square, 400-step games (``--steps``) on cramped_room at a
  fast tick (``--tick-ms``), no practice, one Likert item after each round. Its links come from
  ``bnash study tokens``; the real ``bnash study run`` serves it in its own process (seeded,
  prioritised as ``benchmarks/play_load.py --nice`` does it); the participants go from their link
  to the completion code (:class:`bnash.study.client.StudyClient`), pressing keys through their
  own websockets, ``--concurrency`` at once. The links are opened in blocks of a kind as long as a
  Latin square's column, so each kind is balanced over the orders. Then ``bnash study analyze``
  (its function, on the whole study: the report and MLflow in the temporary folder) and its
  statistics on each kind's participants alone: per condition the mean team return and its SE
  across participants, and the paired difference Bayes-Nash − PPO_SP with the paired t-test's and
  Wilcoxon's p-values.
- **Directly.** The same pairings with :func:`bnash.evaluate.harness.run_unit` (one unit of
  ``bnash evaluate``: the agent in seat 1 as in the study, the same model seed, seeded), as many
  episodes per pairing as the study has participants of the kind. The difference of the two means,
  its SE (the two means' SEs combined) and Welch's p-value.
- **Recovered** when the study's difference has the direct one's sign; whether it lies within
  their combined SE, sqrt(SE_study² + SE_direct²), is reported too.
- **The tick.** The server waits for an agent's plan but not for a key: a press that reaches it
  after the tick is played a step late. So the tick must be one the agents and the clients keep up
  with; per condition the script reports the tick lateness, the share of ticks that waited for the
  agent, and the share of the participants' actions played at the step they were chosen for (1.0:
  the study played what the direct evaluation plays).

Writes ``benchmarks/results/<name>.json`` and ``<name>.md`` (``--name``: ``study_recovery``, or
``study_recovery_quick`` with ``--quick``); prints the figures, then one JSON line. The server's log,
the study's files and its analysis stay in a temporary folder, printed at the end.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import sys
import tempfile
import time
import warnings
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Final

import numpy as np
import torch
from omegaconf import OmegaConf
from scipy import stats
from tqdm import tqdm

from bnash.config import PlayerConfig, PlayerKind
from bnash.env.state import BatchState
from bnash.episodes import mean_and_stderr
from bnash.evaluate.harness import POSITIONS, run_unit
from bnash.play.client import RemoteGame
from bnash.play.load import CpuMeter, tick_figures
from bnash.players import Player, build_player
from bnash.policies.base import Policy
from bnash.study.analyze import RETURN, analyze, analyze_command
from bnash.study.client import LocalStudy, Walk, make_study, researcher_progress, study_server_process, walk_participants
from bnash.study.design import williams_square
from bnash.study.export import StudyTables, collect
from bnash.study.tokens import token_hash
from bnash.tables import markdown_table

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
EXAMPLES = REPO / "examples"  # the README's lazy cook, examples/lazy_cook.py, imported by its path lazy_cook.LazyCook
NAME: Final = "study_recovery"
LAYOUT: Final = "cramped_room"
CODE: Final = "RECOVERY-DONE"
AGENT_SEAT: Final = 1  # the agent's seat in the study (human_seat 0) and in the direct units
CONDITIONS: Final = {  # label -> the agent, as the study and the direct evaluation both build it
    "bayes_nash": PlayerConfig(name="bayes_nash", kind=PlayerKind.bayes_nash),  # default types, k = 4, H = 10
    "ppo_sp": PlayerConfig(name="ppo_sp", policy="ppo_sp"),
}
A, B = list(CONDITIONS)  # the difference is A - B, as bnash study analyze's pair (a, b) has it
QUESTION: Final = {"id": "fluency", "kind": "likert", "text": "The team worked fluently together.",
                   "scale": {"min": 1, "max": 7}}  # one Likert item after each round: the questions page is walked too


def study_yaml(steps: int, tick_ms: int, seed: int) -> str:
    """``conf/study/study_recovery.yaml``: the two conditions one round each, no practice."""
    conditions = [OmegaConf.to_container(OmegaConf.structured(c), enum_to_str=True) for c in CONDITIONS.values()]
    return OmegaConf.to_yaml(OmegaConf.create({
        "name": NAME, "conditions": conditions, "rounds_per_condition": 1, "layouts": [LAYOUT], "horizon_steps": steps,
        "tick_ms": tick_ms, "human_seat": 1 - AGENT_SEAT, "model_seed": seed, "practice": {"rounds": 0},
        "questions": [QUESTION], "end": {"completion_code": CODE}}))


def participant_kinds(laziness: float) -> dict[str, PlayerConfig]:
    """The two kinds of scripted participant, as player configs (the direct evaluation's partners)."""
    return {
        "lazy": PlayerConfig(name=f"lazy_cook({laziness:g})", _target_="lazy_cook.LazyCook", params={"laziness": laziness}),
        "greedy": PlayerConfig(name="greedy_cook", _target_="bnash.play.quirky_cook.QuirkyCook",
                               params={"pause_steps": 0, "noise": 0.1}),
    }


# --- the participants ---
class OnTimePresses(Policy):
    """A participant's policy that counts, per game, how many of its actions the server played at
    the step they were chosen for (a press that reached the server after the tick is played a step
    late, a STAY in its place)."""

    def __init__(self, inner: Policy) -> None:
        self.inner, self.name, self.history_free = inner, inner.name, inner.history_free
        self.games: list[tuple[int, int]] = []  # per game: (actions chosen, played as chosen)
        self._chosen: int | None = None

    def reset(self) -> None:
        self.inner.reset()
        self.games.append((0, 0))
        self._chosen = None

    def act(self, state: BatchState, seat: int, rng: np.random.Generator) -> np.ndarray:
        actions = self.inner.act(state, seat, rng)
        self._chosen = int(actions[0])
        return actions

    def observe(self, state: BatchState, joint_actions: np.ndarray, seat: int) -> None:
        self.inner.observe(state, joint_actions, seat)
        if self._chosen is not None:
            chosen, kept = self.games[-1]
            self.games[-1] = (chosen + 1, kept + int(joint_actions[0, seat] == self._chosen))
            self._chosen = None


def link_kinds(participants: int) -> list[str]:
    """The kind of each link in the order they are opened: blocks of a kind as long as the Latin
    square's column (participant i plays row i mod rows), so each kind meets every order equally."""
    rows = len(williams_square(len(CONDITIONS)))
    blocks = math.ceil(participants / rows)
    order = [kind for b in range(blocks) for kind in ("lazy", "greedy")
             for _ in range(min(rows, participants - b * rows))]
    return order


# --- the runs ---
def run_direct(kinds: dict[str, PlayerConfig], episodes: int, steps: int, seed: int) -> dict[str, dict[str, list[float]]]:
    """``{kind: {condition: returns}}``: each pairing's ``episodes`` episodes in one seeded unit, the agent in seat 1."""
    out: dict[str, dict[str, list[float]]] = {}
    with tqdm(total=len(kinds) * len(CONDITIONS), desc="direct pairings", unit="pairing") as bar:
        for kind, partner in kinds.items():
            out[kind] = {}
            for label, agent in CONDITIONS.items():
                unit = run_unit(Player(agent), Player(partner), LAYOUT, seed, POSITIONS[AGENT_SEAT], episodes, steps)
                out[kind][label] = unit.sparse_returns
                bar.update()
    return out


async def run_study(url: str, study: LocalStudy, players: list[OnTimePresses], rngs: list[np.random.Generator],
                    concurrency: int) -> tuple[list[Walk], dict[str, Any]]:
    """Every participant through the study, ``concurrency`` at once; their walks and the server's counters."""
    with tqdm(total=len(players), desc="participants done", unit="participant") as bar:
        walks = await walk_participants(url, study.tokens, players, rngs, concurrency, on_walk=lambda i, w: bar.update())
    return walks, (await researcher_progress(url, study.secret))["stats"]


# --- the statistics ---
def of_participants(tables: StudyTables, hashes: set[str]) -> StudyTables:
    """The study's tables with only the sessions, games and answers of ``hashes``."""
    def keep(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
        return [r for r in rows if r["token_hash"] in hashes]

    return replace(tables, sessions=keep(tables.sessions), games=keep(tables.games), answers=keep(tables.answers))


def _finite(x: float | None) -> float | None:
    """``x``, or None where it is missing or NaN (the JSON has no NaN)."""
    return x if x is not None and math.isfinite(x) else None


def study_figures(result: dict[str, Any]) -> dict[str, Any]:
    """One kind's study figures from ``bnash study analyze``'s result: per condition mean ± SE, and
    the paired difference A - B with its SE across participants and both tests' p-values."""
    returns = {s["condition"]: {"n": s["n"], "mean": _finite(s["mean"]), "se": _finite(s["se"])} for s in result["returns"]}
    test = next(t for t in result["paired_tests"] if t["measure"] == RETURN and (t["a"], t["b"]) == (A, B))
    d = np.array([p[RETURN][A] - p[RETURN][B] for p in result["per_participant"]
                  if p[RETURN][A] is not None and p[RETURN][B] is not None])
    se = float(stats.sem(d)) if d.size > 1 else None
    return {"returns": returns, "n": test["n"], "difference": test["mean_difference"], "se": se,
            "p_t": test.get("p_t"), "p_wilcoxon": test.get("p_wilcoxon"), "d_z": test.get("d_z"),
            "skipped": test.get("skipped")}


def direct_figures(returns: dict[str, list[float]]) -> dict[str, Any]:
    """One kind's direct figures: per condition mean ± SE over episodes, the difference A - B with
    the two SEs combined, and Welch's p-value."""
    summaries = {label: dict(zip(("mean", "se"), mean_and_stderr(np.array(r)), strict=True)) | {"n": len(r)}
                 for label, r in returns.items()}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # equal returns in a small run: the p-value is NaN, said as none
        welch = stats.ttest_ind(returns[A], returns[B], equal_var=False)
    p = float(welch.pvalue) if np.isfinite(welch.pvalue) else None
    return {"returns": summaries, "n": len(returns[A]), "difference": summaries[A]["mean"] - summaries[B]["mean"],
            "se": math.hypot(summaries[A]["se"], summaries[B]["se"]), "p_welch": p}


def recovery(study: dict[str, Any], direct: dict[str, Any]) -> dict[str, Any]:
    """Whether the study's difference has the direct one's sign, and how far apart they are in their combined SE."""
    combined = None if study["se"] is None else math.hypot(study["se"], direct["se"])
    gap = study["difference"] - direct["difference"]
    return {"same_sign": bool(np.sign(study["difference"]) == np.sign(direct["difference"]) != 0),
            "gap": gap, "combined_se": combined,
            "within_combined_se": None if combined is None else bool(abs(gap) <= combined),
            "gap_in_combined_se": gap / combined if combined else None}


def timing(walks: Sequence[Walk], players: Sequence[OnTimePresses], orders: Sequence[list[str]],
           tick_ms: int) -> dict[str, Any]:
    """Per condition: the tick figures of its games and the share of the participants' actions
    played at the step they were chosen for."""
    out = {}
    for label in CONDITIONS:
        games: list[RemoteGame] = []
        chosen = kept = 0
        for walk, player, order in zip(walks, players, orders, strict=True):
            for position, (game, counts) in enumerate(zip(walk.games, player.games, strict=True)):
                if order[position] == label:
                    games.append(game)
                    chosen, kept = chosen + counts[0], kept + counts[1]
        ticks = tick_figures(games, tick_ms)
        out[label] = {"games": ticks["games"], "lateness_ms": ticks["lateness_ms"], "overruns": ticks["overruns"],
                      "share_waited_for_agent": ticks["share_waited_for_agent"], "agent_ms": ticks["agent_ms"],
                      "share_actions_on_time": round(kept / chosen, 4) if chosen else None}
    return out


# --- the report ---
def _pm(mean: float | None, se: float | None) -> str:
    if mean is None:
        return ""
    return f"{mean:.1f}" + ("" if se is None else f" ± {se:.1f}")


def _p(p: float | None) -> str:
    return "" if p is None else f"{p:.3g}"


def report(summary: dict[str, Any]) -> list[str]:
    s = summary
    title = (f"bnash study recovery: {A} − {B} on {LAYOUT}, {s['participants_per_kind']} participants of each kind, one"
             f" {s['steps_per_game']}-step game per condition at {s['tick_ms']} ms ticks, {s['concurrency']} at once")
    rows = []
    for k in s["kinds"].values():
        st, di, rec = k["study"], k["direct"], k["recovery"]
        rows.append({
            "participant": k["partner"], "n": st["n"],
            f"study {A}": _pm(st["returns"][A]["mean"], st["returns"][A]["se"]),
            f"study {B}": _pm(st["returns"][B]["mean"], st["returns"][B]["se"]),
            "study Δ": _pm(st["difference"], st["se"]), "paired t p": _p(st["p_t"]), "Wilcoxon p": _p(st["p_wilcoxon"]),
            f"direct {A}": _pm(di["returns"][A]["mean"], di["returns"][A]["se"]),
            f"direct {B}": _pm(di["returns"][B]["mean"], di["returns"][B]["se"]),
            "direct Δ": _pm(di["difference"], di["se"]), "Welch p": _p(di["p_welch"]),
            "same sign": "yes" if rec["same_sign"] else "no",
            "within combined SE": {True: "yes", False: "no", None: ""}[rec["within_combined_se"]],
        })
    columns = list(rows[0])
    tick_rows = [{"condition": label, "games": t["games"],
                  "late p50/p95/max ms": f"{t['lateness_ms']['p50']:.1f} / {t['lateness_ms']['p95']:.1f} /"
                                         f" {t['lateness_ms']['max']:.1f}",
                  "overruns": t["overruns"], "waited for agent": f"{100 * t['share_waited_for_agent']:.1f}%",
                  "agent ms p50/p95": f"{t['agent_ms']['p50']:.1f} / {t['agent_ms']['p95']:.1f}",
                  "actions played on time": f"{100 * t['share_actions_on_time']:.2f}%"}
                 for label, t in s["timing"].items()]
    return [title, "", "Team return (sparse, 20 per soup): mean ± SE; Δ = " + f"{A} − {B}: the study's across"
            " participants (paired), the direct one over episodes (the two SEs combined).", "",
            markdown_table(rows, columns), "", "The tick, per condition (the study's games):", "",
            markdown_table(tick_rows, list(tick_rows[0])), "",
            f"server: {s['server']['overruns']} overruns, {s['server']['agent_late_ticks']} ticks waited for an agent,"
            f" {s['server']['errors']} errors; {s['server_cores_used']:.2f} cores, load average {s['load_average']:.1f};"
            f" {s['finished_participants']}/{2 * s['participants_per_kind']} participants finished; {s['wall_s']:.0f} s"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--participants", type=int, default=16, help="participants of each kind (a multiple of 2 balances"
                                                                    " the Latin square); as many direct episodes")
    parser.add_argument("--steps", type=int, default=400, help="steps per game")
    parser.add_argument("--tick-ms", type=int, default=50, help="the study's tick: one the agents and clients keep up with")
    parser.add_argument("--concurrency", type=int, default=8, help="participants at once (the server's max_games)")
    parser.add_argument("--agent-processes", type=int, default=2, help="the server's agent workers")
    parser.add_argument("--laziness", type=float, default=0.75, help="the lazy cook's probability of waiting")
    parser.add_argument("--nice", type=int, default=-10,
                        help="added to the server's niceness; -10 (root): ahead of the machine's other jobs; 0: as is")
    parser.add_argument("--seed", type=int, default=0, help="model seed, the direct units' seed, the server's, and the"
                                                            " participants' policies' (with their kind and index)")
    parser.add_argument("--quick", action="store_true", help="2 participants of each kind, 100-step games")
    parser.add_argument("--name", default=None, help="results file name under benchmarks/results/"
                                                     " (default study_recovery, or study_recovery_quick with --quick)")
    args = parser.parse_args()
    if args.quick:
        args.participants, args.steps = 2, 100
    if args.participants < 2:
        raise SystemExit("study_recovery: --participants must be >= 2 (a paired test needs two)")
    name = args.name or (f"{NAME}_quick" if args.quick else NAME)
    torch.set_num_threads(1)  # the machine's cores are the server's
    sys.path.insert(0, str(EXAMPLES))
    started = time.monotonic()
    work = Path(tempfile.mkdtemp(prefix="bnash-study-recovery-"))
    log = work / "server.log"
    kinds = participant_kinds(args.laziness)
    try:
        direct = run_direct(kinds, args.participants, args.steps, args.seed)
        study = make_study(work, study_yaml(args.steps, args.tick_ms, args.seed), 2 * args.participants)
        link_kind = link_kinds(args.participants)
        index = {kind: 0 for kind in kinds}
        players, rngs = [], []
        for kind in link_kind:
            players.append(OnTimePresses(build_player(kinds[kind], LAYOUT)))
            rngs.append(np.random.default_rng([args.seed, list(kinds).index(kind), index[kind]]))
            index[kind] += 1
        overrides = [*study.overrides, f"max_games={args.concurrency}", f"agent_processes={args.agent_processes}",
                     f"seed={args.seed}"]
        with study_server_process(overrides, log, nice=args.nice) as (url, pid):
            meter = CpuMeter(pid)
            walks, server = asyncio.run(run_study(url, study, players, rngs, args.concurrency))
            cpu = meter.figures()
        print("bnash study analyze, every participant:")
        analyze_command(study.command, log=lambda line: print(f"  {line}"))
        tables = collect(study.command)
    except (RuntimeError, ValueError, OSError) as err:
        raise SystemExit(f"study_recovery: {str(err).splitlines()[0]} (server log and study in {work})") from None
    sessions = {s["token_hash"]: s for s in tables.sessions}
    hashes = [token_hash(t) for t in study.tokens]
    orders = [sessions[h]["order"].split(";") for h in hashes]
    per_kind = {}
    for kind, partner in kinds.items():
        mine = {h for h, k in zip(hashes, link_kind, strict=True) if k == kind}
        _, result = analyze(of_participants(tables, mine))
        st, di = study_figures(result), direct_figures(direct[kind])
        per_kind[kind] = {"partner": partner.name, "study": st, "direct": di, "recovery": recovery(st, di)}
    summary = {
        "layout": LAYOUT, "conditions": list(CONDITIONS), "difference": f"{A} - {B}",
        "participants_per_kind": args.participants, "steps_per_game": args.steps, "tick_ms": args.tick_ms,
        "concurrency": args.concurrency, "agent_processes": args.agent_processes, "server_niceness": os.nice(0) + args.nice,
        "seed": args.seed, "finished_participants": sum(w.completion_code == CODE for w in walks),
        "kinds": per_kind, "timing": timing(walks, players, orders, args.tick_ms),
        "server": {k: server[k] for k in ("overruns", "agent_late_ticks", "errors", "rate_limited")}, **cpu,
        "recovered": {kind: k["recovery"]["same_sign"] for kind, k in per_kind.items()},
        "wall_s": round(time.monotonic() - started, 1),
    }
    lines = report(summary)
    print("\n".join(lines))
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps(summary, indent=2, allow_nan=False))
    (RESULTS / f"{name}.md").write_text("\n".join([f"# {lines[0]}", *lines[1:]]) + "\n")
    print(f"server log, study files and analysis in {work}; results in {RESULTS / name}.{{json,md}}")
    line = {k: summary[k] for k in ("participants_per_kind", "steps_per_game", "tick_ms", "recovered", "wall_s")}
    for kind, k in per_kind.items():
        line |= {f"{kind}/study_difference": k["study"]["difference"], f"{kind}/study_p_t": k["study"]["p_t"],
                 f"{kind}/study_p_wilcoxon": k["study"]["p_wilcoxon"], f"{kind}/direct_difference": k["direct"]["difference"],
                 f"{kind}/within_combined_se": k["recovery"]["within_combined_se"]}
    print(json.dumps(line))


if __name__ == "__main__":
    main()
