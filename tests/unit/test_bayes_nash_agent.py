"""The Bayes-Nash agent: the batched payoff game, the belief, the decision, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from bnash.bayes_nash.agent import BayesNashAgent, BayesNashSettings
from bnash.bayes_nash.planner import decide, payoff_matrices, sample_joint_sequences
from bnash.bayes_nash.types import PartnerType, TypeSpec, default_type_spec, load_types
from bnash.env import constants as C
from bnash.env.dynamics import step
from bnash.env.layouts import load_layout
from bnash.env.scripted import noisy_greedy_actions
from bnash.env.state import start_state
from bnash.evaluate.rollout import play_episodes
from bnash.policies.base import NoopPartner, Policy, StayPolicy, UniformRandomPolicy
from bnash.policies.registry import UnknownPolicyError

LAYOUT = load_layout("cramped_room")


class GreedyCook(Policy):
    """The scripted cook of bnash.env.scripted as a policy (a competent, cheap partner)."""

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
    robot_seq, human_seq = sample_joint_sequences(s, robot_seat, GreedyCook(0.3), GreedyCook(0.3), 4, 12, rng)
    A, B = payoff_matrices(s, robot_seat, robot_seq, human_seq)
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


def test_decision_plays_a_pareto_optimal_equilibrium_sequence() -> None:
    s = mid_game_state()
    d = decide(s, 0, GreedyCook(0.3), GreedyCook(0.3), 4, 8, np.random.default_rng(1))
    assert not d.fallback and d.num_equilibria >= 1 and 1 <= d.num_pareto <= d.num_equilibria
    assert d.robot_sequence.shape == (8,)


def test_stay_partner_drives_the_belief_to_the_noop_type() -> None:
    types = [
        PartnerType("active", GreedyCook(0.05), GreedyCook(0.05)),
        PartnerType("noop", GreedyCook(0.05), NoopPartner(GreedyCook(0.05), 0.9)),
    ]
    agent = BayesNashAgent(types, BayesNashSettings(k=2, horizon=3), "cramped_room")
    play_episodes(LAYOUT, agent, StayPolicy(), 1, np.random.default_rng(0), horizon_steps=60)
    trace = agent.diagnostics()["belief_trace"]
    assert trace.shape == (61, 2)
    assert trace[0, 1] == pytest.approx(0.5) and trace[-1, 1] > 0.9


def test_agent_in_either_seat_runs_an_episode_with_every_diagnostic() -> None:
    types = [PartnerType("cook", GreedyCook(0.2), GreedyCook(0.2)), PartnerType("lazy", GreedyCook(0.2), StayPolicy())]
    for seat in (0, 1):
        agent = BayesNashAgent(types, BayesNashSettings(k=3, horizon=4, replan_every=2), "cramped_room")
        pair = (agent, GreedyCook(0.1)) if seat == 0 else (GreedyCook(0.1), agent)
        out = play_episodes(LAYOUT, *pair, 1, np.random.default_rng(seat), horizon_steps=80)
        d = agent.diagnostics()
        assert set(d) >= {"belief_trace", "chosen_type_share", "mean_num_equilibria", "mean_num_pareto",
                          "fallback_rate", "decision_ms_median"}
        assert d["decisions"] == 40  # replan every 2 of 80 steps
        assert sum(d["chosen_type_share"].values()) == pytest.approx(1.0)
        assert 0.0 <= d["fallback_rate"] <= 1.0 and d["mean_num_pareto"] <= d["mean_num_equilibria"]
        assert out.sparse_return[0] >= 0


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        (BayesNashSettings(k=0), "k must be >= 1, got 0"),
        (BayesNashSettings(horizon=0), "horizon (H) must be >= 1, got 0"),
        (BayesNashSettings(stay_prob=1.5), "stay_prob must be in [0, 1], got 1.5"),
        (BayesNashSettings(floor=-0.1), "floor must be in [0, 1], got -0.1"),
        (BayesNashSettings(equilibrium="magic"), "equilibrium must be one of"),
        (BayesNashSettings(prior=[1.0]), "prior has 1 entries for 2 types"),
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
