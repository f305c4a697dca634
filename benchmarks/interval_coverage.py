"""Coverage of the RMS ratio intervals on the simulator (docs/statistics.md).

    python benchmarks/run.py coverage            # simulate (cached, resumable) and analyse
    python benchmarks/interval_coverage.py --analyse  # analyse the cache only
    python benchmarks/run.py coverage --heldout benchmarks/coverage-heldout  # and held-out seeds

For every case of ``coverage_sim.py`` and comparison length (1 s, 5 s, 60 s) the median
and std ratios (every mode and Keck-style) of the frames just before and just after the
half-way switch are given 95 % intervals by the old method (moving-block bootstrap inside
each segment, ``aoctl.science.bootstrap.ratio_intervals``) and the new one
(``aoctl.metrics.intervals.ratio_interval``); coverage is the fraction of seeds whose
interval holds the true ratio: 1 for the null cases, the long runs' ratio for the switch.
Prints one JSON line per (case, length, ratio, method), the variance-time table, the run
time, and writes the figure docs/statistics-figures/coverage.png.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
from scipy.stats import t as stats_t
from threadpoolctl import threadpool_limits

from aoctl.metrics.fgn import fgn
from aoctl.metrics.intervals import (
    MEMORY_OVER_TAU,
    log_ratio,
    memory_frames,
    ratio_interval,
    variance_time_quantile,
)
from aoctl.metrics.intervals import METHODS as RULE_METHODS
from aoctl.plan import load_plan
from aoctl.science.bootstrap import ratio_intervals

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "benchmarks" / "coverage-cache"
HELDOUT = ROOT / "benchmarks" / "coverage-heldout"
FIGURE = ROOT / "docs" / "statistics-figures" / "coverage.png"
RATE = 1000.0  # frames/s of the bench plan
#: (case, dataset length [s] of the cache file, comparison length [s]). The method's
#: choice (docs/statistics.md) was made on the 10 s runs; the 1 s and 5 s comparisons at
#: the switch of the 120 s runs (other turbulence, 55 s later) and the 60 s ones confirm it.
CELLS = tuple((case, dur, T) for case in ("null", "null_seeing", "switch")
              for dur, T in ((10.0, 1.0), (10.0, 5.0), (120.0, 1.0), (120.0, 5.0),
                             (120.0, 60.0)))
#: The memories of the bench plan (KAON 303 on Keck: 2986 frames for the median, 5971 for
#: the std), as the runner derives them from the run's resolved plan.
_RESOLVED = load_plan(ROOT / "experiments" / "bench-integrator.yaml").resolved
MEMORY = {stat: memory_frames(_RESOLVED, stat) for stat in ("median", "std")}
SERIES = {"every mode": "wfs_rms_nm", "Keck": "wfs_rms_cm_nm"}
#: Methods per cell: the old bootstrap, the new rule, and each of its two branches alone
#: (the 10 s runs' "kernel" / "variance-time" rows are what the rule was chosen on).
METHODS = ("old", "new", "kernel", "variance-time")
OLD_BOOT = 200  # resamples of the old method (the runner used 500; percentiles barely move)
#: What a stored cell analysis was made with: a changed method recomputes it.
FINGERPRINT = {"memory": MEMORY, "methods": RULE_METHODS, "memory_over_tau": MEMORY_OVER_TAU,
               "variance-time alone": "critical value at the comparison's kept T / memory"}


def load(cache: Path, case: str, dur: float) -> dict[int, dict[str, np.ndarray]]:
    """seed -> arrays of one cache file (empty when not simulated yet)."""
    path = cache / f"{case}_{dur:g}s.npz"
    if not path.is_file():
        return {}
    d = np.load(path)
    seeds = sorted(int(k.rsplit("_", 1)[1]) for k in d.files if k.startswith("wfs_rms_nm_"))
    names = ("wfs_rms_nm", "wfs_rms_cm_nm", "segment", "dropped")
    return {s: {k: d[f"{k}_{s}"] for k in names} for s in seeds}


def halves(run: dict[str, np.ndarray], key: str, T: int) -> tuple[np.ndarray, np.ndarray]:
    """The last ``T`` kept frames before the switch and the first ``T`` kept after it."""
    kept = ~run["dropped"]
    x = run[key]
    return x[kept & (run["segment"] == 0)][-T:], x[kept & (run["segment"] == 1)][:T]


def truths(cache: Path) -> dict[tuple[str, str], float]:
    """(series, stat) -> the switch's true ratio g = 0.4 over g = 0.3 from the long runs."""
    g4, g3 = load(cache, "long_g04", 300.0), load(cache, "long_g03", 300.0)
    if not g4 or not g3:
        return {}
    out = {}
    for key in SERIES.values():
        a = np.concatenate([r[key][~r["dropped"]] for r in g4.values()])
        b = np.concatenate([r[key][~r["dropped"]] for r in g3.values()])
        for stat in ("median", "std"):
            out[(key, stat)] = math.exp(log_ratio(a, b, stat))
    return out


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k / n."""
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return c - h, c + h


def analyse(cache: Path = CACHE, emit=print, figure: Path | None = FIGURE,
            truth_cache: Path | None = None) -> list[dict]:
    """Coverage per cell, series, statistic and method; also the figure.

    A cell's rows are kept in ``cache/analysis_<case>_<run>s_<length>s.json`` and reused
    while the cell's seeds and the rule (memories, methods: ``FINGERPRINT``) are the
    same; when only the rule changed, the old bootstrap's rows (most of the time) are
    reused and the rest recomputed. The switch's true ratios come from ``truth_cache``
    (default: ``cache``). The branches alone: the kernel at every length (``memory=0``),
    the variance-time method at every length with its critical value at the cell's
    T / memory.
    """
    truth = truths(truth_cache or cache)
    results, examples = [], {}
    for case, dur, T_s in CELLS:
        runs = load(cache, case, dur)
        if not runs or (case == "switch" and not truth):
            continue
        stored = cache / f"analysis_{case}_{dur:g}s_{T_s:g}s.json"
        old_rows, old_examples = {}, {}
        if stored.is_file():
            kept = json.loads(stored.read_text())
            if kept["seeds"] == sorted(runs) and kept.get("rule") == FINGERPRINT:
                results += kept["rows"]
                examples |= {int(k): v for k, v in kept["examples"].items()}
                for row in kept["rows"]:
                    emit(json.dumps(row))
                continue
            if kept["seeds"] == sorted(runs):  # the old method does not depend on the rule
                old_rows = {(r["series"], r["ratio"]): r for r in kept["rows"]
                            if r["method"] == "old"}
                old_examples = {int(k): v for k, v in kept["examples"].items()}
        first, first_examples = len(results), dict(examples)
        rng = np.random.default_rng([20210727, int(T_s), len(case), int(dur)])
        T = int(T_s * RATE)
        for label, key in SERIES.items():
            hits = {(st, m): 0 for st in ("median", "std") for m in METHODS}
            widths: dict[tuple[str, str], list[float]] = {k: [] for k in hits}
            for seed, run in runs.items():
                a, b = halves(run, key, T)
                old = None if old_rows else ratio_intervals(a, b, rng, n_boot=OLD_BOOT)
                for stat in ("median", "std"):
                    target = truth[(key, stat)] if case == "switch" else 1.0
                    new = ratio_interval(a, b, stat, memory=MEMORY[stat])["ci"]
                    L = log_ratio(a, b, stat)
                    q = variance_time_quantile(min(a.size, b.size), MEMORY[stat])  # as the rule
                    se = ratio_interval(a, b, stat, memory=None)["se_log"]
                    forced = {"kernel": ratio_interval(a, b, stat, memory=0)["ci"],
                              "variance-time": [math.exp(L - q * se), math.exp(L + q * se)]}
                    named = [("new", new), *forced.items()]
                    if old is not None:
                        named.append(("old", old[f"{stat}_ratio_ci"]))
                    for name, ci in named:
                        hits[(stat, name)] += bool(ci[0] <= target <= ci[1])
                        widths[(stat, name)].append(math.log(ci[1] / ci[0]))
                    if (case, dur, T_s, label, stat) == ("null", 10.0, 1.0, "Keck", "median"):
                        old_ci = (old[f"{stat}_ratio_ci"] if old is not None
                                  else old_examples[seed][1])
                        examples[seed] = (math.exp(L), old_ci, new)
            for (stat, name), k in hits.items():
                if name == "old" and old_rows:
                    row = old_rows[(label, stat)]
                    results.append(row)
                    emit(json.dumps(row))
                    continue
                n = len(runs)
                lo, hi = wilson(k, n)
                target = truth[(key, stat)] if case == "switch" else 1.0
                row = {"name": "coverage", "case": case, "run_s": dur, "length_s": T_s,
                       "series": label,
                       "ratio": stat, "method": name, "true_ratio": round(target, 4),
                       "seeds": n, "covered": k, "coverage": round(k / n, 3),
                       "coverage_wilson95": [round(lo, 3), round(hi, 3)],
                       "median_log_width": round(float(np.median(widths[(stat, name)])), 4)}
                results.append(row)
                emit(json.dumps(row))
        new_examples = {k: v for k, v in examples.items() if k not in first_examples}
        stored.write_text(json.dumps({"seeds": sorted(runs), "rule": FINGERPRINT,
                                      "rows": results[first:],
                                      "examples": new_examples}))
    if figure is not None and results:
        plot(results, examples, figure)
    return results


def pooled(a: list[dict], b: list[dict]) -> list[dict]:
    """The rows of two analyses (e.g. the cache and the held-out seeds) with seeds summed."""
    other = {(r["case"], r["run_s"], r["length_s"], r["series"], r["ratio"], r["method"]): r
             for r in b}
    out = []
    for r in a:
        o = other.get((r["case"], r["run_s"], r["length_s"], r["series"], r["ratio"],
                       r["method"]))
        if o is None:
            continue
        k, n = r["covered"] + o["covered"], r["seeds"] + o["seeds"]
        lo, hi = wilson(k, n)
        out.append({**r, "seeds": n, "covered": k, "coverage": round(k / n, 3),
                    "coverage_wilson95": [round(lo, 3), round(hi, 3)],
                    "median_log_width": None})
    return out


def critical_values(emit=print) -> list[dict]:
    """The variance-time critical value at each cell's T / memory (t3 was 3.18)."""
    rows = []
    for T_s in sorted({c[2] for c in CELLS}):
        T = int(T_s * RATE)
        for stat, m in MEMORY.items():
            if m <= T:
                continue
            row = {"name": "critical_value", "length_s": T_s, "ratio": stat,
                   "T_over_memory": round(T / m, 3),
                   "T_over_tau": round(MEMORY_OVER_TAU * T / m, 2),
                   "q95": round(variance_time_quantile(T, m), 3)}
            rows.append(row)
            emit(json.dumps(row))
    return rows


