"""Named constants of the 2019 Overcooked dynamics (Carroll et al. 2019, ``old_dynamics=True``).

Every magic number of the simulator lives here, with what it means. The numbers match the
reference implementation (``overcooked==0.2.1``, ``OvercookedGridworld`` with old dynamics).
"""

from __future__ import annotations

from typing import Final

# --- Actions, in the reference's index order (``Action.ALL_ACTIONS``). ---
NORTH: Final = 0
SOUTH: Final = 1
EAST: Final = 2
WEST: Final = 3
STAY: Final = 4  # the "noop"
INTERACT: Final = 5
NUM_ACTIONS: Final = 6
ACTION_NAMES: Final = ("north", "south", "east", "west", "stay", "interact")

# Directions share the first four action indices: a move turns the player toward it.
NUM_DIRECTIONS: Final = 4
DIRECTION_DELTAS: Final = ((0, -1), (0, 1), (1, 0), (-1, 0))  # (dx, dy); rows are y, columns x

# --- Terrain codes. The symbol table of a layout grid is in ``layouts.py``. ---
FLOOR: Final = 0
COUNTER: Final = 1
POT: Final = 2
ONION_DISPENSER: Final = 3
DISH_DISPENSER: Final = 4
SERVING: Final = 5
NUM_TERRAIN: Final = 6

# --- Objects held by a player or lying on a counter. ---
NOTHING: Final = 0
ONION: Final = 1
DISH: Final = 2
# A soup outside a pot is always a finished 3-onion soup: a soup leaves its pot only when ready.
SOUP: Final = 3
NUM_OBJECTS: Final = 4
OBJECT_NAMES: Final = ("nothing", "onion", "dish", "soup")

# --- Pots. ---
ONIONS_PER_SOUP: Final = 3  # old dynamics: cooking starts by itself at the third onion
COOK_TIME_TICKS: Final = 20  # a soup is ready once its cook tick reaches this
POT_IDLE: Final = -1  # cook tick of a pot that is not cooking (the reference's ``_cooking_tick``)

# --- Rewards. ---
SOUP_DELIVERY_REWARD: Final = 20  # sparse, credited to the delivering agent
ONION_IN_POT_SHAPED_REWARD: Final = 3
USEFUL_DISH_PICKUP_SHAPED_REWARD: Final = 3
SOUP_PICKUP_SHAPED_REWARD: Final = 5

# --- Episodes. ---
DEFAULT_HORIZON_STEPS: Final = 400
URGENCY_STEPS: Final = 40  # the encoding's urgency plane lights up in the last 40 steps

NUM_PLAYERS: Final = 2
