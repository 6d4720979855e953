"""The Overcooked simulator as an RLlib ``MultiAgentEnv`` (new API stack, ray 2.61).

One env holds one game: a one-game :class:`~bnash.env.state.BatchState` stepped in place by the
numba kernel :func:`~bnash.env.dynamics.step_inplace` and encoded as one of the observation kinds of
:mod:`bnash.env.observations`. Two agents, ``agent_0`` and ``agent_1``, act every step.

A partner with its own encoding. ``partner_observation`` gives ``agent_1`` (the frozen partner's
seat) observations of another kind than ``observation``, e.g. a BC partner cloned on the 2019
features beside a learner on compact features.

Mixed partners (PPO_BC's schedule, Carroll et al.). With ``partner_share`` set, each reset draws
who plays beside ``agent_0``: ``agent_1`` (the partner) with probability ``partner_share``, else
``agent_2``, which a trainer maps to the learner itself (self-play); ``env.agents`` names the two
of the episode.

Seats. The layout's players 0 and 1 are *seats*. With ``shuffle_positions`` each reset puts
``agent_0`` in seat 1 and ``agent_1`` in seat 0 with probability 0.5, so a policy learns both
start positions. ``env.seat_of_agent[i]`` is the seat of ``agent_i``; actions, observations and
rewards go through that mapping, and every info dict carries ``"seat"``.

Reward of an agent = the team's sparse reward (20 per soup, whoever delivered it)
+ ``shaping_factor`` x the shaped reward that agent earned itself. The raw numbers are in the
infos (``"sparse_reward"``: the team's, ``"shaped_reward"``: the agent's own, unscaled), so
training code can log the sparse return apart from the shaped one.

Use it with RLlib by class, or by name after :func:`register_env`::

    config = (
        PPOConfig()
        .environment(OvercookedMultiAgentEnv, env_config={"layout": "cramped_room"})
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda aid, *a, **k: "shared")
    )

Annealing the shaping factor while training runs::

    algo.env_runner_group.foreach_env_runner(functools.partial(set_shaping_factor_on_runner, value=0.5))

RLlib 2.61 recreates an env from ``env_config`` after a failed step (with
``restart_failed_sub_environments``) and restarts failed env runners the same way; a recreated
env starts again from the config's ``shaping_factor``. Set the factor again every iteration.
"""

from __future__ import annotations

import math
import numbers
import operator
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from ray.rllib.env.multi_agent_env import MultiAgentEnv
from ray.rllib.utils.typing import MultiAgentDict

from bnash.env import constants as C
from bnash.env.dynamics import InvalidActionError, kernel_args, step_inplace
from bnash.env.layouts import Layout, LayoutError, load_layout
from bnash.env.observations import OBSERVATION_KINDS, Observation, Observer, check_kind
from bnash.env.state import TIMESTEP, BatchState, start_state

AGENT_IDS: tuple[str, str] = ("agent_0", "agent_1")
SELF_PLAY_TWIN = "agent_2"  # plays the second seat in the self-play episodes of a mixed-partner env
ENV_NAME = "bnash_overcooked"  # the name register_env() registers with Ray Tune
_IDENTITY_SEATS = (0, 1)  # agent_0 in seat 0, agent_1 in seat 1
_SWAPPED_SEATS = (1, 0)


# --- Settings ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class EnvSettings:
    """The validated ``env_config``.

    Attributes:
        layout: a layout name (2019 aliases accepted) or the path of a ``.layout`` file.
        horizon_steps: steps per episode; the episode truncates after this many.
        observation: an observation kind of :mod:`bnash.env.observations` (``"features"``,
            ``"grid"``, ``"featurize_2019"``, ...).
        partner_observation: the kind ``agent_1`` gets; None for ``observation``.
        partner_share: None for two fixed agents; else the probability, per episode, that
            ``agent_1`` rather than ``agent_2`` plays beside ``agent_0``.
        shaping_factor: weight of the agent's own shaped reward; >= 0.
        shuffle_positions: swap the agents' seats with probability 0.5 on each reset.
        seed: seeds the seat shuffle when no reset seed is given; None for OS entropy.
    """

    layout: str
    horizon_steps: int = C.DEFAULT_HORIZON_STEPS
    observation: Observation = Observation.features
    partner_observation: Observation | None = None
    partner_share: float | None = None
    shaping_factor: float = 1.0
    shuffle_positions: bool = True
    seed: int | None = None


