"""The recording of ``bnash play`` games without a server: the 2019 strings read back exactly, a
journal left by a crash is recovered into the play split, a live game's journal is left alone."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from bnash.data.replay import replay
from bnash.data.trials import BOTH_SEATS, human_seats, load_play_games, load_trials, parse_action, parse_state
from bnash.env import constants as C
from bnash.env.dynamics import step
from bnash.env.greedy_cook import noisy_greedy_actions
from bnash.env.layouts import STUDY_LAYOUTS, load_layout
from bnash.env.state import TIMESTEP, start_state
from bnash.play.game import AgentSeat, LiveGame
from bnash.play.recording import (
    JournalWriter,
    finalize_journal,
    joint_action_repr_2019,
    journal_dir,
    read_journal,
    recover_journals,
    state_repr_2019,
)
from bnash.policies.base import StayPolicy


@pytest.mark.parametrize("layout_name", STUDY_LAYOUTS)
def test_2019_state_strings_read_back_to_the_same_states(layout_name: str) -> None:
    layout = load_layout(layout_name)
    rng = np.random.default_rng(0)
    state, seen = start_state(layout, 8), {"soup held": 0, "cooking": 0, "counter": 0}
    for _ in range(300):  # noisy greedy cooks make every object show up: onions, dishes, soups, cooking pots
        actions = noisy_greedy_actions(state, rng, noise=0.3)
        state = step(state, actions).state
        for row in state.data:
            expected = row.copy()
            expected[TIMESTEP] = 0  # the 2019 strings carry no clock
            assert np.array_equal(parse_state(layout, state_repr_2019(layout, row)), expected)
        seen["soup held"] += int((state.held == C.SOUP).sum())
        seen["cooking"] += int((state.pot_tick >= 0).sum())
        seen["counter"] += int((state.counter_objects != C.NOTHING).sum())
        for a0, a1 in actions:
            text = joint_action_repr_2019([a0, a1])
            assert [parse_action(a) for a in ast.literal_eval(text)] == [a0, a1]
    assert min(seen.values()) > 0, seen
    assert joint_action_repr_2019([C.STAY, C.INTERACT]) == "[[0, 0], 'INTERACT']"  # as the 2019 log writes it


def _game(data_dir: Path, steps: int, uid: str) -> LiveGame:
    """A game against the STAY policy with ``steps`` steps journaled, east and interact pressed."""
    game = LiveGame(load_layout("cramped_room"), {"kind": "policy", "policy": "stay"}, human_seat=1, horizon_steps=400,
                    tick_ms=150, participant=9, uid=uid)
    game.journal = JournalWriter(journal_dir(data_dir) / f"{uid}.jsonl", game.header())
    agent = AgentSeat(StayPolicy(), game.agent_seat, game.horizon_steps, np.random.default_rng(0))
    game.apply(agent.begin(game.state))
    for t in range(steps):
        game.press([C.WEST, C.INTERACT, C.NORTH][t % 3])
        game.advance(lateness_ms=0.0)
        game.apply(agent.plan(game.previous, np.array([game.last_joint]), game.state))
    return game


def test_a_crashed_servers_journal_is_recovered_and_a_live_one_is_left_alone(tmp_path: Path) -> None:
    crashed = _game(tmp_path, 25, "crashed")
    assert crashed.journal is not None
    # A crash: no end line, the lock gone with the process, half a line written.
    crashed.journal._live.release()
    crashed.journal._file.write('{"kind": "step", "t": 25, "sta')
    crashed.journal._file.close()
    live = _game(tmp_path, 5, "live")
    assert read_journal(journal_dir(tmp_path) / "crashed.jsonl").end is None

    (recovered,) = recover_journals(tmp_path)  # what a new server does at start
    assert (recovered.game, recovered.steps) == (0, 25)
    assert (journal_dir(tmp_path) / "live.jsonl").is_file()  # its server still holds its lock
    trials = load_trials(tmp_path, "cramped_room", "play")
    assert trials.num_transitions == 25 and replay(trials).exact
    assert (trials.joint_action[:, 1][:3] == [C.WEST, C.INTERACT, C.NORTH]).all()  # the person sat in seat 1
    assert (trials.joint_action[:, 0] == C.STAY).all()
    assert (human_seats(tmp_path, trials) == 1).all()
    (meta,) = load_play_games(tmp_path, "cramped_room")
    assert meta["ended"] == "recovered" and meta["participant"] == 9 and meta["uid"] == "crashed"

    assert live.journal is not None
    live.journal.close("finished", steps=live.t, score=live.score)
    finished = finalize_journal(tmp_path, live.journal.path)
    assert finished is not None and finished.game == 1
    again = finalize_journal(tmp_path, journal_dir(tmp_path) / "done" / "live.jsonl")  # idempotent
    assert again is not None and again.game == 1
    assert [g["ended"] for g in load_play_games(tmp_path, "cramped_room")] == ["recovered", "finished"]
    trials = load_trials(tmp_path, "cramped_room", "play")
    assert trials.num_games == 2 and trials.num_transitions == 30 and (trials.worker == 9).all()
    assert not list(journal_dir(tmp_path).glob("*.jsonl"))


@pytest.mark.data
def test_the_2019_splits_have_two_people_per_row(human_data_dir: Path) -> None:
    trials = load_trials(human_data_dir, "cramped_room", "train")
    assert (human_seats(human_data_dir, trials) == BOTH_SEATS).all()
