"""Figures: PNGs are written, and shading follows the schedule (spans, not pixels)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from aoctl.figures import (
    binned_median,
    dropped_spans,
    frame_times,
    plot_rms_pdfs,
    plot_rms_timeseries,
    shading_spans,
)
from aoctl.record.fake import fake_segments, write_fake_h5


def test_shading_covers_the_segments_after_the_switch() -> None:
    segments = fake_segments(60_000, drop_frames=300)  # integrator, EOF from half way
    (span,) = shading_spans(segments, t_start=0.0, dt=1e-3)
    assert (span.t0, span.t1) == pytest.approx((30.0, 60.0))
    assert span.label == "eof1 (eof)"


def test_shading_only_marks_controllers_other_than_the_baseline() -> None:
    segments = fake_segments(9000, at=(0, 1 / 3, 2 / 3), controllers=("int", "eof", "int"))
    spans = shading_spans(segments, t_start=100.0, dt=2e-3)
    assert len(spans) == 1 and (spans[0].t0, spans[0].t1) == pytest.approx((106.0, 112.0))
    assert shading_spans([], 0.0, 1e-3) == []


def test_frame_times_and_dropped_spans() -> None:
    frame = np.arange(500, 1000)
    time_s = 3600.0 + frame / 1000.0
    t0, dt = frame_times(frame, time_s)
    assert (t0, dt) == pytest.approx((3600.0, 1e-3))
    dropped = np.zeros(500, bool)
    dropped[10:20] = dropped[-5:] = True
    spans = np.array(dropped_spans(time_s, dropped, dt))
    expected = [[time_s[10], time_s[19] + dt], [time_s[-5], time_s[-1] + dt]]
    np.testing.assert_allclose(spans, expected)


def test_binned_median() -> None:
    t = np.arange(10.0)
    v = np.array([1, 2, 30, 4, 5, 60, 7, 8, 90, 100.0])
    tb, med, lo, hi = binned_median(t, v, 3)
    np.testing.assert_allclose(tb, [1, 4, 7])
    np.testing.assert_allclose(med, [2, 5, 8])
    np.testing.assert_allclose(hi, [30, 60, 90])


def test_pngs_are_written(tmp_path: Path) -> None:
    h5 = write_fake_h5(tmp_path / "t.h5", {
        "0": (fake_segments(20_000, drop_frames=300), [(100, 10), (80, 5)]),
        "1": (fake_segments(10_000, at=(0, 0.3, 0.6), controllers=("int", "eof", "int")),
              [(100, 10), (80, 5), (100, 10)]),
    })
    paths = [plot_rms_timeseries(h5, tmp_path / "rms.png"),
             plot_rms_pdfs(h5, tmp_path / "pdf.png")]
    for path in paths:
        assert path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert path.stat().st_size > 20_000
