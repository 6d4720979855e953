"""The 2019 Overcooked transition (``old_dynamics=True``), batched and compiled with numba.

One transition, as in the reference ``OvercookedGridworld.get_state_transition``:

1. **Interacts**, player 0 before player 1, on the tile each player faces. The dish-pickup shaping
   test counts non-empty pots as they were *before* any interact of this step (the reference
   computes ``pot_states`` once), but dishes on counters and in hands as they are *now*.
2. **Movement.** A move turns the player; it moves only onto floor. If both players would end on
   the same cell, or swap cells, neither moves.
3. **Environment effects.** The timestep advances; a pot with three onions starts cooking by itself
   (tick 0) and every cooking pot ticks, so the tick reads 1 after the step of the third onion and
   the soup is ready at 20.

Rewards are per agent: the sparse 20 goes to the deliverer, the shaped rewards (3 per onion potted,
3 per useful dish pickup, 5 per soup pickup) to the agent that earned them.

The public functions are pure: they copy the state and return a new one. The ``*_inplace``
kernels are for hot loops that own their buffers.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from bnash.env import constants as C
from bnash.env.layouts import Layout
from bnash.env.state import CELL, COUNTERS, DIR, HELD, TIMESTEP, BatchState, StateSpec


class StepResult(NamedTuple):
    """Outcome of one step of B games.

    Attributes:
        state: the next state.
        sparse_reward: ``(B, 2)`` int32 delivery reward credited to each agent.
        shaped_reward: ``(B, 2)`` int32 shaped reward earned by each agent.
    """

    state: BatchState
    sparse_reward: np.ndarray
    shaped_reward: np.ndarray


class RolloutResult(NamedTuple):
    """Outcome of open-loop action sequences. Rewards are ``(B, 2)`` sums over the steps."""

    state: BatchState
    sparse_return: np.ndarray
    shaped_return: np.ndarray


@numba.njit(cache=True, nogil=True, inline="always")
def _step_one(
    row: np.ndarray,
    a0: int,
    a1: int,
    terrain: np.ndarray,
    neighbour: np.ndarray,
    cell_counter: np.ndarray,
    cell_pot: np.ndarray,
    n_counters: int,
    n_pots: int,
    reward_out: np.ndarray,
) -> None:
    """Advance one packed game row in place; add rewards to ``reward_out`` = [sp0, sp1, sh0, sh1]."""
    pot_on = COUNTERS + n_counters
    pot_tk = pot_on + n_pots

    # Pots that count for a useful dish pickup, snapshotted before any interact: ready, cooking,
    # or idle with 1-2 onions (the reference leaves out idle full pots).
    non_empty_pots = 0
    for p in range(n_pots):
        if row[pot_tk + p] >= 0 or 0 < row[pot_on + p] < C.ONIONS_PER_SOUP:
            non_empty_pots += 1

    # 1. Interacts, player 0 first.
    for i in range(2):
        if (a0 if i == 0 else a1) != C.INTERACT:
            continue
        target = neighbour[row[CELL + i], row[DIR + i]]
        if target < 0:
            continue
        kind = terrain[target]
        held = row[HELD + i]
        if kind == C.COUNTER:
            slot = COUNTERS + cell_counter[target]
            if held != C.NOTHING and row[slot] == C.NOTHING:
                row[slot] = held
                row[HELD + i] = C.NOTHING
            elif held == C.NOTHING and row[slot] != C.NOTHING:
                row[HELD + i] = row[slot]
                row[slot] = C.NOTHING
        elif kind == C.ONION_DISPENSER:
            if held == C.NOTHING:
                row[HELD + i] = C.ONION
        elif kind == C.DISH_DISPENSER:
            if held == C.NOTHING:
                dishes = 0
                for k in range(n_counters):
                    if row[COUNTERS + k] == C.DISH:
                        dishes += 1
                if dishes == 0:
                    in_hands = (row[HELD] == C.DISH) + (row[HELD + 1] == C.DISH)
                    if in_hands < non_empty_pots:
                        reward_out[2 + i] += C.USEFUL_DISH_PICKUP_SHAPED_REWARD
                row[HELD + i] = C.DISH
        elif kind == C.POT:
            p = cell_pot[target]
            if held == C.DISH:
                if row[pot_tk + p] >= C.COOK_TIME_TICKS:
                    row[HELD + i] = C.SOUP
                    row[pot_on + p] = 0
                    row[pot_tk + p] = C.POT_IDLE
                    reward_out[2 + i] += C.SOUP_PICKUP_SHAPED_REWARD
            elif held == C.ONION:
                if row[pot_tk + p] < 0 and row[pot_on + p] < C.ONIONS_PER_SOUP:
                    row[pot_on + p] += 1
                    row[HELD + i] = C.NOTHING
                    reward_out[2 + i] += C.ONION_IN_POT_SHAPED_REWARD
        elif kind == C.SERVING:
            if held == C.SOUP:
                row[HELD + i] = C.NOTHING
                reward_out[i] += C.SOUP_DELIVERY_REWARD

    # 2. Movement with collisions.
    old0 = row[CELL]
    old1 = row[CELL + 1]
    new0 = old0
    new1 = old1
    if a0 < C.STAY:
        row[DIR] = a0
        t = neighbour[old0, a0]
        if t >= 0 and terrain[t] == C.FLOOR:
            new0 = t
    if a1 < C.STAY:
        row[DIR + 1] = a1
        t = neighbour[old1, a1]
        if t >= 0 and terrain[t] == C.FLOOR:
            new1 = t
    if not (new0 == new1 or (new0 == old1 and new1 == old0)):
        row[CELL] = new0
        row[CELL + 1] = new1

    # 3. Environment effects.
    row[TIMESTEP] += 1
    for p in range(n_pots):
        tick = row[pot_tk + p]
        if tick < 0 and row[pot_on + p] == C.ONIONS_PER_SOUP:
            tick = 0
        if 0 <= tick < C.COOK_TIME_TICKS:
            tick += 1
        row[pot_tk + p] = tick


@numba.njit(cache=True, nogil=True)
def step_inplace(
    data: np.ndarray,
    actions: np.ndarray,
    terrain: np.ndarray,
    neighbour: np.ndarray,
    cell_counter: np.ndarray,
    cell_pot: np.ndarray,
    n_counters: int,
    n_pots: int,
    sparse_out: np.ndarray,
    shaped_out: np.ndarray,
) -> int:
    """Step every row of ``data`` (B, S) by ``actions`` (B, 2) in place.

    Writes ``sparse_out`` and ``shaped_out`` (B, 2). Returns -1, or the first game whose action is
    outside 0..5 (the batch is then left unchanged from that game on).
    """
    buf = np.zeros(4, dtype=np.int32)
    for b in range(data.shape[0]):
        a0 = actions[b, 0]
        a1 = actions[b, 1]
        if a0 < 0 or a0 >= C.NUM_ACTIONS or a1 < 0 or a1 >= C.NUM_ACTIONS:
            return b
        buf[:] = 0
        _step_one(data[b], a0, a1, terrain, neighbour, cell_counter, cell_pot, n_counters, n_pots, buf)
        sparse_out[b, 0] = buf[0]
        sparse_out[b, 1] = buf[1]
        shaped_out[b, 0] = buf[2]
        shaped_out[b, 1] = buf[3]
    return -1


@numba.njit(cache=True, nogil=True)
def rollout_inplace(
    data: np.ndarray,
    actions: np.ndarray,
    terrain: np.ndarray,
    neighbour: np.ndarray,
    cell_counter: np.ndarray,
    cell_pot: np.ndarray,
    n_counters: int,
    n_pots: int,
    sparse_sum: np.ndarray,
    shaped_sum: np.ndarray,
) -> int:
    """Play ``actions`` (B, T, 2) open-loop from ``data`` (B, S) in place, summing rewards (B, 2).

    Returns -1, or the first game holding an action outside 0..5.
    """
    buf = np.zeros(4, dtype=np.int32)
    for b in range(data.shape[0]):
        buf[:] = 0
        row = data[b]
        for t in range(actions.shape[1]):
            a0 = actions[b, t, 0]
            a1 = actions[b, t, 1]
            if a0 < 0 or a0 >= C.NUM_ACTIONS or a1 < 0 or a1 >= C.NUM_ACTIONS:
                return b
            _step_one(row, a0, a1, terrain, neighbour, cell_counter, cell_pot, n_counters, n_pots, buf)
        sparse_sum[b, 0] = buf[0]
        sparse_sum[b, 1] = buf[1]
        shaped_sum[b, 0] = buf[2]
        shaped_sum[b, 1] = buf[3]
    return -1


class InvalidActionError(ValueError):
    """An action index outside 0..5."""


def _raise_bad_action(actions: np.ndarray, game: int) -> None:
    raise InvalidActionError(
        f"game {game} has action {actions[game].tolist()}; actions are integers 0..{C.NUM_ACTIONS - 1}"
        f" ({', '.join(f'{i}={n}' for i, n in enumerate(C.ACTION_NAMES))})"
    )


def kernel_args(layout: Layout) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, int]:
    """The layout tables the kernels take, in their argument order."""
    spec = StateSpec.of(layout)
    return (layout.terrain, layout.neighbour, layout.cell_counter, layout.cell_pot, spec.num_counters, spec.num_pots)


def step(state: BatchState, actions: np.ndarray) -> StepResult:
    """One transition of every game. Pure: ``state`` is not changed.

    Args:
        state: B games.
        actions: ``(B, 2)`` integer joint actions (player 0, player 1), each in 0..5.

    Raises:
        InvalidActionError: for an action outside 0..5 or a wrongly shaped array.
    """
    actions = _as_actions(actions, (state.num_games, 2))
    data = state.data.copy()
    sparse = np.empty((state.num_games, 2), dtype=np.int32)
    shaped = np.empty((state.num_games, 2), dtype=np.int32)
    bad = step_inplace(data, actions, *kernel_args(state.layout), sparse, shaped)
    if bad >= 0:
        _raise_bad_action(actions, bad)
    return StepResult(BatchState(state.layout, data), sparse, shaped)


def rollout(state: BatchState, actions: np.ndarray) -> RolloutResult:
    """Play ``actions`` ``(B, T, 2)`` open-loop from each of the B games. Pure.

    This is the planner's engine: branch one state into k x k rows, then evaluate every pair of
    action sequences in this one call.
    """
    actions = _as_actions(actions, (state.num_games, -1, 2))
    data = state.data.copy()
    sparse = np.zeros((state.num_games, 2), dtype=np.int32)
    shaped = np.zeros((state.num_games, 2), dtype=np.int32)
    bad = rollout_inplace(data, actions, *kernel_args(state.layout), sparse, shaped)
    if bad >= 0:
        raise InvalidActionError(
            f"game {bad} has an action outside 0..{C.NUM_ACTIONS - 1} in its sequence {actions[bad].tolist()}"
        )
    return RolloutResult(BatchState(state.layout, data), sparse, shaped)


def _as_actions(actions: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(actions)
    if arr.dtype.kind not in "iu":
        if arr.dtype.kind == "f" and np.all(np.mod(arr, 1) == 0):
            arr = arr.astype(np.int64)
        else:
            raise InvalidActionError(f"actions must be integers 0..{C.NUM_ACTIONS - 1}, got dtype {arr.dtype}")
    if arr.ndim != len(shape) or any(want not in (-1, got) for want, got in zip(shape, arr.shape, strict=True)):
        raise InvalidActionError(f"actions must have shape {shape} (-1: any), got {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.int64)
