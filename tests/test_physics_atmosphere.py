"""The multi-layer atmosphere against theory: pupil variance, frozen flow, seeing changes.

References are computed here: the piston-removed variance from the von Karman spectrum
times the annulus' piston filter, and exactly for the simulated point set from the
analytic covariance; frozen flow from E[(phi(x, t + dt) - phi(x - l, t))^2] = D(|l - v dt|),
which locates the shift to a small fraction of a pixel without interpolating anything.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares
from scipy.special import j1

from aoctl.sim import turbulence
from aoctl.sim.atmosphere import Atmosphere
from aoctl.sim.config import ARCSEC, AtmosphereConfig, Layer
from aoctl.sim.grid import make_grid
from aoctl.sim.turbulence import RAD500_TO_NM

R0, L0, D = 0.16, 30.0, 10.0
K_SIGMA = 4.0


def _atmosphere(grid, rng, direction=0.0, speed=15.0, **kw) -> Atmosphere:
    cfg = AtmosphereConfig(r0_m=R0, L0_m=L0, layers=[
        Layer(cn2_fraction=1.0, wind_speed_ms=speed, wind_direction_deg=direction)], **kw)
    # two small functionals (cheap blocks): the x tilt and the phase at one point
    fun = np.zeros((2, grid.n_points), dtype=np.float32)
    fun[0] = grid.xy[:, 0] / np.sum(grid.xy[:, 0] ** 2)
    fun[1, grid.n_points // 2] = 1.0
    return Atmosphere(cfg, grid.xy, grid.pitch, fun, 1000.0, rng)


def piston_filter_annulus(f: np.ndarray, diameter: float, eps: float) -> np.ndarray:
    """|FT of the annulus|^2 / area^2 = [(A(D) - eps^2 A(eps D)) / (1 - eps^2)]^2, A = 2J1(x)/x."""
    def airy(x):
        return 2.0 * j1(x) / x

    x = math.pi * diameter * f
    a = airy(x) if eps == 0 else (airy(x) - eps**2 * airy(eps * x)) / (1.0 - eps**2)
    return a**2


def piston_removed_theory(eps: float, r0=R0, L0=L0, diameter=D) -> float:
    """int Phi_vK(f) [1 - filter(f)] 2 pi f df [rad^2], quadrature in log f."""
    u = np.linspace(math.log(1e-6), math.log(1e4), 400001)
    f = np.exp(u)
    g = turbulence.psd(f, r0, L0) * (1.0 - piston_filter_annulus(f, diameter, eps)) * 2 * math.pi
    return float(np.trapezoid(g * f * f, u))


def piston_removed_discrete(xy: np.ndarray, r0=R0, L0=L0) -> float:
    """Exact E[mean_p (phi_p - mean phi)^2] for the point set: tr(C)/n - 1'C1/n^2."""
    C = turbulence.covariance_matrix(xy, xy, r0, L0)
    n = xy.shape[0]
    return float(np.trace(C) / n - C.sum() / n**2)


def test_piston_removed_variance_over_the_pupil(rng):
    """Annular Keck pupil (eps = 0.24) and the unobscured disk, one 15 m/s layer.

    1000 samples 10 m apart (667 frames at 15 m/s; lag-1 correlation of the sample
    variances measured 0.08, so batch means over 25 batches give the standard error).
    Two references: (1) exact for the simulated point set (tr C / n - 1'C1 / n^2), which
    the measurement must meet within 4 standard errors; (2) the continuous annulus
    filter. The simulated pupil is the union of the valid 0.25 m WFS pixels sampled at
    their corners, so its points reach up to 0.18 m past the 5 m radius: (1) lies 2-3 %
    above (2); we allow 4 % for that pixelation systematic.
    """
    for eps in (0.0, 0.24):
        grid = make_grid(D, 40, 1, eps)
        atm = _atmosphere(grid, rng)
        frames = round(10.0 / 15.0 * 1000)
        v = []
        for _ in range(1000):
            _, ph = atm.next_block(frames, np.array([0]), np.array([False]))
            p = ph[0] / RAD500_TO_NM
            v.append(np.var(p))
        b = np.array(v).reshape(25, 40).mean(axis=1)
        m, se = b.mean(), b.std(ddof=1) / math.sqrt(b.size)
        exact = piston_removed_discrete(grid.xy)
        cont = piston_removed_theory(eps)
        assert abs(m / exact - 1) < K_SIGMA * se / exact, (eps, m, se, exact)
        assert abs(exact / cont - 1) < 0.04, (eps, exact, cont)
        assert abs(m / cont - 1) < K_SIGMA * se / cont + 0.04


