"""Behaviour cloning of the 2019 human trials in plain torch (no Ray): the BC and H_proxy models.

Carroll et al. (2019) clone two human models per layout from the human-human trials:

- **BC**, fitted on the *train* split: the human model the robot may learn from (PPO_BC's partner,
  the Bayes-Nash human types).
- **H_proxy**, fitted on the *test* split, i.e. on other people: a stand-in for a new human, used
  **for evaluation only**. Nothing that is trained may see it, or the evaluation is no longer
  against unseen humans.

Reading order: the dataset (every player's transitions from both seats), the validation split,
the fit (cross-entropy, Adam, early stopping on the validation loss, best weights kept), the
report (class balance, curves, confusion matrix), then :func:`train_human_models`, which runs the
whole ``bnash train bc`` command with MLflow tracking and exports the policy files.

Settings follow the 2019 BC (REFERENCE §4): an MLP 64-64 on the compact features, Adam lr 1e-3,
batch 64, up to 100 epochs, 15% validation, early stopping. Humans take STAY about 72% of the time,
so a model that always waits already scores ~0.72 accuracy; the non-STAY accuracy is the number
that says whether the clone learned anything.
"""

from __future__ import annotations

import copy
import json
import math
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from bnash import tracking
from bnash.config import BCTrainConfig
from bnash.data.trials import HumanDataError, Trials, load_trials
from bnash.env import constants as C
from bnash.env.encoding import Encoder
from bnash.env.layouts import load_layout
from bnash.env.state import TIMESTEP, BatchState
from bnash.policies.artifact import EncodingSpec, save_policy
from bnash.policies.nets import NetSpec, PolicyNet

#: Which split each human model is fitted on.
MODEL_SPLITS: dict[str, str] = {"bc": "train", "h_proxy": "test"}
#: Below this many games a split holds out rows (the tail of every game) instead of whole games.
MIN_GAMES_FOR_GAME_SPLIT = 3
_EVAL_BATCH_ROWS = 8192  # rows per forward pass when scoring a whole set


# --- the dataset ---


@dataclass(frozen=True)
class BCDataset:
    """Human (observation, action) rows: one per logged step and seat.

    Attributes:
        obs: ``(N, F)`` float32 ego-centric compact features of the player in ``seat``.
        actions: ``(N,)`` int64 the action that player logged (0..5).
        game: ``(N,)`` int32 the game the row comes from (``Trials.game``).
        step: ``(N,)`` int32 the row's step within its game.
        seat: ``(N,)`` int8 the player position, 0 or 1.
    """

    obs: np.ndarray
    actions: np.ndarray
    game: np.ndarray
    step: np.ndarray
    seat: np.ndarray

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    def select(self, mask_or_index: np.ndarray | slice) -> BCDataset:
        arrays = (self.obs, self.actions, self.game, self.step, self.seat)
        return BCDataset(*(np.ascontiguousarray(a[mask_or_index]) for a in arrays))


def human_dataset(trials: Trials, horizon_steps: int = C.DEFAULT_HORIZON_STEPS) -> BCDataset:
    """Every player's transitions of ``trials`` from both positions: ``2 N`` rows, seat 0 first.

    The 2019 games last about 1,200 steps, three of bnash's 400-step episodes. The logged step is
    folded modulo ``horizon_steps`` before encoding, so the time-left feature takes the values the
    policy meets in play rather than sitting at 0 for two thirds of the data.
    """
    data = trials.state.copy()
    data[:, TIMESTEP] = trials.step % horizon_steps
    feats = Encoder(trials.layout, horizon_steps).features(BatchState(trials.layout, data))  # (N, 2, F)
    n = trials.num_transitions
    return BCDataset(
        obs=np.ascontiguousarray(np.concatenate([feats[:, 0], feats[:, 1]])),
        actions=np.concatenate([trials.joint_action[:, 0], trials.joint_action[:, 1]]).astype(np.int64),
        game=np.concatenate([trials.game, trials.game]).astype(np.int32),
        step=np.concatenate([trials.step, trials.step]).astype(np.int32),
        seat=np.repeat(np.array([0, 1], dtype=np.int8), n),
    )


