"""Markdown tables: the writer behind the tables bnash prints or saves (results, cross-play, sweeps)
and some benchmarks' reports; several benchmark scripts still write theirs by hand. Standard library
only."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any


def markdown_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    """A Markdown table of ``rows`` (mappings) in ``columns`` order; a missing cell is blank."""
    lines = ["| " + " | ".join(columns) + " |", "| " + " | ".join("---" for _ in columns) + " |"]
    lines += ["| " + " | ".join(str(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines)
