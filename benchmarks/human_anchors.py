"""Human-human anchors per layout: the sparse team return of the 2019 human-human games.

For every layout of the 2019 study and for its train games, its test games and all of them: the
number of games, their lengths, and mean ± standard error across games of three figures
(:mod:`bnash.data.anchors`): the whole game as played, its first 400 steps, and its return per 400
steps (the games last about 1,200 steps, so the last two set beside a 400-step agent episode).

Reads the human-data cache ($BNASH_DATA_DIR, else data/; `bnash data fetch` builds it). Prints a
table per layout, writes ``benchmarks/results/human_anchors.json`` and ``.md``, and ends with one
JSON line: per layout, the first-400-steps and per-400-steps means of all games.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from bnash.data.anchors import MEASURES, GameReturns, anchor_summary, game_returns
from bnash.data.trials import SPLITS, load_trials
from bnash.env.layouts import HUMAN_DATA_NAMES, STUDY_LAYOUTS
from bnash.evaluate.published import carroll_text
from bnash.tables import markdown_table

RESULTS = Path(__file__).resolve().parent / "results"
LABELS = {"full": "whole game", "first_400": "first 400 steps", "per_400": "per 400 steps"}


def layout_anchors(data_dir: str, layout: str) -> dict[str, dict[str, object]]:
    """``{split: anchor_summary}`` for the train games, the test games and all of them."""
    per_split = {}
    for split in SPLITS:
        trials = load_trials(data_dir, layout, split)
        per_split[split] = game_returns(trials.team_reward, trials.game, trials.step)
    per_split["all"] = GameReturns.concat(list(per_split.values()))
    return {split: anchor_summary(returns) for split, returns in per_split.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data-dir", default=os.environ.get("BNASH_DATA_DIR", "data"), help="the human-data cache")
    args = parser.parse_args()

    anchors = {layout: layout_anchors(args.data_dir, layout) for layout in STUDY_LAYOUTS}
    rows = []
    for layout, splits in anchors.items():
        for split, s in splits.items():
            row = {"layout": layout, "2019 name": HUMAN_DATA_NAMES[layout], "split": split, "games": s["games"],
                   "steps per game": f"{s['steps_min']}-{s['steps_max']}"}
            for measure in MEASURES:
                value = s[measure]
                assert isinstance(value, dict)
                row[LABELS[measure]] = f"{value['mean']:.1f} ± {value['stderr']:.1f}"
            row["Carroll et al., first 400"] = carroll_text(layout, "human + human") if split == "test" else ""
            rows.append(row)
    columns = ["layout", "2019 name", "split", "games", "steps per game", *LABELS.values(), "Carroll et al., first 400"]
    for layout in STUDY_LAYOUTS:
        print(markdown_table([r for r in rows if r["layout"] == layout], columns), end="\n\n")
    shortest = min(int(str(s["steps_min"])) for splits in anchors.values() for s in splits.values())
    longest = max(int(str(s["steps_max"])) for splits in anchors.values() for s in splits.values())
    cramped = anchors["cramped_room"]["test"]["first_400"]
    assert isinstance(cramped, dict)
    note = ("Sparse team return (20 per soup) of the 2019 human-human games, computed by bnash from the trials"
            " (`benchmarks/human_anchors.py`, `bnash.data.anchors`): mean ± standard error (ddof 1) across games."
            f" The games ran on a clock, so they last {shortest:,}-{longest:,} joint steps (about three 400-step"
            " episodes). *whole game*: the game's return as played; *first 400 steps*: its first 400 steps (Carroll"
            " et al.'s window); *per 400 steps*: its whole return x 400 / its length. The last two compare with a"
            f" 400-step agent episode. On cramped_room's test games bnash finds {cramped['mean']:.1f} in the first 400"
            f" steps, Carroll et al. 97.5; their ± 4.3 is not the standard error across those games"
            f" ({cramped['stderr']:.1f} here).")
    faster = [layout for layout, splits in anchors.items()
              if _mean(splits["all"], "per_400") > _mean(splits["all"], "first_400")]
    if faster:
        where = "every layout" if len(faster) == len(anchors) else ", ".join(faster)
        note += f" On {where} the rate per 400 steps is above the first 400 steps: the pairs score faster later in a game."
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "human_anchors.md").write_text(f"{note}\n\n{markdown_table(rows, columns)}\n")
    (RESULTS / "human_anchors.json").write_text(json.dumps({"note": note, "anchors": anchors}, indent=1))

    print(json.dumps({layout: {"first_400": round(_mean(splits["all"], "first_400"), 1),
                               "per_400": round(_mean(splits["all"], "per_400"), 1), "games": splits["all"]["games"]}
                      for layout, splits in anchors.items()}))


def _mean(summary: dict[str, object], measure: str) -> float:
    value = summary[measure]
    assert isinstance(value, dict)
    return float(value["mean"])


if __name__ == "__main__":
    main()
