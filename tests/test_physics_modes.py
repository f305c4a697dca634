"""Modal statistics against Noll (1976) and the DM fitting error against theory.

Noll's residual variances Delta_J (J. Opt. Soc. Am. 66, 207, Table IV, Kolmogorov, in
(D/r0)^(5/3) rad^2) are reproduced here first from the spectrum (the Zernike filter
(n + 1) [2 J_(n+1)(pi D f) / (pi D f)]^2), which then also gives the finite-L0 values
the screens are compared with. The DM fitting coefficient kappa in
sigma^2 = kappa (d/r0)^(5/3) is compared with the published range for continuous
face-sheet mirrors with Gaussian-like influence functions (~0.23-0.35) and with the ideal
Fourier corrector of the square |fx|, |fy| < 1/(2d) (turbulence.variance_beyond_square).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.special import gamma, j1, jv

from aoctl.control.config import IntegratorConfig
from aoctl.control.integrator import LeakyIntegrator
from aoctl.sim import turbulence
from aoctl.sim.atmosphere import Atmosphere
from aoctl.sim.config import AtmosphereConfig, Layer, SystemConfig
from aoctl.sim.dm import make_dm
from aoctl.sim.grid import make_grid
from aoctl.sim.loop import ClosedLoop, Recording, Segment
from aoctl.sim.screens import InfiniteScreen
from aoctl.sim.system import build_system
from aoctl.sim.turbulence import RAD500_TO_NM
from aoctl.sim.zernike import noll_to_nm, radial, zernike, zernike_basis

#: Noll (1976) Table IV, Delta_1 .. Delta_21 [(D/r0)^(5/3) rad^2], Kolmogorov.
NOLL = np.array([1.0299, 0.582, 0.134, 0.111, 0.0880, 0.0648, 0.0587, 0.0525, 0.0463,
                 0.0401, 0.0377, 0.0352, 0.0328, 0.0304, 0.0279, 0.0267, 0.0255, 0.0243,
                 0.0232, 0.0220, 0.0208])
J_MAX = NOLL.size


# -- zernike.py ----------------------------------------------------------------------------
def test_noll_indexing_and_normalisation():
    """Noll's ordering, his explicit low orders, and orthonormality over the unit disk."""
    assert [noll_to_nm(j) for j in range(1, 12)] == [
        (0, 0), (1, 1), (1, -1), (2, 0), (2, -2), (2, 2), (3, -1), (3, 1), (3, -3), (3, 3),
        (4, 0)]
    with pytest.raises(ValueError):
        noll_to_nm(0)
    rng = np.random.default_rng(0)
    r, t = np.sqrt(rng.random(50)), 2 * np.pi * rng.random(50)
    x, y = r * np.cos(t), r * np.sin(t)
    expect = {
        2: 2 * r * np.cos(t), 3: 2 * r * np.sin(t), 4: math.sqrt(3) * (2 * r**2 - 1),
        5: math.sqrt(6) * r**2 * np.sin(2 * t), 6: math.sqrt(6) * r**2 * np.cos(2 * t),
        7: math.sqrt(8) * (3 * r**3 - 2 * r) * np.sin(t),
        8: math.sqrt(8) * (3 * r**3 - 2 * r) * np.cos(t),
        11: math.sqrt(5) * (6 * r**4 - 6 * r**2 + 1),
    }
    for j, v in expect.items():
        np.testing.assert_allclose(zernike(j, 3 * x, 3 * y, radius=3.0), v, atol=1e-12)
    np.testing.assert_allclose(radial(6, 2, np.ones(1)), 1.0)
    # orthonormal: Gauss-Legendre in r times a uniform rule in theta (exact for these)
    gr, gw = np.polynomial.legendre.leggauss(40)
    rr = 0.5 * (gr + 1)
    th = np.arange(64) * 2 * np.pi / 64
    R, T = np.meshgrid(rr, th)
    W = np.outer(np.ones(64), 0.5 * gw * rr) * (2 * np.pi / 64) / math.pi
    Z = zernike_basis(J_MAX, (R * np.cos(T)).ravel(), (R * np.sin(T)).ravel())
    gram = Z.T @ (W.ravel()[:, None] * Z)
    np.testing.assert_allclose(gram, np.eye(J_MAX), atol=1e-10)


