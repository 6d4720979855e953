"""``bnash train bc``: clone each human model, track it in MLflow and export its policy file."""

from __future__ import annotations

import contextlib
import os
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from bnash import tracking
from bnash.config import BCTrainConfig
from bnash.data.trials import Split, load_trials
from bnash.data.trials import human_seats as trial_human_seats
from bnash.env.layouts import load_layout
from bnash.env.observations import Observer
from bnash.policies.artifact import EncodingSpec, HumanModel, TorchPolicy, load_policy, save_policy
from bnash.runtime import provenance
from bnash.train.bc import report
from bnash.train.bc.data import (
    BCDataset,
    ValidationSplit,
    concat_datasets,
    human_dataset,
    split_validation,
    validation_mask,
)
from bnash.train.bc.fit import EpochResult, fit_bc, score

#: Which split each human model is fitted on.
MODEL_SPLITS: dict[str, str] = {HumanModel.bc.value: Split.train.value, HumanModel.h_proxy.value: Split.test.value}


def model_splits(cfg: BCTrainConfig, model: str) -> list[str]:
    """The splits a model is fitted on: ``cfg.splits`` for BC (e.g. ``[train, play]``), else its own."""
    return list(cfg.splits) if model == "bc" and cfg.splits else [MODEL_SPLITS[model]]


def init_policy(cfg: BCTrainConfig, model: str) -> TorchPolicy | None:
    """The policy BC is fine-tuned from (``init_from``), or None (fresh weights; always for H_proxy)."""
    return load_policy(cfg.init_from) if model == "bc" and cfg.init_from else None


def _check_init(cfg: BCTrainConfig, layout: str) -> None:
    """``init_from`` must be a policy of the same encoding and widths as this fit would make."""
    init = init_policy(cfg, "bc")  # PolicyArtifactError for a missing or corrupt file
    if init is None:
        return
    have = {"layout": init.encoding.layout, "observation": init.encoding.observation, "history": init.encoding.history,
            "hidden": list(init.net.spec.hidden)}
    want = {"layout": layout, "observation": cfg.observation, "history": cfg.history, "hidden": list(cfg.hidden)}
    differ = [k for k in have if have[k] != want[k]]
    if differ:
        made, asked = (", ".join(f"{k}={d[k]}" for k in differ) for d in (have, want))
        raise ValueError(f"init_from={cfg.init_from} was made with {made}, this fit has {asked}; set those to"
                         f" fine-tune it, or pick another file")


def export_path(cfg: BCTrainConfig, model: str) -> Path | None:
    return Path(cfg.export_dir) / f"{model}_s{cfg.seed}.pt" if cfg.export_dir else None


def check_config(cfg: BCTrainConfig) -> None:
    """Fail fast, before any work, on what the settings' own ranges (``BCTrainConfig.__post_init__``)
    cannot say; the message names the key and what is allowed.

    Loads the layout and the human data of every requested model and checks its validation split,
    so a missing cache (the message says how to fetch it), a layout without human data (the message
    lists those with data) or an empty split ends the command before training starts; checks that
    ``init_from`` matches this fit; and refuses to overwrite an exported model unless ``overwrite``.
    """
    layout = load_layout(cfg.layout)  # LayoutError lists the known layouts
    _check_init(cfg, layout.name)
    Observer(layout, cfg.observation)  # a layout the 2019 features cannot handle fails here
    for model in cfg.which:
        target = export_path(cfg, model)
        if target is not None and target.exists() and not cfg.overwrite:
            raise ValueError(f"{target} exists; pass overwrite=true to replace it, or another export_dir")
        games, steps, offset = [], [], 0
        for split in model_splits(cfg, model):
            trials = load_trials(cfg.data_dir, cfg.layout, split)
            trial_human_seats(cfg.data_dir, trials)  # a play split without its games' metadata fails here
            games.append(trials.game + offset)
            steps.append(trials.step)
            offset += int(trials.game.max()) + 1 if trials.num_transitions else 0
        validation_mask(np.concatenate(games), np.concatenate(steps), cfg.val_fraction, cfg.seed,
                        f"the {'+'.join(model_splits(cfg, model))} split of layout {layout.name!r}")


def prepare(cfg: BCTrainConfig, model: str, log: Callable[[str], Any]) -> ValidationSplit:
    """The model's rows, encoded, split into training and held-out games. Several splits are
    mixed; in the play split only the person's seat counts."""
    layout, split = load_layout(cfg.layout), "+".join(model_splits(cfg, model))
    datasets: list[BCDataset] = []
    games = 0
    for name in model_splits(cfg, model):
        trials = load_trials(cfg.data_dir, cfg.layout, name)
        datasets.append(human_dataset(trials, cfg.horizon_steps, cfg.observation, cfg.history,
                                      trial_human_seats(cfg.data_dir, trials)))
        games += trials.num_games
    data = concat_datasets(datasets)
    parts = split_validation(data, cfg.val_fraction, cfg.seed, where=f"the {split} split of layout {layout.name!r}")
    held = f" (games {list(parts.val_games)})" if parts.val_games else ""
    log(f"[{model}] {layout.name} {split}: {games} games, {len(data)} rows (every person's seat), {cfg.observation}"
        f" observations, history {cfg.history}; validation {len(parts.val)} rows by {parts.by}{held}"
        + (f"; fine-tuning {cfg.init_from}" if init_policy(cfg, model) is not None else ""))
    return parts


