"""An RLlib env runner that steps all its games at once: :class:`BatchedGamesRunner`.

Why. RLlib 2.61's stock runners spend nearly all of a sampling step in per-game, per-agent Python:
episode bookkeeping (``add_env_step``, ``validate``), about ten metric logs per game step, and the
default env-to-module and module-to-env connectors. bnash's simulator steps a batch of games in
one numba call, so the stock path hides it (docs/design/training_throughput.md has the profile).

What it does instead, per step of the batch: one :class:`~bnash.train.game_batch.GameBatch` step
(all games, one kernel call, one encoder call), one forward pass of the learner's RLModule over
every learner seat, one categorical draw for all seats. The per-step data go into numpy buffers;
at the end of a ``sample()`` call, and at each episode end, they become one
:class:`~ray.rllib.env.single_agent_episode.SingleAgentEpisode` per learner seat. An episode cut by
the end of a ``sample()`` call continues in the next call under the same id, as RLlib's own runner
does. The learner sees ordinary single-agent episodes, so RLlib's PPO learner, its GAE connector and
its checkpoints are untouched.

What it does not do: it calls no per-step or per-episode callbacks and runs no env-to-module or
module-to-env connectors (bnash configures none). It logs the env-runner metrics PPO reads
(env steps sampled, per sample and lifetime, counted in game steps as the stock runner does for
multi-agent envs), the episode return, and bnash's ``sparse_return`` and ``shaped_return``; with a
bias, also ``bias_return``, each game's bias reward summed over its learner seats, apart from the
team's returns.

Use it with a single-agent PPO config (the learner module is RLlib's default module)::

    config.environment(env=BATCHED_ENV, env_config=...).env_runners(env_runner_cls=BatchedGamesRunner,
                                                                    num_envs_per_env_runner=32)

``num_envs_per_env_runner`` is the number of games per runner.
"""

from __future__ import annotations

import uuid
from typing import Any

import numpy as np
import torch
from ray.rllib.core.columns import Columns
from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
from ray.rllib.env.single_agent_episode import SingleAgentEpisode
from ray.rllib.utils.metrics import EPISODE_LEN_MEAN, EPISODE_RETURN_MEAN

from bnash.env import constants as C
from bnash.policies.base import sample_actions
from bnash.train.game_batch import GameBatch

BATCHED_ENV = "bnash_game_batch"  # config.env for this runner: it builds its own GameBatch
METRICS_WINDOW = 100  # episodes the sparse and shaped returns are averaged over


class _Chunk:
    """The part of the current episode not yet handed to the learner, per learner seat."""

    def __init__(self, first_obs: np.ndarray, t_started: int, ids: list[str], max_steps: int) -> None:
        seats = len(first_obs)
        self.t_started, self.ids, self.steps = t_started, ids, 0
        self.obs = np.empty((max_steps + 1, *first_obs.shape), dtype=first_obs.dtype)
        self.obs[0] = first_obs
        self.actions = np.empty((max_steps, seats), dtype=np.int64)
        self.logp = np.empty((max_steps, seats), dtype=np.float32)
        self.dist_inputs = np.empty((max_steps, seats, C.NUM_ACTIONS), dtype=np.float32)
        self.rewards = np.empty((max_steps, seats), dtype=np.float32)

    def add(self, obs: np.ndarray, actions: np.ndarray, logp: np.ndarray, dist_inputs: np.ndarray,
            rewards: np.ndarray) -> None:
        t = self.steps
        self.actions[t], self.logp[t], self.dist_inputs[t], self.rewards[t] = actions, logp, dist_inputs, rewards
        self.obs[t + 1] = obs
        self.steps += 1

    def episodes(self, truncated: bool, spaces: tuple[Any, Any]) -> list[SingleAgentEpisode]:
        n = self.steps
        return [
            SingleAgentEpisode(
                id_=self.ids[s],
                # RLlib's hints say lists; its lookback buffers take arrays as they are (finalized).
                observations=self.obs[: n + 1, s].copy(),  # type: ignore[arg-type]
                actions=self.actions[:n, s].copy(),  # type: ignore[arg-type]
                rewards=self.rewards[:n, s].copy(),  # type: ignore[arg-type]
                extra_model_outputs={
                    Columns.ACTION_LOGP: self.logp[:n, s].copy(),
                    Columns.ACTION_DIST_INPUTS: self.dist_inputs[:n, s].copy(),
                },
                infos=[{}] * (n + 1),
                terminated=False,
                truncated=truncated,
                t_started=self.t_started,
                len_lookback_buffer=0,
                observation_space=spaces[0],
                action_space=spaces[1],
            ).to_numpy()
            for s in range(len(self.ids))
        ]


