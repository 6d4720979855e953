"""The RLlib adapter: spaces, truncation, reward arithmetic, seat shuffling, and one PPO iteration."""

from __future__ import annotations

import functools
from collections import Counter

import numpy as np
import pytest
from ray.rllib.env.env_context import EnvContext

from bnash.env import constants as C
from bnash.env.dynamics import InvalidActionError
from bnash.env.greedy_cook import noisy_greedy_actions
from bnash.env.layouts import load_layout
from bnash.env.observations import Observer
from bnash.env.observations.compact_features import CompactFeatures
from bnash.env.observations.lossless_grid import LosslessGrid
from bnash.env.state import state_from_dict
from bnash.train.multiagent_env import (
    AGENT_IDS,
    OvercookedMultiAgentEnv,
    envs_of_runner,
    make_env,
    set_shaping_factor_on_runner,
)

LAYOUT = "cramped_room"  # XXPXX / O  2O / X1  X / XDXSX: pot (2,0), serving (3,3)


def make(**overrides: object) -> OvercookedMultiAgentEnv:
    return OvercookedMultiAgentEnv({"layout": LAYOUT, **overrides})


def agent_actions(env: OvercookedMultiAgentEnv, seat_actions: np.ndarray) -> dict[str, int]:
    """Map ``(2,)`` actions by seat to the env's agents."""
    return {aid: int(seat_actions[seat]) for aid, seat in zip(AGENT_IDS, env.seat_of_agent, strict=True)}


def delivery_state(timestep: int = 10):
    """Seat 0 faces the serving tile holding a soup; seat 1 faces the empty pot holding an onion.

    Both interacting: seat 0 delivers (sparse 20), seat 1 pots an onion (shaped 3).
    """
    return state_from_dict(
        load_layout(LAYOUT),
        {
            "players": [
                {"position": (3, 2), "orientation": (0, 1), "held_object": "soup"},
                {"position": (2, 1), "orientation": (0, -1), "held_object": "onion"},
            ],
            "timestep": timestep,
        },
    )


# --- spaces and observations ------------------------------------------------------------------


@pytest.mark.parametrize("observation", ["features", "grid"])
def test_spaces_and_observations_match(observation: str) -> None:
    env = make(observation=observation, horizon_steps=C.DEFAULT_HORIZON_STEPS)
    layout = env.layout
    want_shape = (CompactFeatures(layout).num_features,) if observation == "features" else (22, layout.height, layout.width)
    want_dtype = np.float32 if observation == "features" else np.uint8
    assert env.possible_agents == env.agents == ["agent_0", "agent_1"]
    for aid in AGENT_IDS:
        assert env.observation_spaces[aid].shape == want_shape
        assert env.observation_spaces[aid].dtype == want_dtype
        assert env.action_spaces[aid].n == 6
        assert env.get_observation_space(aid) is env.observation_spaces[aid]

    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    seen_max = 0.0
    sparse_total = 0.0
    for _ in range(env.horizon_steps):
        for aid in AGENT_IDS:
            assert obs[aid].shape == want_shape and obs[aid].dtype == want_dtype
            assert env.observation_spaces[aid].contains(obs[aid]), f"{aid} obs outside its space"
            seen_max = max(seen_max, float(obs[aid].max()))
        obs, _, _, _, infos = env.step(agent_actions(env, noisy_greedy_actions(env.state, rng, noise=0.2)[0]))
        sparse_total += infos["agent_0"]["sparse_reward"]
    # The greedy cook delivers, so the rollout reached cooking and soup values, not just zeros.
    assert sparse_total >= C.SOUP_DELIVERY_REWARD
    if observation == "grid":
        assert seen_max > C.ONIONS_PER_SOUP  # the cook-time plane lit up


def test_observations_are_fresh_arrays() -> None:
    # RLlib's episodes keep the arrays they are handed: a reused buffer would rewrite history.
    env = make()
    first, _ = env.reset(seed=0)
    kept = first["agent_0"].copy()
    env.step({"agent_0": C.EAST, "agent_1": C.WEST})
    np.testing.assert_array_equal(first["agent_0"], kept)


# --- episodes ---------------------------------------------------------------------------------


def test_episode_truncates_at_horizon_with_final_obs_and_rewards() -> None:
    env = make(horizon_steps=400)
    env.reset(seed=3)
    for t in range(1, 401):
        obs, rewards, terminateds, truncateds, infos = env.step({"agent_0": C.STAY, "agent_1": C.INTERACT})
        assert terminateds == {"agent_0": False, "agent_1": False, "__all__": False}
        if t < 400:
            assert truncateds == {"agent_0": False, "agent_1": False, "__all__": False}, f"truncated early at {t}"
    assert truncateds == {"agent_0": True, "agent_1": True, "__all__": True}
    assert set(obs) == set(rewards) == set(infos) == set(AGENT_IDS)
    assert all(isinstance(rewards[aid], float) for aid in AGENT_IDS)
    assert int(env.state.timestep[0]) == 400
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"agent_0": C.STAY, "agent_1": C.STAY})
    env.reset()
    assert int(env.state.timestep[0]) == 0


