"""Differential test against the reference implementation, overcooked==0.2.1 with old dynamics.

Noisy greedy rollouts (a cook that follows shortest paths, with random actions biased toward
INTERACT mixed in) make every rule fire; states, sparse and shaped rewards must agree per agent at
every step, and the lossless encoding must equal the reference's without its tomato planes.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from bnash.env import constants as C
from bnash.env.dynamics import step
from bnash.env.greedy_cook import noisy_greedy_actions
from bnash.env.layouts import STUDY_LAYOUTS, load_layout
from bnash.env.observations.lossless_grid import REFERENCE_CHANNELS, LosslessGrid
from bnash.env.reference import from_reference, reference_actions, reference_lossless, reference_mdp, to_reference
from bnash.env.state import start_state

STEPS_PER_LAYOUT = 10_000
ENCODING_CHECK_EVERY = 25


@pytest.mark.slow
@pytest.mark.parametrize("layout_name", STUDY_LAYOUTS)
def test_simulator_matches_reference_step_by_step(layout_name: str) -> None:
    layout = load_layout(layout_name)
    mdp = reference_mdp(layout)
    ref_actions = reference_actions()
    encoder = LosslessGrid(layout)
    rng = np.random.default_rng(sum(map(ord, layout_name)))
    events: Counter[str] = Counter()
    for t in range(STEPS_PER_LAYOUT):
        if t % C.DEFAULT_HORIZON_STEPS == 0:
            ours = start_state(layout)
            theirs = to_reference(ours)
        actions = noisy_greedy_actions(ours, rng, noise=0.35)
        result = step(ours, actions)
        theirs, info = mdp.get_state_transition(theirs, [ref_actions[a] for a in actions[0]])
        expected = from_reference(layout, theirs)
        assert result.state.equal_games(expected).all(), (
            f"{layout_name} step {t}, actions {actions[0].tolist()}:\n"
            f" from {ours.to_dict()}\n bnash {result.state.to_dict()}\n reference {expected.to_dict()}"
        )
        assert result.sparse_reward[0].tolist() == info["sparse_reward_by_agent"], f"{layout_name} step {t}"
        assert result.shaped_reward[0].tolist() == info["shaped_reward_by_agent"], f"{layout_name} step {t}"
        if t % ENCODING_CHECK_EVERY == 0:
            ref_grid = reference_lossless(mdp, theirs)[..., list(REFERENCE_CHANNELS)].transpose(0, 3, 2, 1)
            assert np.array_equal(encoder.encode(result.state)[0], ref_grid), f"{layout_name} step {t} encoding"
        _count_events(events, ours, result, actions[0])
        ours = result.state
    # Every rule fired: the rollouts are only a proof if they reach every branch of the rules.
    expected_events = ["delivery", "soup_pickup", "potting", "useful_dish", "useless_dish", "counter_drop",
                       "counter_pickup", "blocked_turn"]
    if _players_share_floor(layout):  # in asymmetric_advantages and forced_coordination they cannot meet
        expected_events.append("collision")
    for event in expected_events:
        assert events[event] > 0, f"{layout_name}: no {event} in {STEPS_PER_LAYOUT} steps ({dict(events)})"


def _players_share_floor(layout) -> bool:
    seen, frontier = {int(layout.start_cells[0])}, [int(layout.start_cells[0])]
    while frontier:
        cell = frontier.pop()
        for n in layout.neighbour[cell]:
            if n >= 0 and layout.terrain[n] == C.FLOOR and int(n) not in seen:
                seen.add(int(n))
                frontier.append(int(n))
    return int(layout.start_cells[1]) in seen


def _count_events(events: Counter[str], before, result, actions) -> None:
    after = result.state
    events["delivery"] += int((result.sparse_reward > 0).sum())
    events["soup_pickup"] += int((result.shaped_reward == C.SOUP_PICKUP_SHAPED_REWARD).sum())
    events["potting"] += int((after.pot_onions > before.pot_onions).sum())
    for i in range(2):
        took_dish = before.held[0, i] == C.NOTHING and after.held[0, i] == C.DISH and actions[i] == C.INTERACT
        on_counters_before = (before.counter_objects[0] == C.DISH).sum()
        from_dispenser = took_dish and (after.counter_objects[0] == C.DISH).sum() == on_counters_before
        if from_dispenser:
            events["useful_dish" if result.shaped_reward[0, i] > 0 else "useless_dish"] += 1
    placed = (before.counter_objects[0] == C.NOTHING) & (after.counter_objects[0] != C.NOTHING)
    removed = (before.counter_objects[0] != C.NOTHING) & (after.counter_objects[0] == C.NOTHING)
    events["counter_drop"] += int(placed.sum())
    events["counter_pickup"] += int(removed.sum())
    layout = before.layout
    both_move = all(a < C.STAY for a in actions)
    stayed = (before.player_cell[0] == after.player_cell[0]).all()
    if both_move and stayed:
        targets = [layout.neighbour[before.player_cell[0, i], actions[i]] for i in range(2)]
        if all(t >= 0 and layout.terrain[t] == C.FLOOR for t in targets):
            events["collision"] += 1
    for i in range(2):
        if actions[i] < C.STAY and before.player_cell[0, i] == after.player_cell[0, i]:
            events["blocked_turn"] += 1


@pytest.mark.parametrize("package", ["overcooked", "overcooked_ai_py"])
def test_the_bridge_works_with_each_installed_reference_package(package: str) -> None:
    pytest.importorskip(f"{package}.mdp.overcooked_mdp")
    layout = load_layout("cramped_room")
    rng = np.random.default_rng(1)
    mdp, actions = reference_mdp(layout, package), reference_actions(package)
    ours = start_state(layout)
    theirs = to_reference(ours, package=package)
    for _ in range(200):
        joint = noisy_greedy_actions(ours, rng, noise=0.3)
        ours = step(ours, joint).state
        theirs, _ = mdp.get_state_transition(theirs, [actions[a] for a in joint[0]])
        assert from_reference(layout, theirs).equal_games(ours).all()
    assert type(theirs).__module__.startswith(package)
