"""Markdown tables: the writer behind the tables bnash prints or saves (results, cross-play, sweeps)
and the benchmarks' reports. Still by hand: ``benchmarks/cluster_sweep.py``'s and
``benchmarks/sweep_job_profile.py``'s tables, the profile ``benchmarks/train_speed.py`` prints (a pipe
table without a separator line), and the human-human row of ``benchmarks/layout_table.py``'s layout
tables (its blank cells are ``| |``, where this writer's are ``|  |``). Standard library only."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any


def markdown_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    """A Markdown table of ``rows`` (mappings) in ``columns`` order; a missing cell is blank."""
    lines = ["| " + " | ".join(columns) + " |", "| " + " | ".join("---" for _ in columns) + " |"]
    lines += ["| " + " | ".join(str(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines)
