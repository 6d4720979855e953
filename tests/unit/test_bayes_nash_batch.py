"""The batched Bayes-Nash decision: each game's plan independent of its batch, the same parts and
distributions as the per-game decision, the agent's per-game streams, and games out of step."""

from __future__ import annotations

import copy
import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bnash.bayes_nash import planner
from bnash.bayes_nash.agent import BayesNashAgent, BayesNashSettings, act_together
from bnash.bayes_nash.game import pareto_optimal, pure_nash_equilibria
from bnash.bayes_nash.planner import (
    PlanSettings,
    decide,
    decide_batch,
    game_stats,
    game_stats_batch,
    leaf_values,
    leaf_values_batch,
    payoff_matrices,
    payoff_matrices_batch,
    pick_uniform,
    pure_choices_batch,
    sample_joint_sequences,
    sample_joint_sequences_batch,
    systematic_types,
    systematic_types_batch,
)
from bnash.bayes_nash.type_set import WITHOUT_HUMAN_DATA, PartnerType, load_types
from bnash.env import constants as C
from bnash.env.dynamics import step
from bnash.env.greedy_cook import noisy_greedy_actions
from bnash.env.layouts import load_layout
from bnash.env.state import BatchState, start_state
from bnash.episodes import play_episodes
from bnash.policies.base import Policy, StayPolicy
from bnash.policies.unstuck import StuckHistory, UnstuckPolicy
from tests.unit.test_bayes_nash_agent import GreedyCook

LAYOUT = load_layout("cramped_room")


@pytest.fixture(scope="module")
def shipped_types() -> list[PartnerType]:
    return load_types(list(WITHOUT_HUMAN_DATA), "cramped_room")


@functools.cache
def varied_states(num_games: int, seed: int = 0) -> BatchState:
    """``num_games`` different mid-episode states, game b at timestep 20 + b % 50."""
    rng = np.random.default_rng(seed)
    s = start_state(LAYOUT, num_games)
    rows = s.data.copy()
    for t in range(20 + min(num_games, 50)):
        s = step(s, noisy_greedy_actions(s, rng, noise=0.3)).state
        at = np.flatnonzero(20 + np.arange(num_games) % 50 == t + 1)
        rows[at] = s.data[at]
    return BatchState(LAYOUT, rows)


class LinearSoftmax(Policy):
    """A cheap stochastic policy: a softmax of a fixed random linear map of the state row."""

    def __init__(self, seed: int) -> None:
        self.weights = np.random.default_rng(seed).normal(size=(start_state(LAYOUT).data.shape[1], 6)) / 20

    def action_probs(self, state: BatchState, seat: int) -> np.ndarray:
        z = state.data.astype(np.float64) @ self.weights + seat
        z = np.exp(z - z.max(axis=1, keepdims=True))
        return z / z.sum(axis=1, keepdims=True)


def streams(num_games: int, seed: int = 11) -> list[np.random.Generator]:
    return [np.random.default_rng(child) for child in np.random.SeedSequence(seed).spawn(num_games)]


def assert_same_decision(a: planner.Decision, b: planner.Decision) -> None:
    np.testing.assert_array_equal(a.robot_sequence, b.robot_sequence)
    np.testing.assert_array_equal(a.robot_payoff, b.robot_payoff)
    np.testing.assert_array_equal(a.human_payoff, b.human_payoff)
    np.testing.assert_array_equal(a.sequence_types, b.sequence_types)
    assert (a.num_equilibria, a.num_pareto, a.fallback, a.stats) == (b.num_equilibria, b.num_pareto, b.fallback, b.stats)


