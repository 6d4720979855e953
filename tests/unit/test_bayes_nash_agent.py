"""The Bayes-Nash agent: the batched payoff game, the belief, the decision, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from bnash.bayes_nash.agent import BayesNashAgent, BayesNashSettings
from bnash.bayes_nash.planner import (
    GameStats,
    PlanSettings,
    decide,
    game_stats,
    payoff_matrices,
    sample_joint_sequences,
    systematic_types,
)
from bnash.bayes_nash.type_set import PartnerType, TypeSpec, default_type_spec, load_types
from bnash.env import constants as C
from bnash.env.dynamics import step
from bnash.env.greedy_cook import noisy_greedy_actions
from bnash.env.layouts import load_layout
from bnash.env.state import start_state
from bnash.episodes import play_episodes
from bnash.policies.base import NoopPartner, Policy, StayPolicy, UniformRandomPolicy
from bnash.policies.registry import UnknownPolicyError
from bnash.policies.unstuck import UnstuckPolicy

LAYOUT = load_layout("cramped_room")


class GreedyCook(Policy):
    """The scripted cook of bnash.env.greedy_cook as a policy (a competent, cheap partner)."""

    name = "greedy"

    def __init__(self, noise: float = 0.1) -> None:
        self.noise = noise

    def action_probs(self, state, seat):
        rng = np.random.default_rng(int(state.data.sum()))
        probs = np.full((state.num_games, C.NUM_ACTIONS), self.noise / C.NUM_ACTIONS)
        chosen = noisy_greedy_actions(state, rng, noise=0.0)[:, seat]
        probs[np.arange(state.num_games), chosen] += 1.0 - self.noise
        return probs


def mid_game_state():
    rng = np.random.default_rng(3)
    s = start_state(LAYOUT)
    for _ in range(37):
        s = step(s, noisy_greedy_actions(s, rng)).state
    return s


@pytest.mark.parametrize("robot_seat", [0, 1])
def test_batched_payoffs_equal_separate_single_game_simulations(robot_seat: int) -> None:
    s = mid_game_state()
    rng = np.random.default_rng(0)
    pairs = [(GreedyCook(0.3), GreedyCook(0.3))]
    robot_seq, human_seq = sample_joint_sequences(s, robot_seat, pairs, np.zeros(4, dtype=np.int64), 12, rng)
    A, B, ends = payoff_matrices(s, robot_seat, robot_seq, human_seq)
    assert ends.num_games == 16
    assert A.shape == B.shape == (4, 4)
    for i in range(4):
        for j in range(4):
            g, sparse, shaped = s, 0, np.zeros(2)
            for t in range(12):
                joint = np.zeros((1, 2), dtype=int)
                joint[0, robot_seat], joint[0, 1 - robot_seat] = robot_seq[i, t], human_seq[j, t]
                r = step(g, joint)
                g, sparse, shaped = r.state, sparse + r.sparse_reward.sum(), shaped + r.shaped_reward[0]
            assert A[i, j] == sparse + shaped[robot_seat]
            assert B[i, j] == sparse + shaped[1 - robot_seat]
    assert A.max() > 0  # the greedy cooks earn something in 12 steps mid-game


NO_LEAF = PlanSettings(k=4, plan_steps=8, leaf_value="none")


def test_decision_plays_a_pareto_optimal_equilibrium_sequence() -> None:
    s = mid_game_state()
    d = decide(s, 0, [(GreedyCook(0.3), GreedyCook(0.3))], np.ones(1), NO_LEAF, np.random.default_rng(1), 400)
    assert not d.fallback and d.num_equilibria >= 1 and 1 <= d.num_pareto <= d.num_equilibria
    assert d.robot_sequence.shape == (8,)


def test_near_the_end_the_plan_and_its_rewards_stop_at_the_horizon() -> None:
    s = mid_game_state()
    data = s.data.copy()
    data[:, 6] = 395  # timestep: 5 steps left of 400
    late = type(s)(s.layout, data)
    d = decide(late, 0, [(GreedyCook(0.3), GreedyCook(0.3))], np.ones(1), PlanSettings(k=3, plan_steps=10, leaf_value="none"),
               np.random.default_rng(2), steps_left=5)
    assert d.robot_sequence.shape == (5,)
    # Every payoff is a 5-step sum: replaying the pair for 5 steps gives it back exactly.
    robot_seq, human_seq = sample_joint_sequences(late, 0, [(GreedyCook(0.3), GreedyCook(0.3))], np.zeros(3, np.int64),
                                                  5, np.random.default_rng(2))
    A, _, _ = payoff_matrices(late, 0, robot_seq, human_seq)
    np.testing.assert_array_equal(A, d.robot_payoff)


def test_the_leaf_value_is_the_critic_of_the_end_states_discounted() -> None:
    from bnash.policies.registry import resolve_policy

    robot = resolve_policy("ppo_sp", "cramped_room")
    s = mid_game_state()
    pairs = [(robot, resolve_policy("noop(ppo_sp,0.75)", "cramped_room"))]  # a human that often waits
    none = decide(s, 1, pairs, np.ones(1), PlanSettings(k=3, plan_steps=6, leaf_value="none"), np.random.default_rng(5), 400)
    leaf = decide(s, 1, pairs, np.ones(1), PlanSettings(k=3, plan_steps=6, leaf_value="critic", leaf_discount=0.9,
                                                       leaf_scale=2.0), np.random.default_rng(5), 400)
    robot_seq, human_seq = sample_joint_sequences(s, 1, pairs, np.zeros(3, np.int64), 6, np.random.default_rng(5))
    _, _, ends = payoff_matrices(s, 1, robot_seq, human_seq)
    expected = 2.0 * 0.9**6 * robot.value(ends, 1).reshape(3, 3)
    np.testing.assert_allclose(leaf.robot_payoff - none.robot_payoff, expected)
    np.testing.assert_allclose(leaf.human_payoff - none.human_payoff, expected)
    assert not leaf.stats.constant and leaf.stats.spread > 0
    # Within the episode's last H steps nothing follows the plan: no leaf is added.
    late = decide(s, 1, pairs, np.ones(1), PlanSettings(k=3, plan_steps=6, leaf_value="critic"), np.random.default_rng(5), 6)
    np.testing.assert_array_equal(late.robot_payoff, none.robot_payoff)


def test_under_expected_type_selection_the_leaf_is_the_belief_weighted_mean_of_the_critics() -> None:
    from bnash.policies.registry import resolve_policy

    sp, noop = resolve_policy("ppo_sp", "cramped_room"), resolve_policy("ppo_noop0.75", "cramped_room")
    s = mid_game_state()
    pairs = [(sp, resolve_policy("ppo_sp", "cramped_room")), (noop, resolve_policy("noop(ppo_sp,0.75)", "cramped_room"))]
    belief = np.array([0.25, 0.75])
    settings = {"k": 4, "plan_steps": 6}
    none = decide(s, 1, pairs, belief, PlanSettings(**settings, leaf_value="none"), np.random.default_rng(5), 400, "expected")
    leaf = decide(s, 1, pairs, belief, PlanSettings(**settings, leaf_value="critic", leaf_discount=0.9), np.random.default_rng(5),
                  400, "expected")
    rng = np.random.default_rng(5)  # the same draws as decide: the rollouts' types, then the rollouts
    types = systematic_types(belief, 4, rng)
    assert set(types.tolist()) == {0, 1}  # both critics count
    _, _, ends = payoff_matrices(s, 1, *sample_joint_sequences(s, 1, pairs, types, 6, rng))
    weighted = 0.9**6 * (0.25 * sp.value(ends, 1) + 0.75 * noop.value(ends, 1)).reshape(4, 4)
    np.testing.assert_allclose(leaf.robot_payoff - none.robot_payoff, weighted)
    np.testing.assert_allclose(leaf.human_payoff - none.human_payoff, weighted)
    assert not np.allclose(weighted, 0.9**6 * noop.value(ends, 1).reshape(4, 4))  # not the likely type's alone


def test_the_critic_is_the_teams_discounted_sparse_return_to_go() -> None:
    # The leaf adds V as it is (leaf_scale=1): the README's claim that V is in the payoffs' sparse units
    # (γ = 0.99, 20 a soup). Over the first 100 steps, where the cut at 400 barely matters, the robot's
    # V(s_t) must match the realised discounted return-to-go (benchmarks/critic_scale.py: 1.03 and 1.06).
    from benchmarks.critic_scale import values_and_returns

    for robot, partner in (("ppo_sp", "ppo_sp"), ("ppo_noop0.75", "noop(ppo_sp,0.75)")):
        values, returns = values_and_returns(robot, partner, seed=0, episodes=8, horizon=400)
        assert 0.85 < values[:100].mean() / returns[:100].mean() < 1.15, (robot, values[:100].mean(), returns[:100].mean())


def test_game_stats_flag_constant_games_and_identical_rows() -> None:
    seqs = np.array([[0, 1], [0, 1], [2, 2]])
    zeros = np.zeros((3, 3))
    assert game_stats(zeros, zeros, seqs) == GameStats(True, True, 0.0, 2)
    rows = np.array([[1.0, 2.0, 3.0]] * 3)
    stats = game_stats(rows, zeros, seqs)
    assert not stats.constant and stats.identical_rows and stats.spread == 2.0
    assert not game_stats(rows.T, zeros, seqs).identical_rows


def test_expected_type_selection_draws_sequences_in_proportion_to_the_belief() -> None:
    rng = np.random.default_rng(0)
    counts = np.zeros(3)
    for _ in range(200):
        types = systematic_types(np.array([0.5, 0.25, 0.25]), 8, rng)
        assert types.shape == (8,) and (np.diff(types) >= 0).all()
        counts += np.bincount(types, minlength=3)
    np.testing.assert_allclose(counts / counts.sum(), [0.5, 0.25, 0.25])  # systematic: exact for k * b integers
    pairs = [(GreedyCook(0.1), GreedyCook(0.1)), (GreedyCook(0.1), StayPolicy())]
    d = decide(mid_game_state(), 0, pairs, np.array([0.75, 0.25]), PlanSettings(k=4, plan_steps=5, leaf_value="none"), rng,
               400, type_selection="expected")
    assert d.sequence_types.tolist() == [0, 0, 0, 1]


def test_best_response_takes_the_row_with_the_best_mean() -> None:
    pairs = [(GreedyCook(0.3), GreedyCook(0.3))]
    d = decide(mid_game_state(), 0, pairs, np.ones(1), PlanSettings(k=4, plan_steps=8, leaf_value="none",
                                                                    solver="best_response"), np.random.default_rng(3), 400)
    # Replay the same draws: the chosen sequence is one of the rows with the best mean payoff.
    robot_seq, human_seq = sample_joint_sequences(mid_game_state(), 0, pairs, np.zeros(4, np.int64), 8,
                                                  np.random.default_rng(3))
    A, _, _ = payoff_matrices(mid_game_state(), 0, robot_seq, human_seq)
    np.testing.assert_array_equal(A, d.robot_payoff)
    best = [i for i in range(4) if A[i].mean() == A.mean(axis=1).max()]
    assert any(np.array_equal(d.robot_sequence, robot_seq[i]) for i in best)
    assert d.num_equilibria == 0 and not d.fallback


def test_the_mixed_path_plays_an_episode_from_mixed_equilibria() -> None:
    types = [PartnerType("cook", GreedyCook(0.3), GreedyCook(0.3)), PartnerType("lazy", GreedyCook(0.3), StayPolicy())]
    agent = BayesNashAgent(types, BayesNashSettings(k=3, plan_steps=4, equilibrium="mixed", leaf_value="none"), "cramped_room")
    out = play_episodes(LAYOUT, agent, GreedyCook(0.1), 1, np.random.default_rng(4), horizon_steps=60)
    d = agent.diagnostics()
    assert d["decisions"] == 60 and d["fallback_rate"] == 0.0
    assert d["mean_num_equilibria"] >= d["mean_num_pareto"] >= 1.0
    assert out.sparse_return.shape == (1,)


def test_ablations_k1_and_oracle() -> None:
    types = [PartnerType("cook", GreedyCook(0.05), GreedyCook(0.05)), PartnerType("lazy", GreedyCook(0.05), StayPolicy())]
    k1 = BayesNashAgent(types, BayesNashSettings(k=4, plan_steps=3, leaf_value="none", ablation="k1"), "cramped_room")
    play_episodes(LAYOUT, k1, StayPolicy(), 1, np.random.default_rng(0), horizon_steps=20)
    d = k1.diagnostics()
    assert d["constant_game_share"] == 1.0 and d["mean_distinct_robot_sequences"] == 1.0  # a 1 x 1 game
    oracle = BayesNashAgent(types, BayesNashSettings(k=2, plan_steps=3, leaf_value="none", ablation="oracle",
                                                     true_type="cook"), "cramped_room")
    play_episodes(LAYOUT, oracle, StayPolicy(), 1, np.random.default_rng(0), horizon_steps=40)
    d = oracle.diagnostics()
    assert d["chosen_type_share"] == {"cook": 1.0, "lazy": 0.0}  # pinned, although STAY says "lazy"
    assert d["belief_trace"][-1, 1] > 0.9 and d["true_type_top_share"] < 0.2  # the filter itself was not fooled


def test_the_oracle_reports_the_distribution_of_the_type_it_plans_with() -> None:
    # The partner always stays, so the filter believes "lazy"; the oracle plans with "cook" all the
    # same, and action_probs must say so too (it once reported the filter's type).
    cook, idle = GreedyCook(0.05), StayPolicy()
    types = [PartnerType("cook", cook, GreedyCook(0.05)), PartnerType("lazy", idle, StayPolicy())]
    for ablation, name, planned in (("oracle", "cook", cook), ("none", "lazy", idle)):
        agent = BayesNashAgent(types, BayesNashSettings(k=2, plan_steps=3, leaf_value="none", ablation=ablation,
                                                        true_type="cook"), "cramped_room")
        out = play_episodes(LAYOUT, agent, StayPolicy(), 1, np.random.default_rng(0), horizon_steps=30, keep_states=True)
        assert out.states is not None
        assert agent.beliefs()[0, 1] > 0.9  # the filter's most likely type is "lazy" either way
        last = out.states[-1]
        np.testing.assert_array_equal(agent.action_probs(last, 0), planned.action_probs(last, 0))
        assert agent.diagnostics()["chosen_type_share"][name] > 0.5  # act planned with the same type
    assert not agent.history_free  # its action_probs follows the belief


def test_stay_partner_drives_the_belief_to_the_noop_type() -> None:
    types = [
        PartnerType("active", GreedyCook(0.05), GreedyCook(0.05)),
        PartnerType("noop", GreedyCook(0.05), NoopPartner(GreedyCook(0.05), 0.9)),
    ]
    agent = BayesNashAgent(types, BayesNashSettings(k=2, plan_steps=3, leaf_value="none", true_type="noop"), "cramped_room")
    play_episodes(LAYOUT, agent, StayPolicy(), 1, np.random.default_rng(0), horizon_steps=60)
    trace = agent.diagnostics()["belief_trace"]
    assert trace.shape == (61, 2)
    assert trace[0, 1] == pytest.approx(0.5) and trace[-1, 1] > 0.9
    d = agent.diagnostics()
    assert d["true_type_top_share"] > 0.9 and 0 <= d["true_type_first_top_step"] < 5


class Waiter(Policy):
    """Stays half the time, as the human trials' players often do, and moves at random otherwise."""

    name = "waiter"

    def action_probs(self, state, seat):
        probs = np.full((state.num_games, C.NUM_ACTIONS), 0.1)
        probs[:, C.STAY] = 0.5
        return probs


