"""Exported policies: one small, self-contained file that loads without Ray or RLlib.

A policy file (``.pt``) is a dict of plain values and tensors, read with
``torch.load(weights_only=True)`` so no code is unpickled:

- ``format``/``version``: ``"bnash-policy"``, 1;
- ``name``, ``kind`` (``ppo_sp``, ``ppo_noop``, ``bc``, ...);
- ``net_spec``: the :class:`~bnash.policies.nets.NetSpec`;
- ``encoding``: ``{"observation", "layout", "horizon_steps"}``, how observations are made
  (``observation`` is a kind of ``bnash.env.observations``; files written before the 2019
  features existed say ``"features"`` or ``"grid"`` and load unchanged);
- ``state_dict``: the network's weights;
- ``metadata``: seed, training steps, git commit, anything else the trainer records.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any, Final

import numpy as np
import torch

from bnash.env import constants as C
from bnash.env.layouts import load_layout
from bnash.env.observations import Observer
from bnash.env.state import BatchState
from bnash.files import write_whole
from bnash.policies.base import Policy
from bnash.policies.nets import NetSpec, PolicyNet

ARTIFACT_FORMAT = "bnash-policy"
ARTIFACT_VERSION = 1


class PolicyArtifactError(ValueError):
    """A policy file is missing, corrupt or of another format."""


class History(StrEnum):
    """What a policy sees of the past besides the state (``EncodingSpec.history``)."""

    none = "none"  # the state alone
    prev_action = "prev_action"  # the observation ends with the one-hot of the player's own previous action


def check_history(history: str, what: str = "history") -> History:
    """``history`` as a :class:`History`, else ValueError naming ``what`` and the kinds."""
    try:
        return History(history)
    except ValueError:
        raise ValueError(f"{what} must be one of {[h.value for h in History]}, got {history!r}") from None


class HumanModel(StrEnum):
    """The kinds of the cloned human models (``bnash train bc``), whose value heads are never trained."""

    bc = "bc"  # fitted on the train split: a partner to train and play with
    h_proxy = "h_proxy"  # fitted on the test split, other people: for evaluation only


HUMAN_MODEL_KINDS: Final = tuple(model.value for model in HumanModel)


@dataclass(frozen=True)
class EncodingSpec:
    """How a policy turns a state into its observation."""

    observation: str
    layout: str
    horizon_steps: int = 400
    history: str = History.none  # prev_action: the observation ends with the one-hot of the own previous action

    def to_dict(self) -> dict[str, Any]:
        # Plain strings, not enum members: policy files are read with weights_only, which unpickles no classes.
        return {"observation": str(self.observation), "layout": self.layout, "horizon_steps": self.horizon_steps,
                "history": str(self.history)}


@dataclass
class TorchPolicy(Policy):
    """A :class:`PolicyNet` behind the common interface.

    Attributes:
        net: the network (kept in eval mode).
        encoding: how observations are made.
        name: readable name.
        kind: what produced it (``ppo_sp``, ``bc``, ...).
        metadata: seed, steps, git commit, ...
        greedy: play the most likely action instead of sampling.
        observer: makes the observations, from ``encoding`` (set on construction; the planner's
            stacked passes encode a state once for several policies with it).
    """

    net: PolicyNet
    encoding: EncodingSpec
    name: str = "policy"
    kind: str = "policy"
    metadata: dict[str, Any] = field(default_factory=dict)
    greedy: bool = False

    def __post_init__(self) -> None:
        self.layout_name = self.encoding.layout
        self.net.eval()
        self.observer = Observer(load_layout(self.encoding.layout), self.encoding.observation, self.encoding.horizon_steps)
        self.history_free = check_history(self.encoding.history, "encoding.history") == History.none
        self._previous: dict[int, np.ndarray] = {}  # seat -> (B,) own previous action (history models)

    def reset(self) -> None:
        self._previous.clear()

    def observe(self, state: BatchState, joint_actions: np.ndarray, seat: int) -> None:
        if not self.history_free:
            self._previous[seat] = np.asarray(joint_actions[:, seat], dtype=np.int64).copy()

    def observations(self, state: BatchState, seat: int) -> np.ndarray:
        """``(B, *obs_shape)`` the observations of the player in ``seat``."""
        obs = self.observer.encode(state)[:, seat]
        if self.history_free:
            return obs
        previous = self._previous.get(seat)
        if previous is None or previous.shape[0] != state.num_games:
            previous = np.full(state.num_games, C.STAY, dtype=np.int64)  # an episode starts after a STAY
        return np.concatenate([obs, np.eye(C.NUM_ACTIONS, dtype=np.float32)[previous]], axis=1)

    @property
    def has_critic(self) -> bool:
        """Whether the value head was trained: PPO exports yes, cloned human models never."""
        return self.kind not in HUMAN_MODEL_KINDS

    def value(self, state: BatchState, seat: int) -> np.ndarray:
        """``(B,)`` the critic's value of each game for the player in ``seat`` (PPO: the team's
        discounted return-to-go, see ``bnash.bayes_nash.planner``)."""
        if not self.has_critic:
            raise ValueError(f"policy {self.name!r} ({self.kind}) has no trained value head")
        obs = np.ascontiguousarray(self.observations(state, seat))
        return self.net.infer_value(torch.from_numpy(obs)).double().numpy().reshape(-1)

    def logits(self, obs: np.ndarray) -> np.ndarray:
        return self.net.infer_logits(torch.from_numpy(np.ascontiguousarray(obs))).double().numpy()

    def action_probs(self, state: BatchState, seat: int) -> np.ndarray:
        logits = self.logits(self.observations(state, seat))
        if self.greedy:
            probs = np.zeros_like(logits)
            probs[np.arange(len(logits)), logits.argmax(axis=1)] = 1.0
            return probs
        z = np.exp(logits - logits.max(axis=1, keepdims=True))
        return z / z.sum(axis=1, keepdims=True)

    def save(self, path: str | Path) -> Path:
        return save_policy(path, self.net, self.encoding, name=self.name, kind=self.kind, metadata=self.metadata)


def save_policy(
    path: str | Path,
    net: PolicyNet,
    encoding: EncodingSpec,
    *,
    name: str,
    kind: str,
    metadata: dict[str, Any] | None = None,
) -> Path:
    """Write a policy file; returns its path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": ARTIFACT_FORMAT,
        "version": ARTIFACT_VERSION,
        "name": name,
        "kind": kind,
        "net_spec": net.spec.to_dict(),
        "encoding": encoding.to_dict(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
        "metadata": dict(metadata or {}),
    }
    return write_whole(path, lambda f: torch.save(payload, f))  # never a half-written policy


