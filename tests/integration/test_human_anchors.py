"""Human-human anchors: per-game returns of the 2019 games, by hand and on the real trials."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bnash.data.anchors import GameReturns, anchor_summary, game_returns
from bnash.data.trials import SPLITS, load_trials
from bnash.env.layouts import STUDY_LAYOUTS


def test_game_returns_by_hand() -> None:
    # Game 0: 5 steps, soups at steps 1 and 4; game 1: 3 steps, a soup at step 0. Window of 2 steps.
    reward = np.array([0, 20, 0, 0, 20, 20, 0, 0])
    game = np.array([0, 0, 0, 0, 0, 1, 1, 1])
    step = np.array([0, 1, 2, 3, 4, 0, 1, 2])
    r = game_returns(reward, game, step, episode_steps=2)
    assert r.steps.tolist() == [5, 3] and r.full.tolist() == [40, 20] and r.first_400.tolist() == [20, 20]
    assert r.per_400 == pytest.approx([40 * 2 / 5, 20 * 2 / 3])
    s = anchor_summary(GameReturns.concat([r, r]))
    assert (s["games"], s["steps_min"], s["steps_max"]) == (4, 3, 5)
    assert s["full"] == {"mean": 30.0, "stderr": pytest.approx(np.std([40, 20, 40, 20], ddof=1) / 2)}


@pytest.mark.data
def test_anchors_of_the_2019_games(human_data_dir: Path) -> None:
    for layout in STUDY_LAYOUTS:
        for split in SPLITS:
            trials = load_trials(human_data_dir, layout, split)
            r = game_returns(trials.team_reward, trials.game, trials.step)
            assert r.steps.size == trials.num_games and r.steps.sum() == trials.num_transitions
            assert r.full.sum() == trials.team_reward.sum() and (r.first_400 <= r.full).all()
            assert (r.steps > 1100).all()  # every game is about three 400-step episodes
    test = load_trials(human_data_dir, "cramped_room", "test")
    s = anchor_summary(game_returns(test.team_reward, test.game, test.step))
    # Carroll et al.'s "human-human, first 400 steps" on cramped_room (REFERENCE §3) is these 8 games.
    assert s["games"] == 8 and s["first_400"]["mean"] == 97.5  # type: ignore[index]
