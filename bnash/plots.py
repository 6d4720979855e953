"""Every figure bnash draws, in one module (matplotlib, Agg): training curves, the human models'
confusion matrices, belief traces, the results bar charts, the cross-play heatmap, and a user
study's paired returns and Likert answers.

Neutral ground: ``train/`` and ``evaluate/`` both import it, and it imports neither.
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import FuncFormatter

from bnash.env import constants as C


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
    # Wrapped to the figure's width, so that a long title is never cut at the edges.
    ax.set_title("\n".join(textwrap.wrap(title, width=int(fig.get_figwidth() * 9))), fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def bc_learning_curve_png(history: Sequence[Mapping[str, float]], best_epoch: int, stay_share: float, path: str | Path,
                          title: str) -> Path:
    """Loss and accuracy per epoch (train and validation), the best epoch and the always-STAY line."""
    path = Path(path)
    epochs = [h["epoch"] for h in history]
    fig, (ax_loss, ax_acc) = plt.subplots(1, 2, figsize=(10, 4))
    ax_loss.plot(epochs, [h["bc/train_loss"] for h in history], label="train")
    ax_loss.plot(epochs, [h["bc/val_loss"] for h in history], label="validation")
    ax_loss.set_ylabel("cross-entropy")
    ax_acc.plot(epochs, [h["bc/train_accuracy"] for h in history], label="train")
    ax_acc.plot(epochs, [h["bc/val_accuracy"] for h in history], label="validation")
    ax_acc.plot(epochs, [h["bc/val_accuracy_non_stay"] for h in history], label="validation, non-STAY rows")
    ax_acc.axhline(stay_share, color="k", ls=":", label=f"always STAY ({stay_share:.2f})")
    ax_acc.set_ylabel("accuracy")
    ax_acc.set_ylim(0, 1)
    for ax in (ax_loss, ax_acc):
        ax.axvline(best_epoch, color="grey", ls="--", lw=0.8)
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def confusion_png(confusion: np.ndarray, path: str | Path, title: str) -> Path:
    """Heatmap of the row-normalised confusion matrix (logged x predicted), counts in the cells."""
    path = Path(path)
    share = confusion / np.maximum(confusion.sum(axis=1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(6, 5))
    image = ax.imshow(share, cmap="Blues", vmin=0, vmax=1)
    for i in range(confusion.shape[0]):
        for j in range(confusion.shape[1]):
            ax.text(j, i, f"{share[i, j]:.2f}\n{confusion[i, j]}", ha="center", va="center", fontsize=7,
                    color="white" if share[i, j] > 0.5 else "black")
    ax.set_xticks(range(C.NUM_ACTIONS), C.ACTION_NAMES, rotation=30)
    ax.set_yticks(range(C.NUM_ACTIONS), C.ACTION_NAMES)
    ax.set_xlabel("predicted (most likely)")
    ax.set_ylabel("logged human action")
    ax.set_title(title)
    fig.colorbar(image, ax=ax, label="share of the logged action's rows")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def ppo_learning_curve_png(history: Sequence[Mapping[str, float]], path: str | Path, title: str) -> Path:
    """Sparse and shaped return against env steps, with the shaping factor (and partner share)."""
    path = Path(path)
    steps = [h["env_steps"] for h in history]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(steps, [h["train/sparse_return"] for h in history], label="sparse return (team)")
    ax.plot(steps, [h["train/shaped_return"] for h in history], label="shaped return (both agents)", alpha=0.7)
    schedules = [(k, label) for k, label in (("train/shaping_factor", "shaping factor"),
                                             ("train/partner_share", "partner share")) if any(k in h for h in history)]
    if schedules:
        ax2 = ax.twinx()
        for (key, label), style in zip(schedules, ("k:", "k--"), strict=False):
            ax2.plot(steps, [h.get(key, float("nan")) for h in history], style, label=label)
        ax2.set_ylabel("factor")
        ax2.set_ylim(0, 1.05)
        ax2.legend(loc="lower right", fontsize=8)
    ax.set_xlabel("env steps")
    ax.set_ylabel("return per 400-step episode")
    ax.set_title(title)
    ax.legend(loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def learning_curves_png(runs: Mapping[str, Sequence[Mapping[str, float]]], path: str | Path, title: str) -> Path:
    """The sparse return of several training runs against env steps, one line each (e.g. two trainers)."""
    path = Path(path)
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, history in runs.items():
        ax.plot([h["env_steps"] for h in history], [h["train/sparse_return"] for h in history], label=label)
    ax.set_xlabel("env steps")
    ax.set_ylabel("sparse return per 400-step episode")
    ax.set_title(title)
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def belief_accuracy_png(curves: Mapping[str, np.ndarray], path: str | Path) -> Path:
    """Per partner, the share of episodes whose belief has the true type on top after each step."""
    path = Path(path)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for label, curve in curves.items():
        ax.plot(np.arange(1, len(curve) + 1), curve, label=label)
    ax.set_xlabel("timestep")
    ax.set_ylabel("share of episodes, true type on top")
    ax.set_ylim(0, 1.02)
    ax.set_title("How soon and how often the HMM identifies a partner that is one of its types")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def pivot_cells(rows: Sequence[Mapping[str, object]], axes: Mapping[str, Sequence[object]], key: str,
                fixed: Mapping[str, object] | None = None) -> np.ndarray:
    """``rows[key]`` on the grid of ``axes``: an array of shape ``(len(values) for each axis)``, among
    the rows whose values match ``fixed``; NaN where no row has the cell (a failed or missing job)."""
    cells = np.full([len(values) for values in axes.values()], np.nan)
    index = [{value: i for i, value in enumerate(values)} for values in axes.values()]
    for row in rows:
        if any(row.get(name) != value for name, value in (fixed or {}).items()):
            continue
        position = tuple(ix.get(row.get(name), -1) for ix, name in zip(index, axes, strict=True))
        value = row.get(key)
        if -1 not in position and isinstance(value, int | float):
            cells[position] = value
    return cells


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def sweep_figure_png(rows: Sequence[Mapping[str, object]], axes: Mapping[str, Sequence[object]], path: str | Path,
                     title: str, value: str = "mean", error: str = "stderr",
                     label: str = "sparse team return per episode") -> Path:
    """A sweep's ``value`` (± ``error``) over its axes; ``rows`` are its jobs (one mapping each, with
    every axis's value), ``axes`` the swept values in order. Axes with one value are left out.

    Two numeric axes or more: a heatmap of the first two (rows x columns) per combination of the
    others. The panels of one column (the same values of every other axis but the first, say one
    partner) share a colour scale and its bar: partners whose returns differ by a hundred would
    otherwise leave the weaker one's panel in one flat colour. Otherwise the first axis (the first
    numeric one if any) along x, a line for numbers or bars for categories, per combination of the
    others. A job without a value
    is a blank cell, a gap in the line or a missing bar. ``label`` names ``value`` on the axis.
    """
    path = Path(path)
    varying = {name: list(values) for name, values in axes.items() if len(values) > 1}
    numeric = [name for name, values in varying.items() if all(_is_number(v) for v in values)]
    drawn = numeric[:2] if len(numeric) >= 2 else [(numeric or list(varying))[0]] if varying else []
    grid = {name: varying[name] for name in drawn}
    facets = {name: values for name, values in varying.items() if name not in grid}
    # One panel per combination of the other axes: the first of them down, the rest across.
    panels = [dict(zip(facets, (values[i] for values, i in zip(facets.values(), index, strict=True)), strict=True))
              for index in np.ndindex(*[len(values) for values in facets.values()])]
    n_cols = len(panels) // len(next(iter(facets.values()))) if len(facets) >= 2 else min(len(panels), 4)
    n_rows = -(-len(panels) // n_cols)
    sizes = [len(values) for values in grid.values()]
    panel_w, panel_h = (1.6 + 0.9 * sizes[1], 1.4 + 0.6 * sizes[0]) if len(grid) == 2 else (1.5 + 0.8 * sum(sizes), 3.2)
    fig, axs = plt.subplots(n_rows, n_cols, figsize=(max(5.0, n_cols * panel_w), max(3.0, n_rows * panel_h + 0.6)),
                            squeeze=False, sharey=len(grid) < 2, layout="constrained")
    means = [pivot_cells(rows, grid, value, fixed) for fixed in panels]
    columns = [n % n_cols for n in range(len(panels))] if len(facets) >= 2 else list(range(len(panels)))
    scales = colour_scales(means, columns)
    images: dict[int, matplotlib.image.AxesImage] = {}
    for n, (fixed, mean) in enumerate(zip(panels, means, strict=True)):
        ax = axs[n // n_cols][n % n_cols]
        ax.set_title(", ".join(f"{name}={v}" for name, v in fixed.items()), fontsize=8)
        err = pivot_cells(rows, grid, error, fixed)
        if len(grid) == 2:
            images[columns[n]] = _heatmap_panel(ax, mean, err, grid, scales[n])
        else:
            _curve_panel(ax, np.atleast_1d(mean), np.nan_to_num(np.atleast_1d(err)), grid, bool(set(grid) & set(numeric)))
            ax.set_ylabel(label if n % n_cols == 0 else "", fontsize=8)
    for n in range(len(panels), n_rows * n_cols):
        axs[n // n_cols][n % n_cols].set_axis_off()
    fig.suptitle("\n".join(textwrap.wrap(title, width=int(fig.get_figwidth() * 10))), fontsize=10)
    for column, image in images.items():  # one bar per group of panels that share a scale
        group = [axs[n // n_cols][n % n_cols] for n in range(len(panels)) if columns[n] == column]
        fig.colorbar(image, ax=group, shrink=0.8, label=label if column == columns[-1] else "")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def colour_scales(means: Sequence[np.ndarray], groups: Sequence[int]) -> list[tuple[float, float]]:
    """Per panel, the (low, high) of the finite values of every panel in its group; (0, 1) if none."""
    ranges = {}
    for group in set(groups):
        values = np.concatenate([m.ravel() for m, g in zip(means, groups, strict=True) if g == group])
        values = values[np.isfinite(values)]
        ranges[group] = (float(values.min()), float(values.max())) if values.size else (0.0, 1.0)
    return [ranges[g] for g in groups]


def _heatmap_panel(ax: plt.Axes, mean: np.ndarray, err: np.ndarray, grid: Mapping[str, Sequence[object]],
                   scale: tuple[float, float]) -> matplotlib.image.AxesImage:
    """``mean`` (rows x columns of ``grid``'s two axes) with "mean ± err" in each cell; NaN is blank."""
    low, high = scale
    cmap = plt.get_cmap("viridis").with_extremes(bad="white")
    image = ax.imshow(mean, cmap=cmap, vmin=low, vmax=max(high, low + 1), aspect="auto")
    for (i, j), m in np.ndenumerate(mean):
        text = "–" if np.isnan(m) else f"{m:.0f}" + ("" if np.isnan(err[i, j]) else f"\n±{err[i, j]:.0f}")
        light = np.isnan(m) or (m - low) / max(high - low, 1e-9) > 0.6  # viridis is light at the top
        ax.text(j, i, text, ha="center", va="center", fontsize=7, color="black" if light else "white")
    (row_axis, row_values), (col_axis, col_values) = grid.items()
    ax.set_yticks(range(len(row_values)), [str(v) for v in row_values])
    ax.set_xticks(range(len(col_values)), [str(v) for v in col_values])
    ax.set_ylabel(row_axis, fontsize=8)
    ax.set_xlabel(col_axis, fontsize=8)
    return image


def _curve_panel(ax: plt.Axes, mean: np.ndarray, err: np.ndarray, grid: Mapping[str, Sequence[object]],
                 numeric: bool) -> None:
    """``mean`` ± ``err`` along ``grid``'s one axis (or a single bar without one): a line with error
    bars for a numeric axis (log-spaced when its values span a factor of 8 or more), else bars."""
    name, values = next(iter(grid.items()), ("", [""]))
    if numeric:
        xs = np.array(values, dtype=float)
        ax.errorbar(xs, mean, yerr=err, marker="o", capsize=3)
        if xs.min() > 0 and xs.max() / xs.min() >= 8:
            ax.set_xscale("log")
        ax.set_xticks(xs, [str(v) for v in values])
        ax.minorticks_off()
    else:
        ax.bar(range(len(values)), mean, yerr=err, capsize=3, color="tab:blue")
        for x, (m, e) in enumerate(zip(mean, err, strict=True)):
            ax.text(x, 0 if np.isnan(m) else m + e, "–" if np.isnan(m) else f"{m:.0f}", ha="center", va="bottom",
                    fontsize=7)
        ax.set_xticks(range(len(values)), [textwrap.fill(str(v).replace(",", ", "), 16) for v in values], fontsize=7)
    ax.set_xlabel(name, fontsize=8)
    ax.grid(alpha=0.3)


def crossplay_heatmap_png(mean: np.ndarray, stderr: np.ndarray, agents: Sequence[str], partners: Sequence[str],
                          path: str | Path, title: str) -> Path:
    """The cross-play matrix: ``mean[i, j]`` (``(A, P)``) is agent i's sparse team return with partner
    j, written in its cell with ``stderr[i, j]``; a NaN cell (not run) is grey and marked."""
    path = Path(path)
    fig, ax = plt.subplots(figsize=(2.5 + 0.95 * len(partners), 1.8 + 0.55 * len(agents)))
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.85")
    values = np.ma.masked_invalid(mean)
    top = float(np.nanmax(mean)) if np.isfinite(mean).any() else 1.0
    image = ax.imshow(values, cmap=cmap, vmin=0, vmax=max(top, 1.0), aspect="auto")
    for i in range(mean.shape[0]):
        for j in range(mean.shape[1]):
            if np.isnan(mean[i, j]):
                ax.text(j, i, "missing", ha="center", va="center", fontsize=7, color="0.4")
                continue
            dark = mean[i, j] < 0.6 * max(top, 1.0)  # viridis is dark at the low end
            ax.text(j, i, f"{mean[i, j]:.0f}\n±{stderr[i, j]:.0f}", ha="center", va="center", fontsize=7,
                    color="white" if dark else "black")
    ax.set_xticks(range(len(partners)), list(partners), rotation=40, ha="right", fontsize=8)
    ax.set_yticks(range(len(agents)), list(agents), fontsize=8)
    ax.set_xlabel("partner")
    ax.set_ylabel("agent")
    ax.set_title("\n".join(textwrap.wrap(title, width=int(fig.get_figwidth() * 9))), fontsize=10)
    fig.colorbar(image, ax=ax, label="sparse team return per episode")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def paired_values_png(values: np.ndarray, conditions: Sequence[str], path: str | Path, title: str,
                      ylabel: str = "team return per game (sparse)") -> Path:
    """A within-subject comparison: ``values[p, c]`` (``(P, C)``, NaN where missing) is participant
    p's value in condition c. Each participant's values are grey points joined by a line (their
    pairing across conditions); each condition's mean ± standard error is drawn over them."""
    path = Path(path)
    fig, ax = plt.subplots(figsize=(max(4.0, 1.6 * len(conditions) + 1.5), 4))
    x = np.arange(len(conditions))
    rng = np.random.default_rng(0)  # a fixed jitter, so that the same data draws the same figure
    for row in values:
        shown = np.isfinite(row)
        jitter = rng.uniform(-0.04, 0.04)
        ax.plot(x[shown] + jitter, row[shown], "-o", color="0.6", lw=0.8, ms=3, alpha=0.7, zorder=1)
    for c in range(len(conditions)):
        col = values[:, c][np.isfinite(values[:, c])]
        if col.size:
            err = col.std(ddof=1) / np.sqrt(col.size) if col.size > 1 else 0.0
            ax.errorbar(c, col.mean(), yerr=err, fmt="s", color=plt.get_cmap("tab10")(c % 10), ms=8, capsize=6,
                        lw=2, zorder=2)
            ax.text(c + 0.12, col.mean(), f"{col.mean():.1f}", va="center", fontsize=8)
    ax.set_xticks(x, [textwrap.fill(c, 16) for c in conditions])
    ax.set_xlim(-0.5, len(conditions) - 0.5)
    ax.set_ylabel(ylabel)
    ax.set_title("\n".join(textwrap.wrap(title, width=int(fig.get_figwidth() * 9))), fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def likert_diverging_png(counts: Mapping[str, Mapping[str, Sequence[int]]], point_labels: Mapping[str, Sequence[str]],
                         path: str | Path, title: str) -> Path:
    """Likert answers as diverging stacked bars: ``counts[question][condition]`` is the number of
    answers at each point of the question's scale, low to high; ``point_labels[question]`` names the
    points. One panel per question, one bar per condition, as shares of its answers: the points below
    the scale's middle extend left of 0, those above it right, and the middle point of an odd scale
    straddles 0 (Heiberger and Robbins, "Design of diverging stacked bar charts for Likert scales", 2014)."""
    path = Path(path)
    questions = list(counts)
    rows = sum(len(counts[q]) for q in questions)
    fig, axes = plt.subplots(len(questions), 1, figsize=(8, 1.2 + 0.45 * rows + 0.6 * len(questions)), squeeze=False)
    for ax, question in zip(axes[:, 0], questions, strict=True):
        labels = list(point_labels[question])
        colours = list(plt.get_cmap("RdBu")(np.linspace(0.1, 0.9, len(labels))))
        if len(labels) % 2:
            colours[len(labels) // 2] = (0.78, 0.78, 0.78, 1.0)  # the neutral point grey, not white on white
        conditions = list(counts[question])
        for y, condition in enumerate(conditions):
            n = np.asarray(counts[question][condition], dtype=float)
            share = n / n.sum() if n.sum() else n
            half = len(labels) // 2
            middle = share[half] / 2 if len(labels) % 2 else 0.0
            left = -(share[:half].sum() + middle)  # where the bar starts: every point below the middle to the left
            for k, width in enumerate(share):
                ax.barh(y, width, left=left, color=colours[k], edgecolor="white", lw=0.5,
                        label=labels[k] if y == 0 else None)
                left += width
        ax.axvline(0, color="k", lw=0.8)
        ax.set_yticks(range(len(conditions)), conditions, fontsize=8)
        ax.invert_yaxis()  # the first condition on top, as the tables list them
        ax.set_xlim(-1, 1)
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{abs(v):.0%}"))
        ax.set_title(question, fontsize=9, loc="left")
        ax.legend(fontsize=6, ncol=len(labels), loc="upper center", bbox_to_anchor=(0.5, -0.25), frameon=False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
