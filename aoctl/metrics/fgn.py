"""Exact fractional Gaussian noise: the long-memory null the interval methods are checked on.

fGn of Hurst exponent H has autocovariance g(k) = (|k+1|^2H - 2|k|^2H + |k-1|^2H) / 2; its
block means have variance-time slope 2H - 2 (Beran 1994, Sec. 2.3): H = 0.5 is white
noise, H -> 1 memory that never ends. Used by ``tests/test_metrics_intervals.py`` and the
coverage benchmark (``benchmarks/interval_coverage.py``) to hold the variance-time interval
to its exact-law coverage.
"""

from __future__ import annotations

import numpy as np


def fgn(n: int, H: float, draws: int, rng: np.random.Generator) -> np.ndarray:
    """``2 draws`` exact fGn series of ``n`` unit-variance samples, shape (2 draws, n).

    Circulant embedding of the autocovariance (Davies & Harte 1987; its eigenvalues are
    non-negative for every H, Craigmile 2003); the real and imaginary parts of one complex
    draw are two independent series.
    """
    k = np.arange(n + 1)
    g = 0.5 * (np.abs(k + 1) ** (2 * H) - 2 * k ** (2 * H) + np.abs(k - 1) ** (2 * H))
    lam = np.clip(np.fft.fft(np.concatenate([g, g[-2:0:-1]])).real, 0.0, None)
    w = rng.standard_normal((draws, lam.size)) + 1j * rng.standard_normal((draws, lam.size))
    z = np.fft.fft(np.sqrt(lam / lam.size) * w, axis=1)
    return np.concatenate([z.real[:, :n], z.imag[:, :n]])