def class_balance(actions: np.ndarray) -> np.ndarray:
    """``(6,)`` share of each action among ``actions``."""
    counts = np.bincount(actions, minlength=C.NUM_ACTIONS).astype(np.float64)
    return counts / max(counts.sum(), 1.0)


# --- the validation split ---


@dataclass(frozen=True)
class ValidationSplit:
    """Training and validation rows of one split, and how they were separated.

    Attributes:
        by: ``"game"`` (whole games held out) or ``"rows"`` (the last ``val_fraction`` of the steps
            of every game, for a split with fewer than ``MIN_GAMES_FOR_GAME_SPLIT`` games).
        val_games: the held-out games (``by == "game"``), else empty.
    """

    train: BCDataset
    val: BCDataset
    by: str
    val_games: tuple[int, ...]


def split_validation(data: BCDataset, val_fraction: float, seed: int, where: str = "the data") -> ValidationSplit:
    """Hold out about ``val_fraction`` of ``data`` for validation, by game.

    Rows of one game are strongly correlated (a human waits for many steps in a row), so holding out
    random rows would score the model on near-copies of its training rows. Whole games are held
    out instead: ``max(1, round(val_fraction * games))`` of them, drawn with ``seed``, and at least
    one game stays for training. With fewer than ``MIN_GAMES_FOR_GAME_SPLIT`` games, the last
    ``val_fraction`` of every game's steps is held out (a contiguous tail, both seats together).

    Raises:
        HumanDataError: if either side is left without rows; ``where`` names the layout and split.
    """
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in (0, 1), got {val_fraction}")
    games = np.unique(data.game)
    if len(data) == 0:
        raise HumanDataError(f"{where} holds no transitions: nothing to clone")
    if games.size >= MIN_GAMES_FOR_GAME_SPLIT:
        n_val = min(max(1, round(val_fraction * games.size)), games.size - 1)
        val_games = np.sort(np.random.default_rng(seed).choice(games, size=n_val, replace=False))
        is_val = np.isin(data.game, val_games)
        by, held = "game", tuple(int(g) for g in val_games)
    else:
        is_val = np.zeros(len(data), dtype=bool)
        for g in games:
            rows = data.game == g
            last = int(data.step[rows].max()) + 1
            is_val |= rows & (data.step >= math.ceil((1.0 - val_fraction) * last))
        by, held = "rows", ()
    for side, mask in (("training", ~is_val), ("validation", is_val)):
        if not mask.any():
            raise HumanDataError(
                f"{where} leaves no {side} data: {games.size} game(s), {len(data)} rows, val_fraction={val_fraction}"
                f" (split by {by}); use another val_fraction or a split with more games"
            )
    return ValidationSplit(data.select(~is_val), data.select(is_val), by, held)


# --- the fit ---


@dataclass(frozen=True)
class Scores:
    """A model's scores on one set of rows (argmax predictions).

    Attributes:
        loss: mean cross-entropy.
        accuracy: share of rows whose most likely action is the logged one.
        accuracy_non_stay: the same over the rows whose logged action is not STAY.
        confusion: ``(6, 6)`` int64 counts, row = logged action, column = predicted action.
    """

    loss: float
    accuracy: float
    accuracy_non_stay: float
    confusion: np.ndarray


def score(net: PolicyNet, data: BCDataset) -> Scores:
    """Cross-entropy, accuracies and the confusion matrix of ``net`` on ``data``."""
    was_training = net.training
    net.eval()
    losses, preds = [], []
    with torch.no_grad():
        for i in range(0, len(data), _EVAL_BATCH_ROWS):
            logits = net.logits(torch.from_numpy(data.obs[i : i + _EVAL_BATCH_ROWS]))
            target = torch.from_numpy(data.actions[i : i + _EVAL_BATCH_ROWS])
            losses.append(nn.functional.cross_entropy(logits, target, reduction="sum").item())
            preds.append(logits.argmax(dim=1).numpy())
    net.train(was_training)
    pred = np.concatenate(preds) if preds else np.zeros(0, dtype=np.int64)
    correct = pred == data.actions
    non_stay = data.actions != C.STAY
    confusion = np.zeros((C.NUM_ACTIONS, C.NUM_ACTIONS), dtype=np.int64)
    np.add.at(confusion, (data.actions, pred), 1)
    n = max(len(data), 1)
    return Scores(
        loss=float(sum(losses) / n),
        accuracy=float(correct.mean()) if len(data) else float("nan"),
        accuracy_non_stay=float(correct[non_stay].mean()) if non_stay.any() else float("nan"),
        confusion=confusion,
    )


