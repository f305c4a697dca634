"""The next block of an open-loop stream, drawn on a worker thread while the loop runs.

An open-loop stream (the boiling field, ``boiling.py``) does not depend on the control:
its block b + 1 is a function of its generator's state and of its own state at the end of
block b only. So it can be drawn while the loop works on block b, on the machine's second
core (numpy's generators and the BLAS products release the GIL). The numbers are the
same, bit for bit, as drawing it when asked: the worker draws exactly what the next call
would draw, from the same generator in the same order. A call for another block length
than the one drawn ahead (the last block of a dataset) waits for the worker, puts the
generator back to its state before that draw and draws the asked length itself.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np

_POOL: ThreadPoolExecutor | None = None
_BLAS: Any = None  # threadpoolctl's controller, made on first use (it scans the libraries)
_BLAS_LOCK = threading.Lock()
_BLAS_USERS = 0  # threads inside ``one_blas_thread``
_BLAS_LIMIT: Any = None  # the limit they share


def _pool() -> ThreadPoolExecutor:
    """One worker for every stream of the process (they take turns)."""
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(1, thread_name_prefix="aoctl-prefetch")
    return _POOL


def drain() -> None:
    """Until the worker has done everything given to it so far (one worker, in order)."""
    if _POOL is not None:
        _POOL.submit(lambda: None).result()


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """BLAS on one thread while any thread is inside (the loop's blocks and the worker's
    tasks): the two threads then hold the two cores; BLAS threads on top of them would
    oversubscribe the cores (and OpenBLAS's idle threads spin). BLAS's thread count is one
    setting for the process, so the first to enter sets it and the last to leave puts it
    back (a count: nested and overlapping uses from both threads are safe)."""
    global _BLAS, _BLAS_USERS, _BLAS_LIMIT
    with _BLAS_LOCK:
        if _BLAS_USERS == 0:
            if _BLAS is None:  # made on first use: it scans the loaded libraries
                from threadpoolctl import ThreadpoolController

                _BLAS = ThreadpoolController()
            _BLAS_LIMIT = _BLAS.limit(limits=1, user_api="blas")  # set at once
        _BLAS_USERS += 1
    try:
        yield
    finally:
        with _BLAS_LOCK:
            _BLAS_USERS -= 1
            if _BLAS_USERS == 0 and _BLAS_LIMIT is not None:
                _BLAS_LIMIT.restore_original_limits()
                _BLAS_LIMIT = None


def _one_thread(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` run under ``one_blas_thread`` (a task of the worker)."""

    def run(*args: Any) -> Any:
        with one_blas_thread():
            return fn(*args)

    return run


class BlockPrefetch:
    """``draw(T, state) -> (block, end_state)``, one call ahead.

    ``draw`` must take its randoms from ``rng`` only and change nothing else: its result
    is then a function of (T, state, the generator's state), which ``take`` checks.
    """

    def __init__(self, draw: Callable[[int, Any], tuple[Any, Any]],
                 rng: np.random.Generator) -> None:
        self.draw = draw
        self.rng = rng
        self._pending: tuple[int, Any, dict, Future] | None = None

    def take(self, T: int, state: Any) -> tuple[Any, Any]:
        """The block of ``T`` frames from ``state``, and the draw of the next one started."""
        out = None
        if self._pending is not None:
            T_ahead, state_ahead, rng_before, fut = self._pending
            self._pending = None
            result = fut.result()  # re-raises the worker's error, if any
            if T_ahead == T and state_ahead is state:
                out = result
            else:  # drawn for another call: undo the draw
                self.rng.bit_generator.state = rng_before
        if out is None:
            out = self.draw(T, state)
        rng_before = self.rng.bit_generator.state
        self._pending = (T, out[1], rng_before,
                         _pool().submit(_one_thread(self.draw), T, out[1]))
        return out

    def wait(self) -> None:
        """Until the block drawn ahead is ready (a benchmark times no work outside its loop)."""
        if self._pending is not None:
            self._pending[3].result()


def share(n: int, work: Callable[[int], Any], order: list[int] | None = None) -> list[Any]:
    """``[work(0), ..., work(n - 1)]``, the calls shared between this thread and the worker.

    Each thread takes the next index nobody has taken (in ``order``, default 0..n-1: the
    longest first keeps the last one short) until none is left, so the split follows what
    each can do (the worker may still be drawing a stream's next block: then this thread
    does all). The calls must be independent of each other (each touches its own state):
    the results are those of calling them in order, bit for bit.
    """
    results: list[Any] = [None] * n
    queue = list(range(n)) if order is None else list(order)
    if sorted(queue) != list(range(n)):
        raise ValueError(f"order must be a permutation of 0..{n - 1}, got {order}")
    lock = threading.Lock()
    taken = [0]

    def run() -> None:
        while True:
            with lock:
                k = taken[0]
                taken[0] += 1
            if k >= n:
                return
            results[queue[k]] = work(queue[k])

    helper = _pool().submit(_one_thread(run))
    try:
        run()
    finally:  # not started yet (the worker busy): nothing left for it; else wait for it
        if not helper.cancel():
            helper.result()  # re-raises the worker's error, if any
    return results
