"""The run's ``.rrd`` written by a child process fed from a worker thread.

``BackgroundRecorder(ProcessRecorder)`` must leave the file the in-process
``RerunRecorder`` leaves for the same calls (compared with ``rerun rrd compare``), report a
failed call to the run, keep the free-space guard's figure for what is still queued, and
leave a readable file when the run is stopped (Ctrl-C to the whole process group) or
killed (SIGKILL: the child ends the file without a status).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from aoctl.record.background import BackgroundRecorder
from aoctl.record.fake import fake_blocks, fake_segments
from aoctl.record.fanout import RecordError, Records
from aoctl.record.rerun_rec import RerunRecorder, entity_name, new_recording_id
from aoctl.record.rerun_space import rrd_space_needed
from aoctl.record.rrd_process import ProcessRecorder

ROOT = Path(__file__).resolve().parents[1]
SEGMENTS = fake_segments(2500, drop_frames=10)
BLOCKS = list(fake_blocks(SEGMENTS, [(100, 10), (80, 5)], map_shape=(6, 6), map_every=500))


def _background(path: Path) -> BackgroundRecorder:
    return BackgroundRecorder(lambda: ProcessRecorder(path, "test-run"), path,
                              rrd_space_needed)


def _record(rec, status: str = "complete") -> None:
    rec.begin_dataset("0", {"gain": 0.3}, 2500, SEGMENTS)
    for block in BLOCKS:
        rec.write(block)
    rec.end_dataset(status)
    rec.close(status)


def _statuses(path: Path) -> list[str]:
    return [c.to_record_batch().to_pydict()["status"][0][0] for c in RrdReader(path).stream()
            if c.entity_path == "/__properties/aoctl"]


def _frames(path: Path, entity: str = "/datasets/0/rms/wfs") -> int:
    return sum(c.num_rows for c in RrdReader(path).stream()
               if c.entity_path == entity and not c.is_static)


@pytest.mark.skipif(not shutil.which("rerun"), reason="needs the rerun CLI (rrd compare)")
def test_the_child_process_writes_what_the_recorder_in_line_writes(tmp_path: Path):
    inline, child = tmp_path / "inline.rrd", tmp_path / "child.rrd"
    _record(RerunRecorder(inline, new_recording_id("test-run"), "test-run"))
    _record(_background(child))
    res = subprocess.run(["rerun", "rrd", "compare", "--unordered", str(inline), str(child)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-3000:]
    assert _statuses(child) == ["running", "complete"]


def test_a_call_that_fails_in_the_child_ends_the_records(tmp_path: Path):
    """A second begin_dataset without end_dataset fails in the child: the run's next
    call raises RecordError with the child's message; closing reports nothing more."""
    path = tmp_path / "recording.rrd"
    rec = _background(path)
    records = Records([rec])
    records.begin_dataset("0", {}, 2500, SEGMENTS)
    records.write(BLOCKS[0])
    rec.begin_dataset("1", {}, 2500, SEGMENTS)  # refused in the child: "0" is still open
    deadline = time.time() + 60  # the child starts (imports rerun), then refuses it
    with pytest.raises(RecordError, match="still open"):
        while time.time() < deadline:
            records.write(BLOCKS[1])  # queued after the refused call: never written
            time.sleep(0.05)
    assert records.close("failed") == []  # the broken recorder is left alone
    with pytest.raises(RuntimeError, match="still open"):  # and stays failed
        rec.write(BLOCKS[1])
    deadline = time.time() + 30  # the child was told to stop: the file reads, "running"
    while time.time() < deadline and _statuses(path) != ["running"]:
        time.sleep(0.2)
    assert _statuses(path) == ["running"] and _frames(path) == BLOCKS[0].n


def test_the_space_guard_counts_what_is_still_queued(tmp_path: Path):
    opened = threading.Event()

    class Slow:
        def __init__(self) -> None:
            opened.wait(30)

        def begin_dataset(self, *args) -> None: ...
        def write(self, block) -> None: ...
        def end_dataset(self, *args) -> None: ...
        def close(self, *args) -> None: ...

    rec = BackgroundRecorder(Slow, tmp_path / "x.rrd", rrd_space_needed)
    rec.begin_dataset("0", {}, 2500, SEGMENTS)
    for block in BLOCKS[:2]:
        rec.write(block)
    queued = rrd_space_needed() + sum(rrd_space_needed(b) for b in BLOCKS[:2])
    assert rec.space_needed(BLOCKS[2]) == queued + rrd_space_needed(BLOCKS[2])
    opened.set()
    rec.end_dataset("complete")
    rec.close("complete")
    assert rec.space_needed(BLOCKS[2]) == rrd_space_needed(BLOCKS[2])


def test_sigkill_of_the_run_leaves_a_readable_running_file(tmp_path: Path):
    path = tmp_path / "recording.rrd"
    script = textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {str(ROOT / "tests")!r})
        from test_record_background import BLOCKS, SEGMENTS
        from aoctl.record.rrd_process import ProcessRecorder
        rec = ProcessRecorder({str(path)!r}, "test-run")
        rec.begin_dataset("0", {{}}, 2500, SEGMENTS)
        for block in BLOCKS[:2]:
            rec.write(block)  # returns once the child has made the call
        print(rec._proc.pid, flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         cwd=ROOT, timeout=120)
    assert res.returncode == -signal.SIGKILL, res.stderr
    child = int(res.stdout.split()[0])
    deadline = time.time() + 30  # the child sees the end of its input and ends the file
    while time.time() < deadline and _alive(child):
        time.sleep(0.1)
    assert not _alive(child)
    assert _statuses(path) == ["running"]
    assert _frames(path) == sum(b.n for b in BLOCKS[:2])


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for a parent that does not reap counts as ended)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return False
    return state != "Z"


def test_ctrl_c_to_the_process_group_leaves_an_incomplete_rrd(tmp_path: Path):
    """Ctrl-C reaches the run and its recording process; the child ignores it and the
    run closes the file with the status ``incomplete`` after the block it was on."""
    plan = str(ROOT / "experiments" / "smoke" / "smoke-switch.yaml")
    proc = subprocess.Popen(
        [sys.executable, "-m", "aoctl.cli", "run", plan, "--out", str(tmp_path),
         "--no-progress", "--length-scale", "400"], cwd=ROOT, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.time() + 180
        rrd = None
        while time.time() < deadline and proc.poll() is None:
            rrd = next(iter(tmp_path.glob("*/recording.rrd")), None)
            if rrd is not None and rrd.stat().st_size > 200_000:  # blocks are being written
                break
            time.sleep(0.2)
        assert proc.poll() is None and rrd is not None, "the run ended before the signal"
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1, err
    summary = json.loads((rrd.parent / "summary.json").read_text())
    assert summary["status"] == "incomplete"
    assert _statuses(rrd) == ["running", "incomplete"]
    for ds in summary["dataset_status"]:  # every frame the run counted is in the file
        assert _frames(rrd, f"/datasets/{entity_name(ds['name'])}/rms/wfs") == \
            ds["frames_written"]
    assert summary["dataset_status"][0]["frames_written"] > 0