@dataclass(frozen=True)
class FitResult:
    """The outcome of :func:`fit_bc`.

    Attributes:
        net: the network with the weights of ``best_epoch``.
        history: one dict per epoch run: ``epoch`` and the ``bc/...`` metrics.
        best_epoch: the epoch (1-based) with the lowest validation loss.
        epochs: epochs run before stopping.
        stopped_early: whether patience ended the fit before ``max_epochs``.
    """

    net: PolicyNet
    history: list[dict[str, float]]
    best_epoch: int
    epochs: int
    stopped_early: bool


def fit_bc(
    train: BCDataset,
    val: BCDataset,
    *,
    hidden: tuple[int, ...] = (64, 64),
    lr: float = 1e-3,
    batch_size: int = 64,
    max_epochs: int = 100,
    patience: int = 10,
    seed: int = 0,
    log: Callable[[str], Any] | None = None,
    on_epoch: Callable[[dict[str, float]], Any] | None = None,
    name: str = "bc",
) -> FitResult:
    """Fit a :class:`PolicyNet` policy head to ``train`` by cross-entropy; keep the best on ``val``.

    Adam on the policy trunk and head only (the value head stays at its initial weights and is
    unused by human models); minibatches are reshuffled every epoch with a generator seeded by
    ``seed``, which also seeds the initial weights. After each epoch both sets are scored in full;
    the fit stops when the validation loss has not fallen for ``patience`` epochs.
    """
    torch.manual_seed(seed)
    net = PolicyNet(NetSpec("features", (int(train.obs.shape[1]),), hidden=tuple(hidden)))
    params = [*net.pi_trunk.parameters(), *net.pi_head.parameters()]
    optimiser = torch.optim.Adam(params, lr=lr)
    gen = torch.Generator().manual_seed(seed)
    obs, target = torch.from_numpy(train.obs), torch.from_numpy(train.actions)
    best_loss, best_epoch, best_state = math.inf, 0, copy.deepcopy(net.state_dict())
    history: list[dict[str, float]] = []
    epoch, stale = 0, 0
    for epoch in range(1, max_epochs + 1):
        t0 = time.time()
        net.train()
        for idx in torch.randperm(len(train), generator=gen).split(batch_size):
            loss = nn.functional.cross_entropy(net.logits(obs[idx]), target[idx])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
        tr, va = score(net, train), score(net, val)
        improved = va.loss < best_loss
        if improved:
            best_loss, best_epoch, best_state, stale = va.loss, epoch, copy.deepcopy(net.state_dict()), 0
        else:
            stale += 1
        row = {
            "epoch": float(epoch),
            "bc/train_loss": tr.loss,
            "bc/train_accuracy": tr.accuracy,
            "bc/val_loss": va.loss,
            "bc/val_accuracy": va.accuracy,
            "bc/val_accuracy_non_stay": va.accuracy_non_stay,
            "bc/epoch_s": time.time() - t0,
        }
        history.append(row)
        if on_epoch is not None:
            on_epoch(row)
        if log is not None:
            log(
                f"[{name}] epoch {epoch:3d}/{max_epochs} | train loss {tr.loss:.4f} acc {tr.accuracy:.3f}"
                f" | val loss {va.loss:.4f} acc {va.accuracy:.3f} non-STAY {va.accuracy_non_stay:.3f}"
                f" | best {best_epoch}{' *' if improved else ''} | {row['bc/epoch_s']:.1f}s"
            )
        if stale >= patience:
            break
    net.load_state_dict(best_state)
    net.eval()
    return FitResult(net, history, best_epoch, epoch, stopped_early=epoch < max_epochs)


# --- the report ---


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def learning_curve_png(history: list[dict[str, float]], best_epoch: int, stay_share: float, path: Path, title: str) -> Path:
    """Loss and accuracy per epoch (train and validation), the best epoch and the always-STAY line."""
    plt = _pyplot()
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


