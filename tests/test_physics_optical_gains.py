"""Optical gains of the diffractive pyramid (``aoctl.sim.optical_gains``) against physics.

A pyramid calibrated on a flat wavefront loses sensitivity under a residual phase: the
optical gain of mode i is g_i = [CM D_phi]_ii, with D_phi the push-pull interaction matrix
around the residual phi (``OpticalGainProbe``). The checks here:

1. g = 1 on a flat wavefront (CM D_0 = I); g falls monotonically as the residual grows, for
   every probed mode from tip to the DM's last mode, quadratically at first;
2. an independent estimate, the convolutional model (Chambouleyron et al. 2020, A&A 644,
   A6): under a residual the pyramid responds approximately like the same pyramid on a
   flat wavefront whose modulation weighting function is blurred by the residual's
   long-exposure PSF. The blurred weighting is built from the residual ensemble's own PSF
   (|FFT of the pupil field|^2 on the pyramid's focal sampling), fed to
   ``DiffractivePyramid(offsets=, weights=)``, and g_conv = [CM D_eff]_ii is compared with
   the probe's g;
3. the compensation vector (1 / g: running mean, interpolated, clipped).

The convolutional model, as used here. The long-exposure PSF of a residual of RMS phase s
is a coherent, diffraction-limited core of energy S ~ exp(-s^2) plus a speckle halo H of
energy 1 - S: PSF_res = S PSF_0 + H. The flat-wavefront pyramid already diffracts every
modulation point through the pupil (each point *is* a PSF_0 on the pyramid), so the kernel
that blurs the modulation is PSF_res with PSF_0 deconvolved, S delta + H', and H' ~ H since
the halo (several lambda/D wide) is much broader than PSF_0:

    omega_eff = S omega + omega * H      (omega: the modulation circle).

It is omega at sigma = 0 by construction. Convolving omega with the full PSF_res (core
included) counts diffraction twice: at sigma = 0 it is omega * PSF_0, whose g_conv is
0.90-1.01 instead of 1 on this sensor (0.90 for the modes near the modulation radius), so
that variant only works as a ratio g(sigma) / g(0) (the normalisation OOPAO-style
estimators apply by calibrating the model on the flat-wavefront modulated PSF). Both are
checked; they agree with the probe to a few per cent (2.3 % and 4.1 % at 200 nm).

System. A 20-pixel pupil (D = 10 m, one phase point per pixel corner, no obscuration), an
11 x 11 DM (control radius 5 lambda/D) and a 2.5 lambda/D modulation with the default
number of points (spacing <= lambda/3D: 48), built and calibrated by ``build_system``: the
same code, and the same ratios of modulation radius to control radius to the pupil's
sampling as Keck's 40 pixels / 21 actuators / 5 lambda/D, at a quarter of the cost per
frame (the Keck-size sensor takes ~20 s to build and ~10 s per convolutional-model
evaluation on a busy 2-core machine: it is the ``slow`` test at the end). Residuals are OPD
at the WFS wavelength, 1.63 um; sigma is their RMS over the pyramid's illuminated pupil
samples (the phase the optics sees: the bilinear map from the grid smooths the highest
spatial frequencies, so the RMS on the grid points is larger, by ~15 % in-band and ~70 % for
the fitting error).

Residual ensemble. Von Karman screens (L0 = 30 m, exact Cholesky draws on the grid points),
split into (a) their KL components on the DM-space modes at or beyond the modulation
radius (a partially corrected band) and (b) their part outside the DM space (fitting error,
5-10 lambda/D and aliased), each normalised to half the residual's variance; every screen
also enters with the opposite sign (phi and -phi are equally likely; with the pairs the
ensemble mean of g is exactly even in sigma). The same realisations are scaled to every
sigma (common random numbers), so comparisons between sigmas see only the amplitude.
Both parts matter: with the in-band part alone (a halo inside the control radius, around
the modulation circle) the low orders barely move (tip 0.97 at 200 nm, on the Keck-size
sensor 0.99) while the modes near the modulation radius fall to 0.84 (the convolutional
model agrees within 4 %): a blur that stays near the modulation radius hardly changes the
density of modulated light on the pyramid's edges. That is physical but not the regime of
an AO residual, whose fitting error reaches beyond the control radius.

Measured on this sensor (mean g over the 8 realisations; probe modes 0, 1, 3, 6, 14, 28,
55, 108 of 109, at 1.3-7.7 lambda/D): at 100 nm 0.93-0.985, at 200 nm 0.75-0.93 (modes 14 and
28, just above the modulation radius, lose most; the last mode least); the convolutional
model within 0.8 % of the probe at 100 nm and 2.3 % at 200 nm.
"""

