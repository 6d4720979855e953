"""One decision of the Bayes-Nash agent: a k x k normal-form game over sampled action sequences.

From the current state s at timestep t, with H' = min(H, steps left in the episode):

1. **Sequences.** k joint rollouts of H' steps from s, each of a type's (robot, human) policies:
   robot sequences r_m and human sequences h_m. With ``type_selection="argmax"`` (the paper's)
   every rollout uses the most likely type θ*. With ``"expected"`` the k rollouts are split over
   the types in proportion to the belief b by systematic resampling (one uniform offset, k evenly
   spaced points on b's cumulative sum), so a type with belief b_θ draws about k·b_θ of them.
2. **Pairs.** Every (r_i, h_j) is played open-loop from s: k x k games in one batched call.
3. **Payoffs.** Robot ``A[i, j]`` = team sparse + robot's own shaped reward over the H' steps;
   human ``B[i, j]`` = team sparse + human's own shaped reward; both plus the leaf value
   ``leaf_scale · γ^H' · V(s_H')`` when ``leaf_value="critic"`` and the episode does not end within
   the plan (a finished episode is worth nothing more). V is the critic of the type's robot policy,
   evaluated on all k x k end states in one forward pass; with ``"expected"`` it is the
   belief-weighted mean of the types' critics.
4. **Choice.** ``solver="nash"``: the Pareto-optimal pure Nash equilibria, one uniformly (no pure
   equilibrium: a uniformly random sequence, counted as a fallback); in ``mixed`` mode, the
   extreme mixed equilibria (pygambit's ``enummixed``), the Pareto-optimal by expected payoff, and
   the robot's sequence drawn from its mixed strategy. ``solver="best_response"`` (an ablation)
   ignores equilibria: the robot row with the best mean payoff over the human's columns.

**The critic's scale.** PPO's critic estimates E[Σ γ^t (team sparse + f · own shaped)] with the
training γ and the shaping factor f at the end of training, 0 for bnash's shipped models: the
team's discounted sparse return-to-go, in the same units (20 per soup) as the payoffs' sparse part.
So ``leaf_scale=1`` adds it as is, discounted by ``γ^H'`` from the end of the plan, and
``leaf_discount`` defaults to the training γ (0.99). With ``leaf_value="none"`` the payoffs are the
paper's H-step sums exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Final

import numpy as np

from bnash.bayes_nash.game import MixedEquilibrium, mixed_nash_equilibria, non_dominated, select_equilibrium
from bnash.env.dynamics import rollout, step
from bnash.env.state import BatchState
from bnash.policies.base import Policy, actions_from_uniforms, sample_actions
from bnash.policies.stacked import StackedPolicies
from bnash.policies.unstuck import StuckHistory, without_stuck


class Equilibrium(StrEnum):
    """Which equilibria of the k x k game the robot picks from."""

    pure = "pure"  # the paper's: Pareto-optimal pure Nash equilibria
    mixed = "mixed"  # every equilibrium, by vertex enumeration (pygambit); the robot samples its strategy


class LeafValue(StrEnum):
    """What a sequence's payoff adds at the horizon."""

    none = "none"  # the paper's: the H-step reward sums alone
    critic = "critic"  # plus γ^H V(s_H), the type's critic


class TypeSelection(StrEnum):
    """Which types the sequences are drawn for."""

    argmax = "argmax"  # the paper's: the most likely type θ*
    expected = "expected"  # the whole belief: the k sequences split over the types by weight


EQUILIBRIUM_MODES: Final = tuple(m.value for m in Equilibrium)
LEAF_VALUES: Final = tuple(v.value for v in LeafValue)
TYPE_SELECTIONS: Final = tuple(t.value for t in TypeSelection)
SOLVERS: Final = ("nash", "best_response")


