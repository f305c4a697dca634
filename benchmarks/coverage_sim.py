"""Simulate the per-frame RMS series of the coverage study (docs/statistics.md).

The AO system is built once; every seed then runs the bench plan's datasets exactly as
``aoctl run`` does (same seed derivation, settling, controllers, drop frames), with the
lengths of the study. Only the per-frame WFS RMS series (every-mode and Keck-style CM
weighted) are kept, in an ``.npz`` cache that the analysis (``interval_coverage.py``) reads.

Cases (each 120 s of simulated time, so that the 1 s, 5 s and 60 s comparisons are the
frames just before and just after the half-way point of one realisation):

* ``null``: dataset ``g04`` of experiments/bench-integrator.yaml (g = 0.4 in both halves);
* ``null_seeing``: the same with the July 27 night's seeing log (0.55"-0.62"-0.58",
  experiments/keck-2021-07-27-night.yaml), starting at a night time drawn per seed, on
  other seeds (300...) than ``null`` (100...) so that the two cases are independent;
* ``switch``: dataset ``g04-to-g03`` (g = 0.4 then 0.3, 50 frames dropped);
* ``long_g04`` / ``long_g03``: long single-controller runs whose medians give the true
  ratio of the switch.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from aoctl.plan import load_plan
from aoctl.runner import SETTLE_FRAMES, history_frames, make_controller
from aoctl.sim.atmosphere import Atmosphere
from aoctl.sim.loop import ClosedLoop, Recording, Segment
from aoctl.sim.system import build_system

ROOT = Path(__file__).resolve().parents[1]
PLAN = ROOT / "experiments" / "bench-integrator.yaml"
SEEING_LOG = "[[0,0.55],[2700,0.62],[5400,0.58]]"  # keck-2021-07-27-night.yaml
SERIES = ("wfs_rms_nm", "wfs_rms_cm_nm")


def load(case: str, duration_s: float):
    """The bench plan with the case's dataset set to ``duration_s``."""
    index = 1 if case == "switch" else 0
    overrides = [f"datasets.{index}.duration_s={duration_s}"]
    if case == "null_seeing":
        overrides.append(f"+atmosphere.seeing_log={SEEING_LOG}")
    if case == "long_g03":
        overrides.append("datasets.0.controllers.integrator.gain=0.3")
    return load_plan(PLAN, overrides).plan, index


def run_case(system, plan, index: int, seed: int, night_time_s: float = 0.0):
    """Per-frame series, segment index and dropped mask of one dataset, as the runner runs it."""
    ds = plan.datasets[index]
    rate = plan.system.frame_rate_hz
    seq = np.random.SeedSequence([seed, index])
    atm_rng, noise_rng, _ = (np.random.default_rng(s) for s in seq.spawn(3))
    atm = Atmosphere(plan.atmosphere, system.grid.xy, system.grid.pitch,
                     system.functionals32, rate, atm_rng, night_time_s - SETTLE_FRAMES / rate)
    segments = []
    bounds = ds.segment_bounds(rate)
    for j, ((start, stop), seg) in enumerate(zip(bounds, ds.schedule, strict=True)):
        cfg = ds.controllers[seg.controller]
        ctrl = make_controller(cfg, system, bounds[j - 1][1] - bounds[j - 1][0] if j else 0)
        ctrl.cm_weights = system.modal_gains(cfg.modes, 1.0, cfg.lo_gain, cfg.ho_gain, cfg.cof_lod)
        segments.append(Segment(start, stop, ctrl, seg.drop_frames))
    loop = ClosedLoop(system, atm, plan.target.h_mag, noise_rng, Recording(0, 0),
                      history_frames=history_frames(ds, rate))
    loop.settle(segments[0].controller, SETTLE_FRAMES)
    out = {k: [] for k in (*SERIES, "segment", "dropped")}
    for block in loop.run(segments):
        for k in SERIES:
            out[k].append(block.series[k])
        out["segment"].append(block.segment)
        out["dropped"].append(block.dropped)
    return {k: np.concatenate(v) for k, v in out.items()}


