"""The batched sampler: GameBatch plays the same games as the per-game env, and BatchedGamesRunner
hands RLlib whole, consistent episode chunks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from bnash.config import PartnerConfig, PPOSettings, PPOTrainConfig
from bnash.env import constants as C
from bnash.env.layouts import load_layout
from bnash.env.observations.compact_features import num_features
from bnash.policies.artifact import EncodingSpec, save_policy
from bnash.policies.base import sample_actions
from bnash.policies.nets import NetSpec, PolicyNet
from bnash.train.batched_runner import BatchedGamesRunner
from bnash.train.game_batch import GameBatch
from bnash.train.multiagent_env import OvercookedMultiAgentEnv, set_partner_share_on_runner, set_shaping_factor_on_runner
from bnash.train.ppo import build_rllib_config

LAYOUT = "cramped_room"


def _row(batch: GameBatch, game: int, seat: int) -> int:
    """The learner-seat index of ``seat`` in ``game``."""
    return int(np.flatnonzero((batch.seat_game == game) & (batch.seat_index == seat))[0])


def test_a_batch_of_self_play_games_equals_one_env_per_game() -> None:
    games, steps = 4, 60
    config = {"layout": LAYOUT, "horizon_steps": steps, "shuffle_positions": False, "shaping_factor": 0.5}
    batch = GameBatch(config, games, seed=0)
    envs = [OvercookedMultiAgentEnv(config) for _ in range(games)]
    obs = batch.reset()
    env_obs = [env.reset()[0] for env in envs]
    assert batch.num_seats == 2 * games  # both seats of every game are the learner's
    rng = np.random.default_rng(1)
    for _ in range(steps):
        for g in range(games):
            for s in (0, 1):
                np.testing.assert_array_equal(obs[_row(batch, g, s)], env_obs[g][f"agent_{s}"])
        actions = rng.integers(0, C.NUM_ACTIONS, batch.num_seats)
        result = batch.step(actions)
        for g, env in enumerate(envs):
            joint = {f"agent_{s}": int(actions[_row(batch, g, s)]) for s in (0, 1)}
            env_obs_g, rewards, _, truncated, infos = env.step(joint)
            env_obs[g] = env_obs_g
            for s in (0, 1):
                assert result.rewards[_row(batch, g, s)] == pytest.approx(rewards[f"agent_{s}"])
            assert result.team_sparse[g] == infos["agent_0"]["sparse_reward"]
            assert result.episode_over == truncated["__all__"]
        obs = result.observations
    assert result.episode_over


def test_a_stay_partner_never_moves_and_the_learner_has_one_seat_per_game() -> None:
    batch = GameBatch({"layout": LAYOUT, "partner_noop_prob": 1.0, "seed": 0}, 6, seed=3)
    batch.reset()
    assert batch.num_seats == 6
    partner_seat = 1 - batch.seat_index
    start = batch.state.player_cell[np.arange(6), partner_seat].copy()
    rng = np.random.default_rng(0)
    for _ in range(30):
        batch.step(rng.integers(0, C.NUM_ACTIONS, 6))
    np.testing.assert_array_equal(batch.state.player_cell[np.arange(6), partner_seat], start)


def test_the_partner_share_decides_how_many_games_the_learner_plays_both_seats() -> None:
    config = {"layout": LAYOUT, "partner_noop_prob": 1.0, "partner_share": 0.0}
    batch = GameBatch(config, 50, seed=0)
    batch.reset()
    assert batch.num_seats == 100  # every game is self-play
    batch.set_partner_share(1.0)
    batch.reset()
    assert batch.num_seats == 50
    batch.set_partner_share(0.5)
    batch.reset()
    assert 50 < batch.num_seats < 100
    with pytest.raises(ValueError, match=r"partner share must be a number in \[0, 1\], got 2"):
        batch.set_partner_share(2)


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ({"partner_noop_prob": 0.5}, "'partner_policy' is required unless 'partner_noop_prob' is 1"),
        ({"partner_noop_prob": 1.5}, r"'partner_noop_prob' must be a number in \[0, 1\], got 1.5"),
        ({"partner_share": 0.5}, "'partner_share' needs a partner"),
        ({"colour": 1}, r"unknown key\(s\) \['colour'\]"),
    ],
)
def test_bad_batch_config_names_the_key(config: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        GameBatch({"layout": LAYOUT, **config}, 2)


def test_categorical_draws_follow_the_probabilities() -> None:
    probs = np.tile([0.1, 0.0, 0.6, 0.3, 0.0, 0.0], (200_000, 1))
    counts = np.bincount(sample_actions(probs, np.random.default_rng(0)), minlength=6) / len(probs)
    np.testing.assert_allclose(counts, probs[0], atol=0.005)


def _runner(games: int, horizon: int, partner: PartnerConfig | None = None) -> BatchedGamesRunner:
    cfg = PPOTrainConfig(train=PPOSettings(runner="batched", num_env_runners=0, num_envs_per_env_runner=games),
                         partner=partner or PartnerConfig())
    cfg.env.horizon_steps = horizon
    return BatchedGamesRunner(config=build_rllib_config(cfg, cfg.partner.policy))


def test_episode_chunks_continue_across_sample_calls_and_end_truncated() -> None:
    games, horizon = 3, 10
    runner = _runner(games, horizon)
    first = runner.sample(num_timesteps=games * 7)
    assert len(first) == 2 * games and all(len(e) == 7 and not e.is_done and e.t_started == 0 for e in first)
    second = runner.sample(num_timesteps=games * 7)
    ends, fresh = second[: 2 * games], second[2 * games:]
    assert [e.id_ for e in ends] == [e.id_ for e in first]  # the same episodes go on
    assert all(len(e) == 3 and e.t_started == 7 and e.is_truncated for e in ends)
    assert all(len(e) == 4 and e.t_started == 0 and not e.is_done for e in fresh)
    for before, after in zip(first, ends, strict=True):  # a chunk starts where the last one stopped
        np.testing.assert_array_equal(before.get_observations(-1), after.get_observations(0))
    metrics = runner.get_metrics()
    assert metrics["num_env_steps_sampled_lifetime"].peek() == 2 * games * 7  # game steps, not seat steps
    assert "sparse_return" in metrics and "shaped_return" in metrics


def test_recorded_log_probabilities_are_those_of_the_recorded_logits() -> None:
    episode = _runner(2, 20).sample(num_timesteps=40)[0]
    logits = torch.from_numpy(episode.get_extra_model_outputs("action_dist_inputs"))
    logp = torch.log_softmax(logits, dim=-1).gather(1, torch.from_numpy(episode.get_actions()).long()[:, None])[:, 0]
    np.testing.assert_allclose(episode.get_extra_model_outputs("action_logp"), logp.numpy(), rtol=1e-5, atol=1e-6)


def test_the_trainer_setters_reach_the_runners_batch(tmp_path: Path) -> None:
    layout = load_layout(LAYOUT)
    path = save_policy(tmp_path / "p.pt", PolicyNet(NetSpec("features", (num_features(layout),))),
                       EncodingSpec("features", LAYOUT), name="p", kind="ppo_sp")
    partner = PartnerConfig(kind="fixed", policy=str(path), noop_prob=0.25, share_schedule=[[0, 0.5]])
    runner = _runner(4, 10, partner)
    assert set_shaping_factor_on_runner(runner, value=0.25) == [0.25]
    assert set_partner_share_on_runner(runner, value=0.75) == [0.75]
    episodes = runner.sample(num_timesteps=40)
    assert 4 <= len(episodes) <= 8 and all(len(e) == 10 for e in episodes)


def test_with_a_partner_each_learner_seat_sees_and_earns_what_agent_0_does_in_the_env() -> None:
    games, steps = 6, 40
    config = {"layout": LAYOUT, "horizon_steps": steps, "shaping_factor": 1.0}
    batch = GameBatch({**config, "partner_noop_prob": 1.0}, games, seed=5)
    obs = batch.reset()
    assert set(batch.seat_index) == {0, 1}  # seats are shuffled per game
    envs = [OvercookedMultiAgentEnv(config) for _ in range(games)]
    for g, env in enumerate(envs):
        env.reset()
        env.set_state(batch.state.select([g]), seat_of_agent=(int(batch.seat_index[g]), 1 - int(batch.seat_index[g])))
    rng = np.random.default_rng(2)
    for _ in range(steps):
        actions = rng.integers(0, C.NUM_ACTIONS, games)
        result = batch.step(actions)
        for g, env in enumerate(envs):
            np.testing.assert_array_equal(obs[g], env.observe()["agent_0"])
            env_obs, rewards, *_ = env.step({"agent_0": int(actions[g]), "agent_1": C.STAY})
            assert result.rewards[g] == pytest.approx(rewards["agent_0"])
            np.testing.assert_array_equal(result.observations[g], env_obs["agent_0"])
        obs = result.observations
