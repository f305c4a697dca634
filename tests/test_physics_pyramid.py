"""The diffractive modulated pyramid (``aoctl.sim.pyramid``) against theory.

Every check compares ``DiffractivePyramid`` with something derived here independently:
geometric optics of the modulated pyramid (s = (2/pi) arcsin(theta/R), slope sensor below
f ~ R, phase sensor above), a knife-edge model of the modulation built from this pupil's own
PSF, Poisson/read-noise statistics of normalised differences, the symmetries of a flat
wavefront, and plain 2-D FFT formulas of the optics. Conventions: OPD in nm on the grid's
support points, R in lambda/D, slopes x then y on the valid pixels.

Modulation sampling. A circle of M discrete points turns the modulated pyramid's transfer
function into a staircase whose first step sits at f = R sin(pi/M) (no point lies closer to
a pyramid edge): 0.65 lambda/D for M = 24 at R = 5 (the paper's authors' number), i.e. at
the spatial frequencies of tip/tilt. This review found it; the default is now derived from
R (spacing <= lambda/3D: 96 points at 5 lambda/D), and the tests below check the default
and record why 24 is not enough. The physics checks use a converged circle (M = 32 R:
0.1 lambda/D).

Normalisation is pinned to ``local`` (each pixel's own flux), the normalisation geometric
optics and the photon budget refer to, so these checks do not follow the config default.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from aoctl.sim.config import WFSConfig
from aoctl.sim.grid import make_grid
from aoctl.sim.pyramid import DiffractivePyramid
from aoctl.sim.wfs import make_linear_pyramid

D_M = 10.0  # telescope diameter [m]
N_PIX = 40  # WFS pixels across (Keck-like default grid)
R_LOD = 5.0  # default modulation radius [lambda/D]
LAM_NM = 1630.0  # WFSConfig's default wavelength
LOD_RAD = LAM_NM * 1e-9 / D_M  # lambda/D [rad]
PIXEL_NM = D_M / N_PIX * 1e9  # pupil pixel size d [nm]
PUSH_NM = 10.0  # push-pull amplitude: 0.04 rad of phase, deep in the linear regime
#: converged modulation sampling: R sin(pi/M) ~ pi R / M = 0.1 lambda/D for M = 32 R
POINTS_PER_LOD = 32
#: geometric-optics gain: slope per nm of OPD difference across a pixel, 2 / (pi R d)
KAPPA = 2.0 / (math.pi * R_LOD * LOD_RAD * PIXEL_NM)

#: the default number of modulation points (derived from R: 96 at 5 lambda/D)
DEFAULT_POINTS = WFSConfig(model="pyramid").modulation_point_count()


# -- fixtures and helpers ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def grid():
    """The default Keck-like grid: 40 WFS pixels, one phase point per pixel corner."""
    return make_grid(D_M, N_PIX, 1, 0.24)


@pytest.fixture(scope="module")
def pyramids(grid):
    """Factory of pyramids on ``grid`` (cached per configuration, closed at module end)."""
    cache: dict = {}

    def get(points: int = POINTS_PER_LOD * int(R_LOD), radius: float = R_LOD,
            offsets: np.ndarray | None = None, **wfs) -> DiffractivePyramid:
        key = (points, radius, None if offsets is None else offsets.tobytes(),
               tuple(sorted(wfs.items())))
        if key not in cache:
            cfg = WFSConfig(model="pyramid", normalisation=wfs.pop("normalisation", "local"),
                            modulation_lod=radius, modulation_points=points, **wfs)
            cache[key] = DiffractivePyramid(grid, cfg, 1000.0, offsets=offsets)
        return cache[key]

    yield get
    for p in cache.values():
        p.close()


def low_order_modes(grid) -> dict[str, tuple[np.ndarray, float | None]]:
    """Smooth modes, each 1 nm RMS over the support points, with the cycles per pupil of the
    sinusoids (None for the Zernike-like polynomials, whose frequency is ~1-2 lambda/D)."""
    x, y = grid.xy[:, 0] / (D_M / 2), grid.xy[:, 1] / (D_M / 2)  # unit radius
    k = math.pi  # 2 pi / D in units of the radius
    raw = {
        "tip": (x, None), "tilt": (y, None), "focus": (2 * (x**2 + y**2) - 1, None),
        "astig0": (x**2 - y**2, None), "astig45": (2 * x * y, None),
        "cos1x": (np.cos(k * 1 * x), 1.0), "sin2y": (np.sin(k * 2 * y), 2.0),
        "cos3diag": (np.cos(k * 3 * (x + y) / math.sqrt(2)), 3.0),
    }
    return {n: (v / np.sqrt(np.mean(v**2)), f) for n, (v, f) in raw.items()}


def interior(grid, margin: int) -> np.ndarray:
    """Valid pixels at least ``margin`` pixels from any pupil edge (outer or obscuration)."""
    vp = grid.valid_pixels
    vmap = np.zeros((N_PIX, N_PIX), dtype=bool)
    vmap[vp[:, 1], vp[:, 0]] = True
    inner = ndimage.binary_erosion(vmap, iterations=margin, border_value=0)
    return inner[vp[:, 1], vp[:, 0]]


def push_pull(pyr: DiffractivePyramid, modes: np.ndarray) -> np.ndarray:
    """Interaction matrix [slope per nm] by push-pull of +-PUSH_NM (the flat wavefront's
    reference slopes cancel, and so do the even orders of the response)."""
    return (pyr.measure(PUSH_NM * modes) - pyr.measure(-PUSH_NM * modes)) / (2.0 * PUSH_NM)


def ls_scale(resp: np.ndarray, ref: np.ndarray) -> float:
    """Least-squares scale of ``resp`` onto ``ref``."""
    return float(resp @ ref / (ref @ ref))


def knife_edge_curve(grid, thetas_lod: np.ndarray, radius: float) -> np.ndarray:
    """Modulated knife-edge signal <2 E(theta + R cos phi) - 1>_phi with E the edge-spread
    function of this pupil's own PSF (pixelated annulus, 4 samples per pixel, 8 focal
    samples per lambda/D): geometric optics of the modulation smoothed by diffraction, and
    no code of ``pyramid.py``."""
    vp = grid.valid_pixels
    vmap = np.zeros((N_PIX, N_PIX))
    vmap[vp[:, 1], vp[:, 0]] = 1.0
    s, pad = 4, 8
    n = N_PIX * s * pad
    field = np.zeros((n, n))
    field[: N_PIX * s, : N_PIX * s] = np.kron(vmap, np.ones((s, s)))
    psf = np.abs(np.fft.fft2(field)) ** 2
    lsf = np.fft.fftshift(psf.sum(axis=0))  # marginal along x
    lsf /= lsf.sum()
    u = (np.arange(n) - n // 2) / pad  # [lambda/D]
    above = 1.0 - np.cumsum(lsf) + 0.5 * lsf  # fraction of the light at u' >= u

    def esf(x):  # fraction of a PSF centred at x that falls at u > 0
        return np.interp(-x, u, above)

    phi = 2 * np.pi * (np.arange(720) + 0.5) / 720
    return np.array([np.mean(2 * esf(t + radius * np.cos(phi)) - 1) for t in thetas_lod])


@pytest.fixture(scope="module")
def modes(grid):
    return low_order_modes(grid)


@pytest.fixture(scope="module")
def im_converged(pyramids, modes):
    """Push-pull interaction matrix of the low-order modes, converged circle, R = 5."""
    mat = np.column_stack([v for v, _ in modes.values()])
    return push_pull(pyramids(), mat)


@pytest.fixture(scope="module")
def im_linear(grid, modes):
    """The linear sensor's response [nm of OPD across a pixel per nm of mode]."""
    mat = np.column_stack([v for v, _ in modes.values()])
    return make_linear_pyramid(grid, WFSConfig(), 1000.0).measure(mat)


