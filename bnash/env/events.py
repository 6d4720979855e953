"""What each player did in one step of a batch: the events a biased partner is rewarded for.

Hidden-utility self-play (Yu et al., ICLR 2023) trains partners with different habits by adding a
reward on chosen events. bnash reads the events of a step from the held objects before and after
it, and from the rewards the step credited to each player (REFERENCE §1: one interact per player
and step, resolved on the tile the player faces):

========================== ==============================================================
event                      the player ...
========================== ==============================================================
``onion_pickup``           took an onion from a dispenser (empty hands -> onion, facing it)
``dish_pickup``            took a dish from a dispenser (empty hands -> dish, facing it)
``potting``                put an onion into a pot (held onion -> nothing, with the shaped
                           reward of an onion in a pot)
``soup_pickup``            took a soup from a pot (held dish -> soup)
``serving``                delivered a soup (held soup -> nothing, with a sparse reward)
========================== ==============================================================

Events at a pot (``potting``, ``soup_pickup``) can be restricted to one pot, the one the player
faces, for a partner that favours one pot over the other. Pickups count at dispensers only: a
pickup from a counter would pay a bias for juggling one object between hands and counter.
"""

from __future__ import annotations

import numpy as np

from bnash.env import constants as C
from bnash.env.layouts import Layout

EVENTS = ("onion_pickup", "dish_pickup", "potting", "soup_pickup", "serving")  # the column order of events()
POT_EVENTS = ("potting", "soup_pickup")  # events that happen at a pot


def events(layout: Layout, held_before: np.ndarray, held_after: np.ndarray, cell: np.ndarray, direction: np.ndarray,
           sparse: np.ndarray, shaped: np.ndarray, pot: int | None = None) -> np.ndarray:
    """The events of one step, per game and player.

    Args:
        layout: the kitchen.
        held_before, held_after: ``(B, 2)`` object codes held before and after the step.
        cell, direction: ``(B, 2)`` each player's cell and facing direction after the step (an
            interact neither moves nor turns the player, so this is the tile it acted on).
        sparse, shaped: ``(B, 2)`` the sparse and shaped rewards the step credited to each player.
        pot: count the pot events only at this pot (``Layout.pot_cells`` order); None: at any pot.

    Returns:
        ``(B, 2, len(EVENTS))`` float32 counts (0 or 1), columns in :data:`EVENTS` order.
    """
    out = np.zeros((*held_before.shape, len(EVENTS)), dtype=np.float32)
    empty_before = held_before == C.NOTHING
    faced = layout.neighbour[cell, direction]
    faced_terrain = np.where(faced >= 0, layout.terrain[np.maximum(faced, 0)], C.FLOOR)
    out[..., 0] = empty_before & (held_after == C.ONION) & (faced_terrain == C.ONION_DISPENSER)
    out[..., 1] = empty_before & (held_after == C.DISH) & (faced_terrain == C.DISH_DISPENSER)
    out[..., 2] = (held_before == C.ONION) & (held_after == C.NOTHING) & (shaped >= C.ONION_IN_POT_SHAPED_REWARD)
    out[..., 3] = (held_before == C.DISH) & (held_after == C.SOUP)
    out[..., 4] = (held_before == C.SOUP) & (held_after == C.NOTHING) & (sparse > 0)
    if pot is not None:
        at_pot = (faced >= 0) & (layout.cell_pot[np.maximum(faced, 0)] == pot)
        for name in POT_EVENTS:
            out[..., EVENTS.index(name)] *= at_pot
    return out
