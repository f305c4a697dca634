"""Synthetic telemetry with known statistics, for tests and write-speed benchmarks.

Per segment the RMS series are Gaussian with a chosen mean and spread, so a test knows
the medians and standard deviations the metrics must find.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from aoctl.sim.telemetry import TelemetryBlock


def fake_segments(
    n_frames: int, at: Sequence[float] = (0.0, 0.5), controllers: Sequence[str] = ("int", "eof"),
    drop_frames: int = 0, settings: Sequence[dict] | None = None,
) -> list[dict[str, Any]]:
    """Segments starting at fractions ``at`` of the dataset, each compared to the one before."""
    starts = [int(round(a * n_frames)) for a in at]
    stops = [*starts[1:], n_frames]
    return [
        {"index": i, "label": f"{c}{i}", "controller": c, "start": s, "stop": e,
         "drop_frames": drop_frames if i else 0, "compare_to": i - 1 if i else None,
         "settings": dict(settings[i]) if settings else {"kind": c}}
        for i, (c, s, e) in enumerate(zip(controllers, starts, stops, strict=True))
    ]


def fake_blocks(
    segments: Sequence[dict[str, Any]], rms: Sequence[tuple[float, float]], *,
    block_frames: int = 1000, frame_rate_hz: float = 1000.0, seed: int = 0,
    n_actuators: int = 0, command_every: int = 10, map_shape: tuple[int, int] | None = None,
    map_every: int = 100,
) -> Iterator[TelemetryBlock]:
    """Blocks covering ``segments``; segment ``i`` has WFS RMS ~ N(rms[i][0], rms[i][1]) nm."""
    rng = np.random.default_rng(seed)
    n = segments[-1]["stop"]
    seg = np.zeros(n, np.int16)
    dropped = np.zeros(n, bool)
    wfs = np.empty(n, np.float32)
    for s, (mu, sigma) in zip(segments, rms, strict=True):
        a, b = s["start"], s["stop"]
        seg[a:b] = s["index"]
        dropped[a:a + s.get("drop_frames", 0)] = True
        wfs[a:b] = rng.normal(mu, sigma, b - a)
    for a in range(0, n, block_frames):
        b = min(n, a + block_frames)
        frame = np.arange(a, b, dtype=np.int64)
        pupil = (wfs[a:b] * 1.3).astype(np.float32)
        pupil[frame % 50 != 0] = np.nan  # the fitting error is sampled, NaN in between
        block = TelemetryBlock(
            frame=frame, time_s=frame / frame_rate_hz,
            series={
                "wfs_rms_nm": wfs[a:b].copy(),
                "wfs_rms_cm_nm": (wfs[a:b] * 0.9).astype(np.float32),
                "true_rms_controlled_nm": (wfs[a:b] * 1.1).astype(np.float32),
                "true_rms_dm_nm": (wfs[a:b] * 1.2).astype(np.float32),
                "true_rms_pupil_nm": pupil,
                "r0_m": np.full(b - a, 0.16, np.float32),
            },
            segment=seg[a:b].copy(), dropped=dropped[a:b].copy(),
        )
        if n_actuators:
            cf = frame[frame % command_every == 0]
            block.command_frame = cf
            block.commands = rng.normal(0, 50, (cf.size, n_actuators)).astype(np.float32)
        if map_shape:
            mf = frame[frame % map_every == 0]
            maps = rng.normal(0, 30, (mf.size, *map_shape)).astype(np.float32)
            maps[:, 0, 0] = np.nan  # outside the pupil
            block.map_frame, block.dm_maps, block.residual_maps = mf, maps, maps * 0.5
        yield block


def write_fake_h5(
    path: str | Path, datasets: dict[str, tuple[list[dict], list[tuple[float, float]]]], *,
    run_attrs: dict[str, Any] | None = None, seed: int = 0, status: str = "complete",
) -> Path:
    """A ``telemetry.h5`` holding ``datasets``: name -> (segments, per-segment (mean, std))."""
    from aoctl.record.hdf5 import HDF5Recorder

    with HDF5Recorder(path, run_attrs or {"plan": "fake", "seed": seed}) as rec:
        for k, (name, (segments, rms)) in enumerate(datasets.items()):
            rec.begin_dataset(name, {"index": k}, segments[-1]["stop"], segments)
            for block in fake_blocks(segments, rms, seed=seed + k):
                rec.write(block)
            rec.end_dataset(status)
        rec.close(status)
    return Path(path)
