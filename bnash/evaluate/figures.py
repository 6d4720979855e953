"""Figures: belief traces of the Bayes-Nash agent and the results bar chart (matplotlib, Agg)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def belief_trace_png(trace: np.ndarray, type_names: Sequence[str], path: str | Path, title: str = "") -> Path:
    """Stacked belief over types against the timestep: ``trace`` is ``(T + 1, num_types)``."""
    path = Path(path)
    fig, ax = plt.subplots(figsize=(8, 3))
    steps = np.arange(trace.shape[0])
    ax.stackplot(steps, trace.T, labels=list(type_names), alpha=0.85)
    ax.set_xlim(0, max(1, trace.shape[0] - 1))
    ax.set_ylim(0, 1)
    ax.set_xlabel("timestep")
    ax.set_ylabel("belief")
    ax.set_title(title or "belief over partner types")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def results_bar_chart(
    results: Mapping[str, Mapping[str, tuple[float, float]]],
    path: str | Path,
    title: str,
    reference_lines: Mapping[str, float] | None = None,
) -> Path:
    """Grouped bars: ``results[condition][agent] = (mean, stderr)``; error bars are standard errors."""
    path = Path(path)
    conditions = list(results)
    fig, ax = plt.subplots(figsize=(max(6, 3 * len(conditions)), 4))
    width = 0.8 / max(len(r) for r in results.values())
    # One colour per agent across conditions, so the same agent reads the same in every group.
    names = list(dict.fromkeys(agent for r in results.values() for agent in r))
    colours = {name: plt.get_cmap("tab10")(i % 10) for i, name in enumerate(names)}
    labelled: set[str] = set()
    for c, condition in enumerate(conditions):
        for a, (agent, (mean, stderr)) in enumerate(results[condition].items()):
            x = c + (a - (len(results[condition]) - 1) / 2) * width
            ax.bar(x, mean, width * 0.95, yerr=stderr, capsize=4, color=colours[agent],
                   label=None if agent in labelled else agent)
            labelled.add(agent)
            ax.text(x, mean + stderr + 2, f"{mean:.0f}", ha="center", fontsize=8)
    for label, value in (reference_lines or {}).items():
        ax.axhline(value, ls="--", lw=1, color="grey")
        ax.text(len(conditions) - 0.5, value, label, fontsize=7, va="bottom", ha="right", color="grey")
    ax.set_xticks(range(len(conditions)), conditions)
    ax.set_ylabel("sparse team return per episode")
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