def load_policy(path: str | Path, greedy: bool = False) -> TorchPolicy:
    """Load a policy file written by :func:`save_policy`.

    Raises:
        PolicyArtifactError: naming the file and what is wrong with it.
    """
    path = Path(path)
    if not path.is_file():
        raise PolicyArtifactError(f"policy file {str(path)!r} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types on a damaged file
        # torch's own message suggests weights_only=False, which would run any code the file holds:
        # name the failure without it.
        raise PolicyArtifactError(
            f"policy file {str(path)!r} is corrupt or not a bnash policy ({type(err).__name__}); bnash reads only"
            " files written by bnash.policies.artifact.save_policy, and never unpickles code"
        ) from err
    if not isinstance(payload, dict) or payload.get("format") != ARTIFACT_FORMAT:
        raise PolicyArtifactError(f"{str(path)!r} is not a bnash policy file (format {ARTIFACT_FORMAT!r})")
    if payload.get("version") != ARTIFACT_VERSION:
        raise PolicyArtifactError(
            f"{str(path)!r} is policy format v{payload.get('version')}; this bnash reads v{ARTIFACT_VERSION}"
        )
    try:
        spec = NetSpec.from_dict(payload["net_spec"])
        net = PolicyNet(spec)
        net.load_state_dict(payload["state_dict"])
        enc = payload["encoding"]
        encoding = EncodingSpec(enc["observation"], enc["layout"], int(enc["horizon_steps"]), str(enc.get("history", "none")))
    except (KeyError, RuntimeError, ValueError, TypeError) as err:
        raise PolicyArtifactError(f"policy file {str(path)!r} is incompatible with this bnash: {err}") from err
    return TorchPolicy(
        net=net,
        encoding=encoding,
        name=str(payload["name"]),
        kind=str(payload["kind"]),
        metadata=dict(payload["metadata"]),
        greedy=greedy,
    )
