"""Running evaluations as Ray tasks. Each unit is deterministic given its seed and position,
so the results are the same with one worker or many."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence

import ray

from bnash.evaluate.harness import PairingResult, UnitResult, evaluate_pairing, run_unit
from bnash.players import Player


def use_ray(parallel: bool) -> bool:
    """Whether to spread the work over Ray: asked for, and a Ray with more than one CPU is up."""
    return parallel and ray.is_initialized() and ray.cluster_resources().get("CPU", 1) > 1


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


def timed_pairing(agent: Player, partner: Player, layout: str, seeds: Sequence[int], episodes_per_unit: int,
                  horizon_steps: int) -> tuple[PairingResult, float, float]:
    """:func:`~bnash.evaluate.harness.evaluate_pairing` (its units in turn), its wall-clock seconds
    and the CPU seconds of this process (the cost on a free core, whatever else shares the machine)."""
    start, cpu = time.perf_counter(), time.process_time()
    result = evaluate_pairing(agent, partner, layout, seeds, episodes_per_unit, horizon_steps)
    return result, time.perf_counter() - start, time.process_time() - cpu


def ray_pairings(pairings: Sequence[tuple[Player, Player]], layout: str, seeds: Sequence[int],
                 episodes_per_unit: int, horizon_steps: int,
                 num_cpus_per_pairing: float = 1.0) -> Iterator[tuple[int, tuple[PairingResult, float, float]]]:
    """Every pairing's :func:`timed_pairing` as one Ray task (its units in turn inside it), all
    submitted at once; yields ``(index, (result, seconds, cpu_seconds))`` as each task finishes. Ray must be
    initialised."""
    task = ray.remote(num_cpus=num_cpus_per_pairing, max_retries=0)(timed_pairing)
    index = {task.remote(agent, partner, layout, list(seeds), episodes_per_unit, horizon_steps): i
             for i, (agent, partner) in enumerate(pairings)}
    pending = list(index)
    while pending:
        (done,), pending = ray.wait(pending, num_returns=1)
        yield index[done], ray.get(done)
