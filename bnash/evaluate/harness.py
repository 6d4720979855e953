"""Evaluation of one pairing: an agent with a partner, over seeds and both player positions.

Episodes are grouped in *units*, one per (seed, position): a unit builds fresh players
(:class:`bnash.players.Player`) with the models of its seed (or the fallback model seed), plays its episodes as one batch in the
simulator with a generator seeded by (seed, position), and returns per-episode returns plus the
Bayes-Nash diagnostics. Units are independent, so results do not depend on how many workers run
them (:mod:`bnash.evaluate.parallel` runs them on Ray).

Statistics follow the paper: per-seed mean over that seed's episodes (both positions), then mean
± standard error across seeds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bnash.bayes_nash.agent import BayesNashAgent
from bnash.env.layouts import load_layout
from bnash.episodes import mean_and_stderr, play_episodes
from bnash.players import Player, shipped_names
from bnash.policies.registry import shipped_path

POSITIONS = ("agent_first", "agent_second")  # the agent in seat 0, or in seat 1


class MissingModelError(ValueError):
    """A model seed's files are not shipped, and no fallback seed was asked for or its files are missing too."""


def _missing_files(player: Player, layout: str, model_seed: int) -> list[Path]:
    """The files of ``player``'s shipped models of training seed ``model_seed`` that do not exist."""
    needed = (shipped_path(n, layout, model_seed, player.models_root) for n in shipped_names(player.config))
    return [p for p in needed if not p.is_file()]


def model_seed_for(player: Player, layout: str, seed: int) -> int:
    """The training seed of the models a unit with episode seed ``seed`` uses: ``seed`` itself, or
    ``player.fallback_model_seed`` where seed ``seed``'s models are missing.

    Raises:
        MissingModelError: naming the missing files and the command that trains them, when seed
            ``seed``'s models are missing and no fallback is set, or the fallback seed's are missing too.
    """
    missing = _missing_files(player, layout, seed)
    if not missing:
        return seed
    fallback = player.fallback_model_seed
    if fallback is None:
        raise MissingModelError(_missing_message(player, layout, seed, missing)
                                + ", or set fallback_model_seed=<seed> to play that seed's models for every episode"
                                  " seed (the results then say so)")
    missing = _missing_files(player, layout, fallback)
    if missing:
        instead = f", played where episode seed {seed}'s models are missing" if fallback != seed else ""
        raise MissingModelError(_missing_message(player, layout, fallback, missing)
                                + f" (fallback_model_seed={fallback}{instead})")
    return fallback


def _missing_message(player: Player, layout: str, model_seed: int, missing: list[Path]) -> str:
    return (f"{player.name}: model seed {model_seed} on {layout} is missing {', '.join(str(p) for p in missing)};"
            f" train it with `bnash pipeline layout={layout} seeds=[{model_seed}]`")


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
    agent: Player,
    partner: Player,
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
    agent: Player,
    partner: Player,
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