# -- Noll's residuals ------------------------------------------------------------------------
def noll_theory(j_max: int, L0: float, D: float = 1.0, r0: float = 1.0) -> np.ndarray:
    """Delta_1..Delta_jmax [(D/r0)^5/3 rad^2] from the von Karman spectrum (L0 inf: Kolmogorov)."""
    c = (24 / 5 * gamma(6 / 5)) ** (5 / 6) * gamma(11 / 6) ** 2 / (2 * math.pi ** (11 / 3))
    u = np.linspace(math.log(1e-7 / D), math.log(1e3 / D), 100001)
    f = np.exp(u)
    phi = c * r0 ** (-5 / 3) * (f**2 + (0.0 if math.isinf(L0) else L0**-2)) ** (-11 / 6)
    x = math.pi * D * f
    w = 2 * math.pi * f * f * phi  # d(ln f) measure
    out = [np.trapezoid(w * (1 - (2 * j1(x) / x) ** 2), u)]
    for j in range(2, j_max + 1):
        n, _ = noll_to_nm(j)
        out.append(out[-1] - np.trapezoid(w * (n + 1) * (2 * jv(n + 1, x) / x) ** 2, u))
    return np.array(out) / (D / r0) ** (5 / 3)


def test_noll_table_from_the_spectrum():
    """Our integral gives Noll's Table IV within his rounding (3 digits) and his constant.

    Noll used 0.023 for the spectrum's constant (exact 0.02289) and 3-4 digits: 0.6 %.
    At L0 / D = 1000 only piston-removed and tip/tilt-removed (J = 1, 2) change (-12 %,
    -11 %); J >= 3 change by < 1e-4.
    """
    kol = noll_theory(J_MAX, math.inf)
    assert np.all(np.abs(kol / NOLL - 1) < 0.006), kol / NOLL
    vk = noll_theory(J_MAX, 1000.0)
    assert np.all(np.abs(vk[2:] / kol[2:] - 1) < 1e-4)
    assert 0.85 < vk[0] / kol[0] < 0.92 and 0.85 < vk[1] / kol[1] < 0.93


def measure_noll(n_seeds: int, n_samples: int, npx=48, D=10.0, r0=0.5, L0=1e4):
    """Delta_J per seed from InfiniteScreen pupils (circular, unobscured, npx across).

    Pupils are cut 2 D apart (the tilt correlation at 2 D is ~0.2) from one screen per seed;
    the Zernikes are orthonormalised on the sampled pupil in Noll order (QR), so span(Q_1..J)
    = span(Z_1..J) for every J. Returns (per-seed Delta_J (n_seeds, J), the exact discrete
    expectation for this point set, the continuous finite-L0 theory), in (D/r0)^5/3.
    """
    dx = D / npx
    c = (np.arange(npx + 1) - npx / 2) * dx
    X, Y = np.meshgrid(c, c, indexing="ij")  # X along the extrusion (columns)
    inside = np.hypot(X, Y) <= D / 2
    ci, ri = np.nonzero(inside)
    x, y = X[inside], Y[inside]
    n = x.size
    Q, _ = np.linalg.qr(zernike_basis(J_MAX, x, y, D / 2))
    unit = (D / r0) ** (5 / 3)
    step = 2 * (npx + 1)
    per_seed = []
    for seed in range(n_seeds):
        scr = InfiniteScreen(npx + 1, dx, r0, L0, np.random.default_rng(500 + seed))
        scr.ensure(n_samples * step + npx + 1, 0)
        S = scr.columns(0, n_samples * step + npx + 1).astype(float)
        ph = np.stack([S[k * step + ci, ri] for k in range(n_samples)], axis=1)
        coef = Q.T @ ph
        res = np.mean(ph**2, axis=0)[None, :] - np.cumsum(coef**2, axis=0) / n
        per_seed.append(res.mean(axis=1) / unit)
    xy = np.column_stack([x, y])
    C = turbulence.covariance_matrix(xy, xy, r0, L0)
    tot = np.trace(C) / n
    exact = np.array([tot - np.trace(Q[:, :k].T @ C @ Q[:, :k]) / n for k in range(1, J_MAX + 1)])
    return np.array(per_seed), exact / unit, noll_theory(J_MAX, L0, D, r0)


