"""What a fitted human model reports: its files, its scores and the policy file's metadata."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from bnash import plots
from bnash.config import BCTrainConfig
from bnash.env import constants as C
from bnash.runtime import provenance
from bnash.train.bc.data import ValidationSplit, class_balance
from bnash.train.bc.fit import FitResult, Scores


def confusion_json(confusion: np.ndarray, path: Path) -> Path:
    rows = confusion.sum(axis=1, keepdims=True)
    payload = {
        "actions": list(C.ACTION_NAMES),
        "rows": "logged action",
        "columns": "predicted action (argmax)",
        "counts": confusion.tolist(),
        "row_share": (confusion / np.maximum(rows, 1)).round(4).tolist(),
    }
    path.write_text(json.dumps(payload, indent=2))
    return path


def balance_metrics(parts: ValidationSplit) -> dict[str, float]:
    """Action shares of all rows and the validation STAY share (what always-STAY would score)."""
    actions = np.concatenate([parts.train.actions, parts.val.actions])
    balance = class_balance(actions)
    metrics = {f"bc/action_share/{n}": float(s) for n, s in zip(C.ACTION_NAMES, balance, strict=True)}
    val_stay = float(class_balance(parts.val.actions)[C.STAY])
    return metrics | {"bc/stay_share": float(balance[C.STAY]), "bc/val_stay_share": val_stay}


def final_metrics(fit: FitResult, final: Scores) -> dict[str, float]:
    return {
        "bc/final_val_loss": final.loss,
        "bc/final_val_accuracy": final.accuracy,
        "bc/final_val_accuracy_non_stay": final.accuracy_non_stay,
        "bc/best_epoch": float(fit.best_epoch),
        "bc/epochs": float(fit.epochs),
    }


def policy_metadata(cfg: BCTrainConfig, model: str, split: str, layout: str, fit: FitResult, final: Scores,
                    parts: ValidationSplit) -> dict[str, Any]:
    """What the policy file records about how it was made."""
    return {
        "layout": layout,
        "split": split,
        "seed": cfg.seed,
        "stage": model,
        "observation": cfg.observation,
        "history": cfg.history,
        "epochs": fit.epochs,
        "best_epoch": fit.best_epoch,
        "val_accuracy": final.accuracy,
        "val_accuracy_non_stay": final.accuracy_non_stay,
        "val_loss": final.loss,
        "stay_share": balance_metrics(parts)["bc/stay_share"],
        "validation_by": parts.by,
        "val_fraction": cfg.val_fraction,
        "val_games": list(parts.val_games),
        "git_commit": provenance.git_commit(),
        "unstuck": bool(cfg.unstuck),
        "init_from": cfg.init_from if model == "bc" else None,  # fine-tuned from this policy file
        "evaluation_only": model == "h_proxy",
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def write_report(out_dir: Path, fit: FitResult, final: Scores, val_stay: float, title: str) -> list[tuple[Path, str]]:
    """Learning curve, confusion matrix (PNG and JSON) and history under ``out_dir``; (path, MLflow folder)."""
    curve = plots.bc_learning_curve_png(fit.history, fit.best_epoch, val_stay, out_dir / "learning_curve.png", title)
    conf_png = plots.confusion_png(final.confusion, out_dir / "confusion.png", f"{title}: validation")
    conf_json = confusion_json(final.confusion, out_dir / "confusion.json")
    (out_dir / "history.json").write_text(json.dumps(fit.history))
    return [(curve, "plots"), (conf_png, "plots"), (conf_json, "eval")]
