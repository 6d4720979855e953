"""Many Overcooked games stepped together, as the learner sees them: its seats in, rewards out.

A :class:`GameBatch` holds ``num_games`` games in one :class:`~bnash.env.state.BatchState`,
stepped by one call of the numba kernel :func:`~bnash.env.dynamics.step_inplace` and encoded by
one call of an :class:`~bnash.env.observations.Observer` per observation kind. It is what
:class:`bnash.train.batched_runner.BatchedGamesRunner` samples from; the per-game RLlib env
(:mod:`bnash.train.multiagent_env`) stays for the stock runner and for users' own RLlib code.

The same games as that env, in batch:

- Every game starts at the layout's start state and all games run in lockstep, so every episode of
  the batch starts and ends at the same step (they all last ``horizon_steps``).
- Seats. With ``shuffle_positions`` the learner's first seat is drawn per game and episode (seat 1
  with probability 0.5), as ``agent_0``'s is in the env.
- Who plays. In self-play both seats of every game are the learner's. With a frozen partner, the
  other seat is the partner's; with ``partner_share`` set, each game draws per episode whether the
  partner plays (probability ``partner_share``) or the learner plays both seats (the self-play
  twin of PPO_BC's schedule). So the number of learner seats, :attr:`num_seats`, can change from
  episode to episode.
- Reward of a learner seat = the team's sparse reward + ``shaping_factor`` x that seat's own shaped
  reward, exactly as in the env.

The frozen partner is a bnash policy file (a :class:`~bnash.policies.artifact.TorchPolicy`), mixed
with STAY at ``partner_noop_prob`` (PPO_noop^p); with no file it always stays. A population partner
(``partner_population``, Fictitious Co-Play) is a list of such files: each partnered game draws one
member per episode, with probabilities ``partner_weights``, and each member plays its games in one
forward pass.

A bias (``bias``: event -> reward, hidden-utility self-play) adds to each learner seat's reward its
own count of those events (:mod:`bnash.env.events`) times their rewards; it is reported apart, in
:attr:`BatchStep.bias`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from bnash.env import constants as C
from bnash.env.dynamics import kernel_args, step_inplace
from bnash.env.events import EVENTS, events
from bnash.env.layouts import load_layout
from bnash.env.observations import Observer
from bnash.env.state import CELL, DIR, HELD, TIMESTEP, BatchState, start_state
from bnash.policies.artifact import load_policy
from bnash.policies.base import sample_actions
from bnash.train.multiagent_env import EnvSettings, check_shaping_factor, check_share, parse_env_config

PARTNER_KEYS = ("partner_policy", "partner_noop_prob", "partner_population", "partner_weights")  # the frozen partner
BIAS_KEYS = ("bias", "bias_pot")  # env_config keys of the bias: {event: reward}, and the pot it counts at


@dataclass(frozen=True)
class GameBatchSettings:
    """The env's settings plus who the partner is (``partner_policies`` empty and noop 1: STAY) and
    the bias."""

    env: EnvSettings
    with_partner: bool = False
    partner_policies: tuple[str, ...] = ()
    partner_weights: tuple[float, ...] = ()  # normalised draw probabilities, one per partner policy
    partner_noop_prob: float = 0.0
    bias: tuple[float, ...] = ()  # reward per event, in EVENTS order; empty: no bias
    bias_pot: int | None = None


def check_weights(weights: Any, count: int, where: str) -> tuple[float, ...]:
    """``count`` draw weights, none negative and summing to a positive number, normalised.

    Raises:
        ValueError: naming them.
    """
    values = [float(w) for w in weights] if weights else [1.0] * count
    if len(values) != count:
        raise ValueError(f"{where} {list(weights)} has {len(values)} weights for {count} members: give one per member")
    if any(not np.isfinite(w) or w < 0 for w in values) or sum(values) <= 0:
        raise ValueError(f"{where} {list(weights)} must be numbers >= 0 with a positive sum")
    return tuple(w / sum(values) for w in values)


def parse_bias(config: Mapping[str, Any]) -> tuple[tuple[float, ...], int | None]:
    """The bias of an ``env_config``: rewards in :data:`~bnash.env.events.EVENTS` order, and the pot."""
    bias = config.get("bias") or {}
    unknown = sorted(str(k) for k in bias if k not in EVENTS)
    if unknown:
        raise ValueError(f"env config 'bias' has unknown event(s) {unknown}; events are {', '.join(EVENTS)}")
    pot = config.get("bias_pot")
    if pot is not None and (not isinstance(pot, int | np.integer) or pot < 0):
        raise ValueError(f"env config 'bias_pot' must be None or a pot index >= 0, got {pot!r}")
    rewards = tuple(float(bias.get(e, 0.0)) for e in EVENTS)
    return (rewards if any(rewards) else ()), (None if pot is None else int(pot))


def parse_batch_config(config: Mapping[str, Any]) -> GameBatchSettings:
    """The settings of an ``env_config``: the env's keys plus :data:`PARTNER_KEYS` and :data:`BIAS_KEYS`.

    A partner is present when any partner key is given; self-play otherwise.

    Raises:
        ValueError: naming the bad key and value, and what is allowed.
    """
    env = parse_env_config({k: v for k, v in config.items() if k not in PARTNER_KEYS + BIAS_KEYS})
    with_partner = any(k in config for k in PARTNER_KEYS)
    policy = config.get("partner_policy")
    population = [str(p) for p in config.get("partner_population") or []]
    noop = check_share(config.get("partner_noop_prob", 0.0), "env config 'partner_noop_prob'")
    if policy is not None and population:
        raise ValueError("env config gives both 'partner_policy' and 'partner_population': give one")
    policies = tuple(population) if population else (() if policy is None else (str(policy),))
    if with_partner and not policies and noop < 1.0:
        raise ValueError("env config 'partner_policy' is required unless 'partner_noop_prob' is 1")
    if env.partner_share is not None and not with_partner:
        raise ValueError("env config 'partner_share' needs a partner ('partner_policy' or 'partner_noop_prob')")
    weights = check_weights(config.get("partner_weights"), len(policies), "env config 'partner_weights'") \
        if policies else ()
    bias, pot = parse_bias(config)
    return GameBatchSettings(env, with_partner, policies, weights, noop, bias, pot)


@dataclass
class BatchStep:
    """What one step of the batch gives each learner seat (arrays of length :attr:`GameBatch.num_seats`)."""

    observations: np.ndarray  # (num_seats, *obs_shape), after the step
    rewards: np.ndarray  # (num_seats,) float32, sparse + shaping_factor x own shaped
    team_sparse: np.ndarray  # (num_games,) the team's sparse reward of this step
    shaped: np.ndarray  # (num_seats,) each seat's own shaped reward, unscaled
    team_shaped: np.ndarray  # (num_games,) both players' shaped reward, unscaled
    episode_over: bool  # every game reached horizon_steps
    bias: np.ndarray | None = None  # (num_seats,) each seat's bias reward (included in rewards); None: no bias


class GameBatch:
    """``num_games`` games of one layout for one learner, with an optional frozen partner.

    Args:
        config: an ``env_config`` (see :func:`parse_batch_config`).
        num_games: games stepped together.
        seed: seeds the seat draws, who plays, and the partner's action sampling.

    Attributes:
        num_seats: learner seats of the current episode; ``seat_game[i]``, ``seat_index[i]`` are
            the game and the seat (0 or 1) of learner seat i.
        single_observation_space, single_action_space: one seat's spaces (what RLlib builds the
            module from).
    """

    def __init__(self, config: Mapping[str, Any], num_games: int, seed: int | None = None) -> None:
        if num_games < 1:
            raise ValueError(f"num_games must be at least 1, got {num_games}")
        self.settings = parse_batch_config(config)
        env = self.settings.env
        self.layout = load_layout(env.layout)
        self.num_games = num_games
        self.horizon_steps = env.horizon_steps
        self.shaping_factor = env.shaping_factor
        self.partner_share = env.partner_share
        self.rng = np.random.default_rng(seed)
        self.observer = Observer(self.layout, env.observation, env.horizon_steps)
        self._partners = [load_policy(p) for p in self.settings.partner_policies]
        self._partner_weights = np.asarray(self.settings.partner_weights, dtype=np.float64)
        # One observer per observation kind the partners read (the learner's own where they match).
        self._observers: dict[str, Observer] = {env.observation: self.observer}
        for partner in self._partners:
            kind = partner.encoding.observation
            if kind not in self._observers:
                self._observers[kind] = Observer(self.layout, kind, env.horizon_steps)
        self._bias = np.asarray(self.settings.bias, dtype=np.float32)
        low, high = self.observer.bounds
        self.single_observation_space = gym.spaces.Box(
            low, high, self.observer.shape, np.uint8 if self.observer.kind == "grid" else np.float32)
        self.single_action_space: gym.spaces.Discrete = gym.spaces.Discrete(C.NUM_ACTIONS)
        # One entry per game, as a gymnasium VectorEnv has (RLlib's connectors read them).
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_games)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_games)
        self._state = start_state(self.layout, num_games)
        self._start = self._state.data.copy()
        self._kernel_args = kernel_args(self.layout)
        self._actions = np.zeros((num_games, C.NUM_PLAYERS), dtype=np.int64)
        self._sparse = np.zeros((num_games, C.NUM_PLAYERS), dtype=np.int32)
        self._shaped = np.zeros((num_games, C.NUM_PLAYERS), dtype=np.int32)
        self.seat_game = self.seat_index = self._partner_game = self._partner_seat = np.zeros(0, dtype=np.int64)
        self.partner_member = np.zeros(0, dtype=np.int64)  # the population member of each partnered game

    @property
    def num_seats(self) -> int:
        return len(self.seat_game)

    @property
    def state(self) -> BatchState:
        """A copy of the games, players in seat order."""
        return self._state.copy()

    @property
    def unwrapped(self) -> GameBatch:  # what RLlib's callbacks are handed as ``env``
        return self

    def reset(self) -> np.ndarray:
        """Start every game again and draw seats and who plays; returns the learner seats' observations."""
        self._state.data[:] = self._start
        games = np.arange(self.num_games)
        first = (self.rng.random(self.num_games) < 0.5).astype(np.int64) if self.settings.env.shuffle_positions \
            else np.zeros(self.num_games, dtype=np.int64)
        if not self.settings.with_partner:
            partnered = np.zeros(self.num_games, dtype=bool)
        elif self.partner_share is None:
            partnered = np.ones(self.num_games, dtype=bool)
        else:
            partnered = self.rng.random(self.num_games) < self.partner_share
        twin = ~partnered  # games where the learner plays both seats
        self.seat_game = np.concatenate([games, games[twin]])
        self.seat_index = np.concatenate([first, 1 - first[twin]])
        self._partner_game, self._partner_seat = games[partnered], 1 - first[partnered]
        count = len(self._partner_game)
        self.partner_member = self.rng.choice(len(self._partners), size=count, p=self._partner_weights) \
            if len(self._partners) > 1 else np.zeros(count, dtype=np.int64)
        return self.observe()

    def observe(self) -> np.ndarray:
        """``(num_seats, *obs_shape)`` each learner seat's ego-centric observation, in a fresh array."""
        return self.observer.encode(self._state)[self.seat_game, self.seat_index]

    def step(self, seat_actions: np.ndarray) -> BatchStep:
        """Advance every game by one step: the learner seats play ``seat_actions``, the partner its own."""
        actions = self._actions
        actions[self.seat_game, self.seat_index] = seat_actions
        if len(self._partner_game):
            actions[self._partner_game, self._partner_seat] = self._partner_actions()
        data = self._state.data
        held_before = data[:, HELD:HELD + 2].copy() if len(self._bias) else None
        step_inplace(data, actions, *self._kernel_args, self._sparse, self._shaped)
        team = self._sparse.sum(axis=1).astype(np.float32)
        own = self._shaped[self.seat_game, self.seat_index].astype(np.float32)
        rewards = team[self.seat_game] + np.float32(self.shaping_factor) * own
        bias = None
        if held_before is not None:
            counts = events(self.layout, held_before, data[:, HELD:HELD + 2], data[:, CELL:CELL + 2],
                            data[:, DIR:DIR + 2], self._sparse, self._shaped, self.settings.bias_pot)
            bias = (counts @ self._bias)[self.seat_game, self.seat_index]
            rewards = rewards + bias
        over = bool(data[0, TIMESTEP] >= self.horizon_steps)
        return BatchStep(self.observe(), rewards, team, own, self._shaped.sum(axis=1).astype(np.float32), over, bias)

    def _partner_actions(self) -> np.ndarray:
        count = len(self._partner_game)
        if not self._partners:
            return np.full(count, C.STAY, dtype=np.int64)
        encoded = {kind: obs.encode(self._state) for kind, obs in self._observers.items()
                   if any(p.encoding.observation == kind for p in self._partners)}
        probs = np.empty((count, C.NUM_ACTIONS), dtype=np.float64)
        for m in np.unique(self.partner_member):
            rows = np.flatnonzero(self.partner_member == m)
            partner = self._partners[m]
            obs = encoded[partner.encoding.observation][self._partner_game[rows], self._partner_seat[rows]]
            with torch.no_grad():
                logits = partner.net.logits(torch.from_numpy(np.ascontiguousarray(obs)))
                probs[rows] = torch.softmax(logits, dim=-1).numpy().astype(np.float64)
        actions = sample_actions(probs, self.rng)
        noop = self.settings.partner_noop_prob
        if noop > 0.0:
            actions[self.rng.random(count) < noop] = C.STAY
        return actions

    def set_shaping_factor(self, value: float) -> None:
        """Weight the seats' own shaped rewards by ``value`` (>= 0) from the next step on."""
        self.shaping_factor = check_shaping_factor(value, "shaping factor")

    def set_partner_share(self, value: float) -> None:
        """From the next reset on, a game has the partner (not the self-play twin) with probability ``value``."""
        if self.partner_share is None:
            raise ValueError("this batch has fixed players; set env config 'partner_share' to mix partners")
        self.partner_share = check_share(value, "partner share")

    def close(self) -> None:
        """Nothing to release; RLlib closes its envs."""
