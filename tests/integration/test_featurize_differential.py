"""The 2019 features against the reference's ``featurize_state`` (overcooked==0.2.1), value for value.

States come from the 2019 human trials and from noisy-greedy play on all five layouts, with the
2019 motion-planner setting (no counter goals, ``NO_COUNTERS_PARAMS``) and with every counter a
goal. The reference is used with one patch, below, for a bug on its side.
"""

from __future__ import annotations

import types

import numpy as np
import pytest

from bnash.data.trials import load_trials
from bnash.env import constants as C
from bnash.env.dynamics import step
from bnash.env.greedy_cook import noisy_greedy_actions
from bnash.env.layouts import STUDY_LAYOUTS, LayoutError, load_layout, parse_grid
from bnash.env.observations.featurize_2019 import NUM_FEATURES_2019, Featurizer2019
from bnash.env.reference import reference_mdp, to_reference
from bnash.env.state import CELL, COUNTERS, DIR, HELD, BatchState, StateSpec, start_state

planners = pytest.importorskip("overcooked.planning.planners")

HUMAN_STATES_PER_LAYOUT = 250
PLAY_STEPS_PER_LAYOUT = 600
RANDOM_STATES_PER_LAYOUT = 250


class PatchedMotionPlanner(planners.MotionPlanner):
    """The reference planner with ``min_cost_to_feature`` as ``featurize_state`` calls it.

    overcooked 0.2.1's ``featurize_state`` passes ``with_argmin=True``, which its
    ``min_cost_to_feature`` no longer takes (``TypeError``, see the test below). Its new
    body also returns the first candidate when none is reachable and fails on an empty list. This
    is the upstream overcooked_ai behaviour that ``featurize_state`` was written against: the
    argmin is ``None`` when no candidate can be reached, which ``featurize_state`` encodes as (0, 0)
    or a pot that does not exist.
    """

    def min_cost_to_feature(self, start_pos_and_or, feature_pos_list, with_argmin=False):  # type: ignore[override]
        min_dist, best = np.inf, None
        for feature_pos in feature_pos_list:
            for goal in self.motion_goals_for_pos[feature_pos]:
                if not self.is_valid_motion_start_goal_pair(start_pos_and_or, goal):
                    continue
                dist = self.get_gridworld_distance(start_pos_and_or, goal)
                if dist < min_dist:
                    best, min_dist = feature_pos, dist
        return (min_dist + 1, best) if with_argmin else min_dist + 1


def _reference_mlam(mdp, counter_goals: str, planner_class=PatchedMotionPlanner):
    goals = [] if counter_goals == "none" else list(mdp.get_counter_locations())
    # featurize_state only reads mlam.motion_planner; building it directly writes no pickle.
    return types.SimpleNamespace(motion_planner=planner_class(mdp, counter_goals=goals))


def _states(layout_name: str, human_data_dir) -> BatchState:
    layout = load_layout(layout_name)
    rng = np.random.default_rng(sum(map(ord, layout_name)))
    trials = load_trials(human_data_dir, layout_name, "train")
    rows = rng.choice(trials.num_transitions, HUMAN_STATES_PER_LAYOUT, replace=False)
    played = []
    state = start_state(layout)
    for _ in range(PLAY_STEPS_PER_LAYOUT):
        state = step(state, noisy_greedy_actions(state, rng, noise=0.3)).state
        played.append(state.data)
    return BatchState(layout, np.concatenate([trials.state[rows], *played, _random_states(layout, rng)]).astype(np.int32))