# -- 0. the pupil sampling the optics starts from ---------------------------------------------
def test_pupil_opd_is_exact_for_a_linear_wavefront(grid, pyramids):
    """Bilinear interpolation reproduces a tilt exactly at the sub-pixel sample centres, so
    OPD = theta x on the grid (tests 1-3) is a pure tilt for the optics."""
    pyr = pyramids(24)
    rows, cols = np.divmod(pyr.pupil_index, pyr.N)
    p = pyr.cfg.pupil_sampling
    xs = (cols - pyr.origin + 0.5) / p * (D_M / N_PIX) - D_M / 2  # sample centres [m]
    ys = (rows - pyr.origin + 0.5) / p * (D_M / N_PIX) - D_M / 2
    opd = 3.0 * grid.xy[:, 0] - 2.0 * grid.xy[:, 1] + 1.0
    np.testing.assert_allclose(pyr.pupil_opd(opd), 3.0 * xs - 2.0 * ys + 1.0, atol=1e-9)


# -- 1. small-signal agreement with geometric optics (the linear model) -----------------------
@pytest.mark.parametrize("name", list(low_order_modes(make_grid(D_M, N_PIX, 1, 0.24))))
def test_small_signal_gain_matches_geometric_optics(grid, modes, im_converged, im_linear, name):
    """Push-pull response = kappa x (linear sensor's OPD difference), kappa = 2/(pi R d).

    Interior pixels only (>= 3 pixels from the outer edge and the obscuration): near the
    pupil's edges the pyramid's response is the phase convolved with an impulse response of
    width ~ D/(2R) = 4 pixels that the sharp edge truncates, and it departs from the local
    gradient (on tip, single edge pixels down to 0.46 kappa; with the default 24 points the
    edge pixels' gain is 0.3 and negative at the x edges); those pixels are not tested
    against geometric optics.

    Expected scale: kappa for the polynomials, kappa arcsin(f/R)/(f/R) for a sinusoid of f
    cycles (Verinaud 2004's slope-regime transfer (2/pi) arcsin(f/R); +7 % at f = 3).
    Tolerance 15 %: geometric optics ignores the PSF width (lambda/D = R/5), a relative
    correction O(lambda/(D R)); an independent textbook implementation (pupil tilt,
    symmetric apex, 8 focal samples per lambda/D, 96 points) gave +7 to +15 % on these modes
    (2-pixel margin). Correlation > 0.9: the response's shape is the gradient's.
    """
    k = list(modes).index(name)
    _, f = modes[name]
    sel = np.tile(interior(grid, 3), 2)
    resp, lin = im_converged[sel, k], im_linear[sel, k]
    expected = KAPPA * (1.0 if f is None else math.asin(f / R_LOD) / (f / R_LOD))
    assert ls_scale(resp, lin) / expected == pytest.approx(1.0, abs=0.15)
    assert np.corrcoef(resp, lin)[0, 1] > 0.9