# --- rewards ----------------------------------------------------------------------------------


@pytest.mark.parametrize("seats", [(0, 1), (1, 0)])
def test_team_sparse_plus_own_scaled_shaped_reward(seats: tuple[int, int]) -> None:
    env = make(shaping_factor=0.5)
    env.reset(seed=0)
    env.set_state(delivery_state(), seat_of_agent=seats)
    _, rewards, _, _, infos = env.step({"agent_0": C.INTERACT, "agent_1": C.INTERACT})
    potter = AGENT_IDS[seats.index(1)]  # the agent in seat 1 potted the onion
    deliverer = AGENT_IDS[seats.index(0)]
    assert rewards[deliverer] == 20.0
    assert rewards[potter] == 20.0 + 0.5 * 3
    assert infos[deliverer] == {"seat": 0, "sparse_reward": 20.0, "shaped_reward": 0.0}
    assert infos[potter] == {"seat": 1, "sparse_reward": 20.0, "shaped_reward": 3.0}

    env.set_shaping_factor(0.0)
    env.set_state(delivery_state())
    _, rewards, _, _, infos = env.step({"agent_0": C.INTERACT, "agent_1": C.INTERACT})
    assert rewards == {"agent_0": 20.0, "agent_1": 20.0}
    assert infos[potter]["shaped_reward"] == 3.0  # the raw number is still reported


def test_set_shaping_factor_rejects_bad_values() -> None:
    env = make()
    for bad in (-0.1, float("nan"), "1", True):
        with pytest.raises(ValueError, match="shaping factor"):
            env.set_shaping_factor(bad)  # type: ignore[arg-type]
    assert env.shaping_factor == 1.0


# --- seats ------------------------------------------------------------------------------------


def test_seat_shuffle_draws_both_mappings_and_maps_observations() -> None:
    env = make(observation="grid")
    encoder = LosslessGrid(env.layout, env.horizon_steps)
    seen = set()
    for episode in range(50):
        obs, infos = env.reset(seed=episode)
        seen.add(env.seat_of_agent)
        assert [infos[aid]["seat"] for aid in AGENT_IDS] == list(env.seat_of_agent)
        views = encoder.encode(env.state)[0]
        np.testing.assert_array_equal(obs["agent_0"], views[env.seat_of_agent[0]])
        np.testing.assert_array_equal(obs["agent_1"], views[env.seat_of_agent[1]])
    assert seen == {(0, 1), (1, 0)}


def test_swapped_agent_0_sees_and_moves_seat_1() -> None:
    env = make()
    encoder = CompactFeatures(env.layout, env.horizon_steps)
    env.reset(seed=0)
    obs = env.set_state(env.state, seat_of_agent=(1, 0))
    np.testing.assert_array_equal(obs["agent_0"], encoder.encode(env.state)[0, 1])
    start = env.state.player_cell[0].copy()
    env.step({"agent_0": C.WEST, "agent_1": C.STAY})  # seat 1 stands at (3, 1); (2, 1) is floor
    assert env.state.player_cell[0, 1] == start[1] - 1
    assert env.state.player_cell[0, 0] == start[0]


def test_no_shuffle_never_swaps() -> None:
    env = make(shuffle_positions=False)
    for episode in range(50):
        _, infos = env.reset(seed=episode)
        assert env.seat_of_agent == (0, 1)
        assert infos["agent_0"]["seat"] == 0


def test_seeds_reproduce_and_worker_index_decorrelates() -> None:
    def seats(config: dict) -> list[tuple[int, int]]:
        env = make_env(config)
        env.reset(seed=42)  # what RLlib's env checker does to every env
        return [env.reset()[1]["agent_0"]["seat"] for _ in range(32)]

    base = {"layout": LAYOUT}
    assert seats(base) == seats(base)
    assert seats(EnvContext(base, worker_index=1)) != seats(EnvContext(base, worker_index=2))
    seeded = [OvercookedMultiAgentEnv({**base, "seed": 7}) for _ in range(2)]
    draws = [[env.reset()[1]["agent_0"]["seat"] for _ in range(32)] for env in seeded]
    assert draws[0] == draws[1]


# --- errors -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "actions",
    [
        {"agent_0": 6, "agent_1": 0},
        {"agent_0": 0, "agent_1": -1},
        {"agent_0": 1.5, "agent_1": 0},
        {"agent_0": "north", "agent_1": 0},
        {"agent_0": 0},
        {"agent_0": 0, "agent_1": 0, "agent_2": 0},
    ],
)
def test_invalid_action_raises_and_leaves_state(actions: dict) -> None:
    env = make()
    env.reset(seed=0)
    before = env.state
    with pytest.raises(InvalidActionError):
        env.step(actions)
    assert env.state.equal_games(before).all()


