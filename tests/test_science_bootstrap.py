"""Moving-block bootstrap: Politis-White block lengths and intervals that respect correlation."""

from __future__ import annotations

import numpy as np
import pytest

from aoctl.science.bootstrap import block_length, bootstrap_stat, ratio_intervals


def ar1(phi: float, n: int, rng: np.random.Generator) -> np.ndarray:
    e = rng.standard_normal(n)
    x = np.empty(n)
    x[0] = e[0] / np.sqrt(1 - phi**2)
    for k in range(1, n):
        x[k] = phi * x[k - 1] + e[k]
    return x


def test_block_length_matches_the_ar1_optimum(rng):
    """AR(1): b_opt = (6 phi^2 / (1 - phi^2)^2)^(1/3) n^(1/3) for the block bootstrap."""
    n = 20000
    for phi in (0.7, 0.9):
        theory = (6 * phi**2 / (1 - phi**2) ** 2) ** (1 / 3) * n ** (1 / 3)
        est = np.median([block_length(ar1(phi, n, rng)) for _ in range(5)])
        assert est == pytest.approx(theory, rel=0.35)
    assert block_length(rng.standard_normal(n)) < 3


def test_intervals_cover_the_truth_for_correlated_series(rng):
    """Two independent AR(1) stretches of the same process: true ratios are 1.

    The block intervals cover 1 in most repetitions; single-value resampling (b = 1)
    would be several times too narrow.
    """
    hits_med = hits_std = 0
    widths_block, widths_iid = [], []
    reps = 40
    for _ in range(reps):
        a, b = ar1(0.95, 6000, rng) + 20, ar1(0.95, 6000, rng) + 20
        ci = ratio_intervals(a, b, rng, n_boot=300)
        hits_med += ci["median_ratio_ci"][0] <= 1 <= ci["median_ratio_ci"][1]
        hits_std += ci["std_ratio_ci"][0] <= 1 <= ci["std_ratio_ci"][1]
        widths_block.append(np.diff(ci["std_ratio_ci"])[0])
        s1 = bootstrap_stat(a, lambda v: np.std(v, axis=1), 300, rng, b=1)
        s2 = bootstrap_stat(b, lambda v: np.std(v, axis=1), 300, rng, b=1)
        widths_iid.append(np.diff(np.percentile(s1 / s2, [2.5, 97.5]))[0])
    assert hits_med >= 0.8 * reps and hits_std >= 0.8 * reps
    assert np.median(widths_block) > 3 * np.median(widths_iid)


def test_ratio_intervals_shape_and_degenerate_input(rng):
    a = rng.normal(100, 5, 500)
    b = rng.normal(80, 3, 500)
    ci = ratio_intervals(a, b, rng, n_boot=200)
    lo, hi = ci["median_ratio_ci"]
    assert lo < np.median(a) / np.median(b) < hi
    lo, hi = ci["std_ratio_ci"]
    assert lo < np.std(a, ddof=1) / np.std(b, ddof=1) < hi
    assert ratio_intervals(a[:1], b, rng)["median_ratio_ci"] == [None, None]
