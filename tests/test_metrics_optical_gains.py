"""Per-segment optical gains from the probe records."""

from __future__ import annotations

import numpy as np

from aoctl.metrics.optical_gains import plot_optical_gains, segment_gains


def _data():
    segs = [{"index": 0, "label": "int", "start": 0, "stop": 1000, "drop_frames": 0},
            {"index": 1, "label": "eof", "start": 1000, "stop": 2000, "drop_frames": 100}]
    frames = np.array([0, 500, 1000, 1500])  # the probe at 1000 falls in dropped frames
    gains = np.array([[0.9, 0.7, np.nan], [0.8, 0.5, np.nan],
                      [0.1, 0.1, np.nan], [0.95, 0.85, np.nan]], np.float32)
    modes = np.array([[0, 9, -1]] * 4, np.int32)
    return {"segments": segs, "gain_frame": frames, "optical_gains": gains, "gain_modes": modes}


def test_segment_gains_average_probes_inside_each_segment(tmp_path):
    out = segment_gains(_data())
    assert [s["probes"] for s in out] == [2, 1]
    assert out[0]["modes"] == [0, 9]  # the -1 padding column is dropped
    np.testing.assert_allclose(out[0]["mean"], [0.85, 0.6], rtol=1e-6)
    np.testing.assert_allclose(out[0]["std"], [0.05, 0.1], rtol=1e-5)
    np.testing.assert_allclose(out[1]["mean"], [0.95, 0.85], rtol=1e-6)  # not the dropped 0.1
    assert abs(out[1]["mean_all"] - 0.9) < 1e-6
    png = plot_optical_gains({"d": out}, tmp_path / "og.png")
    assert png is not None and png.stat().st_size > 0
    assert plot_optical_gains({}, tmp_path / "none.png") is None
