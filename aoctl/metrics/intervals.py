"""Intervals for the RMS ratios of two adjacent segments: segment-long variance estimates.

A ratio ``ref / seg`` of two statistics (median or std of the per-frame RMS) is taken on
the log scale, ``L = log S(ref) - log S(seg)``, and linearised by influence functions:
``L ~ mean(u_ref) - mean(u_seg)`` with

    median:  u_t = (1/2 - 1[x_t <= m]) / (f(m) m)      (f: kernel density at the median)
    std:     u_t = ((x_t - xbar)^2 - s^2) / (2 s^2)

(Serfling 1980, Sec. 2.5 and 6.4). The per-frame RMS has memory longer than the pupil
crossing time (docs/statistics.md: 3 s for its median, 5-10 s for its std), so the
variance of ``L`` is a long-run variance: with ``z`` the two segments' influence series
end to end and ``w_t = 1/n_ref`` on the reference, ``-1/n_seg`` on the segment,

    Var(L) = sum_h A_h k(h/M) C(h),   A_h = sum_t w_t w_{t+h},   C(h) = (1/N) sum_t z_t z_{t+h}

with the Bartlett window k and a bandwidth ``M`` as long as the shorter segment: every
covariance the two segments can show enters, including the one across the switch. So
long a bandwidth leaves the variance estimate itself noisy; the interval uses Student's t
with the Bartlett window's equivalent degrees of freedom at zero frequency,
``nu = 1.5 N / M`` (Priestley 1981, Sec. 6.2.4; 3 for two equal segments), which is the
fixed-bandwidth ("fixed-b") view of Kiefer & Vogelsang (2005): a bandwidth proportional to
the sample and a critical value that carries the variance estimate's own noise.

The kernel needs the segment to be longer than the series' memory: a bandwidth bounded by
the segment cannot see covariance beyond it, and the segment-centred influence series
hides it (docs/statistics.md: the 1 s medians' kernel standard errors are 2/3 of the
true spread). The memory of the AO residual is counted in pupil crossing times of the
slowest turbulent layer, ``D / v_min``: the variance-time relation of the simulator's
residual levels off after 2 of them for the median (3 s for KAON 303's 6.7 m/s ground
layer on Keck's 10 m) and after 3-7 for the std (5-10 s), so the memories are
``2 D / v_min`` and ``4 D / v_min`` (docs/statistics.md). A segment shorter than its
statistic's memory, or any segment when the plan gives no moving layer, gets its
variance from the variance-time relation of the segments themselves instead: with
``D(l)`` half the mean squared difference of the log statistic (median or std) between
adjacent blocks of ``l`` frames inside each segment, ``D`` at ``l = T/2`` and ``T/4``
(``T`` the shorter segment) fixes
``log D = a + b log l`` (``b`` clipped to [-1, 0]: from no memory to no averaging at
all), extrapolated to ``Var(L) = 2 D(T)`` (the aggregated-variance method of long-memory
statistics, Beran 1994, Sec. 4.4). It rests on 8 block differences, too few to measure
the slope at the segment's own scale, so its calibration depends on how much memory is
left there, which the plan gives: ``T / m``. The critical value is the 95 % point of
``|L| / se`` in the method's exact law when the 8 quarter-segment statistics are block
means of an exponentially correlated (Ornstein-Uhlenbeck) series with correlation time
``tau = m / MEMORY_OVER_TAU`` (:func:`variance_time_quantile`; a studentised, bootstrap-t
critical value from a model whose one time scale is the plan's, Hall 1992;
Uhlenbeck & Ornstein 1930): 4.79 with all the memory left (``T << m``, or no finite
memory), 2.56 for the longest segment that gets this method (``T -> m``; the law's limit
with no memory left, ``T >> m``, is about 2.37). ``dof`` reports the Student-t degrees
of freedom with that critical value (1.8 to 5.1). The critical value is as good as the
model: on an AR(1) whose memory is 5 correlation times instead of 22, the interval
covers 91-92 % (docs/statistics.md). The Monte Carlo is reproducible bit for bit across
BLAS thread counts and to its own error (about 0.4 %) across LAPACK builds, whose
eigenvectors' signs may differ. docs/statistics.md measures the coverage of both methods
on the simulator's null comparisons and a comparison of known ratio, with held-out seeds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from functools import lru_cache
from typing import Any

import numpy as np
from scipy import optimize, stats

#: What summary.json says made an RMS ratio's interval, per method.
METHODS = {
    "kernel": "segment-long Bartlett kernel variance of the log ratio (influence function, "
              "t with 1.5 N/M dof; segments longer than the memory: 2 D / v_min for "
              "medians, 4 D / v_min for stds); docs/statistics.md",
    "variance-time": "variance-time extrapolation of adjacent-block log median / std "
                     "differences (blocks T/2, T/4; critical value of the method's exact law "
                     "under exponential correlation of time memory / 22; segments shorter "
                     "than the memory: 2 D / v_min for medians, 4 D / v_min for stds); "
                     "docs/statistics.md",
}
METHOD = ("kernel variance when the segments are longer than the turbulence's memory "
          "(2 D / v_min for medians, 4 D / v_min for stds), variance-time extrapolation "
          "when shorter; docs/statistics.md")
#: Memory of the residual RMS's median and std in pupil crossing times of the slowest
#: layer: where their variance-time relations level off (docs/statistics.md).
MEMORY_CROSSINGS = {"median": 2.0, "std": 4.0}
#: The memory in correlation times of the exponential model behind the variance-time
#: critical value: its l D(l) reaches 1 - 1.5 / 22 = 93 % of its plateau at l = m (the
#: median's variance-time row: 94 % at its memory, 3 s). Chosen on the coverage study's
#: first seeds, confirmed on held-out ones (docs/statistics.md, "How the rule was chosen").
MEMORY_OVER_TAU = 22.0
#: Draws of the exact-law Monte Carlo behind :func:`variance_time_quantile` (fixed seed;
#: the 95 % point's Monte Carlo error is about 0.5 %).
LAW_DRAWS = 200_000
#: Frames below which a segment gets no interval (4 blocks of at least 8 frames).
MIN_FRAMES = 32


def influence_log_median(x: np.ndarray) -> np.ndarray:
    """Influence function of log median(x) at each value (Silverman-bandwidth density)."""
    m = float(np.median(x))
    n = x.size
    s = float(np.std(x))
    iqr = float(np.subtract(*np.percentile(x, [75, 25])))
    spread = min(s, iqr / 1.34) if iqr > 0 else s
    h = 0.9 * spread * n ** -0.2
    if h <= 0 or m <= 0:
        return np.full(n, np.nan)
    f = float(np.mean(np.exp(-0.5 * ((x - m) / h) ** 2))) / (h * math.sqrt(2 * math.pi))
    return (0.5 - (x <= m)) / (f * m)


def influence_log_std(x: np.ndarray) -> np.ndarray:
    """Influence function of log std(x) at each value."""
    v = float(np.var(x, ddof=1))
    if v <= 0:
        return np.full(x.size, np.nan)
    return ((x - x.mean()) ** 2 - v) / (2 * v)


INFLUENCE = {"median": influence_log_median, "std": influence_log_std}


def contrast_variance(u_ref: np.ndarray, u_seg: np.ndarray, bandwidth: int) -> float:
    """Bartlett-window estimate of Var(mean(u_ref) - mean(u_seg)), segments end to end."""
    z = np.concatenate([u_ref, u_seg])
    n_ref, n = u_ref.size, z.size
    w = np.concatenate([np.full(n_ref, 1.0 / n_ref), np.full(u_seg.size, -1.0 / u_seg.size)])
    size = 1 << int(math.ceil(math.log2(2 * n)))
    fz, fw = np.fft.rfft(z, size), np.fft.rfft(w, size)
    lags = np.arange(bandwidth + 1)
    C = np.fft.irfft(fz * np.conj(fz), size)[lags] / n
    A = np.fft.irfft(fw * np.conj(fw), size)[lags]
    k = 1.0 - lags / (bandwidth + 1.0)
    return float(A[0] * C[0] + 2.0 * np.sum(A[1:] * C[1:] * k[1:]))


def variance_time_variance(ref: np.ndarray, seg: np.ndarray, stat: str = "std") -> float:
    """``2 D(T)`` extrapolated from adjacent-block differences at T/2 and T/4 (module doc)."""
    T = min(ref.size, seg.size)
    f = _BLOCK_STAT[stat]
    logs_l, logs_d, weights = [], [], []
    for j in (1, 2):
        length = T >> j
        d = np.concatenate([np.diff(f(x[: (x.size // length) * length].reshape(-1, length)))
                            for x in (ref, seg)])
        logs_l.append(math.log(length))
        logs_d.append(math.log(max(float(np.mean(d**2)) / 2.0, 1e-300)))
        weights.append(d.size)
    return float(_extrapolate(logs_l, logs_d, weights, math.log(T)))


def _extrapolate(logs_l: Sequence[float], logs_d: Sequence[Any], weights: Sequence[float],
                log_T: float) -> Any:
    """``2 D(T)`` from ``log D`` at two block lengths: the slope clipped to [-1, 0] and the
    difference-count-weighted intercept (module doc); ``logs_d`` floats or arrays of draws."""
    (l0, l1), (d0, d1), (w0, w1) = logs_l, logs_d, weights
    slope = np.clip((d1 - d0) / (l1 - l0), -1.0, 0.0)
    intercept = (w0 * (d0 - slope * l0) + w1 * (d1 - slope * l1)) / (w0 + w1)
    return 2.0 * np.exp(intercept + slope * log_T)


def _ou_quarter_covariance(x: float) -> np.ndarray:
    """Covariance of the 8 quarter-segment means of a unit Ornstein-Uhlenbeck series.

    ``x = T / tau``: quarters of ``a = x / 4`` correlation times; a block mean has variance
    ``(2 / a) (1 - (1 - e^-a) / a)`` and blocks ``k >= 1`` apart covariance
    ``((1 - e^-a) / a)^2 e^-(k-1) a`` (continuous time).
    """
    a = x / 4.0
    e = -math.expm1(-a)
    k = np.arange(8)
    c = np.where(k == 0, 2.0 / a * (1.0 - e / a),
                 (e / a) ** 2 * np.exp(-(np.maximum(k, 1) - 1) * a))
    return c[np.abs(k[:, None] - k[None, :])]


def variance_time_law(quarters: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The variance-time method on quarter-segment statistics: (L, its variance estimate).

    ``quarters`` is (draws, 8): 4 quarters of the reference, then 4 of the segment. The
    arithmetic of :func:`variance_time_variance` with T = 4 quarters.
    """
    draws = quarters.shape[0]
    logs_d, weights = [], []
    for blocks in (2, 4):
        b = quarters.reshape(draws, 2, blocks, -1).mean(axis=3)
        d = np.diff(b, axis=2).reshape(draws, -1)
        logs_d.append(np.log(np.maximum(np.mean(d**2, axis=1) / 2.0, 1e-300)))
        weights.append(d.shape[1])
    var = _extrapolate((math.log(2.0), 0.0), logs_d, weights, math.log(4.0))  # in quarters
    return quarters[:, :4].mean(axis=1) - quarters[:, 4:].mean(axis=1), var