class BatchedGamesRunner(SingleAgentEnvRunner):
    """A ``SingleAgentEnvRunner`` whose env is a :class:`GameBatch`; see the module docstring."""

    env: GameBatch  # type: ignore[assignment]  # not a gymnasium VectorEnv: the batch has what RLlib reads

    def make_env(self) -> None:
        env_config = dict(self.config.env_config)
        self.env = GameBatch(env_config, self.config.num_envs_per_env_runner, seed=self._seed)
        self.num_envs = self.env.num_games
        self._needs_initial_reset = True
        self._chunk: _Chunk | None = None
        self._returns = np.zeros(0)  # per learner seat, this episode so far
        self._sparse = np.zeros(0)  # per game
        self._shaped = np.zeros(0)  # per game, both players
        self._bias = np.zeros(0)  # per game, its learner seats' bias reward
        self._torch_rng = torch.Generator().manual_seed(int(self._seed or 0))

    def assert_healthy(self) -> None:
        assert self.env is not None and self.module is not None

    def _sample(self, *, num_timesteps: int | None = None, num_episodes: int | None = None, explore: bool,
                random_actions: bool = False, force_reset: bool = False) -> list[SingleAgentEpisode]:
        """``num_timesteps`` game steps in all (rounded up to whole batch steps), or ``num_episodes`` episodes per game."""
        batch = self.env
        if force_reset or num_episodes is not None or self._chunk is None:
            self._start_episode()
        steps = self._steps_wanted(num_timesteps, num_episodes)
        done: list[SingleAgentEpisode] = []
        episodes_ended = 0
        for _ in range(steps):
            assert self._chunk is not None
            actions, logp, dist_inputs = self._act(self._chunk.obs[self._chunk.steps], explore, random_actions)
            result = batch.step(actions)
            self._chunk.add(result.observations, actions, logp, dist_inputs, result.rewards)
            self._returns += result.rewards
            self._sparse += result.team_sparse
            self._shaped += result.team_shaped
            if result.bias is not None:
                np.add.at(self._bias, batch.seat_game, result.bias)
            if result.episode_over:
                done += self._chunk.episodes(truncated=True, spaces=self._spaces())
                self._log_episodes()
                episodes_ended += batch.num_games
                self._start_episode()
        assert self._chunk is not None
        if self._chunk.steps:  # the ongoing episode's chunk; the episode goes on in the next call
            done += self._chunk.episodes(truncated=False, spaces=self._spaces())
            self._chunk = _Chunk(self._chunk.obs[self._chunk.steps], self._chunk.t_started + self._chunk.steps,
                                 self._chunk.ids, self._max_chunk_steps())
        if num_episodes is not None:
            self._chunk = None  # the next call starts fresh episodes, as RLlib's runner does
        game_steps = steps * batch.num_games
        self._log_env_steps(metric=self._metrics_num_env_steps_sampled, num_steps=game_steps)
        self._increase_sampled_metrics(game_steps, episodes_ended)
        return done

    def _steps_wanted(self, num_timesteps: int | None, num_episodes: int | None) -> int:
        if num_episodes is not None:
            return self.env.horizon_steps * -(-num_episodes // self.env.num_games)
        return max(1, -(-int(num_timesteps or 0) // self.env.num_games))

    def _max_chunk_steps(self) -> int:
        return self.env.horizon_steps

    def _spaces(self) -> tuple[Any, Any]:
        return self.env.single_observation_space, self.env.single_action_space

    def _start_episode(self) -> None:
        obs = self.env.reset()
        seats = self.env.num_seats
        self._chunk = _Chunk(obs, 0, [uuid.uuid4().hex for _ in range(seats)], self._max_chunk_steps())
        self._returns = np.zeros(seats)
        self._sparse = np.zeros(self.env.num_games)
        self._shaped = np.zeros(self.env.num_games)
        self._bias = np.zeros(self.env.num_games)

    def _act(self, obs: np.ndarray, explore: bool, random_actions: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Actions, their log-probabilities and the logits, for every learner seat."""
        seats = len(obs)
        if random_actions:
            logits = np.zeros((seats, C.NUM_ACTIONS), dtype=np.float32)
        else:
            assert self.module is not None  # make_module built it
            with torch.no_grad():
                batch = {Columns.OBS: torch.from_numpy(np.ascontiguousarray(obs))}
                out = self.module.forward_exploration(batch) if explore else self.module.forward_inference(batch)
                logits = out[Columns.ACTION_DIST_INPUTS].numpy()
        log_probs = logits - logits.max(axis=1, keepdims=True)
        log_probs -= np.log(np.exp(log_probs).sum(axis=1, keepdims=True))
        if explore or random_actions:
            actions = sample_actions(np.exp(log_probs.astype(np.float64)), self.env.rng)
        else:
            actions = logits.argmax(axis=1)
        logp = log_probs[np.arange(seats), actions].astype(np.float32)
        return actions, logp, logits.astype(np.float32)

    def _log_episodes(self) -> None:
        """Each finished game's sparse and shaped return (as the stock runner's callback logs them),
        and each learner seat's return."""
        log = self.metrics.log_value
        for sparse, shaped in zip(self._sparse, self._shaped, strict=True):
            log("sparse_return", float(sparse), reduce="mean", window=METRICS_WINDOW)
            log("shaped_return", float(shaped), reduce="mean", window=METRICS_WINDOW)
        if len(self.env.settings.bias):
            for bias in self._bias:
                log("bias_return", float(bias), reduce="mean", window=METRICS_WINDOW)
        for ret in self._returns:
            log(EPISODE_RETURN_MEAN, float(ret), reduce="mean", window=METRICS_WINDOW)
        log(EPISODE_LEN_MEAN, float(self.env.horizon_steps), reduce="mean", window=METRICS_WINDOW)

    def get_metrics(self) -> dict[str, Any]:
        # The episodes are logged as they end (_log_episodes); nothing is kept for the base class.
        return self.metrics.reduce()

