"""HDF5 recorder: round trip, attributes and status, crash safety under SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

import aoctl
from aoctl.record.fake import fake_blocks, fake_segments
from aoctl.record.hdf5 import HDF5Recorder
from aoctl.record.read import list_datasets, read_dataset, read_run_attrs
from aoctl.sim.telemetry import SERIES_UNITS

RUN_ATTRS = {"plan": "test-plan", "seed": 7, "aoctl_version": "0.1.0",
             "config": {"system": {"diameter_m": 10.0}, "datasets": ["0"]}}


def _three_blocks() -> tuple[list[dict], list]:
    segments = fake_segments(3000, drop_frames=20)
    blocks = list(fake_blocks(segments, [(100, 10), (80, 5)], n_actuators=12,
                              map_shape=(5, 6), seed=3))
    assert len(blocks) == 3
    return segments, blocks


def test_round_trip_three_blocks(tmp_path: Path) -> None:
    segments, blocks = _three_blocks()
    path = tmp_path / "telemetry.h5"
    with HDF5Recorder(path, RUN_ATTRS) as rec:
        rec.begin_dataset("0", {"gain": 0.3, "controllers": {"int": {"gain": 0.3}}}, 3000, segments)
        for block in blocks:
            rec.write(block)
        rec.end_dataset("complete")

    d = read_dataset(path, "0")
    np.testing.assert_array_equal(d["frame"], np.concatenate([b.frame for b in blocks]))
    np.testing.assert_array_equal(d["time_s"], np.concatenate([b.time_s for b in blocks]))
    np.testing.assert_array_equal(d["segment"], np.concatenate([b.segment for b in blocks]))
    np.testing.assert_array_equal(d["dropped"], np.concatenate([b.dropped for b in blocks]))
    for name in SERIES_UNITS:
        np.testing.assert_array_equal(
            d["series"][name], np.concatenate([b.series[name] for b in blocks])
        )
        assert d["units"][name] == SERIES_UNITS[name]
    for key in ("command_frame", "commands", "map_frame", "dm_maps", "residual_maps"):
        np.testing.assert_array_equal(d[key], np.concatenate([getattr(b, key) for b in blocks]))
    assert d["commands"].shape == (300, 12) and d["dm_maps"].shape == (30, 5, 6)
    assert d["status"] == "complete" and d["frames_written"] == 3000 and d["n_frames"] == 3000
    assert d["attrs"] == {"gain": 0.3, "controllers": {"int": {"gain": 0.3}}}
    assert [s["compare_to"] for s in d["segments"]] == [None, 0]
    assert d["segments"][1] | {"settings": None} == {
        "index": 1, "label": "eof1", "controller": "eof", "start": 1500, "stop": 3000,
        "drop_frames": 20, "compare_to": 0, "settings": None,
    }

    attrs = read_run_attrs(path)
    assert attrs["status"] == "complete"
    assert {k: attrs[k] for k in RUN_ATTRS} == RUN_ATTRS
    with h5py.File(path, "r") as f:  # the resolved config is JSON text for any HDF5 reader
        assert json.loads(f.attrs["config"]) == RUN_ATTRS["config"]
        g = f["datasets/0"]
        assert g["wfs_rms_nm"].dtype == np.float32 and g["wfs_rms_nm"].chunks == (4096,)
        assert g["frame"].dtype == np.int64 and g["segment"].dtype == np.int16
        assert g["wfs_rms_nm"].compression is None and f.libver[0] == "earliest"


def test_datasets_keep_recording_order_and_status(tmp_path: Path) -> None:
    path = tmp_path / "t.h5"
    segments = fake_segments(200)
    rec = HDF5Recorder(path, {"plan": "p"})
    for name, status in (("10", "complete"), ("2", "failed")):
        rec.begin_dataset(name, {}, 200, segments)
        for block in fake_blocks(segments, [(1, 0.1), (1, 0.1)], block_frames=100):
            rec.write(block)
        rec.end_dataset(status)
    rec.close("incomplete")
    assert list_datasets(path) == ["10", "2"]
    assert read_dataset(path, "2", maps=False)["status"] == "failed"
    assert read_run_attrs(path)["status"] == "incomplete"


@pytest.mark.parametrize(("exc", "status"), [(RuntimeError, "failed"),
                                             (KeyboardInterrupt, "incomplete")])
def test_context_manager_marks_interrupted_runs(tmp_path: Path, exc: type, status: str) -> None:
    path = tmp_path / "t.h5"
    segments = fake_segments(100)
    with pytest.raises(exc), HDF5Recorder(path, {"plan": "p"}) as rec:
        rec.begin_dataset("0", {}, 100, segments)
        rec.write(next(fake_blocks(segments, [(1, 0.1), (1, 0.1)])))
        raise exc()
    assert read_run_attrs(path)["status"] == status
    assert read_dataset(path, "0")["status"] == status


def test_rejects_bad_blocks_and_lifecycle_misuse(tmp_path: Path) -> None:
    segments = fake_segments(100)
    block = next(fake_blocks(segments, [(1, 0.1), (1, 0.1)]))
    with HDF5Recorder(tmp_path / "t.h5", {}) as rec:
        with pytest.raises(RuntimeError, match="begin_dataset"):
            rec.write(block)
        rec.begin_dataset("0", {}, 100, segments)
        del block.series["r0_m"]
        with pytest.raises(ValueError, match="r0_m"):
            rec.write(block)
        with pytest.raises(ValueError, match="status"):
            rec.end_dataset("done")


_WRITER = """
import sys
from aoctl.record.fake import fake_blocks, fake_segments
from aoctl.record.hdf5 import HDF5Recorder
segments = fake_segments(2_000_000)
rec = HDF5Recorder(sys.argv[1], {"plan": "killed"})
rec.begin_dataset("0", {}, 2_000_000, segments)
for k, block in enumerate(fake_blocks(segments, [(100, 10), (80, 5)], n_actuators=349,
                                      map_shape=(21, 21), seed=1)):
    rec.write(block)
    print(k, flush=True)
