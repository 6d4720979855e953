"""Several policies' action distributions, or critics' values, in one forward pass.

The planner's rollouts ask, at every rollout step, each (type, role) policy for the action
distribution of its rows: with the paper's two types that is four small passes per step, and each
pass costs mostly its fixed per-call overhead (``decision_speed.py``: about 170 µs a call for 4 to
40 rows, whatever the rows). :class:`StackedPolicies` runs the MLP policies of one
architecture as one batched matrix product per layer (``torch.baddbmm`` over the stacked weights),
so a rollout step is one pass whatever the number of types. The types' critics, which value the
game's end states, are stacked the same way.

A policy takes part when it is a history-free, sampling :class:`~bnash.policies.artifact.TorchPolicy`
whose network is a stack of linear and tanh layers, or a
:class:`~bnash.policies.base.NoopPartner` over one (its mixture with STAY is applied after the
pass); a critic takes part when it is such a TorchPolicy with a trained value head. Any other
policy is asked on its own, as before. The weights are copied when the stack is
built: it is for playing frozen policies, not for training.

The stacked pass computes what each policy's own ``action_probs`` computes, the same layers on the
same float32 weights; the sums run in another order, so the probabilities agree to float32
rounding (about 1e-7), not bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np
import torch
from torch import nn

from bnash.env import constants as C
from bnash.env.state import BatchState
from bnash.policies.artifact import TorchPolicy
from bnash.policies.base import NoopPartner, Policy, actions_from_uniforms

Request = tuple[int, BatchState, int]  # (policy index, state, seat)

# Each block is padded to a multiple of 8 rows, and a value-head pass runs all of its group's slots.
# The CPU kernels of a batched product pick their path by its shape, and some paths sum in another
# order: measured here, a row's output changed with the block's length below 7 rows and at every
# odd length in a 6-wide head, and with the number of blocks (one against two) in the 1-wide value
# head, but not with the number of blocks in the policy heads (1 to 4 alike, 8 to 400 rows). So a
# policy-head pass runs only the slots asked (no pass computes a type no game plans with), and a
# row's output does not depend on the other rows: a game's plan does not depend on the other games
# of its batch (tests/unit/test_stacked_policies.py, tests/unit/test_bayes_nash_batch.py).
_ROW_BLOCK = 8


@dataclass(frozen=True)
class _Member:
    """Where policy i is computed: its group and slot in the stacked weights (group -1: on its own)."""

    group: int
    slot: int


class _Group:
    """One head (``"pi"`` or ``"vf"``) of MLPs of one architecture and one encoding, the weights
    stacked per layer: ``(N, in, out)`` and ``(N, 1, out)``; ``noop_probs[slot]`` is the STAY
    mixture applied after the pass (NoopPartner's; 0 for none)."""

    def __init__(self, cores: list[TorchPolicy], noop_probs: list[float], head: str) -> None:
        self.observer = cores[0].observer  # every core of a group encodes alike: any one's observer serves
        self.num_slots = len(cores)
        self.noop_probs = np.asarray(noop_probs, dtype=np.float64)
        self.head = head
        layers = [core.net._layers(head) for core in cores]
        self.ops: list[tuple[torch.Tensor, torch.Tensor] | None] = []  # None: tanh
        for position, first in enumerate(layers[0]):
            if isinstance(first, nn.Linear):
                linears = [cast(nn.Linear, layer[position]) for layer in layers]
                weights = torch.stack([linear.weight.detach().t() for linear in linears]).contiguous()
                biases = torch.stack([linear.bias.detach()[None, :] for linear in linears]).contiguous()
                self.ops.append((weights, biases))
            else:
                self.ops.append(None)

    def forward(self, slots: list[int], obs: list[np.ndarray]) -> np.ndarray:
        """``(num_slots, rows, out)`` float64: in block ``slots[i]``, that slot's output on its
        observations ``obs[i]`` ``(rows_i, in)`` (for the ``"pi"`` head its softmax, the action
        distribution), the blocks padded to the longest, rounded up to :data:`_ROW_BLOCK`; one
        pass, of the slots asked (``"pi"``) or of every slot (``"vf"``, those not asked on zero rows)."""
        rows = -(-max(len(o) for o in obs) // _ROW_BLOCK) * _ROW_BLOCK
        run = sorted(slots) if self.head == "pi" else list(range(self.num_slots))
        x = np.zeros((len(run), rows, obs[0].shape[1]), dtype=np.float32)
        for slot, o in zip(slots, obs, strict=True):
            x[run.index(slot), : len(o)] = o
        index = None if len(run) == self.num_slots else torch.as_tensor(run)
        with torch.inference_mode():
            h = torch.from_numpy(x)
            for op in self.ops:
                if op is None:
                    h = torch.tanh(h)
                else:
                    weights, biases = op if index is None else (op[0][index], op[1][index])
                    h = torch.baddbmm(biases, h, weights)
            h = h.double()  # the distribution in float64, as TorchPolicy.action_probs computes it
            out = (torch.softmax(h, dim=-1) if self.head == "pi" else h).numpy()
        if index is None:
            return out
        full = np.zeros((self.num_slots, *out.shape[1:]))
        full[run] = out
        return full


def _core(policy: Policy | None, head: str) -> tuple[TorchPolicy, float] | None:
    """The network policy ``policy`` evaluates with ``head``, and its STAY mixture, if it can be stacked."""
    noop_prob = 0.0
    if head == "pi" and isinstance(policy, NoopPartner):
        noop_prob, policy = policy.noop_prob, policy.base
    if not isinstance(policy, TorchPolicy) or policy.greedy or not policy.history_free:
        return None
    if head == "vf" and not policy.has_critic:
        return None
    if not all(isinstance(layer, nn.Linear | nn.Tanh) for layer in policy.net._layers(head)):
        return None  # convolutions: asked on their own
    return policy, noop_prob


def _signature(core: TorchPolicy, head: str) -> tuple[object, ...]:
    """What must match for two networks to share a pass: the layers' kinds and shapes, and the encoding."""
    shapes = tuple((type(layer).__name__, tuple(layer.weight.shape) if isinstance(layer, nn.Linear) else ())
                   for layer in core.net._layers(head))
    return shapes, core.encoding


class _StackedHead:
    """One head of every policy: the stackable ones grouped by architecture, the rest on their own."""

    def __init__(self, policies: Sequence[Policy | None], head: str) -> None:
        by_signature: dict[tuple[object, ...], list[tuple[TorchPolicy, float]]] = {}
        placed: list[tuple[tuple[object, ...] | None, int]] = []
        for policy in policies:
            core = _core(policy, head)
            if core is None:
                placed.append((None, -1))
                continue
            signature = _signature(core[0], head)
            cores = by_signature.setdefault(signature, [])
            placed.append((signature, len(cores)))
            cores.append(core)
        signatures = list(by_signature)
        self.groups = [_Group([c for c, _ in by_signature[s]], [p for _, p in by_signature[s]], head) for s in signatures]
        self.members = [_Member(-1 if s is None else signatures.index(s), slot) for s, slot in placed]

    def slots(self, requests: Sequence[Request], rs: list[int]) -> list[int]:
        """The blocks of requests ``rs`` in their group's output."""
        return [self.members[requests[r][0]].slot for r in rs]

    def passes(self, requests: Sequence[Request]) -> tuple[list[int], list[tuple[int, np.ndarray, list[int]]]]:
        """The requests asked on their own, and one ``(group, outputs by slot, the requests it
        answers)`` per group asked."""
        alone: list[int] = []
        asked: dict[int, list[int]] = {}  # group -> its requests, in block order
        obs: dict[int, list[np.ndarray]] = {}
        encoded: dict[tuple[int, int], np.ndarray] = {}  # (group, id(state)) -> every seat's observations
        for r, (index, state, seat) in enumerate(requests):
            member = self.members[index]
            if member.group < 0:
                alone.append(r)
                continue
            key = (member.group, id(state))
            if key not in encoded:  # a rollout's robot and human rows share the state: encode once
                encoded[key] = self.groups[member.group].observer.encode(state)
            asked.setdefault(member.group, []).append(r)
            obs.setdefault(member.group, []).append(encoded[key][:, seat])
        passes = []
        for g, rs in asked.items():
            slots = self.slots(requests, rs)
            if len(set(slots)) != len(slots):
                raise ValueError(f"StackedPolicies: a policy is asked twice in one call (slots {slots})")
            passes.append((g, self.groups[g].forward(slots, obs[g]), rs))
        return alone, passes


class StackedPolicies:
    """The action distributions and critics' values of ``policies`` (``policies[i]`` is index i of
    a request ``(index, state, seat)``); each policy at most once per call."""

    def __init__(self, policies: Sequence[Policy], critics: Sequence[int] | None = None) -> None:
        """``critics``: the indices whose value heads :meth:`values` is asked for (default: all);
        only those are stacked, since every pass runs all of its group's slots."""
        self.policies = list(policies)
        self._pi = _StackedHead(self.policies, "pi")
        critic_set = set(range(len(self.policies)) if critics is None else critics)
        self._vf = _StackedHead([p if i in critic_set else None for i, p in enumerate(self.policies)], "vf")

    def action_probs(self, requests: Sequence[Request]) -> list[np.ndarray]:
        """``(B_r, 6)`` float64 for each request, as ``policies[index].action_probs(state, seat)``
        gives it (to float32 rounding)."""
        out: list[np.ndarray | None] = [None] * len(requests)
        alone, passes = self._distributions(requests)
        for r in alone:
            index, state, seat = requests[r]
            out[r] = self.policies[index].action_probs(state, seat)
        for probs, rs in passes:
            for block, r in zip(self._pi.slots(requests, rs), rs, strict=True):
                out[r] = probs[block, : requests[r][1].num_games]
        return [p for p in out if p is not None]

    def draw(self, requests: Sequence[Request], uniforms: Sequence[np.ndarray]) -> list[np.ndarray]:
        """``(B_r,)`` int64 actions for each request: the inverse-CDF draw
        (:func:`~bnash.policies.base.actions_from_uniforms`) of its distribution at its uniforms
        ``uniforms[r]`` ``(B_r,)``, each pass's requests drawn in one call."""
        out: list[np.ndarray | None] = [None] * len(requests)
        alone, passes = self._distributions(requests)
        for r in alone:
            index, state, seat = requests[r]
            out[r] = actions_from_uniforms(self.policies[index].action_probs(state, seat), uniforms[r])
        for probs, rs in passes:
            blocks = self._pi.slots(requests, rs)
            u = np.zeros(probs.shape[:2])  # padding rows draw at 0 and are dropped
            for block, r in zip(blocks, rs, strict=True):
                u[block, : len(uniforms[r])] = uniforms[r]
            actions = actions_from_uniforms(probs.reshape(-1, probs.shape[2]), u.reshape(-1)).reshape(u.shape)
            for block, r in zip(blocks, rs, strict=True):
                out[r] = actions[block, : len(uniforms[r])]
        return [a for a in out if a is not None]

    def values(self, requests: Sequence[Request]) -> list[np.ndarray]:
        """``(B_r,)`` float64 for each request, as ``policies[index].value(state, seat)`` gives it
        (to float32 rounding): the critic's value for the player in ``seat``."""
        out: list[np.ndarray | None] = [None] * len(requests)
        alone, passes = self._vf.passes(requests)
        for r in alone:
            index, state, seat = requests[r]
            out[r] = self.policies[index].value(state, seat)  # type: ignore[attr-defined]
        for _, values, rs in passes:
            for block, r in zip(self._vf.slots(requests, rs), rs, strict=True):
                out[r] = values[block, : requests[r][1].num_games, 0]
        return [v for v in out if v is not None]

    def _distributions(self, requests: Sequence[Request]) -> tuple[list[int], list[tuple[np.ndarray, list[int]]]]:
        """The requests asked on their own, and each pass's ``(B, rows, 6)`` distributions with its requests."""
        alone, passes = self._pi.passes(requests)
        out = []
        for g, probs, rs in passes:
            noop = self._pi.groups[g].noop_probs
            if noop.any():  # NoopPartner's mixture (1 - p) * base + p * onehot(STAY); slots not asked are dropped
                probs *= (1.0 - noop)[:, None, None]
                probs[:, :, C.STAY] += noop[:, None]
            out.append((probs, rs))
        return alone, out
