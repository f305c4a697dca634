"""Linear against diffractive pyramid on one plan: the figure of docs/physics.md, section 3b.

    aoctl run experiments/sensors-linear-vs-pyramid.yaml --out runs
    aoctl run experiments/sensors-linear-vs-pyramid.yaml --out runs system.wfs.model=pyramid \
        system.wfs.optical_gains.every=500
    python docs/physics-figures/compare_sensors.py runs/<linear> runs/<pyramid> [runs/<ogc>]

Writes ``sensors_rms.png`` next to this script: for each dataset, the true whole-pupil
residual RMS (medians over 100 ms, the predictor's period shaded) of every run, and the
pyramid's probed optical gains against KL mode per segment.
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from aoctl.metrics.optical_gains import segment_gains  # noqa: E402
from aoctl.record.read import list_datasets, read_dataset  # noqa: E402

LABELS = ("linear", "pyramid", "pyramid, gains compensated")


def _binned(t: np.ndarray, v: np.ndarray, width_s: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    edges = np.arange(t[0], t[-1] + width_s, width_s)
    idx = np.digitize(t, edges) - 1
    ok = np.isfinite(v)
    med = np.array([np.median(v[(idx == i) & ok]) if np.any((idx == i) & ok) else np.nan
                    for i in range(edges.size - 1)])
    return edges[:-1] + width_s / 2, med


def main(runs: list[Path]) -> None:
    h5s = [r / "telemetry.h5" for r in runs]
    names = list_datasets(h5s[0])
    fig, axes = plt.subplots(len(names), 2, figsize=(11, 3.2 * len(names)),
                             gridspec_kw={"width_ratios": [2.2, 1]}, squeeze=False)
    for row, name in enumerate(names):
        ax, ax_g = axes[row]
        for h5, label in zip(h5s, LABELS, strict=False):
            d = read_dataset(h5, name)
            t = d["time_s"] - d["time_s"][0]
            keep = ~d["dropped"]
            tb, med = _binned(t[keep], d["series"]["true_rms_pupil_nm"][keep])
            ax.plot(tb, med, lw=1.0, label=label)
            gains = segment_gains(d) if d["gain_frame"].size else []
            for seg, style in zip(gains, ("o-", "s--"), strict=False):
                if seg["probes"]:
                    ax_g.plot(np.asarray(seg["modes"]) + 1, seg["mean"], style, ms=3,
                              label=f"{label}: {seg['label']}")
        d = read_dataset(h5s[0], name, maps=False)
        dt = float(np.median(np.diff(d["time_s"])))
        for seg in d["segments"][1:]:
            ax.axvspan(seg["start"] * dt, seg["stop"] * dt, color="tab:orange", alpha=0.12,
                       label=seg["label"])
        ax.set_xlabel("time [s]")
        ax.set_ylabel("true pupil residual RMS [nm]")
        ax.set_title(f"{name}: integrator, then the shaded predictor")
        ax.legend(fontsize="small")
        ax_g.axhline(1.0, color="0.6", lw=0.8)
        ax_g.set_xscale("log")
        ax_g.set_xlabel("KL mode (1 = tip)")
        ax_g.set_ylabel("optical gain g")
        ax_g.set_title("pyramid optical gains")
        if ax_g.lines[1:]:
            ax_g.legend(fontsize="x-small")
    fig.tight_layout()
    out = Path(__file__).with_name("sensors_rms.png")
    fig.savefig(out, dpi=110)
    print(out)


if __name__ == "__main__":
    main([Path(p) for p in sys.argv[1:]])
