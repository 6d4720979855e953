"""benchmarks/ablations.py's paired statistics: per-seed differences, their direction and their p-value."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest
from scipy import stats

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "ablations.py"


@pytest.fixture(scope="module")
def ablations() -> ModuleType:
    spec = importlib.util.spec_from_file_location("ablations_script", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _row(per_seed: list[float], bayes_nash: bool = False) -> dict:
    row = {"mean": sum(per_seed) / len(per_seed), "per_seed": {str(s): v for s, v in enumerate(per_seed)}}
    return {**row, "constant_game_share": 0.1} if bayes_nash else row


def test_the_paired_difference_follows_the_seeds_not_the_spread(ablations: ModuleType) -> None:
    # Seeds differ by 80 but the agent is 10 above the reference on every one but the last.
    rows = {"PPO_noop0.75": _row([80, 160, 120, 150, 100]), "B": _row([90, 170, 130, 160, 104], bayes_nash=True)}
    result = ablations.paired_difference(rows, "B", "PPO_noop0.75")
    assert result["diff"] == pytest.approx(8.8)
    assert result["ratio"] == pytest.approx(rows["B"]["mean"] / rows["PPO_noop0.75"]["mean"])
    expected = stats.ttest_1samp([10, 10, 10, 10, 4], 0.0, alternative="greater").pvalue
    assert result["p"] == pytest.approx(expected) and result["p"] < 0.001
    # Swapped, the same difference is negative and its p-value is the complement.
    swapped = ablations.paired_difference(rows, "PPO_noop0.75", "B")
    assert swapped["diff"] == pytest.approx(-8.8) and swapped["p"] == pytest.approx(1 - expected)


def test_comparisons_pick_the_best_single_policy_and_each_ablation(ablations: ModuleType) -> None:
    default = ablations.DEFAULT_ROW
    rows = {"PPO_SP": _row([100, 100]), "PPO_noop0.75": _row([140, 150]), "PPO_BC": _row([170, 180]),
            default: _row([150, 160], bayes_nash=True), "k = 1": _row([140, 140], bayes_nash=True)}
    pairs = {(r["agent"], r["reference"]) for r in ablations.paired_comparisons(rows)}
    assert pairs == {(default, "PPO_noop0.75"), ("k = 1", "PPO_noop0.75"), (default, "PPO_BC"),
                     ("k = 1", "PPO_BC"), (default, "k = 1")}
    # Equal per-seed differences have no spread: the sign decides.
    assert ablations.paired_difference(rows, default, "PPO_noop0.75")["p"] == 0.0