def _random_states(layout, rng: np.random.Generator) -> np.ndarray:
    """Valid states with objects strewn on counters and pots in every phase, to reach rare cases."""
    data = start_state(layout, RANDOM_STATES_PER_LAYOUT).data.copy()
    floor = np.flatnonzero(layout.terrain == C.FLOOR)
    spec = StateSpec.of(layout)
    for row in data:
        row[CELL : CELL + 2] = rng.choice(floor, 2, replace=False)
        row[DIR : DIR + 2] = rng.integers(0, 4, 2)
        row[HELD : HELD + 2] = rng.integers(0, C.NUM_OBJECTS, 2)
        row[COUNTERS : spec.pot_onions] = rng.choice(C.NUM_OBJECTS, layout.num_counters, p=[0.7, 0.1, 0.1, 0.1])
        for k in range(layout.num_pots):
            onions = int(rng.integers(0, 4))
            row[spec.pot_onions + k] = onions
            row[spec.pot_tick + k] = rng.integers(0, C.COOK_TIME_TICKS + 1) if onions == 3 and rng.random() < 0.8 else -1
    return data


@pytest.mark.slow
@pytest.mark.data
@pytest.mark.parametrize("counter_goals", ["none", "all"])
@pytest.mark.parametrize("layout_name", STUDY_LAYOUTS)
def test_featurize_matches_reference(layout_name: str, counter_goals: str, human_data_dir) -> None:
    layout = load_layout(layout_name)
    mdp = reference_mdp(layout)
    mlam = _reference_mlam(mdp, counter_goals)
    states = _states(layout_name, human_data_dir)
    ours = Featurizer2019(layout, counter_goals).encode(states)  # type: ignore[arg-type]
    assert ours.shape == (states.num_games, 2, NUM_FEATURES_2019)
    seen = np.zeros(NUM_FEATURES_2019, dtype=bool)
    for g in range(states.num_games):
        theirs = np.stack(mdp.featurize_state(to_reference(states, g), mlam))
        assert theirs.shape == ours[g].shape
        if not np.array_equal(ours[g], theirs):
            bad = np.argwhere(ours[g] != theirs)
            raise AssertionError(
                f"{layout_name} ({counter_goals}) state {g}: {states.to_dict(g)}\n"
                f" differ at (player, index) {bad.tolist()}: bnash {ours[g][tuple(bad.T)]} reference {theirs[tuple(bad.T)]}"
            )
        seen |= (theirs != 0).any(axis=0)
    # The states are only a proof if they light up the features: every group that can be non-zero
    # on this layout was non-zero somewhere (tomatoes never; counters only when they are goals).
    groups = {"orientation": [0, 1, 2, 3], "held onion": [4], "held soup": [5], "held dish": [6],
              "onion": [8, 9], "dish": [12, 13], "soup onions": [16], "serving": [18, 19]}
    if counter_goals == "all":
        groups |= {"counter soup": [14, 15], "empty counter": [20, 21]}
    fields = ("exists", "empty", "full", "cooking", "ready", "onions", "tomatoes", "cook time", "delta")
    for slot in range(min(layout.num_pots, 2)):
        at = 22 + 10 * slot
        groups |= {f"pot {slot} {name}": [at + k] for k, name in enumerate(fields[:6])}
        groups |= {f"pot {slot} cook time": [at + 7], f"pot {slot} delta": [at + 8, at + 9]}
    groups |= {f"wall {d}": [42 + d] for d in range(4)}
    missing = [name for name, idx in groups.items() if not seen[idx].any()]
    assert not missing, f"{layout_name} ({counter_goals}): features never non-zero: {missing}"
    assert not seen[[7, 10, 11, 17, 28, 38]].any(), "a tomato feature is set"


def test_reference_featurize_is_broken_unpatched() -> None:
    """The reference bug the patch works around; if this fails, the reference was fixed."""
    layout = load_layout("cramped_room")
    mdp = reference_mdp(layout)
    mlam = _reference_mlam(mdp, "none", planner_class=planners.MotionPlanner)
    with pytest.raises(TypeError, match="with_argmin"):
        mdp.featurize_state(to_reference(start_state(layout)), mlam)


def test_unreachable_pot_is_refused_at_setup() -> None:
    walled = parse_grid(["XXPXX", "XXXXX", "O12 X", "XDXSX"], name="walled_pot")
    with pytest.raises(LayoutError, match=r"walled_pot.*pot"):
        Featurizer2019(walled)
