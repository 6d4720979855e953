"""One pairing, checked and played: the step every evaluation command starts from.

:func:`check_players` builds every player once and checks the counts, so that every bad value is
found before any episode or MLflow run; :func:`run_pairing` plays a pairing over seeds and both
seats, in Ray workers when ``parallel`` and Ray has more than one CPU. No MLflow or Hydra here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from bnash.env.layouts import load_layout
from bnash.evaluate.harness import MissingModelError, PairingResult, evaluate_pairing, model_seed_for
from bnash.evaluate.parallel import ray_unit_runner, use_ray
from bnash.players import Player, check_player


class EvaluationConfigError(ValueError):
    """A bad evaluation config value, found before any episode runs."""


def check_players(layout: str, players: list[Player], seeds: list[int], episodes_per_seed: int) -> None:
    """Build every player once and check the counts: all errors come before any episode."""
    load_layout(layout)
    if not seeds:
        raise EvaluationConfigError("seeds is empty: give at least one seed")
    if negative := [s for s in seeds if s < 0]:
        raise EvaluationConfigError(f"seeds {list(seeds)} has negative seeds {negative}: seeds are integers >= 0")
    if episodes_per_seed < 2 or episodes_per_seed % 2:
        raise EvaluationConfigError(
            f"episodes_per_seed must be an even number >= 2 (half in each position), got {episodes_per_seed}"
        )
    for player in players:
        try:
            check_player(player.config)  # a bad kind, class or number before any model file is looked for
        except ValueError as err:
            raise EvaluationConfigError(str(err)) from err
        try:
            model_seeds = sorted({model_seed_for(player, layout, s) for s in seeds})
        except MissingModelError as err:
            raise EvaluationConfigError(str(err)) from err
        for model_seed in model_seeds:
            try:
                player.build(layout, model_seed)
            except (ValueError, FileNotFoundError) as err:
                raise EvaluationConfigError(f"{player.name}: {err}") from err


EPISODES_TIME_METRIC = "eval/episodes_s"  # seconds the pairing's episodes took, without set-up and tracking


def _runner(parallel: bool) -> Callable[..., Any] | None:
    return ray_unit_runner() if use_ray(parallel) else None


def run_pairing(agent: Player, partner: Player, layout: str, seeds: list[int], episodes_per_seed: int,
                horizon_steps: int, parallel: bool, gif: bool) -> PairingResult:
    return evaluate_pairing(agent, partner, layout, seeds, episodes_per_seed // 2, horizon_steps, _runner(parallel),
                            keep_first_states=gif)
