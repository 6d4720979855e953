"""The 2019 unstuck rule on hand-built histories: who is stuck, what is removed, reset, loading."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import torch

from bnash.env import constants as C
from bnash.env.layouts import load_layout
from bnash.env.observations.compact_features import num_features
from bnash.env.state import CELL, DIR, BatchState, start_state
from bnash.policies.artifact import EncodingSpec, TorchPolicy, save_policy
from bnash.policies.base import Policy
from bnash.policies.nets import NetSpec, PolicyNet
from bnash.policies.unstuck import UnstuckPolicy, load_human_model

LAYOUT = load_layout("cramped_room")
SEAT = 0
BASE = np.array([0.1, 0.1, 0.1, 0.1, 0.5, 0.1])  # the distribution the rule edits in most tests


class FixedPolicy(Policy):
    """The same distribution in every game; tests set ``probs`` to steer what act() samples."""

    name = "fixed"

    def __init__(self, probs: np.ndarray) -> None:
        self.probs = np.asarray(probs, dtype=np.float64)
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def action_probs(self, state: BatchState, seat: int) -> np.ndarray:
        return np.tile(self.probs, (state.num_games, 1))


def onehot(action: int) -> np.ndarray:
    probs = np.zeros(C.NUM_ACTIONS)
    probs[action] = 1.0
    return probs


def two_games() -> BatchState:
    return start_state(LAYOUT, 2)


def moved(state: BatchState, game: int, cell: int | None = None, direction: int | None = None) -> BatchState:
    """``state`` with the seat-0 player of ``game`` on another cell or facing another way."""
    data = state.data.copy()
    if cell is not None:
        data[game, CELL + SEAT] = cell
    if direction is not None:
        data[game, DIR + SEAT] = direction
    return BatchState(state.layout, data)


def play(policy: UnstuckPolicy, states: list[BatchState], actions: list[int]) -> None:
    """Record one step per state, the base forced to play ``actions[t]`` (one-hot, never stuck yet)."""
    rng = np.random.default_rng(0)
    for state, action in zip(states, actions, strict=True):
        policy.base.probs = onehot(action)  # type: ignore[attr-defined]
        assert (policy.act(state, SEAT, rng) == action).all()


def test_a_player_that_has_not_moved_for_3_steps_loses_the_repeated_action() -> None:
    policy = UnstuckPolicy(FixedPolicy(BASE), window=3)
    state = two_games()
    other_cell = LAYOUT.cell(2, 2)  # floor next to player 0's start (1, 2)
    # Game 0 stands still for 3 steps; game 1 walks to another cell before the third step.
    history = [state, state, moved(state, 1, cell=other_cell)]
    play(policy, history, [C.STAY, C.STAY, C.STAY])
    policy.base.probs = BASE  # type: ignore[attr-defined]
    now = moved(state, 1, cell=other_cell)
    probs = policy.unstuck_probs(now, SEAT)
    expected = np.array([0.2, 0.2, 0.2, 0.2, 0.0, 0.2])  # STAY zeroed, the rest renormalised
    assert np.allclose(probs[0], expected)
    assert np.allclose(probs[1], BASE)  # the player that moved keeps the base distribution
    assert policy.is_stuck(now, SEAT).tolist() == [True, False]
    assert np.allclose(policy.action_probs(now, SEAT), BASE)  # action_probs stays the base's, pure
    draws = [int(copy.deepcopy(policy).act(now, SEAT, np.random.default_rng(i))[0]) for i in range(100)]
    assert C.STAY not in draws and len(set(draws)) == 5  # act samples from the edited distribution


def test_an_orientation_change_counts_as_moving() -> None:
    policy = UnstuckPolicy(FixedPolicy(BASE), window=3)
    state = two_games()
    play(policy, [state, state, moved(state, 1, direction=C.EAST)], [C.INTERACT] * 3)
    policy.base.probs = BASE  # type: ignore[attr-defined]
    now = moved(state, 1, direction=C.EAST)
    probs = policy.unstuck_probs(now, SEAT)
    assert probs[0, C.INTERACT] == 0.0 and np.isclose(probs[0].sum(), 1.0)
    assert np.allclose(probs[1], BASE)


def test_the_current_state_must_also_match_the_history() -> None:
    # Three identical recorded steps, but the third action moved the player: not stuck.
    policy = UnstuckPolicy(FixedPolicy(BASE), window=3)
    state = two_games()
    play(policy, [state] * 3, [C.EAST] * 3)
    policy.base.probs = BASE  # type: ignore[attr-defined]
    now = moved(state, 0, cell=LAYOUT.cell(2, 2), direction=C.EAST)
    assert policy.is_stuck(now, SEAT).tolist() == [False, True]  # game 1 did not move
    assert np.allclose(policy.unstuck_probs(now, SEAT)[0], BASE)


def test_fewer_than_window_steps_are_never_stuck() -> None:
    policy = UnstuckPolicy(FixedPolicy(BASE), window=3)
    state = two_games()
    play(policy, [state, state], [C.STAY, C.STAY])
    policy.base.probs = BASE  # type: ignore[attr-defined]
    assert np.allclose(policy.unstuck_probs(state, SEAT), BASE)


def test_every_action_taken_while_stuck_is_removed_as_in_the_2019_code() -> None:
    policy = UnstuckPolicy(FixedPolicy(BASE), window=3)
    state = two_games()
    play(policy, [state] * 3, [C.STAY, C.INTERACT, C.STAY])
    policy.base.probs = BASE  # type: ignore[attr-defined]
    probs = policy.unstuck_probs(state, SEAT)
    assert np.allclose(probs[0], [0.25, 0.25, 0.25, 0.25, 0.0, 0.0])


def test_a_greedy_base_with_its_only_action_removed_plays_the_rest_uniformly() -> None:
    policy = UnstuckPolicy(FixedPolicy(onehot(C.STAY)), window=3)
    state = two_games()
    play(policy, [state] * 3, [C.STAY] * 3)
    probs = policy.unstuck_probs(state, SEAT)
    assert np.allclose(probs, np.where(np.arange(6) == C.STAY, 0.0, 0.2))


def test_reset_clears_the_history_and_resets_the_base() -> None:
    base = FixedPolicy(BASE)
    policy = UnstuckPolicy(base, window=3)
    state = two_games()
    play(policy, [state] * 3, [C.STAY] * 3)
    base.probs = BASE
    assert policy.is_stuck(state, SEAT).all()
    policy.reset()
    assert base.resets == 1
    assert not policy.is_stuck(state, SEAT).any()
    assert np.allclose(policy.unstuck_probs(state, SEAT), BASE)


def test_seats_keep_separate_histories_and_batch_size_is_checked() -> None:
    policy = UnstuckPolicy(FixedPolicy(BASE), window=3)
    state = two_games()
    play(policy, [state] * 3, [C.STAY] * 3)
    policy.base.probs = BASE  # type: ignore[attr-defined]
    assert policy.is_stuck(state, 0).all() and not policy.is_stuck(state, 1).any()
    with pytest.raises(ValueError, match="call reset"):
        policy.unstuck_probs(start_state(LAYOUT, 3), 0)
    with pytest.raises(ValueError, match="window must be >= 1"):
        UnstuckPolicy(FixedPolicy(BASE), window=0)


@pytest.mark.parametrize(("kind", "metadata", "unstuck", "wrapped"), [
    ("bc", {"unstuck": True}, None, True),
    ("h_proxy", {"unstuck": False}, None, False),
    ("bc", {"unstuck": False}, True, True),
    ("h_proxy", {"unstuck": True}, False, False),
    ("bc", {}, None, True),  # a human model without the flag plays as in 2019
    ("ppo_sp", {}, None, False),
])
def test_load_human_model_follows_the_file_unless_told(tmp_path: Path, kind: str, metadata: dict, unstuck: bool | None,
                                                       wrapped: bool) -> None:
    torch.manual_seed(0)
    net = PolicyNet(NetSpec("features", (num_features(LAYOUT),), hidden=(8,)))
    path = save_policy(tmp_path / "h.pt", net, EncodingSpec("features", "cramped_room"), name=kind, kind=kind, metadata=metadata)
    policy = load_human_model(path, unstuck=unstuck)
    assert isinstance(policy, UnstuckPolicy) == wrapped
    inner = policy.base if isinstance(policy, UnstuckPolicy) else policy
    assert isinstance(inner, TorchPolicy) and policy.layout_name == "cramped_room" and policy.name == kind
    state = start_state(LAYOUT, 4)
    assert np.allclose(policy.action_probs(state, 1), inner.action_probs(state, 1))
