"""The diffractive pyramid inside the simulator: calibration, the per-frame loop path,
optical-gain telemetry and the plan switch ``wfs.model``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from aoctl.control.config import IntegratorConfig
from aoctl.control.integrator import LeakyIntegrator
from aoctl.plan import load_plan
from aoctl.sim.atmosphere import Atmosphere
from aoctl.sim.config import AtmosphereConfig, Layer, SystemConfig, WFSConfig
from aoctl.sim.loop import ClosedLoop, Recording, Segment
from aoctl.sim.system import build_system

ROOT = Path(__file__).resolve().parents[1]
PLAN = ROOT / "experiments" / "smoke" / "smoke-pyramid.yaml"


@pytest.fixture(scope="module")
def plan():
    return load_plan(PLAN).plan


@pytest.fixture(scope="module")
def pyr_system(plan):
    return build_system(plan.system, plan.atmosphere.L0_m)


def _atmosphere(system, cfg, seed):
    return Atmosphere(cfg, system.grid.xy, system.grid.pitch,
                      system.functionals.astype(np.float32), 1000.0,
                      np.random.default_rng(seed))


def _integrator(system, gain=0.4, modes=300):
    """The paper's nominal integrator (keck_nominal): g 0.4, leak 0.99, LO 1 / HO 0.4, CoF 5."""
    g = system.modal_gains(modes, gain, 1.0, 0.4, 5.0)
    return LeakyIntegrator(IntegratorConfig(gain=gain, modes=modes), g, system.n_modes_max)


def test_calibration_is_push_pull_with_reference_slopes(pyr_system):
    sysm = pyr_system
    assert not sysm.linear_sensor
    n_valid = sysm.grid.valid_pixels.shape[0]
    assert sysm.interaction.shape == (2 * n_valid, sysm.n_modes_max)
    # S_ref is the flat-wavefront measurement; the command matrix inverts D on its range
    flat = sysm.wfs.measure(np.zeros(sysm.grid.n_points))
    np.testing.assert_allclose(sysm.reference_slopes, flat, atol=1e-7)
    eye = sysm.command @ sysm.interaction
    np.testing.assert_allclose(eye, np.eye(sysm.n_modes_max), atol=1e-6)
    cm300 = sysm.command_matrix(300)
    np.testing.assert_allclose(cm300 @ sysm.interaction[:, :300], np.eye(300), atol=1e-6)
    # only the true coefficients are streamed: the measurement is made frame by frame
    assert sysm.functionals.shape == (sysm.n_modes_max, sysm.grid.n_points)


def test_every_frame_phase_equals_the_exact_phase():
    """The block of phases at every frame is the same Lanczos interpolation as
    ``LayerStream.phase(u, exact=True)`` (float32 rounding of the block)."""
    sysm = build_system(SystemConfig(), 30.0)  # the grid and modes only matter here
    cfg = AtmosphereConfig(r0_m=0.16, layers=[
        Layer(cn2_fraction=0.7, wind_speed_ms=12.0, wind_direction_deg=30.0),
        Layer(cn2_fraction=0.3, wind_speed_ms=7.0, wind_direction_deg=-70.0)])
    want = np.array([0, 17, 123, 299])
    a = _atmosphere(sysm, cfg, 5)
    b = _atmosphere(sysm, cfg, 5)
    for _ in range(2):  # across a block boundary too
        ol, phases = a.next_block(300, want, every_frame=True)
        _, exact = b.next_block(300, want, exact=np.ones(want.size, bool))
        scale = np.abs(ol.phase).max()
        for f in want:
            np.testing.assert_allclose(ol.phase[:, f], exact[f], atol=2e-6 * scale)
            np.testing.assert_allclose(phases[f], exact[f], atol=2e-6 * scale)


def test_closed_loop_converges_on_kaon303_with_the_paper_integrator(pyr_system, plan):
    """KAON 303 (seeing 0.6", seven layers) measured by the diffractive pyramid at H = 8:
    the nominal integrator closes and holds the loop. Open-loop DM-space RMS is ~1.4 um
    here; a closed loop leaves a servo-lag + noise + aliasing residual of ~100 nm, so 0.15
    of open loop is a loose bound that any unstable or badly calibrated loop fails; the
    second half may not drift above the first by more than the seeing's own variation."""
    sysm = pyr_system
    rng = np.random.default_rng(11)
    loop = ClosedLoop(sysm, _atmosphere(sysm, plan.atmosphere, 3), 8.0, rng,
                      Recording(command_every=0))
    ctrl = _integrator(sysm)
    loop.settle(ctrl, 300)
    blocks = list(loop.run([Segment(0, 600, ctrl)], block_frames=300))
    true = np.concatenate([b.series["true_rms_dm_nm"] for b in blocks])
    atm = _atmosphere(sysm, plan.atmosphere, 3)
    ol, _ = atm.next_block(600)
    open_loop = np.sqrt(np.sum(ol.values.astype(float) ** 2, axis=0))
    assert np.median(true) < 0.15 * np.median(open_loop)
    assert np.median(true[300:]) < 1.3 * np.median(true[:300])
    assert np.all(np.isfinite(true))