from __future__ import annotations

import numpy as np
import pytest

from aoctl.sim.config import DMConfig, OpticalGainsConfig, SystemConfig, WFSConfig
from aoctl.sim.optical_gains import OpticalGainProbe, probe_modes
from aoctl.sim.pyramid import DiffractivePyramid
from aoctl.sim.system import POKE_NM, AOSystem, build_system
from aoctl.sim.turbulence import covariance_matrix

L0_M = 30.0
SIGMAS_NM = (0.0, 50.0, 100.0, 150.0, 200.0)  # residual RMS at 1.63 um: up to 0.77 rad
CONV_SIGMAS_NM = (50.0, 100.0, 150.0, 200.0)  # where the convolutional model is evaluated
N_SCREENS = 4  # independent screens; each also enters as -phi: 8 realisations per sigma
N_PROBES = 8  # probe modes, log-spaced from tip to the last DM mode (probe_modes)
SEED = 20201209  # the residual screens


# -- the system and the residual ensemble ------------------------------------------------------
def small_keck_like() -> AOSystem:
    """Keck's PyWFS scaled down: 20 pixels, 11 x 11 DM, modulation at half the control radius."""
    cfg = SystemConfig(
        obscuration=0.0,
        wfs=WFSConfig(model="pyramid", pixels_across=20, modulation_lod=2.5),
        dm=DMConfig(actuators_across=11),
    )
    return build_system(cfg, L0_M)


def residual_ensemble(system: AOSystem, n_screens: int, seed: int) -> np.ndarray:
    """Unit-RMS residual OPD on the pyramid's pupil samples, (n_samples, 2 n_screens):
    columns k and n_screens + k are opposite (in-band + fitting error, half the variance
    each, see the module docstring)."""
    grid, basis, wfs = system.grid, system.basis, system.wfs
    C = covariance_matrix(grid.xy, grid.xy, 1.0, L0_M)
    L = np.linalg.cholesky(C + 1e-10 * np.trace(C) / len(C) * np.eye(len(C)))
    phi = L @ np.random.default_rng(seed).standard_normal((grid.n_points, n_screens))
    phi -= phi.mean(axis=0)
    coef = basis.shapes.T @ phi / grid.n_points  # the modes are orthonormal on the points
    first = int(np.argmax(basis.frequency_lod >= system.cfg.wfs.modulation_lod))
    parts = []
    for opd in (basis.shapes[:, first:] @ coef[first:], phi - basis.shapes @ coef):
        s = np.asarray(wfs.pupil_opd(opd))
        s -= s.mean(axis=0)
        parts.append(s / s.std(axis=0))
    mixed = parts[0] + parts[1]
    mixed /= mixed.std(axis=0)
    return np.concatenate([mixed, -mixed], axis=1)


def probe_for(system: AOSystem, **cfg) -> OpticalGainProbe:
    """An optical-gain probe on all DM modes with the system's CM; the push-pull amplitude
    is the calibration's (so g = 1 on a flat wavefront to rounding)."""
    cfg.setdefault("modes", N_PROBES)
    cfg.setdefault("amplitude_nm", POKE_NM)
    return OpticalGainProbe(system.wfs, system.basis.shapes, system.command,
                            system.reference_slopes, OpticalGainsConfig(**cfg))


def probe_gains(probe: OpticalGainProbe, residuals: np.ndarray, sigmas) -> np.ndarray:
    """g (n_sigma, n_real, n_probes) for residuals (n_samples, n_real) scaled to each sigma."""
    return np.array([[probe.measure(s * r) for r in residuals.T] for s in sigmas])


def pair_means(g: np.ndarray) -> np.ndarray:
    """Mean over each (phi, -phi) pair: (n_sigma, n_screens, n_probes), independent draws."""
    n = g.shape[1] // 2
    return 0.5 * (g[:, :n] + g[:, n:])


