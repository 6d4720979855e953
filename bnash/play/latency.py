"""Latency summaries of ``bnash play``: one percentile summary for the server's live statistics, the
recorded games' metadata and ``benchmarks/play_load.py``."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


def percentile_summary(values: Iterable[float], digits: int = 3) -> dict[str, float]:
    """``{"p50", "p95", "p99", "max", "mean"}`` of ``values``, rounded to ``digits``; ``{}`` for none."""
    arr = np.asarray(list(values), dtype=np.float64)
    if arr.size == 0:
        return {}
    quantiles = {f"p{q}": float(np.percentile(arr, q)) for q in (50, 95, 99)}
    return {k: round(v, digits) for k, v in (quantiles | {"max": float(arr.max()), "mean": float(arr.mean())}).items()}
