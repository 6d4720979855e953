"""Policies by name: the shipped models, simple baselines, policy files and user classes.

A policy spec is one of:

- a shipped model name: ``ppo_sp``, ``ppo_noop<p>`` (p in 0, 0.25, 0.5, 0.75, 1), ``bc``,
  ``h_proxy``, ``ppo_bc``, or a model of the pipeline's partner-population stages (``fcp``,
  ``ppo_sp_at<steps>``, ``ppo_bias_<bias>``, ``br_<cluster>``); it resolves to
  ``bnash/models/<layout>/<name>_s<seed>.pt``;
- a baseline: ``random``, ``stay``;
- a noop wrapper: ``noop(<spec>,<p>)``, e.g. ``noop(ppo_sp,0.75)``, the partner PPO_noop^p
  trains with;
- a mixture: ``mixture(<spec>,<spec>,...)``, each step one member with equal probability (a
  population as one type's human model), e.g. ``mixture(ppo_sp_at0,ppo_sp_at600k,ppo_sp)``;
- the path of a policy file (``.pt``);
- an import path ``package.module.ClassName`` of a user's :class:`~bnash.policies.base.Policy`
  subclass, constructed with no arguments (or with ``layout=...`` if it accepts it).
"""

from __future__ import annotations

import importlib
import inspect
import re
from pathlib import Path
from typing import Any

from bnash.policies.artifact import load_policy
from bnash.policies.base import MixturePolicy, NoopPartner, Policy, StayPolicy, UniformRandomPolicy

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"  # the shipped models, one folder per layout
SHIPPED_NAMES = ("ppo_sp", "ppo_noop0", "ppo_noop0.25", "ppo_noop0.5", "ppo_noop0.75", "ppo_noop1", "bc", "h_proxy", "ppo_bc")
BASELINES = ("random", "stay")
NOOP_SPEC = re.compile(r"^noop\((?P<base>.+),\s*(?P<p>[0-9.]+)\)$")
MIXTURE_SPEC = re.compile(r"^mixture\((?P<members>.+)\)$")
SHIPPED_NOOP = re.compile(r"^ppo_noop(?P<p>[0-9.]+)$")
# The partner-population stages' models (bnash/population_stages.py), named by seed as the others.
POPULATION_MODEL = re.compile(r"^(fcp|ppo_sp_at\d+k?|ppo_bias_\w+|br_\w+)$")


def is_model_name(spec: str) -> bool:
    """Whether ``spec`` names a model that resolves to ``<models>/<layout>/<spec>_s<seed>.pt``."""
    return spec in SHIPPED_NAMES or bool(SHIPPED_NOOP.match(spec)) or bool(POPULATION_MODEL.match(spec))


class UnknownPolicyError(ValueError):
    """A policy spec names nothing bnash can load."""


def shipped_path(name: str, layout: str, seed: int = 0, models_dir: str | Path | None = None) -> Path:
    """Where the model ``name`` for ``layout`` and ``seed`` lives under ``models_dir`` (default:
    the shipped ``bnash/models``)."""
    models_dir = MODELS_DIR if models_dir is None else Path(models_dir)
    match = SHIPPED_NOOP.match(name)
    if match:
        name = f"ppo_noop{float(match['p']):g}"
    return models_dir / layout / f"{name}_s{seed}.pt"