# -- the convolutional model -------------------------------------------------------------------
def long_exposure_psf(wfs: DiffractivePyramid, opds: np.ndarray) -> np.ndarray:
    """Mean |FFT(pupil field)|^2 over the columns of ``opds`` and their negatives (so the PSF
    is centro-symmetric, like the ensemble's, and the sign convention of focal positions
    cannot matter), on the N x N focal samples (N / P per lambda/D, the pyramid's sampling;
    FFT order), normalised to unit sum."""
    N = wfs.N
    field = np.zeros((N, N), dtype=complex)
    psf = np.zeros((N, N))
    for opd in np.concatenate([opds, -opds], axis=1).T:
        field.ravel()[wfs.pupil_index] = np.exp(1j * wfs.wavenumber * opd)
        psf += np.abs(np.fft.fft2(field)) ** 2
    return psf / psf.sum()


def blurred_modulation(wfs: DiffractivePyramid, kernel: np.ndarray, step: float = 2.0,
                       energy: float = 0.99) -> tuple[np.ndarray, np.ndarray]:
    """omega * kernel (kernel on the focal samples, FFT order) as weighted focal offsets.

    Every (circle point + kernel sample) is splatted bilinearly onto a grid of pitch
    ``step`` focal samples shifted by half a pitch, so that no node lies on a pyramid edge
    (for pitch 2 the nodes are odd integers, offsets for which the shifted-mask optics is
    exact); the nodes holding ``energy`` of the weight are kept, weights summing to the
    kernel's sum. Quadrature: pitch 2 (0.83 lambda/D) is within 0.45 % of pitch 1 here and
    within 0.3 % on the Keck-size sensor, pitch 3 was 4 % off on tip there; dropping the
    faintest 1 % (the far halo, of low sensitivity, renormalised by the pyramid's weights)
    raises g_conv by <= 0.4 % (against 0.1 %).
    """
    N = wfs.N
    f = np.fft.fftfreq(N) * N  # signed focal positions of the FFT samples
    sel = np.nonzero(kernel > 1e-12 * kernel.max())
    py, px, kv = f[sel[0]], f[sel[1]], kernel[sel]
    M = int(np.ceil(2 * N / step)) + 4
    acc = np.zeros((M, M))
    for cx, cy in wfs.offsets:
        x = (px + cx) / step - 0.5 + M / 2
        y = (py + cy) / step - 0.5 + M / 2
        x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
        tx, ty = x - x0, y - y0
        for dx, dy, w in ((0, 0, (1 - tx) * (1 - ty)), (1, 0, tx * (1 - ty)),
                          (0, 1, (1 - tx) * ty), (1, 1, tx * ty)):
            np.add.at(acc, (y0 + dy, x0 + dx), kv * w / len(wfs.offsets))
    iy, ix = np.nonzero(acc)
    vals = acc[iy, ix]
    order = np.argsort(vals)[::-1]
    keep = order[: np.searchsorted(np.cumsum(vals[order]), energy * vals.sum()) + 1]
    offsets = (np.column_stack([ix[keep], iy[keep]]) - M / 2 + 0.5) * step
    return offsets, vals[keep] * (kernel.sum() / vals[keep].sum())


def convolutional_weighting(wfs: DiffractivePyramid, opds: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray]:
    """omega_eff = S omega + omega * H as weighted focal offsets [focal samples].

    S = mean exp(-s^2) over the realisations (s the phase RMS: the coherent energy of a
    Gaussian residual); H = PSF_res - S PSF_0 clipped at 0 and rescaled to 1 - S (the
    clipped part, around the core, is < 1 % of 1 - S).
    """
    psf0 = long_exposure_psf(wfs, np.zeros((wfs.n_illuminated, 1)))
    psf = long_exposure_psf(wfs, opds)
    S = float(np.mean(np.exp(-(wfs.wavenumber * opds).var(axis=0))))
    circle = wfs.offsets
    halo = np.clip(psf - S * psf0, 0.0, None)
    if S >= 1.0 or halo.sum() == 0.0:
        return circle.copy(), np.full(len(circle), 1.0 / len(circle))
    off, w = blurred_modulation(wfs, halo * (1.0 - S) / halo.sum())
    return (np.vstack([circle, off]),
            np.concatenate([np.full(len(circle), S / len(circle)), w]))


