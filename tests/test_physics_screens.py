"""Phase screens against von Karman theory (design.md, "Physics checks").

Every reference number comes from theory, never from an earlier run of the simulator:
the von Karman spectrum and its integrals (checked here first against Fried's 6.88 and
against brute-force quadrature), and for the sub-pixel shifts the exact expectation of a
field seen through the documented interpolation kernels (Lanczos-8 in time, Lanczos-3 in
space), computed here from the analytic covariance with our own kernel code.

Tolerances are k standard errors of the estimate, the standard error always taken from
the samples themselves (batch means over batches much longer than the correlation
length, or the scatter of independent samples), plus any systematic named at its use.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate
from scipy.special import gamma
from scipy.special import j0 as bessel_j0

from aoctl.sim import turbulence
from aoctl.sim.atmosphere import LayerStream
from aoctl.sim.grid import make_grid
from aoctl.sim.screens import InfiniteScreen
from aoctl.sim.turbulence import RAD500_TO_NM

R0 = 0.16  # [m] at 500 nm
L0 = 30.0  # [m]
DX = 0.25  # [m] the Keck grid pitch (40 px across 10 m)
NY = 48  # rows of a Keck layer screen (the 10 m pupil plus interpolation margins)
# Independent derivation of Fried's constant: D(r) = 2 (24/5 Gamma(6/5))^(5/6) (r/r0)^(5/3)
FRIED = 2.0 * (24.0 / 5.0 * gamma(6.0 / 5.0)) ** (5.0 / 6.0)  # 6.8839
K_SIGMA = 4.0  # tolerance in standard errors (two-sided 6e-5 for a Gaussian estimate)


# -- theory, computed here -------------------------------------------------------------
def vk_psd(f: np.ndarray, r0: float, L0: float) -> np.ndarray:
    """0.02289 r0^-5/3 (f^2 + L0^-2)^-11/6 with the constant from Fried's 6.88."""
    c = (24.0 / 5.0 * gamma(6.0 / 5.0)) ** (5.0 / 6.0) * gamma(11.0 / 6.0) ** 2 / (
        2.0 * math.pi ** (11.0 / 3.0)
    )
    a = 0.0 if math.isinf(L0) else L0**-2
    return c * r0 ** (-5.0 / 3.0) * (f**2 + a) ** (-11.0 / 6.0)


def structure_from_psd(r: float, r0: float, L0: float) -> float:
    """D(r) = 2 int Phi(f) [1 - J0(2 pi f r)] 2 pi f df, by quadrature in log f."""
    # the integrand ~ f^(1/3) d(ln f) at small f (Kolmogorov): start far down, 1e-15 / r
    u = np.linspace(math.log(1e-15 / r), math.log(1e4 / r), 400001)
    f = np.exp(u)
    x = 2.0 * math.pi * f * r
    one_minus_j0 = np.where(x < 1e-3, x**2 / 4 - x**4 / 64, 1.0 - bessel_j0(x))  # no cancellation
    g = 2.0 * vk_psd(f, r0, L0) * one_minus_j0 * 2.0 * math.pi * f * f
    return float(np.trapezoid(g, u))


def lanczos_weights(frac: float, a: int) -> tuple[np.ndarray, np.ndarray]:
    """Taps k = -a+1..a and normalised Lanczos-a weights interpolating at offset ``frac``."""
    k = np.arange(-a + 1, a + 1)
    x = frac - k
    w = np.sinc(x) * np.sinc(x / a)
    w[np.abs(x) >= a] = 0.0
    return k, w / w.sum()


def axis_shift_factor(frac: float, sep: int, along: bool, r0=R0, L0=L0, dx=DX) -> float:
    """E[D] / D_theory at ``sep`` px for a wind along a grid axis at column shift k + frac.

    The phase at a point is sum_k w_k x(c + k) (Lanczos-8 along the wind); a pair along
    (across) the wind differs by sum_k w_k [x(c+sep+k) - x(c+k)] ([x(c+k, r+sep) - x(c+k, r)]),
    whose variance follows from the covariance C.
    """
    k, w = lanczos_weights(frac, 8)
    d = (k[:, None] - k[None, :]).astype(float)

    def C(r):
        return turbulence.phase_covariance(np.abs(r) * dx, r0, L0)

    cov = 2 * C(d) - C(d + sep) - C(d - sep) if along else 2 * C(d) - 2 * C(np.hypot(d, sep))
    th = turbulence.structure_function(np.array([sep * dx]), r0, L0)[0]
    return float(w @ cov @ w / th)