def test_optical_gains_are_probed_recorded_and_compensated(pyr_system, plan):
    """Probes at the configured frames, g of the probed modes in (0, 1.1] under a closed-loop
    residual, and compensation multiplies the measurement by 1/g."""
    sysm = pyr_system
    og = sysm.cfg.wfs.optical_gains
    assert og.every == 200 and og.compensate  # the smoke plan's settings
    loop = ClosedLoop(sysm, _atmosphere(sysm, plan.atmosphere, 4), 8.0,
                      np.random.default_rng(2), Recording(command_every=0))
    ctrl = _integrator(sysm)
    loop.settle(ctrl, 200)
    blocks = list(loop.run([Segment(0, 400, ctrl)], block_frames=400))
    blk = blocks[0]
    assert blk.gain_frame.tolist() == [0, 200]
    assert blk.optical_gains.shape == (2, blk.gain_modes.shape[1])
    assert blk.gain_modes[0, 0] == 0 and blk.gain_modes[0, -1] == 299
    assert np.all(blk.optical_gains > 0.3) and np.all(blk.optical_gains < 1.1)
    # a closed-loop residual of ~100 nm lowers the mean gain below the flat-wavefront 1
    assert np.mean(blk.optical_gains) < 0.99
    probe = loop._probes[300]
    inv = probe.compensation()
    mean = np.mean(np.stack(list(probe._history)), axis=0)
    np.testing.assert_allclose(inv[probe.modes], 1.0 / mean, rtol=1e-6)


def test_optical_gain_settings_need_the_diffractive_sensor():
    with pytest.raises(ValidationError, match="model: pyramid"):
        WFSConfig(model="linear", optical_gains={"every": 100})
    with pytest.raises(ValidationError, match="aliasing"):
        WFSConfig(model="pyramid", aliasing=False)
    with pytest.raises(ValidationError):
        WFSConfig(model="pyramid", modulation_points=2)


def test_a_plan_selects_the_sensor_by_override():
    loaded = load_plan(ROOT / "experiments" / "bench-integrator.yaml",
                       ["system.wfs.model=pyramid", "system.wfs.modulation_points=16"])
    assert loaded.plan.system.wfs.model == "pyramid"
    assert loaded.plan.system.wfs.modulation_points == 16


def test_pyramid_rejects_bad_modulation_weights_and_odd_sampling():
    """Weights must be finite, non-negative and not all zero (a negative one made every
    image NaN); a failed construction leaves nothing to clean up."""
    from aoctl.sim.grid import make_grid
    from aoctl.sim.pyramid import DiffractivePyramid

    grid = make_grid(10.0, 20, 1, 0.0)
    cfg = WFSConfig(model="pyramid", pixels_across=20, modulation_lod=2.5)
    offsets = np.array([[3.0, 1.0], [-3.0, -1.0], [1.0, 3.0]])
    for weights in ([0.6, 0.6, -0.2], [0.0, 0.0, 0.0], [1.0, np.nan, 1.0], [1.0, 1.0]):
        with pytest.raises(ValueError, match="weights"):
            DiffractivePyramid(grid, cfg, 1000.0, offsets=offsets, weights=np.array(weights))
    with pytest.raises(ValueError, match="even"):
        DiffractivePyramid(make_grid(10.0, 21, 1, 0.0),
                           WFSConfig(model="pyramid", pixels_across=21, pupil_sampling=1), 1000.0)


def test_images_do_not_depend_on_the_thread_count():
    """The points are always summed in the same two shares: one thread or two give the
    same bits (runs are reproducible across machines with different core counts)."""
    from aoctl.sim.grid import make_grid
    from aoctl.sim.pyramid import DiffractivePyramid

    grid = make_grid(10.0, 20, 1, 0.0)
    cfg = WFSConfig(model="pyramid", pixels_across=20, modulation_lod=2.5)
    one = DiffractivePyramid(grid, cfg, 1000.0, threads=1)
    two = DiffractivePyramid(grid, cfg, 1000.0, threads=2)
    opd = np.random.default_rng(1).standard_normal(one.n_illuminated) * 80.0
    np.testing.assert_array_equal(one.images(opd), two.images(opd))
    one.close()
    two.close()
