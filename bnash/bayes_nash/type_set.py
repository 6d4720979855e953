"""Partner types: a type θ is a pair of policies, (robot policy, human policy).

The robot policy is what the robot plays when it believes the human is of type θ; the human policy
is how a human of type θ is modelled, both for the HMM's emissions and for the planner's rollouts.

Default types (the paper's table):

============== ============== ===========================================
type           robot policy   human policy
============== ============== ===========================================
``ppo_sp``     PPO_SP         PPO_SP
``ppo_noop<p>`` PPO_noop^p    the partner it trained with: PPO_SP, noop rate p
``ppo_bc``     PPO_BC         BC
============== ============== ===========================================

Any exported policy or a user's own class can be used instead: a :class:`TypeSpec` names both
policies with the specs of :mod:`bnash.policies.registry`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from bnash.policies.base import Policy
from bnash.policies.registry import SHIPPED_NOOP, UnknownPolicyError, resolve_policy

#: The paper's two conditions.
WITHOUT_HUMAN_DATA = ("ppo_sp", "ppo_noop0.75")
WITH_HUMAN_DATA = ("ppo_bc", "ppo_noop0.75")


@dataclass(frozen=True)
class TypeSpec:
    """A type by policy specs (see :mod:`bnash.policies.registry`)."""

    name: str
    robot: str
    human: str


@dataclass
class PartnerType:
    """A loaded type: its name and its two policies."""

    name: str
    robot: Policy
    human: Policy


def default_type_spec(name: str) -> TypeSpec:
    """The paper's definition of the type ``name``.

    Raises:
        UnknownPolicyError: for a name outside the default table, listing it.
    """
    if name == "ppo_sp":
        return TypeSpec("ppo_sp", "ppo_sp", "ppo_sp")
    if name == "ppo_bc":
        return TypeSpec("ppo_bc", "ppo_bc", "bc")
    match = SHIPPED_NOOP.match(name)
    if match:
        p = float(match["p"])
        if not 0.0 <= p <= 1.0:
            raise UnknownPolicyError(f"type {name!r}: noop rate {p} is outside [0, 1]")
        return TypeSpec(f"ppo_noop{p:g}", f"ppo_noop{p:g}", f"noop(ppo_sp,{p:g})")
    raise UnknownPolicyError(
        f"unknown type {name!r}; default types are ppo_sp, ppo_bc and ppo_noop<p> (p in [0, 1]),"
        " or give a type as {name, robot, human} policy specs"
    )


def load_types(
    specs: Sequence[TypeSpec | str], layout: str, seed: int = 0, models_dir: str | None = None
) -> list[PartnerType]:
    """Load every type's policies for ``layout`` (shipped names from ``models_dir``, default the
    shipped models); names become their default :class:`TypeSpec`.

    Raises:
        ValueError: for an empty type set, a repeated name, an unknown policy, or a policy trained
            for another layout.
    """
    if not specs:
        raise ValueError("the type set is empty: give at least one type, e.g. [ppo_sp, ppo_noop0.75]")
    resolved = [default_type_spec(s) if isinstance(s, str) else s for s in specs]
    names = [t.name for t in resolved]
    if len(set(names)) != len(names):
        raise ValueError(f"the type set repeats a type: {names}")
    types = []
    for spec in resolved:
        robot = resolve_policy(spec.robot, layout, seed, models_dir)
        human = resolve_policy(spec.human, layout, seed, models_dir)
        for role, policy in (("robot", robot), ("human", human)):
            try:
                policy.check_layout(layout)
            except ValueError as err:
                raise ValueError(f"type {spec.name!r}, {role} policy: {err}") from err
            if not policy.has_action_probs:
                raise ValueError(f"type {spec.name!r}, {role} policy {getattr(spec, role)!r} defines no action_probs:"
                                 " a type's model must give its action distribution (bnash.policies.base)")
            if not policy.history_free:
                raise ValueError(
                    f"type {spec.name!r}, {role} policy {getattr(spec, role)!r} depends on its own past actions"
                    " (history=prev_action); a type's model must be history-free: use a model trained with history=none"
                )
        types.append(PartnerType(spec.name, robot, human))
    return types
