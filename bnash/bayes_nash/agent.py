"""The Bayes-Nash agent: HMM type inference plus Pareto-optimal Nash play, as a common Policy.

Each step, for each game of the batch:

- ``observe`` updates the belief over types with the human's last action: the emission of type θ
  is its human policy's probability of that action, floored (:mod:`bnash.bayes_nash.hmm`);
- ``act`` takes the most likely type θ* (or the whole belief, ``type_selection="expected"``) and
  plans: a k x k game of sampled action sequences, bootstrapped at the horizon by the type's critic
  (``leaf_value="critic"``) and clipped at the episode's end, a Pareto-optimal pure equilibrium,
  the robot's first action. It replans every ``replan_every`` steps and plays its plan open-loop
  in between. Every game that needs a plan at a step is planned in one
  :func:`bnash.bayes_nash.planner.decide_batch` call, each from its own random stream, and every
  (type, role) policy of a rollout step in one stacked pass (``planning="batched"``, the default);
  ``planning="per_game"`` is the first waves' loop of :func:`bnash.bayes_nash.planner.decide`
  calls on the caller's generator, kept to measure against and to reproduce their numbers.

The beliefs of all games are filtered together (:class:`bnash.bayes_nash.hmm.BatchBeliefTracker`).

**Ablations** (``ablation``), each removing one part of the agent:

- ``k1``: one sequence per player, so no game: the agent plays the likely type's robot policy
  (type switching only);
- ``best_response``: the robot row with the best mean payoff, ignoring equilibria;
- ``oracle``: the belief is pinned to ``true_type``, the partner's real type (for partners that
  are one of the types' human policies).

A single fixed type is the type set of one type; ``leaf_value="none"`` is the paper's game.

The agent can sit in either seat and play with any partner. Per-episode diagnostics (belief trace,
chosen types, equilibrium counts, fallback rate, decision time) come from :meth:`diagnostics`;
the caller logs them.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from bnash.bayes_nash.hmm import BatchBeliefTracker, TypeHMM
from bnash.bayes_nash.planner import (
    EQUILIBRIUM_MODES,
    LEAF_VALUES,
    TYPE_SELECTIONS,
    Decision,
    Equilibrium,
    LeafValue,
    PartnerRule,
    PlanSettings,
    TypeSelection,
    TypeStacks,
    decide,
    decide_batch,
)
from bnash.bayes_nash.type_set import PartnerType
from bnash.env.state import BatchState
from bnash.policies.base import Policy
from bnash.policies.unstuck import StuckHistory, UnstuckPolicy, without_stuck


class Ablation(StrEnum):
    """Which part of the agent an ablation removes (see the module docstring)."""

    none = "none"  # the whole agent
    k1 = "k1"  # the game: one sequence per player, the likely type's robot policy
    best_response = "best_response"  # the equilibria: the robot row with the best mean payoff
    oracle = "oracle"  # the inference: the belief pinned to true_type


ABLATIONS = tuple(a.value for a in Ablation)


class Planning(StrEnum):
    """How the games of a batch that need a plan at a step are planned."""

    batched = "batched"  # all in one decide_batch call, each game from its own random stream
    per_game = "per_game"  # the first waves' path: one decide call per game, all from the caller's generator


PLANNINGS = tuple(p.value for p in Planning)


class HumanRule(StrEnum):
    """How the filter and the rollouts read a type's human model that is played with the 2019
    unstuck rule (BC and H_proxy, :mod:`bnash.policies.unstuck`)."""

    # The model's own distribution, in the filter and the rollouts. The default: a type models a human,
    # and the unstuck rule is a device for playing clones. In the 2019 trials a human takes an action the rule would remove in
    # 41.4% (train) and 40.6% (test) of steps (benchmarks/results/stuck_rule_trials.md): under the rule,
    # a real human's waiting would read as impossible.
    base = "base"
    # As the model plays: the rule applied on the partner's observed history, in the filter's scores and
    # in the rollouts (which go on from that history). Right when the partner is such a model, as
    # H_proxy is in the evaluations; batched planning only.
    played = "played"


HUMAN_RULES = tuple(r.value for r in HumanRule)


@dataclass
class BayesNashSettings:
    """The agent's parameters (the Hydra schema ``agent: bayes_nash`` uses the same fields)."""

    k: int = 4  # sequences sampled per player: the game is k x k
    plan_steps: int = 10  # H, steps per sampled sequence: the plan's horizon
    stay_prob: float = 0.95  # ρ, the HMM's probability that the type stays the same each step
    floor: float = 0.1  # ε, emission floor: e = (1 - ε) π(a) + ε / 6
    prior: list[float] | None = None  # prior over the types; None: uniform
    replan_every: int = 1  # replan after this many steps (1: every step)
    equilibrium: Equilibrium = Equilibrium.pure  # pure (the paper's) or mixed (pygambit's vertex enumeration)
    leaf_value: LeafValue = LeafValue.critic  # critic: add the type's critic at the horizon; none: the paper's H-step sums
    leaf_discount: float = 0.99  # γ on the leaf value, γ^H V(s_H): the critics' training γ
    leaf_scale: float = 1.0  # weight of the leaf value (1: the critic's own units, the team's sparse return)
    type_selection: TypeSelection = TypeSelection.argmax  # argmax: the most likely type (the paper); expected: the belief
    ablation: Ablation = Ablation.none  # none, k1 (no game), best_response (no equilibria), oracle (belief = true_type)
    true_type: str | None = None  # the partner's real type, if it is one: for oracle and the belief's accuracy
    # batched: one call for the batch, each game on its own stream; per_game: the first waves' loop, kept to
    # measure against and to reproduce the numbers published before the batched planner (its draws differ).
    planning: Planning = Planning.batched
    human_rule: HumanRule = HumanRule.base  # base: the human models' own distributions; played: with their unstuck rule

    def check(self) -> None:
        """Raise ValueError naming any value outside its range."""
        for name, value, allowed in (("leaf_value", self.leaf_value, LEAF_VALUES),
                                     ("type_selection", self.type_selection, TYPE_SELECTIONS),
                                     ("ablation", self.ablation, ABLATIONS),
                                     ("planning", self.planning, PLANNINGS),
                                     ("human_rule", self.human_rule, HUMAN_RULES)):
            if value not in allowed:
                raise ValueError(f"{name} must be one of {list(allowed)}, got {value!r}")
        if not 0.0 <= self.leaf_discount <= 1.0:
            raise ValueError(f"leaf_discount (γ) must be in [0, 1], got {self.leaf_discount}")
        if self.leaf_scale < 0:
            raise ValueError(f"leaf_scale must be >= 0, got {self.leaf_scale}")
        if self.human_rule == HumanRule.played and self.planning == Planning.per_game:
            raise ValueError("human_rule=played needs planning=batched (per_game is kept as the first waves ran it)")
        if self.ablation == "oracle" and not self.true_type:
            raise ValueError("ablation=oracle needs true_type: the name of the partner's real type")
        if self.k < 1:
            raise ValueError(f"k must be >= 1, got {self.k}")
        if self.plan_steps < 1:
            raise ValueError(f"plan_steps (H) must be >= 1, got {self.plan_steps}")
        if self.replan_every < 1 or self.replan_every > self.plan_steps:
            raise ValueError(f"replan_every must be in [1, plan_steps={self.plan_steps}], got {self.replan_every}")
        if self.equilibrium not in EQUILIBRIUM_MODES:
            raise ValueError(f"equilibrium must be one of {EQUILIBRIUM_MODES}, got {self.equilibrium!r}")
        for name in ("stay_prob", "floor"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value}")