def resolve_policy(spec: str, layout: str, seed: int = 0, models_dir: str | Path | None = None) -> Policy:
    """Load the policy ``spec`` names for ``layout``; see the module docstring for the forms.

    Raises:
        UnknownPolicyError: naming the spec and the forms allowed.
        PolicyArtifactError: for a missing or corrupt policy file.
    """
    spec = spec.strip()
    if spec == "random":
        return UniformRandomPolicy()
    if spec == "stay":
        return StayPolicy()
    noop = NOOP_SPEC.match(spec)
    if noop:
        p = float(noop["p"])
        return NoopPartner(resolve_policy(noop["base"], layout, seed, models_dir), p, name=f"noop({noop['base']},{p:g})")
    mixture = MIXTURE_SPEC.match(spec)
    if mixture:
        members = [resolve_policy(m, layout, seed, models_dir) for m in split_top_level(mixture["members"])]
        return MixturePolicy(members, name=spec)
    if is_model_name(spec):
        path = shipped_path(spec, layout, seed, models_dir)
        if not path.is_file():
            raise UnknownPolicyError(
                f"policy {spec!r} has no shipped model for layout {layout!r}, seed {seed}: {path} is missing"
                f" (train it, or give the path of a policy file)"
            )
        policy = load_policy(path)
        if policy.layout_name is not None and policy.layout_name != layout:  # a file copied to the wrong folder
            raise UnknownPolicyError(f"{path} is in the folder of layout {layout!r}, but its metadata says it was"
                                     f" trained for layout {policy.layout_name!r}")
        policy.name = spec
        return _maybe_unstuck(policy)
    if spec.endswith(".pt") or Path(spec).is_file():
        return _maybe_unstuck(load_policy(spec))
    if "." in spec and re.fullmatch(r"[A-Za-z_][\w.]*\.[A-Za-z_]\w*", spec):
        return _import_policy(spec, layout)
    raise UnknownPolicyError(
        f"unknown policy {spec!r}; give a shipped model ({', '.join(SHIPPED_NAMES)}; fcp, ppo_sp_at<steps>,"
        f" ppo_bias_<bias>, br_<cluster>), a baseline"
        f" ({', '.join(BASELINES)}), noop(<policy>,<p>), mixture(<policy>,...), a .pt policy file, or a"
        f" package.module.ClassName"
    )


def inner_specs(spec: str) -> list[str]:
    """The specs a composite spec is built from: a ``noop(<base>,<p>)``'s base, a ``mixture(...)``'s
    members; ``[]`` for any other spec."""
    spec = spec.strip()
    if (noop := NOOP_SPEC.match(spec)) is not None:
        return [noop["base"]]
    if (mixture := MIXTURE_SPEC.match(spec)) is not None:
        return split_top_level(mixture["members"])
    return []


def split_top_level(text: str) -> list[str]:
    """``text`` split at the commas outside parentheses: ``"a,noop(b,0.5)"`` -> ``["a", "noop(b,0.5)"]``."""
    parts, depth, start = [], 0, 0
    for i, char in enumerate(text):
        depth += {"(": 1, ")": -1}.get(char, 0)
        if char == "," and depth == 0:
            parts.append(text[start:i].strip())
            start = i + 1
    parts.append(text[start:].strip())
    if any(not part for part in parts):
        raise UnknownPolicyError(f"a list of policy specs has an empty entry: {text!r}")
    return parts


def _maybe_unstuck(policy: Policy) -> Policy:
    """Human models carry the 2019 unstuck rule when their file says so."""
    metadata = getattr(policy, "metadata", {})
    if metadata.get("unstuck"):
        try:
            from bnash.policies.unstuck import UnstuckPolicy
        except ImportError:  # pragma: no cover - the unstuck wrapper ships with the human models
            return policy
        wrapped = UnstuckPolicy(policy)
        wrapped.name = policy.name
        wrapped.layout_name = policy.layout_name
        return wrapped
    return policy


def policy_class(path: str, what: str = "policy class") -> type[Policy]:
    """The :class:`Policy` subclass at the import path ``path`` (``package.module.Class``).

    Raises:
        UnknownPolicyError: it does not import, or is not a Policy subclass; ``what`` names ``path``
            in the message (``_target_`` for a player's user class).
    """
    module_name, _, class_name = path.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError, ValueError) as err:
        raise UnknownPolicyError(f"cannot import {what} {path!r}: {err}") from err
    if not (inspect.isclass(cls) and issubclass(cls, Policy)):
        raise UnknownPolicyError(f"{what} {path!r} is not a bnash Policy subclass (bnash.policies.base.Policy)")
    return cls


def _import_policy(path: str, layout: str) -> Policy:
    cls = policy_class(path)
    class_name = path.rpartition(".")[2]
    params = inspect.signature(cls).parameters
    make: Any = cls  # a user class: its constructor is known only at run time
    policy = make(layout=layout) if "layout" in params else make()
    if getattr(policy, "name", "policy") == "policy":
        policy.name = class_name
    return policy