@lru_cache(maxsize=256)
def _quantile(x: float, level: float) -> float:
    from threadpoolctl import threadpool_limits  # lazy: a run imports this module early

    cov = _ou_quarter_covariance(max(x, 1e-3))  # below 1e-3 the law no longer changes
    lam, vec = np.linalg.eigh(cov)
    rng = np.random.default_rng(20210727)
    with threadpool_limits(1, user_api="blas"):  # the same bits whatever the BLAS threads
        y = (rng.standard_normal((LAW_DRAWS, 8)) * np.sqrt(np.clip(lam, 0.0, None))) @ vec.T
    L, var = variance_time_law(y)
    return float(np.quantile(np.abs(L) / np.sqrt(var), level))


def variance_time_quantile(T: int, memory: int | None, level: float = 0.95) -> float:
    """Critical value of the variance-time interval for a segment of ``T`` frames.

    The ``level`` point of ``|L| / se`` when the quarter-segment statistics are block
    means of an exponentially correlated series of correlation time
    ``memory / MEMORY_OVER_TAU`` (Monte Carlo of the method's exact law, fixed seed);
    ``memory=None`` (no finite memory) is the limit ``T / tau -> 0``.
    """
    if memory is not None and memory <= 0:
        raise ValueError(f"memory must be a positive number of frames or None, got {memory}")
    x = 0.0 if memory is None else MEMORY_OVER_TAU * T / memory
    return _quantile(float(f"{x:.3g}"), float(level))


