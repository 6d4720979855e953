"""Players: one function, :func:`build_player`, builds any player from its config.

A :class:`~bnash.config.PlayerConfig` names one of three things, in the manner of Hydra's
``instantiate``:

- ``_target_``: a user's :class:`~bnash.policies.base.Policy` class by import path, called with
  ``params`` (and ``layout=`` if its constructor takes it): the plug-in point;
- ``kind=bayes_nash``: the Bayes-Nash agent over ``types``, with the ``bayes_nash`` settings;
- ``kind=policy``: a policy spec of :mod:`bnash.policies.registry` (a shipped name, a baseline,
  ``noop(<spec>,<p>)``, a policy file, an import path).

Evaluation, the experiments, cross-play, ``bnash play`` and the benchmarks all build their players
here. A :class:`Player` is a config with where its shipped models are: what an evaluation unit
builds, in this process or in a Ray worker. No Ray, MLflow or Hydra here.
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass
from typing import Any

from bnash.bayes_nash.agent import BayesNashAgent
from bnash.bayes_nash.type_set import TypeSpec, default_type_spec, load_types
from bnash.config import PlayerConfig, PlayerKind
from bnash.env.constants import DEFAULT_HORIZON_STEPS
from bnash.policies.base import Policy
from bnash.policies.registry import (
    UnknownPolicyError,
    inner_specs,
    is_model_name,
    policy_class,
    resolve_policy,
)

PLAYER_KINDS = tuple(k.value for k in PlayerKind)


class PlayerError(ValueError):
    """A player config names nothing bnash can build: a bad kind, or a ``_target_`` that does not import."""


def _user_class(cfg: PlayerConfig) -> type[Policy]:
    assert cfg._target_
    try:
        return policy_class(cfg._target_, what="_target_")
    except UnknownPolicyError as err:
        raise PlayerError(str(err)) from err


def _type_specs(cfg: PlayerConfig) -> list[TypeSpec | str]:
    """The type set: default type names as they are, ``{name, robot, human}`` mappings as TypeSpecs."""
    return [t if isinstance(t, str | TypeSpec) else TypeSpec(**t) for t in cfg.types]


def check_player(cfg: PlayerConfig) -> None:
    """What a player config says that is checked without loading a model: its kind, that a user's
    class imports, the Bayes-Nash agent's numbers.

    Raises:
        PlayerError, ValueError: naming the value and what is allowed.
    """
    if cfg._target_:
        _user_class(cfg)
        return
    if cfg.kind not in PLAYER_KINDS:
        raise PlayerError(f"player kind must be 'policy' or 'bayes_nash', got {cfg.kind!r}")
    if cfg.kind == PlayerKind.bayes_nash:
        cfg.bayes_nash.check()


def build_player(cfg: PlayerConfig, layout: str, model_seed: int = 0, models_root: str | None = None,
                 horizon_steps: int = DEFAULT_HORIZON_STEPS) -> Policy:
    """The policy ``cfg`` names, for ``layout``: a user's class, the Bayes-Nash agent, or a policy spec.

    Shipped model names resolve to training seed ``model_seed``'s files under ``models_root``
    (None: the shipped ``bnash/models``). ``horizon_steps`` is the episode length the Bayes-Nash
    agent plans against.

    Raises:
        PlayerError, ValueError (UnknownPolicyError, PolicyArtifactError among them): naming the
            value and what is allowed, or the missing file.
    """
    check_player(cfg)
    policy: Policy
    if cfg._target_:
        cls: Any = _user_class(cfg)  # a user class: its constructor is known only at run time
        params = dict(cfg.params or {})
        policy = cls(layout=layout, **params) if "layout" in inspect.signature(cls).parameters else cls(**params)
    elif cfg.kind == PlayerKind.bayes_nash:
        types = load_types(_type_specs(cfg), layout, model_seed, models_root)
        policy = BayesNashAgent(types, cfg.bayes_nash, layout, name=player_label(cfg), horizon_steps=horizon_steps)
    else:
        policy = resolve_policy(cfg.policy, layout, model_seed, models_root)
    policy.check_layout(layout)
    return policy


def is_bayes_nash(cfg: PlayerConfig) -> bool:
    return not cfg._target_ and cfg.kind == PlayerKind.bayes_nash


def player_label(cfg: PlayerConfig) -> str:
    """The player's name in results and MLflow: ``name`` if given, else the policy spec, ``bayes_nash``,
    or a user's class with its params (so two settings of one class never log under one name)."""
    if cfg.name:
        return cfg.name
    if cfg._target_:
        params = dict(cfg.params or {})
        shown = f"({', '.join(f'{k}={v}' for k, v in sorted(params.items()))})" if params else ""
        return cfg._target_.rpartition(".")[2] + shown
    return "bayes_nash" if cfg.kind == PlayerKind.bayes_nash else cfg.policy