def test_small_signal_gain_of_tip_tilt_with_default_modulation_points(grid, pyramids, modes,
                                                                      im_linear):
    """The same check as above with the default circle (96 points; the paper's 24 gave
    0.70 kappa, r = 0.72)."""
    mat = np.column_stack([modes["tip"][0], modes["tilt"][0]])
    resp = push_pull(pyramids(DEFAULT_POINTS), mat)
    sel = np.tile(interior(grid, 3), 2)
    for j, k in enumerate((list(modes).index("tip"), list(modes).index("tilt"))):
        assert ls_scale(resp[sel, j], im_linear[sel, k]) / KAPPA == pytest.approx(1.0, abs=0.15)
        assert np.corrcoef(resp[sel, j], im_linear[sel, k])[0, 1] > 0.9


# -- 2. sensitivity against the modulation radius ---------------------------------------------
def test_sensitivity_scales_as_one_over_R_below_R_and_not_above(grid, pyramids):
    """Slope regime (f < R: tip, focus): the gain is the geometric kappa(R) = 2/(pi R d),
    i.e. s ~ 1/R; phase regime (f = 14 cycles > R for every R tested, 3-8 lambda/D): the
    modulated pyramid acts as an unmodulated one and its sensitivity does not depend on R.

    Slope regime: least-squares scale on the linear sensor over the interior pixels,
    divided by kappa(R), within 0.75 (lambda/D)/R of 1 (25 %, 15 %, 9 % at R = 3, 5, 8):
    geometric optics is the R >> lambda/D limit and the diffraction correction is
    O(lambda/(D R)) (the 15 % of test 1 at R = 5); the scales themselves span a factor
    8/3 = 2.7 between R = 3 and 8. Phase regime: the R = 3 and 8 responses scaled on the
    R = 5 one within 5 %: f - R >= 6 lambda/D keeps the modulated PSF core clear of the
    transition at f ~ R, and only the PSF wings (~2 % of the light beyond 6 lambda/D for
    this pupil, ``knife_edge_curve``'s edge-spread function) see R.
    """
    x, y = grid.xy[:, 0] / (D_M / 2), grid.xy[:, 1] / (D_M / 2)
    mat = np.column_stack([x, 2 * (x**2 + y**2) - 1, np.cos(math.pi * 14 * x)])
    mat /= np.sqrt(np.mean(mat**2, axis=0))
    lin = make_linear_pyramid(grid, WFSConfig(), 1000.0).measure(mat)
    sel = np.tile(interior(grid, 3), 2)
    resp = {R: push_pull(pyramids(int(POINTS_PER_LOD * R), R), mat)[sel] for R in (3.0, 5.0, 8.0)}
    gains = {}
    for R, r in resp.items():
        kappa = 2.0 / (math.pi * R * LOD_RAD * PIXEL_NM)
        gains[R] = [ls_scale(r[:, j], lin[sel, j]) / kappa for j in (0, 1)]
        assert np.allclose(gains[R], 1.0, atol=0.75 / R), (R, gains[R])
        hf = ls_scale(r[:, 2], resp[5.0][:, 2])
        assert hf == pytest.approx(1.0, abs=0.05), (R, hf)


