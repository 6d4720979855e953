"""A full 400-step episode of the Bayes-Nash agent with the shipped cramped_room models."""

from __future__ import annotations

import numpy as np
import pytest

from bnash.bayes_nash.agent import BayesNashAgent, BayesNashSettings
from bnash.bayes_nash.type_set import WITHOUT_HUMAN_DATA, load_types
from bnash.env.layouts import load_layout
from bnash.episodes import play_episodes
from bnash.policies.registry import resolve_policy

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("partner_name", ["h_proxy", "ppo_sp"])
def test_full_episode_with_a_shipped_partner_has_every_diagnostic(partner_name: str) -> None:
    layout = load_layout("cramped_room")
    agent = BayesNashAgent(load_types(list(WITHOUT_HUMAN_DATA), "cramped_room"), BayesNashSettings(k=4, plan_steps=10),
                           "cramped_room")
    partner = resolve_policy(partner_name, "cramped_room")
    out = play_episodes(layout, agent, partner, 1, np.random.default_rng(0), horizon_steps=400)
    d = agent.diagnostics()
    assert d["belief_trace"].shape == (401, 2)
    assert np.allclose(d["belief_trace"].sum(axis=1), 1.0)
    assert d["decisions"] == 400 and 0.0 <= d["fallback_rate"] <= 1.0
    assert d["mean_num_equilibria"] >= d["mean_num_pareto"] >= 1.0 - d["fallback_rate"]
    assert sum(d["chosen_type_share"].values()) == pytest.approx(1.0)
    assert d["decision_ms_median"] > 0
    assert out.sparse_return[0] >= 20  # a real partnership delivers soup in 400 steps