@pytest.mark.parametrize("n_seeds", [pytest.param(24, marks=pytest.mark.slow), 6])
def test_noll_residuals_of_the_screens(n_seeds):
    """Delta_J, J = 1..21, of extruded screens (L0 = 10 km = 1000 D) vs theory.

    Reference: the exact expectation for the 48-px pupil's point set (1.0 % below the
    continuous disk for every J: the sampled disk is slightly smaller), which the mean
    over seeds must meet within 5 standard errors (scatter of the independent seeds;
    Student t with n_seeds - 1 degrees of freedom: 5 is two-sided 0.4 % at 5 dof).
    Piston- and tilt-removed (J = 1, 2) are L0-sensitive: they are compared with the
    finite-L0 theory, which is 12 % / 11 % below Noll's Kolmogorov values.
    """
    per_seed, exact, cont = measure_noll(n_seeds, 120)
    m = per_seed.mean(axis=0)
    se = per_seed.std(axis=0, ddof=1) / math.sqrt(n_seeds)
    assert np.all(np.abs(exact / cont - 1) < 0.015), exact / cont
    z = (m - exact) / se
    assert np.all(np.abs(z) < 5.0), (z, m / exact)
    # against Noll's Kolmogorov table for J >= 3 (L0 has no effect there): sampling 1.5 %
    # + Noll's rounding 0.6 % + 5 standard errors
    dev = np.abs(m[2:] / NOLL[2:] - 1)
    assert np.all(dev < 0.021 + 5 * se[2:] / NOLL[2:]), m / NOLL


# -- DM fitting error ------------------------------------------------------------------------
R0, L0 = 0.16, 30.0
PITCH_DM = 10.0 / 20  # 21 actuators edge to edge over 10 m


def fitting_kappa(oversampling: int, obscuration: float, n_samples: int, seed: int = 5):
    """Point-sampled DM fitting error / (d/r0)^5/3 and its standard error.

    The best DM fit on the pupil is the least-squares projection on the span of the
    influence functions and piston (QR here; identical to the projection on all KL modes,
    checked in test_kl_projection_is_the_best_dm_fit). Screens: InfiniteScreen columns at
    the grid pitch, one non-overlapping pupil per sample (independent at the actuator scale).
    """
    grid = make_grid(10.0, 40, oversampling, obscuration)
    dm = make_dm(grid.xy, 10.0, 21, 0.3, 1.0)
    M = np.column_stack([dm.influence.toarray(), np.ones(grid.n_points)])
    Q, _ = np.linalg.qr(M)
    n = grid.n_across + 1
    scr = InfiniteScreen(n, grid.pitch, R0, L0, np.random.default_rng(seed))
    res = []
    for k in range(n_samples):
        scr.ensure((k + 1) * n, keep_from=k * n)
        X = scr.columns(k * n, (k + 1) * n).astype(float)
        ph = X[grid.ij[:, 0], grid.ij[:, 1]]
        r = ph - Q @ (Q.T @ ph)
        res.append(np.mean(r**2))
    res = np.array(res) / (PITCH_DM / R0) ** (5 / 3)
    return float(res.mean()), float(res.std(ddof=1) / math.sqrt(res.size))


def kappa_fourier() -> float:
    """The ideal corrector of the square |fx|, |fy| < 1/(2d): its residual / (d/r0)^5/3."""
    return turbulence.variance_beyond_square(0.5 / PITCH_DM, R0, L0) / (PITCH_DM / R0) ** (5 / 3)


def test_kl_projection_is_the_best_dm_fit():
    """On the Keck grid, projecting on all KL modes = least squares on the influence functions."""
    sysm = build_system(SystemConfig(dm={"actuators_across": 11}), L0)  # small: fast to build
    grid = sysm.grid
    M = np.column_stack([sysm.dm.influence.toarray(), np.ones(grid.n_points)])
    Q, _ = np.linalg.qr(M)
    ph = np.random.default_rng(0).standard_normal((grid.n_points, 5))
    a = sysm.functionals[sysm.n_modes_max:] @ ph  # true KL coefficients (mean over pupil)
    kl_res = np.mean((ph - ph.mean(axis=0)) ** 2, axis=0) - np.sum(a**2, axis=0)
    ls_res = np.mean((ph - Q @ (Q.T @ ph)) ** 2, axis=0)
    np.testing.assert_allclose(kl_res, ls_res, rtol=1e-8)


@pytest.mark.parametrize("oversampling", [pytest.param(4, marks=pytest.mark.slow), 2])
def test_dm_fitting_coefficient(oversampling):
    """kappa of the 21 x 21 Gaussian-influence DM (coupling 0.3) on the unobscured pupil.

    Point samples of the screen carry the full von Karman variance (D(1 px) matches the
    full-band theory, test_physics_screens; a band-limited field would show 0.90), so the
    point-sampled residual converges to the continuous one as the grid refines, from below
    (with few points per actuator the DM also fits part of the sub-grid roughness):
    measured 0.218 (oversampling 1), 0.230 (2), 0.229 (4), 0.229 (8). At oversampling >= 2
    kappa must lie in the published range (0.20-0.35 allowing the 0.23 end to be met
    from below) and within -10 % / +30 % of the ideal square Fourier corrector (0.231 at
    L0 = 30 m): a finite pupil with edge actuators outside it is not bound by the
    infinite-aperture Fourier limit exactly.
    """
    kappa, se = fitting_kappa(oversampling, 0.0, 150 if oversampling == 2 else 60)
    kf = kappa_fourier()
    assert 0.20 < kappa < 0.35, kappa
    assert 0.9 < kappa / kf < 1.3, (kappa, kf)
    k1, s1 = fitting_kappa(1, 0.0, 150)
    assert k1 < kappa + K_SIGMA_FIT * math.hypot(se, s1)  # converges from below
    assert abs(k1 / kappa - 1) < 0.10