def flat_gains(system: AOSystem, modes: np.ndarray, offsets: np.ndarray, weights: np.ndarray,
               chunk: int = 1500) -> np.ndarray:
    """[CM D_eff]_ii for ``modes``: push-pull (the calibration's amplitude) on a flat
    wavefront through a pyramid whose modulation is the weighted offsets. Run in chunks of
    points to bound the pyramid's buffers (~60 kB per point here, 250 kB at Keck size): the
    images are linear in the weights, the slopes are formed from their sum."""
    wfs, a = system.wfs, POKE_NM
    shapes = np.asarray(wfs.pupil_opd(system.basis.shapes[:, modes]))
    opd = np.concatenate([a * shapes, -a * shapes], axis=1)
    images = 0.0
    for i in range(0, len(offsets), chunk):
        w = weights[i : i + chunk]
        pyr = DiffractivePyramid(system.grid, wfs.cfg, system.cfg.frame_rate_hz,
                                 offsets=offsets[i : i + chunk], weights=w)
        try:
            images = images + pyr.images(opd) * (w.sum() / weights.sum())
        finally:
            pyr.close()
    slopes = wfs.slopes(images)
    n = len(modes)
    return np.einsum("ks,sk->k", system.command[modes], slopes[:, :n] - slopes[:, n:]) / (2 * a)


# -- shared checks (this sensor, and the Keck-size one in the slow test) ---------------------
def check_monotonic_loss(g: np.ndarray, modes: np.ndarray) -> None:
    """Every step up in sigma lowers every mode's mean g by more than 2 standard errors."""
    pairs = pair_means(g)
    steps = np.diff(pairs, axis=0)  # paired: same realisations at both sigmas
    drop = -steps.mean(axis=1)
    sem = steps.std(axis=1, ddof=1) / np.sqrt(steps.shape[1])
    # 2 sem: a 2-7 % chance per step (normal / Student t with 3 dof) for a gain that did
    # not move; the measured drops are >= 11 sem on this sensor, so this is not marginal
    assert np.all(drop > 2.0 * sem), (modes, pairs.mean(axis=1), drop / sem)


def check_agreement(g: np.ndarray, g_conv: np.ndarray, label: str) -> None:
    """Convolutional model vs probe (g: (n_real, n_probes) at one sigma, (phi, -phi) pairs).

    Tolerances: g within 5 % and the loss 1 - g within 25 % + 0.005, each widened by twice
    the standard error of the probe's mean (from the independent pairs). Budget: the
    model's approximations (H' ~ H, a Gaussian coherent energy, the residual taken as
    uncorrelated with the probe mode; ~10 % in moderate regimes in the literature), the
    quadrature of omega_eff (<= 0.5 %), and the Monte Carlo scatter of the probe's mean
    (the PSF comes from the same realisations, so much of it is common to both, but not
    all: on the Keck-size sensor the last mode's loss at 100 nm is 0.020 +- 0.006 for the
    probe against 0.010 for the model). The gains alone would not test much at small sigma
    (losses of 1-7 % at 100 nm), hence the loss criterion; 0.005 absorbs the quadrature.
    Measured here: g within 0.8 % / 2.3 % at 100 / 200 nm, the loss within 14 % (the
    worst, mode 3: 0.046 vs 0.053 at 100 nm).
    """
    mean = g.mean(axis=0)
    pairs = pair_means(g[None])[0]
    sem = pairs.std(axis=0, ddof=1) / np.sqrt(pairs.shape[0])
    assert np.all(np.abs(mean - g_conv) < 0.05 * g_conv + 2 * sem), (label, mean, g_conv, sem)
    loss_p, loss_c = 1.0 - mean, 1.0 - g_conv
    assert np.all(np.abs(loss_p - loss_c) < 0.25 * loss_c + 0.005 + 2 * sem), (
        label, loss_p, loss_c, sem)


# -- fixtures ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def system():
    s = small_keck_like()
    yield s
    s.wfs.close()


@pytest.fixture(scope="module")
def residuals(system):
    return residual_ensemble(system, N_SCREENS, SEED)


@pytest.fixture(scope="module")
def gains_vs_sigma(system, residuals):
    """Probe modes and g (n_sigma, n_real, n_probes) around the residuals."""
    probe = probe_for(system, average=1)
    return probe.modes, probe_gains(probe, residuals, SIGMAS_NM)


@pytest.fixture(scope="module")
def convolutional(system, residuals, gains_vs_sigma):
    """g_conv for the probe modes at CONV_SIGMAS_NM."""
    modes, _ = gains_vs_sigma
    return {s: flat_gains(system, modes, *convolutional_weighting(system.wfs, s * residuals))
            for s in CONV_SIGMAS_NM}


