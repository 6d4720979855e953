"""What does not learn among the shipped models, and the figures that say why.

Three findings, each from files already in the repository (no training, no episodes):

1. **PPO_noop^1, a partner that always stays.** For each layout and seat, which stations a player
   can use when the other player stays on its start cell: a breadth-first search over the floor
   from the player's start, with the partner's cell blocked (:mod:`bnash.env.layouts`). A seat that
   cannot reach an onion, a dish, a pot and the serving window cannot score alone. Beside it, each
   (layout, seed)'s learning history (``benchmarks/results/training/``): the best sparse and shaped
   training return and the first step with a soup, and its evaluation with its training partner
   (``benchmarks/results/shipped_models.json``, both seats). Each PPO_noop^p starts from its seed's
   PPO_SP (``init_from_partner``), so its first iteration's entropy is PPO_SP's.
2. **The clones (BC and H_proxy).** Early stopping on the validation game(s) a seed holds out: the
   epoch it kept, against the clone's return with itself. Spearman's rank correlation (scipy) across
   all clones, each return taken relative to the mean of its (layout, model) over seeds.
3. **PPO_BC** trains with the BC of its seed: its return with that BC against BC's own return with
   itself, rank-correlated the same way.

Writes ``benchmarks/results/not_learning.md`` and ``.json``; ends with one JSON line.
"""

from __future__ import annotations

import json
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from bnash.env.constants import DISH_DISPENSER, FLOOR, ONION_DISPENSER, POT, SERVING
from bnash.env.layouts import STUDY_LAYOUTS, Layout, load_layout
from bnash.policies.artifact import load_policy
from bnash.tables import markdown_table

MODELS, RESULTS = Path("bnash/models"), Path("benchmarks/results")
STATIONS = {"onion": ONION_DISPENSER, "dish": DISH_DISPENSER, "pot": POT, "serving": SERVING}
SEEDS = range(5)


def usable_alone(layout: Layout, seat: int) -> dict[str, bool]:
    """Which kinds of station the player in ``seat`` can face while the other stays on its start cell."""
    blocked = int(layout.start_cells[1 - seat])
    start = int(layout.start_cells[seat])
    seen, queue = {start}, deque([start])
    while queue:
        cell = queue.popleft()
        for nxt in layout.neighbour[cell]:
            nxt = int(nxt)
            if nxt >= 0 and nxt not in seen and nxt != blocked and layout.terrain[nxt] == FLOOR:
                seen.add(nxt)
                queue.append(nxt)
    faced = {int(layout.terrain[n]) for cell in seen for n in layout.neighbour[cell] if n >= 0}
    return {name: code in faced for name, code in STATIONS.items()}


def history(layout: str, seed: int) -> list[dict[str, float]] | None:
    found = sorted((RESULTS / "training").glob(f"ppo_noop1_{layout}_s{seed}_*history.json"))
    return json.loads(found[0].read_text()) if found else None


def noop1_rows(evaluated: dict[str, Any]) -> list[dict[str, Any]]:
    rows = []
    for layout in STUDY_LAYOUTS:
        lay = load_layout(layout)
        seats = {seat: usable_alone(lay, seat) for seat in (0, 1)}
        for seed in SEEDS:
            h = history(layout, seed)
            if h is None:
                continue
            first = next((r["env_steps"] for r in h if r["train/sparse_return"] > 0), None)
            rows.append({"layout": layout, "seed": seed,
                         "seats_that_can_cook_alone": [s for s in seats if all(seats[s].values())],
                         "blocked_stations": {s: [k for k, ok in seats[s].items() if not ok] for s in seats},
                         "evaluation": evaluated[f"{layout}/ppo_noop1"]["per_seed"][str(seed)],
                         "best_train_sparse": max(r["train/sparse_return"] for r in h),
                         "best_train_shaped": max(r["train/shaped_return"] for r in h),
                         "first_soup_env_steps": first, "env_steps": h[-1]["env_steps"],
                         "entropy_first": h[0]["train/entropy"], "entropy_max": max(r["train/entropy"] for r in h),
                         "shaping_off_env_steps": next((r["env_steps"] for r in h if r["train/shaping_factor"] <= 0),
                                                       None)})
    return rows


def relative(values: dict[tuple[str, str, int], float]) -> dict[tuple[str, str, int], float]:
    """Each value over the mean of its (layout, model) across seeds."""
    means = {}
    for (layout, name, _), v in values.items():
        means.setdefault((layout, name), []).append(v)
    return {k: v / np.mean(means[k[:2]]) if np.mean(means[k[:2]]) else float("nan") for k, v in values.items()}


def clone_rows(evaluated: dict[str, Any]) -> list[dict[str, Any]]:
    rows = []
    for layout in STUDY_LAYOUTS:
        for name in ("bc", "h_proxy"):
            for seed in SEEDS:
                path = MODELS / layout / f"{name}_s{seed}.pt"
                if not path.is_file():
                    continue
                meta = load_policy(path).metadata
                rows.append({"layout": layout, "model": name, "seed": seed, "best_epoch": meta["best_epoch"],
                             "epochs": meta["epochs"], "val_games": meta["val_games"],
                             "val_accuracy": round(meta["val_accuracy"], 3),
                             "return_with_itself": evaluated[f"{layout}/{name}"]["per_seed"][str(seed)]})
    return rows


def spearman(xs: list[float], ys: list[float]) -> dict[str, float]:
    result = stats.spearmanr(xs, ys)
    return {"rho": round(float(result.statistic), 3), "p": float(result.pvalue), "n": len(xs)}


