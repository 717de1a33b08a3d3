"""Statistics over the runs of an ablation: spread over seeds and paired tests against ``none``.

The paper reports one number per configuration out of 11 runs and no test. Here every figure is
a median over runs with its spread, and "the filter helps" is a paired claim: runs with the same
seed are compared (filter minus baseline), and a Wilcoxon signed-rank test says how likely such
differences are if the filter changed nothing. Two limits are stated rather than hidden: with few
pairs no p-value can be small (the exact two-sided test on n pairs cannot go below 2 / 2**n),
pairs with exactly equal RMSE carry no sign and are dropped (the "wilcox" zero method), and
seeds that reproduce the very same runs are one measurement, not several.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

ALPHA = 0.05


@dataclass(frozen=True)
class Spread:
    """Median and spread of one figure over runs (NaN everywhere when there are no runs).

    Attributes:
        n: runs counted.
        median, q1, q3, lo, hi: median, quartiles, minimum and maximum over runs.
    """

    n: int
    median: float
    q1: float
    q3: float
    lo: float
    hi: float

    @property
    def identical(self) -> bool:
        """True when every run gave exactly the same value (the seed changes nothing)."""
        return self.n > 1 and self.lo == self.hi


def spread(values: list[float] | np.ndarray) -> Spread:
    """Median, quartiles and range of the finite ``values``."""
    arr = np.asarray([v for v in values if v is not None], dtype=np.float64)
    arr = arr[np.isfinite(arr)]
    if arr.size == 0:
        nan = math.nan
        return Spread(0, nan, nan, nan, nan, nan)
    q1, med, q3 = np.percentile(arr, [25, 50, 75])
    return Spread(int(arr.size), float(med), float(q1), float(q3), float(arr.min()),
                  float(arr.max()))


def change_percent(baseline: float, value: float) -> float:
    """Relative change ``(value - baseline) / baseline`` in percent, as the paper's Tables 5-6.

    Negative means a lower error than the baseline (the paper's KITTI 07: 2.58 -> 2.13 m is
    -17.44 %). NaN when either is unknown or the baseline is zero.
    """
    if not (math.isfinite(baseline) and math.isfinite(value)) or baseline == 0:
        return math.nan
    return 100.0 * (value - baseline) / baseline


def min_attainable_p(n: int) -> float:
    """The smallest two-sided p-value an exact Wilcoxon signed-rank test on ``n`` pairs can give."""
    return 1.0 if n <= 0 else min(1.0, 2.0 / 2.0**n)


@dataclass(frozen=True)
class Paired:
    """A filter against the baseline over runs that share a seed.

    Attributes:
        n_pairs: seeds where both runs gave an RMSE.
        n_nonzero: pairs whose RMSE differ (the only ones with a sign).
        median_diff: median of (filter - baseline) RMSE over the pairs, units of the ATE.
        n_better: pairs where the filter's RMSE is lower.
        p_value: two-sided Wilcoxon signed-rank p-value, NaN when no test is possible.
        note: what the numbers allow one to say, in words.
    """

    n_pairs: int
    n_nonzero: int
    median_diff: float
    n_better: int
    p_value: float
    note: str


def paired_test(baseline: dict[int, float], other: dict[int, float]) -> Paired:
    """Pair runs by seed and test whether the filter changes the RMSE.

    Args:
        baseline: seed -> RMSE of the baseline (``none``) runs that succeeded.
        other: seed -> RMSE of the filter's runs that succeeded.
    """
    seeds = sorted(set(baseline) & set(other))
    diffs = np.asarray([other[s] - baseline[s] for s in seeds], dtype=np.float64)
    n = len(diffs)
    if n == 0:
        return Paired(0, 0, math.nan, 0, math.nan, "no paired runs: no comparison possible")
    nonzero = diffs[diffs != 0]
    median = float(np.median(diffs))
    better = int(np.sum(diffs < 0))
    if nonzero.size == 0:
        return Paired(n, 0, median, 0, math.nan,
                      f"all {n} pairs identical: the filter changed nothing measurable")
    distinct = len({(baseline[s], other[s]) for s in seeds})
    if distinct == 1:
        # Every seed reproduced the same two runs: one measurement n times, not n measurements.
        return Paired(n, int(nonzero.size), median, better, math.nan,
                      f"all {n} seeds gave the same pair of runs: one independent comparison, "
                      "no test possible (the seed does not change the result)")
    from scipy.stats import wilcoxon

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        p = float(wilcoxon(nonzero, zero_method="wilcox").pvalue)
    note = _verdict(nonzero.size, p, median)
    if distinct < n:
        note += f"; only {distinct} of {n} seeds gave distinct pairs, so p is optimistic"
    return Paired(n, int(nonzero.size), median, better, p, note)


def _verdict(n_nonzero: int, p: float, median: float) -> str:
    floor = min_attainable_p(n_nonzero)
    if floor > ALPHA:
        return (f"n={n_nonzero} differing pairs is too few: the smallest possible p is "
                f"{floor:.3g} > {ALPHA}, so this cannot show an effect")
    if p < ALPHA:
        return f"{'lower' if median < 0 else 'higher'} error than none (p < {ALPHA})"
    return f"no significant difference from none (p >= {ALPHA})"
