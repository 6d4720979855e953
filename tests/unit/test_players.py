"""bnash.players: one function builds every form of player; labels, params and bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from bnash.bayes_nash.agent import BayesNashAgent, BayesNashSettings
from bnash.config import BayesNashOverrides, PlayerConfig, PlayerKind
from bnash.env.layouts import load_layout
from bnash.env.state import start_state
from bnash.players import (
    Player,
    PlayerError,
    build_player,
    check_player,
    player_label,
    player_params,
    shipped_names,
    used_settings,
)
from bnash.policies.base import NoopPartner, Policy, StayPolicy, UniformRandomPolicy
from bnash.policies.registry import UnknownPolicyError


class Waiter(Policy):
    """A user's partner: stays with probability ``patience``, else interacts; takes the layout."""

    def __init__(self, layout: str, patience: float = 1.0) -> None:
        self.layout_name, self.patience = layout, patience

    def act(self, state, seat, rng):
        return np.where(rng.random(state.num_games) < self.patience, 4, 5)


class NotAPolicy:
    pass


def test_one_function_builds_a_spec_a_user_class_and_the_bayes_nash_agent() -> None:
    assert isinstance(build_player(PlayerConfig(policy="random"), "cramped_room"), UniformRandomPolicy)
    noop = build_player(PlayerConfig(policy="noop(stay,0.5)"), "cramped_room")
    assert isinstance(noop, NoopPartner)
    user = build_player(PlayerConfig(_target_=f"{__name__}.Waiter", params={"patience": 0.25}), "cramped_room")
    assert isinstance(user, Waiter) and user.patience == 0.25 and user.layout_name == "cramped_room"
    bayes = PlayerConfig(name="BN", kind=PlayerKind.bayes_nash, types=["ppo_sp", {"name": "idle", "robot": "stay",
                                                                                     "human": "stay"}],
                         bayes_nash=BayesNashSettings(k=2, plan_steps=3, leaf_value="none"))
    agent = build_player(bayes, "cramped_room", model_seed=0, horizon_steps=50)
    assert isinstance(agent, BayesNashAgent) and agent.name == "BN" and agent.type_names == ["ppo_sp", "idle"]
    assert agent.horizon_steps == 50 and isinstance(agent.types[1].robot, StayPolicy)
    probs = agent.action_probs(start_state(load_layout("cramped_room"), 2), 0)
    assert probs.shape == (2, 6)


def test_labels_and_params_say_who_plays() -> None:
    assert player_label(PlayerConfig(policy="ppo_bc")) == "ppo_bc"
    assert player_label(PlayerConfig(kind=PlayerKind.bayes_nash)) == "bayes_nash"
    assert player_label(PlayerConfig(_target_="my_pkg.Lazy", params={"b": 2, "a": 1})) == "Lazy(a=1, b=2)"
    assert player_label(PlayerConfig(name="Me", _target_="my_pkg.Lazy")) == "Me"
    bayes = player_params(PlayerConfig(kind=PlayerKind.bayes_nash, types=["ppo_sp"]))
    assert bayes["bayes_nash"]["k"] == 4 and bayes["types"] == "['ppo_sp']"
    assert "bayes_nash" not in player_params(PlayerConfig(policy="stay"))
    assert player_params(PlayerConfig(_target_="my_pkg.Lazy"))["kind"] == "user_class"
    # A run logs what built its player: nothing that the player's kind ignores.
    assert set(used_settings(PlayerConfig(policy="stay"))) == {"name", "kind", "policy"}
    assert set(used_settings(PlayerConfig(kind=PlayerKind.bayes_nash))) == {"name", "kind", "types", "bayes_nash"}
    assert set(used_settings(PlayerConfig(_target_="my_pkg.Lazy", params={"a": 1}))) == {"name", "_target_", "params"}
    assert shipped_names(PlayerConfig(policy="noop(ppo_sp,0.5)")) == ["ppo_sp"]
    assert shipped_names(PlayerConfig(policy="mixture(ppo_sp_at0, noop(ppo_bias_server,0.5), stay)")) == [
        "ppo_bias_server", "ppo_sp_at0"]  # a mixture needs every member's model
    assert shipped_names(PlayerConfig(kind=PlayerKind.bayes_nash, types=["ppo_bc", "ppo_noop0.75"])) == [
        "bc", "ppo_bc", "ppo_noop0.75", "ppo_sp"]
    assert Player(PlayerConfig(kind=PlayerKind.bayes_nash)).is_bayes_nash
    assert not Player(PlayerConfig(kind=PlayerKind.bayes_nash, _target_=f"{__name__}.Waiter")).is_bayes_nash


@pytest.mark.parametrize(
    ("cfg", "error", "message"),
    [
        (PlayerConfig(kind="magic"), PlayerError, "player kind must be 'policy' or 'bayes_nash', got 'magic'"),
        (PlayerConfig(_target_="no_such_module.Partner"), PlayerError, "cannot import _target_ 'no_such_module.Partner'"),
        (PlayerConfig(_target_=f"{__name__}.NotAPolicy"), PlayerError, "is not a bnash Policy subclass"),
        (PlayerConfig(kind=PlayerKind.bayes_nash, bayes_nash=BayesNashSettings(k=0)), ValueError, "k must be >= 1, got 0"),
        (PlayerConfig(policy="no_such_agent"), UnknownPolicyError, "unknown policy 'no_such_agent'"),
    ],
)
def test_a_bad_player_is_named_before_any_model_loads(cfg: PlayerConfig, error: type, message: str) -> None:
    with pytest.raises(error, match=message.replace("(", r"\(").replace(")", r"\)")):
        build_player(cfg, "cramped_room")
    if cfg.policy != "no_such_agent":  # a spec is known to be bad only when it is resolved
        with pytest.raises(error):
            check_player(cfg)


def test_the_experiment_overrides_mirror_the_settings_and_replace_only_what_is_set() -> None:
    assert [f.name for f in dataclasses.fields(BayesNashOverrides)] == [f.name for f in dataclasses.fields(BayesNashSettings)]
    overrides = BayesNashOverrides(k=8, leaf_value="none")
    assert overrides.given() == {"k": 8, "leaf_value": "none"}
    applied = overrides.apply(BayesNashSettings(plan_steps=5))
    assert (applied.k, applied.plan_steps, applied.leaf_value) == (8, 5, "none")