def noop1_table(noop1: list[dict[str, Any]]) -> str:
    columns = ["layout", "seed", "seat 0 cannot reach", "seat 1 cannot reach", "best sparse (train)", "best shaped (train)",
               "first soup at env step", "entropy, first / max", "shaped reward off at", "evaluation"]
    rows = []
    for r in noop1:
        blocked = [", ".join(r["blocked_stations"][s]) or "nothing" for s in (0, 1)]
        first = f"{r['first_soup_env_steps']:,.0f}" if r["first_soup_env_steps"] is not None else "never"
        off = f"{r['shaping_off_env_steps']:,.0f}" if r["shaping_off_env_steps"] is not None else "never"
        rows.append(dict(zip(columns, [r["layout"], r["seed"], *blocked, f"{r['best_train_sparse']:.1f}",
                                       f"{r['best_train_shaped']:.1f}", f"{first} of {r['env_steps']:,.0f}",
                                       f"{r['entropy_first']:.2f} / {r['entropy_max']:.2f}", off,
                                       f"{r['evaluation']:.0f}"], strict=True)))
    return markdown_table(rows, columns)


def clones_table(clones: list[dict[str, Any]]) -> str:
    rows = [{"layout": r["layout"], "model": r["model"], "seed": r["seed"], "validation games": r["val_games"],
             "epoch kept / trained": f"{r['best_epoch']} / {r['epochs']}", "validation accuracy": f"{r['val_accuracy']:.3f}",
             "return with itself": f"{r['return_with_itself']:.0f}"} for r in clones]
    return markdown_table(rows, ["layout", "model", "seed", "validation games", "epoch kept / trained",
                                 "validation accuracy", "return with itself"])


def ppo_bc_table(ppo_bc: list[dict[str, Any]]) -> str:
    rows = [{"layout": r["layout"], "seed": r["seed"], "BC with itself": f"{r['bc']:.0f}",
             "PPO_BC with BC": f"{r['ppo_bc']:.0f}"} for r in ppo_bc]
    return markdown_table(rows, ["layout", "seed", "BC with itself", "PPO_BC with BC"])


def markdown(noop1: list[dict[str, Any]], clones: list[dict[str, Any]], clone_corr: dict[str, float],
             ppo_bc: list[dict[str, Any]], ppo_bc_corr: dict[str, float]) -> str:
    lines = ["# What does not learn (`benchmarks/not_learning.py`)", "",
             "## PPO_noop^1: trained beside a partner that always stays", "",
             "Stations out of reach of each seat while the other player stays on its start cell (breadth-first"
             " search of the floor); the learning history's best sparse and shaped training returns, its first"
             " soup, and the evaluation with its training partner (both seats, `shipped_models.json`).", "",
             noop1_table(noop1),
             "", "## The clones: early stopping against their play", "",
             f"Spearman's rank correlation of the epoch early stopping kept with the clone's return with itself"
             f" (relative to its layout and model's mean over seeds), across {clone_corr['n']} clones:"
             f" rho = {clone_corr['rho']:.2f}, p = {clone_corr['p']:.2g}.", "",
             clones_table(clones),
             "", "## PPO_BC and the BC it trained with", "",
             f"Spearman's rank correlation of BC's return with itself and PPO_BC's return with that BC (both relative"
             f" to their layout's mean), across {ppo_bc_corr['n']} seeds: rho = {ppo_bc_corr['rho']:.2f},"
             f" p = {ppo_bc_corr['p']:.2g}.", "",
             ppo_bc_table(ppo_bc)]
    return "\n".join(lines) + "\n"


def main() -> None:
    evaluated = json.loads((RESULTS / "shipped_models.json").read_text())
    noop1 = noop1_rows(evaluated)
    clones = clone_rows(evaluated)
    rel = relative({(r["layout"], r["model"], r["seed"]): r["return_with_itself"] for r in clones})
    clone_corr = spearman([r["best_epoch"] for r in clones], [rel[r["layout"], r["model"], r["seed"]] for r in clones])
    ppo_bc = [{"layout": layout, "seed": seed, "bc": evaluated[f"{layout}/bc"]["per_seed"][str(seed)],
               "ppo_bc": evaluated[f"{layout}/ppo_bc"]["per_seed"][str(seed)]}
              for layout in STUDY_LAYOUTS for seed in SEEDS]
    rel_bc = relative({(r["layout"], "bc", r["seed"]): r["bc"] for r in ppo_bc})
    rel_ppo_bc = relative({(r["layout"], "ppo_bc", r["seed"]): r["ppo_bc"] for r in ppo_bc})
    ppo_bc_corr = spearman([rel_bc[r["layout"], "bc", r["seed"]] for r in ppo_bc],
                           [rel_ppo_bc[r["layout"], "ppo_bc", r["seed"]] for r in ppo_bc])
    text = markdown(noop1, clones, clone_corr, ppo_bc, ppo_bc_corr)
    print(text)
    (RESULTS / "not_learning.md").write_text(text)
    summary = {"noop1": noop1, "clones": clones, "clones_best_epoch_vs_return": clone_corr, "ppo_bc": ppo_bc,
               "bc_vs_ppo_bc": ppo_bc_corr}
    (RESULTS / "not_learning.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps({"clones_best_epoch_vs_return": clone_corr, "bc_vs_ppo_bc": ppo_bc_corr,
                      "noop1_never_a_soup": [f"{r['layout']}/s{r['seed']}" for r in noop1 if r["first_soup_env_steps"] is None]}))


if __name__ == "__main__":
    main()