@dataclass(frozen=True)
class PlanSettings:
    """How one game is built and solved (a slice of ``BayesNashSettings``)."""

    k: int = 4
    plan_steps: int = 10  # H: steps per sampled sequence
    equilibrium: str = "pure"
    leaf_value: str = "none"
    leaf_discount: float = 0.99
    leaf_scale: float = 1.0
    solver: str = "nash"


@dataclass(frozen=True)
class GameStats:
    """How much information the game carried.

    Attributes:
        constant: every cell has the same payoffs for both players (all k² cells are equilibria).
        identical_rows: the robot's rows of A are all equal (its choice does not matter to it).
        spread: ``max - min`` of the robot's payoffs A.
        distinct_robot_sequences: how many of the k robot sequences differ.
    """

    constant: bool
    identical_rows: bool
    spread: float
    distinct_robot_sequences: int


@dataclass(frozen=True)
class Decision:
    """The outcome of one planning step.

    Attributes:
        robot_sequence: ``(H',)`` the chosen robot action sequence.
        num_equilibria, num_pareto: equilibria found, and how many of them are Pareto-optimal.
        fallback: no equilibrium was found; a random sequence was played.
        robot_payoff, human_payoff: ``(k, k)`` the game.
        stats: the game's degeneracy diagnostics.
        sequence_types: ``(k,)`` the type index each rollout was drawn from.
    """

    robot_sequence: np.ndarray
    num_equilibria: int
    num_pareto: int
    fallback: bool
    robot_payoff: np.ndarray
    human_payoff: np.ndarray
    stats: GameStats
    sequence_types: np.ndarray


def game_stats(A: np.ndarray, B: np.ndarray, robot_seq: np.ndarray) -> GameStats:
    """The degeneracy diagnostics of the game ``(A, B)`` built from ``robot_seq`` ``(k, H)``."""
    constant = bool(np.all(A.flat[0] == A) and np.all(B.flat[0] == B))
    identical_rows = bool(np.all(A[0:1] == A))
    distinct = int(np.unique(robot_seq, axis=0).shape[0])
    return GameStats(constant, identical_rows, float(A.max() - A.min()), distinct)


