"""The type HMM: a hand-worked forward filter, STAY evidence, the floor, and parameter checks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bnash.bayes_nash.hmm import (
    BatchBeliefTracker,
    BeliefTracker,
    TypeHMM,
    emission_likelihoods,
    emission_likelihoods_batch,
    forward_step,
    forward_step_batch,
    sticky_transition_matrix,
)
from bnash.env import constants as C

NOOP, BUSY = 0, 1


def _noop_and_busy() -> np.ndarray:
    """(2, 6) action distributions: a noop type that mostly stays, and a type that rarely does."""
    noop = np.full(C.NUM_ACTIONS, 0.02)
    noop[C.STAY] = 0.9
    busy = np.full(C.NUM_ACTIONS, 0.196)
    busy[C.STAY] = 0.02
    return np.stack([noop, busy])


def test_sticky_transition_matrix() -> None:
    m = sticky_transition_matrix(3, 0.7)
    np.testing.assert_allclose(m, [[0.7, 0.15, 0.15], [0.15, 0.7, 0.15], [0.15, 0.15, 0.7]])
    np.testing.assert_array_equal(sticky_transition_matrix(1, 0.3), [[1.0]])


@given(st.integers(1, 8), st.floats(0.0, 1.0))
def test_sticky_transition_matrix_is_row_stochastic(num_types: int, rho: float) -> None:
    m = sticky_transition_matrix(num_types, rho)
    assert m.shape == (num_types, num_types)
    assert np.all(m >= 0.0)
    np.testing.assert_allclose(m.sum(axis=1), 1.0)


def test_emission_floor_formula() -> None:
    probs = np.array([[0.5, 0.5, 0.0], [0.0, 0.0, 1.0]])
    # e_t = (1 - 0.3) pi_t(0) + 0.3 / 3: 0.7 * 0.5 + 0.1 = 0.45 and 0.7 * 0 + 0.1 = 0.1.
    np.testing.assert_allclose(emission_likelihoods(probs, 0, 0.3), [0.45, 0.1])
    np.testing.assert_allclose(emission_likelihoods(probs, 2, 0.0), [0.0, 1.0])


def test_hand_worked_three_steps() -> None:
    # Two types over two actions: type 0 plays action 0 with 3/4, type 1 with 1/4.
    # rho = 0.8, so T = [[4/5, 1/5], [1/5, 4/5]]; eps = 0.2, so eps / A = 1/10 and
    #   e(a=0) = 0.8 * (3/4, 1/4) + 1/10 = (7/10, 3/10),  e(a=1) = (3/10, 7/10).
    # The prior (3, 1) normalises to (3/4, 1/4).
    # Step 1, a = 0: predict (3/4 * 4/5 + 1/4 * 1/5, ...) = (13/20, 7/20);
    #   joint (13/20 * 7/10, 7/20 * 3/10) = (91/200, 21/200); sum 112/200 -> (13/16, 3/16).
    # Step 2, a = 1: predict (13/16 * 4/5 + 3/16 * 1/5, ...) = (11/16, 5/16);
    #   joint (11/16 * 3/10, 5/16 * 7/10) = (33/160, 35/160) -> (33/68, 35/68).
    # Step 3, a = 1: predict (33/68 * 4/5 + 35/68 * 1/5, ...) = (167/340, 173/340);
    #   joint (167 * 3, 173 * 7) / 3400 = (501, 1211) / 3400 -> (501/1712, 1211/1712).
    hmm = TypeHMM(prior=(3.0, 1.0), stay_prob=0.8, floor=0.2)
    probs = np.array([[0.75, 0.25], [0.25, 0.75]])
    tracker = BeliefTracker(hmm)
    np.testing.assert_allclose(tracker.update(probs, 0), [13 / 16, 3 / 16])
    np.testing.assert_allclose(tracker.update(probs, 1), [33 / 68, 35 / 68])
    np.testing.assert_allclose(tracker.update(probs, 1), [501 / 1712, 1211 / 1712])
    expected = [[3 / 4, 1 / 4], [13 / 16, 3 / 16], [33 / 68, 35 / 68], [501 / 1712, 1211 / 1712]]
    np.testing.assert_allclose(tracker.trace, expected)
    assert tracker.most_likely() == 1
    b = 501 / 1712
    assert tracker.entropy() == pytest.approx(-(b * np.log(b) + (1 - b) * np.log(1 - b)))
    tracker.reset()
    np.testing.assert_allclose(tracker.trace, [[0.75, 0.25]])
    np.testing.assert_allclose(tracker.belief, [0.75, 0.25])


def test_always_stay_drives_belief_to_the_noop_type() -> None:
    tracker = BeliefTracker(TypeHMM(prior=(1.0, 1.0), stay_prob=0.95, floor=0.1))
    probs = _noop_and_busy()
    for _ in range(20):
        tracker.update(probs, C.STAY)
    noop_belief = tracker.trace[:, NOOP]
    # Rises until the sticky switching (rho = 0.95) balances the evidence near 0.998, then holds.
    assert np.all(np.diff(noop_belief) >= 0.0)
    assert np.all(np.diff(noop_belief[:5]) > 0.0)
    assert noop_belief[-1] > 0.99
    assert tracker.belief[BUSY] < 0.01
    assert tracker.most_likely() == NOOP
    assert tracker.entropy() < 0.25


def test_floor_keeps_every_type_alive() -> None:
    probs = np.array([[0.0, 1.0], [1.0, 0.0]])  # type 0 never plays action 0
    floored = BeliefTracker(TypeHMM(prior=(0.5, 0.5), stay_prob=1.0, floor=0.1))
    for _ in range(5):
        floored.update(probs, 0)
    assert np.all(floored.belief > 0.0)
    # Without the floor, one impossible action rules the type out for good.
    bare = BeliefTracker(TypeHMM(prior=(0.5, 0.5), stay_prob=1.0, floor=0.0))
    np.testing.assert_array_equal(bare.update(probs, 0), [0.0, 1.0])


def test_impossible_observation_keeps_the_prediction() -> None:
    # floor 0 and both types give action 0 probability 0: Bayes is 0/0, so the prediction is kept.
    belief = forward_step([0.2, 0.8], sticky_transition_matrix(2, 0.5), [0.0, 0.0])
    np.testing.assert_allclose(belief, [0.5, 0.5])
    assert np.all(np.isfinite(belief))


@given(
    st.integers(1, 4).flatmap(
        lambda num_types: st.tuples(
            st.lists(st.floats(0.05, 1.0), min_size=num_types, max_size=num_types),
            st.lists(
                st.lists(st.floats(0.05, 1.0), min_size=3, max_size=3),
                min_size=num_types,
                max_size=num_types,
            ),
            st.lists(st.integers(0, 2), min_size=1, max_size=8),
        )
    )
)
def test_fixed_type_and_no_floor_is_plain_bayes(case: tuple[list[float], list[list[float]], list[int]]) -> None:
    prior, weights, actions = case
    probs = np.array(weights) / np.array(weights).sum(axis=1, keepdims=True)
    tracker = BeliefTracker(TypeHMM(prior=prior, stay_prob=1.0, floor=0.0))
    for a in actions:
        tracker.update(probs, a)
    # Bayes' rule for a fixed type: posterior ∝ prior * prod_s pi_t(a_s).
    bayes = np.array(prior) * np.prod(probs[:, actions], axis=1)
    np.testing.assert_allclose(tracker.belief, bayes / bayes.sum(), rtol=1e-9)
    assert tracker.trace.shape == (len(actions) + 1, len(prior))


def test_ties_go_to_the_lowest_index() -> None:
    assert BeliefTracker(TypeHMM(prior=(1.0, 2.0, 2.0), stay_prob=0.9, floor=0.0)).most_likely() == 1
    assert BeliefTracker(TypeHMM(prior=(1.0, 1.0), stay_prob=0.9, floor=0.0)).most_likely() == 0


def test_prior_is_normalised() -> None:
    hmm = TypeHMM(prior=np.array([2.0, 6.0]), stay_prob=0.9, floor=0.05)
    assert hmm.prior == (0.25, 0.75)
    assert hmm.num_types == 2


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"stay_prob": 1.5}, r"stay_prob must be in \[0, 1\], got 1\.5"),
        ({"stay_prob": -0.1}, r"stay_prob must be in \[0, 1\], got -0\.1"),
        ({"stay_prob": float("nan")}, r"stay_prob must be in \[0, 1\], got nan"),
        ({"floor": 2.0}, r"floor must be in \[0, 1\], got 2\.0"),
        ({"prior": ()}, r"prior must be a non-empty"),
        ({"prior": (1.0, -1.0)}, r"prior must be .*non-negative.*got \(1\.0, -1\.0\)"),
        ({"prior": (0.0, 0.0)}, r"prior must be .*positive sum.*got \(0\.0, 0\.0\)"),
        ({"prior": (1.0, float("inf"))}, r"prior must be finite"),
    ],
)
def test_bad_parameters_raise(kwargs: dict[str, object], pattern: str) -> None:
    params: dict[str, object] = {"prior": (0.5, 0.5), "stay_prob": 0.9, "floor": 0.1, **kwargs}
    with pytest.raises(ValueError, match=pattern):
        TypeHMM(**params)  # type: ignore[arg-type]


def test_bad_arrays_raise() -> None:
    probs = _noop_and_busy()
    with pytest.raises(ValueError, match=r"action must be in \[0, 6\), got 6"):
        emission_likelihoods(probs, C.NUM_ACTIONS, 0.1)
    with pytest.raises(ValueError, match="sum to 1"):
        emission_likelihoods(probs * 2.0, C.STAY, 0.1)
    with pytest.raises(ValueError, match=r"num_types must be >= 1, got 0"):
        sticky_transition_matrix(0, 0.5)
    tracker = BeliefTracker(TypeHMM(prior=(1.0, 1.0, 1.0), stay_prob=0.9, floor=0.1))
    with pytest.raises(ValueError, match=r"action_probs must have shape \(3, num_actions\), got \(2, 6\)"):
        tracker.update(probs, C.STAY)


# --- the filter vectorised over games ---


@given(
    st.integers(1, 4).flatmap(
        lambda num_types: st.tuples(
            st.lists(st.floats(0.0, 1.0), min_size=num_types, max_size=num_types).filter(lambda p: sum(p) > 0),
            st.integers(1, 5),  # games
            st.floats(0.0, 1.0),  # stay_prob
            st.sampled_from([0.0, 0.1, 1.0]),  # floor (0: impossible observations can happen)
            st.integers(0, 2**32 - 1),  # seed of the distributions and actions
            st.just(num_types),
        )
    )
)
def test_the_batched_filter_is_the_per_game_filter_in_every_game(case: tuple) -> None:
    prior, num_games, stay_prob, floor, seed, num_types = case
    rng = np.random.default_rng(seed)
    hmm = TypeHMM(prior=prior, stay_prob=stay_prob, floor=floor)
    batch = BatchBeliefTracker(hmm, num_games)
    single = [BeliefTracker(hmm) for _ in range(num_games)]
    for _ in range(6):
        # Sparse distributions (some zeros) so that floor=0 meets actions a type cannot take.
        probs = rng.random((num_games, num_types, 3)) * (rng.random((num_games, num_types, 3)) < 0.6)
        probs[..., 0] += 1e-3
        probs /= probs.sum(axis=2, keepdims=True)
        actions = rng.integers(0, 3, num_games)
        np.testing.assert_allclose(emission_likelihoods_batch(probs, actions, floor),
                                   [emission_likelihoods(probs[b], int(actions[b]), floor) for b in range(num_games)],
                                   rtol=1e-12)
        batch.update(probs, actions)
        for b, tracker in enumerate(single):
            tracker.update(probs[b], int(actions[b]))
    for b, tracker in enumerate(single):
        np.testing.assert_allclose(batch.trace(b), tracker.trace, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(batch.belief.sum(axis=1), 1.0)


def test_a_game_reset_alone_restarts_its_trace_from_the_prior() -> None:
    hmm = TypeHMM(prior=(0.5, 0.5), stay_prob=0.9, floor=0.1)
    probs = np.stack([_noop_and_busy()] * 3)
    batch = BatchBeliefTracker(hmm, 3)
    for _ in range(4):
        batch.update(probs, np.array([C.STAY, C.STAY, C.STAY]))
    batch.reset_games([1])
    np.testing.assert_array_equal(batch.belief[1], [0.5, 0.5])
    assert batch.trace(1).shape == (1, 2) and batch.trace(0).shape == (5, 2)
    batch.update(probs, np.array([C.STAY, C.STAY, C.STAY]))
    fresh = BeliefTracker(hmm)
    fresh.update(probs[1], C.STAY)
    np.testing.assert_allclose(batch.trace(1), fresh.trace)  # game 1 is filtered as if its episode began at the reset
    assert batch.trace(0)[-1, NOOP] > batch.trace(1)[-1, NOOP]  # game 0 keeps its five STAYs of evidence


def test_forward_step_batch_keeps_the_prediction_only_in_the_impossible_game() -> None:
    transition = sticky_transition_matrix(2, 0.8)
    out = forward_step_batch([[0.5, 0.5], [0.5, 0.5]], transition, [[0.0, 0.0], [1.0, 3.0]])
    np.testing.assert_allclose(out, [[0.5, 0.5], [0.25, 0.75]])


def test_batched_filter_bad_arrays_raise() -> None:
    with pytest.raises(ValueError, match="must be in \\[0, 6\\)"):
        emission_likelihoods_batch(np.full((2, 1, 6), 1 / 6), np.array([0, 6]), 0.1)
    with pytest.raises(ValueError, match="must sum to 1"):
        emission_likelihoods_batch(np.full((2, 1, 6), 0.5), np.array([0, 1]), 0.1)
    with pytest.raises(ValueError, match="action_probs must have shape \\(3, 2, num_actions\\)"):
        BatchBeliefTracker(TypeHMM(prior=(1, 1), stay_prob=0.9, floor=0.1), 3).update(np.full((2, 2, 6), 1 / 6), [0, 0])
