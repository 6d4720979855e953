"""Turning evaluation results into MLflow runs, files and a printed table.

Metric names: ``eval/sparse_return`` (mean across seeds), ``eval/sparse_return_stderr``,
``eval/sparse_return/<position>``, ``eval/seed<k>/sparse_return``, and for the Bayes-Nash agent
``bnash/fallback_rate``, ``bnash/mean_num_equilibria``, ``bnash/mean_num_pareto``,
``bnash/decision_ms_median``, ``bnash/chosen_type_share/<type>``, ``bnash/final_belief/<type>``, and the
game's degeneracy: ``bnash/constant_game_share``, ``bnash/identical_rows_share``,
``bnash/mean_payoff_spread``, ``bnash/mean_distinct_robot_sequences`` (and
``bnash/true_type_top_share`` when the partner's true type is given).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bnash import tracking
from bnash.env.layouts import load_layout
from bnash.env.render import DEFAULT_TILE_PX, episode_gif
from bnash.evaluate.harness import PairingResult
from bnash.plots import belief_trace_png

GIF_MIN_WIDTH_PX = 420


def pairing_metrics(result: PairingResult) -> dict[str, float]:
    mean, stderr = result.summary()
    metrics = {"eval/sparse_return": mean, "eval/sparse_return_stderr": stderr}
    for position, (m, _) in result.by_position().items():
        metrics[f"eval/sparse_return/{position}"] = m
    for seed, m in result.per_seed_means().items():
        metrics[f"eval/seed{seed}/sparse_return"] = m
    metrics.update({f"bnash/{k}": v for k, v in result.diagnostics_summary().items()})
    diags = [d for u in result.units for d in u.diagnostics]
    if diags:
        final = np.mean([d["belief_trace"][-1] for d in diags], axis=0)
        for name, value in zip(diags[0]["type_names"], final, strict=True):
            metrics[f"bnash/final_belief/{name}"] = float(value)
    return metrics


def write_pairing_artifacts(result: PairingResult, out_dir: Path, layout: str, gif: bool) -> list[Path]:
    """Per-episode returns (JSON), belief traces (PNG + .npy) and a GIF of the first evaluated episode."""
    out_dir.mkdir(parents=True, exist_ok=True)
    files = []
    returns = {f"seed{u.seed}/{u.position}": u.sparse_returns for u in result.units}
    (out_dir / "episode_returns.json").write_text(json.dumps(returns, indent=1))
    files.append(out_dir / "episode_returns.json")
    diags = [(u, d) for u in result.units for d in u.diagnostics]
    if diags:
        unit, first = diags[0]
        np.save(out_dir / "belief_trace.npy", first["belief_trace"])
        files.append(out_dir / "belief_trace.npy")
        files.append(belief_trace_png(first["belief_trace"], first["type_names"], out_dir / "belief_trace.png",
                                      f"{result.agent} with {result.partner}: seed {unit.seed}, {unit.position}"))
    if gif:
        states = result.units[0].states
        if states is None:
            raise ValueError("a GIF needs the first unit's states: evaluate with keep_first_states=True")
        lay = load_layout(layout)
        # At least GIF_MIN_WIDTH_PX wide, whatever the layout, with the step and the score on top.
        tile_px = max(DEFAULT_TILE_PX, -(-GIF_MIN_WIDTH_PX // lay.width))
        files.append(episode_gif(lay, states, out_dir / "episode.gif", tile_px=tile_px, fps=8,
                                 scores=result.units[0].scores))
    return files


def log_pairing(run_id: str, result: PairingResult, files: list[Path], extra: dict[str, float] | None = None) -> None:
    tracking.log_metrics(run_id, pairing_metrics(result) | (extra or {}), step=0)
    for f in files:
        tracking.log_artifact(run_id, f)