ENV_CONFIG_KEYS: tuple[str, ...] = tuple(EnvSettings.__dataclass_fields__)


def parse_env_config(config: Mapping[str, Any]) -> EnvSettings:
    """Check a plain ``env_config`` dict (or RLlib ``EnvContext``) and return its settings.

    Raises:
        ValueError: naming the bad key and value, and what is allowed.
    """
    if not isinstance(config, Mapping):
        raise ValueError(f"env config must be a dict with keys {list(ENV_CONFIG_KEYS)}, got {type(config).__name__}")
    unknown = sorted(str(k) for k in config if k not in ENV_CONFIG_KEYS)
    if unknown:
        raise ValueError(f"env config has unknown key(s) {unknown}; allowed keys: {list(ENV_CONFIG_KEYS)}")
    if "layout" not in config:
        raise ValueError("env config needs 'layout': a layout name or the path of a .layout file")
    layout = config["layout"]
    if not isinstance(layout, str | os.PathLike):
        raise ValueError(f"env config 'layout' must be a layout name or a path, got {layout!r}")
    horizon = config.get("horizon_steps", C.DEFAULT_HORIZON_STEPS)
    if not _is_int(horizon) or horizon < 1:
        raise ValueError(f"env config 'horizon_steps' must be an integer >= 1, got {horizon!r}")
    observation = check_kind(config.get("observation", Observation.features), "env config 'observation'")
    partner_observation = config.get("partner_observation")
    if partner_observation is not None:
        try:
            partner_observation = Observation(partner_observation)
        except ValueError:
            raise ValueError(f"env config 'partner_observation' must be None or one of {list(OBSERVATION_KINDS)},"
                             f" got {partner_observation!r}") from None
    partner_share = config.get("partner_share")
    if partner_share is not None:
        partner_share = check_share(partner_share, "env config 'partner_share'")
    shuffle = config.get("shuffle_positions", True)
    if not isinstance(shuffle, bool | np.bool_):
        raise ValueError(f"env config 'shuffle_positions' must be True or False, got {shuffle!r}")
    seed = config.get("seed")
    if seed is not None and (not _is_int(seed) or seed < 0):
        raise ValueError(f"env config 'seed' must be None or an integer >= 0, got {seed!r}")
    return EnvSettings(
        layout=os.fspath(layout),
        horizon_steps=int(horizon),
        observation=observation,
        partner_observation=partner_observation,
        partner_share=partner_share,
        shaping_factor=check_shaping_factor(config.get("shaping_factor", 1.0), "env config 'shaping_factor'"),
        shuffle_positions=bool(shuffle),
        seed=None if seed is None else int(seed),
    )


def _is_int(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool | np.bool_)


def check_share(value: Any, what: str) -> float:
    """``value`` as a float if it is a number in [0, 1], else ValueError naming ``what``."""
    is_number = isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)
    if not is_number or not 0.0 <= value <= 1.0:
        raise ValueError(f"{what} must be a number in [0, 1], got {value!r}")
    return float(value)


def check_shaping_factor(value: Any, what: str) -> float:
    """``value`` as a float if it is a finite number >= 0, else ValueError naming ``what``."""
    is_number = isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)
    if not is_number or not math.isfinite(value) or value < 0:
        raise ValueError(f"{what} must be a finite number >= 0, got {value!r}")
    return float(value)


# --- The env ----------------------------------------------------------------------------------