@dataclass
class _GameRecord:
    """What the agent remembers of one game in the batch during an episode (its belief lives in
    the agent's :class:`~bnash.bayes_nash.hmm.BatchBeliefTracker`)."""

    stream: np.random.Generator | None = None  # the game's own random stream (planning="batched")
    last_timestep: int = -1  # the timestep the agent last acted on in this game (-1: not yet)
    plan: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    chosen_types: list[int] = field(default_factory=list)
    num_equilibria: list[int] = field(default_factory=list)
    num_pareto: list[int] = field(default_factory=list)
    constant_games: int = 0
    identical_rows: int = 0
    spreads: list[float] = field(default_factory=list)
    distinct_sequences: list[int] = field(default_factory=list)
    fallbacks: int = 0
    decisions: int = 0
    decision_s: list[float] = field(default_factory=list)


def game_streams(rng: np.random.Generator, num_games: int) -> list[np.random.Generator]:
    """``num_games`` independent generators spawned from ``rng``'s seed sequence
    (``SeedSequence.spawn``): a function of ``rng``'s seed and how many it has spawned so far,
    not of its draws. A generator without a seed sequence seeds them from one draw of its own."""
    try:
        return list(rng.spawn(num_games))
    except TypeError:  # a bit generator built from a raw state has no seed sequence to spawn from
        seed = np.random.SeedSequence(int(rng.integers(2**63)))
        return [np.random.default_rng(child) for child in seed.spawn(num_games)]


