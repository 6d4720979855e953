"""How often the 2019 unstuck rule would call a real human's action impossible, on the human trials.

The rule (:mod:`bnash.policies.unstuck`) plays BC and H_proxy: a player whose last 3 actions
changed neither its position nor its orientation may not take any of those actions again. The
Bayes-Nash filter can score a type's human model as it is played, with the rule
(``bayes_nash.emission=played``), or by the model's own distribution (``base``, the default). This
script measures, on every game of the 2019 human-human trials and each of the two players, with the
library's own rule (:class:`~bnash.policies.unstuck.StuckHistory`):

- the share of steps at which the rule is in force (the player is "stuck");
- the share of steps at which the human then takes an action the rule removes. Under
  ``emission=played`` a clone type gives such an action probability 0, so the filter's floor
  alone would score it.

Writes ``benchmarks/results/stuck_rule_trials.{json,md}``; ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from bnash.data.trials import load_trials
from bnash.policies.unstuck import DEFAULT_STUCK_WINDOW, StuckHistory
from bnash.tables import markdown_table

RESULTS = Path(__file__).resolve().parent / "results"


def split_figures(data_dir: str, layout: str, split: str, window: int) -> dict[str, float]:
    """The rule's figures over every game and seat of one split of the trials."""
    trials = load_trials(data_dir, layout, split)
    states = trials.states()
    steps = in_force = removed_taken = 0
    for game in np.unique(trials.game):
        rows = np.flatnonzero(trials.game == game)
        rows = rows[np.argsort(trials.step[rows], kind="stable")]
        for seat in (0, 1):
            history = StuckHistory(window, 1)
            for row in rows:
                state = states.select(np.array([row]))
                action = trials.joint_action[row : row + 1, seat].astype(np.int64)
                removed = history.removed(state, seat)[0]
                steps += 1
                in_force += int(removed.any())
                removed_taken += int(removed[action[0]])
                history.record(state, seat, action)
    return {"steps": steps, "rule_in_force_share": in_force / steps, "removed_action_share": removed_taken / steps,
            "removed_action_share_when_in_force": removed_taken / max(in_force, 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-dir", default="data")
    parser.add_argument("--layout", default="cramped_room")
    parser.add_argument("--window", type=int, default=DEFAULT_STUCK_WINDOW)
    args = parser.parse_args()
    figures = {split: split_figures(args.data_dir, args.layout, split, args.window) for split in ("train", "test")}
    for split, f in figures.items():
        print(f"{split}: {f['steps']} steps; rule in force {f['rule_in_force_share']:.1%}; the human takes a removed"
              f" action in {f['removed_action_share']:.1%} of steps ({f['removed_action_share_when_in_force']:.1%}"
              " of the steps the rule is in force)")
    result = {"layout": args.layout, "window": args.window, "splits": figures}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "stuck_rule_trials.json").write_text(json.dumps(result, indent=1) + "\n")
    columns = ["split", "player-steps", "rule in force", "human takes a removed action", "the same, of the steps in force"]
    rows = [dict(zip(columns, [split, f["steps"], f"{f['rule_in_force_share']:.1%}", f"{f['removed_action_share']:.1%}",
                               f"{f['removed_action_share_when_in_force']:.1%}"], strict=True))
            for split, f in figures.items()]
    table = markdown_table(rows, columns)
    (RESULTS / "stuck_rule_trials.md").write_text(
        f"# The unstuck rule on the 2019 human trials ({args.layout}, window {args.window})\n\n{table}\n")
    print(json.dumps({"layout": args.layout, **{f"{split}_removed_action_share": round(f["removed_action_share"], 4)
                                                for split, f in figures.items()}}))


if __name__ == "__main__":
    main()
