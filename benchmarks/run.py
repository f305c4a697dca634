"""Benchmarks: one JSON line per figure, with a baseline measured in the same run.

    python benchmarks/run.py            # all benchmarks
    python benchmarks/run.py sim        # one of them
    python benchmarks/run.py coverage   # the interval coverage study (by name only; ~2.5 h
                                        # from an empty cache)

Each line is {"name", "value", "unit", "baseline", "ratio", ...}; ``ratio`` is value over
baseline (or baseline over value for times), so noisy machines still compare.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aoctl.control.config import IntegratorConfig  # noqa: E402
from aoctl.control.integrator import LeakyIntegrator  # noqa: E402
from aoctl.plan import load_plan  # noqa: E402
from aoctl.sim import prefetch  # noqa: E402
from aoctl.sim.atmosphere import Atmosphere  # noqa: E402
from aoctl.sim.loop import ClosedLoop, Recording, Segment  # noqa: E402
from aoctl.sim.system import AOSystem, build_system  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def emit(name: str, value: float, unit: str, baseline: float, ratio: float, **extra) -> None:
    """Print one benchmark line."""
    print(json.dumps({"name": name, "value": round(value, 4), "unit": unit,
                      "baseline": round(baseline, 4), "ratio": round(ratio, 3), **extra}),
          flush=True)


def keck_setup(seed: int = 1, overrides: tuple[str, ...] = ()):
    """The Keck configuration of the issue: KAON 303 seven layers, 300 modes, 1.7 frames."""
    loaded = load_plan(ROOT / "experiments" / "bench-integrator.yaml", list(overrides))
    plan = loaded.plan
    system = build_system(plan.system, plan.atmosphere.L0_m)
    rng = np.random.default_rng(seed)
    atm = Atmosphere(plan.atmosphere, system.grid.xy, system.grid.pitch,
                     system.functionals.astype(np.float32), plan.system.frame_rate_hz, rng)
    return plan, system, atm, rng


def integrator(system: AOSystem, modes: int = 300) -> LeakyIntegrator:
    """The paper's nominal integrator: g = 0.4, k = 0.99, LO 1 / HO 0.4, CoF 5."""
    gains = system.modal_gains(modes, 0.4, 1.0, 0.4, 5.0)
    return LeakyIntegrator(IntegratorConfig(gain=0.4, modes=modes), gains, system.n_modes_max)


def naive_loop(system: AOSystem, atm: Atmosphere, h_mag: float, n_frames: int,
               rng: np.random.Generator) -> float:
    """Textbook loop: build the full phase every frame, sense it, reconstruct, integrate."""
    n0, w0, w1 = system.delay_weights()
    nm = system.n_modes_max
    ctrl = integrator(system)
    G = system.wfs.operator
    CM = system.command[:300]
    shapes = system.basis.shapes
    sigma = system.wfs.slope_noise(h_mag, system.area_m2)
    hist = [np.zeros(nm) for _ in range(n0 + 2)]
    c = np.zeros(nm)
    t0 = time.perf_counter()
    for _ in range(n_frames):
        phase = np.zeros(system.grid.n_points)
        for layer in atm.layers:
            u = layer.positions(np.ones(1), 1e-3)[0]
            phase += layer.phase(float(u), exact=True)
        dm = shapes @ (w0 * hist[-n0] + w1 * hist[-n0 - 1])
        slopes = G @ (phase - dm) + sigma * rng.standard_normal(G.shape[0])
        y = CM @ slopes
        c = 0.99 * c
        c[:300] += ctrl.gains * y
        hist.append(c.copy())
        hist.pop(0)
        _ = np.sqrt(np.mean((phase - dm) ** 2))  # true residual, as the fast loop records
    return n_frames / (time.perf_counter() - t0)


