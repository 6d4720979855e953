"""The common policy interface every partner, evaluator and the Bayes-Nash agent uses.

A policy plays one seat (0 or 1) in each of B games on one layout. It reads the simulator state
itself, so each policy brings its own encoding and the planner can roll any pair of policies out
from any state.

**An acting policy** (any partner the harness plays with) needs three methods:

- ``act(state, seat, rng)`` -> ``(B,)`` actions; a policy with history-dependent rules (the
  unstuck rule, the Bayes-Nash belief) applies them here;
- ``observe(state, joint_actions, seat)``, called after each step with the state *before* the
  step and the joint actions taken, so a policy can learn from what its partner did;
- ``reset()``, at the start of each episode.

**A type's model** (a Bayes-Nash type's robot or human policy, which the planner rolls out and the
HMM scores) also needs ``action_probs(state, seat)`` -> ``(B, 6)``: the action distribution, a
function of the state alone (``history_free``). A policy that defines ``action_probs`` gets
``act`` for free (a draw from it); one that defines only ``act`` can play but cannot be a type.
"""

from __future__ import annotations

from abc import ABC

import numpy as np

from bnash.env import constants as C
from bnash.env.state import BatchState


class Policy(ABC):  # noqa: B024 - abstract by contract: a subclass defines act or action_probs
    """Base class. Subclasses implement :meth:`act` or :meth:`action_probs` (see the module docstring).

    Attributes:
        name: a readable name, used in logs and results.
        layout_name: the layout it was trained for, or None if it plays any layout.
    """

    name: str = "policy"
    layout_name: str | None = None
    #: Whether ``action_probs`` depends on the state alone. A policy that also reads its own past
    #: (through ``observe``) can act and be evaluated, but cannot be a Bayes-Nash type's model.
    history_free: bool = True

    def reset(self) -> None:
        """Start a new episode: forget any history."""

    def action_probs(self, state: BatchState, seat: int) -> np.ndarray:
        """``(B, 6)`` float64 probabilities of each action for the player in ``seat``."""
        raise NotImplementedError(
            f"policy {self.name!r} ({type(self).__name__}) only acts: it defines no action_probs, which a"
            " Bayes-Nash type's model needs"
        )

    @property
    def has_action_probs(self) -> bool:
        """Whether this policy can be a type's model (it defines :meth:`action_probs`)."""
        return type(self).action_probs is not Policy.action_probs

    def act(self, state: BatchState, seat: int, rng: np.random.Generator) -> np.ndarray:
        """``(B,)`` int64 actions, by default sampled from :meth:`action_probs`."""
        if not self.has_action_probs:
            raise NotImplementedError(f"policy {type(self).__name__} defines neither act nor action_probs")
        return sample_actions(self.action_probs(state, seat), rng)

    def observe(self, state: BatchState, joint_actions: np.ndarray, seat: int) -> None:
        """See the joint actions ``(B, 2)`` taken from ``state``; the default ignores them."""

    def check_layout(self, layout_name: str) -> None:
        """Raise if this policy was trained for another layout than ``layout_name``."""
        if self.layout_name is not None and self.layout_name != layout_name:
            raise ValueError(
                f"policy {self.name!r} was trained for layout {self.layout_name!r}, not {layout_name!r}"
            )


def sample_actions(probs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One draw per row of ``probs`` ``(B, A)``, by inverse CDF: ``(B,)`` int64."""
    return actions_from_uniforms(probs, rng.random((probs.shape[0], 1)))


def actions_from_uniforms(probs: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
    """The inverse-CDF draw of :func:`sample_actions` from given uniforms: row b of ``probs``
    ``(B, A)`` at ``uniforms[b]`` (``(B,)`` or ``(B, 1)``, in [0, 1)), as ``(B,)`` int64 actions."""
    cdf = np.cumsum(probs, axis=1)
    u = np.reshape(uniforms, (-1, 1)) * cdf[:, -1:]
    return np.minimum((u > cdf).sum(axis=1), probs.shape[1] - 1).astype(np.int64)


class UniformRandomPolicy(Policy):
    """Every action equally likely, on any layout."""

    name = "random"

    def action_probs(self, state: BatchState, seat: int) -> np.ndarray:
        return np.full((state.num_games, C.NUM_ACTIONS), 1.0 / C.NUM_ACTIONS)


class StayPolicy(Policy):
    """Always STAY: the noop partner at rate 1 without a base policy."""

    name = "stay"

    def action_probs(self, state: BatchState, seat: int) -> np.ndarray:
        probs = np.zeros((state.num_games, C.NUM_ACTIONS))
        probs[:, C.STAY] = 1.0
        return probs


class NoopPartner(Policy):
    """``base`` with probability 1 - p, STAY otherwise: the partner PPO_noop^p is trained with.

    Its action distribution is the mixture ``(1 - p) * base + p * onehot(STAY)``, which is also the
    emission the HMM uses for this type.
    """

    def __init__(self, base: Policy, noop_prob: float, name: str | None = None) -> None:
        if not 0.0 <= noop_prob <= 1.0:
            raise ValueError(f"noop_prob must be in [0, 1], got {noop_prob}")
        self.base = base
        self.noop_prob = float(noop_prob)
        self.name = name or f"{base.name}+noop{noop_prob:g}"
        self.layout_name = base.layout_name
        self.history_free = base.history_free

    def reset(self) -> None:
        self.base.reset()

    def action_probs(self, state: BatchState, seat: int) -> np.ndarray:
        probs = (1.0 - self.noop_prob) * self.base.action_probs(state, seat)
        probs[:, C.STAY] += self.noop_prob
        return probs

    def act(self, state: BatchState, seat: int, rng: np.random.Generator) -> np.ndarray:
        # Draw the noop coin first so the base policy's own act() (and its history) still runs.
        actions = self.base.act(state, seat, rng)
        noop = rng.random(state.num_games) < self.noop_prob
        return np.where(noop, C.STAY, actions)

    def observe(self, state: BatchState, joint_actions: np.ndarray, seat: int) -> None:
        self.base.observe(state, joint_actions, seat)


class MixturePolicy(Policy):
    """Each step, one of ``members`` with equal probability: the action distribution is their mean.

    As a type's human model it scores a partner by the mixture of its members' distributions (the
    HMM's emission), and its rollouts draw each step from that mixture: a population of partners
    as one type, against one type per member.
    """

    def __init__(self, members: list[Policy], name: str | None = None) -> None:
        if not members:
            raise ValueError("a mixture needs at least one member")
        layouts = {m.layout_name for m in members if m.layout_name is not None}
        if len(layouts) > 1:
            raise ValueError(f"a mixture's members were trained for different layouts: {sorted(layouts)}")
        missing = [m.name for m in members if not m.has_action_probs]
        if missing:
            raise ValueError(f"mixture members {missing} define no action_probs, which a mixture averages")
        self.members = list(members)
        self.name = name or "mixture(" + ",".join(m.name for m in members) + ")"
        self.layout_name = next(iter(layouts), None)
        self.history_free = all(m.history_free for m in members)

    def reset(self) -> None:
        for member in self.members:
            member.reset()

    def action_probs(self, state: BatchState, seat: int) -> np.ndarray:
        return np.mean([m.action_probs(state, seat) for m in self.members], axis=0)

    def observe(self, state: BatchState, joint_actions: np.ndarray, seat: int) -> None:
        for member in self.members:
            member.observe(state, joint_actions, seat)