class BayesNashAgent(Policy):
    """The robot of the paper. Its types' policies must be trained for the layout it plays.

    With ``planning="batched"`` (``bnash play``'s default) the games of a batch that need a plan at a step are
    planned in one :func:`~bnash.bayes_nash.planner.decide_batch` call, each game from its own
    stream spawned from the generator of the first :meth:`act` after :meth:`reset`; so a game's
    plans do not depend on the other games of the batch. Games may be at different timesteps, and
    a game whose timestep goes back (its slot started a new episode) starts again from the prior
    with no plan; a game whose timestep jumps ahead drops its open-loop plan and replans.

    Args:
        types: the type set (at least one).
        settings: k, H, ρ, ε, prior, replan_every, equilibrium mode.
        layout_name: the layout it plays; every type's policies are checked against it.
    """

    history_free = False  # its action_probs follows the belief, so the episode so far

    def __init__(self, types: Sequence[PartnerType], settings: BayesNashSettings, layout_name: str,
                 name: str = "bayes_nash", horizon_steps: int = 400) -> None:
        settings.check()
        if not types:
            raise ValueError("the type set is empty: give at least one type")
        prior = settings.prior if settings.prior is not None else [1.0] * len(types)
        if len(prior) != len(types):
            raise ValueError(f"prior has {len(prior)} entries for {len(types)} types")
        for t in types:
            for role, policy in (("robot", t.robot), ("human", t.human)):
                try:
                    policy.check_layout(layout_name)
                except ValueError as err:
                    raise ValueError(f"type {t.name!r}, {role} policy: {err}") from err
        names = [t.name for t in types]
        if settings.ablation == "oracle" and settings.true_type not in names:
            raise ValueError(f"true_type {settings.true_type!r} is not in the type set {names}")
        if settings.leaf_value == "critic":
            for t in types:
                if not getattr(t.robot, "has_critic", False):
                    raise ValueError(
                        f"leaf_value=critic: type {t.name!r} has a robot policy without a trained value head"
                        f" ({t.robot.name}); use leaf_value=none or a PPO policy as its robot"
                    )
        self.types = list(types)
        self.settings = settings
        self.horizon_steps = int(horizon_steps)
        k = 1 if settings.ablation == "k1" else settings.k
        self.plan_settings = PlanSettings(
            k=k, plan_steps=settings.plan_steps, equilibrium=settings.equilibrium, leaf_value=settings.leaf_value,
            leaf_discount=settings.leaf_discount, leaf_scale=settings.leaf_scale,
            solver="best_response" if settings.ablation == "best_response" else "nash",
        )
        self._pairs = [(t.robot, t.human) for t in self.types]
        self._stacks = TypeStacks.of(self._pairs)  # batched planning: every (type, role) of a step in one pass
        self._true = names.index(settings.true_type) if settings.true_type in names else None
        self.hmm = TypeHMM(prior=tuple(prior), stay_prob=settings.stay_prob, floor=settings.floor)
        self.layout_name = layout_name
        self.name = name
        self._games: list[_GameRecord] = []
        self._beliefs: BatchBeliefTracker | None = None
        # human_rule=played: the rule's window of each type whose human model plays it, and the
        # partner's observed history for each window.
        self._rule_windows = {theta: t.human.window for theta, t in enumerate(self.types)
                              if isinstance(t.human, UnstuckPolicy) and settings.human_rule == HumanRule.played}
        self._partner_history: dict[int, StuckHistory] = {}

    def sibling(self) -> BayesNashAgent:
        """A fresh agent with the same settings that shares this one's type policies (history-free,
        so sharing is safe), so that :func:`act_together` can plan both agents' games in one call."""
        assert self.layout_name is not None  # set from the constructor's layout_name
        return BayesNashAgent(self.types, self.settings, self.layout_name, self.name, self.horizon_steps)

    @property
    def type_names(self) -> list[str]:
        return [t.name for t in self.types]

    def reset(self) -> None:
        self._games = []
        self._beliefs = None
        self._partner_history = {}
        for t in self.types:
            t.robot.reset()
            t.human.reset()

    def _records(self, num_games: int) -> list[_GameRecord]:
        if len(self._games) != num_games:
            if self._games:
                raise ValueError(f"the agent tracks {len(self._games)} games; call reset() before playing {num_games}")
            self._games = [_GameRecord() for _ in range(num_games)]
            self._beliefs = BatchBeliefTracker(self.hmm, num_games)
        return self._games

    def _tracker(self) -> BatchBeliefTracker:
        if self._beliefs is None:
            raise ValueError("the agent has seen no game yet: act or observe first")
        return self._beliefs

    def beliefs(self) -> np.ndarray:
        """``(B, T)`` the current belief over types in each game."""
        return self._tracker().belief

    def planning_beliefs(self) -> np.ndarray:
        """``(B, T)`` the beliefs the planner uses: the filter's, or one-hot on ``true_type`` (oracle)."""
        beliefs = self._tracker().belief
        if self.settings.ablation == "oracle":
            assert self._true is not None
            return np.tile(np.eye(len(self.types))[self._true], (beliefs.shape[0], 1))
        return beliefs

    def action_probs(self, state: BatchState, seat: int) -> np.ndarray:
        """``(B, 6)`` the robot distribution of the type :meth:`act` plans with, per game: the most
        likely one under :meth:`planning_beliefs` (``true_type`` with ``ablation=oracle``). A summary,
        not what :meth:`act` plays (it plans)."""
        self._records(state.num_games)
        planned = np.argmax(self.planning_beliefs(), axis=1)
        out = np.empty((state.num_games, 6))
        for theta in np.unique(planned):
            games = np.flatnonzero(planned == theta)
            out[games] = self.types[theta].robot.action_probs(state.select(games), seat)
        return out

    def act(self, state: BatchState, seat: int, rng: np.random.Generator) -> np.ndarray:
        if self.settings.planning == Planning.per_game:
            return self._act_per_game(state, seat, rng)
        return act_together([self], [state], [seat], [rng])[0]

    def _begin_step(self, state: BatchState, rng: np.random.Generator) -> list[int]:
        """Start a step of :meth:`act` (batched): give the games their streams, start again the games
        whose timestep went back, drop the plans of games that skipped steps. Returns the games that
        need a plan."""
        records = self._records(state.num_games)
        if records[0].stream is None:
            for rec, stream in zip(records, game_streams(rng, len(records)), strict=True):
                rec.stream = stream
        timesteps = state.timestep.astype(np.int64)
        last = np.array([rec.last_timestep for rec in records])
        restarted = np.flatnonzero((last >= 0) & (timesteps <= last))
        if restarted.size:
            self._tracker().reset_games(restarted)
            for history in self._partner_history.values():
                history.restart(restarted)
            for b in restarted:
                records[b] = _GameRecord(stream=records[b].stream)
        for b in np.flatnonzero((last >= 0) & (timesteps > last + 1)):
            records[b].plan = records[b].plan[:0]
        return [b for b, rec in enumerate(records) if rec.plan.size == 0]

    def _take_decisions(self, games: Sequence[int], decisions: Sequence[Decision], seconds_each: float) -> None:
        for b, decision in zip(games, decisions, strict=True):
            rec = self._games[b]
            rec.decision_s.append(seconds_each)
            self._record_decision(rec, decision)
            rec.plan = decision.robot_sequence[: self.settings.replan_every]

    def _play_plans(self, state: BatchState) -> np.ndarray:
        """Each game's next planned action, with the type it was planned for logged."""
        actions = np.empty(state.num_games, dtype=np.int64)
        chosen = np.argmax(self.planning_beliefs(), axis=1)
        for b, rec in enumerate(self._games):
            rec.chosen_types.append(int(chosen[b]))
            rec.last_timestep = int(state.timestep[b])
            actions[b], rec.plan = rec.plan[0], rec.plan[1:]
        return actions

    def _act_per_game(self, state: BatchState, seat: int, rng: np.random.Generator) -> np.ndarray:
        """The first waves' :meth:`act`: one :func:`decide` per game, every game drawing from ``rng``
        (kept to measure against, and to reproduce their numbers)."""
        records = self._records(state.num_games)
        beliefs = self.planning_beliefs()
        s = self.settings
        for b, rec in enumerate(records):
            if rec.plan.size == 0:
                start = time.perf_counter()
                steps_left = self.horizon_steps - int(state.timestep[b])
                decision = decide(state.select(b), seat, self._pairs, beliefs[b], self.plan_settings, rng, steps_left,
                                  s.type_selection)
                self._take_decisions([b], [decision], time.perf_counter() - start)
        return self._play_plans(state)

    @staticmethod
    def _record_decision(rec: _GameRecord, decision: Decision) -> None:
        rec.decisions += 1
        rec.fallbacks += int(decision.fallback)
        rec.num_equilibria.append(decision.num_equilibria)
        rec.num_pareto.append(decision.num_pareto)
        rec.constant_games += int(decision.stats.constant)
        rec.identical_rows += int(decision.stats.identical_rows)
        rec.spreads.append(decision.stats.spread)
        rec.distinct_sequences.append(decision.stats.distinct_robot_sequences)

    def observe(self, state: BatchState, joint_actions: np.ndarray, seat: int) -> None:
        """Update every game's belief with the human's action (seat ``1 - seat``) taken from
        ``state``, in one vectorised filter step."""
        self._records(state.num_games)
        human_seat = 1 - seat
        if self.settings.planning == Planning.per_game:  # the first waves' numbers, bit for bit
            probs = np.stack([t.human.action_probs(state, human_seat) for t in self.types], axis=1)  # (B, T, 6)
        else:  # every type's human model in one pass
            probs = np.stack(self._stacks.policies.action_probs([(2 * theta + 1, state, human_seat)
                                                                 for theta in range(len(self.types))]), axis=1)
        actions = np.asarray(joint_actions)[:, human_seat].astype(np.int64)
        if self._rule_windows:
            probs = self._as_played(probs, state, human_seat, actions)
        self._tracker().update(probs, actions)

    def _as_played(self, probs: np.ndarray, state: BatchState, human_seat: int, actions: np.ndarray) -> np.ndarray:
        """``(B, T, 6)`` ``probs`` with each unstuck human model's rule applied on the partner's
        history so far (as :class:`UnstuckPolicy` would play in its place); then this step is added."""
        out = np.array(probs, dtype=np.float64)
        rule = self._partner_rule(state.num_games)
        removed = {w: h.removed(state, human_seat) for w, h in rule.histories.items()}
        for theta, window in rule.windows.items():
            out[:, theta] = without_stuck(out[:, theta], removed[window])
        for history in rule.histories.values():
            history.record(state, human_seat, actions)
        return out

    def _partner_rule(self, num_games: int) -> PartnerRule:
        """The rollouts' and the filter's unstuck rule (``human_rule=played``), over this agent's games."""
        for window in set(self._rule_windows.values()) - set(self._partner_history):
            self._partner_history[window] = StuckHistory(window, num_games)
        return PartnerRule(self._rule_windows, self._partner_history)

    def diagnostics(self, game: int = 0) -> dict[str, Any]:
        """The episode's diagnostics for one game of the batch (since its last start, see the class
        docstring). With ``planning="batched"`` a decision's time is its batch call's time shared
        equally among the games planned in it."""
        rec = self._games[game]
        trace = self._tracker().trace(game)
        chosen = np.bincount(np.asarray(rec.chosen_types, dtype=np.int64), minlength=len(self.types))
        steps = max(1, len(rec.chosen_types))
        decision_ms = np.asarray(rec.decision_s) * 1e3
        decisions = max(1, rec.decisions)
        accuracy: dict[str, Any] = {}
        if self._true is not None:
            top = trace[1:].argmax(axis=1) == self._true  # after each observed step
            accuracy = {"true_type_top_share": float(top.mean()) if top.size else 0.0,
                        "true_type_first_top_step": int(np.argmax(top)) if top.any() else -1}
        return accuracy | {
            "constant_game_share": rec.constant_games / decisions,
            "identical_rows_share": rec.identical_rows / decisions,
            "mean_payoff_spread": float(np.mean(rec.spreads)) if rec.spreads else 0.0,
            "mean_distinct_robot_sequences": float(np.mean(rec.distinct_sequences)) if rec.distinct_sequences else 0.0,
            "type_names": self.type_names,
            "belief_trace": trace,
            "chosen_type_share": {n: float(c) / steps for n, c in zip(self.type_names, chosen, strict=True)},
            "mean_num_equilibria": float(np.mean(rec.num_equilibria)) if rec.num_equilibria else 0.0,
            "mean_num_pareto": float(np.mean(rec.num_pareto)) if rec.num_pareto else 0.0,
            "fallback_rate": rec.fallbacks / max(1, rec.decisions),
            "decisions": rec.decisions,
            "decision_ms_mean": float(decision_ms.mean()) if decision_ms.size else 0.0,
            "decision_ms_median": float(np.median(decision_ms)) if decision_ms.size else 0.0,
        }


