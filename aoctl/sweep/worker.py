"""What runs inside a submitit job: claim points, run each as an ordinary run, record it.

``run_points`` is the function submitit pickles. It never raises for a point's failure
(one failing point must not stop the others, and submitit's in-process debug executor
would open a debugger): the error goes into the point's ``point.json`` and, with its
traceback, into ``error.txt`` beside it. Only an interrupt (SIGINT / SIGTERM) ends the
job early, after the point it was running has been recorded as ``incomplete``.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import time
import traceback
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aoctl.plan import LoadedPlan
from aoctl.sweep.state import FINAL, claim, now, read_point, write_point

#: Characters of an error message kept in ``point.json`` (the whole text is in error.txt).
ERROR_CHARS = 2000


@dataclass(frozen=True)
class PointTask:
    """One point to run: where it goes and the validated plan (already scaled and seeded)."""

    index: int
    name: str
    loaded: LoadedPlan
    seed: int


@dataclass(frozen=True)
class WorkerJob:
    """A submitit job's work: points of one sweep session, run in order, each claimed."""

    sweep_dir: str
    session: str
    tasks: tuple[PointTask, ...]
    #: stop at SIGINT / SIGTERM between points too (a job process; not in-process debug)
    handle_signals: bool = True


def stop_file(sweep_dir: Path, session: str) -> Path:
    """Created by the sweep command when it is interrupted: workers take no more points."""
    return Path(sweep_dir) / f".stop-{session}"


def run_points(job: WorkerJob) -> list[dict[str, Any]]:
    """Run every point of ``job`` that no other worker of the session has claimed."""
    sweep_dir = Path(job.sweep_dir)
    results: list[dict[str, Any]] = []
    stop: list[str] = []
    with _signals_stop(stop, job.handle_signals):
        for task in job.tasks:
            if stop or stop_file(sweep_dir, job.session).exists():
                break
            record = _run_claimed(sweep_dir, job.session, task)
            if record is not None:
                results.append(record)
                if record["status"] == "incomplete":  # interrupted: take no more points
                    break
    return results


@contextlib.contextmanager
def _signals_stop(stop: list[str], enabled: bool) -> Iterator[None]:
    """SIGINT / SIGTERM between points end the job after the point it is running.

    (submitit ignores SIGTERM in a job; ``run_plan`` has its own handlers while it runs.)
    """
    def handler(signum, frame):
        stop.append(signal.Signals(signum).name)

    old = {}
    if enabled:
        for s in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(ValueError):  # not the main thread
                old[s] = signal.signal(s, handler)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _run_claimed(sweep_dir: Path, session: str, task: PointTask) -> dict[str, Any] | None:
    """Run ``task`` if it is still to do this session and this worker gets the claim."""
    record = read_point(sweep_dir, task.name) or {}
    if record.get("session") == session and record.get("status") in FINAL:
        return None
    if not claim(sweep_dir, task.name, session):
        return None
    return run_point(sweep_dir, session, task)


def run_point(sweep_dir: Path, session: str, task: PointTask) -> dict[str, Any]:
    """Run one point with ``run_plan`` and write its ``point.json`` before and after."""
    from aoctl.runner import run_plan

    folder = sweep_dir / "points" / task.name
    record = read_point(sweep_dir, task.name) or {"index": task.index, "name": task.name}
    record.update(
        status="running", session=session, seed=task.seed, started=now(), finished=None,
        error=None, host=socket.gethostname(), pid=os.getpid(), worker_job_id=_job_id(),
        attempts=int(record.get("attempts") or 0) + 1,
    )
    write_point(sweep_dir, task.name, record)
    before = _runs(folder)
    t0 = time.perf_counter()
    try:
        result = run_plan(task.loaded, folder, seed=task.seed, progress=False)
    except Exception as exc:
        text = "".join(traceback.format_exception(exc))
        (folder / "error.txt").write_text(text)
        record.update(status="failed", error=f"{type(exc).__name__}: {exc}"[:ERROR_CHARS],
                      run_dir=_new_run(sweep_dir, folder, before))
    except KeyboardInterrupt:
        record.update(status="incomplete", error="interrupted",
                      run_dir=_new_run(sweep_dir, folder, before))
        record.update(finished=now(), elapsed_s=round(time.perf_counter() - t0, 3))
        write_point(sweep_dir, task.name, record)
        raise
    else:
        message = result.summary.get("message") if isinstance(result.summary, dict) else None
        if result.status == "incomplete" and not message:
            message = "interrupted (SIGINT / SIGTERM) before the end"
        record.update(status=result.status,
                      error=None if result.status == "complete" else (message or result.status),
                      run_dir=str(result.run_dir.resolve().relative_to(sweep_dir.resolve())))
    record.update(finished=now(), elapsed_s=round(time.perf_counter() - t0, 3))
    write_point(sweep_dir, task.name, record)
    return record


def _job_id() -> str | None:
    try:
        import submitit

        return str(submitit.JobEnvironment().job_id)
    except Exception:  # not inside a submitit job (a direct call)
        return None


def _runs(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir() if p.is_dir()} if folder.is_dir() else set()


def _new_run(sweep_dir: Path, folder: Path, before: set[str]) -> str | None:
    """The run folder ``run_plan`` made before it raised, if it got that far."""
    new = sorted(_runs(folder) - before)
    return str((folder / new[-1]).resolve().relative_to(sweep_dir.resolve())) if new else None
