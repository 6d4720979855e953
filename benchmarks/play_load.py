"""How many concurrent ``bnash play`` games 2 cores sustain at 150 ms ticks with Bayes-Nash
partners (k = 4, H = 10), and the tick jitter.

One real server (``bnash play`` in its own process: the event loop, two agent workers and the
recorder), and for each level of concurrency that many Python clients at once, each a scripted
cook (:class:`bnash.play.quirky_cook.QuirkyCook`) pressing keys through its own websocket, for one
game of ``--steps`` ticks. Per level (the figures of :mod:`bnash.play.load`, which
``benchmarks/study_load.py`` measures too):

- **tick lateness**: how long after its scheduled time each tick's state went out (the server
  sends it with every state); the jitter figure. Target: under 20 ms.
- **client interval jitter**: ``|interval - tick|`` between consecutive states as the clients
  received them.
- **agent time**: the agent's observe + act per tick, wall-clock and CPU.
- **CPU**: the server's process tree (loop, workers, recorder) in cores, and the machine's load.

A level is sustained when the 95th percentile of the lateness is under 20 ms and no tick was a
whole tick late. The machine's 2 cores are shared with whatever else runs (training jobs here):
the load average is printed beside every level.

Writes ``benchmarks/results/<name>.json`` and ``<name>.txt`` (``--name``, default ``play_load``); prints a
table, then one JSON line.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import aiohttp
import numpy as np

from bnash.play.client import RemoteGame, play_remote, server_process
from bnash.play.load import JITTER_TARGET_MS, CpuMeter, tick_figures
from bnash.play.quirky_cook import QuirkyCook

RESULTS = Path(__file__).resolve().parent / "results"


def format_row(r: dict[str, Any]) -> str:
    lat, agent = r["lateness_ms"], r["agent_ms"]
    return (f"{r['games']:>5} {lat['p50']:>8.1f} {lat['p95']:>7.1f} {lat['p99']:>7.1f} {lat['max']:>7.1f}"
            f" {100 * r['share_late_over_20ms']:>5.1f}% {100 * r['share_waited_for_agent']:>6.1f}%"
            f" {r['client_interval_jitter_ms']['p95']:>14.1f}"
            f" {agent['p50']:>7.1f}/{agent['p95']:<8.1f} {r['agent_cpu_ms']['p50']:>13.1f}"
            f" {r['server_cores_used']:>10.2f} {r['load_average']:>5.1f}  {'yes' if r['sustained'] else 'no'}")


async def run_level(ws_url: str, games: int, seed: int) -> list[RemoteGame]:
    async with aiohttp.ClientSession() as session:
        players = [play_remote(ws_url, QuirkyCook(), np.random.default_rng([seed, i]), participant=1000 + i, session=session)
                   for i in range(games)]
        return list(await asyncio.gather(*players))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[1, 2, 4, 6, 8, 12, 16])
    parser.add_argument("--steps", type=int, default=100, help="ticks per game (one game per client and level)")
    parser.add_argument("--tick-ms", type=int, default=150)
    parser.add_argument("--agent-processes", type=int, default=2)
    parser.add_argument("--nice", type=int, default=0,
                        help="added to the server's niceness, e.g. -10: ahead of the machine's other jobs (root)")
    parser.add_argument("--quick", action="store_true", help="levels 1, 4 and 8, 40 ticks each")
    parser.add_argument("--name", default="play_load", help="results file name under benchmarks/results/")
    args = parser.parse_args()
    if args.quick:
        args.levels, args.steps = [1, 4, 8], 40
    work = Path(tempfile.mkdtemp(prefix="bnash-play-load-"))
    overrides = [f"tick_ms={args.tick_ms}", f"horizon_steps={args.steps}", f"max_games={max(args.levels)}",
                 f"agent_processes={args.agent_processes}", f"data_dir={work / 'data'}", "seed=0",
                 "agent.kind=bayes_nash", "agent.types=[ppo_sp,ppo_noop0.75]", "agent.bayes_nash.k=4",
                 "agent.bayes_nash.plan_steps=10"]
    rows: list[dict[str, Any]] = []
    title = (f"bnash play load: Bayes-Nash (k=4, H=10) partners, {args.tick_ms} ms ticks, {args.steps} ticks per game,"
             f" {args.agent_processes} agent workers, {os.cpu_count()} cores (shared), server niceness {os.nice(0) + args.nice}")
    print(title)
    header = (f"{'games':>5} {'late p50':>8} {'p95':>7} {'p99':>7} {'max':>7} {'>20ms':>6} {'agent':>7} {'client jit p95':>14}"
              f" {'agent ms p50/p95':>16} {'agent cpu p50':>13} {'cores used':>10} {'load':>5}  sustained")
    print(header)
    with server_process(overrides, work / "server.log", nice=args.nice) as (url, pid):
        ws_url = url.replace("http://", "ws://") + "ws"
        for level in args.levels:
            meter = CpuMeter(pid)
            games = asyncio.run(run_level(ws_url, level, seed=level))
            row = tick_figures(games, args.tick_ms) | meter.figures()
            if not row["ticks"]:
                raise SystemExit(f"no game of level {level} ticked: see {work / 'server.log'}")
            lat = row["lateness_ms"]
            row["sustained"] = bool(row["finished"] == level and lat["p95"] < JITTER_TARGET_MS and lat["max"] < args.tick_ms)
            rows.append(row)
            print(format_row(row), flush=True)
    sustained = [r["games"] for r in rows if r["sustained"]]
    best = max(sustained) if sustained else 0
    at4 = next((r for r in rows if r["games"] == 4), rows[-1])
    summary = {
        "tick_ms": args.tick_ms, "steps_per_game": args.steps, "agent": "bayes_nash k=4 H=10 [ppo_sp, ppo_noop0.75]",
        "agent_processes": args.agent_processes, "server_niceness": os.nice(0) + args.nice, "max_sustained_games": best,
        "all_levels_up_to_max_sustained": all(r["sustained"] for r in rows if r["games"] <= best),
        "jitter_p95_ms_at_4_games": at4["lateness_ms"]["p95"], "jitter_max_ms_at_4_games": at4["lateness_ms"]["max"],
        "agent_ms_p50_at_4_games": at4["agent_ms"]["p50"], "levels": rows,
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(summary, indent=2))
    (RESULTS / f"{args.name}.txt").write_text("\n".join([title, header, *map(format_row, rows)]) + "\n")
    print(f"sustained at {args.tick_ms} ms ticks (lateness p95 < {JITTER_TARGET_MS:g} ms, no tick a whole tick late):"
          f" up to {best} concurrent games")
    print(json.dumps({k: v for k, v in summary.items() if k != "levels"}))


if __name__ == "__main__":
    main()