# -- 3. linear range: the arcsin law and saturation -------------------------------------------
def test_tilt_response_follows_arcsin_and_saturates(grid, pyramids):
    """Mean x slope (all valid pixels) for OPD = theta x, theta from 0.1 R to 2 R.

    Geometric optics: s = (2/pi) arcsin(theta/R) below R, 1 beyond. Diffraction (PSF width
    lambda/D = 0.2 R) rounds the corner at theta = R; the knife-edge model with this pupil's
    PSF (``knife_edge_curve``) quantifies the rounding: within 1 % of the arcsin up to 0.9 R,
    0.84 at R, 0.945 at 1.2 R. Checks:
    * small-signal gain s/arcsin at 0.1 R within 15 % of 1 (the gain tolerance of test 1);
    * the shape: s / (gain x arcsin) within 3 % of 1 up to 0.8 R (diffraction smoothing of
      the shape <= 1 % by the knife-edge model, 2 % left for the pixel-level difference
      between pupil images and the knife-edge flux split);
    * theta = R: below 0.97 and within 0.1 of the knife-edge value (the corner is rounded);
    * saturation theta >= 1.2 R: knife-edge - 0.02 <= s <= 1 (local normalisation bounds
      |s| by 1; the knife-edge value is the light that the PSF wings put beyond the edge);
    * monotonic increase; mean y slope 0 by the mirror symmetry of the x tilt.
    """
    pyr = pyramids()
    nv = grid.valid_pixels.shape[0]
    t = np.array([0.1, 0.3, 0.5, 0.7, 0.8, 1.0, 1.2, 1.4, 1.7, 2.0])  # theta / R
    opd = np.outer(grid.xy[:, 0], t * R_LOD * LOD_RAD * 1e9)  # [nm]; x in m, theta in rad
    s = pyr.measure(opd)
    sx, sy = s[:nv].mean(axis=0), s[nv:].mean(axis=0)
    knife = knife_edge_curve(grid, t * R_LOD, R_LOD)
    geo = np.where(t < 1, 2 / np.pi * np.arcsin(np.minimum(t, 1.0)), 1.0)
    below = t <= 0.8
    # the knife-edge premise of the tolerances
    assert np.all(np.abs(knife[below] / geo[below] - 1) < 0.01)
    gain = sx[0] / geo[0]
    assert gain == pytest.approx(1.0, abs=0.15)
    np.testing.assert_allclose(sx[below] / (gain * geo[below]), 1.0, atol=0.03)
    at_r = t == 1.0
    assert sx[at_r][0] < 0.97 and abs(sx[at_r][0] - knife[at_r][0]) < 0.1
    sat = t >= 1.2
    assert np.all(sx[sat] <= 1.0) and np.all(sx[sat] >= knife[sat] - 0.02)
    assert np.all(np.diff(sx) > 0)
    assert np.all(np.abs(sy) < 1e-4)


