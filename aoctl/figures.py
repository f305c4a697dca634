"""Run figures from ``telemetry.h5``: RMS time series with switch shading, and RMS PDFs.

Uses matplotlib ``Figure`` objects directly (Agg canvas, no pyplot state). Like the
paper's Fig. 1 and Fig. 5: segments whose controller differs from the dataset's first
(baseline) controller are shaded orange, dropped frames grey.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from aoctl.record.read import list_datasets, read_dataset

SWITCH_COLOR = "tab:orange"
BASE_COLOR = "tab:blue"
DROP_COLOR = "0.6"
LINESTYLES = ("-", "--", ":", "-.")
BIN_S = 0.01  # median per 10 ms bin
MAX_POINTS = 5000  # wider bins beyond this many points per panel


@dataclass(frozen=True)
class Span:
    """A shaded interval [t0, t1) in seconds with its legend text."""

    t0: float
    t1: float
    label: str


def frame_times(frame: np.ndarray, time_s: np.ndarray) -> tuple[float, float]:
    """Time of frame 0 and the frame period, from a dataset's ``frame`` and ``time_s``."""
    if time_s.size == 0:
        return 0.0, 1.0
    dt = float(np.median(np.diff(time_s))) if time_s.size > 1 else 1.0
    return float(time_s[0]) - float(frame[0]) * dt, dt


def shading_spans(segments: Sequence[dict[str, Any]], t_start: float, dt: float) -> list[Span]:
    """Spans of the segments run by a controller other than the first segment's.

    Frame k of the dataset is at ``t_start + k * dt``; a span covers its segment's frames
    [start, stop), labelled ``label (controller)``.
    """
    if not segments:
        return []
    baseline = segments[0]["controller"]
    return [
        Span(t_start + s["start"] * dt, t_start + s["stop"] * dt,
             f"{s['label']} ({s['controller']})" if s["label"] != s["controller"] else s["label"])
        for s in segments
        if s["controller"] != baseline and s["stop"] > s["start"]
    ]


def dropped_spans(time_s: np.ndarray, dropped: np.ndarray, dt: float) -> list[tuple[float, float]]:
    """Contiguous runs of dropped frames as [t0, t1) intervals."""
    d = np.asarray(dropped, bool)
    if not d.any():
        return []
    edges = np.diff(np.concatenate(([0], d.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(float(time_s[a]), float(time_s[b - 1]) + dt)
            for a, b in zip(starts, stops, strict=True)]


def binned_median(t: np.ndarray, v: np.ndarray, frames_per_bin: int) -> tuple[np.ndarray, ...]:
    """Bin centres, median, min and max of ``v`` over bins of ``frames_per_bin`` frames."""
    nb = v.size // frames_per_bin
    if nb == 0 or frames_per_bin == 1:
        return t, v, v, v
    cut = nb * frames_per_bin
    vb = v[:cut].reshape(nb, frames_per_bin)
    tb = t[:cut].reshape(nb, frames_per_bin).mean(axis=1)
    with np.errstate(all="ignore"):
        median = np.nanmedian(vb, axis=1) if np.isnan(vb).any() else np.median(vb, axis=1)
        return tb, median, np.nanmin(vb, axis=1), np.nanmax(vb, axis=1)


def plot_rms_timeseries(h5_path: str | Path, out_png: str | Path) -> Path:
    """One panel per dataset: WFS-measured RMS [nm] against time, switches shaded."""
    names = list_datasets(h5_path)
    fig = Figure(figsize=(10, 1.0 + 2.2 * max(1, len(names))), layout="constrained")
    axes = fig.subplots(max(1, len(names)), 1, squeeze=False)[:, 0]
    for ax, name in zip(axes, names, strict=False):
        d = read_dataset(h5_path, name, maps=False)
        t, v = d["time_s"], d["series"]["wfs_rms_nm"].astype(np.float64)
        t_start, dt = frame_times(d["frame"], t)
        per_bin = max(1, round(BIN_S / dt), int(np.ceil(v.size / MAX_POINTS)))
        tb, med, lo, hi = binned_median(t, v, per_bin)
        for span in shading_spans(d["segments"], t_start, dt):
            ax.axvspan(span.t0, span.t1, color=SWITCH_COLOR, alpha=0.25, lw=0, label=span.label)
        for a, b in dropped_spans(t, d["dropped"], dt):
            ax.axvspan(a, b, color=DROP_COLOR, alpha=0.6, lw=0)
        ax.fill_between(tb, lo, hi, color=BASE_COLOR, alpha=0.2, lw=0)
        ax.plot(tb, med, color=BASE_COLOR, lw=0.8,
                label=f"WFS RMS, median per {per_bin * dt * 1e3:.0f} ms")
        ax.set_title(f"dataset {name} ({d['status']})", loc="left", fontsize=9)
        ax.set_ylabel("RMS WFE [nm]")
        ax.legend(loc="upper right", fontsize=7)
    if not names:
        axes[0].text(0.5, 0.5, "no datasets", ha="center", transform=axes[0].transAxes)
    axes[-1].set_xlabel("time [s]")
    return _save(fig, out_png)


def plot_rms_pdfs(h5_path: str | Path, out_png: str | Path) -> Path:
    """One panel per dataset: PDF of WFS-measured RMS per segment (non-dropped frames)."""
    names = list_datasets(h5_path)
    cols = min(4, max(1, len(names)))
    rows = max(1, -(-len(names) // cols))
    fig = Figure(figsize=(3.2 * cols, 2.6 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, name in zip(axes, names, strict=False):
        d = read_dataset(h5_path, name, maps=False)
        v = d["series"]["wfs_rms_nm"].astype(np.float64)
        keep = ~d["dropped"] & np.isfinite(v)
        if keep.any():
            bins = np.linspace(*np.percentile(v[keep], [0.5, 99.5]), 60)
            baseline = d["segments"][0]["controller"] if d["segments"] else None
            seen: dict[str, int] = {}
            for seg in d["segments"]:
                sel = v[keep & (d["segment"] == seg["index"])]
                if sel.size < 2:
                    continue
                color = BASE_COLOR if seg["controller"] == baseline else SWITCH_COLOR
                style = LINESTYLES[seen.get(color, 0) % len(LINESTYLES)]
                seen[color] = seen.get(color, 0) + 1
                ax.hist(sel, bins=bins, density=True, histtype="step", lw=1.2, color=color,
                        ls=style, label=f"{seg['label']}: median {np.median(sel):.0f} nm")
        ax.set_title(f"dataset {name}", loc="left", fontsize=9)
        ax.set_xlabel("RMS WFE [nm]")
        ax.set_ylabel("PDF")
        ax.legend(fontsize=7)
    for ax in axes[len(names):]:
        ax.set_axis_off()
    return _save(fig, out_png)


def _save(fig: Figure, out_png: str | Path) -> Path:
    out = Path(out_png)
    FigureCanvasAgg(fig)
    fig.savefig(out, dpi=110)
    return out
