"""Optical gains per segment, from the diffractive pyramid's probes in ``telemetry.h5``.

For every segment of a dataset: the mean and standard deviation over the probes taken
inside it (outside dropped frames) of g per probed KL mode, and g averaged over modes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from aoctl.record.read import list_datasets, read_dataset


def segment_gains(data: dict[str, Any]) -> list[dict[str, Any]]:
    """Per segment: ``modes``, ``mean``, ``std`` (per mode), ``probes``, ``mean_all``."""
    frames, gains, modes = data["gain_frame"], data["optical_gains"], data["gain_modes"]
    out = []
    for seg in data["segments"]:
        start = seg["start"] + seg["drop_frames"]
        sel = (frames >= start) & (frames < seg["stop"])
        entry: dict[str, Any] = {"segment_index": seg["index"], "label": seg["label"],
                                 "probes": int(sel.sum())}
        if sel.any():
            cols = modes[sel][0] >= 0
            g = gains[sel][:, cols].astype(float)
            entry.update(modes=modes[sel][0][cols].tolist(), mean=g.mean(axis=0).tolist(),
                         std=g.std(axis=0).tolist(), mean_all=float(g.mean()))
        out.append(entry)
    return out


def optical_gain_table(h5: str | Path) -> dict[str, list[dict[str, Any]]]:
    """dataset -> per-segment gains, for the datasets that probed optical gains."""
    table = {}
    for name in list_datasets(h5):
        data = read_dataset(h5, name)
        if data["gain_frame"].size:
            table[name] = segment_gains(data)
    return table


def plot_optical_gains(table: dict[str, list[dict[str, Any]]], path: str | Path) -> Path | None:
    """g against KL mode index, one panel per dataset, one line per segment (+-1 std)."""
    if not table:
        return None
    fig = Figure(figsize=(6.4, 2.8 * len(table)), constrained_layout=True)
    FigureCanvasAgg(fig)
    for k, (name, segs) in enumerate(table.items()):
        ax = fig.add_subplot(len(table), 1, k + 1)
        for seg in segs:
            if not seg["probes"]:
                continue
            m = np.asarray(seg["modes"]) + 1
            ax.errorbar(m, seg["mean"], yerr=seg["std"], marker="o", ms=3, capsize=2,
                        label=f"{seg['label']} ({seg['probes']} probes)")
        ax.axhline(1.0, color="0.6", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("KL mode (1 = tip)")
        ax.set_ylabel("optical gain g")
        ax.set_title(f"{name}: pyramid optical gains under the closed-loop residual")
        ax.legend(fontsize="small")
    out = Path(path)
    fig.savefig(out, dpi=110)
    return out
