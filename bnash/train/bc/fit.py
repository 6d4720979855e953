"""The fit: cross-entropy on the human rows, Adam, early stopping on the held-out games.

:func:`fit_epochs` is the loop, read top to bottom: one pass over shuffled minibatches, both sets
scored, one :class:`EpochResult` yielded. :func:`fit_bc` runs it with callbacks (logging,
progress) and keeps the weights of the epoch with the lowest validation loss.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from bnash.env import constants as C
from bnash.policies.nets import NetSpec, PolicyNet
from bnash.train.bc.data import BCDataset

_EVAL_BATCH_ROWS = 8192  # rows per forward pass when scoring a whole set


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
    return Scores(
        loss=float(sum(losses) / max(len(data), 1)),
        accuracy=float(correct.mean()) if len(data) else float("nan"),
        accuracy_non_stay=float(correct[non_stay].mean()) if non_stay.any() else float("nan"),
        confusion=confusion,
    )


@dataclass(frozen=True)
class EpochResult:
    """One epoch of the fit: its metrics (``bc/...``) and whether the validation loss improved."""

    epoch: int
    metrics: dict[str, float]
    improved: bool
    best_epoch: int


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


def new_net(observation: str, num_inputs: int, hidden: Sequence[int], seed: int) -> PolicyNet:
    torch.manual_seed(seed)
    return PolicyNet(NetSpec(observation, (num_inputs,), hidden=tuple(hidden)))


def fit_epochs(
    net: PolicyNet, train: BCDataset, val: BCDataset, *, lr: float, batch_size: int, max_epochs: int, patience: int,
    seed: int,
) -> Iterator[tuple[EpochResult, dict[str, Any]]]:
    """Train ``net`` in place; yield each epoch's result and the best weights so far.

    Adam on the policy trunk and head only (the value head is unused by human models);
    minibatches are reshuffled every epoch by a generator seeded with ``seed``. Stops after
    ``patience`` epochs without a lower validation loss.
    """
    optimiser = torch.optim.Adam([*net.pi_trunk.parameters(), *net.pi_head.parameters()], lr=lr)
    gen = torch.Generator().manual_seed(seed)
    obs, target = torch.from_numpy(train.obs), torch.from_numpy(train.actions)
    best_loss, best_epoch, best_state, stale = math.inf, 0, copy.deepcopy(net.state_dict()), 0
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
        metrics = {
            "bc/train_loss": tr.loss, "bc/train_accuracy": tr.accuracy, "bc/val_loss": va.loss,
            "bc/val_accuracy": va.accuracy, "bc/val_accuracy_non_stay": va.accuracy_non_stay,
            "bc/epoch_s": time.time() - t0,
        }
        yield EpochResult(epoch, metrics, improved, best_epoch), best_state
        if stale >= patience:
            return


def fit_bc(
    train: BCDataset,
    val: BCDataset,
    *,
    observation: str = "featurize_2019",
    hidden: Sequence[int] = (64, 64),
    lr: float = 1e-3,
    batch_size: int = 64,
    max_epochs: int = 100,
    patience: int = 10,
    seed: int = 0,
    callbacks: Sequence[Callable[[EpochResult], Any]] = (),
    init: PolicyNet | None = None,
) -> FitResult:
    """Fit a :class:`PolicyNet` policy head to ``train`` by cross-entropy; keep the best on ``val``.

    ``seed`` seeds the initial weights and the minibatch order; every callback sees each epoch.
    ``init`` starts from that network's weights instead (fine-tuning; same architecture); its
    copy is trained, ``init`` itself is left as it is.
    """
    net = new_net(observation, int(train.obs.shape[1]), hidden, seed)
    if init is not None:
        net.load_state_dict(init.state_dict())
    history: list[dict[str, float]] = []
    best_epoch, epoch, best_weights = 0, 0, copy.deepcopy(net.state_dict())
    for result, best_state in fit_epochs(net, train, val, lr=lr, batch_size=batch_size, max_epochs=max_epochs,
                                         patience=patience, seed=seed):
        history.append({"epoch": float(result.epoch), **result.metrics})
        best_epoch, epoch, best_weights = result.best_epoch, result.epoch, best_state
        for callback in callbacks:
            callback(result)
    net.load_state_dict(best_weights)
    net.eval()
    return FitResult(net, history, best_epoch, epoch, stopped_early=epoch < max_epochs)