def player_params(cfg: PlayerConfig) -> dict[str, Any]:
    """A player's settings as nested params (flattened by tracking: ``agent.bayes_nash.k``, ...); the
    Bayes-Nash settings only for a Bayes-Nash agent."""
    name = player_label(cfg)
    if cfg._target_:
        return {"name": name, "kind": "user_class", "target": cfg._target_}
    if is_bayes_nash(cfg):
        types = [t if isinstance(t, str) else dataclasses.asdict(t) for t in _type_specs(cfg)]
        return {"name": name, "kind": "bayes_nash", "types": str(types), "bayes_nash": dataclasses.asdict(cfg.bayes_nash)}
    return {"name": name, "kind": "policy", "policy": cfg.policy}


def used_settings(cfg: PlayerConfig) -> dict[str, Any]:
    """The fields of ``cfg`` that build the player, as a dict: a run logs these, not the ones its
    kind ignores (a user's class has no ``policy``; a policy no ``bayes_nash`` or ``types``)."""
    settings = dataclasses.asdict(cfg)
    ignored: tuple[str, ...]
    if cfg._target_:
        ignored = ("kind", "policy", "types", "bayes_nash")
    elif is_bayes_nash(cfg):
        ignored = ("policy", "_target_", "params")
    else:
        ignored = ("types", "bayes_nash", "_target_", "params")
    return {k: v for k, v in settings.items() if k not in ignored}


def shipped_names(cfg: PlayerConfig) -> list[str]:
    """The shipped model names a player needs: its policy, or every type's robot and human."""
    if cfg._target_:
        return []
    specs = [cfg.policy]
    if is_bayes_nash(cfg):
        typed = [default_type_spec(t) if isinstance(t, str) else t for t in _type_specs(cfg)]
        specs = [s for t in typed for s in (t.robot, t.human)]
    names = []
    while specs:
        s = specs.pop().strip()
        if inner := inner_specs(s):  # noop(<base>,<p>) needs its base, mixture(...) every member
            specs += inner
        elif is_model_name(s):
            names.append(s)
    return sorted(set(names))


@dataclass(frozen=True)
class Player:
    """A player config and where its shipped models are: what an evaluation unit builds.

    Attributes:
        config: the player.
        models_root: where shipped names resolve (``<root>/<layout>/<name>_s<seed>.pt``); None:
            the shipped ``bnash/models``.
        fallback_model_seed: the model seed to play where episode seed s has no models; None: refuse.
    """

    config: PlayerConfig
    models_root: str | None = None
    fallback_model_seed: int | None = None

    @property
    def name(self) -> str:
        return player_label(self.config)

    @property
    def is_bayes_nash(self) -> bool:
        return is_bayes_nash(self.config)

    def build(self, layout: str, model_seed: int, horizon_steps: int = DEFAULT_HORIZON_STEPS) -> Policy:
        return build_player(self.config, layout, model_seed, self.models_root, horizon_steps)