@pytest.mark.parametrize(("type_selection", "solver"), [("argmax", "nash"), ("expected", "nash"), ("argmax", "best_response")])
def test_a_games_plan_is_the_same_alone_or_in_a_batch_of_50(shipped_types: list[PartnerType], type_selection: str,
                                                            solver: str) -> None:
    pairs = [(t.robot, t.human) for t in shipped_types]
    states = varied_states(50)
    rng = np.random.default_rng(1)
    beliefs = rng.dirichlet([1.0, 1.0], size=50)  # both types are the likely one in some games
    assert len(set(beliefs.argmax(axis=1))) == 2
    steps_left = 400 - states.timestep.astype(np.int64)
    steps_left[7] = 6  # one game near its end: H' = 6 and no leaf
    settings_ = PlanSettings(k=4, plan_steps=10, leaf_value="critic", solver=solver)
    together = decide_batch(states, 1, pairs, beliefs, settings_, streams(50), steps_left, type_selection)
    alone_streams = streams(50)
    for b in range(50):
        alone = decide_batch(states.select([b]), 1, pairs, beliefs[b:b + 1], settings_, [alone_streams[b]],
                             steps_left[b:b + 1], type_selection)
        assert_same_decision(together[b], alone[0])
    assert together[7].robot_sequence.shape == (6,) and together[0].robot_sequence.shape == (10,)
    assert len({tuple(d.robot_sequence) for d in together}) > 10  # the games are planned differently


def test_one_games_rollouts_are_the_per_game_rollouts_from_the_same_draws(shipped_types: list[PartnerType]) -> None:
    # The per-game path draws, per step, k robot uniforms then k human ones: the batch's (H, 2, k) layout.
    pairs = [(t.robot, t.human) for t in shipped_types]
    state = varied_states(1, seed=4)
    for theta in (0, 1):
        types = np.full(4, theta, dtype=np.int64)
        robot, human = sample_joint_sequences(state, 0, pairs, types, 10, np.random.default_rng(9))
        uniforms = np.random.default_rng(9).random(2 * 10 * 4).reshape(1, 10, 2, 4)
        robot_b, human_b = sample_joint_sequences_batch(state, 0, pairs, types[None], uniforms)
        np.testing.assert_array_equal(robot_b[0], robot)
        np.testing.assert_array_equal(human_b[0], human)


def test_batched_payoffs_leaves_and_stats_are_the_per_game_ones(shipped_types: list[PartnerType]) -> None:
    pairs = [(t.robot, t.human) for t in shipped_types]
    states = varied_states(5, seed=2)
    rng = np.random.default_rng(3)
    robot_seq = rng.integers(0, 6, (5, 3, 7))
    robot_seq[1, 2] = robot_seq[1, 0]  # a repeated sequence, for distinct_robot_sequences
    human_seq = rng.integers(0, 6, (5, 3, 7))
    A, B, ends = payoff_matrices_batch(states, 1, robot_seq, human_seq)
    weights = np.array([[1.0, 0.0], [0.0, 1.0], [0.3, 0.7], [0.0, 0.0], [1.0, 0.0]])
    leaves = leaf_values_batch(ends, 1, [p[0] for p in pairs], weights).reshape(5, 9)
    stats = game_stats_batch(A, B, robot_seq)
    for b in range(5):
        a1, b1, end1 = payoff_matrices(states.select(b), 1, robot_seq[b], human_seq[b])
        np.testing.assert_array_equal(A[b], a1)
        np.testing.assert_array_equal(B[b], b1)
        np.testing.assert_allclose(leaves[b], leaf_values(end1, 1, [p[0] for p in pairs], weights[b]), rtol=1e-6, atol=1e-6)
        assert stats[b] == game_stats(a1, b1, robot_seq[b])
    assert stats[1].distinct_robot_sequences == 2 and np.all(leaves[3] == 0.0)
    assert A.max() > 0 or B.max() > 0 or np.any(leaves != 0)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 5), st.integers(1, 5), st.integers(1, 4), st.integers(0, 2**32 - 1))