@pytest.mark.parametrize("partner_plays_the_rule", [False, True])
def test_human_rule_played_scores_a_clone_under_its_unstuck_rule(partner_plays_the_rule: bool) -> None:
    # Two types whose human models differ only in the unstuck rule: under human_rule=base the filter
    # cannot tell them apart; under played, a partner that waits rules out the clone, and a partner
    # that plays the rule is explained better by the clone.
    types = [PartnerType("clone", GreedyCook(0.05), UnstuckPolicy(Waiter())), PartnerType("plain", GreedyCook(0.05), Waiter())]
    partner = UnstuckPolicy(Waiter()) if partner_plays_the_rule else StayPolicy()
    traces = {}
    for rule in ("base", "played"):
        agent = BayesNashAgent(types, BayesNashSettings(k=2, plan_steps=3, leaf_value="none", human_rule=rule), "cramped_room")
        play_episodes(LAYOUT, agent, partner, 2, np.random.default_rng(0), horizon_steps=60)
        traces[rule] = agent.diagnostics(1)["belief_trace"][:, 0]  # the clone's belief, game 1 of 2
    np.testing.assert_allclose(traces["base"], 0.5)
    np.testing.assert_allclose(traces["played"][:4], 0.5)  # the rule needs 3 recorded steps first
    if partner_plays_the_rule:
        assert traces["played"][-1] > 0.6
    else:
        assert traces["played"][-1] < 0.05