class OvercookedMultiAgentEnv(MultiAgentEnv):
    """One Overcooked game for two agents; see the module docstring for seats and rewards.

    Args:
        config: the ``env_config`` (keys of :class:`EnvSettings`); RLlib passes an ``EnvContext``,
            whose ``worker_index`` and ``vector_index`` are mixed into every seed so that env
            runners seeded alike (RLlib's env checker resets every env with seed 42) still
            shuffle seats independently.

    Attributes:
        layout: the kitchen.
        horizon_steps: the episode length.
        shaping_factor: the current weight of shaped rewards (see :meth:`set_shaping_factor`).
        seat_of_agent: ``(seat of agent_0, seat of agent_1)``, ``(0, 1)`` or ``(1, 0)``.
        observation_spaces, action_spaces: per agent; ``Box`` float32 ``(num_features,)`` in
            [-1, 1] or ``Box`` uint8 ``(22, height, width)``, and ``Discrete(6)``.
    """

    def __init__(self, config: Mapping[str, Any] | None = None) -> None:
        super().__init__()
        self.settings = parse_env_config({} if config is None else config)
        try:
            self.layout: Layout = load_layout(self.settings.layout)
        except LayoutError as err:
            raise ValueError(f"env config 'layout': {err}") from err
        self.horizon_steps = self.settings.horizon_steps
        self.shaping_factor = self.settings.shaping_factor
        self._seed_stream = (int(getattr(config, "worker_index", 0) or 0), int(getattr(config, "vector_index", 0) or 0))

        self.partner_share = self.settings.partner_share
        self.possible_agents = [*AGENT_IDS, *([SELF_PLAY_TWIN] if self.partner_share is not None else [])]
        self.agents = list(AGENT_IDS)
        try:
            self._observers = {"learner": Observer(self.layout, self.settings.observation, self.horizon_steps)}
            partner_kind = self.settings.partner_observation or self.settings.observation
            self._observers["partner"] = (self._observers["learner"] if partner_kind == self.settings.observation
                                          else Observer(self.layout, partner_kind, self.horizon_steps))
        except LayoutError as err:
            raise ValueError(f"env config 'observation': {err}") from err
        spaces = {role: gym.spaces.Box(*obs.bounds, obs.shape, np.uint8 if obs.kind == Observation.grid else np.float32)
                  for role, obs in self._observers.items()}
        self._role = {"agent_0": "learner", "agent_1": "partner", SELF_PLAY_TWIN: "learner"}
        ids = [str(aid) for aid in self.possible_agents]
        observation_spaces: dict[Any, gym.Space[Any]] = {aid: spaces[self._role[aid]] for aid in ids}
        action_spaces: dict[Any, gym.Space[Any]] = {aid: gym.spaces.Discrete(C.NUM_ACTIONS) for aid in ids}
        self.observation_spaces, self.action_spaces = dict(observation_spaces), dict(action_spaces)
        # The old API stack's joint spaces; the new stack reads the per-agent dicts above.
        self.observation_space = gym.spaces.Dict(observation_spaces)
        self.action_space = gym.spaces.Dict(action_spaces)

        # The game, stepped in place: these buffers are reused on every step.
        self._state = start_state(self.layout)
        self._data = self._state.data
        self._start_row = self._data[0].copy()
        self._kernel_args = kernel_args(self.layout)
        self._actions = np.zeros((1, C.NUM_PLAYERS), dtype=np.int64)
        self._sparse = np.zeros((1, C.NUM_PLAYERS), dtype=np.int32)
        self._shaped = np.zeros((1, C.NUM_PLAYERS), dtype=np.int32)
        self.seat_of_agent: tuple[int, int] = _IDENTITY_SEATS
        self._needs_reset = True
        if self.settings.seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(self._mix_seed(self.settings.seed))

    # --- gymnasium / RLlib API ---

    # gymnasium's single-agent reset()/step() signatures differ from MultiAgentEnv's, which RLlib uses.
    def reset(  # type: ignore[override]
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[MultiAgentDict, MultiAgentDict]:
        """Start a new episode at the layout's start state and draw the seats.

        Returns:
            observations and infos (``{"seat": ...}``) for both agents.
        """
        super().reset(seed=None if seed is None else self._mix_seed(seed), options=options)
        self._data[0] = self._start_row
        swap = self.settings.shuffle_positions and self.np_random.random() < 0.5
        self.seat_of_agent = _SWAPPED_SEATS if swap else _IDENTITY_SEATS
        if self.partner_share is not None:
            with_partner = self.np_random.random() < self.partner_share
            self.agents = ["agent_0", "agent_1" if with_partner else SELF_PLAY_TWIN]
        self._needs_reset = False
        infos: MultiAgentDict = {aid: {"seat": seat} for aid, seat in zip(self.agents, self.seat_of_agent, strict=True)}
        return self.observe(), infos

    def step(  # type: ignore[override]
        self, action_dict: MultiAgentDict
    ) -> tuple[MultiAgentDict, MultiAgentDict, MultiAgentDict, MultiAgentDict, MultiAgentDict]:
        """Advance the game by one joint action ``{"agent_0": a0, "agent_1": a1}``, each in 0..5.

        Returns:
            observations, rewards, terminateds (always False), truncateds (True for both agents
            and ``"__all__"`` once ``horizon_steps`` steps are played) and infos, per agent.

        Raises:
            InvalidActionError: for a missing, unknown, non-integer or out-of-range action.
            RuntimeError: if called before :meth:`reset` or after the episode ended.
        """
        if self._needs_reset:
            raise RuntimeError("step() before reset() or after the episode was truncated; call reset() first")
        actions, agents = self._actions, [str(a) for a in self.agents]
        for agent, seat in zip(agents, self.seat_of_agent, strict=True):
            actions[0, seat] = _action_index(action_dict, agent, agents)
        if len(action_dict) != len(agents):
            unknown = sorted(str(k) for k in action_dict if k not in agents)
            raise InvalidActionError(f"unknown agent(s) {unknown}; agents of this episode: {agents}")
        bad = step_inplace(self._data, actions, *self._kernel_args, self._sparse, self._shaped)
        if bad >= 0:  # unreachable after _action_index; the kernel's own guard, kept loud
            raise InvalidActionError(f"actions {actions[0].tolist()} (by seat) are outside 0..{C.NUM_ACTIONS - 1}")

        sparse, shaped = self._sparse[0], self._shaped[0]
        team_sparse = float(sparse[0] + sparse[1])
        factor = self.shaping_factor
        rewards: MultiAgentDict = {}
        infos: MultiAgentDict = {}
        for agent, seat in zip(agents, self.seat_of_agent, strict=True):
            own_shaped = float(shaped[seat])
            rewards[agent] = team_sparse + factor * own_shaped
            infos[agent] = {"seat": seat, "sparse_reward": team_sparse, "shaped_reward": own_shaped}
        truncated = bool(self._data[0, TIMESTEP] >= self.horizon_steps)
        self._needs_reset = truncated
        terminateds: MultiAgentDict = {agents[0]: False, agents[1]: False, "__all__": False}
        truncateds: MultiAgentDict = {agents[0]: truncated, agents[1]: truncated, "__all__": truncated}
        return self.observe(), rewards, terminateds, truncateds, infos

    # --- bnash API ---

    def observe(self) -> MultiAgentDict:
        """Each agent's ego-centric observation of the current state, in a fresh array.

        Fresh because RLlib's episodes keep references to the arrays they are handed.
        """
        learner = self._observers["learner"].encode(self._state)
        second = str(self.agents[1])
        other = learner if self._role[second] == "learner" else self._observers["partner"].encode(self._state)
        seat0, seat1 = self.seat_of_agent
        return {"agent_0": learner[0, seat0], second: other[0, seat1]}

    def set_partner_share(self, value: float) -> None:
        """From the next reset on, play ``agent_1`` (not the self-play twin) with probability ``value``."""
        if self.partner_share is None:
            raise ValueError("this env has fixed agents; set env config 'partner_share' to mix partners")
        self.partner_share = check_share(value, "partner share")

    def set_shaping_factor(self, value: float) -> None:
        """Weight the agents' own shaped rewards by ``value`` (>= 0) from the next step on."""
        self.shaping_factor = check_shaping_factor(value, "shaping factor")

    @property
    def state(self) -> BatchState:
        """A copy of the current game, as a one-game batch in seat order."""
        return self._state.copy()

    def set_state(self, state: BatchState, seat_of_agent: tuple[int, int] | None = None) -> MultiAgentDict:
        """Continue the episode from ``state`` (one game of this layout, players in seat order).

        Args:
            state: the game to continue from; its timestep must be below ``horizon_steps``.
            seat_of_agent: new seats ``(0, 1)`` or ``(1, 0)``; None keeps the current ones.

        Returns:
            the agents' observations of ``state``.
        """
        if state.num_games != 1 or state.layout.rows != self.layout.rows:
            raise ValueError(f"set_state needs one game of layout {self.layout.name!r}, got {state!r}")
        if not 0 <= int(state.timestep[0]) < self.horizon_steps:
            raise ValueError(f"state timestep {int(state.timestep[0])} is outside 0..{self.horizon_steps - 1}")
        if seat_of_agent is not None:
            if tuple(seat_of_agent) not in (_IDENTITY_SEATS, _SWAPPED_SEATS):
                raise ValueError(f"seat_of_agent must be (0, 1) or (1, 0), got {seat_of_agent!r}")
            self.seat_of_agent = (int(seat_of_agent[0]), int(seat_of_agent[1]))
        self._data[:] = state.data
        self._needs_reset = False
        return self.observe()

    def _mix_seed(self, seed: int) -> int:
        return int(np.random.SeedSequence([int(seed), *self._seed_stream]).generate_state(1)[0])


def _action_index(action_dict: MultiAgentDict, agent: str, agents: list[str]) -> int:
    try:
        action = action_dict[agent]
    except KeyError:
        raise InvalidActionError(f"no action for {agent!r}; step() needs one for each of {agents}") from None
    try:
        index = operator.index(action)
    except TypeError:
        index = -1
    if not 0 <= index < C.NUM_ACTIONS:
        raise InvalidActionError(
            f"action of {agent!r} is {action!r}; actions are integers 0..{C.NUM_ACTIONS - 1}"
            f" ({', '.join(f'{i}={n}' for i, n in enumerate(C.ACTION_NAMES))})"
        )
    return index


# --- Reaching the envs of an RLlib env runner -------------------------------------------------


def envs_of_runner(env_runner: Any) -> list[Any]:
    """The Overcooked envs an RLlib env runner steps, unwrapped.

    In RLlib 2.61 a ``MultiAgentEnvRunner`` holds ``env_runner.env``, a ``SyncVectorMultiAgentEnv``
    whose list ``.envs`` has one ``gym.make`` wrapper per ``num_envs_per_env_runner``;
    ``.unwrapped`` of each is the env itself. bnash's ``BatchedGamesRunner`` holds one
    ``GameBatch``, which has the same setters. The local runner of a group with remote runners
    builds no env (``env_runner.env is None``), so it yields an empty list.
    """
    vector_env = getattr(env_runner, "env", None)
    if vector_env is None:
        return []
    if hasattr(vector_env, "set_shaping_factor"):  # a GameBatch: all of the runner's games
        return [vector_env]
    subs = getattr(vector_env, "envs", [vector_env])
    return [sub.unwrapped for sub in subs if isinstance(sub.unwrapped, OvercookedMultiAgentEnv)]


def set_shaping_factor_on_runner(env_runner: Any, value: float) -> list[float]:
    """Set the shaping factor of every Overcooked env of ``env_runner``; returns their factors.

    Meant for ``algo.env_runner_group.foreach_env_runner``, which calls it on the local and
    every remote runner and returns one list per runner (empty for a runner without envs)::

        algo.env_runner_group.foreach_env_runner(functools.partial(set_shaping_factor_on_runner, value=0.5))

    Evaluation runners are a separate group (``algo.eval_env_runner_group``).
    """
    envs = envs_of_runner(env_runner)
    for env in envs:
        env.set_shaping_factor(value)
    return [env.shaping_factor for env in envs]


def set_partner_share_on_runner(env_runner: Any, value: float) -> list[float]:
    """Set the partner share of every Overcooked env of ``env_runner`` (see the shaping factor's)."""
    envs = envs_of_runner(env_runner)
    for env in envs:
        env.set_partner_share(value)
    return [float(env.partner_share or 0.0) for env in envs]


# --- Registration -----------------------------------------------------------------------------


def make_env(env_config: Mapping[str, Any]) -> OvercookedMultiAgentEnv:
    """The env creator RLlib calls with the ``env_config`` (an ``EnvContext``)."""
    return OvercookedMultiAgentEnv(env_config)


def register_env(name: str = ENV_NAME) -> str:
    """Register :func:`make_env` with Ray Tune under ``name``, for ``config.environment(name)``.

    Passing the class itself, ``config.environment(OvercookedMultiAgentEnv, env_config=...)``,
    needs no registration.
    """
    from ray.tune.registry import register_env as tune_register_env

    tune_register_env(name, make_env)
    return name