K_SIGMA_FIT = 4.0


@pytest.mark.slow
def test_dm_fitting_with_the_kl_basis_at_oversampling_2():
    """Same kappa from the system's own KL basis (sysm.basis) at oversampling 2 (slow build)."""
    sysm = build_system(SystemConfig(screen_oversampling=2, obscuration=0.0), L0)
    grid = sysm.grid
    n = grid.n_across + 1
    scr = InfiniteScreen(n, grid.pitch, R0, L0, np.random.default_rng(9))
    w_true = sysm.functionals[sysm.n_modes_max:]
    res = []
    for k in range(150):
        scr.ensure((k + 1) * n, keep_from=k * n)
        ph = scr.columns(k * n, (k + 1) * n).astype(float)[grid.ij[:, 0], grid.ij[:, 1]]
        p = ph - ph.mean()
        res.append(np.mean(p**2) - np.sum((w_true @ ph) ** 2))
    res = np.array(res) / (PITCH_DM / R0) ** (5 / 3)
    kappa, se = res.mean(), res.std(ddof=1) / math.sqrt(res.size)
    k_ls, s_ls = fitting_kappa(2, 0.0, 150)
    assert abs(kappa - k_ls) < K_SIGMA_FIT * math.hypot(se, s_ls)


def loop_fitting_term(sysm, frames: int = 10000, speed: float = 100.0, seed: int = 8):
    """Mean of true_rms_pupil^2 - true_rms_dm^2 [nm^2]: the loop's whole-pupil fitting term.

    Open loop (g = 0), one fast layer (100 m/s: the fitting error is sampled every 50
    frames = 5 m, independent samples). Returns (mean, standard error by batch means).
    """
    nm = sysm.n_modes_max
    cfg = AtmosphereConfig(r0_m=R0, L0_m=L0, layers=[
        Layer(cn2_fraction=1.0, wind_speed_ms=speed, wind_direction_deg=0.0)])
    atm = Atmosphere(cfg, sysm.grid.xy, sysm.grid.pitch, sysm.functionals.astype("float32"),
                     1000.0, np.random.default_rng(seed))
    ctrl = LeakyIntegrator(IntegratorConfig(gain=0.0, leak=1.0, modes=nm), np.zeros(nm), nm)
    loop = ClosedLoop(sysm, atm, h_mag=8.0, rng=np.random.default_rng(seed),
                      recording=Recording(0, 0))
    d = []
    for b in loop.run([Segment(0, frames, ctrl)], block_frames=1000):
        d.append(b.series["true_rms_pupil_nm"].astype(float) ** 2
                 - b.series["true_rms_dm_nm"].astype(float) ** 2)
    d = np.concatenate(d)
    bm = d.reshape(12, -1).mean(axis=1)
    return d.mean(), bm.std(ddof=1) / math.sqrt(bm.size)


def test_loop_whole_pupil_fitting_error(keck):
    """The loop's whole-pupil fitting term on the Keck pupil vs the converged fitting error.

    Reference: the point-sampled DM residual on the same annular pupil at oversampling 2
    (converged to < 1 %: 0.230 / 0.229 / 0.229 at 2 / 4 / 8 on the unobscured pupil).
    Tolerance 4 combined standard errors + 7 %: at the loop's oversampling 1 the
    point-sampled residual itself is 5 % low (0.213 vs 0.226 on this pupil; it converges
    from below), a grid systematic the fix need not remove. Measured now: 0.284 (+26 %),
    which is the point-sampled 0.213 plus the added 0.073 beyond Nyquist.
    """
    sysm = keck
    got, se = loop_fitting_term(sysm, frames=6000)
    kappa, sk = fitting_kappa(2, sysm.cfg.obscuration, 150)
    unit = (PITCH_DM / R0) ** (5 / 3) * RAD500_TO_NM**2
    ref, sref = kappa * unit, sk * unit
    assert abs(got / ref - 1) < K_SIGMA_FIT * math.hypot(se, sref) / ref + 0.07, got / ref