def confusion_png(confusion: np.ndarray, path: Path, title: str) -> Path:
    """Heatmap of the row-normalised confusion matrix (logged x predicted), counts in the cells."""
    plt = _pyplot()
    rows = confusion.sum(axis=1, keepdims=True)
    share = confusion / np.maximum(rows, 1)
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


# --- the command ---


def check_config(cfg: BCTrainConfig) -> None:
    """Fail fast, before any work, on a bad value; the message names the key and what is allowed.

    Also loads the human data of every requested model and checks its validation split, so a
    missing cache (the message says how to fetch it), a layout without human data (the message
    lists those with data) or an empty split ends the command before training starts.
    """
    layout = load_layout(cfg.layout)  # LayoutError lists the known layouts
    for key in ("max_epochs", "patience", "batch_size", "horizon_steps", "torch_threads"):
        value = getattr(cfg, key)
        if value < 1:
            raise ValueError(f"{key} must be a positive integer, got {value}")
    if not (cfg.lr > 0 and math.isfinite(cfg.lr)):
        raise ValueError(f"lr must be a positive number, got {cfg.lr}")
    if not 0.0 < cfg.val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in (0, 1), got {cfg.val_fraction}")
    if not cfg.hidden or min(cfg.hidden) < 1:
        raise ValueError(f"hidden must list positive layer widths, got {list(cfg.hidden)}")
    unknown = [w for w in cfg.which if w not in MODEL_SPLITS]
    if not cfg.which or unknown or len(set(cfg.which)) != len(cfg.which):
        raise ValueError(f"which must list distinct models among {list(MODEL_SPLITS)}, got {list(cfg.which)}")
    for model in cfg.which:
        split = MODEL_SPLITS[model]
        trials = load_trials(cfg.data_dir, cfg.layout, split)
        # The split needs only the games and steps: check it without encoding anything.
        n = trials.num_transitions
        stub = BCDataset(np.zeros((n, 1), np.float32), np.zeros(n, np.int64), trials.game, trials.step, np.zeros(n, np.int8))
        split_validation(stub, cfg.val_fraction, cfg.seed, where=f"the {split} split of layout {layout.name!r}")


def _stay_share_line(balance: np.ndarray) -> str:
    return ", ".join(f"{name} {share:.3f}" for name, share in zip(C.ACTION_NAMES, balance, strict=True))