# -- 1. g = 1 when flat, falling with the residual --------------------------------------------
def test_probe_modes_span_tip_to_the_last_mode(system):
    modes = probe_modes(system.basis.n_modes, N_PROBES)
    assert modes[0] == 0 and modes[-1] == system.basis.n_modes - 1
    assert np.all(np.diff(modes) > 0) and len(modes) == N_PROBES


def test_residual_ensemble_has_the_stated_rms(system, residuals):
    # the amplitude convention every number here relies on: unit RMS on the pupil samples,
    # zero mean (piston is invisible), pairs of opposite screens
    np.testing.assert_allclose(residuals.std(axis=0), 1.0, rtol=1e-12)
    np.testing.assert_allclose(residuals.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_array_equal(residuals[:, :N_SCREENS], -residuals[:, N_SCREENS:])


def test_gains_are_one_on_a_flat_wavefront(system, gains_vs_sigma):
    # CM D_0 = pinv(D) D = I, and the probe's push-pull (the calibration's amplitude, same
    # optics) reproduces D's columns. D and CM are float32 (the optics' precision), so
    # "exactly" is ~1e-7 here (measured 6e-7 on diag(CM D), condition number of D ~6);
    # 1e-5 leaves room for a worse-conditioned D without hiding an O(1e-3) effect.
    _, g = gains_vs_sigma
    np.testing.assert_allclose(g[0], 1.0, atol=1e-5)
    np.testing.assert_allclose(np.diag(system.command @ system.interaction), 1.0, atol=1e-5)


def test_gains_fall_monotonically_as_the_residual_grows(gains_vs_sigma):
    modes, g = gains_vs_sigma
    check_monotonic_loss(g, modes)
    # and the loss is substantial at 200 nm (0.77 rad, exp(-s^2) = 0.55 of the light
    # coherent): every mode below 0.97 (measured 0.76-0.94), none collapsed (> 0.3)
    mean = g[-1].mean(axis=0)
    assert np.all((mean < 0.97) & (mean > 0.3)), mean


def test_gain_loss_is_quadratic_at_small_residual(gains_vs_sigma):
    # With the (phi, -phi) pairs the ensemble-mean g is even in sigma, so 1 - g = b sigma^2
    # (1 - e sigma^2 ...): the loss at 100 nm is ~4x that at 50 nm (2x for a linear onset,
    # which an asymmetric probe or an off-centre sensor would give). The quartic term,
    # from the loss at 200 vs 100 nm (~3.5x), lowers it to ~3.9; measured 3.82-4.08. The band
    # 3.2-4.8 is +-20 %: the loss at 50 nm (~1.5 %) has a ~5 % Monte Carlo error.
    _, g = gains_vs_sigma
    loss = 1.0 - g.mean(axis=1)
    ratio = loss[SIGMAS_NM.index(100.0)] / loss[SIGMAS_NM.index(50.0)]
    assert np.all((ratio > 3.2) & (ratio < 4.8)), ratio


# -- 2. the convolutional model -------------------------------------------------------------
def test_convolutional_model_is_the_calibration_without_residual(system, residuals,
                                                                 gains_vs_sigma):
    # sigma = 0: S = 1, no halo, omega_eff = omega: D_eff = D and g_conv = 1
    modes, _ = gains_vs_sigma
    off, w = convolutional_weighting(system.wfs, 0.0 * residuals)
    np.testing.assert_array_equal(off, system.wfs.offsets)
    np.testing.assert_allclose(flat_gains(system, modes, off, w), 1.0, atol=1e-5)


def test_convolutional_model_agrees_with_the_probe(convolutional, gains_vs_sigma):
    modes, g = gains_vs_sigma
    for s, gc in convolutional.items():
        check_agreement(g[SIGMAS_NM.index(s)], gc, f"{s} nm, modes {modes}")
    # both fall with sigma, for every mode (the probe's fall is checked above)
    conv = np.array([convolutional[s] for s in CONV_SIGMAS_NM])
    assert np.all(np.diff(conv, axis=0) < 0) and np.all(conv < 1.0), conv


def test_full_psf_convolution_needs_the_flat_normalisation(system, residuals,
                                                           gains_vs_sigma):
    # omega * PSF_res with the core included (diffraction counted twice): at sigma = 0 it
    # is omega * PSF_0, not the calibration's omega, so its raw g_conv(0) is off by several
    # per cent (measured 0.90-1.01) - but g_conv(sigma) / g_conv(0) tracks the probe nearly
    # as well as the form above (within 4.1 % at 200 nm, against 2.3 %).
    modes, g = gains_vs_sigma
    wfs = system.wfs
    flat = np.zeros((wfs.n_illuminated, 1))
    g0 = flat_gains(system, modes, *blurred_modulation(wfs, long_exposure_psf(wfs, flat)))
    assert np.max(np.abs(g0 - 1.0)) > 0.03, g0
    g200 = flat_gains(system, modes,
                      *blurred_modulation(wfs, long_exposure_psf(wfs, 200.0 * residuals)))
    check_agreement(g[SIGMAS_NM.index(200.0)], g200 / g0, "full PSF, 200 nm")


# -- 3. the compensation vector ---------------------------------------------------------------
def test_compensation_is_one_before_any_probe(system):
    probe = probe_for(system)
    np.testing.assert_array_equal(probe.compensation(), np.ones(system.basis.n_modes))


def test_compensation_is_the_inverse_running_mean_interpolated(system, residuals):
    probe = probe_for(system, average=2)
    n = system.basis.n_modes
    history = [probe.measure(s * residuals[:, 0]) for s in (200.0, 150.0, 100.0)]
    # running mean over the last ``average`` = 2 probes: the 200 nm one has left
    mean = 0.5 * (history[1] + history[2])
    comp = probe.compensation()
    assert comp.shape == (n,)
    np.testing.assert_allclose(comp[probe.modes], 1.0 / mean, rtol=1e-12)
    # in between, the gain is interpolated linearly in mode index, then inverted
    expected = 1.0 / np.interp(np.arange(n), probe.modes, mean)
    np.testing.assert_allclose(comp, expected, rtol=1e-12)
    assert np.all(comp > 1.0)  # every gain is below 1 under these residuals
    # the measurement returned is the instantaneous g, not the mean
    assert not np.allclose(history[2], mean)


def test_compensation_is_clipped_for_untrustworthy_gains(system):
    # A CM scaled by 0.01 (or -1) measures g = 0.01 (-1) on a flat wavefront: below the
    # 0.05 floor, so the compensation saturates at 1 / 0.05 = 20 (never negative).
    flat = np.zeros(system.wfs.n_illuminated)
    for scale in (0.01, -1.0):
        probe = OpticalGainProbe(system.wfs, system.basis.shapes, scale * system.command,
                                 system.reference_slopes,
                                 OpticalGainsConfig(modes=N_PROBES, amplitude_nm=POKE_NM))
        np.testing.assert_allclose(probe.measure(flat), scale, rtol=1e-4)
        np.testing.assert_allclose(probe.compensation(), 20.0, rtol=1e-12)


# -- the Keck-size sensor ----------------------------------------------------------------------
@pytest.mark.slow
def test_keck_size_gains_fall_and_match_the_convolutional_model():
    # The same physics on the default Keck II PyWFS (40 pixels, 21 x 21 DM, 5 lambda/D with
    # 96 points; 372 modes). Fewer sigmas to keep it to ~1-2 minutes. Measured: g at 200 nm
    # 0.77-0.92 (probe modes 0, 1, 4, 12, 28, 68, 159, 371); the model within 1 % of the
    # probe except for the last mode (~17 lambda/D, inside the fitting-error halo at 10-20
    # lambda/D, where treating the residual as uncorrelated with the probe is worst): its
    # loss at 200 nm is 0.078 +- 0.017 for the probe, 0.041 for the model (inside 2 sem;
    # the same factor ~2 with other screens, so most likely a limit of the model).
    system = build_system(SystemConfig(wfs=WFSConfig(model="pyramid")), L0_M)
    try:
        res = residual_ensemble(system, N_SCREENS, SEED)
        probe = probe_for(system, average=1)
        sigmas = (0.0, 100.0, 200.0)
        g = probe_gains(probe, res, sigmas)
        np.testing.assert_allclose(g[0], 1.0, atol=1e-5)
        check_monotonic_loss(g, probe.modes)
        for s in (100.0, 200.0):
            gc = flat_gains(system, probe.modes, *convolutional_weighting(system.wfs, s * res))
            check_agreement(g[sigmas.index(s)], gc, f"Keck, {s} nm")
    finally:
        system.wfs.close()
