"""The human models against the published setting (Carroll et al. 2019, REFERENCE §3).

Part 1, the shipped models: on cramped_room, 400-step episodes in both player orders, mean ±
standard error over episodes, beside Carroll et al.'s numbers; and BC's and H_proxy's accuracy on
their own held-out games, measured here from the trials (the games the model's seeded split held
out), overall and on the non-STAY rows.

Part 2, the encodings side by side (``--skip-encodings`` leaves it out): BC and H_proxy fitted
here on the same training games and scored on the same held-out games, once per observation
(bnash's compact features, the 2019 features, the 2019 features with the own previous action),
with their confusion matrices, then H_proxy + H_proxy and BC + H_proxy played with each pair.

Writes ``benchmarks/results/human_models.json`` (everything) and ends with one JSON line of the
pair means and the two held-out non-STAY accuracies.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from bnash.data.trials import load_trials
from bnash.env import constants as C
from bnash.env.layouts import load_layout
from bnash.episodes import mean_and_stderr, play_episodes
from bnash.policies.artifact import EncodingSpec, TorchPolicy
from bnash.policies.base import Policy
from bnash.policies.registry import UnknownPolicyError, resolve_policy
from bnash.policies.unstuck import UnstuckPolicy
from bnash.train.bc import MODEL_SPLITS, fit_bc, human_dataset, score, split_validation
from bnash.train.bc.data import class_balance

LAYOUT = "cramped_room"
RESULTS = Path(__file__).resolve().parent / "results" / "human_models.json"
PAIRS = [
    ("ppo_sp", "ppo_sp", "198.8 ± 4.1"),
    ("ppo_sp", "h_proxy", "96.8 ± 5.3 / 111.2 ± 3.0"),
    ("bc", "h_proxy", "103.5 ± 3.4 / 110.0 ± 3.4"),
    ("ppo_bc", "h_proxy", "156.4 ± 1.5 / 163.9 ± 1.6"),
    ("h_proxy", "h_proxy", "115.0 ± 3.3"),
]
ENCODINGS = [  # (label, observation, history)
    ("compact features (before)", "features", "none"),
    ("2019 features (shipped)", "featurize_2019", "none"),
    ("2019 features + previous action", "featurize_2019", "prev_action"),
]


def play_both_orders(a: Policy, b: Policy, episodes: int, rng: np.random.Generator) -> list[np.ndarray]:
    layout = load_layout(LAYOUT)
    return [play_episodes(layout, a, b, episodes, rng).sparse_return, play_episodes(layout, b, a, episodes, rng).sparse_return]


def held_out_scores(policy: Policy, model: str, data_dir: str) -> dict[str, object]:
    """Accuracy of a shipped human model on the games its seeded split held out, from the trials."""
    base = policy.base if isinstance(policy, UnstuckPolicy) else policy
    assert isinstance(base, TorchPolicy)
    meta, enc = base.metadata, base.encoding
    data = human_dataset(load_trials(data_dir, LAYOUT, MODEL_SPLITS[model]), enc.horizon_steps, enc.observation,
                         enc.history)
    parts = split_validation(data, float(meta.get("val_fraction", 0.15)), int(meta.get("seed", 0)))
    s = score(base.net, parts.val)
    return {"val_games": list(parts.val_games), "accuracy": s.accuracy, "non_stay_accuracy": s.accuracy_non_stay,
            "stay_share": float(class_balance(parts.val.actions)[C.STAY]), "confusion": s.confusion.tolist()}


def part_shipped(episodes: int, data_dir: str, rng: np.random.Generator) -> dict[str, object]:
    pairs: dict[str, dict[str, object]] = {}
    print(f"{'pair':<20}{'first order':>16}{'second order':>16}{'both':>16}   Carroll et al.")
    for a, b, published in PAIRS:
        try:
            orders = play_both_orders(resolve_policy(a, LAYOUT), resolve_policy(b, LAYOUT), episodes, rng)
        except UnknownPolicyError as err:
            print(f"{a} + {b}: skipped ({err})")
            continue
        both = mean_and_stderr(np.concatenate(orders))
        cells = [mean_and_stderr(o) for o in orders]
        print(f"{a + ' + ' + b:<20}" + "".join(f"{m:>10.1f} ± {s:.1f}" for m, s in [*cells, both]) + f"   {published}")
        pairs[f"{a}+{b}"] = {"mean": both[0], "stderr": both[1], "orders": [list(c) for c in cells], "carroll": published}
    held = {}
    for model in MODEL_SPLITS:
        held[model] = held_out_scores(resolve_policy(model, LAYOUT), model, data_dir)
        h = held[model]
        print(f"{model}: held-out games {h['val_games']} of the {MODEL_SPLITS[model]} split: accuracy {h['accuracy']:.3f},"
              f" non-STAY {h['non_stay_accuracy']:.3f}, always-STAY {h['stay_share']:.3f} (published 0.62 to 0.71 overall)")
    return {"pairs": pairs, "held_out": held}


def part_encodings(episodes: int, data_dir: str, rng: np.random.Generator) -> list[dict[str, object]]:
    rows = []
    print(f"\n{'encoding':<34}{'model':<9}{'acc':>7}{'non-STAY':>10}{'loss':>8}{'STAY share':>12}")
    for label, observation, history in ENCODINGS:
        policies: dict[str, Policy] = {}
        row: dict[str, object] = {"encoding": label, "observation": observation, "history": history}
        for model, split in MODEL_SPLITS.items():
            data = human_dataset(load_trials(data_dir, LAYOUT, split), observation=observation, history=history)
            parts = split_validation(data, 0.15, seed=0)
            fit = fit_bc(parts.train, parts.val, observation=observation, seed=0)
            s = score(fit.net, parts.val)
            stay = float(class_balance(parts.val.actions)[C.STAY])
            print(f"{label:<34}{model:<9}{s.accuracy:>7.3f}{s.accuracy_non_stay:>10.3f}{s.loss:>8.4f}{stay:>12.3f}")
            row[model] = {"accuracy": s.accuracy, "non_stay_accuracy": s.accuracy_non_stay, "loss": s.loss,
                          "stay_share": stay, "val_games": list(parts.val_games), "confusion": s.confusion.tolist(),
                          "epochs": fit.epochs}
            policies[model] = UnstuckPolicy(TorchPolicy(fit.net, EncodingSpec(observation, LAYOUT, history=history),
                                                        name=model, kind=model))
        for a in ("h_proxy", "bc"):
            both = mean_and_stderr(np.concatenate(play_both_orders(policies[a], policies["h_proxy"], episodes, rng)))
            row[f"{a}+h_proxy"] = {"mean": both[0], "stderr": both[1]}
            print(f"{'':<34}{a} + h_proxy: {both[0]:.1f} ± {both[1]:.1f} ({2 * episodes} episodes)")
        rows.append(row)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=50, help="episodes per player order")
    parser.add_argument("--quick", action="store_true", help="10 episodes per order, encodings with 10 too")
    parser.add_argument("--skip-encodings", action="store_true", help="leave out part 2")
    parser.add_argument("--data-dir", default="data")
    args = parser.parse_args()
    torch.set_num_threads(1)
    episodes = 10 if args.quick else args.episodes
    rng = np.random.default_rng(0)
    start = time.time()
    shipped = part_shipped(episodes, args.data_dir, rng)
    encodings = [] if args.skip_encodings else part_encodings(episodes, args.data_dir, rng)
    pairs = shipped["pairs"]
    assert isinstance(pairs, dict)
    held = shipped["held_out"]
    assert isinstance(held, dict)
    line: dict[str, object] = {name: round(float(p["mean"]), 2) for name, p in pairs.items()}
    line["bc_nonstay_accuracy"] = round(float(held["bc"]["non_stay_accuracy"]), 4)
    line["h_proxy_nonstay_accuracy"] = round(float(held["h_proxy"]["non_stay_accuracy"]), 4)
    if "ppo_bc+h_proxy" in line and "ppo_sp+h_proxy" in line:
        line["ppo_bc_over_ppo_sp_with_h_proxy"] = round(float(line["ppo_bc+h_proxy"]) / float(line["ppo_sp+h_proxy"]), 3)
    if not args.quick:
        RESULTS.write_text(json.dumps({"episodes_per_order": episodes, "wall_clock_s": time.time() - start,
                                       "shipped": shipped, "encodings": encodings, "summary": line}, indent=1))
    print(json.dumps(line))


if __name__ == "__main__":
    main()
