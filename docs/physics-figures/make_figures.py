"""Figures of the physics checks (tests/test_physics_*.py): simulator vs theory.

Run from the repository root (a few minutes on 2 cores; not part of pytest):

    PYTHONPATH=. python docs/physics-figures/make_figures.py

Writes, next to this script:
  structure_function.png  D(r) of the extruded screens along/across the wind vs von Karman
                          and 6.88 (r/r0)^5/3; D(1-2 px) at half-pixel shifts vs the kernels
  noll_residuals.png      Delta_J of the screens vs Noll (1976) and the finite-L0 theory
  etf.png                 measured / injected noise PSD vs |1 / (1 + C P)|^2
  servo_lag.png           servo-lag residual vs wind speed, log-log, with v^5/3
and prints the numbers behind them. The measurement code is the tests' own.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

import test_physics_loop as tl  # noqa: E402
import test_physics_modes as tm  # noqa: E402
import test_physics_screens as ts  # noqa: E402

from aoctl.sim import turbulence  # noqa: E402
from aoctl.sim.config import SystemConfig  # noqa: E402
from aoctl.sim.system import build_system  # noqa: E402


def fig_structure_function() -> None:
    seps = np.array([1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 40])
    X = ts.screen_columns(70000, seed=11)
    b = ts.sf_batches(X, seps, 35)
    r = np.logspace(np.log10(0.1), np.log10(15), 200)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax.loglog(r, turbulence.structure_function(r, ts.R0, ts.L0), "k-",
              label=f"von Karman, L0 = {ts.L0:g} m")
    ax.loglog(r, ts.FRIED * (r / ts.R0) ** (5 / 3), "k--", label="6.88 (r/r0)^5/3")
    print("structure function D(r)/theory (70000 columns, batch-means s.e.):")
    for direction, mk in (("along", "o"), ("across", "s")):
        m = np.array([b[(direction, s)].mean() for s in seps])
        se = np.array([b[(direction, s)].std(ddof=1) / math.sqrt(35) for s in seps])
        ax.errorbar(seps * ts.DX, m, yerr=se, fmt=mk, ms=4, label=f"screen, {direction} wind")
        th = turbulence.structure_function(seps * ts.DX, ts.R0, ts.L0)
        print(f"  {direction:6s}", " ".join(f"{s}px:{v:.3f}+-{e:.3f}"
                                             for s, v, e in zip(seps, m / th, se / th,
                                                                strict=True)))
    ax.set_xlabel("separation r [m]")
    ax.set_ylabel("D(r) [rad^2 at 500 nm]")
    ax.set_title(f"InfiniteScreen, r0 = {ts.R0} m, pitch {ts.DX} m")
    ax.legend(fontsize=8)
    # sub-pixel shifts
    labels, meas, errs, pred = [], [], [], []
    from aoctl.sim.grid import make_grid

    grid = make_grid(10.0, 40, 1, 0.0)
    for direction in (0.0, 30.0):
        res = ts.measure_shift_sf(direction, 300, seed=3)
        for f, d in res.items():
            for st, (m, se) in d.items():
                sep = max(abs(st[0]), abs(st[1]))
                e = (ts.axis_shift_factor(f, sep, along=st[1] == 0) if direction == 0.0
                     else ts.rotated_shift_factor(grid, direction, f, st))
                labels.append(f"{direction:g}deg u+{f:g}\n{st}")
                meas.append(m)
                errs.append(se)
                pred.append(e)
    print("sub-pixel shifts, D/theory: measured +- s.e. (kernel prediction)")
    for lab, m, se, e in zip(labels, meas, errs, pred, strict=True):
        print(f"  {lab.replace(chr(10), ' '):24s} {m:.3f} +- {se:.3f} ({e:.3f})")
    x = np.arange(len(labels))
    ax2.errorbar(x, meas, yerr=errs, fmt="o", label="LayerStream.phase")
    ax2.plot(x, pred, "r_", ms=14, mew=2, label="theory x interpolation kernels")
    ax2.axhline(1.0, color="k", lw=0.8)
    ax2.set_xticks(x, labels, fontsize=5, rotation=90)
    ax2.set_ylabel("D / von Karman")
    ax2.set_title("1-2 px on the pupil grid, whole and half-pixel shifts")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(HERE / "structure_function.png", dpi=120)
    plt.close(fig)


def fig_noll() -> None:
    per_seed, exact, cont = tm.measure_noll(16, 150)
    m = per_seed.mean(axis=0)
    se = per_seed.std(axis=0, ddof=1) / math.sqrt(per_seed.shape[0])
    J = np.arange(1, tm.J_MAX + 1)
    print("Noll Delta_J: measured / exact-discrete, measured / Noll (16 seeds x 150 pupils)")
    for j in J:
        print(f"  J={j:2d} {m[j - 1]:.4f} +- {se[j - 1]:.4f}  /exact {m[j - 1] / exact[j - 1]:.3f}"
              f"  /Noll {m[j - 1] / tm.NOLL[j - 1]:.3f}  (L0 theory / Noll "
              f"{cont[j - 1] / tm.NOLL[j - 1]:.3f})")
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    ax.semilogy(J, tm.NOLL, "k^", label="Noll 1976 (Kolmogorov)")
    ax.semilogy(J, cont, "k_", ms=12, label="theory, L0 = 1000 D")
    ax.errorbar(J, m, yerr=se, fmt="o", ms=4, label="InfiniteScreen, 48 px, L0 = 1000 D")
    ax.set_xlabel("J (Zernike modes removed, Noll order)")
    ax.set_ylabel("Delta_J [(D/r0)^5/3 rad^2]")
    ax.legend(fontsize=8)
    ax.set_title("Residual phase variance after removing J Zernikes")
    fig.tight_layout()
    fig.savefig(HERE / "noll_residuals.png", dpi=120)
    plt.close(fig)


def fig_etf(keck) -> None:
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    print("ETF: max |measured/expected - 1| over Welch bins (sigma per bin)")
    for delay in (1.7, 1.0):
        for gain in (0.3, 0.6):
            s = tl.variant(keck, delay=delay, noise=True)
            f, meas, expect, sigma = tl.measure_etf(s, gain, 0.99, T=32768 + 512)
            dev = np.max(np.abs(meas[1:-1] / expect[1:-1] - 1))
            print(f"  delay {delay} g {gain}: {dev:.4f} (sigma {sigma:.4f})")
            ax.loglog(f[1:-1], meas[1:-1], ".", ms=3, label=f"measured, delay {delay}, g {gain}")
            ff = np.logspace(0, np.log10(500), 400)
            E, _, _ = tl.loop_transfers(ff, gain, 0.99, delay)
            ax.loglog(ff, np.abs(E) ** 2, "-", lw=0.8, color=ax.lines[-1].get_color())
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD(residual) / PSD(noise)")
    ax.set_title("Integrator error transfer (leak 0.99): lines |1/(1+CP)|^2")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(HERE / "etf.png", dpi=120)
    plt.close(fig)


def fig_servo(keck) -> None:
    speeds = np.array([5.0, 7.0, 10.0, 14.0, 20.0, 28.0, 40.0])
    s = tl.variant(keck, aliasing=False, noise=False)
    meas = tl.measure_servo(s, speeds, T=40000)
    model = np.array([tl.servo_model(v, 0.05, 1.0, 1.7) for v in speeds])
    print("servo lag (g = 0.05): v, measured nm^2 +- s.e., model, ratio")
    for v, (m, e), mo in zip(speeds, meas, model, strict=True):
        print(f"  {v:5.1f} {m:10.0f} +- {e:7.0f} {mo:10.0f} {m / mo:.3f}")
    sel = (speeds >= 7) & (speeds <= 20)
    sl = np.polyfit(np.log(speeds[sel]), np.log(meas[sel, 0]), 1)[0]
    slm = np.polyfit(np.log(speeds[sel]), np.log(model[sel]), 1)[0]
    print(f"  slope 7-20 m/s: measured {sl:.3f}, model {slm:.3f}, asymptotic 5/3")
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    ax.errorbar(speeds, meas[:, 0], yerr=meas[:, 1], fmt="o", label="ClosedLoop, ideal sensor")
    ax.loglog(speeds, model, "k-", label="Fourier model (exact discrete loop)")
    ax.loglog(speeds, meas[2, 0] * (speeds / speeds[2]) ** (5 / 3), "k--", label="v^5/3")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wind speed [m/s]")
    ax.set_ylabel("residual variance, controlled modes [nm^2]")
    ax.set_title(f"Servo lag, g = 0.05, delay 1.7: slope {sl:.2f} (7-20 m/s)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(HERE / "servo_lag.png", dpi=120)
    plt.close(fig)


def main() -> None:
    keck = build_system(SystemConfig(), 30.0)
    fig_structure_function()
    fig_noll()
    fig_etf(keck)
    fig_servo(keck)
    for ovs in (1, 2):
        k, se = tm.fitting_kappa(ovs, 0.0, 150)
        print(f"DM fitting kappa, oversampling {ovs}: {k:.4f} +- {se:.4f}"
              f" (Fourier square bound {tm.kappa_fourier():.4f})")


if __name__ == "__main__":
    main()