# -- helpers on the simulator ----------------------------------------------------------
def screen_columns(n_cols: int, seed: int, ny=NY, dx=DX, r0=R0, L0=L0, chunk=1160) -> np.ndarray:
    """Columns 0..n_cols-1 of an InfiniteScreen, streamed in chunks as a layer uses it.

    Old columns are released (``keep_from``) as in the loop, so the copy-out also checks
    that discarding and compacting the buffer never corrupts the sequence.
    """
    scr = InfiniteScreen(ny, dx, r0, L0, np.random.default_rng(seed))
    out = np.empty((n_cols, ny))
    for j0 in range(0, n_cols, chunk):
        j1 = min(j0 + chunk, n_cols)
        scr.ensure(j1 - 1, keep_from=j0)
        out[j0:j1] = scr.columns(j0, j1)
    return out


def sf_batches(X: np.ndarray, seps, n_batches: int) -> dict:
    """Structure function along (columns) and across (rows) per batch of columns."""
    out = {}
    edges = np.linspace(0, X.shape[0], n_batches + 1).astype(int)
    spans = list(zip(edges[:-1], edges[1:], strict=True))
    for s in seps:
        along = ((X[s:] - X[:-s]) ** 2).mean(axis=1)  # one value per column pair
        across = ((X[:, s:] - X[:, :-s]) ** 2).mean(axis=1)
        out[("along", s)] = np.array([along[a:b].mean() for a, b in spans])
        out[("across", s)] = np.array([across[a:b].mean() for a, b in spans])
    return out


def mean_se(b: np.ndarray) -> tuple[float, float]:
    """Mean of batch values and its standard error (batch means)."""
    return float(b.mean()), float(b.std(ddof=1) / math.sqrt(b.size))


# -- the theory functions themselves ---------------------------------------------------
def test_the_gamma_constants_are_scipys_to_the_bit():
    """turbulence.py writes Gamma(6/5), Gamma(11/6), Gamma(5/6) out (no scipy.special at a
    warm start): they must be scipy's doubles exactly, or every product's bits change."""
    assert gamma(6.0 / 5.0) == turbulence.GAMMA_6_5
    assert gamma(11.0 / 6.0) == turbulence.GAMMA_11_6
    assert gamma(5.0 / 6.0) == turbulence.GAMMA_5_6


def test_turbulence_formulas_against_quadrature():
    """The library's von Karman formulas agree with the spectrum they claim to come from."""
    # Kolmogorov: 2 int Phi (1 - J0) = 6.88 (r/r0)^5/3 fixes the spectrum's constant
    for r in (0.1, 1.0):
        assert structure_from_psd(r, R0, math.inf) == pytest.approx(
            FRIED * (r / R0) ** (5 / 3), rel=1e-4)
    assert abs(FRIED - 6.88) < 0.005
    f = np.array([0.1, 1.0, 10.0])
    np.testing.assert_allclose(turbulence.psd(f, R0, L0), vk_psd(f, R0, L0), rtol=1e-12)
    # von Karman: D(r) and C(0) from the same spectrum
    for r in (0.25, 0.5, 2.0, 10.0, 40.0):
        assert turbulence.structure_function(np.array([r]), R0, L0)[0] == pytest.approx(
            structure_from_psd(r, R0, L0), rel=2e-4)
    c0 = integrate.quad(lambda x: vk_psd(x, R0, L0) * 2 * math.pi * x, 0, np.inf, limit=200)[0]
    assert turbulence.phase_covariance(np.zeros(1), R0, L0)[0] == pytest.approx(c0, rel=1e-6)
    # small-r von Karman -> 6.88 (r/r0)^5/3 (1 - 1.485 (r/L0)^1/3 + ...) (Kolmogorov limit)
    big = 1e5
    r = 0.25
    kol = FRIED * (r / R0) ** (5 / 3)
    assert turbulence.structure_function(np.array([r]), R0, big)[0] / kol == pytest.approx(
        1.0 - 1.485 * (r / big) ** (1 / 3), abs=2e-3)
    # variance beyond a square of half-width h: brute force on a polar grid
    h = 1.0
    th = np.linspace(0, math.pi / 4, 4001)
    fmax = h / np.cos(th)
    inside = np.array([integrate.quad(lambda x: vk_psd(x, R0, L0) * x, 0, fm)[0] for fm in fmax])
    total = integrate.quad(lambda x: vk_psd(x, R0, L0) * 2 * math.pi * x, 0, np.inf, limit=200)[0]
    brute = total - 8 * np.trapezoid(inside, th)
    assert turbulence.variance_beyond_square(h, R0, L0) == pytest.approx(brute, rel=1e-3)


