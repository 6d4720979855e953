"""How diverse the partner population is: its members' cross-play, and how differently they act on
the states humans visited (cramped_room, training seeds 0-4).

The members, per training seed s (the population stages' models, ``bnash pipeline
population.enabled=true``), by family:

- skill levels: PPO_SP at its start, its middle and its end (``ppo_sp_at0``, ``ppo_sp_at600k``,
  ``ppo_sp``);
- biases: self-play with a bias reward (``ppo_bias_onion_fetcher``, ``_dish_fetcher``, ``_server``,
  ``_no_potting``);
- noop: PPO_SP with noop rate 0.75, the partner PPO_noop^0.75 trained with.

Two figures:

- **Cross-play**: every member with every member, seed s's with seed s's, both positions; mean ±
  SE across seeds of the sparse team return. A diverse population has a matrix far from constant:
  members that do well together and badly with others.
- **Action distributions on the human trials' states** (the train split's states, both seats):
  each member's mean entropy (nats; a uniform choice of 6 actions is 1.79), and the mean total
  variation distance between every two members' distributions (0: they act alike; 1: never the
  same action).

Writes ``benchmarks/results/population_diversity.{json,md,png}``; ends with one JSON line:
``mean_off_diagonal``, ``mean_diagonal``, ``mean_entropy`` per member and the mean total
variation distance within and across families. ``--quick``: 2 seeds, 2 episodes a pairing, 2,000
states.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bnash.config import PlayerConfig
from bnash.data.trials import load_trials
from bnash.evaluate.harness import evaluate_pairing
from bnash.players import Player
from bnash.plots import crossplay_heatmap_png
from bnash.policies.registry import resolve_policy
from bnash.tables import markdown_table

LAYOUT = "cramped_room"
RESULTS = Path(__file__).resolve().parent / "results"
FAMILIES = {
    "skill": ["ppo_sp_at0", "ppo_sp_at600k", "ppo_sp"],
    "bias": ["ppo_bias_onion_fetcher", "ppo_bias_dish_fetcher", "ppo_bias_server", "ppo_bias_no_potting"],
    "noop": ["noop(ppo_sp,0.75)"],
}
MEMBERS = [m for family in FAMILIES.values() for m in family]
FAMILY_OF = {m: f for f, members in FAMILIES.items() for m in members}


def crossplay(seeds: list[int], episodes_per_unit: int) -> tuple[np.ndarray, np.ndarray]:
    """``(M, M)`` mean and SE across seeds of member i (agent) with member j (partner), both positions."""
    n = len(MEMBERS)
    mean, stderr = np.zeros((n, n)), np.zeros((n, n))
    for i, j in tqdm(list(itertools.product(range(n), range(n))), desc="cross-play", unit="pairing"):
        agent = Player(PlayerConfig(name=MEMBERS[i], policy=MEMBERS[i]))
        partner = Player(PlayerConfig(name=MEMBERS[j], policy=MEMBERS[j]))
        mean[i, j], stderr[i, j] = evaluate_pairing(agent, partner, LAYOUT, seeds, episodes_per_unit, 400).summary()
    return mean, stderr


def action_distributions(seeds: list[int], data_dir: str, max_states: int) -> dict[str, np.ndarray]:
    """Each seed's ``(M, 2 * N, 6)`` member distributions on N human states, both seats."""
    trials = load_trials(data_dir, LAYOUT, "train")
    rows = np.random.default_rng(0).permutation(trials.num_transitions)[:max_states]
    states = trials.states().select(np.sort(rows))
    out = {}
    for s in seeds:
        members = [resolve_policy(m, LAYOUT, s) for m in MEMBERS]
        out[str(s)] = np.stack([np.concatenate([m.action_probs(states, seat) for seat in (0, 1)]) for m in members])
    return out


