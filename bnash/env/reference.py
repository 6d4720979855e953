"""Bridge to the reference implementation (a dev-only dependency).

Used by the differential tests and the speed benchmarks: it converts bnash states to the
reference's ``OvercookedState`` and back, and builds the reference MDP with the 2019 dynamics.

Two packages provide the reference's classes under the same names: ``overcooked`` (0.2.1, the
maintained fork bnash's tests pin, imported as ``overcooked``) and HumanCompatibleAI's own
``overcooked_ai`` (imported as ``overcooked_ai_py``). The bridge uses whichever is installed,
``overcooked`` first; ``package=`` names one explicitly.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bnash.env import constants as C
from bnash.env.layouts import Layout
from bnash.env.state import BatchState, state_from_dict

#: bnash layout name -> the reference's layout file with the same grid and onion-only orders.
REFERENCE_LAYOUT_NAMES = {
    "cramped_room": "cramped_room",
    "asymmetric_advantages": "asymmetric_advantages",
    "coordination_ring": "coordination_ring",
    "forced_coordination": "forced_coordination",
    # The reference's own "counter_circuit" has tomatoes; the 2019 one is its random3.
    "counter_circuit": "random3",
}

#: The packages that provide the reference, by import name, in the order they are tried.
REFERENCE_PACKAGES = ("overcooked", "overcooked_ai_py")


def _overcooked(package: str | None = None) -> Any:
    """``(overcooked_mdp, actions)`` modules of ``package``, or of the first installed one."""
    import importlib

    if package is not None and package not in REFERENCE_PACKAGES:
        raise ValueError(f"package must be one of {list(REFERENCE_PACKAGES)}, got {package!r}")
    for name in [package] if package else REFERENCE_PACKAGES:
        try:
            return (importlib.import_module(f"{name}.mdp.overcooked_mdp"), importlib.import_module(f"{name}.mdp.actions"))
        except ImportError:
            continue
    raise ImportError(
        f"no reference implementation installed ({' or '.join(REFERENCE_PACKAGES)}); it is a dev dependency:"
        " pip install -e '.[dev]'"
    )


def reference_mdp(layout: Layout, package: str | None = None) -> Any:
    """The reference ``OvercookedGridworld`` for a 2019 layout, with ``old_dynamics=True``."""
    mdp_module, _ = _overcooked(package)
    return mdp_module.OvercookedGridworld.from_layout_name(REFERENCE_LAYOUT_NAMES[layout.name], old_dynamics=True)


def reference_actions(package: str | None = None) -> list[Any]:
    """The reference's actions in bnash index order."""
    _, ref_actions = _overcooked(package)
    return list(ref_actions.Action.ALL_ACTIONS)


def to_reference(state: BatchState, game: int = 0, package: str | None = None) -> Any:
    """Game ``game`` of a bnash state as a reference ``OvercookedState`` of ``package``."""
    mdp_module, _ = _overcooked(package)
    d = state.to_dict(game)
    players = []
    for p in d["players"]:
        held = _ref_object(mdp_module, p["held_object"], p["position"])
        players.append(mdp_module.PlayerState(p["position"], p["orientation"], held))
    objects = {}
    for pos, name in d["counters"].items():
        objects[pos] = _ref_object(mdp_module, name, pos)
    for pos, pot in d["pots"].items():
        soup = mdp_module.SoupState.get_soup(pos, num_onions=pot["onions"], cooking_tick=pot["cook_tick"])
        objects[pos] = soup
    ref_state = mdp_module.OvercookedState(players, objects, timestep=d["timestep"])
    ref_state._all_orders = [mdp_module.Recipe(["onion"] * 3)]
    return ref_state


def _ref_object(mdp_module: Any, name: str | None, pos: tuple[int, int]) -> Any:
    if name is None:
        return None
    if name == "soup":
        return mdp_module.SoupState.get_soup(pos, num_onions=C.ONIONS_PER_SOUP, finished=True)
    return mdp_module.ObjectState(name, pos)


def from_reference(layout: Layout, ref_state: Any) -> BatchState:
    """A reference ``OvercookedState`` as a one-game bnash state."""
    pot_cells = {layout.xy(c) for c in layout.pot_cells}
    game: dict[str, Any] = {"players": [], "counters": {}, "pots": {}, "timestep": ref_state.timestep}
    for p in ref_state.players:
        held = p.held_object.name if p.held_object is not None else None
        game["players"].append({"position": p.position, "orientation": p.orientation, "held_object": held})
    for pos, obj in ref_state.objects.items():
        if pos in pot_cells and obj.name == "soup":
            game["pots"][pos] = {"onions": len(obj.ingredients), "cook_tick": obj._cooking_tick}
        else:
            game["counters"][pos] = obj.name
    return state_from_dict(layout, game)


def reference_lossless(mdp: Any, ref_state: Any, horizon: int = C.DEFAULT_HORIZON_STEPS) -> np.ndarray:
    """The reference's lossless encoding, both players: ``(2, width, height, 26)``."""
    return np.stack(mdp.lossless_state_encoding(ref_state, horizon=horizon))
