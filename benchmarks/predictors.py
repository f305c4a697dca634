"""Predictor benchmarks: EOF training, per-frame prediction, RLMMSE updates.

    python benchmarks/predictors.py [eof|predict|rlmmse ...] [--modes 300]

Each figure is one JSON line {"name", "value", "unit", "baseline", "ratio", ...} with its
baseline measured in the same run (``ratio`` > 1 means faster / smaller than the baseline):

* ``bench_eof``: Eq. EOF at l = 60000 frames, n = 10 and 20, against the textbook numpy
  formula (forming D and P, then P D^T inv(D D^T + alpha I)); also the machine's own GEMM
  throughput and the fraction of it the fast training reaches for the flops it does, and the
  memory of the 120000-frame loop history and of the filters.
* ``bench_predict``: one controller step with prediction applied (order 10) against a naive
  per-frame product (POL vectors gathered in a Python loop, float64 matrix-vector product).
* ``bench_rlmmse``: RLMMSE frames per second with every frame incorporated (block Woodbury)
  against one Sherman-Morrison update of Eq. auto_update (+ Eq. cross_update) per frame.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from aoctl.control import eof as eof_mod  # noqa: E402
from aoctl.control.base import LoopHistory  # noqa: E402
from aoctl.control.config import EOFConfig, RLMMSEConfig  # noqa: E402
from aoctl.control.eof import EOFController, fit_eof, textbook_eof  # noqa: E402
from aoctl.control.rlmmse import RLMMSEController  # noqa: E402

N_MAX = 372  # KL modes of the Keck DM space
DELAY = (2, 0.8, 0.2)


def emit(name: str, value: float, unit: str, baseline: float, ratio: float, **extra) -> None:
    """Print one benchmark line (the format of benchmarks/run.py)."""
    print(json.dumps({"name": name, "value": round(value, 4), "unit": unit,
                      "baseline": round(baseline, 4), "ratio": round(ratio, 3), **extra}),
          flush=True)


def _opt(args, name, default):
    return getattr(args, name, None) or default


def _openblas_libs():
    """(set, get) functions of every OpenBLAS loaded in this process (numpy's, scipy's)."""
    import ctypes

    with open("/proc/self/maps") as f:
        paths = sorted({ln.split()[-1] for ln in f if "openblas" in ln.lower() and "/" in ln})
    out = []
    for path in paths:
        lib = ctypes.CDLL(path)
        for stem in ("openblas_", "scipy_openblas_"):
            for suffix in ("64_", ""):
                setter = getattr(lib, f"{stem}set_num_threads{suffix}", None)
                getter = getattr(lib, f"{stem}get_num_threads{suffix}", None)
                if setter is not None and getter is not None:
                    out.append((setter, getter))
                    break
            else:
                continue
            break
    return out


@contextmanager
def blas_threads(n: int | None):
    """Run with ``n`` BLAS threads in every OpenBLAS loaded (None or 0: leave as is).

    The machines are shared: with other work on the cores, multi-threaded BLAS waits on
    busy threads and its timings say more about the neighbours than about the code. The
    benchmarks therefore use one BLAS thread by default (``--threads`` to change), the same
    for every measurement and baseline of a run, and restore the previous count after.
    """
    libs = _openblas_libs() if n else []
    before = [get() for _, get in libs]
    for set_, _ in libs:
        set_(int(n))
    try:
        yield
    finally:
        for (set_, _), k in zip(libs, before, strict=True):
            set_(k)


def pol_like(T: int, m: int, seed: int = 0) -> np.ndarray:
    """A POL-like series: per-mode AR(2) (slow, turbulence-like), variance falling with mode."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    x = lfilter([1.0], np.poly([0.995, 0.9]), rng.standard_normal((T, m)), axis=0)
    return x * (1.0 + np.arange(m))[None, :] ** -0.9 * 30.0


def gemm_gflops(n: int = 3000, repeats: int = 3) -> float:
    """The machine's float64 GEMM throughput [GFLOP/s], best of ``repeats``."""
    rng = np.random.default_rng(1)
    A, B = rng.standard_normal((n, n)), rng.standard_normal((n, n))
    A @ B
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        A @ B
        best = min(best, time.perf_counter() - t)
    return 2 * n**3 / best / 1e9