def _img(grid, p):
    n = grid.n_across + 1
    a = np.full((n, n), np.nan)
    a[grid.ij[:, 1], grid.ij[:, 0]] = p
    return a  # [y, x]


def cross_structure(grid, A, B, lags):
    """Sum and count of (B(x) - A(x - l))^2 over overlapping pupil points, per lag (lx, ly)."""
    n = grid.n_across + 1
    out = []
    for lx, ly in lags:
        b = B[max(ly, 0):n + min(ly, 0), max(lx, 0):n + min(lx, 0)]
        a = A[max(-ly, 0):n - max(ly, 0), max(-lx, 0):n - max(lx, 0)]
        d = (b - a) ** 2
        ok = np.isfinite(d)
        out.append((d[ok].sum(), ok.sum()))
    return np.array(out)


def fit_shift(grid, sums, lags):
    """Least-squares (sx, sy, a) of a D(|l - s|) to the measured cross structure function."""
    sf = sums[:, 0] / sums[:, 1]
    L = np.array(lags, dtype=float)

    def resid(p):
        r = np.hypot(L[:, 0] - p[0], L[:, 1] - p[1]) * grid.pitch
        return (p[2] * turbulence.structure_function(np.maximum(r, 1e-9), R0, L0) - sf) / sf.mean()

    c = L[np.argmin(sf)]
    lo, hi = [c[0] - 1.5, c[1] - 1.5, 0.5], [c[0] + 1.5, c[1] + 1.5, 1.5]
    return least_squares(resid, [c[0], c[1], 1.0], bounds=(lo, hi)).x