# -- 4. photon and read noise follow the budget -----------------------------------------------
N_REAL = 1000  # realisations: the variance of each slope to sqrt(2/999) = 4.5 %
PHOTONS = 2.0e6  # photo-electrons entering the pupil: ~1600 per valid pixel


@pytest.fixture(scope="module")
def flat_images(pyramids):
    """Noise-free binned images of a flat wavefront (the same for every noise setting)."""
    pyr = pyramids(24)
    return pyr.images(pyr.pupil_opd(np.zeros(pyr.interp.shape[1]))).astype(np.float64)


def _noise_run(pyr, images, seed):
    rng = np.random.default_rng(seed)
    counts = pyr.detect(np.repeat(images[..., None], N_REAL, axis=-1), PHOTONS, rng)
    return pyr.slopes(counts)  # (n_slopes, N_REAL)


@pytest.mark.parametrize("norm, ron, F", [("local", 0.0, 1.0), ("local", 20.0, 1.0),
                                          ("local", 0.0, 2.0), ("global", 10.0, 1.5)])
def test_slope_noise_follows_the_photon_budget(pyramids, flat_images, norm, ron, F):
    """Per-slope variance over N_REAL frames against the delta-method variance of a
    normalised difference s = (A - B)/(A + B), A, B the two halves' electrons (each of two
    pixels, read noise per pixel), var A = F A + 2 ron^2:

        local:  var s = F (1 - s^2) / N + 4 ron^2 (1 + s^2) / N^2   (N = A + B)
        global: var s = (F N + 4 ron^2) / <N>^2                    (<N>: mean over pixels)

    (for s = 0 the local form is ``signal_variance(N)``, the budget). The mean over the
    2 n_valid slopes of measured/expected is 1 within 4 sigma, sigma = sqrt(2/(N_REAL-1)) /
    sqrt(2 n_valid) (sample variances of independent slopes; x and y of a pixel are
    uncorrelated for equal images), plus 2 var(N)/N^2 = 2 (F N + 4 ron^2)/N^2 for the delta
    method's next order (relative corrections of order var(N)/N^2); the spread
    of the per-slope ratios is the chi-square one, sqrt(2/(N_REAL-1)), within 10 % (an error
    in the per-pixel N or s would widen it).
    """
    pyr = pyramids(24, normalisation=norm, read_noise_e=ron, excess_noise_factor=F)
    s = _noise_run(pyr, flat_images, seed=20210727)
    var = s.var(axis=1, ddof=1)
    n_e = np.tile(PHOTONS * flat_images.sum(axis=0), 2)  # electrons in a pixel's 4 pupils
    s0 = pyr.slopes(flat_images)
    if norm == "local":
        expected = F * (1 - s0**2) / n_e + 4 * ron**2 * (1 + s0**2) / n_e**2
    else:
        expected = (F * n_e + 4 * ron**2) / n_e.mean() ** 2
    ratio = var / expected
    sigma = math.sqrt(2 / (N_REAL - 1)) / math.sqrt(ratio.size)
    bias = 2 * (F * n_e.min() + 4 * ron**2) / n_e.min() ** 2
    assert ratio.mean() == pytest.approx(1.0, abs=4 * sigma + bias)
    assert ratio.std() == pytest.approx(math.sqrt(2 / (N_REAL - 1)), rel=0.10)
    if norm == "local":  # the budget function itself, at s ~ 0 (|s| < 0.05: s^2 < 0.25 %)
        budget = np.array([pyr.signal_variance(n) for n in n_e])
        assert np.mean(var / budget) == pytest.approx(
            1.0, abs=4 * sigma + bias + float(np.max(s0**2)))


