"""Actor-critic networks in plain torch, shared by RLlib training and Ray-free inference.

The RLlib module (``bnash/train/module.py``) wraps :class:`PolicyNet`, so an exported policy is
just this network's ``state_dict`` plus its :class:`NetSpec`: it loads without Ray or RLlib.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, cast

import torch
import torch.nn.functional as F
from torch import nn

from bnash.env import constants as C
from bnash.env.observations import check_kind


@dataclass(frozen=True)
class NetSpec:
    """Architecture of a :class:`PolicyNet`.

    Attributes:
        observation: the observation kind (``bnash.env.observations``): ``"grid"`` gets a CNN on
            the lossless grid, then the MLP; the vector kinds get the MLP alone.
        obs_shape: ``(F,)`` or ``(22, height, width)``.
        hidden: widths of the dense layers.
        conv_filters: filters of each same-padded conv layer (grid only); kernels 5, then 3.
        vf_share_layers: whether the value head shares the policy's trunk.
    """

    observation: str
    obs_shape: tuple[int, ...]
    hidden: tuple[int, ...] = (64, 64)
    conv_filters: tuple[int, ...] = (25, 25, 25)
    vf_share_layers: bool = False
    num_actions: int = C.NUM_ACTIONS
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_kind(self.observation)
        want = 3 if self.observation == "grid" else 1
        if len(self.obs_shape) != want:
            raise ValueError(f"{self.observation} observations have {want}-d shapes, got {self.obs_shape}")
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden widths must be positive, got {self.hidden}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["observation"] = str(self.observation)  # a plain string: policy files are read with weights_only
        d["obs_shape"], d["hidden"], d["conv_filters"] = list(self.obs_shape), list(self.hidden), list(self.conv_filters)
        return d

    @staticmethod
    def from_dict(d: dict[str, Any]) -> NetSpec:
        return NetSpec(
            observation=d["observation"],
            obs_shape=tuple(d["obs_shape"]),
            hidden=tuple(d["hidden"]),
            conv_filters=tuple(d["conv_filters"]),
            vf_share_layers=bool(d["vf_share_layers"]),
            num_actions=int(d["num_actions"]),
            extra=dict(d.get("extra", {})),
        )


def _trunk(spec: NetSpec) -> tuple[nn.Module, int]:
    layers: list[nn.Module] = []
    if spec.observation == "grid":
        channels, height, width = spec.obs_shape
        for k, filters in enumerate(spec.conv_filters):
            kernel = 5 if k == 0 else 3
            layers += [nn.Conv2d(channels, filters, kernel, padding=kernel // 2), nn.LeakyReLU()]
            channels = filters
        layers.append(nn.Flatten())
        width_in = channels * height * width
    else:
        width_in = spec.obs_shape[0]
    for width_out in spec.hidden:
        layers += [nn.Linear(width_in, width_out), nn.Tanh()]
        width_in = width_out
    return nn.Sequential(*layers), width_in


class PolicyNet(nn.Module):
    """Policy logits and state value from a batch of observations.

    Shapes: ``obs`` is ``(N, *spec.obs_shape)`` (float or uint8); logits ``(N, 6)``, value ``(N,)``.
    """

    def __init__(self, spec: NetSpec) -> None:
        super().__init__()
        self.spec = spec
        self.pi_trunk, width = _trunk(spec)
        self.pi_head = nn.Linear(width, spec.num_actions)
        self.vf_trunk = None if spec.vf_share_layers else _trunk(spec)[0]
        self.vf_head = nn.Linear(width, 1)
        # Small initial logits: a near-uniform start explores every action (as PPO practice has it).
        nn.init.normal_(self.pi_head.weight, std=0.01)
        nn.init.zeros_(self.pi_head.bias)

    def _prep(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.float()

    def logits(self, obs: torch.Tensor) -> torch.Tensor:
        return self.pi_head(self.pi_trunk(self._prep(obs)))

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        x = self._prep(obs)
        trunk = self.pi_trunk if self.vf_trunk is None else self.vf_trunk
        return self.vf_head(trunk(x)).squeeze(-1)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.logits(obs), self.value(obs)

    def infer_logits(self, obs: torch.Tensor) -> torch.Tensor:
        """:meth:`logits` for acting: no autograd, and the linear and tanh layers called as
        functions rather than modules. The same kernels on the same weights, so the same numbers
        bit for bit, at about half the cost on the planner's small batches (module calls and
        autograd bookkeeping were most of a 4-row pass)."""
        with torch.inference_mode():
            return _infer(self._layers("pi"), self._prep(obs))

    def infer_value(self, obs: torch.Tensor) -> torch.Tensor:
        """:meth:`value` for acting, as :meth:`infer_logits` is :meth:`logits`."""
        with torch.inference_mode():
            return _infer(self._layers("vf"), self._prep(obs)).squeeze(-1)

    def _layers(self, head: str) -> tuple[nn.Module, ...]:
        """The modules a pass through the ``"pi"`` or ``"vf"`` head runs, in order (listed once;
        the weights are read at each call, so training and loading still reach them)."""
        cache: dict[str, tuple[nn.Module, ...]] = self.__dict__.setdefault("_infer_layers", {})
        if head not in cache:
            trunk = self.pi_trunk if head == "pi" or self.vf_trunk is None else self.vf_trunk
            cache[head] = (*trunk.children(), self.pi_head if head == "pi" else self.vf_head)
        return cache[head]


def _infer(layers: tuple[nn.Module, ...], x: torch.Tensor) -> torch.Tensor:
    """``x`` through ``layers``, the linear and tanh ones called as functions."""
    for layer in layers:
        kind = type(layer)
        if kind is nn.Linear:
            linear = cast(nn.Linear, layer)
            x = F.linear(x, linear.weight, linear.bias)
        elif kind is nn.Tanh:
            x = torch.tanh(x)
        else:
            x = layer(x)
    return x