def train_human_model(cfg: BCTrainConfig, model: str, log: Callable[[str], Any] = print) -> dict[str, Any]:
    """Clone one human model (``"bc"``: train split; ``"h_proxy"``: test split, evaluation only).

    Logs one MLflow run named ``model`` and writes, under ``<run_dir>/<model>/``, the policy file,
    the learning curve, the confusion matrix (PNG and JSON) and the per-epoch history. Returns a
    summary dict.
    """
    layout = load_layout(cfg.layout)
    split = MODEL_SPLITS[model]
    start = time.time()
    trials = load_trials(cfg.data_dir, cfg.layout, split)
    data = human_dataset(trials, cfg.horizon_steps)
    parts = split_validation(data, cfg.val_fraction, cfg.seed, where=f"the {split} split of layout {layout.name!r}")
    balance = class_balance(data.actions)
    val_stay = float(class_balance(parts.val.actions)[C.STAY])
    out_dir = Path(cfg.run_dir) / model
    out_dir.mkdir(parents=True, exist_ok=True)
    log(
        f"[{model}] {layout.name} {split}: {trials.num_games} games, {len(data)} rows (both seats);"
        f" validation {len(parts.val)} rows by {parts.by}"
        + (f" (games {list(parts.val_games)})" if parts.val_games else "")
    )
    log(f"[{model}] class balance: {_stay_share_line(balance)}")
    params = {
        "config": asdict(cfg),
        "git_commit": tracking.git_commit(),
        "model": model,
        "split": split,
        "validation": {
            "by": parts.by, "games": list(parts.val_games), "train_rows": len(parts.train), "val_rows": len(parts.val)
        },
    }
    tags = {"kind": model, "layout": layout.name, "seed": str(cfg.seed), "split": split}
    with tracking.run(cfg.tracking.experiment, model, params=params, tags=tags, root=cfg.tracking.root) as run_id:
        balance_metrics = {f"bc/action_share/{n}": float(s) for n, s in zip(C.ACTION_NAMES, balance, strict=True)}
        balance_metrics |= {"bc/stay_share": float(balance[C.STAY]), "bc/val_stay_share": val_stay}
        tracking.log_metrics(run_id, balance_metrics, step=0)

        def log_epoch(row: dict[str, float]) -> None:
            tracking.log_metrics(run_id, {k: v for k, v in row.items() if k != "epoch"}, step=int(row["epoch"]))

        fit = fit_bc(
            parts.train,
            parts.val,
            hidden=tuple(cfg.hidden),
            lr=cfg.lr,
            batch_size=cfg.batch_size,
            max_epochs=cfg.max_epochs,
            patience=cfg.patience,
            seed=cfg.seed,
            log=log,
            on_epoch=log_epoch,
            name=model,
        )
        final = score(fit.net, parts.val)
        commit = tracking.git_commit()
        metadata = {
            "layout": layout.name,
            "split": split,
            "seed": cfg.seed,
            "epochs": fit.epochs,
            "best_epoch": fit.best_epoch,
            "val_accuracy": final.accuracy,
            "val_accuracy_non_stay": final.accuracy_non_stay,
            "val_loss": final.loss,
            "stay_share": float(balance[C.STAY]),
            "validation_by": parts.by,
            "git_commit": commit,
            "unstuck": bool(cfg.unstuck),
            "evaluation_only": model == "h_proxy",
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        encoding = EncodingSpec("features", layout.name, cfg.horizon_steps)
        policy_path = save_policy(out_dir / "policy.pt", fit.net, encoding, name=model, kind=model, metadata=metadata)
        tracking.log_metrics(
            run_id,
            {
                "bc/final_val_loss": final.loss,
                "bc/final_val_accuracy": final.accuracy,
                "bc/final_val_accuracy_non_stay": final.accuracy_non_stay,
                "bc/best_epoch": float(fit.best_epoch),
                "bc/epochs": float(fit.epochs),
            },
            step=fit.epochs,
        )
        title = f"{model} on {layout.name} ({split} split, seed {cfg.seed})"
        curve = learning_curve_png(fit.history, fit.best_epoch, val_stay, out_dir / "learning_curve.png", title)
        conf_png = confusion_png(final.confusion, out_dir / "confusion.png", f"{title}: validation")
        conf_json = confusion_json(final.confusion, out_dir / "confusion.json")
        (out_dir / "history.json").write_text(json.dumps(fit.history))
        for path, folder in ((curve, "plots"), (conf_png, "plots"), (conf_json, "eval"), (policy_path, "policy")):
            tracking.log_artifact(run_id, path, folder)
        exported = None
        if cfg.export_dir:
            exported = Path(cfg.export_dir) / f"{model}_s{cfg.seed}.pt"
            exported.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(policy_path, exported)
            log(f"[{model}] exported {exported}")
        wall = time.time() - start
        log(
            f"[{model}] best epoch {fit.best_epoch}/{fit.epochs}: val accuracy {final.accuracy:.3f}"
            f" (non-STAY {final.accuracy_non_stay:.3f}; always-STAY would score {val_stay:.3f}) | {wall:.0f}s"
        )
        return {
            "model": model,
            "run_id": run_id,
            "policy_path": str(exported or policy_path),
            "split": split,
            "validation_by": parts.by,
            "val_games": list(parts.val_games),
            "epochs": fit.epochs,
            "best_epoch": fit.best_epoch,
            "val_accuracy": final.accuracy,
            "val_accuracy_non_stay": final.accuracy_non_stay,
            "val_loss": final.loss,
            "stay_share": float(balance[C.STAY]),
            "val_stay_share": val_stay,
            "wall_clock_s": wall,
        }


def train_human_models(cfg: BCTrainConfig, log: Callable[[str], Any] = print) -> list[dict[str, Any]]:
    """``bnash train bc``: clone every model in ``cfg.which`` (BC on train, H_proxy on test).

    H_proxy is for evaluation only: never train a partner, a type or an equilibrium against it.
    """
    check_config(cfg)
    torch.set_num_threads(cfg.torch_threads)
    os.environ.setdefault("OMP_NUM_THREADS", str(cfg.torch_threads))
    np.random.seed(cfg.seed)
    return [train_human_model(cfg, model, log) for model in cfg.which]
