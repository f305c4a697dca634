"""Predictors in the closed loop, on the paper's bench turbulence (single layer, r0 16 cm,
15 m/s, bright star, 1.7-frame delay).

Default runs use a small system (20 pixels, 11 x 11 actuators, 100 controlled modes) so the
whole file takes seconds; the ``slow`` versions run the Keck system (300 modes, order 10,
60000 training frames, the paper's numbers). Comparisons between settings are paired: the
same atmosphere seed for both, several seeds, and the difference must exceed its spread.
"""

from __future__ import annotations

import numpy as np
import pytest

from aoctl.control.config import EOFConfig, IntegratorConfig, RLMMSEConfig
from aoctl.plan import PlanError
from aoctl.plan.schema import Dataset
from aoctl.runner import history_frames, make_controller
from aoctl.sim.atmosphere import Atmosphere
from aoctl.sim.config import AtmosphereConfig, DMConfig, Layer, SystemConfig, WFSConfig
from aoctl.sim.loop import ClosedLoop, Recording, Segment
from aoctl.sim.system import build_system

BENCH = AtmosphereConfig(r0_m=0.16, L0_m=30, layers=[
    Layer(cn2_fraction=1, wind_speed_ms=15, wind_direction_deg=0)])


@pytest.fixture(scope="module")
def small():
    return build_system(SystemConfig(wfs=WFSConfig(pixels_across=20),
                                     dm=DMConfig(actuators_across=11)), 30.0)


def run(sysm, seed, segments_of, n_frames_history, record=0):
    """Run integrator-first schedules; ``segments_of(integ)`` returns the Segment list."""
    rng = np.random.default_rng(seed)
    atm = Atmosphere(BENCH, sysm.grid.xy, sysm.grid.pitch, sysm.functionals.astype("float32"),
                     1000.0, rng)
    modes = min(300, sysm.n_modes_max - 9)
    integ = make_controller(IntegratorConfig(modes=modes), sysm)
    loop = ClosedLoop(sysm, atm, 5.0, rng, Recording(record, 0), history_frames=n_frames_history)
    loop.settle(integ, 500)
    segs = segments_of(integ)
    blocks = list(loop.run(segs))
    rms = np.concatenate([b.series["wfs_rms_nm"] for b in blocks])
    cmds = np.concatenate([b.commands for b in blocks]) if record else None
    return rms, cmds, segs


def integrator_then(sysm, seed, cfg, train=20000, pred=4000, drop=50):
    """Median WFS RMS of the integrator (last ``pred`` frames before) and of the predictor."""
    def segs(integ):
        ctrl = make_controller(cfg, sysm, train)
        return [Segment(0, train, integ), Segment(train, train + pred, ctrl, drop)]

    rms, _, segs_ = run(sysm, seed, segs, train + 64)
    return (np.median(rms[max(0, train - pred) : train]), np.median(rms[train + drop :]),
            segs_[1].controller,
            rms[train + drop :])


def test_eof_lowers_the_median_wfs_residual(small):
    cfg = EOFConfig(modes=100, order=5, lag=2)
    med_int, med_pred, ctrl, _ = integrator_then(small, 0, cfg)
    assert ctrl.n_train_ == 20000 - 5 - 2 + 1
    assert med_int / med_pred > 1.5, (med_int, med_pred)


def test_rlmmse_trains_in_the_background_then_lowers_the_residual(small):
    cfg = RLMMSEConfig(modes=100, order=3, lag=2, warmup_frames=2000, block=128,
                       forgetting=1.0, alpha=1e5, prior="persistence")
    med_int, _, ctrl, rms = integrator_then(small, 1, cfg, train=3000, pred=8000)
    assert ctrl.n_train_ >= 8000 - 128 and ctrl.estimator_.frames == ctrl.n_train_
    after = np.median(rms[4000:])  # well after the warm-up
    assert med_int / after > 1.3, (med_int, after)


def _lag_pair(sysm, seeds, **kw):
    out = []
    for seed in seeds:
        m1 = integrator_then(sysm, seed, EOFConfig(lag=1, **kw))[1]
        m2 = integrator_then(sysm, seed, EOFConfig(lag=2, **kw))[1]
        out.append((m1, m2))
    return np.array(out)


def test_lag2_beats_lag1_for_the_17_frame_delay(small):
    """Paired over seeds: lag 2 has the lower median every time, beyond the spread."""
    res = _lag_pair(small, [0, 1, 2], modes=100, order=5)
    diff = res[:, 0] - res[:, 1]
    assert np.all(diff > 0), res
    assert diff.mean() > 3 * diff.std(ddof=1) / np.sqrt(len(diff)), res


