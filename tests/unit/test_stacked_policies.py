"""Several policies in one pass (bnash.policies.stacked): the same distributions and values as each
policy's own, a row's output independent of the other rows, and the policies it cannot stack asked
on their own."""

from __future__ import annotations

import numpy as np
import pytest

from bnash.env import constants as C
from bnash.env.dynamics import step
from bnash.env.greedy_cook import noisy_greedy_actions
from bnash.env.layouts import load_layout
from bnash.env.state import BatchState, start_state
from bnash.policies.base import NoopPartner, Policy, StayPolicy, actions_from_uniforms
from bnash.policies.registry import resolve_policy
from bnash.policies.stacked import StackedPolicies

LAYOUT = "cramped_room"


def played_states(num_games: int, steps: int = 30, seed: int = 0) -> BatchState:
    rng = np.random.default_rng(seed)
    state = start_state(load_layout(LAYOUT), num_games)
    for _ in range(steps):
        state = step(state, noisy_greedy_actions(state, rng, noise=0.5)).state
    return state


@pytest.fixture(scope="module")
def policies() -> list[Policy]:
    """The paper's types' four models (two share PPO_SP's weights), and two it cannot stack: the
    clone (it plays with the 2019 unstuck rule) and STAY."""
    return [resolve_policy("ppo_sp", LAYOUT), resolve_policy("ppo_sp", LAYOUT), resolve_policy("ppo_noop0.75", LAYOUT),
            NoopPartner(resolve_policy("ppo_sp", LAYOUT), 0.75), resolve_policy("bc", LAYOUT), StayPolicy()]


def test_stacked_distributions_and_values_are_each_policys_own(policies: list[Policy]) -> None:
    stack = StackedPolicies(policies)
    states = [played_states(n, seed=n) for n in (3, 9, 20, 1, 12, 5)]
    requests = [(i, states[i], i % 2) for i in range(len(policies))]
    for i, probs in enumerate(stack.action_probs(requests)):
        own = policies[i].action_probs(states[i], i % 2)
        assert probs.shape == own.shape
        np.testing.assert_allclose(probs, own, rtol=0, atol=1e-6)
    for i in (4, 5):  # not a bare network: asked on its own, so exactly its own
        np.testing.assert_array_equal(stack.action_probs([(i, states[i], 0)])[0], policies[i].action_probs(states[i], 0))
    critics = [0, 2]
    values = stack.values([(i, states[i], 1) for i in critics])
    for i, value in zip(critics, values, strict=True):
        np.testing.assert_allclose(value, policies[i].value(states[i], 1), rtol=1e-6, atol=1e-5)  # type: ignore[attr-defined]


def test_a_rows_output_does_not_depend_on_the_other_rows(policies: list[Policy]) -> None:
    """What makes a game's plan independent of its batch: the same row, alone or among others, in
    blocks of every length and with other policies asked or not, gives the same numbers bit for bit."""
    stack = StackedPolicies(policies[:4], critics=[0, 2])
    many = played_states(40, seed=3)
    alone = [stack.action_probs([(i, many.select(np.arange(1)), 0)])[0][0] for i in range(4)]
    alone_value = stack.values([(0, many.select(np.arange(1)), 0)])[0][0]
    for rows in (2, 5, 7, 8, 13, 40):
        block = many.select(np.arange(rows))
        other = played_states(rows + 3, seed=rows)
        got = stack.action_probs([(0, block, 0), (1, other, 1), (2, block, 0), (3, other, 0)])
        np.testing.assert_array_equal(got[0][0], alone[0])
        np.testing.assert_array_equal(got[2][0], alone[2])
        assert stack.values([(2, other, 0), (0, block, 0)])[1][0] == alone_value
        pair = stack.action_probs([(3, other, 1), (2, block, 0)])  # a pass of two of the four slots
        np.testing.assert_array_equal(pair[1][0], alone[2])


def test_draw_is_the_inverse_cdf_draw_of_the_stacked_distributions(policies: list[Policy]) -> None:
    stack = StackedPolicies(policies)
    rng = np.random.default_rng(5)
    states = [played_states(n, seed=n) for n in (6, 11, 4, 9, 7, 2)]
    requests = [(i, states[i], 1) for i in range(len(policies))]
    uniforms = [rng.random(s.num_games) for s in states]
    drawn = stack.draw(requests, uniforms)
    for r, probs in enumerate(stack.action_probs(requests)):
        np.testing.assert_array_equal(drawn[r], actions_from_uniforms(probs, uniforms[r]))
    assert all((a == C.STAY).all() for a in drawn[5:])


def test_a_policy_asked_twice_in_one_call_is_refused(policies: list[Policy]) -> None:
    stack = StackedPolicies(policies[:2])
    state = played_states(3)
    with pytest.raises(ValueError, match="asked twice"):
        stack.action_probs([(0, state, 0), (0, state, 1)])