# -- the extruded screen ---------------------------------------------------------------
SEPS = (1, 2, 8, 40)  # px: 0.25, 0.5, 2 and 10 m


def test_structure_function_and_variance_vs_von_karman():
    """D(r) along and across the extrusion at 0.25-10 m, and the variance C(0).

    40000 columns (10 km, > 300 L0). Standard errors by batch means over 20 batches of
    500 m (17 L0: the squared increments decorrelate within a few L0). Allowance 0.5 %
    for the truncated extrusion stencil (Assemat et al. 2006 condition on a finite set of
    past columns; over 8 x 70000 columns we measured 0.998 +- 0.001 at 1 px across).
    """
    X = screen_columns(40000, seed=11)
    b = sf_batches(X, SEPS, 20)
    for (direction, s), vals in b.items():
        th = turbulence.structure_function(np.array([s * DX]), R0, L0)[0]
        m, se = mean_se(vals / th)
        assert abs(m - 1.0) < K_SIGMA * se + 0.005, (direction, s, m, se)
    # variance: per-batch variance about the global mean, vs C(0)
    c0 = turbulence.phase_covariance(np.zeros(1), R0, L0)[0]
    var_b = np.array([((xb - X.mean()) ** 2).mean() for xb in np.array_split(X, 20)]) / c0
    m, se = mean_se(var_b)
    assert abs(m - 1.0) < K_SIGMA * se + 0.005, (m, se)


def test_kolmogorov_limit_large_L0():
    """At L0 = 10 km the screen follows 6.88 (r/r0)^5/3 up to the known L0 correction.

    Kolmogorov increments are correlated over the whole sequence (their correlation decays
    as r^-1/3), so batch means would understate the error: the standard error comes from
    the scatter of 6 independent screens instead, and the tolerance is 5 of those (a
    Student t with 5 degrees of freedom at two-sided 0.4 %).
    """
    big = 1e4
    vals = []
    for seed in range(6):
        X = screen_columns(12000, seed=100 + seed, L0=big)
        row = []
        for s in (1, 2, 8):
            kol = FRIED * (s * DX / R0) ** (5 / 3)
            row += [((X[s:] - X[:-s]) ** 2).mean() / kol,
                    ((X[:, s:] - X[:, :-s]) ** 2).mean() / kol]
        vals.append(row)
    vals = np.array(vals)
    m = vals.mean(axis=0)
    se = vals.std(axis=0, ddof=1) / math.sqrt(len(vals))
    for i, s in enumerate((1, 2, 8)):
        expect = turbulence.structure_function(np.array([s * DX]), R0, big)[0] / (
            FRIED * (s * DX / R0) ** (5 / 3))  # 0.957, 0.946, 0.913: the L0 correction
        for j in (0, 1):
            assert abs(m[2 * i + j] - expect) < 5.0 * se[2 * i + j] + 0.005, (s, j, m, se)


