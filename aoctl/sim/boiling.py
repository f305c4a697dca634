"""Boiling: the non-frozen part of the turbulence, streamed as linear functionals.

Model (the autoregressive turbulence of Srinath, Poyneer, Rudy & Ammons 2015, Opt.
Express 23, 33335, one AR parameter per mode): the boiling phase phi_b on the pupil
points is a von Karman field with covariance C = U diag(lambda) U^T (r0 of the boiling
share of the Cn2; U, lambda its Karhunen-Loeve modes on the points) whose KL
coefficients beta_i are independent AR(1) processes,

    beta_i(t + 1) = alpha_i beta_i(t) + sqrt(1 - alpha_i^2) sqrt(lambda_i) xi_i(t),

with alpha_i = exp(-dt / tau_i). Started from the stationary law, every frame has exactly
the von Karman covariance C on the points, and mode i decorrelates as alpha_i^|k|.
``ScaleBoilingStream``: tau_i = 1 / (kappa_i v_b), kappa_i the mode's spatial frequency
(power-weighted mean radial frequency of its map, cycles/m): each scale boils in the time
a wind v_b takes to cross it. The functionals are (W U) beta, one matrix product per
block, and the phase at the sample frames U beta; the cost per frame is one random
number per point and an n_func x n_points product.

``BoilingStream``: one alpha for every mode (Srinath et al.'s constant |alpha|). Then the
loop needs the functionals f = W phi_b every frame and phi_b itself only
at a few frames. With a common alpha, f and the part of phi_b that f does not explain,
r = phi_b - P f with P = C W^T (W C W^T)^+, are independent AR(1) processes with the same
alpha: Cov(f(t), r(s)) = alpha^|t-s| (W C - W C W^T (W C W^T)^+ W C) = 0. So f runs every
frame with n_func-dimensional innovations (one matrix product and one first-order
recursion per block), and r only at the frames where the phase is asked for, across the
gap: r(t2) = alpha^(t2-t1) r(t1) + sqrt(1 - alpha^(2 (t2-t1))) C_r^(1/2) xi with
C_r = C - P W C. Exact in law, and the per-frame cost does not grow with the points.
"""

from __future__ import annotations

import hashlib
import math
import os

import numpy as np

from .prefetch import BlockPrefetch
from .turbulence import RAD500_TO_NM, covariance_matrix