def bench_sim(args) -> None:
    """Frames per second of the Keck loop, against the frame-by-frame textbook loop."""
    plan, system, atm, rng = keck_setup()
    n = args.frames
    loop = ClosedLoop(system, atm, 6.1, rng, Recording(command_every=10, map_every=0))
    ctrl = integrator(system)
    segs = [Segment(0, n, ctrl)]
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    for _ in loop.run(segs):
        pass
    fps = n / (time.perf_counter() - t0)
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    _, system2, atm2, rng2 = keck_setup(seed=2)
    base = naive_loop(system2, atm2, 6.1, max(200, n // 100), rng2)
    emit("sim", fps, "frames/s", base, fps / base, frames=n,
         layers=len(plan.atmosphere.layers), screens=len(atm.layers),
         actuators=system.dm.n_actuators, modes=300, delay_frames=plan.system.delay_frames,
         peak_rss_growth_mb=round((rss1 - rss0) / 1024, 1),
         realtime_factor=round(fps / plan.system.frame_rate_hz, 1))


def _interleaved(loops: dict[str, tuple[Atmosphere, object]], n: int, block: int,
                 chunk: int = 5) -> tuple[dict[str, float], float]:
    """Frames/s of each loop, run ``chunk`` blocks at a time in turn in this process, so that
    a load that changes during the run hits all alike; a loop's time includes waiting for
    what it gave the worker thread (``prefetch.drain``: no work runs outside the
    timed loops). Also the peak-RSS growth [MB] after the first round (all loops warm)."""
    busy = dict.fromkeys(loops, 0.0)
    rss0, done = None, 0
    while done < n:
        for name, (_atm, blocks) in loops.items():
            t0 = time.perf_counter()
            for _ in range(chunk):
                next(blocks, None)
            prefetch.drain()
            busy[name] += time.perf_counter() - t0
        done += chunk * block
        if rss0 is None:
            rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    growth = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024
    return {name: n / t for name, t in busy.items()}, growth


def bench_sim_realistic(args) -> None:
    """The Keck loop with the realism preset (boiling, wind walk, vibrations, instrument
    terms) against the ideal loop (today's ``sim``), interleaved (``_interleaved``).
    Ratio realistic / ideal frames/s."""
    n = args.frames
    loops = {}
    for name, ov in (("ideal", ()), ("realistic", ("realism=keck2021",))):
        plan, system, atm, rng = keck_setup(overrides=ov)
        loop = ClosedLoop(system, atm, 6.1, rng, Recording(command_every=10, map_every=0))
        loops[name] = (atm, loop.run([Segment(0, n, integrator(system))]))
    fps, growth = _interleaved(loops, n, plan.system.block_frames)
    ideal, real = fps["ideal"], fps["realistic"]
    atm = plan.atmosphere
    emit("sim_realistic", real, "frames/s", ideal, real / ideal, frames=n,
         preset="keck2021", frozen_fraction=atm.boiling.frozen_fraction,
         wind_walk_rms_10s_ms=atm.wind_walk.rms_10s_ms,
         vibration_lines=len(plan.system.vibrations), peak_rss_growth_mb=round(growth, 1),
         realtime_factor=round(real / plan.system.frame_rate_hz, 1))


def bench_sim_model_errors(args) -> None:
    """The Keck loop with the preset's instrument terms on (conf/realism/keck2021.yaml:
    mis-registered DM, actuator gain errors, optical gains), against the ideal loop,
    interleaved (``_interleaved``); the integrator's block path (coupled.py). Ratio: with
    errors over ideal."""
    import yaml

    plan, system, atm, rng = keck_setup()
    preset = yaml.safe_load((ROOT / "conf" / "realism" / "keck2021.yaml").read_text())
    cfg = plan.system.model_copy(update={"model_errors": type(plan.system.model_errors)
                                         .model_validate(preset["system"]["model_errors"])})
    wrong = build_system(cfg, plan.atmosphere.L0_m)
    n = args.frames // 2
    loops = {}
    for name, sysm in (("ideal", system), ("model_errors", wrong)):
        atm_i = Atmosphere(plan.atmosphere, sysm.grid.xy, sysm.grid.pitch,
                           sysm.functionals.astype(np.float32), plan.system.frame_rate_hz,
                           np.random.default_rng(1))
        loop = ClosedLoop(sysm, atm_i, 6.1, np.random.default_rng(2),
                          Recording(command_every=10, map_every=0))
        loops[name] = (atm_i, loop.run([Segment(0, n, integrator(sysm))]))
    fps, _ = _interleaved(loops, n, plan.system.block_frames)
    emit("sim_model_errors", fps["model_errors"], "frames/s", fps["ideal"],
         fps["model_errors"] / fps["ideal"], frames=n, modes=300)


def _lazy(module: str, func: str):
    """A benchmark living in another file of this folder, imported when it runs."""

    def run(args) -> None:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        getattr(__import__(module), func)(args)

    return run


BENCHMARKS = {
    "sim": bench_sim,
    "sim_realistic": bench_sim_realistic,
    "sim_model_errors": bench_sim_model_errors,
    "eof": _lazy("predictors", "bench_eof"),
    "predict": _lazy("predictors", "bench_predict"),
    "rlmmse": _lazy("predictors", "bench_rlmmse"),
    "science": _lazy("science", "bench_science"),
    "adi": _lazy("adi", "bench_adi"),
    "sweep": _lazy("sweep", "bench_sweep"),
    "pyramid": _lazy("pyramid", "bench_pyramid"),
    "analyze": _lazy("telemetry", "bench_analyze"),
    "replay": _lazy("telemetry", "bench_replay"),
    "live": _lazy("live", "bench_live"),
    "startup": _lazy("startup", "bench_startup"),
    # about an hour on a shared machine: run by name only (docs/statistics.md)
    "coverage": _lazy("interval_coverage", "bench_coverage"),
}
#: Benchmarks left out of a run without names.
BY_NAME_ONLY = ("coverage",)


def main() -> None:
    """Run the named benchmarks (all by default)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("names", nargs="*", choices=[*BENCHMARKS, []], default=[])
    p.add_argument("--frames", type=int, default=60000, help="frames for the sim benchmark")
    p.add_argument("--cache", type=Path, default=None,
                   help="coverage: cache folder (default benchmarks/coverage-cache)")
    p.add_argument("--analyse", action="store_true", help="coverage: analyse the cache only")
    p.add_argument("--heldout", type=Path, default=None,
                   help="coverage: also the held-out seeds (issue 16d), in this folder")
    args = p.parse_args()
    print(json.dumps({"machine": platform.machine(), "cpus": os.cpu_count(),
                      "python": platform.python_version(), "numpy": np.__version__}), flush=True)
    for name in args.names or [n for n in BENCHMARKS if n not in BY_NAME_ONLY]:
        BENCHMARKS[name](args)


if __name__ == "__main__":
    main()
