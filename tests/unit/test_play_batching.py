"""``bnash play``'s workers plan the live games they find waiting in one batched call, and every
game plays as it would alone."""

from __future__ import annotations

import numpy as np
import pytest

import bnash.bayes_nash.agent as agent_module
from bnash.bayes_nash.agent import BayesNashAgent, BayesNashSettings
from bnash.bayes_nash.type_set import PartnerType
from bnash.env import constants as C
from bnash.env.dynamics import step
from bnash.env.greedy_cook import noisy_greedy_actions
from bnash.env.layouts import load_layout
from bnash.env.state import TIMESTEP, BatchState, start_state
from bnash.play.game import AgentSeat, plan_together
from bnash.play.workers import _plan_waiting
from bnash.policies.base import StayPolicy
from tests.unit.test_bayes_nash_agent import GreedyCook

LAYOUT = load_layout("cramped_room")
SETTINGS = BayesNashSettings(planning="batched", k=3, plan_steps=4, leaf_value="none")


def cook_types() -> list[PartnerType]:
    return [PartnerType("cook", GreedyCook(0.2), GreedyCook(0.2)), PartnerType("lazy", GreedyCook(0.2), StayPolicy())]


def live_games(num_games: int) -> list[tuple[list[int], tuple[int, int], list[int]]]:
    """Each game's (previous row, joint action, row) at a different point of its episode."""
    rng = np.random.default_rng(0)
    out = []
    for g in range(num_games):
        s = start_state(LAYOUT)
        for _ in range(5 + 7 * g):
            s = step(s, noisy_greedy_actions(s, rng, noise=0.3)).state
        joint = noisy_greedy_actions(s, rng, noise=0.3)
        out.append((s.data[0].tolist(), (int(joint[0, 0]), int(joint[0, 1])), step(s, joint).state.data[0].tolist()))
    return out


def seats_for(agents: list[BayesNashAgent]) -> dict[str, AgentSeat]:
    seats = {}
    for g, agent in enumerate(agents):
        seats[f"g{g}"] = AgentSeat(agent, g % 2, 400, np.random.default_rng(100 + g))
        seats[f"g{g}"].begin(start_state(LAYOUT))
    return seats


def test_waiting_plans_are_made_in_one_call_and_as_each_game_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    games = live_games(4)
    first = BayesNashAgent(cook_types(), SETTINGS, "cramped_room")
    together = seats_for([first, first.sibling(), first.sibling(), first.sibling()])
    alone = seats_for([BayesNashAgent(cook_types(), SETTINGS, "cramped_room") for _ in games])
    calls: list[int] = []
    real = agent_module.decide_batch
    monkeypatch.setattr(agent_module, "decide_batch", lambda *a, **kw: calls.append(a[0].num_games) or real(*a, **kw))
    requests = [("plan", f"g{g}", game) for g, game in enumerate(games)] + [("ping", "", None)]
    replies = _plan_waiting(requests, together, LAYOUT)
    assert sorted(replies) == [0, 1, 2, 3]  # the ping is left for its own turn
    assert calls == [2, 2]  # seats 0 and 1: one call per seat, two games each
    for g, game in enumerate(games):
        status, plan = replies[g]
        previous, joint, row = game
        want = alone[f"g{g}"].plan(BatchState(LAYOUT, np.array([previous], dtype=np.int32)), np.array([joint]),
                                   BatchState(LAYOUT, np.array([row], dtype=np.int32)))
        assert status == "ok" and plan.action == want.action
        assert plan.view["belief"] == want.view["belief"]


def test_a_plan_behind_another_request_or_a_repeated_game_waits_its_turn() -> None:
    games = live_games(2)
    first = BayesNashAgent(cook_types(), SETTINGS, "cramped_room")
    seats = seats_for([first, first.sibling()])
    assert _plan_waiting([("ping", "", None), ("plan", "g0", games[0]), ("plan", "g1", games[1])], seats, LAYOUT) == {}
    assert _plan_waiting([("plan", "g0", games[0]), ("plan", "g0", games[0])], seats, LAYOUT) == {}
    assert _plan_waiting([("plan", "g0", games[0])], seats, LAYOUT) == {}  # a lone plan is made as before


def test_plan_together_mixes_batched_agents_with_plain_policies() -> None:
    first = BayesNashAgent(cook_types(), SETTINGS, "cramped_room")
    seats = [AgentSeat(first, 0, 400, np.random.default_rng(1)), AgentSeat(StayPolicy(), 0, 400, np.random.default_rng(2)),
             AgentSeat(first.sibling(), 0, 400, np.random.default_rng(3))]
    state = start_state(LAYOUT)
    data = state.data.copy()
    data[:, TIMESTEP] = 400
    done = BatchState(LAYOUT, data)
    for seat in seats:
        seat.agent.reset()
    plans = plan_together(seats, [(None, None, state), (None, None, state), (None, None, done)])
    assert plans[1].action == C.STAY and plans[2].action == C.STAY  # STAY: the plain policy, and the game that is over
    assert plans[0].view["kind"] == "bayes_nash" and plans[0].view["decisions"] == 1
    assert plans[2].view["kind"] == "policy"  # it never planned: no game yet