@pytest.mark.slow
def test_keck_lag2_beats_lag1_and_the_integrator():
    """Keck system, 300 modes, order 10, 60000 training frames (the paper's EOF)."""
    sysm = build_system(SystemConfig(), 30.0)
    meds = []
    for seed in range(3):
        row = []
        for lag in (1, 2):
            cfg = EOFConfig(modes=300, order=10, lag=lag)
            mi, mp, _, _ = integrator_then(sysm, seed, cfg, train=60000, pred=10000)
            row += [mi, mp]
        meds.append(row)
    meds = np.array(meds)  # seed x (int, lag1, int, lag2)
    assert np.all(meds[:, 0] / meds[:, 3] > 1.5), meds
    diff = meds[:, 1] - meds[:, 3]
    assert np.all(diff > 0) and diff.mean() > 3 * diff.std(ddof=1) / np.sqrt(3), meds


@pytest.mark.parametrize(("law", "n_pred"), [
    ("semi_open_loop", 20000), ("closed_loop", 20000),
    pytest.param("semi_open_loop", 300000, marks=pytest.mark.slow),
    pytest.param("closed_loop", 300000, marks=pytest.mark.slow),
])
def test_predictive_loop_stays_stable(small, law, n_pred):
    cfg = EOFConfig(modes=100, order=5, lag=2, law=law, gain=0.5 if law == "closed_loop" else 0.2)
    med_int, med_pred, _, rms = integrator_then(small, 4, cfg, pred=n_pred)
    quarters = np.array_split(rms, 4)
    meds = [np.median(q) for q in quarters]
    assert max(meds) < 1.3 * min(meds), meds  # no drift
    assert rms.max() < 5 * med_int
    assert med_pred < med_int


def test_switch_keeps_the_dm_continuous(small):
    """The first predictor commands continue the integrator's: no jump at the switch."""
    cfg = EOFConfig(modes=100, order=5, lag=2)

    def segs(integ):
        return [Segment(0, 10000, integ), Segment(10000, 10200, make_controller(cfg, small, 10000))]

    _, cmds, _ = run(small, 2, segs, 10064, record=1)
    step = np.linalg.norm(np.diff(cmds, axis=0), axis=1)  # actuator commands, frame to frame
    typical = np.percentile(step[9000:9999], 99)
    assert step[9999] < 3 * typical, (step[9999], typical)  # frame 10000 vs 9999
    assert np.linalg.norm(cmds[10000]) > 0.8 * np.linalg.norm(cmds[9999])


def test_train_only_segment_then_prediction(small):
    """apply: false trains without applying (the integrator keeps control); the next trains
    on it."""
    quiet = EOFConfig(modes=100, order=5, lag=2, apply=False, background_gain=0.4)
    live = EOFConfig(modes=100, order=5, lag=2)

    def segs(integ):
        return [Segment(0, 2000, integ),
                Segment(2000, 22000, make_controller(quiet, small, 2000)),
                Segment(22000, 25000, make_controller(live, small, 20000), drop_frames=50)]

    rms, _, segs_ = run(small, 3, segs, 20064)
    q = segs_[1].controller
    assert q.filter_ is not None and not q.predicting  # trained on the first 2000, unused
    assert np.median(rms[18000:22000]) / np.median(rms[1000:2000]) == pytest.approx(1, abs=0.15)
    assert np.median(rms[18000:22000]) / np.median(rms[22050:]) > 1.5
    assert segs_[2].controller.n_train_ == 20000 - 6


def test_plan_configs_validate_and_size_the_history():
    ds = Dataset.model_validate({
        "name": "d", "duration_frames": 30000,
        "controllers": {"integrator": {}, "eof": {"kind": "eof", "order": 10, "lag": 2},
                        "rl": {"kind": "rlmmse", "train": "last_frames", "train_frames": 5000}},
        "schedule": [{"at": 0.0, "controller": "integrator"},
                     {"at": 0.5, "controller": "eof", "drop_frames": 50},
                     {"at": 0.75, "controller": "rl"}]})
    assert history_frames(ds, 1000.0) == 15000 + 10 + 2 + 2
    with pytest.raises(ValueError, match="train_frames"):
        EOFConfig(train="last_frames")
    for bad in ({"lag": 0}, {"m": 1.5}, {"alpha": -1.0}, {"order": 0}, {"speed": 1}):
        with pytest.raises(ValueError):
            EOFConfig(**bad)
    with pytest.raises(ValueError):
        RLMMSEConfig(forgetting=0.5)
    with pytest.raises(ValueError):
        RLMMSEConfig(alpha=0.0)


def test_eof_first_in_a_schedule_is_a_plan_error(small):
    from aoctl.plan.schema import Plan
    from aoctl.runner import check_against_system

    plan = Plan.model_validate({
        "name": "p", "atmosphere": BENCH.model_dump(), "target": {"h_mag": 5.0},
        "datasets": [{"name": "d", "duration_frames": 100,
                      "controllers": {"eof": {"kind": "eof", "modes": 50}},
                      "schedule": [{"at": 0.0, "controller": "eof"}]}]})
    with pytest.raises(PlanError, match="previous"):
        check_against_system(plan, small)
