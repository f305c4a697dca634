"""Contrast figures like the paper's Figs. 5-6 and its appendix (Agg canvas, no pyplot).

``plot_contrast_curves``: left, the Student-t corrected 5-sigma contrast per segment
(median over its exposures, 16-84 % band); right, the median raw noise curves (the
paper's daytime figures). ``plot_contrast_gain``: reference / segment per compared pair,
with its bootstrap band; > 1 means the later segment is better.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .ratios import gain_curve
from .session import RATIO_SEPARATIONS, ScienceResults

CONTROL_RADIUS_LOD = 10.0


def _save(fig: Figure, out_png: str | Path) -> Path:
    out = Path(out_png)
    FigureCanvasAgg(fig)
    fig.savefig(out, dpi=110)
    return out


def plot_contrast_curves(results: ScienceResults, out_png: str | Path,
                         sigma: float = 5.0) -> Path:
    """Contrast and median raw noise curves of every segment with exposures."""
    fig = Figure(figsize=(11, 4.2))
    ax_c, ax_n = fig.subplots(1, 2)
    seps = results.separations_lod
    for i in range(len(results.segment_labels)):
        s = results.segment(i)
        if not s["n_exposures"]:
            continue
        label = f"{s['label']} ({s['n_exposures']} exp, SR {s['strehl_median']:.2f})"
        line, = ax_c.semilogy(seps, s["contrast"], label=label)
        lo, hi = np.percentile(s["contrast_curves"], [16, 84], axis=0)
        ax_c.fill_between(seps, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
        ax_n.semilogy(seps, s["median_noise"], color=line.get_color(), label=s["label"])
    for ax, title in ((ax_c, f"{sigma:g}-sigma contrast (Student-t corrected)"),
                      (ax_n, "median raw noise (1 sigma)")):
        ax.axvline(CONTROL_RADIUS_LOD, color="0.5", ls=":", lw=1)
        ax.set_xlabel(f"separation [lambda/D at {results.wavelength_nm / 1000:.2f} um]")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    ax_c.set_ylabel("contrast")
    ax_n.set_ylabel("noise / off-axis FWHM-aperture flux")
    ax_c.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, out_png)


def plot_contrast_gain(results: ScienceResults, pairs: Sequence[tuple[int, int]],
                       out_png: str | Path, rng: np.random.Generator | None = None,
                       n_boot: int = 500) -> Path:
    """Contrast gain (reference / segment) vs separation, one panel per pair."""
    pairs = list(pairs)
    cols = max(1, min(2, len(pairs)))
    rows = max(1, -(-len(pairs) // cols))
    fig = Figure(figsize=(5.5 * cols, 3.8 * rows))
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax, (ref, seg) in zip(axes, pairs, strict=False):
        g = gain_curve(results, ref, seg, rng, n_boot)
        x = g["separations_lod"]
        ax.plot(x, g["gain"], color="tab:orange")
        if np.isfinite(g["lo"]).any():
            ax.fill_between(x, g["lo"], g["hi"], color="tab:orange", alpha=0.25, lw=0,
                            label="95% bootstrap interval")
        ax.plot(RATIO_SEPARATIONS, np.interp(RATIO_SEPARATIONS, x, g["gain"]), "o",
                color="tab:orange", ms=4)
        ax.axhline(1.0, color="0.3", lw=1)
        ax.axvline(CONTROL_RADIUS_LOD, color="0.5", ls=":", lw=1)
        ax.set_title(f"{results.segment_labels[ref]} / {results.segment_labels[seg]}",
                     fontsize=10)
        ax.set_xlabel("separation [lambda/D]")
        ax.set_ylabel("contrast gain")
        ax.grid(True, alpha=0.3)
        if np.isfinite(g["lo"]).any():
            ax.legend(fontsize=7)
    for ax in axes[len(pairs):]:
        ax.set_axis_off()
    fig.tight_layout()
    return _save(fig, out_png)


__all__ = ["plot_contrast_curves", "plot_contrast_gain"]
