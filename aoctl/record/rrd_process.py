"""The run's ``recording.rrd`` written by a child process, beside the loop, not inside it.

The rerun recorder costs ~0.5 s of CPU to import (the SDK, pyarrow, and the pandas that
pyarrow loads on its first array) and some milliseconds per block to encode. On a worker
thread of the run (``background.BackgroundRecorder``) that work still holds the run's
GIL and slows the set-up and the loop by as much; in its own process it runs on the
machine's other core. ``ProcessRecorder`` has the recorder lifecycle; each call is sent
to the child (``python -m aoctl.record.rrd_process``: a ``RerunRecorder`` on the file),
which answers once it has made it, with the error if it failed, so a failed write is
reported to the run as the in-process recorder's would be (the background wrapper makes
the calls on its thread and reports an error at the run's next call).

The child ignores SIGINT / SIGTERM (the run stops on them and closes the file with its
status); when the run goes away without closing (SIGKILL), the child sees the end of its
input, flushes what it has and ends the file without a status (readers see
``running``, as for an HDF5 file left open).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import aoctl

#: The recorder calls the child makes (anything else is refused).
METHODS = ("begin_dataset", "write", "write_exposures", "write_attrs", "end_dataset", "close")


class RecordingProcessError(RuntimeError):
    """The recording process failed a call, or ended before the run closed it."""


class ProcessRecorder:
    """A ``RerunRecorder`` on ``path`` in a child process; calls return when it made them."""

    def __init__(self, path: str | Path, run_name: str) -> None:
        self.path = Path(path)
        reply_r, reply_w = os.pipe()
        env = dict(os.environ)  # the child imports this aoctl, however the run found it
        env["PYTHONPATH"] = os.pathsep.join(
            p for p in (str(Path(aoctl.__file__).resolve().parents[1]),
                        env.get("PYTHONPATH", "")) if p)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "aoctl.record.rrd_process", str(self.path), run_name,
                 str(reply_w)], stdin=subprocess.PIPE, pass_fds=(reply_w,), env=env)
        except BaseException:
            os.close(reply_r)
            raise
        finally:
            os.close(reply_w)
        self._replies = os.fdopen(reply_r, "rb")
        self._closed = False
        self._answer()  # the file is open (or the child's error)

    def _answer(self) -> None:
        try:
            error = pickle.load(self._replies)
        except (EOFError, OSError, pickle.UnpicklingError):
            raise RecordingProcessError(
                f"the recording process ended (exit status {self._proc.wait()})") from None
        if error is not None:
            raise RecordingProcessError(error)

    def _call(self, method: str, *args: Any) -> None:
        if self._closed:
            raise RuntimeError(f"recorder for {self.path} is closed")
        stdin = self._proc.stdin
        assert stdin is not None
        try:
            pickle.dump((method, args), stdin, protocol=pickle.HIGHEST_PROTOCOL)
            stdin.flush()
        except (BrokenPipeError, OSError):
            raise RecordingProcessError(
                f"the recording process ended (exit status {self._proc.wait()})") from None
        self._answer()

    def begin_dataset(self, *args: Any) -> None:
        self._call("begin_dataset", *args)

    def write(self, block: Any) -> None:
        self._call("write", block)

    def write_exposures(self, *args: Any) -> None:
        self._call("write_exposures", *args)

    def write_attrs(self, attrs: Any) -> None:
        self._call("write_attrs", attrs)

    def end_dataset(self, status: str, error: str | None = None) -> None:
        self._call("end_dataset", status, error)

    def abort(self) -> None:
        """End the child without a status (after a failed call): the file stays as written."""
        if not self._closed:
            self._closed = True
            self._end()

    def _end(self) -> None:
        if self._proc.stdin is not None:
            with contextlib.suppress(OSError):  # the child is gone: nothing left to send
                self._proc.stdin.close()
        self._proc.wait()
        self._replies.close()

    def close(self, status: str = "complete", error: str | None = None) -> None:
        """Close the file with the run's status and wait for the child to end."""
        if self._closed:
            return
        try:
            self._call("close", status, error)
        finally:
            self._closed = True
            self._end()


def open_rrd(path: str | Path, run_name: str) -> Any:
    """The run's ``.rrd`` recorder: in a child process where file descriptors can be passed
    to it (POSIX), else in line (``RerunRecorder``)."""
    if os.name == "posix":
        return ProcessRecorder(path, run_name)
    return _rerun_recorder(path, run_name)


def _rerun_recorder(path: str | Path, run_name: str) -> Any:
    """The in-process recorder (rerun imported here: this is what the child spares the run)."""
    from aoctl.record.rerun_rec import RerunRecorder, new_recording_id

    return RerunRecorder(path, new_recording_id(run_name), run_name)


def _child(path: str, run_name: str, reply_fd: int) -> int:
    """The child: open the recorder, then make each call read from stdin and answer."""
    for s in (signal.SIGINT, signal.SIGTERM):  # the run decides when the file is closed
        signal.signal(s, signal.SIG_IGN)
    replies = os.fdopen(reply_fd, "wb")
    try:
        try:
            recorder = _rerun_recorder(path, run_name)
        except Exception as exc:  # noqa: BLE001 - reported to the run, which ends it
            _answer(replies, f"{type(exc).__name__}: {exc}")
            return 1
        try:
            _serve(recorder, sys.stdin.buffer, replies)
        except (EOFError, OSError, pickle.UnpicklingError):  # the run went away without
            recorder.leave()  # closing (killed): the file ends as written, "running"
        return 0
    except OSError:  # the run is gone before the first answer
        return 0
    finally:
        with contextlib.suppress(OSError):
            replies.close()


def _answer(replies: Any, error: str | None) -> None:
    pickle.dump(error, replies)
    replies.flush()


def _serve(recorder: Any, requests: Any, replies: Any) -> None:
    """Answer the open, then make each call until ``close``; EOFError at an early end."""
    _answer(replies, None)
    failed = False
    while True:
        method, args = pickle.load(requests)
        if method not in METHODS or failed:
            _answer(replies, f"{method}: refused" +
                    (" after an earlier failure" if failed else ""))
            continue
        try:
            getattr(recorder, method)(*args)
        except Exception as exc:  # noqa: BLE001 - reported to the run at this call
            failed = True
            _answer(replies, f"{type(exc).__name__}: {exc}")
            continue
        _answer(replies, None)
        if method == "close":
            return


if __name__ == "__main__":
    sys.exit(_child(sys.argv[1], sys.argv[2], int(sys.argv[3])))