def test_long_sequence_is_stationary_and_never_wraps():
    """10 minutes of a 29 m/s layer at 1 kHz on the 0.25 m grid: 69600 columns.

    No column repeats an earlier one (a periodic screen would), and the structure function
    of the first and the last 10 % agree with each other and with theory: the difference
    within 4 combined standard errors (batch means, 7 batches of 250 m = 8 L0 per part).
    """
    n_cols = math.ceil(29.0 * 600.0 / DX)
    X = screen_columns(n_cols, seed=7)
    assert n_cols == 69600
    uniq = np.unique(X.astype(np.float32), axis=0)
    assert uniq.shape[0] == n_cols, "some column repeats an earlier one (wrap-around)"
    tenth = n_cols // 10
    first = sf_batches(X[:tenth], SEPS, 7)
    last = sf_batches(X[-tenth:], SEPS, 7)
    for key in first:
        th = turbulence.structure_function(np.array([key[1] * DX]), R0, L0)[0]
        m1, s1 = mean_se(first[key] / th)
        m2, s2 = mean_se(last[key] / th)
        assert abs(m1 - m2) < K_SIGMA * math.hypot(s1, s2), (key, m1, m2, s1, s2)
        for m, s in ((m1, s1), (m2, s2)):
            assert abs(m - 1.0) < K_SIGMA * s + 0.005, (key, m, s)
    # the whole sequence: no drift of the local variance either (first vs last 10 %)
    v1 = np.array([b.var() for b in np.array_split(X[:tenth], 7)])
    v2 = np.array([b.var() for b in np.array_split(X[-tenth:], 7)])
    m1, s1 = mean_se(v1)
    m2, s2 = mean_se(v2)
    assert abs(m1 - m2) < K_SIGMA * math.hypot(s1, s2)


# -- sub-pixel motion through LayerStream ----------------------------------------------
def _pairs(grid, step):
    n = grid.n_across + 1
    idx = -np.ones((n, n), dtype=int)
    idx[grid.ij[:, 1], grid.ij[:, 0]] = np.arange(grid.n_points)
    i2 = grid.ij[:, 0] + step[0]
    j2 = grid.ij[:, 1] + step[1]
    ok = (i2 < n) & (j2 < n)
    b = np.full(grid.n_points, -1)
    b[ok] = idx[j2[ok], i2[ok]]
    a = np.nonzero(b >= 0)[0]
    return a, b[a]


def rotated_shift_factor(grid, direction_deg: float, frac: float, step, n_pairs=120,
                         seed=0) -> float:
    """E[D]/D_theory for pairs ``step`` apart on the pupil grid, rotated wind, shift k + frac.

    A point's phase is a Lanczos-3 x Lanczos-3 interpolation of the layer grid at its
    (column, row) in the wind frame, then Lanczos-8 along the columns for the shift; the
    expectation is w^T C w over the taps of both points (C on the integer layer lattice).
    """
    th = math.radians(direction_deg)
    wind = np.array([math.cos(th), math.sin(th)])
    perp = np.array([-math.sin(th), math.cos(th)])
    s = grid.xy @ wind / grid.pitch
    r = grid.xy @ perp / grid.pitch
    col = (s.max() + 3) - s  # layer coordinates as documented: x along the wind
    row = r - r.min() + 3
    ii, jj = np.meshgrid(np.arange(48), np.arange(16), indexing="ij")
    ctab = turbulence.phase_covariance(np.hypot(ii, jj) * grid.pitch, R0, L0)
    kt, wt = lanczos_weights(frac, 8)

    def taps(p):
        c0, r0_ = math.floor(col[p]), math.floor(row[p])
        kc, wc = lanczos_weights(col[p] - c0, 3)
        kr, wr = lanczos_weights(row[p] - r0_, 3)
        cw = np.convolve(wc, wt)  # spatial column taps convolved with the time taps
        cc = c0 + kc[0] + kt[0] + np.arange(cw.size)
        C = np.repeat(cc, kr.size)
        R = np.tile(r0_ + kr, cc.size)
        return C, R, (cw[:, None] * wr[None, :]).ravel()

    a, b = _pairs(grid, step)
    sel = np.random.default_rng(seed).choice(a.size, size=min(n_pairs, a.size), replace=False)
    vals = []
    for q in sel:
        ca, ra, wa = taps(a[q])
        cb, rb, wb = taps(b[q])
        C = np.concatenate([ca, cb])
        R = np.concatenate([ra, rb])
        w = np.concatenate([wa, -wb])
        M = ctab[np.abs(C[:, None] - C[None, :]), np.abs(R[:, None] - R[None, :])]
        vals.append(w @ M @ w)
    dth = turbulence.structure_function(np.array([math.hypot(*step) * grid.pitch]), R0, L0)[0]
    return float(np.mean(vals) / dth)


