"""Evaluation of one pairing: an agent with a partner, over seeds and both player positions.

Episodes are grouped in *units*, one per (seed, position): a unit builds fresh policies (model
seed = the seed where such a model is shipped, else 0), plays its episodes as one batch in the
simulator with a generator seeded by (seed, position), and returns per-episode returns plus the
Bayes-Nash diagnostics. Units are independent, so results do not depend on how many workers run
them (:mod:`bnash.evaluate.parallel` runs them on Ray).

Statistics follow the paper: per-seed mean over that seed's episodes (both positions), then mean
± standard error across seeds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bnash.bayes_nash.agent import BayesNashAgent, BayesNashSettings
from bnash.bayes_nash.types import TypeSpec, default_type_spec, load_types
from bnash.env.layouts import load_layout
from bnash.episodes import mean_and_stderr, play_episodes
from bnash.policies.base import Policy
from bnash.policies.registry import NOOP_SPEC, SHIPPED_NAMES, SHIPPED_NOOP, resolve_policy, shipped_path

POSITIONS = ("agent_first", "agent_second")  # the agent in seat 0, or in seat 1


@dataclass
class AgentSpec:
    """Who plays: a policy spec (``bnash.policies.registry``), or the Bayes-Nash agent.

    Attributes:
        name: label in results and MLflow.
        policy: a policy spec; ignored when ``bayes_nash`` is set.
        bayes_nash: the agent's settings, or None for a plain policy.
        types: the Bayes-Nash type set: default type names or :class:`TypeSpec` dicts.
        factory: a ready-made constructor ``layout -> Policy`` (e.g. a user class built by Hydra).
    """

    name: str
    policy: str = "ppo_sp"
    bayes_nash: BayesNashSettings | None = None
    types: list[Any] = field(default_factory=list)
    factory: Callable[[str], Policy] | None = None
    models_dir: str | None = None  # where shipped names resolve; None: bnash/models
    fallback_model_seed: int | None = None  # the model seed to use where episode seed s has no models

    def build(self, layout: str, model_seed: int, horizon_steps: int = 400) -> Policy:
        if self.factory is not None:
            policy = self.factory(layout)
        elif self.bayes_nash is not None:
            self.bayes_nash.check()  # bad numbers are named before any model is loaded
            specs = [t if isinstance(t, str | TypeSpec) else TypeSpec(**t) for t in self.types]
            types = load_types(specs, layout, model_seed, self.models_dir)
            policy = BayesNashAgent(types, self.bayes_nash, layout, name=self.name, horizon_steps=horizon_steps)
        else:
            policy = resolve_policy(self.policy, layout, model_seed, self.models_dir)
        policy.check_layout(layout)
        return policy


class MissingModelError(ValueError):
    """A model seed's files are not shipped and no fallback was asked for."""


def shipped_names(spec: AgentSpec) -> list[str]:
    """The shipped model names a player needs: its policy, or every type's robot and human."""
    if spec.factory is not None:
        return []
    specs = [spec.policy]
    if spec.bayes_nash is not None:
        specs = []
        for t in spec.types:
            typed = default_type_spec(t) if isinstance(t, str) else t if isinstance(t, TypeSpec) else TypeSpec(**t)
            specs += [typed.robot, typed.human]
    names = []
    for s in specs:
        while (noop := NOOP_SPEC.match(s)) is not None:  # noop(<base>,<p>) needs its base
            s = noop["base"]
        if s in SHIPPED_NAMES or SHIPPED_NOOP.match(s):
            names.append(s)
    return sorted(set(names))


def model_seed_for(spec: AgentSpec, layout: str, seed: int) -> int:
    """The training seed of the models a unit with episode seed ``seed`` uses: ``seed`` itself.

    Raises:
        MissingModelError: when a model of that seed is not shipped, naming the files and the
            command that trains them; unless ``spec.fallback_model_seed`` is set, which is used then.
    """
    missing = [p for p in (shipped_path(n, layout, seed, spec.models_dir) for n in shipped_names(spec)) if not p.is_file()]
    if not missing:
        return seed
    if spec.fallback_model_seed is not None:
        return spec.fallback_model_seed
    raise MissingModelError(
        f"{spec.name}: model seed {seed} on {layout} is missing {', '.join(str(p) for p in missing)}; train it with"
        f" `bnash pipeline layout={layout} seeds=[{seed}]`, or set fallback_model_seed=<seed> to play that seed's"
        " models for every episode seed (the results then say so)"
    )


