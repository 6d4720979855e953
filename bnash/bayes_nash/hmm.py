"""A hidden Markov model over partner types, filtered online from the partner's actions.

A *type* is the policy the human is assumed to follow at a given step (for example PPO_BC or the
noop-biased PPO_noop^0.75). The type is hidden and may switch between steps; the robot sees only
the partner's actions. Given each type's action distribution at the current state, the forward
filter (Rabiner 1989, "A tutorial on hidden Markov models", eq. 19-20) keeps a belief over types:

    predict   b'_j  = sum_i b_i T_ij
    update    b''_j ∝ b'_j e_j(a)

with a *sticky* transition matrix T (the type persists with probability rho) and emissions
e_t(a) = (1 - eps) pi_t(a) + eps / A, floored so that one surprising action never rules a type out.

The functions are pure and work on arrays; ``TypeHMM`` holds validated parameters and
``BeliefTracker`` is the thin stateful facade an agent keeps for one episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# Tolerance on sum(pi_t) == 1: policies exported from float32 softmaxes are off by ~1e-7, and a
# wider gap means the caller passed something that is not a distribution (logits, counts).
_DISTRIBUTION_ATOL = 1e-3


def _check_unit_interval(name: str, value: float) -> float:
    """Return ``value`` as a float, or raise ValueError naming it if it lies outside [0, 1]."""
    value = float(value)
    if not 0.0 <= value <= 1.0:  # also rejects NaN
        raise ValueError(f"{name} must be in [0, 1], got {value}")
    return value


def sticky_transition_matrix(num_types: int, stay_prob: float) -> FloatArray:
    """The type-switching matrix: stay with probability rho, else switch uniformly.

    ``T[i, j]`` is the probability that a partner of type i at step t is of type j at step t+1:
    ``rho`` on the diagonal and ``(1 - rho) / (num_types - 1)`` elsewhere. With a single type
    there is nothing to switch to, so the matrix is ``[[1]]`` whatever ``rho``.

    Args:
        num_types: T >= 1.
        stay_prob: rho in [0, 1].

    Returns:
        ``(T, T)`` row-stochastic float64 matrix.
    """
    if num_types < 1:
        raise ValueError(f"num_types must be >= 1, got {num_types}")
    rho = _check_unit_interval("stay_prob", stay_prob)
    if num_types == 1:
        return np.ones((1, 1))
    off = (1.0 - rho) / (num_types - 1)
    matrix = np.full((num_types, num_types), off)
    np.fill_diagonal(matrix, rho)
    return matrix


def emission_likelihoods(action_probs: ArrayLike, action: int, floor: float) -> FloatArray:
    """Likelihood of the observed partner action under each type, mixed with a uniform floor.

    ``e_t = (1 - eps) * pi_t(action) + eps / A``: each type is treated as an eps-noisy version of
    its policy. The floor keeps every e_t >= eps / A > 0 (for eps > 0), so a type that gives the
    observed action probability 0 loses weight but never dies out, and can be recovered later.

    Args:
        action_probs: ``(T, A)`` array; row t is type t's action distribution pi_t at this state.
            Rows must be non-negative and sum to 1 (within 1e-3).
        action: the observed action, in [0, A).
        floor: eps in [0, 1]; 0 gives the plain likelihood pi_t(action).

    Returns:
        ``(T,)`` float64 likelihoods e_t.
    """
    probs = np.asarray(action_probs, dtype=np.float64)
    if probs.ndim != 2 or probs.shape[0] < 1 or probs.shape[1] < 1:
        raise ValueError(f"action_probs must have shape (num_types, num_actions), got {probs.shape}")
    num_actions = probs.shape[1]
    if not 0 <= action < num_actions:
        raise ValueError(f"action must be in [0, {num_actions}), got {action}")
    if not np.all(np.isfinite(probs)) or np.any(probs < 0.0):
        raise ValueError("action_probs must be finite and non-negative")
    if not np.allclose(probs.sum(axis=1), 1.0, rtol=0.0, atol=_DISTRIBUTION_ATOL):
        raise ValueError(f"each row of action_probs must sum to 1, got row sums {probs.sum(axis=1)}")
    eps = _check_unit_interval("floor", floor)
    return (1.0 - eps) * probs[:, action] + eps / num_actions


def forward_step(belief: ArrayLike, transition: ArrayLike, likelihood: ArrayLike) -> FloatArray:
    """One step of the HMM forward filter (Rabiner 1989, eq. 20, normalised).

    Predict ``b'_j = sum_i b_i T_ij``, then update ``b''_j ∝ b'_j e_j`` and normalise.

    If every product ``b'_j e_j`` is 0 the observation is impossible under the model (only
    possible with ``floor = 0``: every type still in play gave the action probability 0). Bayes'
    rule is then undefined (0/0); rather than return NaNs that would poison every later step, the
    observation is ignored and the predicted belief returned.

    Args:
        belief: ``(T,)`` current belief, a distribution over types.
        transition: ``(T, T)`` row-stochastic type-switching matrix.
        likelihood: ``(T,)`` non-negative likelihood of the observation under each type.

    Returns:
        ``(T,)`` float64 posterior belief, summing to 1.
    """
    b = np.asarray(belief, dtype=np.float64)
    mat = np.asarray(transition, dtype=np.float64)
    e = np.asarray(likelihood, dtype=np.float64)
    if b.ndim != 1 or mat.shape != (b.size, b.size) or e.shape != b.shape:
        raise ValueError(f"expected belief (T,), transition (T, T), likelihood (T,); got {b.shape}, {mat.shape}, {e.shape}")
    predicted = b @ mat
    mass = predicted.sum()
    if not (mass > 0.0 and np.isfinite(mass)):
        raise ValueError(f"belief @ transition must have a positive finite sum, got {mass}")
    predicted = predicted / mass  # absorbs rounding in the row sums of the matrix
    joint = predicted * e
    total = joint.sum()
    if not total > 0.0:
        return predicted
    return joint / total


@dataclass(frozen=True)
class TypeHMM:
    """Validated parameters of the type HMM.

    Attributes:
        prior: ``(T,)`` initial belief; any non-negative weights with a positive sum, stored
            normalised as a tuple of floats.
        stay_prob: rho in [0, 1], probability that the partner keeps its type from one step to the
            next (1 means a fixed type, i.e. plain Bayesian updating).
        floor: eps in [0, 1], weight of the uniform mixture in the emissions.
    """

    prior: ArrayLike
    stay_prob: float
    floor: float

    def __post_init__(self) -> None:
        prior = np.asarray(self.prior, dtype=np.float64)
        if prior.ndim != 1 or prior.size == 0:
            raise ValueError(f"prior must be a non-empty 1-D sequence of weights, got shape {prior.shape}")
        if not np.all(np.isfinite(prior)) or np.any(prior < 0.0) or not prior.sum() > 0.0:
            raise ValueError(f"prior must be finite and non-negative with a positive sum, got {tuple(prior.tolist())}")
        object.__setattr__(self, "prior", tuple((prior / prior.sum()).tolist()))
        object.__setattr__(self, "stay_prob", _check_unit_interval("stay_prob", self.stay_prob))
        object.__setattr__(self, "floor", _check_unit_interval("floor", self.floor))

    @property
    def num_types(self) -> int:
        """T, the number of partner types."""
        return len(self.prior_array)

    @property
    def prior_array(self) -> FloatArray:
        """``(T,)`` normalised prior as a fresh float64 array."""
        return np.asarray(self.prior, dtype=np.float64)

    @property
    def transition(self) -> FloatArray:
        """``(T, T)`` sticky transition matrix (see ``sticky_transition_matrix``)."""
        return sticky_transition_matrix(self.num_types, self.stay_prob)


class BeliefTracker:
    """The belief over partner types during one episode, and its history.

    Call ``update`` once per step with every type's action distribution at the state the partner
    acted in, and the action it took.
    """

    def __init__(self, hmm: TypeHMM) -> None:
        self.hmm = hmm
        self._transition = hmm.transition
        self._trace: list[FloatArray] = []
        self.reset()

    def reset(self) -> None:
        """Forget the episode: the belief returns to the prior and the trace to ``[prior]``."""
        self._trace = [self.hmm.prior_array]

    @property
    def belief(self) -> FloatArray:
        """``(T,)`` current belief (a copy)."""
        return self._trace[-1].copy()

    @property
    def trace(self) -> FloatArray:
        """``(steps + 1, T)`` belief after each update; row 0 is the prior."""
        return np.stack(self._trace)

    def update(self, action_probs: ArrayLike, action: int) -> FloatArray:
        """Filter one observed partner action; return the new ``(T,)`` belief.

        Args:
            action_probs: ``(T, A)``; row t is type t's action distribution at this state.
            action: the partner's action, in [0, A).
        """
        probs = np.asarray(action_probs, dtype=np.float64)
        if probs.ndim != 2 or probs.shape[0] != self.hmm.num_types:
            raise ValueError(f"action_probs must have shape ({self.hmm.num_types}, num_actions), got {probs.shape}")
        likelihood = emission_likelihoods(probs, action, self.hmm.floor)
        posterior = forward_step(self._trace[-1], self._transition, likelihood)
        self._trace.append(posterior)
        return posterior.copy()

    def most_likely(self) -> int:
        """Index of the most probable type; exact ties go to the lowest index (``np.argmax``),
        so with a uniform prior and no evidence the first listed type is chosen."""
        return int(np.argmax(self._trace[-1]))

    def entropy(self) -> float:
        """Shannon entropy of the current belief in nats, with 0 log 0 = 0; in [0, log T]."""
        b = self._trace[-1]
        positive = b[b > 0.0]
        return float(-(positive * np.log(positive)).sum())


# --- the same filter, vectorised over the B games of a batch -------------------------------------


def emission_likelihoods_batch(action_probs: ArrayLike, actions: ArrayLike, floor: float) -> FloatArray:
    """:func:`emission_likelihoods` for B games at once.

    Args:
        action_probs: ``(B, T, A)``; ``action_probs[b, t]`` is type t's distribution in game b.
        actions: ``(B,)`` the partner's action in each game, in [0, A).
        floor: eps in [0, 1].

    Returns:
        ``(B, T)`` float64 likelihoods ``e[b, t] = (1 - eps) pi_t(a_b) + eps / A``.
    """
    probs = np.asarray(action_probs, dtype=np.float64)
    acts = np.asarray(actions)
    if probs.ndim != 3 or min(probs.shape) < 1:
        raise ValueError(f"action_probs must have shape (num_games, num_types, num_actions), got {probs.shape}")
    num_actions = probs.shape[2]
    if acts.shape != (probs.shape[0],) or acts.dtype.kind not in "iu":
        raise ValueError(f"actions must be {probs.shape[0]} integers, got {acts.dtype} {acts.shape}")
    if acts.size and (acts.min() < 0 or acts.max() >= num_actions):
        raise ValueError(f"actions must be in [0, {num_actions}), got {acts.tolist()}")
    if not np.all(np.isfinite(probs)) or np.any(probs < 0.0):
        raise ValueError("action_probs must be finite and non-negative")
    sums = probs.sum(axis=2)
    if not np.allclose(sums, 1.0, rtol=0.0, atol=_DISTRIBUTION_ATOL):
        raise ValueError(f"each row of action_probs must sum to 1, got row sums {sums[~np.isclose(sums, 1.0)]}")
    eps = _check_unit_interval("floor", floor)
    chosen = np.take_along_axis(probs, acts.astype(np.int64)[:, None, None], axis=2)[:, :, 0]
    return (1.0 - eps) * chosen + eps / num_actions


def forward_step_batch(beliefs: ArrayLike, transition: ArrayLike, likelihoods: ArrayLike) -> FloatArray:
    """:func:`forward_step` (Rabiner 1989, eq. 20, normalised) for each of B games.

    Row b is filtered as ``forward_step(beliefs[b], transition, likelihoods[b])`` would, including
    the rule for an impossible observation (that row keeps its prediction).

    Args:
        beliefs: ``(B, T)`` current beliefs, each a distribution over types.
        transition: ``(T, T)`` row-stochastic type-switching matrix.
        likelihoods: ``(B, T)`` non-negative likelihoods of each game's observation.

    Returns:
        ``(B, T)`` float64 posteriors, each summing to 1.
    """
    b = np.asarray(beliefs, dtype=np.float64)
    mat = np.asarray(transition, dtype=np.float64)
    e = np.asarray(likelihoods, dtype=np.float64)
    if b.ndim != 2 or mat.shape != (b.shape[1], b.shape[1]) or e.shape != b.shape:
        raise ValueError(f"expected beliefs (B, T), transition (T, T), likelihoods (B, T); got {b.shape}, {mat.shape},"
                         f" {e.shape}")
    predicted = b @ mat
    mass = predicted.sum(axis=1, keepdims=True)
    if not np.all((mass > 0.0) & np.isfinite(mass)):
        raise ValueError(f"beliefs @ transition must have positive finite sums, got {mass.ravel().tolist()}")
    predicted = predicted / mass
    joint = predicted * e
    total = joint.sum(axis=1, keepdims=True)
    impossible = ~(total > 0.0)
    return np.where(impossible, predicted, joint / np.where(impossible, 1.0, total))


class BatchBeliefTracker:
    """The beliefs over partner types in B games, filtered together, and each game's trace.

    The beliefs live in one ``(B, T)`` array; every :meth:`update` filters all B games in one call.
    A game can start again on its own (:meth:`reset_games`), so each game's trace begins at its
    own last reset.
    """

    def __init__(self, hmm: TypeHMM, num_games: int) -> None:
        if num_games < 1:
            raise ValueError(f"num_games must be >= 1, got {num_games}")
        self.hmm = hmm
        self.num_games = num_games
        self._transition = hmm.transition
        self._rows: list[FloatArray] = [np.tile(hmm.prior_array, (num_games, 1))]
        self._start = np.zeros(num_games, dtype=np.int64)  # each game's first row in _rows

    @property
    def belief(self) -> FloatArray:
        """``(B, T)`` current beliefs (a copy)."""
        return self._rows[-1].copy()

    def trace(self, game: int) -> FloatArray:
        """``(steps + 1, T)`` game ``game``'s belief after each update since its last reset; row 0 is the prior."""
        return np.stack([row[game] for row in self._rows[int(self._start[game]):]])

    def reset_games(self, games: ArrayLike) -> None:
        """Start the games at ``games`` (indices or a ``(B,)`` mask) again from the prior."""
        index = np.arange(self.num_games)[np.asarray(games)]
        if index.size == 0:
            return
        last = self._rows[-1].copy()
        last[index] = self.hmm.prior_array
        self._rows[-1] = last
        self._start[index] = len(self._rows) - 1

    def update(self, action_probs: ArrayLike, actions: ArrayLike) -> FloatArray:
        """Filter one observed partner action in every game; return the new ``(B, T)`` beliefs.

        Args:
            action_probs: ``(B, T, A)``; ``[b, t]`` is type t's action distribution in game b.
            actions: ``(B,)`` the partner's action in each game.
        """
        probs = np.asarray(action_probs, dtype=np.float64)
        if probs.ndim != 3 or probs.shape[:2] != (self.num_games, self.hmm.num_types):
            raise ValueError(f"action_probs must have shape ({self.num_games}, {self.hmm.num_types}, num_actions),"
                             f" got {probs.shape}")
        likelihoods = emission_likelihoods_batch(probs, actions, self.hmm.floor)
        posterior = forward_step_batch(self._rows[-1], self._transition, likelihoods)
        self._rows.append(posterior)
        return posterior.copy()
