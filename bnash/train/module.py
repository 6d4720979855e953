"""RLlib RLModules (new API stack) around bnash's plain-torch networks.

- :class:`BnashPPOModule` is the trained module: a :class:`~bnash.policies.nets.PolicyNet` with
  PPO's value function API. Its ``net`` is exported as is, so the artifact loads without Ray.
- :class:`FrozenPartnerModule` is an inference-only partner that is never trained: an exported
  policy file, optionally mixed with STAY at a noop rate p, as the log-probabilities of a
  categorical distribution.
"""

from __future__ import annotations

from typing import Any, cast

import torch
from ray.rllib.core.columns import Columns
from ray.rllib.core.rl_module.apis import ValueFunctionAPI
from ray.rllib.core.rl_module.torch import TorchRLModule

from bnash.env import constants as C
from bnash.policies.artifact import load_policy
from bnash.policies.nets import NetSpec, PolicyNet


class BnashPPOModule(TorchRLModule, ValueFunctionAPI):
    """PPO module. ``model_config``: ``{"net_spec": NetSpec.to_dict()}``."""

    def setup(self) -> None:
        config = cast(dict[str, Any], self.model_config)  # bnash always passes a dict
        self.net = PolicyNet(NetSpec.from_dict(config["net_spec"]))

    def _forward(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        return {Columns.ACTION_DIST_INPUTS: self.net.logits(batch[Columns.OBS])}

    def compute_values(self, batch: dict[str, Any], embeddings: Any = None) -> torch.Tensor:
        return self.net.value(batch[Columns.OBS])


class FrozenPartnerModule(TorchRLModule):
    """A fixed partner. ``model_config``: ``{"policy_path": str | None, "noop_prob": float}``.

    With no ``policy_path`` the partner always stays (noop rate 1 needs no base policy).
    """

    def setup(self) -> None:
        config = cast(dict[str, Any], self.model_config)  # bnash always passes a dict
        path = config.get("policy_path")
        self.noop_prob = float(config.get("noop_prob", 0.0))
        self.base = load_policy(path).net if path else None
        if self.base is not None:
            self.base.requires_grad_(False)
        stay = torch.full((C.NUM_ACTIONS,), 0.0)
        stay[C.STAY] = 1.0
        self.register_buffer("stay_onehot", stay, persistent=False)

    def _forward(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        obs = batch[Columns.OBS]
        if self.base is None:
            probs = self.stay_onehot.expand(obs.shape[0], -1)
        else:
            with torch.no_grad():
                probs = torch.softmax(self.base.logits(obs), dim=-1)
            probs = (1.0 - self.noop_prob) * probs + self.noop_prob * self.stay_onehot
        # Log-probabilities are valid categorical logits; the floor keeps log(0) finite.
        return {Columns.ACTION_DIST_INPUTS: torch.log(probs.clamp_min(1e-12))}

    def _forward_train(self, batch: dict[str, Any], **kwargs: Any) -> dict[str, Any]:
        raise RuntimeError("FrozenPartnerModule is inference-only and must not be in policies_to_train")