def equivalent_dof(q: float, level: float = 0.95) -> float:
    """Degrees of freedom of the Student t whose ``level`` two-sided point is ``q``."""
    p = 0.5 + level / 2.0
    if q <= stats.norm.ppf(p):
        return math.inf
    return float(optimize.brentq(lambda nu: stats.t.ppf(p, nu) - q, 0.05, 1e7))


_BLOCK_STAT = {
    "median": lambda b: np.log(np.median(b, axis=1)),
    "std": lambda b: np.log(np.std(b, axis=1, ddof=1)),
}


def log_ratio(ref: np.ndarray, seg: np.ndarray, stat: str) -> float:
    """``log S(ref) - log S(seg)`` for ``stat`` in ``median`` / ``std``."""
    if stat == "median":
        return math.log(float(np.median(ref)) / float(np.median(seg)))
    return math.log(float(np.std(ref, ddof=1)) / float(np.std(seg, ddof=1)))


def memory_frames(config: Mapping[str, Any] | None, stat: str = "median") -> int | None:
    """``stat``'s memory (``MEMORY_CROSSINGS`` x D / v_min) in frames from a resolved plan.

    ``v_min`` is the slowest layer with turbulence (``cn2_fraction > 0``) at the smallest
    factor of ``atmosphere.wind_speed_log``; ``D`` is ``system.diameter_m``. ``None``: no
    profile, or a still layer (a frozen screen never forgets).
    """
    try:
        atm, system = config["atmosphere"], config["system"]
        speeds = [float(la["wind_speed_ms"]) for la in atm["layers"]
                  if float(la.get("cn2_fraction", 1.0)) > 0]
        factor = min([float(f) for _, f in (atm.get("wind_speed_log") or [])] or [1.0])
        diameter, rate = float(system["diameter_m"]), float(system["frame_rate_hz"])
    except (KeyError, TypeError, ValueError):
        return None
    v_min = min(speeds, default=0.0) * factor
    if v_min <= 0 or diameter <= 0 or rate <= 0:
        return None
    return int(math.ceil(MEMORY_CROSSINGS[stat] * diameter / v_min * rate))