#: (case, dataset length [s], realisations), cheapest first. The 10 s runs give the 1 s and
#: 5 s comparisons, the 120 s runs the 60 s ones; the long runs the switch's true ratio.
JOBS = (("null", 10.0, 200), ("switch", 10.0, 200), ("null_seeing", 10.0, 200),
        ("long_g04", 300.0, 2), ("long_g03", 300.0, 2), ("null", 120.0, 175),
        ("switch", 120.0, 200), ("null_seeing", 120.0, 175))
#: The held-out seeds of issue 16d (docs/statistics.md): the 10 s runs again, on seeds
#: offset by ``HELDOUT_OFFSET`` (2100-2299, 2300-2499 for the seeing log), simulated
#: after the variance-time critical value was fixed.
HELDOUT_JOBS = tuple(j for j in JOBS if j[1] == 10.0)
HELDOUT_OFFSET = 2000
#: Held-out 120 s null runs for the 60 s comparisons (the kernel), seeds 3100-3199: the
#: null's 60 s cells had covered 97.4 % pooled on seeds 100-274 (docs/statistics.md).
HELDOUT_LONG_JOBS = (("null", 120.0, 100),)
HELDOUT_LONG_OFFSET = 3000


def simulate_heldout(cache: Path, log=print) -> None:
    """Fill ``cache`` with every held-out job (10 s runs, then the 120 s null runs)."""
    simulate(cache, HELDOUT_JOBS, log=log, seed_offset=HELDOUT_OFFSET)
    simulate(cache, HELDOUT_LONG_JOBS, log=log, seed_offset=HELDOUT_LONG_OFFSET)


#: Seconds between rewrites of a case's cache file: a 120 s case holds 2.2 MB per seed, and
#: rewriting it after every seed took as long as simulating one.
SAVE_EVERY_S = 120.0


def _save(path: Path, arrays: dict) -> None:
    """Write the case's cache file atomically: an interrupted study keeps what it had."""
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)


def simulate(cache: Path, jobs=JOBS, log=print, seed_offset: int = 0) -> None:
    """Fill ``cache`` (an .npz per case and length) with realisations; resumes if present.

    ``seed_offset`` shifts every case's seeds (held-out seeds: ``HELDOUT_OFFSET``).
    """
    cache.mkdir(parents=True, exist_ok=True)
    plan0, _ = load("null", 10.0)
    t0 = time.perf_counter()
    with threadpool_limits(1):
        system = build_system(plan0.system, plan0.atmosphere.L0_m)
        system.functionals32 = system.functionals.astype(np.float32)
        log(f"system built in {time.perf_counter() - t0:.1f} s")
        for case, dur, count in jobs:
            path = cache / f"{case}_{dur:g}s.npz"
            done = dict(np.load(path)) if path.is_file() else {}
            plan, index = load(case, dur)
            saved, dirty = time.perf_counter(), False
            for k in range(count):
                seed = ({"long_g04": 1000, "long_g03": 1000, "null_seeing": 300}.get(case, 100)
                        + seed_offset + k)
                if f"wfs_rms_nm_{seed}" in done:
                    continue
                night = 0.0
                if case == "null_seeing":  # a start within the 1.5 h log, fixed by the seed
                    night = float(np.random.default_rng(seed).uniform(0, 5400 - dur))
                t1 = time.perf_counter()
                r = run_case(system, plan, index, seed, night)
                for key, v in r.items():
                    done[f"{key}_{seed}"] = v
                done[f"night_{seed}"] = np.array(night)
                dirty = True
                if time.perf_counter() - saved > SAVE_EVERY_S:
                    _save(path, done)
                    saved, dirty = time.perf_counter(), False
                n = r["segment"].size + SETTLE_FRAMES
                log(f"{case} seed {seed}: {n / (time.perf_counter() - t1):.0f} frames/s "
                    f"({time.perf_counter() - t0:.0f} s so far)")
            if dirty:
                _save(path, done)
    log(f"simulation done in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser()
    p.add_argument("--cache", type=Path, default=ROOT / "benchmarks" / "coverage-cache")
    p.add_argument("--heldout", action="store_true",
                   help="the held-out jobs only (10 s runs, seeds + 2000; 120 s null runs, + 3000)")
    a = p.parse_args()
    if a.heldout:
        simulate_heldout(a.cache)
    else:
        simulate(a.cache)
