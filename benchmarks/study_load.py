"""Whether 2 cores hold 8 concurrent ``bnash study`` participants at 150 ms ticks with Bayes-Nash
partners (k = 4, H = 10): the tick lateness through the whole study path.

A study made in a temporary folder (two conditions, both the Bayes-Nash agent with k = 4 and H = 10:
the paper's types ``[ppo_sp, ppo_noop0.75]`` and the human-data types ``[ppo_bc, ppo_noop0.75]``,
so that every game's partner plans; one round each, no practice, one Likert item after each round),
its links written by ``bnash study tokens``, the real ``bnash study run`` in its own process (the
event loop, two agent workers and the recorder), prioritised as ``benchmarks/play_load.py --nice``
does it (``--nice``, -10 by default: root), and ``--participants`` scripted participants at once
(:class:`bnash.study.client.StudyClient`, each a :class:`bnash.play.quirky_cook.QuirkyCook` pressing
keys through its own websocket), each from their link through consent, instructions, the games and
the questions to the completion code. Every participant starts at once, so every game of a round
runs at the same time: the heaviest load the study puts on the server.

The figures are those of ``benchmarks/play_load.py`` (:mod:`bnash.play.load`): the tick lateness
the server sends with every state (p50, p95, max), the ticks more than a tick late (overruns, as
the clients saw them and as the server counted them), the agent's time, the server's CPU and the
machine's load average. Target: the 95th percentile of the lateness at most 20 ms, every
participant finished.

Writes ``benchmarks/results/<name>.json`` and ``<name>.md`` (``--name``: ``study_load``, or
``study_load_quick`` with ``--quick``); prints the figures, then one JSON line. The server's log and
the study's files stay in a temporary folder, printed at the end.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from bnash.play.load import JITTER_TARGET_MS, CpuMeter, tick_figures
from bnash.play.quirky_cook import QuirkyCook
from bnash.study.client import LocalStudy, Walk, make_study, researcher_progress, study_server_process, walk_participants
from bnash.tables import markdown_table

RESULTS = Path(__file__).resolve().parent / "results"
NAME = "study_load"
CODE = "LOAD-DONE"
STUDY_YAML = """
name: study_load
conditions:
  - {{name: bayes_nash, kind: bayes_nash, types: [ppo_sp, ppo_noop0.75], bayes_nash: {{k: 4, plan_steps: 10}}}}
  - {{name: bayes_nash_human_data, kind: bayes_nash, types: [ppo_bc, ppo_noop0.75], bayes_nash: {{k: 4, plan_steps: 10}}}}
rounds_per_condition: 1
horizon_steps: {steps}
tick_ms: {tick_ms}
practice: {{rounds: 0}}
questions:
  - {{id: fluency, kind: likert, text: "The team worked fluently together.", scale: {{min: 1, max: 7}}}}
end: {{completion_code: {code}}}
"""
AGENT = "bayes_nash k=4 H=10: [ppo_sp, ppo_noop0.75] and [ppo_bc, ppo_noop0.75]"


async def run_participants(url: str, study: LocalStudy, seed: int) -> tuple[list[Walk], dict[str, Any]]:
    """Every participant through the study at once; their walks and the server's counters after them."""
    players = [QuirkyCook() for _ in study.tokens]
    rngs = [np.random.default_rng([seed, i]) for i in range(len(study.tokens))]
    with tqdm(total=len(study.tokens), desc="participants done", unit="participant") as bar:
        walks = await walk_participants(url, study.tokens, players, rngs, on_walk=lambda i, w: bar.update())
    return walks, (await researcher_progress(url, study.secret))["stats"]


def figures(walks: list[Walk], stats: dict[str, Any], cpu: dict[str, float], args: argparse.Namespace) -> dict[str, Any]:
    games = [g for w in walks for g in w.games]
    ticks = tick_figures(games, args.tick_ms)
    finished = sum(w.completion_code == CODE for w in walks)
    lat = ticks["lateness_ms"]
    return {
        "participants": args.participants, "tick_ms": args.tick_ms, "steps_per_game": args.steps, "agent": AGENT,
        "agent_processes": args.agent_processes, "server_niceness": os.nice(0) + args.nice,
        "finished_participants": finished, **ticks,
        "server_overruns": stats["overruns"], "server_agent_late_ticks": stats["agent_late_ticks"],
        "server_errors": stats["errors"], **cpu, "target_p95_ms": JITTER_TARGET_MS,
        "target_met": bool(lat and lat["p95"] <= JITTER_TARGET_MS and finished == args.participants),
    }


