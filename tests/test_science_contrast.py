"""Contrast metrics against theory: white-noise apertures, Student-t, Marechal, halo shape."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from aoctl.science.camera import VortexImager
from aoctl.science.contrast import (
    ApertureRings,
    aperture_weights,
    halo_anisotropy,
    ring_positions,
    student_t_threshold,
)
from aoctl.science.optics import centred_coords, lyot_stop, static_opd
from aoctl.sim.grid import make_grid


def test_aperture_weights_measure_the_circle_area():
    W = aperture_weights((41, 41), np.array([[20.0, 20.0], [17.3, 22.6]]), 3.7)
    np.testing.assert_allclose(np.asarray(W.sum(axis=1)).ravel(), math.pi * 3.7**2, rtol=2e-3)


def test_ring_placement_follows_vip():
    """floor(2 pi r / fwhm) apertures, one FWHM apart along the arc, the first on +x."""
    pos = ring_positions(3.0, 1.1)
    assert len(pos) == math.floor(2 * math.pi * 3.0 / 1.1)
    np.testing.assert_allclose(pos[0], [3.0, 0.0])
    np.testing.assert_allclose(np.hypot(*(pos[1] - pos[0])), 2 * 3.0 * math.sin(1.1 / 6.0))


def test_noise_per_separation_recovers_injected_white_noise(rng):
    """On white noise of sigma per pixel the aperture sums have sigma sqrt(sum w^2)."""
    rings = ApertureRings((91, 91), 4.0, 1.2, np.arange(1.0, 10.01, 0.5))
    expected = 2.5 * np.sqrt(np.bincount(rings.ring, np.asarray(rings.W.power(2).sum(axis=1))
                                         .ravel()) / rings.n_apertures)
    ratios = np.array([rings.noise(rng.normal(0.0, 2.5, (91, 91)))[0] / expected
                       for _ in range(40)])
    # per separation, over 40 images: the variance estimate is unbiased (ddof = 1)
    var_ratio = np.mean(ratios**2, axis=0)
    se = np.sqrt(2.0 / (rings.n_apertures - 1) / 40)
    assert np.all(np.abs(var_ratio - 1.0) < 4 * se)
    # a single image: each separation within the chi-square spread of its n apertures
    single = ratios[0] ** 2 * (rings.n_apertures - 1)
    lo = stats.chi2.ppf(1e-4, rings.n_apertures - 1)
    hi = stats.chi2.ppf(1 - 1e-4, rings.n_apertures - 1)
    assert np.all((single > lo) & (single < hi))


def test_student_t_threshold_reproduces_mawet_2014():
    """tau = t^-1_{n-1}(Phi(5)) sqrt(1 + 1/n); at 1 lambda/D (n = 6) a factor ~7 over 5 sigma."""
    n = np.array([6, 12, 18, 31, 62])  # floor(2 pi r) for r = 1, 2, 3, 5, 10 lambda/D
    tau = student_t_threshold(n)
    direct = stats.t.isf(stats.norm.sf(5.0), n - 1) * np.sqrt(1 + 1.0 / n)
    np.testing.assert_allclose(tau, direct, rtol=1e-10)
    np.testing.assert_allclose(tau / 5.0, [6.880, 2.135, 1.590, 1.284, 1.126], atol=2e-3)
    # Mawet+ 2014: a plain 5-sigma threshold at 1 lambda/D has a false-alarm probability
    # ~1e4 times the Gaussian 2.9e-7 (t with 5 dof); the penalty vanishes at large n
    fpf = stats.t.sf(5.0 / np.sqrt(1 + 1 / 6), 5)
    assert 2e-3 < fpf < 4e-3
    assert student_t_threshold(10**6) == pytest.approx(5.0, rel=1e-4)
    assert np.isnan(student_t_threshold(1))


def _grid_imager(lyot_equals_pupil: bool = False):
    g = make_grid(10.0, 40, 1, 0.24)
    amp = g.to_image(np.ones(g.n_points), fill=0.0)
    x = centred_coords(41, 0.25)
    X, Y = np.meshgrid(x, x)
    lyot = amp if lyot_equals_pupil else \
        lyot_stop(np.column_stack([X.ravel(), Y.ravel()]), 10.0, 0.9, 0.3).reshape(41, 41)
    order = np.argsort(g.ij[:, 1] * 41 + g.ij[:, 0])
    return g, order, VortexImager(amp, lyot, 1 / 40, 2200.0)


@pytest.mark.parametrize("sigma_rad", [0.1, 0.3, 0.5])
def test_strehl_follows_the_extended_marechal_approximation(rng, sigma_rad):
    """Small random aberrations: SR = exp(-sigma^2) (sigma^2: phase variance, piston removed)."""
    g, order, im = _grid_imager()
    for _ in range(5):
        opd = static_opd(g.xy, g.pitch, sigma_rad * 2200.0 / (2 * math.pi), 2.0, rng)
        phase = 2 * math.pi * opd / 2200.0
        var = np.mean((phase - phase.mean()) ** 2)
        sr = im.strehl(opd[order][None])[0]
        assert sr == pytest.approx(math.exp(-var), abs=0.6 * sigma_rad**4)


def test_strehl_is_the_psf_peak_ratio(rng):
    """``strehl`` equals the centre of the (non-coronagraphic, full-pupil) image over the
    aberration-free one."""
    g, order, im = _grid_imager(lyot_equals_pupil=True)
    opd = static_opd(g.xy, g.pitch, 80.0, 2.0, rng)[order][None]
    c = im.shape[0] // 2
    assert im.direct(opd)[0, c, c] == pytest.approx(im.strehl(opd)[0], rel=1e-5)


def test_halo_anisotropy_on_an_elongated_halo():
    y, x = np.mgrid[0:67, 0:67] - 33.0
    img = np.exp(-(x / 12.0) ** 2 - (y / 4.0) ** 2)  # long along x
    assert halo_anisotropy(img, 3.0, 0.0) > 3
    assert halo_anisotropy(img, 3.0, 90.0) < 1 / 3
    assert halo_anisotropy(img, 3.0, 0.0) == pytest.approx(1 / halo_anisotropy(img, 3.0, 90.0))