def test_excess_noise_factor_scales_the_photon_variance(pyramids, flat_images):
    """F = 2 doubles every photon-noise variance (no read noise): the ratio of the summed
    per-slope variances of two independent runs is 2 within 4 sigma + 2/N, sigma =
    2 sqrt(2 x 2/(N_REAL-1)/(2 n_valid)) (ratio of two sums of independent sample variances;
    a ratio of sums, not a mean of ratios, which E[1/v] biases by +2/(N_REAL-1)); 2/N for the
    delta method's next order, which differs between F = 1 and 2."""
    v1 = _noise_run(pyramids(24, read_noise_e=0.0), flat_images, 1).var(axis=1, ddof=1)
    v2 = _noise_run(pyramids(24, read_noise_e=0.0, excess_noise_factor=2.0),
                    flat_images, 2).var(axis=1, ddof=1)
    sigma = 2 * math.sqrt(2 * 2 / (N_REAL - 1) / v1.size)
    n_min = PHOTONS * flat_images.sum(axis=0).min()
    assert v2.sum() / v1.sum() == pytest.approx(2.0, abs=4 * sigma + 2 / n_min)


# -- 5. the batched computation against the 2-D optics -----------------------------------------
def _shifted_mask_images(pyr, opd_samples, periodic):
    """Binned images from the plain 2-D formula sum_k w_k |IFFT2(FFT2(E) M(f + d_k))|^2
    (complex128), M the pyramid's phase exp(i 2 pi Delta/N (|f_x| + |f_y|)), with f + d_k
    taken as is (the shifted mask) or wrapped into the periodic focal plane (which for an
    integer d_k is exactly the textbook's tilted pupil). Images: positive focal frequencies
    to the image centred at N/4, negative at 3N/4; order (+x+y), (+x-y), (-x+y), (-x-y)."""
    N, P, b = pyr.N, pyr.P, pyr.cfg.pupil_sampling
    field = np.zeros(N * N, dtype=complex)
    field[pyr.pupil_index] = np.exp(1j * pyr.wavenumber * opd_samples)
    focal = np.fft.fft2(field.reshape(N, N))
    f = np.fft.fftfreq(N) * N
    a = 2 * np.pi * pyr.delta / N
    wrap = (lambda v: (v + N / 2) % N - N / 2) if periodic else (lambda v: v)
    total = np.zeros((N, N))
    for (dx, dy), w in zip(pyr.offsets, pyr.weights, strict=True):
        mask = np.exp(1j * a * np.abs(wrap(f[:, None] + dy))) * np.exp(
            1j * a * np.abs(wrap(f[None, :] + dx)))
        total += w * np.abs(np.fft.ifft2(focal * mask)) ** 2
    total /= pyr.n_illuminated
    start = {+1: N // 4 - P // 2, -1: 3 * N // 4 - P // 2}
    vx, vy = pyr.valid[:, 0], pyr.valid[:, 1]
    out = []
    for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        img = total[start[sy] : start[sy] + P, start[sx] : start[sx] + P]
        out.append(img.reshape(P // b, b, P // b, b).sum(axis=(1, 3))[vy, vx])
    return np.array(out)


def _test_opd(grid, modes):
    rng = np.random.default_rng(5)
    return np.column_stack([v for v, _ in modes.values()]) @ rng.normal(0, 30, len(modes))


def test_batched_optics_equal_the_shifted_mask_formula(grid, pyramids, modes):
    """The separable, threaded, row-restricted computation is the plain 2-D formula with the
    shifted masks, for a non-integer circle (24 points): float32 rounding only (FFT
    relative error ~1e-7 log2 N; 1e-4 of the peak)."""
    pyr = pyramids(24)
    o = pyr.pupil_opd(_test_opd(grid, modes))
    ref = _shifted_mask_images(pyr, o, periodic=False)
    assert np.abs(pyr.images(o) - ref).max() < 1e-4 * ref.max()


def test_fast_equals_textbook_with_integer_offsets(grid, pyramids, modes):
    """Integer offsets (10 focal samples = 4.2 lambda/D on the axes) and no offset.

    The textbook loop is exactly the periodic-mask formula (1e-6 of the peak, float64), and
    with no offset the fast path equals the textbook to float32 rounding (1e-4 of the
    peak). With offsets d the two differ only by the mask beyond the focal plane's edge:
    the shifted mask |f + d| vs the wrapped one on the |d| columns/rows next to +-N/2
    (40 lambda/D). That strip holds eps ~ 3e-4 of the light (the pixelated pupil's straight
    edges diffract along the axes, a 1/f^2 tail); re-routed coherently it changes a binned
    pixel by ~2 sqrt(eps) ~ 3 % of the peak at most, and by 0.7 % in practice: so the
    fast/textbook difference is bounded by 2 sqrt(eps) x peak (not by the 1e-3 one might
    expect), while the fast path matches the unwrapped formula (previous test).
    """
    off = np.array([[10.0, 0.0], [0.0, 10.0], [-10.0, 0.0], [0.0, -10.0]])
    pyr = pyramids(24, offsets=off)
    o = pyr.pupil_opd(_test_opd(grid, modes))
    tb = pyr.intensity_textbook(o)
    np.testing.assert_allclose(tb, _shifted_mask_images(pyr, o, periodic=True),
                               rtol=0, atol=1e-6 * tb.max())
    # eps: the light in the strip where the wrapped and shifted masks differ
    N = pyr.N
    field = np.zeros(N * N, dtype=complex)
    field[pyr.pupil_index] = np.exp(1j * pyr.wavenumber * o)
    power = np.abs(np.fft.fft2(field.reshape(N, N))) ** 2
    power /= power.sum()
    f = np.fft.fftfreq(N) * N
    eps = max(power[:, np.abs(f + dx) > N / 2 - 0.5].sum() if dx else
              power[np.abs(f + dy) > N / 2 - 0.5, :].sum() for dx, dy in off)
    assert 0 < eps < 1e-3
    assert np.abs(pyr.images(o) - tb).max() < 2 * math.sqrt(eps) * tb.max()
    centred = pyramids(24, offsets=np.zeros((1, 2)))
    tb0 = centred.intensity_textbook(o)
    assert np.abs(centred.images(o) - tb0).max() < 1e-4 * tb0.max()


def _push_pull_textbook(pyr, opd_modes):
    out = []
    for v in opd_modes.T:
        o = pyr.pupil_opd(PUSH_NM * v)
        out.append((pyr.slopes(pyr.intensity_textbook(o)) - pyr.slopes(pyr.intensity_textbook(-o)))
                   / (2 * PUSH_NM))
    return np.column_stack(out)


@pytest.mark.parametrize("points", [80, DEFAULT_POINTS])
def test_fast_matches_textbook_on_the_modulation_circle(pyramids, modes, points):
    """Non-integer offsets: the fast path shifts the mask on the 2.4-per-lambda/D focal grid,
    the textbook shifts the PSF; both discretise the same optics and the per-point
    differences (large for the few points whose PSF straddles an edge) average out over a
    well-sampled circle. Push-pull interaction-matrix columns (tip, focus, 1-cycle cosine)
    within 5 %, the accuracy the module claims against a finer reference (1-5 %).
    With 24 points the few edge-straddling points carry the tilt signal: 55 % on tip, one
    more reason the default is not 24."""
    pyr = pyramids(points)
    mat = np.column_stack([modes[n][0] for n in ("tip", "focus", "cos1x")])
    fast, tb = push_pull(pyr, mat), _push_pull_textbook(pyr, mat)
    err = np.linalg.norm(fast - tb, axis=0) / np.linalg.norm(tb, axis=0)
    assert np.all(err < 0.05), err


def test_textbook_reference_slopes_vanish(grid, pyramids):
    """A flat wavefront on a centro- and mirror-symmetric pupil with a symmetric modulation:
    the quadrant spectrum is real (up to the pupil-centre shift), so each pupil image is
    centrosymmetric, I_a(r) = I_a(-r); the modulation's point symmetry gives
    I_a(r) = I_d(-r), hence I_a = I_d, I_b = I_c and s_x = s_y = 0 exactly. The textbook
    loop (float64) honours it."""
    pyr = pyramids(24)
    s = pyr.slopes(pyr.intensity_textbook(pyr.pupil_opd(np.zeros(grid.n_points))))
    assert np.abs(s).max() < 1e-9


def test_fast_reference_slopes_keep_the_mirror_symmetry_and_are_small(grid, pyramids):
    """The same symmetry for the fast path. Shifting the pyramid by a non-integer offset on
    the 2.4-per-lambda/D focal grid is not exactly shifting the PSF (the kinks of the mask
    fall between samples), so a flat wavefront's slopes are not exactly 0: they keep the
    mirror antisymmetry s_x(x) = -s_x(-x) (float32: 1e-5) and stay small (measured RMS
    0.015 at 96 points; bound 0.03, 2x), and are subtracted as S_ref in the loop. With
    integer offsets the fast path meets the textbook's zero to 2e-7."""
    pyr = pyramids(DEFAULT_POINTS)
    s = pyr.measure(np.zeros(grid.n_points))
    nv = grid.valid_pixels.shape[0]
    idx = {tuple(v): k for k, v in enumerate(grid.valid_pixels)}
    mirror = np.array([idx[(N_PIX - 1 - i, j)] for i, j in grid.valid_pixels])
    assert np.abs(s[:nv] + s[:nv][mirror]).max() < 1e-5
    assert np.sqrt(np.mean(s**2)) < 0.03
    r = 5 * pyr.samples_per_lod
    square = np.array([[r, 0.0], [0.0, r], [-r, 0.0], [0.0, -r]])
    integer = pyramids(4, offsets=np.round(square))
    assert np.abs(integer.measure(np.zeros(grid.n_points))).max() < 1e-5


# -- 6. flux ----------------------------------------------------------------------------------
def test_flux_is_conserved_and_split_equally(flat_images):
    """Images are fractions of the pupil flux: the valid pixels collect at most all of it
    and more than 90 % (the rest is diffracted by the pyramid's edges and the pupil's edges
    outside the valid pixels); a flat wavefront splits it equally between the four pupils
    by symmetry (float32 sums: 1e-5)."""
    total = flat_images.sum()
    assert 0.9 < total <= 1.0
    np.testing.assert_allclose(flat_images.sum(axis=1), total / 4, rtol=1e-5)


# -- 7. modulation sampling adequacy ----------------------------------------------------------
@pytest.mark.parametrize("coarse", [80, DEFAULT_POINTS])
def test_interaction_matrix_converged_in_modulation_points(grid, pyramids, modes, coarse):
    """M vs 2M points agree within 5 % on every low-order interaction-matrix column when the
    staircase step R sin(pi/M) is small against the modes' frequencies (~0.5-3 lambda/D):
    M = 80 (0.2 lambda/D) vs 160 (measured: <= 2 %), and the default."""
    mat = np.column_stack([v for v, _ in modes.values()])
    a, b = push_pull(pyramids(coarse), mat), push_pull(pyramids(2 * coarse), mat)
    err = np.linalg.norm(a - b, axis=0) / np.linalg.norm(b, axis=0)
    assert np.all(err < 0.05), dict(zip(modes, np.round(err, 3), strict=True))


def test_the_papers_24_points_are_not_converged(pyramids, modes):
    """Why the default is not 24 (the number the paper's authors used): 24 vs 48 points
    differ by more than 20 % on tip/tilt (measured 45 %), far beyond the 5 % of the default."""
    mat = np.column_stack([modes[n][0] for n in ("tip", "tilt")])
    a, b = push_pull(pyramids(24), mat), push_pull(pyramids(48), mat)
    err = np.linalg.norm(a - b, axis=0) / np.linalg.norm(b, axis=0)
    assert np.all(err > 0.2), err