def test_pure_choices_batch_finds_the_equilibria_and_pareto_sets_of_game(k_r: int, k_h: int, n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    A = rng.integers(0, 3, (n, k_r, k_h)).astype(float)  # small integers: many ties and degenerate games
    B = rng.integers(0, 3, (n, k_r, k_h)).astype(float)
    u = rng.random(n)
    rows, num_eq, num_pareto = pure_choices_batch(A, B, u)
    for b in range(n):
        eq = pure_nash_equilibria(A[b], B[b])
        pareto = pareto_optimal(A[b], B[b], eq)
        assert (num_eq[b], num_pareto[b]) == (len(eq), len(pareto))
        if len(eq) == 0:
            assert rows[b] == -1
        else:  # the floor(u * m)-th Pareto-optimal cell in row-major order, as rng.integers(m) indexes them
            assert rows[b] == pareto[min(int(u[b] * len(pareto)), len(pareto) - 1), 0]


@given(st.lists(st.booleans(), min_size=1, max_size=12), st.floats(0.0, 1.0, exclude_max=True))
def test_pick_uniform_indexes_the_trues_in_order(mask: list[bool], u: float) -> None:
    picked = pick_uniform(np.array([mask]), np.array([u]))[0]
    trues = np.flatnonzero(mask)
    assert picked == (trues[min(int(u * len(trues)), len(trues) - 1)] if len(trues) else -1)


def test_pick_uniform_is_uniform_over_the_trues() -> None:
    mask = np.array([[False, True, False, True, True]] * 3000)
    counts = np.bincount(pick_uniform(mask, (np.arange(3000) + 0.5) / 3000), minlength=5)
    np.testing.assert_array_equal(counts, [0, 1000, 0, 1000, 1000])


@given(st.lists(st.floats(0.01, 1.0), min_size=1, max_size=4), st.integers(1, 9), st.integers(0, 2**32 - 1))
def test_systematic_types_batch_is_systematic_types_at_the_same_offset(belief: list[float], k: int, seed: int) -> None:
    offset = np.random.default_rng(seed).random()
    expected = systematic_types(np.array(belief), k, np.random.default_rng(seed))
    np.testing.assert_array_equal(systematic_types_batch(np.array([belief]), k, np.array([offset]))[0], expected)


def test_batched_and_per_game_decisions_have_the_same_distribution() -> None:
    # The streams differ, so compare what the decisions do: the first planned action and the game's counts.
    pairs = [(LinearSoftmax(0), LinearSoftmax(1)), (LinearSoftmax(2), StayPolicy())]
    state = varied_states(1, seed=5)
    plan = PlanSettings(k=3, plan_steps=6, leaf_value="none")
    belief = np.array([0.6, 0.4])
    draws = 2000
    rng = np.random.default_rng(0)
    per_game = [decide(state, 0, pairs, belief, plan, rng, 300, "expected") for _ in range(draws)]
    batched = decide_batch(state.branch(draws), 0, pairs, np.tile(belief, (draws, 1)), plan, streams(draws, seed=1),
                           np.full(draws, 300), "expected")
    first = [np.bincount([d.robot_sequence[0] for d in ds], minlength=6) / draws for ds in (per_game, batched)]
    assert 0.5 * np.abs(first[0] - first[1]).sum() < 0.05  # total variation; both spread over several actions
    assert first[0].max() < 0.9
    for name in ("num_equilibria", "num_pareto"):
        means = [np.mean([getattr(d, name) for d in ds]) for ds in (per_game, batched)]
        assert means[0] == pytest.approx(means[1], rel=0.1)
    types = [np.mean([d.sequence_types.mean() for d in ds]) for ds in (per_game, batched)]
    assert types[0] == pytest.approx(types[1], abs=0.02)  # systematic: about 0.4 x 3 of 3 rollouts of type 1


def test_decide_batch_refuses_mismatched_inputs() -> None:
    message = "3 games need beliefs \\(3, 1\\), 3 steps_left and 3 generators; got \\(3, 1\\), 3 and 2"
    with pytest.raises(ValueError, match=message):
        decide_batch(varied_states(3), 0, [(GreedyCook(), GreedyCook())], np.ones((3, 1)), PlanSettings(), streams(2),
                     np.full(3, 100))


# --- the agent ---


def cook_types() -> list[PartnerType]:
    return [PartnerType("cook", GreedyCook(0.2), GreedyCook(0.2)), PartnerType("lazy", GreedyCook(0.2), StayPolicy())]


def test_with_a_deterministic_partner_an_episode_does_not_depend_on_its_batch() -> None:
    # The partner draws nothing that matters, so only the agent's streams decide: game 0 of a batch
    # of 4 is the game alone, from the same unit generator (both spawn their first stream first).
    settings_ = BayesNashSettings(planning="batched", k=3, plan_steps=4, leaf_value="none")
    alone = play_episodes(LAYOUT, BayesNashAgent(cook_types(), settings_, "cramped_room"), StayPolicy(), 1,
                          np.random.default_rng(5), horizon_steps=40)
    batch = play_episodes(LAYOUT, BayesNashAgent(cook_types(), settings_, "cramped_room"), StayPolicy(), 4,
                          np.random.default_rng(5), horizon_steps=40)
    np.testing.assert_array_equal(batch.joint_actions[:, 0], alone.joint_actions[:, 0])
    assert len({batch.joint_actions[:, b, 0].tobytes() for b in range(4)}) > 1  # the other games play otherwise


def test_per_game_planning_is_still_there_with_the_same_diagnostics() -> None:
    out = {}
    for planning in ("batched", "per_game"):
        agent = BayesNashAgent(cook_types(), BayesNashSettings(k=3, plan_steps=4, leaf_value="none", planning=planning),
                               "cramped_room")
        play_episodes(LAYOUT, agent, GreedyCook(0.1), 3, np.random.default_rng(2), horizon_steps=30)
        out[planning] = [agent.diagnostics(b) for b in range(3)]
    assert all(set(a) == set(b) for a, b in zip(out["batched"], out["per_game"], strict=True))
    assert all(d["decisions"] == 30 and d["belief_trace"].shape == (31, 2) for ds in out.values() for d in ds)


def test_games_at_different_timesteps_are_each_planned_for_their_own_steps_left(shipped_types: list[PartnerType]) -> None:
    states = varied_states(3, seed=6)
    data = states.data.copy()
    data[1, 6] = 396  # timestep: 4 steps left
    states = BatchState(LAYOUT, data)
    agent = BayesNashAgent(shipped_types, BayesNashSettings(planning="batched", k=4, plan_steps=10, replan_every=10),
                           "cramped_room")
    rng = np.random.default_rng(0)
    agent._records(3)
    agent._begin_step(states, rng)
    own = [copy.deepcopy(rec.stream) for rec in agent._games]
    actions = agent.act(states, 0, rng)
    assert [rec.plan.size for rec in agent._games] == [9, 3, 9]  # H' = 10, 4, 10, one action played
    beliefs = agent.planning_beliefs()
    for b in range(3):
        alone = decide_batch(states.select([b]), 0, agent._pairs, beliefs[b:b + 1], agent.plan_settings, [own[b]],
                             400 - states.timestep[b:b + 1].astype(np.int64))[0]
        assert actions[b] == alone.robot_sequence[0]
        np.testing.assert_array_equal(agent._games[b].plan, alone.robot_sequence[1:])


def test_a_game_reset_mid_episode_starts_again_and_the_others_go_on() -> None:
    agent = BayesNashAgent(cook_types(), BayesNashSettings(planning="batched", k=2, plan_steps=3, replan_every=3,
                                                           leaf_value="none"), "cramped_room")
    partner, rng = StayPolicy(), np.random.default_rng(3)
    state = start_state(LAYOUT, 2)
    agent.reset()
    for _ in range(10):
        joint = np.stack([agent.act(state, 0, rng), partner.act(state, 1, rng)], axis=1)
        agent.observe(state, joint, 0)
        state = step(state, joint).state
    assert agent.beliefs()[1, 1] > 0.9  # ten STAYs: "lazy"
    fresh = start_state(LAYOUT, 1)
    state = BatchState(LAYOUT, np.concatenate([state.data[:1], fresh.data]))  # game 1's slot starts a new episode
    single = BayesNashAgent(cook_types(), agent.settings, "cramped_room")
    single_state = fresh
    for _ in range(5):
        joint = np.stack([agent.act(state, 0, rng), partner.act(state, 1, rng)], axis=1)
        agent.observe(state, joint, 0)
        single_joint = np.stack([single.act(single_state, 0, rng), partner.act(single_state, 1, rng)], axis=1)
        single.observe(single_state, single_joint, 0)
        state, single_state = step(state, joint).state, step(single_state, single_joint).state
    d0, d1 = agent.diagnostics(0), agent.diagnostics(1)
    assert d0["belief_trace"].shape == (16, 2) and d0["decisions"] == 5  # game 0 kept its episode
    assert d1["belief_trace"].shape == (6, 2) and d1["decisions"] == 2  # game 1 began again at the reset
    np.testing.assert_allclose(d1["belief_trace"], single.diagnostics()["belief_trace"])  # from the prior, as a new game
    assert len(agent._games[1].chosen_types) == 5


def test_sibling_agents_act_together_as_they_act_alone() -> None:
    settings_ = BayesNashSettings(planning="batched", k=3, plan_steps=4, leaf_value="none")
    first = BayesNashAgent(cook_types(), settings_, "cramped_room")
    second = first.sibling()
    states = [varied_states(1, seed=7), varied_states(2, seed=8)]
    calls = []
    real = planner.decide_batch

    def counting(*args, **kwargs):
        calls.append(args[0].num_games)
        return real(*args, **kwargs)

    import bnash.bayes_nash.agent as agent_module

    together = act_together([first, second], states, [0, 0], [np.random.default_rng(1), np.random.default_rng(2)])
    alone = []
    for state, seed in zip(states, (1, 2), strict=True):
        solo = BayesNashAgent(cook_types(), settings_, "cramped_room")
        alone.append(solo.act(state, 0, np.random.default_rng(seed)))
    for got, want in zip(together, alone, strict=True):
        np.testing.assert_array_equal(got, want)
    mp = pytest.MonkeyPatch()
    mp.setattr(agent_module, "decide_batch", counting)
    try:
        first.reset(), second.reset()
        act_together([first, second], states, [0, 0], [np.random.default_rng(1), np.random.default_rng(2)])
    finally:
        mp.undo()
    assert calls == [3]  # three games, two agents, one call


def stuck_on_stay_rule(state: BatchState, seat: int, thetas: list[int], window: int = 3) -> planner.PartnerRule:
    """A partner history in which the player in ``seat`` of every game stayed put for ``window`` steps."""
    history = StuckHistory(window, state.num_games)
    for _ in range(window):
        history.record(state, seat, np.full(state.num_games, C.STAY))
    return planner.PartnerRule({theta: window for theta in thetas}, {window: history})


def test_rollouts_under_the_rule_never_take_an_action_it_removes() -> None:
    # The human model waits half the time; under the rule, neither its first action (the partner's
    # real history says it is stuck on STAY) nor any later one along a rollout is one the rule removes.
    from tests.unit.test_bayes_nash_agent import Waiter

    state = varied_states(6)
    robot_seat, human_seat, k, horizon = 0, 1, 16, 8
    pairs = [(GreedyCook(0.3), UnstuckPolicy(Waiter()))]
    types = np.zeros((state.num_games, k), dtype=np.int64)
    uniforms = np.random.default_rng(0).random((state.num_games, horizon, 2, k))
    rule = stuck_on_stay_rule(state, human_seat, [0])
    free = sample_joint_sequences_batch(state, robot_seat, pairs, types, uniforms)[1]
    robot, human = sample_joint_sequences_batch(state, robot_seat, pairs, types, uniforms, rule=rule)
    assert (free[:, :, 0] == C.STAY).mean() > 0.3 and not (human[:, :, 0] == C.STAY).any()
    games, history = state.branch(k), rule.histories[3].branch(k)
    for t in range(horizon):
        taken = human.reshape(-1, horizon)[:, t]
        assert not history.removed(games, human_seat)[np.arange(games.num_games), taken].any()
        history.record(games, human_seat, taken)
        joint = np.stack([robot.reshape(-1, horizon)[:, t], taken], axis=1)
        games = step(games, joint).state


def test_under_the_rule_a_games_plan_is_the_same_alone_or_in_a_batch() -> None:
    from tests.unit.test_bayes_nash_agent import Waiter

    state = varied_states(12)
    pairs = [(GreedyCook(0.3), UnstuckPolicy(Waiter())), (GreedyCook(0.1), Waiter())]
    beliefs = np.tile([0.7, 0.3], (state.num_games, 1))
    rule = stuck_on_stay_rule(state, 1, [0])
    settings = PlanSettings(k=4, plan_steps=5, leaf_value="none")
    steps_left = np.full(state.num_games, 100)
    batch = decide_batch(state, 0, pairs, beliefs, settings, [np.random.default_rng(b) for b in range(12)], steps_left,
                         "expected", rule=rule)
    for b in (0, 5, 11):
        alone = decide_batch(state.select(np.array([b])), 0, pairs, beliefs[b:b + 1], settings,
                             [np.random.default_rng(b)], steps_left[b:b + 1], "expected", rule=rule.select(np.array([b])))
        np.testing.assert_array_equal(alone[0].robot_sequence, batch[b].robot_sequence)
        np.testing.assert_array_equal(alone[0].human_payoff, batch[b].human_payoff)
