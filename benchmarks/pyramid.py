"""Diffractive-pyramid benchmark: the Keck closed loop measured by the Fourier-optics PyWFS.

    python benchmarks/run.py pyramid
    python benchmarks/pyramid.py --frames 2000

The Keck configuration of issue 7: 40 px across (80 x 80 pupil samples binned 2 x 2),
24 modulation points on a 5 lambda/D circle (the paper's authors' number), 21 x 21 DM,
300 controlled modes, the paper's integrator, KAON 303 (experiments/bench-integrator.yaml
with ``wfs.model: pyramid``), photon and read noise at H = 8; then the same with the
default number of points (96: spacing <= lambda/3D, what the physics tests need). Lines
(JSON), for each:

* ``pyramid``: closed-loop frames/s on two threads; baseline: the same loop with the
  textbook sensor (a loop over the modulation points, one complex128 FFT pair each);
* ``pyramid_1thread``: the same on one thread (the peers' figures were one thread:
  HCIPy 51-60 frames/s with 12 points, OOPAO 57-60 with 32, per issue 7);
* ``pyramid_sensor``: sensor images/s alone, fast (two threads) against textbook;
* ``pyramid_engines``: sensor images/s alone, the FFTW engine (numba kernels) against the
  scipy.fft engine, both on two threads.

One BLAS thread, as the other benchmarks.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from aoctl.control.config import IntegratorConfig  # noqa: E402
from aoctl.control.integrator import LeakyIntegrator  # noqa: E402
from aoctl.plan import load_plan  # noqa: E402
from aoctl.sim.atmosphere import Atmosphere  # noqa: E402
from aoctl.sim.loop import ClosedLoop, Recording, Segment  # noqa: E402
from aoctl.sim.pyramid import DiffractivePyramid  # noqa: E402
from aoctl.sim.system import build_system  # noqa: E402


def emit(name: str, value: float, unit: str, baseline: float, ratio: float, **extra) -> None:
    """Print one benchmark line."""
    print(json.dumps({"name": name, "value": round(value, 4), "unit": unit,
                      "baseline": round(baseline, 4), "ratio": round(ratio, 3), **extra}),
          flush=True)


class Textbook:
    """The sensor with its images computed by the textbook loop over modulation points."""

    def __init__(self, wfs: DiffractivePyramid) -> None:
        self._wfs = wfs

    def __getattr__(self, name: str):
        return getattr(self._wfs, name)

    def images(self, opd_samples: np.ndarray) -> np.ndarray:
        return self._wfs.intensity_textbook(opd_samples)


def _loop_fps(system, plan, n_frames: int, warmup: int, seed: int = 1) -> float:
    rng = np.random.default_rng(seed)
    atm = Atmosphere(plan.atmosphere, system.grid.xy, system.grid.pitch,
                     system.functionals.astype(np.float32), plan.system.frame_rate_hz, rng)
    gains = system.modal_gains(300, 0.4, 1.0, 0.4, 5.0)
    ctrl = LeakyIntegrator(IntegratorConfig(gain=0.4, modes=300), gains, system.n_modes_max)
    loop = ClosedLoop(system, atm, 8.0, rng, Recording(command_every=10, map_every=0))
    loop.settle(ctrl, warmup)
    t0 = time.perf_counter()
    for _ in loop.run([Segment(0, n_frames, ctrl)], block_frames=min(500, n_frames)):
        pass
    return n_frames / (time.perf_counter() - t0)


def bench_pyramid(args) -> None:
    """Closed-loop frames/s with the diffractive pyramid against the textbook sensor, for the
    issue's Keck configuration (24 modulation points) and for the default (96)."""
    n = getattr(args, "pyramid_frames", None) or 2000
    for points in (24, None):
        overrides = ["system.wfs.model=pyramid"]
        if points is not None:
            overrides.append(f"system.wfs.modulation_points={points}")
        plan = load_plan(ROOT / "experiments" / "bench-integrator.yaml", overrides).plan
        system = build_system(plan.system, plan.atmosphere.L0_m)
        wfs = system.wfs
        scale = len(wfs.offsets) / 24  # frames in proportion to the cost
        info = {"modulation_points": len(wfs.offsets), "pupil_samples": wfs.P,
                "fft_size": wfs.N, "modes": 300, "engine": wfs.engine}
        frames = max(200, int(n / scale))
        fast = _loop_fps(system, plan, frames, 100)
        system.wfs = Textbook(wfs)
        slow = _loop_fps(system, plan, max(10, int(n / 50 / scale)), 5)
        emit("pyramid", fast, "frames/s", slow, fast / slow, threads=2, frames=frames, **info)
        system.wfs = DiffractivePyramid(system.grid, plan.system.wfs,
                                        plan.system.frame_rate_hz, threads=1)
        one = _loop_fps(system, plan, max(100, frames // 4), 20)
        emit("pyramid_1thread", one, "frames/s", slow, one / slow, threads=1,
             frames=max(100, frames // 4), **info)
        system.wfs.close()
        opd = np.random.default_rng(0).standard_normal(wfs.n_illuminated) * 100.0
        reps = max(20, int(200 / scale))
        t0 = time.perf_counter()
        for _ in range(reps):
            wfs.images(opd)
        fast_img = reps / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        for _ in range(max(3, int(10 / scale))):
            wfs.intensity_textbook(opd)
        slow_img = max(3, int(10 / scale)) / (time.perf_counter() - t0)
        emit("pyramid_sensor", fast_img, "images/s", slow_img, fast_img / slow_img, threads=2,
             **{k: v for k, v in info.items() if k != "modes"})
        scipy_wfs = DiffractivePyramid(system.grid, plan.system.wfs.model_copy(
            update={"fft_engine": "scipy"}), plan.system.frame_rate_hz)
        t0 = time.perf_counter()
        for _ in range(reps):
            scipy_wfs.images(opd)
        scipy_img = reps / (time.perf_counter() - t0)
        emit("pyramid_engines", fast_img, "images/s", scipy_img, fast_img / scipy_img,
             threads=2, baseline_engine="scipy",
             **{k: v for k, v in info.items() if k != "modes"})
        scipy_wfs.close()
        wfs.close()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--frames", type=int, default=2000, dest="pyramid_frames")
    bench_pyramid(p.parse_args())


if __name__ == "__main__":
    main()