def distribution_figures(dists: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Mean entropy per member ``(M,)`` and mean total variation distance ``(M, M)``, averaged over seeds."""
    entropy, distance = [], []
    for probs in dists.values():
        p = np.clip(probs, 1e-12, 1.0)
        entropy.append(-(probs * np.log(p)).sum(axis=2).mean(axis=1))
        distance.append(0.5 * np.abs(probs[:, None] - probs[None, :]).sum(axis=3).mean(axis=2))
    return np.mean(entropy, axis=0), np.mean(distance, axis=0)


def family_distances(distance: np.ndarray) -> dict[str, float]:
    """Mean total variation distance between members of the same family and of different families."""
    n = len(MEMBERS)
    within = [distance[i, j] for i in range(n) for j in range(i + 1, n) if FAMILY_OF[MEMBERS[i]] == FAMILY_OF[MEMBERS[j]]]
    across = [distance[i, j] for i in range(n) for j in range(i + 1, n) if FAMILY_OF[MEMBERS[i]] != FAMILY_OF[MEMBERS[j]]]
    return {"within_families": float(np.mean(within)), "across_families": float(np.mean(across))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="2 seeds, 2 episodes a pairing, 2,000 states")
    parser.add_argument("--data-dir", default=os.environ.get("BNASH_DATA_DIR", "data"))
    args = parser.parse_args()
    seeds = [0, 1] if args.quick else [0, 1, 2, 3, 4]
    mean, stderr = crossplay(seeds, 1 if args.quick else 2)
    entropy, distance = distribution_figures(action_distributions(seeds, args.data_dir, 2000 if args.quick else 10000))
    n = len(MEMBERS)
    off = ~np.eye(n, dtype=bool)
    line = {"mean_diagonal": round(float(np.diag(mean).mean()), 2), "mean_off_diagonal": round(float(mean[off].mean()), 2),
            "min_off_diagonal": round(float(mean[off].min()), 2),
            "mean_entropy": {m: round(float(e), 3) for m, e in zip(MEMBERS, entropy, strict=True)},
            **{f"total_variation_{k}": round(v, 3) for k, v in family_distances(distance).items()}}
    cross_rows = [{"agent \\ partner": MEMBERS[i], **{MEMBERS[j]: f"{mean[i, j]:.0f} ± {stderr[i, j]:.0f}" for j in range(n)}}
                  for i in range(n)]
    dist_rows = [{"member": MEMBERS[i], "family": FAMILY_OF[MEMBERS[i]], "entropy (nats)": f"{entropy[i]:.3f}",
                  **{MEMBERS[j]: f"{distance[i, j]:.2f}" for j in range(n)}} for i in range(n)]
    cross_md = markdown_table(cross_rows, ["agent \\ partner", *MEMBERS])
    dist_md = markdown_table(dist_rows, ["member", "family", "entropy (nats)", *MEMBERS])
    print(cross_md, "\n\n" + dist_md)
    if not args.quick:
        RESULTS.mkdir(exist_ok=True)
        (RESULTS / "population_diversity.md").write_text(
            f"`benchmarks/population_diversity.py`: cramped_room, training seeds {seeds}, each seed's members together.\n\n"
            "Cross-play: sparse team return, mean ± SE across seeds, 2 episodes in each position per seed.\n\n"
            + cross_md + "\n\nOn 10,000 states of the 2019 train split, both seats: each member's mean entropy and the mean"
            " total variation distance between two members' action distributions, averaged over seeds.\n\n" + dist_md + "\n")
        (RESULTS / "population_diversity.json").write_text(json.dumps(
            {"seeds": seeds, "members": MEMBERS, "families": FAMILIES, "crossplay_mean": mean.tolist(),
             "crossplay_stderr": stderr.tolist(), "entropy": entropy.tolist(), "total_variation": distance.tolist(),
             "summary": line}, indent=1))
        crossplay_heatmap_png(mean, stderr, MEMBERS, MEMBERS, RESULTS / "population_diversity.png",
                              f"cramped_room: the population's members in cross-play, seeds {seeds}")
    print(json.dumps(line))


if __name__ == "__main__":
    main()