def mlflow_callback(run_id: str) -> Callable[[EpochResult], None]:
    return lambda r: tracking.log_metrics(run_id, r.metrics, step=r.epoch)


@contextlib.contextmanager
def epoch_progress(model: str, max_epochs: int) -> Iterator[Callable[[EpochResult], None]]:
    """A tqdm bar over the epochs, closed when the fit ends (early stopping included)."""
    with tqdm(total=max_epochs, desc=f"[{model}] epochs", unit="epoch", leave=False) as bar:

        def update(r: EpochResult) -> None:
            m = r.metrics
            bar.set_postfix(val_loss=f"{m['bc/val_loss']:.4f}", acc=f"{m['bc/val_accuracy']:.3f}",
                            non_stay=f"{m['bc/val_accuracy_non_stay']:.3f}", best=r.best_epoch)
            bar.update(1)

        yield update


def train_human_model(cfg: BCTrainConfig, model: str, log: Callable[[str], Any] = print) -> dict[str, Any]:
    """Clone one human model (``"bc"``: train split; ``"h_proxy"``: test split, evaluation only).

    Logs one MLflow run named ``model``; writes the policy, curves, confusion matrix and history
    under ``<run_dir>/<model>/`` and exports the policy to ``export_dir``. Returns a summary dict.
    """
    start, layout, split = time.time(), load_layout(cfg.layout).name, "+".join(model_splits(cfg, model))
    init = init_policy(cfg, model)
    parts = prepare(cfg, model, log)
    out_dir = Path(cfg.run_dir) / model
    out_dir.mkdir(parents=True, exist_ok=True)
    params = {"config": asdict(cfg), "git_commit": provenance.git_commit(), "model": model, "split": split}
    tags = {"kind": model, "layout": layout, "seed": str(cfg.seed), "split": split}
    with tracking.run(cfg.tracking.experiment, model, params=params, tags=tags, root=cfg.tracking.root) as run_id:
        tracking.log_metrics(run_id, report.balance_metrics(parts), step=0)
        with epoch_progress(model, cfg.max_epochs) as progress:
            fit = fit_bc(parts.train, parts.val, observation=cfg.observation, hidden=cfg.hidden, lr=cfg.lr,
                         batch_size=cfg.batch_size, max_epochs=cfg.max_epochs, patience=cfg.patience, seed=cfg.seed,
                         callbacks=[mlflow_callback(run_id), progress], init=None if init is None else init.net)
        final = score(fit.net, parts.val)
        tracking.log_metrics(run_id, report.final_metrics(fit, final), step=fit.epochs)
        metadata = report.policy_metadata(cfg, model, split, layout, fit, final, parts)
        encoding = EncodingSpec(cfg.observation, layout, cfg.horizon_steps, history=cfg.history)
        policy = save_policy(out_dir / "policy.pt", fit.net, encoding, name=model, kind=model, metadata=metadata)
        val_stay = report.balance_metrics(parts)["bc/val_stay_share"]
        files = report.write_report(out_dir, fit, final, val_stay, f"{model} on {layout} ({split} split, seed {cfg.seed})")
        for path, folder in [*files, (policy, "policy")]:
            tracking.log_artifact(run_id, path, folder)
        exported = export_path(cfg, model)
        if exported is not None:
            exported.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(policy, exported)
        log(f"[{model}] best epoch {fit.best_epoch}/{fit.epochs}: val accuracy {final.accuracy:.3f} (non-STAY"
            f" {final.accuracy_non_stay:.3f}; always-STAY would score {val_stay:.3f}) | {time.time() - start:.0f}s"
            + (f" | exported {exported}" if exported else ""))
        return {"model": model, "run_id": run_id, "policy_path": str(exported or policy), "split": split,
                "validation_by": parts.by, "val_games": list(parts.val_games), "epochs": fit.epochs,
                "best_epoch": fit.best_epoch, "val_accuracy": final.accuracy, "val_accuracy_non_stay": final.accuracy_non_stay,
                "val_loss": final.loss, "val_stay_share": val_stay, "wall_clock_s": time.time() - start}


def train_human_models(cfg: BCTrainConfig, log: Callable[[str], Any] = print) -> list[dict[str, Any]]:
    """``bnash train bc``: clone every model in ``cfg.which`` (BC on train, H_proxy on test).

    H_proxy is for evaluation only: never train a partner, a type or an equilibrium against it.
    """
    check_config(cfg)
    torch.set_num_threads(cfg.torch_threads)
    os.environ.setdefault("OMP_NUM_THREADS", str(cfg.torch_threads))
    np.random.seed(cfg.seed)
    return [train_human_model(cfg, model, log) for model in cfg.which]