def ratio_interval(ref: np.ndarray, seg: np.ndarray, stat: str = "median",
                   level: float = 0.95, memory: int | None = None
                   ) -> dict[str, float | str | list[float | None] | None]:
    """Interval of S(ref) / S(seg) for two adjacent segments' per-frame series.

    ``memory`` is the series' memory in frames (:func:`memory_frames`): segments at least
    that long get the kernel variance, shorter ones (or any, when ``None``) the
    variance-time extrapolation. Returns ``ci`` ([lo, hi]; [None, None] when a segment has
    fewer than ``MIN_FRAMES`` finite values or a statistic is not positive), ``se_log``
    (standard error of the log ratio), ``dof``, ``bandwidth`` (kernel bandwidth in frames;
    ``None`` for the variance-time method) and ``method`` (a key of ``METHODS``).
    """
    ref = np.asarray(ref, float)
    seg = np.asarray(seg, float)
    ref, seg = ref[np.isfinite(ref)], seg[np.isfinite(seg)]
    empty = {"ci": [None, None], "se_log": None, "dof": None, "bandwidth": None, "method": None}
    if min(ref.size, seg.size) < MIN_FRAMES:
        return empty
    with np.errstate(divide="ignore", invalid="ignore"):
        u_ref, u_seg = INFLUENCE[stat](ref), INFLUENCE[stat](seg)
        if not (np.all(np.isfinite(u_ref)) and np.all(np.isfinite(u_seg))):
            return empty
        L = log_ratio(ref, seg, stat)
    T = int(min(ref.size, seg.size))
    if memory is not None and memory <= T:
        method, M = "kernel", T
        var, dof = max(contrast_variance(u_ref, u_seg, M), 0.0), 1.5 * (ref.size + seg.size) / M
    else:
        method, M = "variance-time", None
        var = variance_time_variance(ref, seg, stat)
    if method == "kernel":
        q = float(stats.t.ppf(0.5 + level / 2.0, dof))
    else:
        q = variance_time_quantile(T, memory, level)
        dof = equivalent_dof(q, level)
    se = math.sqrt(var)
    return {"ci": [math.exp(L - q * se), math.exp(L + q * se)], "se_log": se, "dof": dof,
            "bandwidth": M, "method": method}


__all__ = [
    "MEMORY_CROSSINGS",
    "MEMORY_OVER_TAU",
    "METHOD",
    "METHODS",
    "contrast_variance",
    "equivalent_dof",
    "influence_log_median",
    "influence_log_std",
    "log_ratio",
    "memory_frames",
    "ratio_interval",
    "variance_time_law",
    "variance_time_quantile",
    "variance_time_variance",
]
