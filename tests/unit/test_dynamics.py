"""Exact rules of the 2019 dynamics on a tiny inline kitchen (see bnash/env/dynamics.py).

TINY, rows as y:      x: 01234
                         XPXXX    pot (1,0); counters (2,0) (3,0)
                         O1 2D    onions (0,1); dishes (4,1); players 0 at (1,1), 1 at (3,1)
                         XXSXX    serving (2,2)
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bnash.env import constants as C
from bnash.env.dynamics import InvalidActionError, rollout, step
from bnash.env.layouts import parse_grid
from bnash.env.state import BatchState, start_state, state_from_dict

TINY = parse_grid(("XPXXX", "O1 2D", "XXSXX"), name="tiny")
N, S, E, W, STAY, INTERACT = range(6)


def game(p0=((1, 1), N, None), p1=((3, 1), N, None), counters=None, pots=None) -> BatchState:
    players = [
        {"position": pos, "orientation": C.DIRECTION_DELTAS[d], "held_object": held} for pos, d, held in (p0, p1)
    ]
    return state_from_dict(TINY, {"players": players, "counters": counters or {}, "pots": pots or {}})


def act(state: BatchState, a0: int, a1: int = STAY):
    return step(state, np.array([[a0, a1]]))


def test_blocked_move_turns_without_moving_and_interact_takes_an_onion() -> None:
    s = act(game(), W).state
    assert s.to_dict()["players"][0]["position"] == (1, 1)
    assert s.player_dir[0, 0] == W
    r = act(s, INTERACT)
    assert r.state.held[0, 0] == C.ONION
    assert r.sparse_reward.tolist() == [[0, 0]] and r.shaped_reward.tolist() == [[0, 0]]


def test_potting_pays_the_potter_and_the_third_onion_starts_cooking_by_itself() -> None:
    s = game(p0=((1, 1), N, "onion"), pots={(1, 0): {"onions": 2, "cook_tick": -1}})
    r = act(s, INTERACT)
    assert r.shaped_reward.tolist() == [[C.ONION_IN_POT_SHAPED_REWARD, 0]]
    assert r.state.held[0, 0] == C.NOTHING
    assert r.state.pot_onions[0, 0] == 3
    assert r.state.pot_tick[0, 0] == 1  # begins at 0 and ticks once in the same step
    s = r.state
    for _ in range(C.COOK_TIME_TICKS - 1):
        s = act(s, STAY).state
    assert s.pot_tick[0, 0] == C.COOK_TIME_TICKS
    assert act(s, STAY).state.pot_tick[0, 0] == C.COOK_TIME_TICKS  # a ready soup stays ready


def test_full_or_cooking_pot_refuses_an_onion() -> None:
    s = game(p0=((1, 1), N, "onion"), pots={(1, 0): {"onions": 3, "cook_tick": 5}})
    r = act(s, INTERACT)
    assert r.state.held[0, 0] == C.ONION and r.shaped_reward.sum() == 0


def test_dish_pickup_is_useful_only_with_fewer_dishes_than_non_empty_pots_and_none_on_counters() -> None:
    cooking = {(1, 0): {"onions": 3, "cook_tick": 4}}
    useful = act(game(p1=((3, 1), E, None), pots=cooking), STAY, INTERACT)
    assert useful.state.held[0, 1] == C.DISH
    assert useful.shaped_reward.tolist() == [[0, C.USEFUL_DISH_PICKUP_SHAPED_REWARD]]
    other_has_dish = act(game(p0=((1, 1), N, "dish"), p1=((3, 1), E, None), pots=cooking), STAY, INTERACT)
    assert other_has_dish.shaped_reward.sum() == 0
    dish_on_counter = act(game(p1=((3, 1), E, None), pots=cooking, counters={(2, 0): "dish"}), STAY, INTERACT)
    assert dish_on_counter.shaped_reward.sum() == 0
    no_pot = act(game(p1=((3, 1), E, None)), STAY, INTERACT)
    assert no_pot.state.held[0, 1] == C.DISH and no_pot.shaped_reward.sum() == 0


def test_pots_are_counted_before_any_interact_of_the_step() -> None:
    # Player 0 takes the only soup while player 1 takes a dish: the pot still counts for player 1.
    ready = {(1, 0): {"onions": 3, "cook_tick": C.COOK_TIME_TICKS}}
    r = act(game(p0=((1, 1), N, "dish"), p1=((3, 1), E, None), pots=ready), INTERACT, INTERACT)
    assert r.state.held[0].tolist() == [C.SOUP, C.DISH]
    assert r.shaped_reward.tolist() == [[C.SOUP_PICKUP_SHAPED_REWARD, C.USEFUL_DISH_PICKUP_SHAPED_REWARD]]
    assert r.state.pot_onions[0, 0] == 0 and r.state.pot_tick[0, 0] == C.POT_IDLE


def test_dish_on_an_unready_pot_does_nothing() -> None:
    s = game(p0=((1, 1), N, "dish"), pots={(1, 0): {"onions": 3, "cook_tick": 19}})
    r = act(s, INTERACT)
    assert r.state.held[0, 0] == C.DISH and r.shaped_reward.sum() == 0


def test_delivery_credits_the_deliverer_only() -> None:
    s = game(p0=((3, 1), N, None), p1=((2, 1), S, "soup"))
    r = act(s, STAY, INTERACT)
    assert r.sparse_reward.tolist() == [[0, C.SOUP_DELIVERY_REWARD]]
    assert r.state.held[0, 1] == C.NOTHING


def test_counters_take_and_give_one_object() -> None:
    s = game(p0=((2, 1), N, "onion"))
    dropped = act(s, INTERACT).state
    assert dropped.to_dict()["counters"] == {(2, 0): "onion"} and dropped.held[0, 0] == C.NOTHING
    taken = act(dropped, INTERACT).state
    assert taken.to_dict()["counters"] == {} and taken.held[0, 0] == C.ONION
    full = game(p0=((2, 1), N, "dish"), counters={(2, 0): "onion"})
    assert act(full, INTERACT).state.equal_games(act(full, STAY).state).all()


def test_collisions_same_target_and_swaps_cancel_both_moves_but_turn_both() -> None:
    same_target = act(game(p0=((1, 1), N, None), p1=((3, 1), N, None)), E, W).state
    assert [p["position"] for p in same_target.to_dict()["players"]] == [(1, 1), (3, 1)]
    assert same_target.player_dir[0].tolist() == [E, W]
    swap = act(game(p0=((1, 1), N, None), p1=((2, 1), N, None)), E, W).state
    assert [p["position"] for p in swap.to_dict()["players"]] == [(1, 1), (2, 1)]
    follow = act(game(p0=((1, 1), N, None), p1=((2, 1), N, None)), E, E).state
    assert [p["position"] for p in follow.to_dict()["players"]] == [(2, 1), (3, 1)]
    into_standing = act(game(p0=((1, 1), N, None), p1=((2, 1), N, None)), E, STAY).state
    assert [p["position"] for p in into_standing.to_dict()["players"]] == [(1, 1), (2, 1)]


def test_step_is_pure_and_advances_time() -> None:
    s = start_state(TINY, 3)
    before = s.data.copy()
    r = step(s, np.array([[E, W], [S, N], [INTERACT, INTERACT]]))
    assert np.array_equal(s.data, before)
    assert r.state.timestep.tolist() == [1, 1, 1]


@pytest.mark.parametrize("bad", [[[6, 0]], [[0, -1]], [[1.5, 0]], [[0, 0, 0]], [0, 0]])
def test_actions_outside_0_to_5_raise(bad) -> None:
    with pytest.raises(InvalidActionError):
        step(start_state(TINY), np.array(bad))


def test_rollout_rejects_a_bad_action_inside_a_sequence() -> None:
    with pytest.raises(InvalidActionError, match="game 1"):
        rollout(start_state(TINY, 2), np.array([[[0, 0], [1, 1]], [[0, 0], [0, 9]]]))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 5), st.integers(0, 5)), min_size=1, max_size=30), st.integers(1, 6))
def test_branch_and_rollout_equal_step_by_step_play(seq, branches) -> None:
    s = game(p0=((1, 1), W, None), p1=((3, 1), E, None), pots={(1, 0): {"onions": 2, "cook_tick": -1}})
    actions = np.array(seq)
    expected, sparse, shaped = s, np.zeros((1, 2), int), np.zeros((1, 2), int)
    for a in actions:
        r = step(expected, a[None])
        expected, sparse, shaped = r.state, sparse + r.sparse_reward, shaped + r.shaped_reward
    out = rollout(s.branch(branches), np.repeat(actions[None], branches, axis=0))
    assert out.state.equal_games(BatchState(TINY, np.repeat(expected.data, branches, axis=0))).all()
    assert (out.sparse_return == sparse).all() and (out.shaped_return == shaped).all()