"""


def test_sigkill_mid_run_leaves_readable_running_file(tmp_path: Path) -> None:
    path = tmp_path / "killed.h5"
    env = {**os.environ, "PYTHONPATH": str(Path(aoctl.__file__).parents[1])}
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)],
                            stdout=subprocess.PIPE, text=True, env=env)
    assert proc.stdout is not None
    for line in proc.stdout:
        if int(line) >= 3:  # the writer is busy with the next blocks when the kill lands
            break
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL

    with h5py.File(path, "r") as f:
        assert f.attrs["status"] == "running"
        g = f["datasets/0"]
        assert g.attrs["status"] == "running"
        written = int(g.attrs["frames_written"])
        lengths = {k: g[k].shape[0] for k in ("frame", "time_s", "segment", "dropped",
                                             *SERIES_UNITS)}
    assert written >= 4000 and written % 1000 == 0
    assert set(lengths.values()) == {written}
    d = read_dataset(path, "0")
    np.testing.assert_array_equal(d["frame"], np.arange(written))
    blocks = fake_blocks(fake_segments(2_000_000), [(100, 10), (80, 5)], n_actuators=349,
                         map_shape=(21, 21), seed=1)
    expected = np.concatenate([next(blocks).series["wfs_rms_nm"] for _ in range(written // 1000)])
    np.testing.assert_array_equal(d["series"]["wfs_rms_nm"], expected)
    assert d["commands"].shape == (written // 10, 349)
    assert d["map_frame"].size == written // 100 and np.isfinite(d["dm_maps"][:, 1:, :]).all()


def test_optical_gains_round_trip_and_rerun(tmp_path: Path) -> None:
    """The diffractive pyramid's probed gains: rows aligned with ``gain_frame`` in HDF5
    (absent from some blocks), and one rerun scalar series per probed mode."""
    segments, blocks = _three_blocks()
    modes = np.array([[0, 3, 40]] * 2, dtype=np.int32)
    gains = [np.array([[0.9, 0.8, 0.7], [0.95, 0.85, 0.75]], np.float32),
             np.array([[0.5, 0.6, 0.65], [0.55, 0.61, 0.66]], np.float32)]
    for b, g, f0 in zip((blocks[0], blocks[2]), gains, (0, 2000), strict=True):
        b.gain_frame = np.array([f0, f0 + 500], np.int64)
        b.optical_gains, b.gain_modes = g, modes
    path = tmp_path / "telemetry.h5"
    with HDF5Recorder(path, RUN_ATTRS) as rec:
        rec.begin_dataset("0", {}, 3000, segments)
        for block in blocks:
            rec.write(block)
        rec.end_dataset("complete")
    d = read_dataset(path, "0")
    np.testing.assert_array_equal(d["gain_frame"], [0, 500, 2000, 2500])
    np.testing.assert_array_equal(d["optical_gains"], np.concatenate(gains))
    np.testing.assert_array_equal(d["gain_modes"], np.concatenate([modes, modes]))

    from collections import Counter

    from rerun.chunk import RrdReader

    from aoctl.record.rerun_rec import RerunRecorder, new_recording_id
    rrd = tmp_path / "recording.rrd"
    with RerunRecorder(rrd, new_recording_id("test-run"), "test-run") as rec:
        rec.begin_dataset("0", {}, 3000, segments)
        for block in blocks:
            rec.write(block)
        rec.end_dataset("complete")
    rows: Counter = Counter()
    for chunk in RrdReader(rrd).stream():
        if not chunk.is_static:
            rows[chunk.entity_path] += chunk.num_rows
    for mode in (0, 3, 40):  # one series per probed mode, one row per probe
        assert rows[f"/datasets/0/optical_gains/mode_{mode:03d}"] == 4
