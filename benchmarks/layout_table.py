"""The paper's agents on every layout: one table from each layout's ``bnash experiment`` results.

Each layout's ``results.json`` is what ``bnash experiment env=<layout> seeds=[0]
output_dir=outputs/experiment_<layout>`` wrote (training seed 0, 20 episodes of 400 steps per
pairing, 10 in each seat), copied to ``benchmarks/results/layouts/<layout>/results.json``. With one
training seed there is no standard error across seeds, so the table gives means only. Beside them:
PPO_SP in self-play and the layout's human-human anchor (first 400 steps of the 2019 games,
``benchmarks/results/human_anchors.json``).

Writes ``benchmarks/results/layouts.md``; ends with one JSON line.
"""

from __future__ import annotations

import json
from pathlib import Path

RESULTS = Path("benchmarks/results")
AGENTS = [("without_human_data", "PPO_SP"), ("without_human_data", "PPO_noop0.75"), ("without_human_data", "Bayes-Nash"),
          ("with_human_data", "PPO_BC"), ("with_human_data", "Bayes-Nash")]
LABELS = ["PPO_SP", "PPO_noop0.75", "Bayes-Nash (no human data)", "PPO_BC", "Bayes-Nash (human data)"]


def main() -> None:
    anchors = json.loads((RESULTS / "human_anchors.json").read_text())["anchors"]
    lines = ["| layout | partner | " + " | ".join(LABELS) + " | human + human (first 400 steps) |",
             "| --- | --- | " + " | ".join("---" for _ in LABELS) + " | --- |"]
    summary: dict[str, dict[str, float]] = {}
    for path in sorted(RESULTS.glob("layouts/*/results.json")):
        layout, results = path.parent.name, json.loads(path.read_text())
        human = anchors[layout]["all"]["first_400"]
        for experiment, partner in (("exp1_ppo_sp", "PPO_SP"), ("exp2_h_proxy", "H_proxy")):
            values = [results[experiment][condition][agent]["mean"] for condition, agent in AGENTS]
            summary |= {f"{layout}/{experiment}/{label}": round(v, 1) for label, v in zip(LABELS, values, strict=True)}
            lines.append(f"| {layout} | {partner} | " + " | ".join(f"{v:.1f}" for v in values)
                         + f" | {human['mean']:.1f} ± {human['stderr']:.1f} |")
    text = "\n".join(lines)
    print(text)
    (RESULTS / "layouts.md").write_text(text + "\n")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
