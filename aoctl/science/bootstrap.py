"""Confidence intervals for ratios of time-correlated statistics: moving-block bootstrap.

Per-frame residual RMS series are strongly correlated in time (the loop's bandwidth, the
turbulence's coherence time, seeing drifts), so resampling single frames would make the
intervals far too narrow. The moving-block bootstrap resamples blocks of ``b`` consecutive
values; ``b`` is chosen per series by the automatic rule of Politis & White (2004, with the
correction of Patton, Politis & White 2009) for the circular / moving block bootstrap:

    b = (2 G^2 / D)^(1/3) n^(1/3),   G = sum_k lambda(k/M) |k| R(k),
    D = (4/3) g(0)^2,                g(0) = sum_k lambda(k/M) R(k),

with R the sample autocovariance, lambda the flat-top lag window and M = 2 m_hat from the
first lag m_hat after which K_n = max(5, sqrt(log10 n)) consecutive autocorrelations are
insignificant (|rho| < 2 sqrt(log10(n) / n)). The two segments of a comparison are
resampled independently (they are disjoint stretches of time); intervals are percentile
intervals of the ratio of the statistics.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

CHUNK_ELEMENTS = 4_000_000  # resampled values held at once


def autocovariance(x: np.ndarray, max_lag: int) -> np.ndarray:
    """Biased sample autocovariance R(0..max_lag) (divided by n), by FFT."""
    x = np.asarray(x, float) - np.mean(x)
    n = x.size
    size = 1 << int(math.ceil(math.log2(2 * n)))
    f = np.fft.rfft(x, size)
    return np.fft.irfft(f * np.conj(f), size)[: max_lag + 1] / n


def _flat_top(t: np.ndarray) -> np.ndarray:
    a = np.abs(t)
    return np.where(a <= 0.5, 1.0, np.where(a <= 1.0, 2.0 * (1.0 - a), 0.0))


def block_length(x: np.ndarray) -> float:
    """Politis-White (2004) / Patton et al. (2009) block length for the moving-block bootstrap."""
    x = np.asarray(x, float)
    n = x.size
    if n < 8:
        return 1.0
    kn = max(5, int(math.sqrt(math.log10(n))))
    m_max = int(math.ceil(math.sqrt(n))) + kn
    b_max = math.ceil(min(3.0 * math.sqrt(n), n / 3.0))
    R = autocovariance(x, m_max)
    if R[0] <= 0:
        return 1.0
    rho = R / R[0]
    thr = 2.0 * math.sqrt(math.log10(n) / n)
    small = np.abs(rho[1:]) < thr  # small[k - 1]: lag k insignificant
    m_hat = m_max
    for k in range(1, m_max - kn + 2):
        if small[k - 1 : k - 1 + kn].all():
            m_hat = k - 1
            break
    M = min(2 * m_hat, m_max)
    if M == 0:
        return 1.0
    k = np.arange(-M, M + 1)
    lam = _flat_top(k / M)
    Rk = R[np.abs(k)]
    G = np.sum(lam * np.abs(k) * Rk)
    g0 = np.sum(lam * Rk)
    if g0 <= 0:
        return 1.0
    b = (2.0 * G**2 / ((4.0 / 3.0) * g0**2)) ** (1.0 / 3.0) * n ** (1.0 / 3.0)
    return float(min(max(b, 1.0), b_max))


def block_indices(n: int, b: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """(count, n) indices of ``count`` moving-block resamples of a series of length n."""
    b = int(min(max(b, 1), n))
    n_blocks = -(-n // b)
    starts = rng.integers(0, n - b + 1, size=(count, n_blocks))
    idx = (starts[:, :, None] + np.arange(b)[None, None, :]).reshape(count, -1)
    return idx[:, :n]


def bootstrap_stat(x: np.ndarray, stat: Callable[[np.ndarray], np.ndarray], n_boot: int,
                   rng: np.random.Generator, b: float | None = None) -> np.ndarray:
    """(n_boot,) values of ``stat`` (applied along axis 1) on moving-block resamples of x."""
    x = np.asarray(x, float)
    b = block_length(x) if b is None else b
    bi = int(round(b))
    out = np.empty(n_boot)
    per = max(1, CHUNK_ELEMENTS // max(x.size, 1))
    for lo in range(0, n_boot, per):
        hi = min(n_boot, lo + per)
        out[lo:hi] = stat(x[block_indices(x.size, bi, hi - lo, rng)])
    return out


def percentile_interval(values: np.ndarray, level: float = 0.95) -> list[float | None]:
    """[lo, hi] percentile interval of the finite ``values`` (None when there are none)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return [None, None]
    a = 100.0 * (1.0 - level) / 2.0
    lo, hi = np.percentile(v, [a, 100.0 - a])
    return [float(lo), float(hi)]


def _median(a: np.ndarray) -> np.ndarray:
    return np.median(a, axis=1)


def _std(a: np.ndarray) -> np.ndarray:
    return np.std(a, axis=1, ddof=1)


def ratio_intervals(ref_series: np.ndarray, seg_series: np.ndarray, rng: np.random.Generator,
                    n_boot: int = 1000, level: float = 0.95) -> dict[str, object]:
    """Intervals for median(ref) / median(seg) and std(ref) / std(seg) (Table 1 ratios).

    The series are the per-frame WFS RMS values of the two segments' kept frames. Returns
    ``median_ratio_ci``, ``std_ratio_ci`` ([lo, hi]) and the block lengths used
    (``block_ref``, ``block_seg``, in frames).
    """
    ref = np.asarray(ref_series, float)
    seg = np.asarray(seg_series, float)
    ref, seg = ref[np.isfinite(ref)], seg[np.isfinite(seg)]
    if ref.size < 2 or seg.size < 2:
        return {"median_ratio_ci": [None, None], "std_ratio_ci": [None, None],
                "block_ref": None, "block_seg": None}
    b_ref, b_seg = block_length(ref), block_length(seg)
    out: dict[str, object] = {}
    for key, stat in (("median_ratio_ci", _median), ("std_ratio_ci", _std)):
        r = bootstrap_stat(ref, stat, n_boot, rng, b_ref)
        s = bootstrap_stat(seg, stat, n_boot, rng, b_seg)
        with np.errstate(divide="ignore", invalid="ignore"):
            out[key] = percentile_interval(r / s, level)
    out["block_ref"], out["block_seg"] = b_ref, b_seg
    return out


__all__ = [
    "autocovariance",
    "block_indices",
    "block_length",
    "bootstrap_stat",
    "percentile_interval",
    "ratio_intervals",
]