@pytest.mark.parametrize(
    ("config", "key"),
    [
        ({}, "layout"),
        ({"layout": "no_such_kitchen"}, "layout"),
        ({"layout": LAYOUT, "horizon_steps": 0}, "horizon_steps"),
        ({"layout": LAYOUT, "horizon_steps": 4.5}, "horizon_steps"),
        ({"layout": LAYOUT, "observation": "pixels"}, "observation"),
        ({"layout": LAYOUT, "shaping_factor": -1}, "shaping_factor"),
        ({"layout": LAYOUT, "shuffle_positions": "yes"}, "shuffle_positions"),
        ({"layout": LAYOUT, "seed": -3}, "seed"),
        ({"layout": LAYOUT, "horizon": 400}, "horizon"),
    ],
)
def test_bad_config_names_the_key(config: dict, key: str) -> None:
    with pytest.raises(ValueError, match=f"'{key}'"):
        OvercookedMultiAgentEnv(config)


def test_bad_observation_lists_the_allowed_values() -> None:
    with pytest.raises(ValueError, match=r"\['features', 'grid', 'featurize_2019', 'featurize_2019_counters'\]"):
        make(observation="pixels")


# --- RLlib ------------------------------------------------------------------------------------


@pytest.mark.slow
def test_ppo_trains_one_iteration_and_anneals_shaping() -> None:
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME

    from bnash.runtime.ray_session import start_local_ray

    session = start_local_ray(2, "/tmp/ray_helper2")
    algo = None
    try:
        config = (
            PPOConfig()
            .environment(OvercookedMultiAgentEnv, env_config={"layout": LAYOUT, "horizon_steps": 100})
            .multi_agent(policies={"shared"}, policy_mapping_fn=lambda aid, *a, **k: "shared")
            .env_runners(num_env_runners=1, num_envs_per_env_runner=1)
            .training(train_batch_size_per_learner=400, minibatch_size=200, num_epochs=1)
            .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[32, 32]))
            .debugging(seed=0)
        )
        algo = config.build_algo()
        result = algo.train()
        assert result[ENV_RUNNER_RESULTS][NUM_ENV_STEPS_SAMPLED_LIFETIME] >= 400

        group = algo.env_runner_group

        def factors() -> list[list[float]]:
            return group.foreach_env_runner(lambda runner: [e.shaping_factor for e in envs_of_runner(runner)])

        assert factors() == [[], [1.0]]
        # The local runner builds no env when remote runners exist; the remote one holds it.
        set_factors = group.foreach_env_runner(functools.partial(set_shaping_factor_on_runner, value=0.25))
        assert set_factors == [[], [0.25]]
        algo.train()  # the factor survives sampling, and training still runs
        assert factors() == [[], [0.25]]
    finally:
        if algo is not None:
            algo.stop()
        session.stop()


def test_a_partner_with_its_own_encoding_and_a_mixed_partner_share() -> None:
    layout = load_layout("cramped_room")
    env = OvercookedMultiAgentEnv({"layout": "cramped_room", "partner_observation": "featurize_2019",
                                   "partner_share": 0.5, "seed": 3})
    assert env.possible_agents == ["agent_0", "agent_1", "agent_2"]
    assert env.observation_spaces["agent_1"].shape == (96,)
    compact_shape = (CompactFeatures(layout).num_features,)
    assert env.observation_spaces["agent_0"].shape == env.observation_spaces["agent_2"].shape == compact_shape
    seen = Counter()
    for _ in range(200):
        obs, infos = env.reset()
        second = env.agents[1]
        seen[second] += 1
        assert set(obs) == set(infos) == {"agent_0", second}
        assert obs[second].shape == env.observation_spaces[second].shape
        obs, rewards, _, truncateds, _ = env.step({"agent_0": C.STAY, second: C.STAY})
        assert set(rewards) == {"agent_0", second} and set(truncateds) == {"agent_0", second, "__all__"}
    assert 70 < seen["agent_1"] < 130 and seen["agent_1"] + seen["agent_2"] == 200
    seat = env.seat_of_agent[1]
    if env.agents[1] == "agent_1":
        np.testing.assert_array_equal(obs["agent_1"], Observer(layout, "featurize_2019").encode(env.state)[0, seat])
    env.set_partner_share(0.0)
    assert all(env.reset()[1] and env.agents[1] == "agent_2" for _ in range(20))
    with pytest.raises(InvalidActionError, match=r"no action for .agent_2.; step\(\) needs one for each of"):
        env.step({"agent_0": C.STAY, "agent_1": C.STAY})
    with pytest.raises(ValueError, match=r"partner share must be a number in \[0, 1\]"):
        env.set_partner_share(1.5)
    with pytest.raises(ValueError, match="fixed agents"):
        OvercookedMultiAgentEnv({"layout": "cramped_room"}).set_partner_share(0.5)
