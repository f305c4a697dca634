"""RMS ratio intervals: coverage on long-memory nulls, known ratios, degenerate input.

Coverage tolerances are binomial: with R repetitions of a 95 % interval the number that
cover is Binomial(R, 0.95), standard deviation sqrt(0.95 * 0.05 / R) (0.018 for R = 150);
a calibrated method lies within 3 of them of 0.95 (failure probability ~ 0.3 %), i.e.
above 0.897. The old in-segment moving-block bootstrap covers ~0.76 here (measured, 400 reps).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter
from scipy.stats import t as stats_t

from aoctl.metrics.fgn import fgn
from aoctl.metrics.intervals import (
    MEMORY_OVER_TAU,
    contrast_variance,
    influence_log_median,
    memory_frames,
    ratio_interval,
    variance_time_quantile,
    variance_time_variance,
)
from aoctl.plan import load_plan
from aoctl.science.bootstrap import ratio_intervals

REPS = 150
LOW = 0.95 - 3 * math.sqrt(0.95 * 0.05 / REPS)  # 0.897


def ar1_pair(phi: float, n: int, rng: np.random.Generator, level: float = 100.0):
    """Two adjacent halves of one log-normal AR(1) series (memory time 1 / (1 - phi))."""
    burn = int(20 / (1 - phi))
    x = lfilter([1.0], [1.0, -phi], rng.standard_normal(2 * n + burn))[burn:]
    x = level * np.exp(0.1 * x * math.sqrt(1 - phi**2))
    return x[:n], x[n:]


def test_long_memory_null_pair_old_method_is_overconfident_new_one_covers():
    """AR(1) with memory 50 frames, 1000-frame halves: same process, true ratios 1.

    The segments are longer than the memory (correlation 1e-4 after 460 frames), so
    both methods apply: the kernel (memory given) and the variance-time (memory unknown).
    """
    rng = np.random.default_rng(16)
    old = {"median": 0, "std": 0}
    new = {(stat, memory): 0 for stat in old for memory in (460, None)}
    for _ in range(REPS):
        a, b = ar1_pair(0.98, 1000, rng)
        boot = ratio_intervals(a, b, rng, n_boot=200)
        for stat, memory in new:
            lo, hi = ratio_interval(a, b, stat, memory=memory)["ci"]
            new[(stat, memory)] += lo <= 1 <= hi
        for stat in old:
            lo, hi = boot[f"{stat}_ratio_ci"]
            old[stat] += lo <= 1 <= hi
    for stat in old:
        assert old[stat] / REPS < LOW, (stat, old[stat])  # measurably over-confident
    for key, hits in new.items():
        assert LOW <= hits / REPS <= 1.0, (key, hits)


def test_segments_within_the_memory_need_the_variance_time_method():
    """AR(1) of correlation time 100 frames, 500-frame halves: the kernel misses.

    Its bandwidth and the segment-centred influence series cannot see covariance beyond
    the segment (measured: 0.87 median, 0.79 std); the variance-time extrapolation, which
    ``memory`` longer than the segment selects, covers (145 and 142 of 150). The memory
    is given as its critical value's model counts it, 22 correlation times (2200 frames);
    given as 5 (501 frames) the interval covers only 138 and 137 (docs/statistics.md).
    """
    rng = np.random.default_rng(17)
    kernel, vt = {"median": 0, "std": 0}, {"median": 0, "std": 0}
    for _ in range(REPS):
        a, b = ar1_pair(0.99, 500, rng)
        for stat in kernel:
            short = ratio_interval(a, b, stat, memory=500)
            long = ratio_interval(a, b, stat, memory=2200)
            assert (short["method"], long["method"]) == ("kernel", "variance-time")
            kernel[stat] += short["ci"][0] <= 1 <= short["ci"][1]
            vt[stat] += long["ci"][0] <= 1 <= long["ci"][1]
    assert sum(kernel.values()) / (2 * REPS) < LOW, kernel  # over-confident on average
    assert all(LOW <= h / REPS <= 1.0 for h in vt.values()), vt


def test_memory_is_two_and_four_crossing_times_of_the_slowest_layer():
    """KAON 303 (6.7 m/s ground layer) on Keck (10 m, 1 kHz): 2 (4) x 10 / 6.7 s."""
    config = load_plan(Path(__file__).parents[1] / "experiments" / "bench-integrator.yaml").resolved
    assert memory_frames(config) == math.ceil(2 * 10.0 / 6.7 * 1000)  # 2986: the median's
    assert memory_frames(config, "std") == math.ceil(4 * 10.0 / 6.7 * 1000)
    slow = {**config, "atmosphere": {**config["atmosphere"],
                                     "wind_speed_log": [[0, 1.0], [600, 0.5]]}}
    assert memory_frames(slow) == math.ceil(2 * 10.0 / (0.5 * 6.7) * 1000)
    still = {**config, "atmosphere": {**config["atmosphere"], "layers": [
        {**config["atmosphere"]["layers"][0], "wind_speed_ms": 0.0}]}}
    assert memory_frames(still) is None  # frozen screen: never forgets
    assert memory_frames(None) is None and memory_frames({"system": {}}) is None


def test_known_ratio_is_covered_for_independent_normal_segments():
    """Medians 100 / 80 and stds 10 / 5: the intervals hold 1.25 and 2.0 as often as stated."""
    rng = np.random.default_rng(5)
    hits = {(stat, memory): 0 for stat in ("median", "std") for memory in (1, None)}
    for _ in range(REPS):
        a, b = rng.normal(100, 10, 2000), rng.normal(80, 5, 2000)
        for (stat, memory), truth in zip(hits, (1.25, 1.25, 2.0, 2.0), strict=True):
            lo, hi = ratio_interval(a, b, stat, memory=memory)["ci"]
            hits[(stat, memory)] += lo <= truth <= hi
    assert all(LOW <= h / REPS <= 1.0 for h in hits.values()), hits


def test_kernel_variance_matches_the_iid_theory_for_the_median():
    """Var(log median) = pi sigma^2 / (2 n m^2) per segment for normal data (Serfling 2.3.3)."""
    rng = np.random.default_rng(3)
    n, m, s = 20000, 100.0, 10.0
    var = [contrast_variance(influence_log_median(rng.normal(m, s, n)),
                             influence_log_median(rng.normal(m, s, n)), 200)
           for _ in range(20)]
    theory = 2 * math.pi * s**2 / (2 * n * m**2)
    assert np.mean(var) == pytest.approx(theory, rel=0.1)  # 20 estimates of ~5 % noise each


def test_variance_time_recovers_short_memory_scaling():
    """White noise: D(l) ~ 1 / l, so 2 D(T) is the iid variance of the log std ratio."""
    rng = np.random.default_rng(4)
    n = 8000
    var = [variance_time_variance(rng.normal(100, 10, n), rng.normal(100, 10, n))
           for _ in range(40)]
    theory = 2 * (1 / (2 * (n - 1)))  # Var(log s) = 1 / (2 (n - 1)) per normal segment
    assert np.median(var) == pytest.approx(theory, rel=0.35)  # 8 differences per estimate


def test_degenerate_input_gives_no_interval():
    rng = np.random.default_rng(0)
    a = rng.normal(100, 5, 500)
    for stat in ("median", "std"):
        assert ratio_interval(a[:10], a, stat)["ci"] == [None, None]
        assert ratio_interval(np.full(500, 3.0), a, stat)["ci"] == [None, None]
    out = ratio_interval(a, a[::-1] * 0.8, "median", memory=100)
    lo, hi = out["ci"]
    assert lo < np.median(a) / np.median(a * 0.8) < hi
    assert out["dof"] == pytest.approx(3.0) and out["bandwidth"] == 500
    assert out["method"] == "kernel"
    assert ratio_interval(a, a * 0.8, "median")["method"] == "variance-time"


def variance_time_coverage_theory(cov: np.ndarray, q: float, reps: int = 200_000) -> float:
    """Coverage of ``L +- q se`` of the variance-time method on Gaussian quarter statistics.

    The method sees two segments as 8 quarter-block statistics; when these are a Gaussian
    vector of covariance ``cov`` (8 x 8), Monte Carlo of that vector through the method's
    arithmetic (slope of the log half-mean-square adjacent differences at T/2, T/4
    clipped to [-1, 0], weighted intercept, extrapolated to 2 D(T)) gives its coverage
    exactly. Written here independently of ``aoctl.metrics.intervals``.
    """
    y = np.random.default_rng(99).standard_normal((reps, 8)) @ np.linalg.cholesky(cov).T
    logs_d, w = [], []
    for blocks in (2, 4):
        b = y.reshape(reps, 2, blocks, -1).mean(axis=3)  # (segment, block)
        d = np.diff(b, axis=2).reshape(reps, -1)
        logs_d.append(np.log(np.mean(d**2, axis=1) / 2))
        w.append(d.shape[1])
    l = np.log([2.0, 1.0])  # T/2, T/4 with T = 4 quarters
    slope = np.clip((logs_d[1] - logs_d[0]) / (l[1] - l[0]), -1.0, 0.0)
    intercept = (w[0] * (logs_d[0] - slope * l[0]) + w[1] * (logs_d[1] - slope * l[1])) / sum(w)
    var = 2 * np.exp(intercept + slope * math.log(4.0))
    L = y[:, :4].mean(axis=1) - y[:, 4:].mean(axis=1)
    return float(np.mean(np.abs(L) <= q * np.sqrt(var)))


def fgn_quarter_covariance(H: float) -> np.ndarray:
    """Quarter-block means of fGn are fGn with the same H (self-similarity)."""
    k = np.arange(8)
    g = 0.5 * (np.abs(k + 1) ** (2 * H) - 2 * k ** (2 * H) + np.abs(k - 1) ** (2 * H))
    return g[np.abs(k[:, None] - k[None, :])]


def ar1_quarter_covariance(phi: float, a: int) -> np.ndarray:
    """Covariance of 8 adjacent a-frame block means of a unit-variance AR(1), exactly.

    Blocks k apart: sum over the frame lags h of (a - |h - k a|)_+ phi^|h| / a^2.
    """
    h = np.arange(-a, 8 * a + a)
    rho = phi ** np.abs(h)
    c = [float(np.sum(np.clip(a - np.abs(h - k * a), 0, None) * rho)) / a**2 for k in range(8)]
    k = np.arange(8)
    return np.array(c)[np.abs(k[:, None] - k[None, :])]


def ar1_series(n: int, phi: float, draws: int, rng: np.random.Generator) -> np.ndarray:
    """``draws`` stationary unit-variance AR(1) series of ``n`` frames."""
    e = rng.standard_normal((draws, n)) * math.sqrt(1 - phi**2)
    x0 = rng.standard_normal((draws, 1))
    return lfilter([1.0], [1.0, -phi], e, axis=1, zi=phi * x0)[0]


@pytest.mark.parametrize("H", [0.5, 0.9])
def test_variance_time_estimate_on_exact_long_memory_follows_its_theory(H):
    """fGn nulls: the code's variance-time standard error behaves as its exact law says.

    Coverage of ``L +- t3(0.975) se`` (a fixed reference critical value: this checks the
    variance estimate, the next test the critical value). The theory (0.98 at H = 0.5,
    no memory, where clipping the slope at -1 keeps only the over-estimates; 0.94 at
    H = 0.9) is docs/statistics.md's fGn table. 1000 pairs of 512-frame halves:
    3 binomial standard deviations (0.013 at 0.98, 0.023 at 0.94), plus 0.01 because
    block medians of fGn are only asymptotically its block means (Hermite rank 1).
    """
    q3 = float(stats_t.ppf(0.975, 3))
    theory = variance_time_coverage_theory(fgn_quarter_covariance(H), q3)
    x = 100.0 + fgn(1024, H, 500, np.random.default_rng([16, int(H * 100)]))
    hits = 0
    for pair in x:
        r = ratio_interval(pair[:512], pair[512:], "median", memory=None)
        hits += abs(math.log(np.median(pair[:512]) / np.median(pair[512:]))) <= q3 * r["se_log"]
    sd = math.sqrt(theory * (1 - theory) / x.shape[0])
    assert abs(hits / x.shape[0] - theory) <= 3 * sd + 0.01, (hits, theory)
    assert 0.92 <= theory <= 0.99


@pytest.mark.parametrize("fraction", [0.05, 0.95])
def test_variance_time_critical_value_covers_under_its_memory_model(fraction):
    """Segments of ``fraction`` of the memory, AR(1) of correlation time m / 22: 95 %.

    The critical value is the exact law's 95 % point when the memory is 22 correlation
    times of an exponentially correlated series (aoctl.metrics.intervals). Two checks:
    (1) this test's own exact law (discrete AR(1) quarter means, another Monte Carlo
    seed) with the code's critical value covers 0.95 within 0.003 (two independent
    200 000-draw Monte Carlos, sd 0.0005 each: 3 sd of their difference is 0.0021; the
    continuous-time model's discretisation is 1e-6), where Student's t with
    3 dof, the method before, gives 0.87 and 0.97: a wrong critical value fails it;
    (2) the code on 1500 AR(1) null pairs of 1024-frame halves covers 0.95 within 3
    binomial sd (0.017) plus 0.01 (block medians, not means); t3 covers 0.87 at 0.05.
    """
    T = 1024
    memory = round(T / fraction)
    phi = math.exp(-MEMORY_OVER_TAU / memory)
    cov = ar1_quarter_covariance(phi, T // 4)
    q = variance_time_quantile(T, memory)
    assert abs(variance_time_coverage_theory(cov, q) - 0.95) <= 0.003
    assert abs(variance_time_coverage_theory(cov, float(stats_t.ppf(0.975, 3))) - 0.95) > 0.02
    x = 100.0 + ar1_series(2 * T, phi, 1500, np.random.default_rng([16, round(fraction * 100)]))
    hits = 0
    for pair in x:
        r = ratio_interval(pair[:T], pair[T:], "median", memory=memory)
        assert r["method"] == "variance-time"
        assert stats_t.ppf(0.975, r["dof"]) == pytest.approx(q)
        hits += r["ci"][0] <= 1 <= r["ci"][1]
    sd = math.sqrt(0.95 * 0.05 / x.shape[0])
    assert abs(hits / x.shape[0] - 0.95) <= 3 * sd + 0.01, hits


def test_variance_time_critical_value_at_another_level_and_the_documented_points():
    """The critical value follows ``level``, and its values are docs/statistics.md's.

    At level 0.90 and T = m / 2 this test's own AR(1) law covers 0.90 within 0.003 (two
    200 000-draw Monte Carlos, sd 0.0007 each at 0.90: 3 sd of the difference 0.003).
    The documented values (1 s stds and medians, 5 s stds of the bench plan, no finite
    memory) within 0.01: rounding to 2 decimals plus another LAPACK's eigenvector signs
    (0.1 %).
    """
    T, memory = 1024, 2048
    cov = ar1_quarter_covariance(math.exp(-22.0 / memory), T // 4)
    q90 = variance_time_quantile(T, memory, level=0.90)
    assert q90 < variance_time_quantile(T, memory)
    assert abs(variance_time_coverage_theory(cov, q90) - 0.90) <= 0.003
    for T, memory, documented in ((1000, 5971, 3.74), (1000, 2986, 3.09), (5000, 5971, 2.61),
                                  (100, None, 4.79)):
        assert variance_time_quantile(T, memory) == pytest.approx(documented, abs=0.01)
    with pytest.raises(ValueError, match="memory"):
        variance_time_quantile(T, 0)
