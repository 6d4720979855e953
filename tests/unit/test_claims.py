"""The paired difference by seed that the ablations and the sweeps' comparisons report."""

from __future__ import annotations

import math

import pytest
from scipy import stats

from bnash.evaluate.claims import paired_seed_difference


def test_paired_seed_difference_pairs_the_common_seeds_and_tests_one_sided() -> None:
    mine = {0: 12.0, 1: 15.0, 2: 11.0, 3: 20.0}
    base = {0: 10.0, 1: 10.0, 2: 12.0, 4: 99.0}  # seed 3 and 4 have no pair
    out = paired_seed_difference(mine, base)
    assert out["seeds"] == [0, 1, 2]
    assert out["diff"] == pytest.approx(2.0) and out["stderr"] == pytest.approx(stats.sem([2.0, 5.0, -1.0]))
    assert out["p_greater"] == pytest.approx(stats.ttest_1samp([2.0, 5.0, -1.0], 0.0, alternative="greater").pvalue)


def test_with_no_spread_the_sign_decides_and_one_seed_has_no_error() -> None:
    assert paired_seed_difference({0: 3.0, 1: 4.0}, {0: 1.0, 1: 2.0})["p_greater"] == 0.0
    assert paired_seed_difference({0: 1.0, 1: 2.0}, {0: 3.0, 1: 4.0})["p_greater"] == 1.0
    assert math.isnan(paired_seed_difference({0: 1.0}, {0: 0.0})["stderr"])