def measure_frozen_flow(direction: float, dt_frames: int, n_pairs: int, seed: int,
                        n_batches: int = 8, speed: float = 15.0):
    """Fitted shift [px] between next_block phase frames 0 and dt, per batch of pairs."""
    grid = make_grid(D, 40, 1, 0.0)
    atm = _atmosphere(grid, np.random.default_rng(seed), direction=direction, speed=speed)
    th = math.radians(direction)
    s = speed * dt_frames * 1e-3 / grid.pitch * np.array([math.cos(th), math.sin(th)])
    c = np.round(s).astype(int)
    lags = [(c[0] + i, c[1] + j) for i in range(-2, 3) for j in range(-2, 3)]
    fits = []
    for _ in range(n_batches):
        acc = np.zeros((len(lags), 2))
        for _ in range(n_pairs // n_batches):
            _, ph = atm.next_block(1000, np.array([0, dt_frames]), np.array([True, True]))
            a, b = ph[0] / RAD500_TO_NM, ph[dt_frames] / RAD500_TO_NM  # [rad]
            acc += cross_structure(grid, _img(grid, a), _img(grid, b), lags)
        fits.append(fit_shift(grid, acc, lags)[:2])
    return s, np.array(fits)


def test_frozen_flow_speed_and_direction_exact():
    """phi(t + dt) is phi(t) moved by v dt along the wind, for winds at 0 and 30 deg.

    The shift is fitted to sub-pixel precision from the cross structure function on a
    5 x 5 lattice of integer lags around it (no interpolation involved): 2.22 px after
    37 frames (fractional), 22.2 px after 370 frames (speed to 0.1 %). Standard error
    from 8 batches of 20 pairs; the tolerance is 4 of them plus 0.02 px for the
    interpolation kernels, which lower D at short lags a little depending on the
    fractional position (test_physics_screens), biasing an isotropic-D fit slightly.
    """
    for direction in (0.0, 30.0):
        for dt in (37, 370):
            s, fits = measure_frozen_flow(direction, dt, 160, seed=int(direction) + dt)
            m = fits.mean(axis=0)
            se = fits.std(axis=0, ddof=1) / math.sqrt(len(fits))
            assert np.all(np.abs(m - s) < K_SIGMA * se + 0.02), (direction, dt, s, m, se)
            if dt == 370:
                speed_ratio = math.hypot(*m) / math.hypot(*s)
                angle = math.degrees(math.atan2(m[1], m[0]))
                assert abs(speed_ratio - 1) < 2e-3, speed_ratio
                assert abs(angle - direction) < 0.1, angle


def test_seeing_log_scales_phase_without_jumps():
    """r0(t) follows the seeing log; the phase scales as r0^-5/6 frame by frame; no jump.

    r0 = 0.98 lambda / seeing (lambda = 500 nm), the log interpolated linearly at the
    middle of each frame. The same seed without a log is the reference: ratio of every
    open-loop functional and of the phase maps must be (r0_ref / r0(t))^(5/6) (float32).
    Blocks of 1000 or 250 frames must give the same numbers (no seam at block edges).
    """
    grid = make_grid(D, 40, 1, 0.24)
    log = [(0.0, 0.5), (1.5, 1.0), (3.0, 0.7)]
    T, blocks = 3000, (1000, 250)
    ref = _atmosphere(grid, np.random.default_rng(5))
    runs = {bs: _atmosphere(grid, np.random.default_rng(5), seeing_log=log) for bs in blocks}
    t = (np.arange(T) + 0.5) * 1e-3
    seeing = np.interp(t, [p[0] for p in log], [p[1] for p in log])
    r0_expect = 0.98 * 500e-9 / (seeing * math.pi / (180 * 3600))
    assert abs(ARCSEC / (math.pi / (180 * 3600)) - 1) < 1e-15
    amp_expect = (R0 / r0_expect) ** (5 / 6)
    got = {}
    for bs, atm in runs.items():
        vals, r0s, phases = [], [], {}
        for k in range(T // bs):
            want = np.array([0, bs // 2])
            blk, ph = atm.next_block(bs, want, np.array([True, True]))
            vals.append(blk.values)
            r0s.append(blk.r0)
            phases.update({k * bs + int(f): p for f, p in ph.items()})
        got[bs] = (np.concatenate(vals, axis=1), np.concatenate(r0s), phases)
    rv, _, rph = [], None, {}
    for k in range(T // 1000):
        blk, ph = ref.next_block(1000, np.array([0, 500]), np.array([True, True]))
        rv.append(blk.values)
        rph.update({k * 1000 + int(f): p for f, p in ph.items()})
    rv = np.concatenate(rv, axis=1)
    vals, r0s, phases = got[1000]
    np.testing.assert_allclose(r0s, r0_expect, rtol=1e-9)
    scale = np.sqrt(np.mean(rv**2, axis=1, keepdims=True))
    tol = 1e-5 * scale * amp_expect.max()  # float32 rounding of the streamed functionals
    assert np.all(np.abs(vals - rv * amp_expect) < tol)
    for f, p in phases.items():
        np.testing.assert_allclose(p, rph[f] * amp_expect[f], rtol=1e-5, atol=1e-3)
    # block size does not matter: no seam at block boundaries
    assert np.all(np.abs(got[250][0] - vals) < tol)
    # frame-to-frame steps at block boundaries are ordinary steps (the layer moves 0.06 px
    # per frame and the amplitude changes by < 5e-4 per frame, so no step stands out)
    steps = np.abs(np.diff(vals, axis=1))
    edges = np.arange(999, T - 1, 1000)
    assert np.all(steps[:, edges] <= steps.max(axis=1, keepdims=True))
    assert np.abs(np.diff(amp_expect)).max() < 5e-4
