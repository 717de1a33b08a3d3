"""Statistics of an ablation: spreads, the paper's percentage, and honest paired tests."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import wilcoxon

from pyvslam.ablation.stats import change_percent, min_attainable_p, paired_test, spread


def test_spread_ignores_missing_values() -> None:
    s = spread([3.0, None, 1.0, float("nan"), 2.0])
    assert (s.n, s.median, s.lo, s.hi) == (3, 2.0, 1.0, 3.0)
    assert spread([]).n == 0 and math.isnan(spread([]).median)
    assert spread([0.5, 0.5]).identical and not spread([0.5]).identical


def test_change_percent_is_the_papers() -> None:
    # KITTI 07, Table 5: 2.58 m -> 2.13 m is the paper's -17.44 %
    assert change_percent(2.58, 2.13) == pytest.approx(-17.44, abs=0.005)
    assert math.isnan(change_percent(0.0, 1.0)) and math.isnan(change_percent(math.nan, 1.0))


def test_eleven_consistent_pairs_are_significant() -> None:
    rng = np.random.default_rng(1)
    base = {s: 2.5 + 0.1 * rng.random() for s in range(11)}
    other = {s: v - 0.3 - 0.01 * s for s, v in base.items()}
    p = paired_test(base, other)
    assert (p.n_pairs, p.n_nonzero, p.n_better) == (11, 11, 11)
    assert p.p_value == pytest.approx(min_attainable_p(11)) == pytest.approx(2 / 2**11)
    assert p.median_diff == pytest.approx(-0.35)
    assert "lower error" in p.note


def test_p_value_equals_scipy_on_mixed_signs() -> None:
    base = {s: 1.0 for s in range(8)}
    diffs = [0.3, -0.1, 0.25, 0.4, -0.05, 0.2, 0.15, 0.35]
    other = {s: 1.0 + d for s, d in enumerate(diffs)}
    p = paired_test(base, other)
    assert p.p_value == pytest.approx(wilcoxon(diffs).pvalue)
    assert p.n_better == 2 and p.median_diff == pytest.approx(np.median(diffs))


def test_small_n_cannot_show_an_effect() -> None:
    p = paired_test({0: 1.0, 1: 1.1, 2: 1.2}, {0: 0.5, 1: 0.6, 2: 0.65})
    assert p.p_value == pytest.approx(0.25) and "too few" in p.note


def test_identical_runs_are_said_so() -> None:
    same = paired_test({s: 1.0 for s in range(11)}, {s: 1.0 for s in range(11)})
    assert same.n_nonzero == 0 and math.isnan(same.p_value) and "changed nothing" in same.note
    # a deterministic VO: every seed gives the same two runs; 11 copies are not 11 samples
    copies = paired_test({s: 1.0 for s in range(11)}, {s: 0.8 for s in range(11)})
    assert math.isnan(copies.p_value) and "one independent comparison" in copies.note
    partly = paired_test({s: 1.0 + 0.01 * (s % 3) for s in range(11)},
                         {s: 0.8 for s in range(11)})
    assert "only 3 of 11" in partly.note


def test_pairs_need_the_same_seed() -> None:
    p = paired_test({0: 1.0, 1: 1.0}, {2: 0.5, 3: 0.5})
    assert p.n_pairs == 0 and math.isnan(p.p_value)
    assert paired_test({0: 1.0, 1: 2.0, 5: 3.0}, {1: 1.5, 5: 2.0, 7: 9.0}).n_pairs == 2
