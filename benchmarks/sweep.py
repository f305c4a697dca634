"""Sweep benchmark: 4 points on 2 local worker processes against the same 4 points on 1.

    python benchmarks/sweep.py                      # bench-integrator.yaml, 20 000 frames
    python benchmarks/sweep.py --length-scale 0.25  # shorter points
    python benchmarks/sweep.py --repeats 3          # fastest of 3 (a shared machine)

Both sides are the same sweep (the bundled ``experiments/bench-integrator.yaml``, the
gain its second dataset switches to swept over 4 values) run by ``run_sweep`` through
submitit's local executor in the same invocation: the serial side with one worker
process, the parallel side with two.
One worker process per side pays Python's start-up once, so the ratio measures what the
second core buys. Workers get one BLAS thread each (OPENBLAS_NUM_THREADS=1): two workers
with two OpenBLAS threads each would put four busy threads on two cores, and OpenBLAS
threads spin while they wait, so each worker would slow the other down; one thread is
also as fast at this matrix size (docs/sweeps.md) and keeps the numbers independent of
the machine. Prints one JSON line: value = parallel wall time, baseline = serial wall time,
ratio = value / baseline (target <= 0.6 on 2 cores), speedup = baseline / value; with
--repeats N both are the fastest of N interleaved measurements.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aoctl.sweep import ExecutorSettings, define_sweep, run_sweep  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PLAN = ROOT / "experiments" / "bench-integrator.yaml"
AXIS = "datasets.1.controllers.integrator-g03.gain=0.2,0.25,0.3,0.35"


def _timed_sweep(definition, out: Path, jobs: int) -> tuple[float, list[dict]]:
    t0 = time.perf_counter()
    result = run_sweep(definition, out, ExecutorSettings("local", jobs=jobs), progress=False)
    wall = time.perf_counter() - t0
    if not result.all_complete:
        raise RuntimeError(f"sweep with {jobs} workers did not complete: {result.describe()}")
    records = [json.loads(p.read_text())
               for p in sorted(result.sweep_dir.glob("points/*/point.json"))]
    return wall, records


def _ratios(sweep_dir: Path, records: list[dict]) -> list[float]:
    return [json.loads((sweep_dir / r["run_dir"] / "summary.json").read_text())["datasets"][0][
        "median_ratio"] for r in records]


def bench_sweep(args) -> None:
    """Wall time of a 4-point sweep on 2 local workers against 1 worker (same run)."""
    length_scale = getattr(args, "length_scale", None) or 1.0
    repeats = max(1, getattr(args, "repeats", None) or 1)
    definition = define_sweep(PLAN, [AXIS], length_scale=length_scale)
    load = os.getloadavg()[0]  # other work on the machine: the ratio needs idle cores
    plan = definition.loaded[0].plan
    frames = sum(ds.n_frames(plan.system.frame_rate_hz) for ds in plan.datasets)
    serial_s, parallel_s, same = [], [], True
    with tempfile.TemporaryDirectory(prefix="aoctl-bench-sweep-") as tmp:
        for k in range(repeats):  # interleaved, so load from elsewhere hits both sides
            wall, serial_records = _timed_sweep(definition, Path(tmp, f"serial{k}"), 1)
            serial_s.append(wall)
            wall, parallel_records = _timed_sweep(definition, Path(tmp, f"parallel{k}"), 2)
            parallel_s.append(wall)
            same &= (_ratios(next(Path(tmp, f"serial{k}").iterdir()), serial_records)
                     == _ratios(next(Path(tmp, f"parallel{k}").iterdir()), parallel_records))
    serial, parallel = min(serial_s), min(parallel_s)
    point_s = statistics.median(r["elapsed_s"] for r in serial_records)
    print(json.dumps({
        "name": "sweep", "value": round(parallel, 3), "unit": "s", "baseline": round(serial, 3),
        "ratio": round(parallel / serial, 3), "speedup": round(serial / parallel, 3),
        "points": len(definition.points), "workers": 2, "baseline_workers": 1,
        "point_s": round(point_s, 3), "frames_per_point": frames,
        "plan": PLAN.name, "length_scale": length_scale, "worker_blas_threads": 1,
        "same_numbers": same, "cpus": len(os.sched_getaffinity(0)),
        "load_avg_1min_before": round(load, 2),
        "load_avg_1min_after": round(os.getloadavg()[0], 2), "repeats": repeats,
        "serial_s": [round(t, 2) for t in serial_s],
        "parallel_s": [round(t, 2) for t in parallel_s],
    }), flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--length-scale", type=float, default=1.0,
                   help="dataset length of the plan (x 20 000 frames)")
    p.add_argument("--repeats", type=int, default=1,
                   help="measure both sides this often, interleaved; the fastest counts")
    bench_sweep(p.parse_args())


if __name__ == "__main__":
    main()