STEPS = ((1, 0), (2, 0), (0, 1), (0, 2))


def measure_shift_sf(direction_deg: float, n_samples: int, seed: int, fracs=(0.0, 0.5)):
    """D at ``STEPS`` on the pupil grid from LayerStream.phase at shifts k + frac.

    Returns {frac: {step: (mean D / theory, standard error)}}. Samples are 45 columns
    (11 m, more than the pupil) apart, after 10^5 frames of 15 m/s wind, so the pupils do
    not overlap and the small-scale increments are independent from sample to sample.
    """
    grid = make_grid(10.0, 40, 1, 0.0)
    ls = LayerStream(grid.xy, grid.pitch, np.zeros((1, grid.n_points)), R0, L0, 15.0,
                     direction_deg, np.random.default_rng(seed))
    ls.positions(np.ones(100000), 1e-3)  # "after many frames": 6000 columns on
    u0 = math.floor(ls.u) + 10
    pairs = {st: _pairs(grid, st) for st in STEPS}
    theory = {st: turbulence.structure_function(
        np.array([math.hypot(*st) * grid.pitch]), R0, L0)[0] for st in STEPS}
    vals = {f: {st: [] for st in STEPS} for f in fracs}
    for m in range(n_samples):
        for f in fracs:
            ph = ls.phase(u0 + 45 * m + f, exact=True) / RAD500_TO_NM
            for st, (a, b) in pairs.items():
                vals[f][st].append(np.mean((ph[a] - ph[b]) ** 2) / theory[st])
    return {f: {st: (float(np.mean(v)), float(np.std(v, ddof=1) / math.sqrt(len(v))))
                for st, v in d.items()} for f, d in vals.items()}


@pytest.mark.parametrize("direction", [0.0, 30.0])
def test_subpixel_motion_does_not_smear(direction):
    """D(1-2 px) at half-pixel shifts is theory times the interpolation kernels' factor.

    Any symmetric interpolator has zero response at Nyquist at a half-sample shift, so a
    finite kernel must lower D(1 px) a little. Predicted factors (computed here from the
    analytic covariance and our own Lanczos code):
      wind along x: whole shifts 1 (exact); half shifts 0.962 (1 px along), 0.984 (across),
      0.999 / 0.993 (2 px); a bilinear shift would give 0.80 along.
      wind at 30 deg: 0.93 at whole shifts (the Lanczos-3 map of the pupil into the
      rotated layer frame), 0.92 at half shifts (1 px), 0.98-0.99 at 2 px.
    We check (i) the measured D agrees with that prediction within 4 standard errors
    (300 independent samples), and (ii) the deficit stays below 5 % (axis) / 10 %
    (rotated) at 1 px and 1.5 % / 3 % at 2 px: the size of the kernel systematic plus
    the statistics.
    """
    res = measure_shift_sf(direction, 300, seed=3)
    grid = make_grid(10.0, 40, 1, 0.0)
    bound1, bound2 = (0.05, 0.015) if direction == 0.0 else (0.10, 0.03)
    for f, d in res.items():
        for st, (m, se) in d.items():
            sep = max(abs(st[0]), abs(st[1]))
            if direction == 0.0:
                expect = axis_shift_factor(f, sep, along=st[1] == 0)
            else:
                expect = rotated_shift_factor(grid, direction, f, st)
            assert abs(m - expect) < K_SIGMA * se + 0.005, (f, st, m, se, expect)
            assert m > 1.0 - (bound1 if sep == 1 else bound2) - K_SIGMA * se, (f, st, m)


def test_bilinear_would_smear():
    """Reference for the figure of merit above: a bilinear half shift loses ~20 % of D(1 px)."""
    w = np.array([0.5, 0.5])
    d = np.array([[0.0, 1.0], [-1.0, 0.0]])

    def C(r):
        return turbulence.phase_covariance(np.abs(r) * DX, R0, L0)

    along = w @ (2 * C(d) - C(d + 1) - C(d - 1)) @ w
    th = turbulence.structure_function(np.array([DX]), R0, L0)[0]
    assert along / th < 0.85
    assert axis_shift_factor(0.5, 1, along=True) > 0.95