#: Factorisations at r0 = 1 m, keyed by (points, functionals, L0); a night's datasets share them.
_CACHE: dict[tuple[str, float], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
_CACHE_SIZE = 4


def _factors(points: np.ndarray, functionals: np.ndarray, L0: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(L_f, P, L_r) at r0 = 1 m: L_f L_f^T = W C W^T, P = C W^T (W C W^T)^+, L_r L_r^T = C_r."""
    h = hashlib.sha1(np.ascontiguousarray(points, np.float64).tobytes())
    h.update(np.ascontiguousarray(functionals, np.float32).tobytes())
    key = (h.hexdigest(), float(L0))
    if key not in _CACHE:
        W = np.asarray(functionals, np.float64)
        C = covariance_matrix(points, points, 1.0, L0) * RAD500_TO_NM**2  # [nm^2]
        WC = W @ C
        s, V = np.linalg.eigh(0.5 * (WC @ W.T + (WC @ W.T).T))
        keep = s > 1e-12 * s.max()
        s, V = s[keep], V[:, keep]
        L_f = V * np.sqrt(s)
        P = WC.T @ (V / s) @ V.T
        C_r = C - P @ WC
        w, U = np.linalg.eigh(0.5 * (C_r + C_r.T))
        L_r = U * np.sqrt(np.clip(w, 0.0, None))
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = (L_f.astype(np.float32), P, L_r)
    return _CACHE[key]


def alpha_of(time_s: float, frame_rate_hz: float) -> float:
    """AR(1) memory per frame for a decorrelation time ``time_s``: exp(-dt / tau)."""
    return math.exp(-1.0 / (frame_rate_hz * time_s))


class BoilingStream:
    """The boiling field with one alpha: functionals every frame, phase where asked [nm]."""

    def __init__(self, points: np.ndarray, functionals: np.ndarray, r0: float, L0: float,
                 alpha: float, rng: np.random.Generator) -> None:
        L_f, P, L_r = _factors(points, functionals, L0)
        scale = r0 ** (-5.0 / 6.0)  # C scales as r0^(-5/3)
        self.L_f = L_f * np.float32(scale)
        self.P = P
        self.L_r = L_r * scale
        self.alpha = float(alpha)
        self.rng = rng
        # stationary start: f ~ N(0, W C W^T), r ~ N(0, C_r)
        self.f = (self.L_f @ rng.standard_normal(self.L_f.shape[1], dtype=np.float32))
        self.r = self.L_r @ rng.standard_normal(self.L_r.shape[1])
        self.frame = 0  # next frame to simulate
        self._r_frame = 0  # frame at which ``r`` holds

    def next_block(self, T: int, phase_frames: np.ndarray | None = None, every_frame: bool = False
                   ) -> tuple[np.ndarray, dict[int, np.ndarray], np.ndarray | None]:
        """Functionals (n_func, T) [nm], phases at ``phase_frames`` (block-relative), and with
        ``every_frame`` the phase on the points at every frame (n_points, T)."""
        a = self.alpha
        xi = self.rng.standard_normal((self.L_f.shape[1], T), dtype=np.float32)
        E = xi.T @ self.L_f.T  # (T, n_func): the innovations, frame by frame
        c = np.full(E.shape[1], math.sqrt(1.0 - a * a), dtype=np.float32)
        values = np.ascontiguousarray(
            ar1_rows(E, np.full(E.shape[1], a, dtype=np.float32), c, self.f).T)
        self.f = values[:, -1].copy()
        full = None
        phases: dict[int, np.ndarray] = {}
        if every_frame:
            R = self._advance_r(np.arange(T))
            full = (self.P @ values + R).astype(np.float32)
            for j in (phase_frames if phase_frames is not None else []):
                phases[int(j)] = full[:, int(j)].astype(np.float64)
        elif phase_frames is not None and len(phase_frames):
            js = np.asarray(phase_frames, dtype=int)
            R = self._advance_r(js)
            ph = self.P @ values[:, js].astype(np.float64) + R
            phases = {int(j): ph[:, k] for k, j in enumerate(js)}
        self.frame += T
        return values, phases, full

    def _advance_r(self, js: np.ndarray) -> np.ndarray:
        """r at block-relative frames ``js`` (increasing), (n_points, len(js))."""
        a = self.alpha
        frames = self.frame + js
        gaps = np.diff(np.concatenate([[self._r_frame], frames]))
        noise = self.L_r @ self.rng.standard_normal((self.L_r.shape[1], js.size))
        out = np.empty((self.r.size, js.size))
        r = self.r
        for k, gap in enumerate(gaps):
            if gap > 0:
                decay = a ** int(gap)
                r = decay * r + math.sqrt(max(0.0, 1.0 - decay * decay)) * noise[:, k]
            out[:, k] = r
        self.r, self._r_frame = r, int(frames[-1])
        return out


_KL_CACHE: dict[tuple[str, float], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}


def _kl_factors(points: np.ndarray, pitch: float, functionals: np.ndarray, L0: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(lambda [nm^2], U, W U (float32), kappa [cycles/m]) of the von Karman field at r0 = 1 m."""
    h = hashlib.sha1(np.ascontiguousarray(points, np.float64).tobytes())
    h.update(np.ascontiguousarray(functionals, np.float32).tobytes())
    key = (h.hexdigest(), float(L0))
    if key not in _KL_CACHE:
        C = covariance_matrix(points, points, 1.0, L0) * RAD500_TO_NM**2
        lam, U = np.linalg.eigh(C)
        lam, U = np.clip(lam[::-1], 0.0, None), np.ascontiguousarray(U[:, ::-1])
        WU = (np.asarray(functionals, np.float64) @ U).astype(np.float32)
        kappa = mode_frequencies(points, pitch, U)
        if len(_KL_CACHE) >= _CACHE_SIZE:
            _KL_CACHE.pop(next(iter(_KL_CACHE)))
        _KL_CACHE[key] = (lam, U, WU, kappa)
    return _KL_CACHE[key]


def mode_frequencies(points: np.ndarray, pitch: float, U: np.ndarray, pad: int = 4,
                     chunk: int = 128) -> np.ndarray:
    """Power-weighted mean radial spatial frequency [cycles/m] of each column of ``U``.

    The points lie on a square grid of ``pitch``; each mode's map is zero-padded ``pad``
    times before its power spectrum is taken (as ``modes._mode_frequencies`` does for
    the DM's KL modes).
    """
    ij = np.round((points - points.min(axis=0)) / pitch).astype(int)
    n = int(ij.max()) + 1
    m = pad * n
    f = np.fft.fftfreq(m, pitch)
    fr = np.hypot(*np.meshgrid(f, f))
    out = np.empty(U.shape[1])
    for c0 in range(0, U.shape[1], chunk):
        cols = U[:, c0 : c0 + chunk]
        img = np.zeros((cols.shape[1], m, m))
        img[:, ij[:, 1], ij[:, 0]] = cols.T
        power = np.abs(np.fft.fft2(img)) ** 2
        out[c0 : c0 + chunk] = (power * fr).sum(axis=(1, 2)) / power.sum(axis=(1, 2))
    return out


#: frames per chunk of ``ar1_rows``: a chunk's recursion runs for all chunks at once
AR1_CHUNK = 40


def ar1_rows(e: np.ndarray, alpha: np.ndarray, scale: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """x(t) = alpha x(t-1) + scale e(t) for every column at once, in place in ``e`` (T, n).

    ``x0`` is x(-1). In chunks of ``AR1_CHUNK`` frames: the recursion from zero inside
    every chunk at once (one vector step per frame of a chunk), then each chunk gets
    alpha^(j+1) times the previous chunk's last value, in order: about 2 c + T / c array
    operations instead of 2 T, so that a worker thread (``prefetch.py``) rarely needs the
    GIL. float32 (the dtype of the series): the rounding stays below eps / (1 - alpha),
    a few 1e-6 relative at alpha = 0.998, against scipy's lfilter in float64.
    """
    e *= scale
    T, c = e.shape[0], AR1_CHUNK
    q = T // c
    if q:
        chunks = e[: q * c].reshape(q, c, -1)
        for j in range(1, c):
            chunks[:, j] += alpha * chunks[:, j - 1]
        powers = alpha[None, :] ** np.arange(1, c + 1, dtype=e.dtype)[:, None]  # (c, n)
        chunks[0] += powers * x0
        for k in range(1, q):
            chunks[k] += powers * chunks[k - 1, -1]
    for t in range(q * c, T):  # the frames after the last whole chunk
        e[t] += alpha * (e[t - 1] if t else x0)
    return e


class ScaleBoilingStream:
    """The boiling field with a decorrelation time per KL mode, tau_i = 1 / (kappa_i v_b)."""

    #: tau is rounded to this relative step (modes once shared a first-order filter per
    #: rounded tau; the rounding is kept so that a seed gives the same field as before)
    TAU_STEP = 0.02

    def __init__(self, points: np.ndarray, pitch: float, functionals: np.ndarray, r0: float,
                 L0: float, speed_ms: float, frame_rate_hz: float,
                 rng: np.random.Generator, prefetch: bool | None = None) -> None:
        """``prefetch``: draw each next block on a worker thread (``prefetch.py``; the same
        numbers); None: when the machine has more than one core."""
        lam, U, WU, kappa = _kl_factors(points, pitch, functionals, L0)
        tau = 1.0 / (kappa * speed_ms)
        q = np.round(np.log(tau) / math.log1p(self.TAU_STEP))
        order = np.argsort(q, kind="stable")  # fast to slow; modes sharing a tau contiguous
        q = q[order]
        self.order = order  # position k holds KL mode order[k] of the points
        self.lam = lam[order] * r0 ** (-5.0 / 3.0)
        self.U = np.ascontiguousarray(U[:, order])
        self._U32 = self.U.astype(np.float32)  # the phase at the sample frames, float32
        self.WU = np.ascontiguousarray(WU[:, order])
        self.kappa = kappa[order]
        self.tau = np.exp(q * math.log1p(self.TAU_STEP))
        self.alpha = np.exp(-1.0 / (frame_rate_hz * self.tau))
        self._innov = np.sqrt((1.0 - self.alpha**2) * self.lam).astype(np.float32)
        self._alpha32 = self.alpha.astype(np.float32)
        self.rng = rng
        self.beta = (np.sqrt(self.lam) * rng.standard_normal(lam.size)).astype(np.float32)
        if prefetch is None:
            prefetch = (os.cpu_count() or 1) > 1
        self._ahead = BlockPrefetch(self._draw, rng) if prefetch else None

    def wait(self) -> None:
        """Until the block drawn ahead, if any, is ready (``BlockPrefetch.wait``)."""
        if self._ahead is not None:
            self._ahead.wait()

    def _draw(self, T: int, beta0: np.ndarray
              ) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
        """((beta (T, modes), functionals (n_func, T)), beta at the last frame) from beta0."""
        E = self.rng.standard_normal((self.lam.size, T), dtype=np.float32)
        bt = ar1_rows(np.ascontiguousarray(E.T), self._alpha32, self._innov, beta0)
        return (bt, self.WU @ bt.T), bt[-1].copy()

    def next_block(self, T: int, phase_frames: np.ndarray | None = None, every_frame: bool = False
                   ) -> tuple[np.ndarray, dict[int, np.ndarray], np.ndarray | None]:
        """Functionals (n_func, T) [nm], phases at ``phase_frames`` (block-relative), and with
        ``every_frame`` the phase on the points at every frame (n_points, T)."""
        draw = self._draw if self._ahead is None else self._ahead.take
        (bt, values), self.beta = draw(T, self.beta)
        beta = bt.T  # (modes, T) view: the products below take it transposed
        full = None
        phases: dict[int, np.ndarray] = {}
        if every_frame:
            full = (self.U @ beta).astype(np.float32)
            for j in (phase_frames if phase_frames is not None else []):
                phases[int(j)] = full[:, int(j)].astype(np.float64)
        elif phase_frames is not None and len(phase_frames):
            js = np.asarray(phase_frames, dtype=int)
            # float32 like beta (rounding ~1e-7 relative; half the memory traffic of U)
            ph = (self._U32 @ bt[js].T).astype(np.float64)
            phases = {int(j): ph[:, k] for k, j in enumerate(js)}
        return values, phases, full
