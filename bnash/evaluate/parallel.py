"""Running evaluation units as Ray tasks. Each unit is deterministic given its seed and position,
so the results are the same with one worker or many."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import ray

from bnash.evaluate.harness import UnitResult, run_unit
from bnash.players import Player


def ray_unit_runner(num_cpus_per_unit: float = 1.0) -> Callable[..., list[UnitResult]]:
    """A ``run_units`` callable for :func:`bnash.evaluate.harness.evaluate_pairing` that fans out
    the (seed, position) units over Ray. Ray must be initialised."""
    task = ray.remote(num_cpus=num_cpus_per_unit, max_retries=0)(run_unit)

    def run_units(agent: Player, partner: Player, layout: str, todo: Sequence[tuple[int, str]],
                  episodes_per_unit: int, horizon_steps: int, keep_first_states: bool = False) -> list[UnitResult]:
        futures = [
            task.remote(agent, partner, layout, s, p, episodes_per_unit, horizon_steps,  # type: ignore[call-arg]
                        keep_first_states and i == 0)  # (Ray's stubs type at most 6 task arguments)
            for i, (s, p) in enumerate(todo)
        ]
        return list(ray.get(futures))

    return run_units
