"""A noisy greedy cook: a scripted policy that walks the soup pipeline by shortest paths.

It exists to exercise the dynamics: random actions alone almost never deliver a soup, so the
differential test and the benchmarks mix this cook's actions with random ones to make every rule
fire (potting, cooking, dish and soup pickups, delivery, counters, collisions). It also serves as
a cheap, competent partner in tests. It reads the packed state directly; nothing here is learned.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from bnash.env import constants as C
from bnash.env.layouts import Layout
from bnash.env.state import BatchState


def distance_to(layout: Layout, targets: np.ndarray) -> np.ndarray:
    """``(num_cells,)`` steps from each floor cell to the nearest floor cell next to a target tile.

    Unreachable cells get a large number.
    """
    far = 10 * layout.num_cells
    dist = np.full(layout.num_cells, far, dtype=np.int64)
    queue: deque[int] = deque()
    for t in targets:
        for n in layout.neighbour[t]:
            if n >= 0 and layout.terrain[n] == C.FLOOR and dist[n] == far:
                dist[n] = 0
                queue.append(int(n))
    while queue:
        cell = queue.popleft()
        for n in layout.neighbour[cell]:
            if n >= 0 and layout.terrain[n] == C.FLOOR and dist[n] == far:
                dist[n] = dist[cell] + 1
                queue.append(int(n))
    return dist


def _targets(state: BatchState, game: int, player: int) -> np.ndarray:
    lay = state.layout
    held = state.held[game, player]
    ticks, onions = state.pot_tick[game], state.pot_onions[game]
    if held == C.SOUP:
        return lay.cells_of(C.SERVING)
    if held == C.ONION:
        open_pots = lay.pot_cells[(ticks < 0) & (onions < C.ONIONS_PER_SOUP)]
        return open_pots if open_pots.size else _free_counters(state, game)
    if held == C.DISH:
        busy_pots = lay.pot_cells[ticks >= 0]
        return busy_pots if busy_pots.size else _free_counters(state, game)
    other_has_dish = state.held[game, 1 - player] == C.DISH
    if (ticks >= 0).any() and not other_has_dish:
        return lay.cells_of(C.DISH_DISPENSER)
    return lay.cells_of(C.ONION_DISPENSER)


def _free_counters(state: BatchState, game: int) -> np.ndarray:
    cells = state.layout.counter_cells[state.counter_objects[game] == C.NOTHING]
    return cells if cells.size else state.layout.counter_cells


def greedy_action(state: BatchState, game: int, player: int) -> int:
    """The cook's next action for one player: step along a shortest path, face, interact."""
    lay = state.layout
    targets = _targets(state, game, player)
    cell, facing = int(state.player_cell[game, player]), int(state.player_dir[game, player])
    dist = distance_to(lay, targets)
    if dist[cell] >= lay.num_cells:
        # The goal is out of reach (forced_coordination's divider): hand over through a counter.
        on_counter = lay.counter_cells[state.counter_objects[game] != C.NOTHING]
        targets = _free_counters(state, game) if state.held[game, player] != C.NOTHING else on_counter
        dist = distance_to(lay, targets)
    target_set = {int(t) for t in targets}
    for d in range(C.NUM_DIRECTIONS):
        if int(lay.neighbour[cell, d]) in target_set:
            # A move toward a non-floor tile only turns the player.
            return C.INTERACT if d == facing else d
    best = min(range(C.NUM_DIRECTIONS), key=lambda d: dist[lay.neighbour[cell, d]] if lay.neighbour[cell, d] >= 0 else 1 << 30)
    return best


def noisy_greedy_actions(state: BatchState, rng: np.random.Generator, noise: float = 0.3) -> np.ndarray:
    """``(B, 2)`` joint actions: the greedy cook's, replaced with probability ``noise`` by a random
    action drawn with INTERACT twice as likely as any other."""
    random_probs = np.array([1, 1, 1, 1, 1, 2], dtype=np.float64)
    random_probs /= random_probs.sum()
    actions = np.empty((state.num_games, 2), dtype=np.int64)
    for g in range(state.num_games):
        for p in range(2):
            if rng.random() < noise:
                actions[g, p] = rng.choice(C.NUM_ACTIONS, p=random_probs)
            else:
                actions[g, p] = greedy_action(state, g, p)
    return actions
