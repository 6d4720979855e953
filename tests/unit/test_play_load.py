"""The load figures of games played at once (bnash.play.load), on games made up here."""

from __future__ import annotations

from bnash.play.client import RemoteGame
from bnash.play.load import tick_figures


def _game(lateness_ms: list[float], ended: str | None = "finished") -> RemoteGame:
    n = len(lateness_ms)
    return RemoteGame(hello={}, end=None if ended is None else {"ended": ended}, lateness_ms=lateness_ms,
                      agent_late=[False] * (n - 1) + [True], arrival_s=[0.1 * i for i in range(n)],
                      agent_ms=[50.0] + [4.0] * (n - 1), agent_cpu_ms=[40.0] + [3.0] * (n - 1))


def test_the_figures_leave_out_each_games_first_state_and_count_the_late_ticks() -> None:
    games = [_game([500.0, 1.0, 2.0, 30.0]), _game([500.0, 3.0, 120.0, 4.0], ended="disconnected")]
    row = tick_figures(games, tick_ms=100)
    assert (row["games"], row["finished"], row["ticks"]) == (2, 1, 6)  # the first states (500 ms) left out
    assert row["lateness_ms"]["max"] == 120.0 and row["lateness_ms"]["p50"] == 3.5
    assert row["share_late_over_20ms"] == round(2 / 6, 4) and row["overruns"] == 1  # 30 and 120; only 120 > a tick
    assert row["share_waited_for_agent"] == round(2 / 6, 4)
    assert row["agent_ms"]["max"] == 4.0 and row["agent_cpu_ms"]["p50"] == 3.0  # the first plan (model loading) left out
    assert row["client_interval_jitter_ms"]["max"] == 0.0  # states 100 ms apart at a 100 ms tick


def test_no_games_give_no_ticks() -> None:
    row = tick_figures([], tick_ms=100)
    assert row["ticks"] == 0 and row["lateness_ms"] == {} and row["overruns"] == 0