def test_agent_in_either_seat_runs_an_episode_with_every_diagnostic() -> None:
    types = [PartnerType("cook", GreedyCook(0.2), GreedyCook(0.2)), PartnerType("lazy", GreedyCook(0.2), StayPolicy())]
    for seat in (0, 1):
        agent = BayesNashAgent(types, BayesNashSettings(k=3, plan_steps=4, replan_every=2, leaf_value="none"), "cramped_room")
        pair = (agent, GreedyCook(0.1)) if seat == 0 else (GreedyCook(0.1), agent)
        out = play_episodes(LAYOUT, *pair, 1, np.random.default_rng(seat), horizon_steps=80)
        d = agent.diagnostics()
        assert set(d) >= {"belief_trace", "chosen_type_share", "mean_num_equilibria", "mean_num_pareto",
                          "fallback_rate", "decision_ms_median", "constant_game_share", "identical_rows_share",
                          "mean_payoff_spread", "mean_distinct_robot_sequences"}
        assert d["decisions"] == 40  # replan every 2 of 80 steps
        assert sum(d["chosen_type_share"].values()) == pytest.approx(1.0)
        assert 0.0 <= d["fallback_rate"] <= 1.0 and d["mean_num_pareto"] <= d["mean_num_equilibria"]
        assert out.sparse_return[0] >= 0


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        (BayesNashSettings(k=0), "k must be >= 1, got 0"),
        (BayesNashSettings(plan_steps=0), "plan_steps (H) must be >= 1, got 0"),
        (BayesNashSettings(stay_prob=1.5), "stay_prob must be in [0, 1], got 1.5"),
        (BayesNashSettings(floor=-0.1), "floor must be in [0, 1], got -0.1"),
        (BayesNashSettings(equilibrium="magic"), "equilibrium must be one of"),
        (BayesNashSettings(prior=[1.0], leaf_value="none"), "prior has 1 entries for 2 types"),
        (BayesNashSettings(leaf_value="oracle"), "leaf_value must be one of ['none', 'critic'], got 'oracle'"),
        (BayesNashSettings(leaf_discount=1.5), "leaf_discount (γ) must be in [0, 1], got 1.5"),
        (BayesNashSettings(type_selection="mode"), "type_selection must be one of ['argmax', 'expected']"),
        (BayesNashSettings(ablation="no_hmm"), "ablation must be one of ['none', 'k1', 'best_response', 'oracle']"),
        (BayesNashSettings(ablation="oracle"), "ablation=oracle needs true_type"),
        (BayesNashSettings(human_rule="played", planning="per_game"), "human_rule=played needs planning=batched"),
        (BayesNashSettings(human_rule="as_played"), "human_rule must be one of ['base', 'played'], got 'as_played'"),
        (BayesNashSettings(ablation="oracle", true_type="c", leaf_value="none"), "true_type 'c' is not in the type set"),
        (BayesNashSettings(), "leaf_value=critic: type 'a' has a robot policy without a trained value head"),
    ],
)
def test_bad_settings_raise_before_any_episode(settings: BayesNashSettings, message: str) -> None:
    types = [PartnerType("a", UniformRandomPolicy(), UniformRandomPolicy()), PartnerType("b", StayPolicy(), StayPolicy())]
    with pytest.raises(ValueError) as err:
        BayesNashAgent(types, settings, "cramped_room")
    assert message in str(err.value)


def test_type_set_errors() -> None:
    with pytest.raises(ValueError, match="type set is empty"):
        load_types([], "cramped_room")
    with pytest.raises(UnknownPolicyError, match="unknown type 'ppo_magic'"):
        load_types(["ppo_magic"], "cramped_room")
    with pytest.raises(UnknownPolicyError, match="unknown policy 'no_such_policy'"):
        load_types([TypeSpec("x", "no_such_policy", "random")], "cramped_room")
    assert default_type_spec("ppo_noop0.75") == TypeSpec("ppo_noop0.75", "ppo_noop0.75", "noop(ppo_sp,0.75)")
    assert default_type_spec("ppo_bc") == TypeSpec("ppo_bc", "ppo_bc", "bc")


def test_policies_of_another_layout_are_refused() -> None:
    class RingOnly(UniformRandomPolicy):
        layout_name = "coordination_ring"
        name = "ring"

    types = [PartnerType("ring", RingOnly(), UniformRandomPolicy())]
    with pytest.raises(ValueError, match="trained for layout 'coordination_ring', not 'cramped_room'"):
        BayesNashAgent(types, BayesNashSettings(), "cramped_room")