def report(row: dict[str, Any]) -> list[str]:
    """The figures as lines: a title, a table, the verdict."""
    lat, agent = row["lateness_ms"], row["agent_ms"]
    title = (f"bnash study load: {row['participants']} participants at once, {row['tick_ms']} ms ticks,"
             f" {row['steps_per_game']} steps per game, Bayes-Nash partners ({row['agent']}), {row['agent_processes']}"
             f" agent workers, {os.cpu_count()} cores (shared), server niceness {row['server_niceness']}")
    table = markdown_table([{
        "finished": f"{row['finished_participants']}/{row['participants']}", "games": row["games"], "ticks": row["ticks"],
        "late p50/p95/max ms": f"{lat['p50']:.1f} / {lat['p95']:.1f} / {lat['max']:.1f}",
        ">20 ms": f"{100 * row['share_late_over_20ms']:.1f}%",
        "overruns (clients/server)": f"{row['overruns']} / {row['server_overruns']}",
        "waited for agent": f"{100 * row['share_waited_for_agent']:.1f}%",
        "agent ms p50/p95": f"{agent['p50']:.1f} / {agent['p95']:.1f}", "agent cpu ms p50": f"{row['agent_cpu_ms']['p50']:.1f}",
        "server cores": f"{row['server_cores_used']:.2f}", "load avg": f"{row['load_average']:.1f}",
    }], ["finished", "games", "ticks", "late p50/p95/max ms", ">20 ms", "overruns (clients/server)", "waited for agent",
         "agent ms p50/p95", "agent cpu ms p50", "server cores", "load avg"])
    verdict = (f"target (tick lateness p95 <= {JITTER_TARGET_MS:g} ms, every participant finished):"
               f" {'met' if row['target_met'] else 'not met'}")
    return [title, "", table, "", verdict]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--participants", type=int, default=8, help="participants at once (the server's max_games)")
    parser.add_argument("--tick-ms", type=int, default=150, help="the study's tick")
    parser.add_argument("--steps", type=int, default=400, help="steps per game (the study's horizon_steps)")
    parser.add_argument("--agent-processes", type=int, default=2, help="the server's agent workers")
    parser.add_argument("--nice", type=int, default=-10,
                        help="added to the server's niceness; -10 (root): ahead of the machine's other jobs; 0: as is")
    parser.add_argument("--seed", type=int, default=0, help="the server's seed and the participants' policies'")
    parser.add_argument("--quick", action="store_true", help="40-step games: checks the script in about a minute")
    parser.add_argument("--name", default=None, help="results file name under benchmarks/results/"
                                                     " (default study_load, or study_load_quick with --quick)")
    args = parser.parse_args()
    if args.quick:
        args.steps = 40
    name = args.name or (f"{NAME}_quick" if args.quick else NAME)
    work = Path(tempfile.mkdtemp(prefix="bnash-study-load-"))
    log = work / "server.log"
    try:
        study = make_study(work, STUDY_YAML.format(steps=args.steps, tick_ms=args.tick_ms, code=CODE), args.participants)
        overrides = [*study.overrides, f"max_games={args.participants}", f"agent_processes={args.agent_processes}",
                     f"seed={args.seed}"]
        with study_server_process(overrides, log, nice=args.nice) as (url, pid):
            meter = CpuMeter(pid)
            walks, stats = asyncio.run(run_participants(url, study, args.seed))
            cpu = meter.figures()
    except (RuntimeError, ValueError, OSError) as err:
        raise SystemExit(f"study_load: {str(err).splitlines()[0]} (server log and study in {work})") from None
    row = figures(walks, stats, cpu, args)
    if not row["ticks"]:
        raise SystemExit(f"study_load: no game ticked (server log: {log})")
    lines = report(row)
    print("\n".join(lines))
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps(row, indent=2))
    (RESULTS / f"{name}.md").write_text("\n".join([f"# {lines[0]}", *lines[1:]]) + "\n")
    print(f"server log and study files in {work}; results in {RESULTS / name}.{{json,md}}")
    print(json.dumps({k: v for k, v in row.items() if k not in ("client_interval_jitter_ms", "agent_cpu_ms")}))


if __name__ == "__main__":
    main()