@dataclass(frozen=True)
class UnitResult:
    """One (seed, position) unit: its episodes' returns and diagnostics."""

    seed: int
    position: str
    sparse_returns: list[float]
    diagnostics: list[dict[str, Any]]
    states: list[Any] | None = None
    scores: list[float] | None = None


def run_unit(
    agent: AgentSpec,
    partner: AgentSpec,
    layout_name: str,
    seed: int,
    position: str,
    num_episodes: int,
    horizon_steps: int,
    keep_states: bool = False,
) -> UnitResult:
    """Play ``num_episodes`` episodes of ``agent`` with ``partner`` in ``position``."""
    layout = load_layout(layout_name)
    robot = agent.build(layout.name, model_seed_for(agent, layout.name, seed), horizon_steps)
    other = partner.build(layout.name, model_seed_for(partner, layout.name, seed), horizon_steps)
    rng = np.random.default_rng([seed, POSITIONS.index(position)])
    seat0, seat1 = (robot, other) if position == "agent_first" else (other, robot)
    batch = play_episodes(layout, seat0, seat1, num_episodes, rng, horizon_steps, keep_states=keep_states)
    diagnostics = []
    if isinstance(robot, BayesNashAgent):
        diagnostics = [robot.diagnostics(g) for g in range(num_episodes)]
    return UnitResult(seed, position, batch.sparse_return.astype(float).tolist(), diagnostics, batch.states, batch.scores)


@dataclass(frozen=True)
class PairingResult:
    """All units of a pairing, with the paper's statistics."""

    agent: str
    partner: str
    units: list[UnitResult]

    def per_seed_means(self) -> dict[int, float]:
        seeds = sorted({u.seed for u in self.units})
        return {s: float(np.mean([r for u in self.units if u.seed == s for r in u.sparse_returns])) for s in seeds}

    def summary(self) -> tuple[float, float]:
        """Mean ± standard error across seeds of the per-seed means."""
        return mean_and_stderr(np.array(list(self.per_seed_means().values())))

    def by_position(self) -> dict[str, tuple[float, float]]:
        out = {}
        for position in POSITIONS:
            means = [np.mean(u.sparse_returns) for u in self.units if u.position == position]
            if means:
                out[position] = mean_and_stderr(np.array(means))
        return out

    def diagnostics_summary(self) -> dict[str, float]:
        """Bayes-Nash diagnostics averaged over episodes (empty for other agents)."""
        diags = [d for u in self.units for d in u.diagnostics]
        if not diags:
            return {}
        keys = ["fallback_rate", "mean_num_equilibria", "mean_num_pareto", "constant_game_share", "identical_rows_share",
                "mean_payoff_spread", "mean_distinct_robot_sequences", "true_type_top_share"]
        out = {key: float(np.mean([d[key] for d in diags])) for key in keys if key in diags[0]}
        out["decision_ms_median"] = float(np.median([d["decision_ms_median"] for d in diags]))
        for name in diags[0]["chosen_type_share"]:
            out[f"chosen_type_share/{name}"] = float(np.mean([d["chosen_type_share"][name] for d in diags]))
        return out


def units_of(seeds: Sequence[int], positions: Sequence[str] = POSITIONS) -> list[tuple[int, str]]:
    return [(s, p) for s in seeds for p in positions]


def evaluate_pairing(
    agent: AgentSpec,
    partner: AgentSpec,
    layout: str,
    seeds: Sequence[int],
    episodes_per_unit: int,
    horizon_steps: int,
    run_units: Callable[..., list[UnitResult]] | None = None,
    keep_first_states: bool = False,
) -> PairingResult:
    """Evaluate a pairing over every (seed, position) unit; ``run_units`` may run them in parallel.

    With ``keep_first_states`` the first unit keeps the states of its first episode (for a GIF);
    keeping them changes no result.
    """
    todo = units_of(seeds)
    if run_units is None:
        units = [
            run_unit(agent, partner, layout, s, p, episodes_per_unit, horizon_steps, keep_states=keep_first_states and i == 0)
            for i, (s, p) in enumerate(todo)
        ]
    elif keep_first_states:
        units = run_units(agent, partner, layout, todo, episodes_per_unit, horizon_steps, keep_first_states=True)
    else:
        units = run_units(agent, partner, layout, todo, episodes_per_unit, horizon_steps)
    return PairingResult(agent.name, partner.name, units)