def act_together(agents: Sequence[BayesNashAgent], states: Sequence[BatchState], seats: Sequence[int],
                 rngs: Sequence[np.random.Generator]) -> list[np.ndarray]:
    """:meth:`BayesNashAgent.act` of several batched agents, agent a on ``states[a]`` in seat
    ``seats[a]`` with generator ``rngs[a]``: the games of agents that share their type policies
    (:meth:`BayesNashAgent.sibling`), plan settings and seat are planned in one
    :func:`~bnash.bayes_nash.planner.decide_batch` call. Each game draws from its own stream, so
    every agent acts as it would alone. ``bnash play``'s workers plan their live games this way.

    Returns:
        Each agent's ``(B_a,)`` actions.
    """
    if not len(agents) == len(states) == len(seats) == len(rngs):
        raise ValueError(f"act_together: {len(agents)} agents need as many states, seats and generators,"
                         f" got {len(states)}, {len(seats)} and {len(rngs)}")
    groups: dict[tuple[Any, ...], list[tuple[int, list[int]]]] = {}
    for a, (agent, state, rng) in enumerate(zip(agents, states, rngs, strict=True)):
        if agent.settings.planning != Planning.batched:
            raise ValueError(f"act_together plans batched agents only; agent {agent.name!r} has planning="
                             f"{agent.settings.planning}")
        need = agent._begin_step(state, rng)
        if need:
            key = (tuple(id(p) for pair in agent._pairs for p in pair), agent.plan_settings,
                   agent.settings.type_selection, agent.settings.human_rule, int(seats[a]), agent.horizon_steps)
            groups.setdefault(key, []).append((a, need))
    for members in groups.values():
        first = agents[members[0][0]]
        start = time.perf_counter()
        picked = [states[a] if len(need) == states[a].num_games else states[a].select(np.asarray(need))
                  for a, need in members]
        batch = picked[0] if len(picked) == 1 else BatchState.concat(picked)
        rule = None
        if first._rule_windows:
            rules = [agents[a]._partner_rule(states[a].num_games).select(np.asarray(need)) for a, need in members]
            rule = rules[0] if len(rules) == 1 else PartnerRule.concat(rules)
        beliefs = np.concatenate([agents[a].planning_beliefs()[need] for a, need in members])
        streams = [agents[a]._games[b].stream for a, need in members for b in need]
        steps_left = first.horizon_steps - batch.timestep.astype(np.int64)
        decisions = decide_batch(batch, int(seats[members[0][0]]), first._pairs, beliefs, first.plan_settings,
                                 [s for s in streams if s is not None], steps_left, first.settings.type_selection,
                                 first._stacks, rule)
        seconds_each = (time.perf_counter() - start) / len(decisions)
        done = 0
        for a, need in members:
            agents[a]._take_decisions(need, decisions[done: done + len(need)], seconds_each)
            done += len(need)
    return [agent._play_plans(state) for agent, state in zip(agents, states, strict=True)]
