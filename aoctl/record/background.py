"""A recorder opened and fed on a worker thread: the run's ``.rrd`` off the loop's path.

The rerun recorder costs ~0.5 s to import (the SDK, pyarrow and the pandas that pyarrow
loads on its first array) and some milliseconds per block to encode; the loop needs none
of it. ``BackgroundRecorder(open_recorder, path, space_needed)`` starts a thread that
opens the recorder (``open_recorder()``, imports included) and then makes every call
the run makes (``begin_dataset``, ``write``, ...), in the order made, while the run goes
on. ``close`` waits for the thread to finish, so a run that returns (complete, failed,
or stopped by SIGINT / SIGTERM) leaves the same file as a recorder called in line.

What the run still needs from it in line:
- the free-space guard (``fanout.SpaceGuard``): ``space_needed`` adds the bytes of the
  calls still queued, so a block is refused before anything is queued that may not fit;
- errors: a call that failed on the thread makes the next call (or ``close``) raise it,
  and nothing more is sent to that recorder (``Records`` then ends the run ``failed``;
  a recorder with an ``abort`` method, a recording process, is told to stop at once);
- memory: at most ``QUEUE_CALLS`` calls wait; the run blocks on the next one.
A killed process (SIGKILL) loses what was queued and not yet written, as a recorder in
line loses what its library had not yet flushed.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from aoctl.sim.telemetry import TelemetryBlock

#: Calls that may wait for the worker (~1 block each: one block is ~100 kB of series).
QUEUE_CALLS = 16


class BackgroundRecorder:
    """The recorder ``open_recorder()`` builds, opened and called on a worker thread."""

    def __init__(self, open_recorder: Callable[[], Any], path: Path,
                 space_needed: Callable[[TelemetryBlock | None, np.ndarray | None], int]
                 ) -> None:
        self.path = Path(path)
        self._space_needed = space_needed
        self._calls: queue.Queue = queue.Queue(maxsize=QUEUE_CALLS)
        self._pending = 0  # bytes the queued calls may still write
        self._lock = threading.Lock()
        self._error: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._work, args=(open_recorder,),
                                        name=f"recorder {self.path.name}", daemon=True)
        self._thread.start()

    def _work(self, open_recorder: Callable[[], Any]) -> None:
        recorder = None
        try:
            recorder = open_recorder()
        except BaseException as exc:  # reported to the run at its next call
            self._error = exc
        while True:
            method, args, need = self._calls.get()
            if recorder is not None and self._error is None:
                try:
                    getattr(recorder, method)(*args)
                except BaseException as exc:
                    self._error = exc
                    if hasattr(recorder, "abort"):  # e.g. end a recording process
                        recorder.abort()
            with self._lock:
                self._pending -= need
            if method == "close":
                return

    def _raise(self) -> None:
        if self._error is not None:  # every later call raises it too; nothing more is sent
            raise self._error

    def _call(self, method: str, *args: Any, need: int = 0) -> None:
        if self._closed:
            raise RuntimeError(f"recorder for {self.path} is closed")
        self._raise()
        with self._lock:
            self._pending += need
        self._calls.put((method, args, need))

    # -- the recorder lifecycle -------------------------------------------------------
    def begin_dataset(self, *args: Any) -> None:
        self._call("begin_dataset", *args, need=self._space_needed(None, None))

    def write(self, block: TelemetryBlock) -> None:
        self._call("write", block, need=self._space_needed(block, None))

    def write_exposures(self, frames: np.ndarray, images: np.ndarray, *args: Any) -> None:
        self._call("write_exposures", frames, images, *args,
                   need=self._space_needed(None, images))

    def write_attrs(self, attrs: Any) -> None:
        self._call("write_attrs", attrs)

    def end_dataset(self, status: str, error: str | None = None) -> None:
        self._call("end_dataset", status, error)

    def close(self, status: str = "complete", error: str | None = None) -> None:
        """Queue the close, wait for the worker to write everything, raise its error."""
        if self._closed:
            return
        self._calls.put(("close", (status, error), 0))
        self._closed = True
        self._thread.join()
        self._raise()

    def space_needed(self, block: TelemetryBlock | None = None,
                     exposures: np.ndarray | None = None) -> int:
        """What the next call may write, plus what the queued calls have not yet written."""
        with self._lock:
            pending = self._pending
        return pending + self._space_needed(block, exposures)
