"""The science session: exposure schedule, lifecycle with the loop's hooks, ratios, figures."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from aoctl.plan.schema import ScienceConfig
from aoctl.science import ScienceSession, contrast_rows, exposure_problems, plan_exposures
from aoctl.science.figures import plot_contrast_curves, plot_contrast_gain
from aoctl.science.optics import static_opd
from aoctl.science.session import default_every_frames
from aoctl.sim.config import SystemConfig
from aoctl.sim.grid import make_grid


@pytest.fixture(scope="module")
def system():
    """What the session reads of an AOSystem (no KL basis needed)."""
    cfg = SystemConfig()
    grid = make_grid(cfg.diameter_m, 40, 1, cfg.obscuration, cfg.pupil)
    return SimpleNamespace(cfg=cfg, grid=grid, area_m2=grid.n_pupil * grid.pitch**2,
                           unresolved_variance_nm2=lambda r0: 55.5**2 * (0.16 / r0) ** (5 / 3))


def test_exposures_follow_the_schedule_and_drop_contaminated_ones():
    segs = [(0, 1000, 0, "int"), (1000, 2000, 150, "pred")]
    exp = plan_exposures(segs, frames_per_coadd=100, coadds=3)
    assert [(e.start, e.kept, e.segment) for e in exp] == [
        (0, True, 0), (300, True, 0), (600, True, 0), (900, False, None),
        (1200, True, 1), (1500, True, 1)]  # [1800, 2100) would run past the dataset
    assert exp[3].reason == "spans a controller switch"
    exp = plan_exposures([(0, 1000, 0, "a"), (1000, 2000, 250, "b")], 100, 2)
    assert [e.reason for e in exp if not e.kept] == ["overlaps the segment's dropped frames"] * 2
    seg = plan_exposures(segs, 100, 3, align="segment")
    assert [(e.start, e.segment) for e in seg] == [(0, 0), (300, 0), (600, 0), (1150, 1),
                                                   (1450, 1)]


def test_default_sampling_resolves_wind_speckles():
    """k = floor(f D / (2 v s_max)): 25 frames at 1 kHz, 10 m, 20 m/s, 10 lambda/D."""
    assert default_every_frames(1000.0, 10.0, 20.0, 10.0) == 25
    assert default_every_frames(1000.0, 10.0, 100.0, 10.0) == 5


def test_disabled_session_costs_nothing(system):
    s = ScienceSession(ScienceConfig(), system, [(0, 100, 0, "a")], 1000.0,
                       np.random.default_rng(0))
    assert s.loop_hooks() == {}
    s.add_frame(0, np.zeros(system.grid.n_points))
    assert s.results() is None and s.pop_images() == []


def _feed(session, system, n_frames, amplitude_of, rng):
    """Drive the session like the loop does: every k frames a residual map."""
    k = session.loop_hooks()["opd_every"]
    base = static_opd(system.grid.xy, system.grid.pitch, 1.0, 2.0, rng)
    for f in range(0, n_frames, k):
        phase = rng.uniform(0, 2 * math.pi)
        opd = amplitude_of(f) * (base * math.cos(phase)
                                 + np.roll(base, 37) * math.sin(phase))
        session.add_frame(f, opd)


def test_session_lifecycle_images_strehl_and_ratios(system, tmp_path, rng):
    cfg = ScienceConfig(enabled=True, band="K", exposure_s=0.05, coadds=2, every_frames=10)
    segs = [(0, 1000, 0, "integrator"), (1000, 2000, 100, "predictor")]
    s = ScienceSession(cfg, system, segs, 1000.0, rng, r0_m=0.16)
    assert s.loop_hooks()["opd_sink"] == s.add_frame
    _feed(s, system, 300, lambda f: 1.0, rng)  # a settling phase, then the frame count restarts
    _feed(s, system, 2000, lambda f: 120.0 if f < 1000 else 40.0, rng)
    images = s.pop_images()
    assert len(images) == 19  # 20 exposures of 100 frames, one spans the dropped frames
    frame, img, info = images[0]
    assert frame == 99 and img.dtype == np.float32 and img.shape == (67, 67)
    assert info["n_images"] == 10
    res = s.results()
    assert [e.kept for e in res.exposures].count(False) == 1
    a, b = res.segment(0), res.segment(1)
    assert a["n_exposures"] == 10 and b["n_exposures"] == 9
    sigma2 = lambda rms: (2 * math.pi * rms / 2200.0) ** 2  # noqa: E731
    # no extra factor: the screens' point samples already carry the power beyond the grid
    assert res.unresolved_factor == 1.0
    assert a["strehl_median"] == pytest.approx(math.exp(-sigma2(120.0)), abs=0.03)
    assert b["strehl_median"] == pytest.approx(math.exp(-sigma2(40.0)), abs=0.03)
    rows = contrast_rows(res, [(0, 1)], np.random.default_rng(1), n_boot=200)
    row = rows[0]
    assert row["contrast_ratio_3lod"] > 2  # 3x less aberration: a much deeper halo
    for r in (3, 4, 5, 6):
        lo, hi = row[f"contrast_ratio_{r}lod_ci"]
        assert lo <= row[f"contrast_ratio_{r}lod"] <= hi
    json.dumps(res.to_dict())
    json.dumps(rows)
    assert plot_contrast_curves(res, tmp_path / "c.png").stat().st_size > 0
    assert plot_contrast_gain(res, [(0, 1)], tmp_path / "g.png", np.random.default_rng(2),
                              n_boot=100).stat().st_size > 0


def test_photon_sky_and_read_noise_are_unbiased_and_add_noise(system, rng):
    segs = [(0, 600, 0, "a")]
    common = dict(enabled=True, band="Lp", exposure_s=0.1, coadds=2, every_frames=20)
    clean = ScienceSession(ScienceConfig(**common), system, segs, 1000.0,
                           np.random.default_rng(3), h_mag=6.1)
    noisy = ScienceSession(ScienceConfig(**common, photon_noise=True, sky_background=True,
                                         read_noise=True), system, segs, 1000.0,
                           np.random.default_rng(3), h_mag=6.1)
    opd = static_opd(system.grid.xy, system.grid.pitch, 60.0, 2.0, rng)
    for f in range(0, 600, 20):
        clean.add_frame(f, opd)
        noisy.add_frame(f, opd)
    c, n = clean.results(), noisy.results()
    assert noisy.sky_e_s > 1e3  # L': NIRC2's high thermal background [e-/s per pixel]
    diff = np.array([x.image - y.image for x, y in zip(n.exposures, c.exposures, strict=True)])
    assert abs(diff.mean()) < 5 * diff.std() / np.sqrt(diff.size)  # sky subtracted, unbiased
    # the noise floor: photon noise of sky + halo and read noise through the FWHM apertures
    t = noisy.t_coadd * noisy.coadds
    scale = noisy._e_scale * t  # e- per contrast unit per pixel
    clean_img = np.mean([e.image for e in c.exposures], axis=0)
    var_px = (noisy.sky_e_s * t + clean_img * scale + noisy.coadds * noisy.read_noise_px**2)
    rings = noisy.rings
    w2 = rings.W.power(2) @ var_px.ravel()  # variance of each aperture sum [e-^2]
    floor = np.sqrt(np.bincount(rings.ring, w2) / rings.n_apertures) / scale / noisy.psf_flux
    expected = np.sqrt(c.segment(0)["median_noise"] ** 2 + floor**2)
    far = rings.separations_lod >= 6
    ratio = n.segment(0)["median_noise"][far] / expected[far]
    assert np.median(ratio) == pytest.approx(1.0, abs=0.2)
    assert np.all(n.segment(0)["median_noise"][far] > 2 * c.segment(0)["median_noise"][far])


def test_exposure_problems_flag_segments_without_a_complete_exposure():
    plan = SimpleNamespace(
        science=ScienceConfig(enabled=True, exposure_s=0.3, coadds=10, every_frames=400),
        system=SimpleNamespace(frame_rate_hz=1000.0),
        datasets=[SimpleNamespace(
            segment_bounds=lambda rate: [(0, 4000), (4000, 6000)],
            schedule=[SimpleNamespace(drop_frames=0, label="int", controller="i"),
                      SimpleNamespace(drop_frames=50, label="pred", controller="p")],
            comparisons=lambda: [(0, 1)])])
    problems = exposure_problems(plan)
    assert problems[0][0] == ("science", "every_frames")
    assert problems[1][0] == ("datasets", 0, "schedule", 1)