def eof_flops(l: int, m: int, n: int, dt: int, method: str = "auto") -> float:
    """Floating-point operations the fast EOF training does with ``method`` (as implemented)."""
    K = n + dt
    if method == "auto":
        method = "dft" if K > eof_mod.AUTO_DFT_LAGS else "gemm"
    N = n * m
    solve = N**3 / 3.0 + 2.0 * N * N * m  # Cholesky and the two triangular solves
    if method == "gemm":
        return 2.0 * K * l * m * m + solve
    Nf = eof_mod._dft_size(K)
    B = Nf - K + 1
    C = -(-l // B)
    nF = Nf // 2 + 1
    dft = 2.0 * (2 * nF) * (Nf + 2 * B) * C * m  # spectra of z (Nf), x and xs (B samples)
    cross = 8.0 * m * m * C * nF  # cross-spectra summed over chunks (two real GEMMs)
    return dft + cross + solve


def _timed(f, *a, **k):
    t = time.perf_counter()
    out = f(*a, **k)
    return out, time.perf_counter() - t


def bench_eof(args) -> None:
    """EOF training at l = 60000 frames, n = 10 and 20, against the textbook formula."""
    with blas_threads(_opt(args, "threads", 1)):
        _bench_eof(args)


def _bench_eof(args) -> None:
    m = _opt(args, "modes", 300)
    l = _opt(args, "eof_frames", 60000)
    dt, alpha = 2, 1.0
    for n in _opt(args, "orders", (10, 20)):
        W = pol_like(l + n + dt - 1, m)
        N = n * m
        F_ref, t_text = _timed(textbook_eof, W, n, dt, alpha)
        text_flops = (N * N * l) + 2.0 * N * m * l + N**3 + 2.0 * N * N * m
        auto = "dft" if n + dt > eof_mod.AUTO_DFT_LAGS else "gemm"
        for method in (auto, "gemm" if auto == "dft" else "dft"):  # the default path first
            peak = gemm_gflops()  # measured next to each fit: the machine is shared
            F, t_fast = _timed(fit_eof, W, n, dt, alpha, method)
            t_fast = min(t_fast, _timed(fit_eof, W, n, dt, alpha, method)[1])  # best of two
            peak = max(peak, gemm_gflops())
            rel = float(np.abs(F - F_ref).max() / np.abs(F_ref).max())
            flops = eof_flops(l, m, n, dt, method)
            eff = flops / t_fast / 1e9
            name = f"eof_fit_n{n}" + ("" if method == auto else f"_{method}")
            emit(name, t_fast, "s", t_text, t_text / t_fast, frames=l, modes=m, order=n,
                 lag=dt, method=method, default=method == auto, gflops=round(eff, 1),
                 gemm_gflops=round(peak, 1), gemm_fraction=round(eff / peak, 3),
                 gflop=round(flops / 1e9, 1), textbook_gflop=round(text_flops / 1e9, 1),
                 max_rel_diff=rel, blas_threads=_opt(args, "threads", 1))
        del F_ref
    # memory: the loop history holding 120000 frames, and the filters
    hist = LoopHistory(N_MAX, 120000, DELAY)
    buf = hist.commands._buf.nbytes + hist.measurements._buf.nbytes
    D_text = 10 * m * 120000 * 8  # the textbook D for n = 10 over the same 120000 frames
    emit("pol_history_memory_120000", buf / 1e6, "MB", D_text / 1e6, D_text / buf,
         frames=120000, modes=N_MAX, note="2 ring buffers x 2 capacity x float64; "
         "baseline: the textbook D at n = 10")
    for n in (10, 20):
        f64 = m * n * m * 8
        emit(f"eof_filter_memory_n{n}", (f64 + f64 // 2) / 1e6, "MB", f64 / 1e6,
             f64 / (f64 + f64 // 2), order=n, modes=m,
             note="float64 filter + float32 copy applied per frame; baseline: float64 only")


def _loop_history(m_ctrl: int, frames: int, seed: int = 0) -> LoopHistory:
    hist = LoopHistory(N_MAX, frames + 64, DELAY)
    W = pol_like(frames, N_MAX, seed)
    hist.measurements.extend(W * 0.05)
    hist.commands.extend(W)
    return hist


def bench_predict(args) -> None:
    """Per-frame prediction at n = 10 (controller step, law included) vs a naive product."""
    with blas_threads(_opt(args, "threads", 1)):
        _bench_predict(args)


def _bench_predict(args) -> None:
    m = _opt(args, "modes", 300)
    n, L = 10, 2
    frames = _opt(args, "predict_frames", 5000)
    cfg = EOFConfig(modes=m, order=n, lag=L)
    ctrl = EOFController(cfg, np.full(m, 0.2), np.full(m, 0.4), N_MAX)
    rng = np.random.default_rng(0)
    F = rng.standard_normal((m, n * m)) / (n * m)
    ctrl._set_filter(F)
    hist = _loop_history(m, 200)
    ctrl.start(hist)
    ys = rng.standard_normal((frames, N_MAX))
    meas, cmds = hist.measurements, hist.commands
    t = time.perf_counter()
    for y in ys:
        meas.push(y)
        cmds.push(ctrl.step(y[:m]))
    per_frame = (time.perf_counter() - t) / frames

    def naive(y):  # gather POL vectors one by one, float64 product
        h = np.concatenate([meas.get(k)[:m] + cmds.get(k + L - 1)[:m] for k in range(n, 0, -1)])
        return F @ h

    t = time.perf_counter()
    for y in ys[: frames // 5]:
        meas.push(y)
        c = np.array(hist.latest)
        c[:m] = naive(y)
        cmds.push(c)
    base = (time.perf_counter() - t) / (frames // 5)
    emit("predict_step_n10", per_frame * 1e3, "ms/frame", base * 1e3, base / per_frame,
         modes=m, order=n, target_ms=0.3, note="EOFController.step: POL window, float32 "
         "filter, semi-open-loop law; baseline: per-frame gather + float64 product")


def _sherman_morrison_fps(N: int, m: int, frames: int, lam: float) -> float:
    """Eq. auto_update + Eq. cross_update (with forgetting), one frame at a time."""
    rng = np.random.default_rng(2)
    P = np.eye(N)
    c = np.zeros((N, m))
    H = rng.standard_normal((frames, N))
    Wt = rng.standard_normal((frames, m))
    t = time.perf_counter()
    for h, w in zip(H, Wt, strict=True):
        Ph = P @ h
        P -= np.outer(Ph, Ph) / (lam + h @ Ph)
        P /= lam
        c *= lam
        c += np.outer(h, w)
    return frames / (time.perf_counter() - t)


def bench_rlmmse(args) -> None:
    """RLMMSE frames/s (every frame incorporated) vs one Sherman-Morrison update per frame."""
    with blas_threads(_opt(args, "threads", 1)):
        _bench_rlmmse(args)


def _bench_rlmmse(args) -> None:
    m = _opt(args, "modes", 300)
    n = _opt(args, "rlmmse_order", 10)
    block = _opt(args, "block", 128)
    frames = _opt(args, "rlmmse_frames", 2048)
    cfg = RLMMSEConfig(modes=m, order=n, lag=2, warmup_frames=0, block=block,
                       forgetting=0.9999, alpha=1e4)
    ctrl = RLMMSEController(cfg, np.full(m, 0.2), np.full(m, 0.4), N_MAX)
    hist = _loop_history(m, 200)
    ctrl.start(hist)
    rng = np.random.default_rng(3)
    ys = rng.standard_normal((frames + block, N_MAX))
    meas, cmds = hist.measurements, hist.commands
    for y in ys[:block]:  # first block: allocations, first filter
        meas.push(y)
        cmds.push(ctrl.step(y[:m]))
    t = time.perf_counter()
    for y in ys[block:]:
        meas.push(y)
        cmds.push(ctrl.step(y[:m]))
    fps = frames / (time.perf_counter() - t)
    N = n * m
    base = _sherman_morrison_fps(N, m, 12, 0.9999)
    est = ctrl.estimator_
    mem = (est.P.nbytes + est.C.nbytes + est.c.nbytes + est.FT.nbytes) / 1e6
    emit("rlmmse_frames_per_s", fps, "frames/s", base, fps / base, modes=m, order=n,
         regressors=N, block=block, target_fps=1000, estimator_memory_mb=round(mem, 1),
         note="RLMMSEController.step incl. prediction; block Woodbury every `block` frames; "
         "baseline: numpy Sherman-Morrison (Eq. auto_update) + Eq. cross_update per frame")


BENCHMARKS = {"eof": bench_eof, "predict": bench_predict, "rlmmse": bench_rlmmse}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("names", nargs="*", choices=[*BENCHMARKS, []], default=[])
    p.add_argument("--modes", type=int, default=300, help="controlled modes")
    p.add_argument("--orders", type=int, nargs="+", default=[10, 20], help="EOF orders")
    p.add_argument("--threads", type=int, default=1,
                   help="BLAS threads for every measurement (0: leave as is)")
    args = p.parse_args()
    for name in args.names or list(BENCHMARKS):
        BENCHMARKS[name](args)


if __name__ == "__main__":
    main()