def _cells(results: list[dict]) -> list[tuple[str, float, float]]:
    """(case, run length, comparison length) of the results, in the order of ``CELLS``."""
    have = {(r["case"], r["run_s"], r["length_s"]) for r in results}
    return [c for c in CELLS if c in have]


def markdown(results: list[dict], pair: tuple[str, str] = ("old", "new")) -> str:
    """The coverage table of docs/statistics.md: ``pair`` covered counts, Wilson of the second.

    Counts, not percentages: with 50 to 200 seeds per cell a rounded percentage hides
    whether, e.g., 196 or 197 of 200 covered (the 90-98 % band ends between them).
    """
    cols = [(s, st) for s in SERIES for st in ("median", "std")]
    by = {(r["case"], r["run_s"], r["length_s"], r["series"], r["ratio"], r["method"]): r
          for r in results}
    head = ["Case", "Run", "Length", "Seeds", "True ratio (median, Keck)",
            *(f"{st} {s}: covered, {pair[0]} / {pair[1]} [Wilson 95 %]" for s, st in cols)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for case, dur, T in _cells(results):
        any_row = by[(case, dur, T, "Keck", "median", "new")]
        cells_text = []
        for s, st in cols:
            old, new = by[(case, dur, T, s, st, pair[0])], by[(case, dur, T, s, st, pair[1])]
            lo, hi = new["coverage_wilson95"]
            cells_text.append(f"{old['covered']} / **{new['covered']}** "
                              f"[{lo:.2f}, {hi:.2f}]")
        lines.append(f"| {case} | {dur:g} s | {T:g} s | {any_row['seeds']} | "
                     f"{any_row['true_ratio']:.3f} | " + " | ".join(cells_text) + " |")
    return "\n".join(lines) + "\n"


def variance_time(cache: Path = CACHE, emit=print) -> list[dict]:
    """Var of the log-median (log-std) difference of adjacent blocks times block length.

    A series without memory beyond a block gives a constant; growth with the block
    length is memory longer than the block. Where it levels off is the memory of
    docs/statistics.md's rule (Keck-style RMS of the null runs).
    """
    runs = load(cache, "null", 120.0) or load(cache, "null", 10.0)
    stats = {"median": lambda b: np.log(np.median(b, axis=1)),
             "std": lambda b: np.log(np.std(b, axis=1, ddof=1))}
    out = []
    for stat, f in stats.items():
        for ell_s in (0.01, 0.1, 0.3, 1.0, 2.0, 3.0, 5.0, 10.0, 20.0, 30.0, 60.0):
            ell = int(ell_s * RATE)
            diffs = []
            for run in runs.values():
                x = run["wfs_rms_cm_nm"]
                k = x.size // ell
                if k < 2:
                    continue
                diffs += list(np.diff(f(x[: k * ell].reshape(k, ell))))
            if len(diffs) < 10:
                continue
            row = {"name": "variance_time", "stat": stat, "block_s": ell_s, "pairs": len(diffs),
                   "var_times_block_frames": round(float(np.mean(np.square(diffs)) / 2 * ell), 4)}
            out.append(row)
            emit(json.dumps(row))
    return out


def studentised(cache: Path = CACHE, emit=print, truth_cache: Path | None = None) -> list[dict]:
    """Per cell: how the kernel's and the variance-time method's standard errors fit the spread.

    For each cell, series and statistic, over its seeds: ``var_ratio``, the mean squared
    standard error of the log ratio over the mean squared error of the log ratio itself
    (1 for an unbiased variance), and ``q95``, the 95 % point of |error| / se, to set
    against the variance-time critical value (:func:`critical_values`; Student's t with
    3 dof, 3.18, before issue 16d) and against :func:`fgn_calibration`'s rows; and the
    variance-time method's covered seeds with t3 (``covered_t3``) and, in the cells where
    the rule uses it, with its critical value (``covered``).
    """
    truth = truths(truth_cache or cache)
    out = []
    for case, dur, T_s in CELLS:
        runs = load(cache, case, dur)
        if not runs or (case == "switch" and not truth):
            continue
        T = int(T_s * RATE)
        for label, key in SERIES.items():
            for stat in ("median", "std"):
                target = math.log(truth[(key, stat)]) if case == "switch" else 0.0
                err, se = [], {"kernel": [], "variance-time": []}
                q = []  # the rule's critical value at each comparison's kept frames
                for run in runs.values():
                    a, b = halves(run, key, T)
                    err.append(log_ratio(a, b, stat) - target)
                    q.append(variance_time_quantile(min(a.size, b.size), MEMORY[stat]))
                    for m, mem in (("kernel", 0), ("variance-time", None)):
                        se[m].append(ratio_interval(a, b, stat, memory=mem)["se_log"])
                e = np.abs(np.array(err))
                row = {"name": "studentised", "case": case, "run_s": dur, "length_s": T_s,
                       "series": label, "ratio": stat, "seeds": e.size,
                       "rms_error_log": round(float(np.sqrt(np.mean(e**2))), 4)}
                for m, v in se.items():
                    v = np.array(v)
                    row[m] = {"var_ratio": round(float(np.mean(v**2) / np.mean(e**2)), 2),
                              "q95": round(float(np.quantile(e / v, 0.95)), 2)}
                vt = np.array(se["variance-time"])
                row["variance-time"]["covered_t3"] = int(np.sum(e <= stats_t.ppf(0.975, 3) * vt))
                if MEMORY[stat] > T:  # the rule's variance-time cells: before / after 16d
                    row["variance-time"]["covered"] = int(np.sum(e <= np.array(q) * vt))
                out.append(row)
                emit(json.dumps(row))
    return out


#: Hurst exponents of the fGn check: H = 0.5 is no memory beyond a frame, H -> 1 memory
#: that never ends; the variance-time slope of block means is 2 H - 2 (Beran 1994, Sec. 2.3).
FGN_H = (0.5, 0.6, 0.7, 0.8, 0.9, 0.95)


def fgn_calibration(emit=print, T: int = 1024, draws: int = 1000) -> list[dict]:
    """Coverage of the variance-time interval on exact long-memory nulls (docs/statistics.md).

    Two adjacent ``T``-frame halves of ``100 + fGn(H)`` (true ratio 1), ``2 draws`` pairs
    per H, through :func:`ratio_interval` with no memory (the variance-time method, as a
    segment shorter than its memory gets), its standard error with Student's t3 as the
    critical value (the method before issue 16d: this measures the variance estimate).
    Fractional Gaussian noise is self-similar: the variance-time relation of its block
    means (and so, asymptotically, of block medians: Hermite rank 1) is exactly the power
    law the method extrapolates, so the median rows measure the method's own calibration
    as a function of the memory (H) alone. The
    squared deviations behind the std have Hermite rank 2: memory 2 H - 1 for H > 3/4
    and none below (Taqqu 1975), so the std rows see less memory at the same H. Also
    ``var_ratio``, mean estimated variance of the log ratio over its variance across the
    pairs, and ``q95``, the 95 % point of |log ratio| / se (t with 3 dof: 3.18).
    """
    rows = []
    for H in FGN_H:
        x = 100.0 + fgn(2 * T, H, draws, np.random.default_rng([16, int(round(H * 100))]))
        for stat in ("median", "std"):
            L, se = [], []
            for pair in x:
                r = ratio_interval(pair[:T], pair[T:], stat, memory=None)
                L.append(log_ratio(pair[:T], pair[T:], stat))
                se.append(r["se_log"])
            L, se = np.array(L), np.array(se)
            q = float(stats_t.ppf(0.975, 3))
            k = int(np.sum(np.abs(L) <= q * se))
            lo, hi = wilson(k, L.size)
            row = {"name": "fgn_calibration", "H": H, "stat": stat, "frames": T, "pairs": L.size,
                   "covered": k, "coverage": round(k / L.size, 3),
                   "coverage_wilson95": [round(lo, 3), round(hi, 3)],
                   "var_ratio": round(float(np.mean(se**2) / np.mean(L**2)), 2),
                   "q95": round(float(np.quantile(np.abs(L) / se, 0.95)), 2)}
            rows.append(row)
            emit(json.dumps(row))
    return rows


def plot(results: list[dict], examples: dict, path: Path) -> None:
    """Coverage per cell (old vs new, Wilson bars, the 90-98 % band) and 1 s null intervals."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 8.5), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2)
    cells = _cells(results)
    names = [f"{c}\n{t:g} s of {d:g}" for c, d, t in cells]
    for ax, (label, stat) in zip(axes.flat[:3], (("Keck", "median"), ("Keck", "std"),
                                                 ("every mode", "median")), strict=True):
        ax.axhspan(0.90, 0.98, color="0.9", label="90-98 % (target)")
        ax.axhline(0.95, color="0.5", lw=0.8)
        for k, (method, colour) in enumerate((("old", "tab:red"), ("new", "tab:blue"))):
            rows = {(r["case"], r["run_s"], r["length_s"]): r for r in results
                    if r["series"] == label and r["ratio"] == stat and r["method"] == method}
            x = np.arange(len(cells)) + (k - 0.5) * 0.3
            y = [rows[c]["coverage"] if c in rows else np.nan for c in cells]
            err = np.array([[y_ - rows[c]["coverage_wilson95"][0],
                             rows[c]["coverage_wilson95"][1] - y_] if c in rows else [0, 0]
                            for c, y_ in zip(cells, y, strict=True)]).T
            ax.errorbar(x, y, yerr=err, fmt="o", color=colour, capsize=2,
                        label={"old": "moving-block bootstrap (old)",
                               "new": "new: variance-time if T < memory, else kernel"}[method])
        ax.set_xticks(np.arange(len(cells)), names, fontsize=6, rotation=90)
        ax.set_ylim(0.3, 1.02)
        ax.set_ylabel("coverage of the 95 % interval")
        ax.set_title(f"{stat} ratio, {label} RMS")
        ax.legend(fontsize=7, loc="lower right")
    ax = axes.flat[3]
    seeds = sorted(examples, key=lambda s: examples[s][0])
    for j, s in enumerate(seeds):
        r, old, new = examples[s]
        ax.plot([j - 0.15] * 2, old, color="tab:red", lw=1.2)
        ax.plot([j + 0.15] * 2, new, color="tab:blue", lw=1.2)
        ax.plot(j, r, "k.", ms=3)
    ax.axhline(1.0, color="0.3", lw=0.8)
    ax.set_xlabel("seed (sorted by ratio)")
    ax.set_ylabel("median ratio ref/seg (Keck)")
    ax.set_title("null g04, 1 s halves: old (red) and new (blue) 95 % intervals")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def bench_coverage(args) -> None:
    """Simulate (resumable caches) and analyse; prints the run times.

    With ``args.heldout`` (a folder) also the held-out seeds (``coverage_sim.simulate_heldout``):
    their tables alone, then pooled with the cache's.
    """
    from coverage_sim import simulate, simulate_heldout

    cache = Path(getattr(args, "cache", None) or CACHE)
    heldout = getattr(args, "heldout", None)

    def log(m):
        print(json.dumps({"name": "coverage_sim", "log": m}), flush=True)

    t0 = time.perf_counter()
    with threadpool_limits(1):
        if not getattr(args, "analyse", False):
            simulate(cache, log=log)
            if heldout:
                simulate_heldout(Path(heldout), log=log)
        t1 = time.perf_counter()
        variance_time(cache)
        fgn_calibration()
        critical_values()
        studentised(cache)
        results = analyse(cache)
        if heldout:
            studentised(Path(heldout), truth_cache=cache)
            held = analyse(Path(heldout), figure=None, truth_cache=cache)
    print(markdown(results), flush=True)
    print(markdown(results, ("kernel", "variance-time")), flush=True)
    if heldout:
        print("held-out seeds:\n" + markdown(held), flush=True)
        both = pooled(results, held)
        print("cache and held-out seeds:\n" + markdown(both), flush=True)
        print(markdown(both, ("kernel", "variance-time")), flush=True)
    t2 = time.perf_counter()
    print(json.dumps({"name": "coverage_time", "simulate_s": round(t1 - t0, 1),
                      "analyse_s": round(t2 - t1, 1)}), flush=True)


if __name__ == "__main__":
    import argparse
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    p = argparse.ArgumentParser()
    p.add_argument("--cache", type=Path, default=CACHE)
    p.add_argument("--analyse", action="store_true", help="analyse the cache only")
    p.add_argument("--heldout", type=Path, default=None,
                   help=f"also the held-out seeds, in this folder (e.g. {HELDOUT})")
    bench_coverage(p.parse_args())