def systematic_types(belief: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """``(k,)`` type indices in proportion to ``belief`` (systematic resampling, sorted)."""
    cdf = np.cumsum(belief / belief.sum())
    points = (rng.random() + np.arange(k)) / k
    return np.minimum(np.searchsorted(cdf, points, side="right"), len(belief) - 1).astype(np.int64)


def sample_joint_sequences(
    state: BatchState, robot_seat: int, pairs: Sequence[tuple[Policy, Policy]], sequence_types: np.ndarray,
    horizon: int, rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Joint rollouts of ``horizon`` steps from game 0 of ``state``, rollout m with the (robot,
    human) policies ``pairs[sequence_types[m]]``: robot and human sequences ``(k, H)``."""
    k = len(sequence_types)
    human_seat = 1 - robot_seat
    games = state.select(0).branch(k)
    robot_seq = np.empty((k, horizon), dtype=np.int64)
    human_seq = np.empty((k, horizon), dtype=np.int64)
    joint = np.empty((k, 2), dtype=np.int64)
    groups = [(theta, np.flatnonzero(sequence_types == theta)) for theta in np.unique(sequence_types)]
    for t in range(horizon):
        for theta, rows in groups:
            robot, human = pairs[theta]
            sub = games if len(rows) == k else games.select(rows)
            robot_seq[rows, t] = sample_actions(robot.action_probs(sub, robot_seat), rng)
            human_seq[rows, t] = sample_actions(human.action_probs(sub, human_seat), rng)
        joint[:, robot_seat], joint[:, human_seat] = robot_seq[:, t], human_seq[:, t]
        games = step(games, joint).state
    return robot_seq, human_seq


def payoff_matrices(
    state: BatchState, robot_seat: int, robot_seq: np.ndarray, human_seq: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, BatchState]:
    """``(k_r, k_h)`` payoffs of every (robot sequence i, human sequence j) pair, in one batched
    call, and the ``k_r * k_h`` end states (row-major in (i, j)).

    A[i, j] = team sparse + robot's shaped return; B[i, j] = team sparse + human's shaped return.
    """
    k_r, horizon = robot_seq.shape
    k_h = human_seq.shape[0]
    actions = np.empty((k_r * k_h, horizon, 2), dtype=np.int64)
    actions[:, :, robot_seat] = np.repeat(robot_seq, k_h, axis=0)
    actions[:, :, 1 - robot_seat] = np.tile(human_seq, (k_r, 1))
    out = rollout(state.select(0).branch(k_r * k_h), actions)
    team = out.sparse_return.sum(axis=1)
    robot_payoff = (team + out.shaped_return[:, robot_seat]).reshape(k_r, k_h).astype(np.float64)
    human_payoff = (team + out.shaped_return[:, 1 - robot_seat]).reshape(k_r, k_h).astype(np.float64)
    return robot_payoff, human_payoff, out.state


def leaf_values(end_states: BatchState, robot_seat: int, critics: Sequence[Policy], weights: np.ndarray) -> np.ndarray:
    """``(n,)`` the weighted mean over ``critics`` of each one's value of the end states."""
    values = np.zeros(end_states.num_games)
    for critic, weight in zip(critics, weights, strict=True):
        if weight > 0:
            values += weight * critic.value(end_states, robot_seat)  # type: ignore[attr-defined]
    return values


def decide(
    state: BatchState,
    robot_seat: int,
    pairs: Sequence[tuple[Policy, Policy]],
    belief: np.ndarray,
    settings: PlanSettings,
    rng: np.random.Generator,
    steps_left: int,
    type_selection: str = "argmax",
) -> Decision:
    """Plan from game 0 of ``state``; see the module docstring.

    Args:
        pairs: each type's (robot, human) policies.
        belief: ``(T,)`` the belief over the types (``argmax`` uses only its most likely type;
            a one-hot belief pins a type).
        steps_left: steps until the episode ends; the plan and its rewards stop there.
    """
    s = settings
    horizon = max(1, min(s.plan_steps, steps_left))
    if type_selection == "argmax":
        weights = np.zeros(len(pairs))
        weights[int(np.argmax(belief))] = 1.0
        sequence_types = np.full(s.k, int(np.argmax(belief)), dtype=np.int64)
    else:
        weights = np.asarray(belief, dtype=np.float64) / np.sum(belief)
        sequence_types = systematic_types(weights, s.k, rng)
    robot_seq, human_seq = sample_joint_sequences(state, robot_seat, pairs, sequence_types, horizon, rng)
    A, B, end_states = payoff_matrices(state, robot_seat, robot_seq, human_seq)
    if s.leaf_value == "critic" and steps_left > horizon:
        leaf = s.leaf_scale * s.leaf_discount**horizon * leaf_values(end_states, robot_seat, [p[0] for p in pairs], weights)
        A = A + leaf.reshape(A.shape)
        B = B + leaf.reshape(B.shape)
    stats = game_stats(A, B, robot_seq)
    k = s.k
    if s.solver == "best_response":
        means = A.mean(axis=1)
        best = np.flatnonzero(means == means.max())
        i = int(best[rng.integers(len(best))])
        return Decision(robot_seq[i], 0, 0, False, A, B, stats, sequence_types)
    if s.equilibrium == "pure":
        choice = select_equilibrium(A, B, rng)
        if choice.fallback or choice.robot_index is None:
            return Decision(robot_seq[rng.integers(k)], 0, 0, True, A, B, stats, sequence_types)
        return Decision(robot_seq[choice.robot_index], choice.num_equilibria, choice.num_pareto, False, A, B, stats,
                        sequence_types)
    mixed = mixed_nash_equilibria(A, B)
    if not mixed:  # cannot happen for a finite game (Nash 1951); kept as the pure path's fallback
        return Decision(robot_seq[rng.integers(k)], 0, 0, True, A, B, stats, sequence_types)
    i, num_pareto = _mixed_row(A, B, mixed, rng)
    return Decision(robot_seq[i], len(mixed), num_pareto, False, A, B, stats, sequence_types)


# --- the same decision for every game of a batch, in one call ------------------------------------

#: Uniforms each game draws from its own stream per decision besides the rollouts' 2 x H' x k: the
#: systematic-resampling offset (used by ``type_selection="expected"``) and the choice's uniform (of
#: an equilibrium, a best-response row, or a fallback row). Drawn whatever the settings, so the
#: layout of a game's stream is the same in every mode.
_EXTRA_UNIFORMS: Final = 2


def pick_uniform(mask: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
    """``(n,)`` for each row of ``mask`` ``(n, m)``, the index of its ``floor(u * count)``-th True
    (u = ``uniforms[row]`` in [0, 1)): a uniform choice among the Trues in index order, as
    ``rng.integers(count)`` over ``np.flatnonzero`` would make; -1 for a row with no True."""
    count = mask.sum(axis=1)
    nth = np.minimum((uniforms * count).astype(np.int64), np.maximum(count - 1, 0))
    hit = mask & (np.cumsum(mask, axis=1) == (nth + 1)[:, None])
    return np.where(count > 0, np.argmax(hit, axis=1), -1)


def systematic_types_batch(weights: np.ndarray, k: int, offsets: np.ndarray) -> np.ndarray:
    """:func:`systematic_types` for n games: ``(n, k)`` type indices in proportion to each row of
    ``weights`` ``(n, T)``, game b's k points starting at its offset ``offsets[b]`` in [0, 1)."""
    cdf = np.cumsum(weights / weights.sum(axis=1, keepdims=True), axis=1)
    points = (offsets[:, None] + np.arange(k)) / k
    index = (points[:, :, None] >= cdf[:, None, :]).sum(axis=2)  # searchsorted(cdf, point, side="right")
    return np.minimum(index, weights.shape[1] - 1).astype(np.int64)


@dataclass(frozen=True)
class TypeStacks:
    """The types' policies stacked for the batched planner (:mod:`bnash.policies.stacked`).

    ``policies`` holds type θ's robot at index 2θ and its human at 2θ + 1: a rollout step is one
    pass over the types in use. ``critics[θ]`` holds type θ's robot alone, for its critic (a value
    pass runs every slot of its stack, so one type per stack keeps it to the types asked).
    """

    policies: StackedPolicies
    critics: tuple[StackedPolicies, ...]

    @staticmethod
    def of(pairs: Sequence[tuple[Policy, Policy]]) -> TypeStacks:
        return TypeStacks(StackedPolicies([policy for pair in pairs for policy in pair], critics=[]),
                          tuple(StackedPolicies([robot], critics=[0]) for robot, _ in pairs))


@dataclass(frozen=True)
class PartnerRule:
    """The unstuck rule in the rollouts (``human_rule=played``): the types whose human model plays
    it, and the partner's observed history in each of the n games planned.

    A rollout of such a type draws its human actions from the model as it plays, the rule applied
    on the partner's real history and then on the rollout's own steps.
    """

    windows: dict[int, int]  # type index -> its rule's window
    histories: dict[int, StuckHistory]  # window -> the n games' history of the partner

    def select(self, games: np.ndarray) -> PartnerRule:
        return PartnerRule(self.windows, {w: h.select(games) for w, h in self.histories.items()})

    @staticmethod
    def concat(rules: Sequence[PartnerRule]) -> PartnerRule:
        """The games of ``rules`` (of one type set) one after the other."""
        return PartnerRule(rules[0].windows, {w: StuckHistory.concat([r.histories[w] for r in rules])
                                              for w in rules[0].histories})


def sample_joint_sequences_batch(
    state: BatchState, robot_seat: int, pairs: Sequence[tuple[Policy, Policy]], sequence_types: np.ndarray,
    uniforms: np.ndarray, stacks: TypeStacks | None = None, rule: PartnerRule | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`sample_joint_sequences` from each of the n games of ``state`` at once: at each step
    one forward pass for every (type, role) over every game's rollouts of that type.

    Args:
        sequence_types: ``(n, k)`` the type of each game's k rollouts.
        uniforms: ``(n, H, 2, k)`` game b's uniform for rollout m at step t, robot (0) and human (1):
            the inverse-CDF draws (:func:`bnash.policies.base.actions_from_uniforms`).
        stacks: ``pairs``' policies stacked (:class:`TypeStacks`); built here if not given.
        rule: the unstuck rule of the types whose human model plays it (:class:`PartnerRule`);
            None: every human model's own distribution.

    Returns:
        Robot and human sequences, ``(n, k, H)`` each.
    """
    n, k = sequence_types.shape
    horizon = uniforms.shape[1]
    human_seat = 1 - robot_seat
    games = state.branch(k)  # row b * k + m: game b's rollout m
    flat_types = sequence_types.reshape(-1)
    u = uniforms.transpose(1, 2, 0, 3).reshape(horizon, 2, n * k)
    robot_seq = np.empty((n * k, horizon), dtype=np.int64)
    human_seq = np.empty((n * k, horizon), dtype=np.int64)
    joint = np.empty((n * k, 2), dtype=np.int64)
    thetas = np.unique(flat_types)
    everyone = slice(None)  # one type for every rollout: no gather and scatter
    groups = [(int(thetas[0]), everyone)] if len(thetas) == 1 else [
        (int(theta), np.flatnonzero(flat_types == theta)) for theta in thetas]
    stacks = TypeStacks.of(pairs) if stacks is None else stacks
    windows = rule.windows if rule is not None else {}
    histories = {w: h.branch(k) for w, h in rule.histories.items()} if rule is not None else {}
    for t in range(horizon):
        subs = [(rows, games if rows is everyone else games.select(rows)) for _, rows in groups]
        requests, draws, slots = [], [], []  # slots[r]: where request r's actions go, (rows, role)
        ruled = []  # the human rows drawn under the rule, apart from the stacks
        for (theta, _), (rows, sub) in zip(groups, subs, strict=True):
            for role, seat in ((0, robot_seat), (1, human_seat)):
                if role == 1 and theta in windows:
                    ruled.append((theta, rows, sub))
                    continue
                requests.append((2 * theta + role, sub, seat))
                draws.append(u[t, role, rows])
                slots.append((rows, role))
        for (rows, role), actions in zip(slots, stacks.policies.draw(requests, draws), strict=True):
            (robot_seq if role == 0 else human_seq)[rows, t] = actions
        removed = {w: h.removed(games, human_seat) for w, h in histories.items()}
        for theta, rows, sub in ruled:
            probs = without_stuck(pairs[theta][1].action_probs(sub, human_seat), removed[windows[theta]][rows])
            human_seq[rows, t] = actions_from_uniforms(probs, u[t, 1, rows])
        for h in histories.values():
            h.record(games, human_seat, human_seq[:, t])
        joint[:, robot_seat], joint[:, human_seat] = robot_seq[:, t], human_seq[:, t]
        games = step(games, joint).state
    return robot_seq.reshape(n, k, horizon), human_seq.reshape(n, k, horizon)


def payoff_matrices_batch(
    state: BatchState, robot_seat: int, robot_seq: np.ndarray, human_seq: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, BatchState]:
    """:func:`payoff_matrices` of n games in one simulator call: ``(n, k, k)`` payoffs A and B from
    the ``(n, k, H)`` sequences, and the ``n * k * k`` end states (row-major in (b, i, j))."""
    n, k, horizon = robot_seq.shape
    actions = np.empty((n, k, k, horizon, 2), dtype=np.int64)
    actions[..., robot_seat] = robot_seq[:, :, None, :]
    actions[..., 1 - robot_seat] = human_seq[:, None, :, :]
    out = rollout(state.branch(k * k), actions.reshape(n * k * k, horizon, 2))
    team = out.sparse_return.sum(axis=1)
    robot_payoff = (team + out.shaped_return[:, robot_seat]).reshape(n, k, k).astype(np.float64)
    human_payoff = (team + out.shaped_return[:, 1 - robot_seat]).reshape(n, k, k).astype(np.float64)
    return robot_payoff, human_payoff, out.state


def leaf_values_batch(end_states: BatchState, robot_seat: int, critics: Sequence[Policy], weights: np.ndarray,
                      stacks: Sequence[StackedPolicies] | None = None) -> np.ndarray:
    """:func:`leaf_values` for n games: ``(n * m,)``, the ``m = end_states.num_games / n`` end
    states of game b weighted by its row ``weights[b]`` ``(n, T)``; one critic pass per type over
    every game that weighs it (``stacks[θ]``: type θ's critic stack of :class:`TypeStacks`, built
    from ``critics`` if not given)."""
    n = weights.shape[0]
    per_game = end_states.num_games // n
    stacks = [StackedPolicies([critic], critics=[0]) for critic in critics] if stacks is None else stacks
    values = np.zeros(end_states.num_games)
    for theta, stack in enumerate(stacks):
        games = np.flatnonzero(weights[:, theta] > 0)
        if games.size == n:
            values += np.repeat(weights[:, theta], per_game) * stack.values([(0, end_states, robot_seat)])[0]
        elif games.size:
            rows = (games[:, None] * per_game + np.arange(per_game)).reshape(-1)
            values[rows] += np.repeat(weights[games, theta], per_game) * stack.values(
                [(0, end_states.select(rows), robot_seat)])[0]
    return values


def game_stats_batch(A: np.ndarray, B: np.ndarray, robot_seq: np.ndarray) -> list[GameStats]:
    """:func:`game_stats` of n games: ``A``, ``B`` ``(n, k, k)``, ``robot_seq`` ``(n, k, H)``."""
    k = robot_seq.shape[1]
    a, b = A, B  # lower case: ruff reads ``A == x`` as a Yoda condition
    constant = np.all(a == a[:, :1, :1], axis=(1, 2)) & np.all(b == b[:, :1, :1], axis=(1, 2))
    identical_rows = np.all(a == a[:, :1, :], axis=(1, 2))
    spread = A.max(axis=(1, 2)) - A.min(axis=(1, 2))
    same = np.all(robot_seq[:, :, None, :] == robot_seq[:, None, :, :], axis=3)  # (n, k, k)
    repeats = np.any(same & np.tri(k, k, -1, dtype=bool), axis=2)  # sequence i equals an earlier one
    distinct = k - repeats.sum(axis=1)
    return [GameStats(bool(c), bool(r), float(s), int(d)) for c, r, s, d in zip(constant, identical_rows, spread, distinct,
                                                                               strict=True)]


def pure_choices_batch(A: np.ndarray, B: np.ndarray, uniforms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`bnash.bayes_nash.game.select_equilibrium` for n games ``(n, k_r, k_h)`` at once.

    The pure equilibria (weak best responses, exact comparisons), the Pareto-optimal among them
    (dominance checked among the equilibria only), and one of those uniformly by ``uniforms``
    ``(n,)`` in row-major order of the cells.

    Returns:
        ``(n,)`` the chosen row (-1: no pure equilibrium), the number of equilibria, of Pareto-optimal ones.
    """
    n, k_r, k_h = A.shape
    a, b = A, B  # lower case: ruff reads ``A >= x`` as a Yoda condition
    equilibria = ((a >= a.max(axis=1, keepdims=True)) & (b >= b.max(axis=2, keepdims=True))).reshape(n, k_r * k_h)
    pa, pb = A.reshape(n, -1), B.reshape(n, -1)
    # [b, c, d]: cell d is at least as good as cell c for both players, and better for one.
    weakly = (pa[:, None, :] >= pa[:, :, None]) & (pb[:, None, :] >= pb[:, :, None])
    strictly = (pa[:, None, :] > pa[:, :, None]) | (pb[:, None, :] > pb[:, :, None])
    dominated = np.any(weakly & strictly & equilibria[:, None, :], axis=2)
    pareto = equilibria & ~dominated
    cell = pick_uniform(pareto, uniforms)
    return np.where(cell >= 0, cell // k_h, -1), equilibria.sum(axis=1), pareto.sum(axis=1)


def decide_batch(
    state: BatchState,
    robot_seat: int,
    pairs: Sequence[tuple[Policy, Policy]],
    beliefs: np.ndarray,
    settings: PlanSettings,
    rngs: Sequence[np.random.Generator],
    steps_left: np.ndarray,
    type_selection: str = "argmax",
    stacks: TypeStacks | None = None,
    rule: PartnerRule | None = None,
) -> list[Decision]:
    """:func:`decide` for every game of ``state`` in one call (see the module docstring).

    Each game draws from its own generator only, and the same number of uniforms whatever the
    others do, so a game's decision from a given state and generator is the same alone or in any
    batch. Games whose H' differ (games at different timesteps near the episode's end) are planned
    in one call per H'. The choices have the distributions of :func:`decide`'s.

    Args:
        state: the n games to plan.
        beliefs: ``(n, T)`` each game's belief over the types.
        rngs: n generators, game b's stream ``rngs[b]``.
        steps_left: ``(n,)`` steps until each game's episode ends.
        stacks: ``pairs``' policies stacked (:class:`TypeStacks`), so a rollout step is one forward
            pass per type in use; built here if not given (a caller that plans often keeps them).
        rule: the unstuck rule in the rollouts (``human_rule=played``), with the n games' partner
            histories; None: every human model's own distribution.

    Returns:
        n decisions, in the order of the games.
    """
    n = state.num_games
    beliefs = np.asarray(beliefs, dtype=np.float64)
    steps = np.asarray(steps_left, dtype=np.int64).reshape(-1)
    if beliefs.shape != (n, len(pairs)) or steps.shape != (n,) or len(rngs) != n:
        raise ValueError(f"decide_batch: {n} games need beliefs ({n}, {len(pairs)}), {n} steps_left and {n} generators;"
                         f" got {beliefs.shape}, {steps.shape[0]} and {len(rngs)}")
    stacks = TypeStacks.of(pairs) if stacks is None else stacks
    horizons = np.maximum(1, np.minimum(settings.plan_steps, steps))
    out: list[Decision | None] = [None] * n
    for horizon in np.unique(horizons):
        games = np.flatnonzero(horizons == horizon)
        sub = state if games.size == n else state.select(games)
        sub_rule = rule if rule is None or games.size == n else rule.select(games)
        decisions = _decide_same_horizon(sub, robot_seat, pairs, beliefs[games], settings, [rngs[int(g)] for g in games],
                                         steps[games], int(horizon), type_selection, stacks, sub_rule)
        for g, decision in zip(games, decisions, strict=True):
            out[g] = decision
    return [d for d in out if d is not None]


def _decide_same_horizon(
    state: BatchState, robot_seat: int, pairs: Sequence[tuple[Policy, Policy]], beliefs: np.ndarray,
    s: PlanSettings, rngs: Sequence[np.random.Generator], steps_left: np.ndarray, horizon: int, type_selection: str,
    stacks: TypeStacks, rule: PartnerRule | None,
) -> list[Decision]:
    """:func:`decide_batch` for n games that all plan ``horizon`` steps."""
    n, k, num_types = state.num_games, s.k, len(pairs)
    draws = np.stack([rng.random(_EXTRA_UNIFORMS + 2 * horizon * k) for rng in rngs])
    offsets, choice = draws[:, 0], draws[:, 1]
    if type_selection == "argmax":
        top = np.argmax(beliefs, axis=1)
        weights = np.eye(num_types)[top]
        sequence_types = np.repeat(top[:, None], k, axis=1).astype(np.int64)
    else:
        weights = beliefs / beliefs.sum(axis=1, keepdims=True)
        sequence_types = systematic_types_batch(weights, k, offsets)
    uniforms = draws[:, _EXTRA_UNIFORMS:].reshape(n, horizon, 2, k)
    robot_seq, human_seq = sample_joint_sequences_batch(state, robot_seat, pairs, sequence_types, uniforms, stacks, rule)
    A, B, end_states = payoff_matrices_batch(state, robot_seat, robot_seq, human_seq)
    leafy = steps_left > horizon
    if s.leaf_value == "critic" and leafy.any():
        values = leaf_values_batch(end_states, robot_seat, [p[0] for p in pairs], weights * leafy[:, None],
                                   stacks.critics)
        leaf = (s.leaf_scale * s.leaf_discount**horizon * values).reshape(A.shape)
        A, B = A + leaf, B + leaf
    stats = game_stats_batch(A, B, robot_seq)

    def made(b: int, row: int, num_equilibria: int = 0, num_pareto: int = 0, fallback: bool = False) -> Decision:
        return Decision(robot_seq[b, row], num_equilibria, num_pareto, fallback, A[b], B[b], stats[b], sequence_types[b])

    if s.solver == "best_response":
        means = A.mean(axis=2)
        best = pick_uniform(means == means.max(axis=1, keepdims=True), choice)
        return [made(b, int(best[b])) for b in range(n)]
    if s.equilibrium == "pure":
        rows, num_equilibria, num_pareto = pure_choices_batch(A, B, choice)
        fallback_rows = np.minimum((choice * k).astype(np.int64), k - 1)
        return [made(b, int(fallback_rows[b]), fallback=True) if rows[b] < 0
                else made(b, int(rows[b]), int(num_equilibria[b]), int(num_pareto[b])) for b in range(n)]
    return [made(b, *_mixed_choice(A[b], B[b], float(choice[b]), rngs[b])) for b in range(n)]


def _mixed_choice(A: np.ndarray, B: np.ndarray, u: float, rng: np.random.Generator) -> tuple[int, int, int, bool]:
    """The mixed path of :func:`decide` for one game: an extreme equilibrium among the Pareto-optimal
    by expected payoff, uniformly, then the robot's row from its strategy, both from ``rng``.

    Returns:
        The row, the number of equilibria, of Pareto-optimal ones, and whether it fell back.
    """
    k = A.shape[0]
    mixed = mixed_nash_equilibria(A, B)
    if not mixed:  # cannot happen for a finite game (Nash 1951); kept as the pure path's fallback
        return min(int(u * k), k - 1), 0, 0, True
    row, num_pareto = _mixed_row(A, B, mixed, rng)
    return row, len(mixed), num_pareto, False


def _mixed_row(A: np.ndarray, B: np.ndarray, mixed: list[MixedEquilibrium], rng: np.random.Generator) -> tuple[int, int]:
    """One of the equilibria Pareto-optimal by expected payoff, uniformly, then the robot's row from
    its strategy, both from ``rng``; with the number of Pareto-optimal ones."""
    values = np.array([[m.robot @ A @ m.human, m.robot @ B @ m.human] for m in mixed])
    keep = non_dominated(values)
    chosen = mixed[int(keep[rng.integers(len(keep))])]
    return int(rng.choice(A.shape[0], p=chosen.robot / chosen.robot.sum())), len(keep)
