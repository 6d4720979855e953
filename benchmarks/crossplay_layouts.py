"""Cross-play on every layout in one view: each agent with H_proxy and with PPO_SP, layout by layout.

Reads each layout's ``bnash crossplay`` result, ``benchmarks/results/crossplay_<layout>.json`` (copied
from the command's output folder), and writes ``benchmarks/results/crossplay_layouts.md``: for the
agents every layout's cross-play has, the cell with H_proxy and the cell with PPO_SP as partner,
mean ± SE across the episode seeds (seed s plays training seed s's models). Ends with one JSON line.

    python benchmarks/crossplay_layouts.py
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from bnash.env.layouts import STUDY_LAYOUTS
from bnash.tables import markdown_table

RESULTS = Path("benchmarks/results")
PARTNERS = ("H_proxy", "PPO_SP")


def load(layout: str) -> dict[str, Any] | None:
    path = RESULTS / f"crossplay_{layout}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def main() -> None:
    found = {layout: d for layout in STUDY_LAYOUTS if (d := load(layout)) is not None}
    agents = [a for a in next(iter(found.values()))["agents"] if all(a in d["agents"] for d in found.values())]
    lines = ["# Cross-play on every layout (`benchmarks/crossplay_layouts.py`)", "",
             "Each agent (row) with H_proxy and with PPO_SP (columns), from each layout's `bnash crossplay`"
             " (`crossplay_<layout>.json`): mean ± SE across episode seeds, both seats.", ""]
    line: dict[str, float] = {}
    for partner in PARTNERS:
        rows = []
        for agent in agents:
            row = {"agent": agent}
            for layout, data in found.items():
                cell = next(c for c in data["cells"] if c["agent"] == agent and c["partner"] == partner)
                row[layout] = f"{cell['mean']:.1f} ± {cell['stderr']:.1f}"
                line[f"{layout}/{agent}/{partner}"] = round(cell["mean"], 1)
            rows.append(row)
        lines += [f"## With {partner}", "", markdown_table(rows, ["agent", *found]), ""]
    lines += ["Per layout: " + "; ".join(f"{layout}: {len(d['agents'])} agents, {d['episodes_per_seed']} episodes a seed"
                                          f" and cell, {d['wall_clock_s'] / 60:.1f} min" for layout, d in found.items()),
              ""]
    text = "\n".join(lines)
    print(text)
    (RESULTS / "crossplay_layouts.md").write_text(text)
    print(json.dumps(line))


if __name__ == "__main__":
    main()
