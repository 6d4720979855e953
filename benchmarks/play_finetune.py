"""Improving a human model from a few interactions, end to end: games played through ``bnash play``,
BC fine-tuned on them, and the fine-tuned BC measured against the 2019 BC.

A scripted player stands in for a person: :class:`bnash.play.quirky_cook.QuirkyCook`, bnash's greedy
cook that pauses two steps after every interact and presses a random key 10% of the time, so it
plays unlike the 2019 humans.

1. **Play.** ``--games`` games of 400 steps at 150 ms ticks through the real server (``bnash
   play`` in its own process, the cook on a websocket, Bayes-Nash k = 4, H = 10 with types PPO_SP
   and PPO_noop^0.75 as the agent), ``--concurrent`` at a time; then ``--test-games`` more in a
   second session, held out from every fit.
2. **Fine-tune.** ``bnash train bc``'s own code with ``splits=[play] init_from=<the shipped BC>``:
   the 2019 BC fine-tuned on the played games. For comparison, BC fitted from scratch on the 2019
   train split mixed with them (``splits=[train,play]``).
3. **Measure** each model, and the 2019 BC, (a) on the held-out games: how well it predicts the
   cook (accuracy, non-STAY accuracy, log-loss), and (b) paired with the cook in the simulator:
   the sparse team return per 400-step episode, ``--episodes`` per seat order.
4. **Use it as a human model.** The paper's Bayes-Nash agent with human data (types PPO_BC and
   PPO_noop^0.75, PPO_BC's human model being the 2019 BC) with the cook, against the same agent
   whose PPO_BC type has the fine-tuned BC as its human model; and the agent of ``bnash play``
   (types PPO_SP and PPO_noop^0.75). ``--bn-episodes`` per seat order.

Writes ``benchmarks/results/play_finetune.json`` and ``play_finetune.txt`` (the played games and
models go to ``runs/play_finetune/``); prints a table, then one JSON line.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shutil
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import aiohttp
import numpy as np
import torch

from bnash.bayes_nash.type_set import TypeSpec
from bnash.config import BCTrainConfig, PlayerConfig, PlayerKind, TrackingConfig
from bnash.data.trials import human_seats, load_play_games, load_trials, save_trials
from bnash.env.layouts import load_layout
from bnash.episodes import mean_and_stderr, play_episodes
from bnash.play.client import RemoteGame, play_remote, server_process
from bnash.play.quirky_cook import QuirkyCook
from bnash.players import build_player
from bnash.policies.artifact import load_policy
from bnash.policies.registry import resolve_policy, shipped_path
from bnash.train.bc import human_dataset, score, train_human_models

LAYOUT = "cramped_room"
HORIZON = 400
RESULTS = Path(__file__).resolve().parent / "results"
WORK = Path("runs/play_finetune")


def play_session(data_dir: Path, games: int, concurrent: int, tick_ms: int, first_participant: int,
                 seed: int) -> list[RemoteGame]:
    """Play ``games`` games with the cook through one server session, ``concurrent`` at a time."""
    overrides = [f"tick_ms={tick_ms}", f"horizon_steps={HORIZON}", f"data_dir={data_dir}", f"seed={seed}",
                 f"max_games={concurrent}", "agent.kind=bayes_nash", "agent.types=[ppo_sp,ppo_noop0.75]"]

    async def rounds(ws_url: str) -> list[RemoteGame]:
        played: list[RemoteGame] = []
        async with aiohttp.ClientSession() as session:
            for start in range(0, games, concurrent):
                ids = range(start, min(games, start + concurrent))
                played += await asyncio.gather(*(play_remote(ws_url, QuirkyCook(), np.random.default_rng([seed, i]),
                                                             participant=first_participant + i, session=session) for i in ids))
                print(f"  played {len(played)}/{games} games (scores {[g.end['score'] for g in played if g.end]})", flush=True)
        return played

    with server_process(overrides, data_dir.parent / f"{data_dir.name}_server.log") as (url, _):
        return asyncio.run(rounds(url.replace("http://", "ws://") + "ws"))


def team_return(policy_spec: str | PlayerConfig, episodes: int, seed: int) -> tuple[float, float]:
    """Mean ± standard error of the sparse team return of a model (a policy spec, or an agent) with
    the cook, both seat orders."""
    layout = load_layout(LAYOUT)
    returns = []
    for order in (0, 1):
        if isinstance(policy_spec, PlayerConfig):
            model = build_player(policy_spec, LAYOUT, 0, horizon_steps=HORIZON)
        else:
            model = resolve_policy(policy_spec, LAYOUT)
        cook = QuirkyCook()
        seat0, seat1 = (model, cook) if order == 0 else (cook, model)
        batch = play_episodes(layout, seat0, seat1, episodes, np.random.default_rng([seed, order]), HORIZON)
        returns.extend(batch.sparse_return.tolist())
    return mean_and_stderr(np.asarray(returns, dtype=np.float64))


def team_return_cook(episodes: int, seed: int) -> tuple[float, float]:
    """The cook with another cook: what the pair scores when the model is replaced by a copy of the person."""
    batch = play_episodes(load_layout(LAYOUT), QuirkyCook(), QuirkyCook(), episodes, np.random.default_rng(seed), HORIZON)
    return mean_and_stderr(batch.sparse_return.astype(np.float64))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--games", type=int, default=8, help="games played for fine-tuning")
    parser.add_argument("--test-games", type=int, default=4, help="games played in a second session, held out")
    parser.add_argument("--concurrent", type=int, default=4)
    parser.add_argument("--tick-ms", type=int, default=150)
    parser.add_argument("--episodes", type=int, default=20, help="simulated episodes per seat order for the team return")
    parser.add_argument("--bn-episodes", type=int, default=10, help="the same for the Bayes-Nash agents")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    started = time.time()
    shutil.rmtree(WORK, ignore_errors=True)
    train_dir, test_dir = WORK / "train_data", WORK / "test_data"
    human_dir = Path(os.environ.get("BNASH_DATA_DIR", "data"))
    save_trials(train_dir, [load_trials(human_dir, LAYOUT, "train")], {"kind": "copy of the 2019 train split",
                                                                       "from": str(human_dir)})

    print(f"1. playing {args.games} + {args.test_games} games of {HORIZON} steps at {args.tick_ms} ms through bnash play")
    played = play_session(train_dir, args.games, args.concurrent, args.tick_ms, first_participant=100, seed=args.seed)
    held_out = play_session(test_dir, args.test_games, args.concurrent, args.tick_ms, first_participant=200, seed=args.seed + 1)
    games_meta = load_play_games(train_dir, LAYOUT)
    assert len(games_meta) == args.games and all(g["ended"] == "finished" for g in games_meta), games_meta
    lateness = [x for g in played + held_out for x in g.lateness_ms[1:]]

    print("2. fitting: the 2019 BC fine-tuned on the played games, and BC on train + play from scratch")
    bc_2019 = shipped_path("bc", LAYOUT)
    tracking = TrackingConfig(root=str(WORK / "mlruns"), experiment="bnash-play-finetune")
    common = {"layout": LAYOUT, "data_dir": str(train_dir), "which": ["bc"], "seed": args.seed, "tracking": tracking}
    fits = {
        "bc_finetuned": BCTrainConfig(**common, splits=["play"], init_from=str(bc_2019), run_dir=str(WORK / "bc_finetuned")),
        "bc_train_play": BCTrainConfig(**common, splits=["train", "play"], run_dir=str(WORK / "bc_train_play")),
    }
    paths = {"bc_2019": str(bc_2019)}
    fit_summaries = {}
    for name, cfg in fits.items():
        (summary,) = train_human_models(cfg, log=lambda line: print(f"   {line}"))
        paths[name], fit_summaries[name] = summary["policy_path"], summary

    print("3. measuring on the held-out games and with the cook in the simulator")
    test = load_trials(test_dir, LAYOUT, "play")
    results: dict[str, Any] = {}
    for name, path in paths.items():
        policy = load_policy(path)
        rows = human_dataset(test, HORIZON, policy.encoding.observation, policy.encoding.history, human_seats(test_dir, test))
        s = score(policy.net, rows)
        mean, se = team_return(path, args.episodes, args.seed)
        results[name] = {"accuracy": round(s.accuracy, 4), "non_stay_accuracy": round(s.accuracy_non_stay, 4),
                         "log_loss": round(s.loss, 4), "team_return": round(mean, 2), "team_return_stderr": round(se, 2),
                         "policy": path}
    cook_self = team_return_cook(args.episodes, args.seed)
    print("4. Bayes-Nash with the cook: the 2019 BC, or the fine-tuned one, as PPO_BC's human model")
    tuned_type = TypeSpec("ppo_bc_tuned", robot="ppo_bc", human=paths["bc_finetuned"])
    agents: dict[str, list[str | TypeSpec]] = {
        "bayes_nash_sp_noop": ["ppo_sp", "ppo_noop0.75"], "bayes_nash_bc_noop": ["ppo_bc", "ppo_noop0.75"],
        "bayes_nash_bc_tuned_noop": [tuned_type, "ppo_noop0.75"]}
    bayes_nash: dict[str, dict[str, Any]] = {}
    for name, types in agents.items():
        mean, se = team_return(PlayerConfig(name=name, kind=PlayerKind.bayes_nash, types=list(types)), args.bn_episodes,
                               args.seed)
        bayes_nash[name] = {"team_return": round(mean, 2), "team_return_stderr": round(se, 2),
                            "types": [t if isinstance(t, str) else f"{t.name}(robot={t.robot}, human=fine-tuned BC)"
                                      for t in types]}
        print(f"   {name}: {mean:.1f} ± {se:.1f}", flush=True)
    bn_scores = np.asarray([g["score"] for g in games_meta], dtype=np.float64)
    bn_mean, bn_se = mean_and_stderr(bn_scores)

    lines = [
        f"cramped_room, the quirky cook as the person; {args.games} games to fine-tune on, {args.test_games} held out;"
        f" team return over {2 * args.episodes} simulated 400-step episodes (both seat orders)",
        f"{'model':<16} {'held-out acc':>12} {'non-STAY acc':>12} {'log-loss':>9} {'with the cook':>16}",
    ]
    for name, r in results.items():
        lines.append(f"{name:<16} {r['accuracy']:>12.3f} {r['non_stay_accuracy']:>12.3f} {r['log_loss']:>9.3f}"
                     f" {r['team_return']:>9.1f} ± {r['team_return_stderr']:<4.1f}")
    lines.append(f"(the cook with itself: {cook_self[0]:.1f} ± {cook_self[1]:.1f}; Bayes-Nash with the cook in the played"
                 f" games, through the server: {bn_mean:.1f} ± {bn_se:.1f})")
    lines.append(f"Bayes-Nash (k=4, H=10) with the cook, {2 * args.bn_episodes} simulated episodes:")
    for name, r in bayes_nash.items():
        lines.append(f"  {name:<26} types {', '.join(r['types'])}: {r['team_return']:.1f} ± {r['team_return_stderr']:.1f}")
    lines.append(f"tick lateness over the {len(played) + len(held_out)} played games: p50 {np.percentile(lateness, 50):.1f}"
                 f" ms, p95 {np.percentile(lateness, 95):.1f} ms, max {np.max(lateness):.1f} ms;"
                 f" wall-clock {time.time() - started:.0f} s")
    print("\n".join(lines))
    summary = {
        "games": args.games, "test_games": args.test_games, "tick_ms": args.tick_ms, "episodes_per_order": args.episodes,
        **{name: {k: v for k, v in r.items() if k != "policy"} for name, r in results.items()},
        "cook_with_itself": {"team_return": round(cook_self[0], 2), "team_return_stderr": round(cook_self[1], 2)},
        "bn_episodes_per_order": args.bn_episodes, **bayes_nash,
        "bayes_nash_with_cook_played": {"score": round(bn_mean, 2), "stderr": round(bn_se, 2)},
        "tick_lateness_ms": {"p50": round(float(np.percentile(lateness, 50)), 2),
                             "p95": round(float(np.percentile(lateness, 95)), 2), "max": round(float(np.max(lateness)), 2)},
        "fits": {n: {k: f[k] for k in ("epochs", "best_epoch", "val_accuracy", "val_accuracy_non_stay", "split")}
                 for n, f in fit_summaries.items()},
        "wall_clock_s": round(time.time() - started, 1),
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "play_finetune.json").write_text(json.dumps(summary, indent=2))
    (RESULTS / "play_finetune.txt").write_text("\n".join(lines) + "\n")
    print(json.dumps(summary))



if __name__ == "__main__":
    main()
