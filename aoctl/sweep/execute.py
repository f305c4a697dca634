"""Run a sweep's points through submitit: local processes, in-process (debug) or SLURM arrays.

- ``local``: ``jobs`` worker processes (submitit's local executor); each takes the next
  unclaimed point until none is left, so a worker pays Python's start-up once, not once
  per point, and a slow point never holds the others back.
- ``debug``: every point in this process, one after another (submitit's debug executor).
- ``slurm``: one job array (``executor.map_array``), ``points_per_job`` points per array
  task, at most ``jobs`` tasks at once (``slurm_array_parallelism``).

Resuming: a sweep folder whose definition hash matches is reused; complete points are
skipped, failed / incomplete / interrupted ones run again (a new run folder beside the
old one), and points still queued or running on SLURM are waited for, not resubmitted.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import time
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from aoctl.sweep.definition import SweepDefinition
from aoctl.sweep.state import (
    FINAL,
    FORMAT_VERSION,
    KIND,
    SWEEP_FILE,
    SweepError,
    clear_claims,
    find_sweep,
    load_sweep,
    locked,
    new_sweep_dir,
    now,
    read_point,
    run_is_complete,
    write_json,
    write_point,
)
from aoctl.sweep.worker import ERROR_CHARS, PointTask, WorkerJob, run_points, stop_file

EXECUTORS = ("local", "debug", "slurm")
#: Environment variables that size the BLAS / OpenMP thread pools of a worker.
THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: BLAS threads per point unless the environment says otherwise. One, whatever ``cpus``:
#: workers on a shared machine do not fight over cores, and the numbers do not depend on
#: where a point runs (the simulator's KL modes, eigenvectors of degenerate pairs, come
#: out differently with 1 and 2 OpenBLAS threads, and with them the residuals).
WORKER_THREADS = 1
#: Seconds between looks at a SLURM array (sacct itself is asked at most once a minute).
SLURM_POLL_S = 5.0
#: SLURM states of a job that will still run (it must not be submitted a second time).
SLURM_ALIVE = {"PENDING", "RUNNING", "REQUEUED", "CONFIGURING", "COMPLETING", "RESIZING",
               "SUSPENDED"}


@dataclass(frozen=True)
class ExecutorSettings:
    """How to run the points (not part of the sweep definition: a sweep started on a
    laptop can be resumed on a cluster)."""

    executor: str = "local"
    jobs: int | None = None
    partition: str | None = None
    timeout_min: int = 240
    mem_gb: float | None = None
    cpus: int | None = None
    points_per_job: int = 1
    setup: tuple[str, ...] = ()
    wait: bool = True

    def checked(self) -> ExecutorSettings:
        """These settings with defaults filled in; ``SweepError`` for a bad combination or
        a missing scheduler (checked before any point is validated or anything written)."""
        if self.executor not in EXECUTORS:
            raise SweepError(
                f"--executor must be one of {', '.join(EXECUTORS)} (got {self.executor!r})"
            )
        for name in ("jobs", "timeout_min", "cpus", "points_per_job"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise SweepError(f"--{name.replace('_', '-')} must be at least 1 (got {value})")
        if self.mem_gb is not None and not self.mem_gb > 0:
            raise SweepError(f"--mem-gb must be > 0 (got {self.mem_gb})")
        if self.executor != "slurm":
            given = [f"--{n.replace('_', '-')}" for n in ("partition", "mem_gb", "cpus")
                     if getattr(self, n) is not None]
            given += ["--points-per-job"] if self.points_per_job != 1 else []
            given += ["--no-wait"] if not self.wait else []
            if given:
                raise SweepError(f"{', '.join(given)}: only for --executor slurm")
        missing = [c for c in ("sbatch", "srun") if not shutil.which(c)]
        if self.executor == "slurm" and missing:
            raise SweepError(f"--executor slurm: {' and '.join(missing)} not on PATH; run the "
                             "sweep on a SLURM login node (or use --executor local)")
        jobs = self.jobs
        if jobs is None:
            jobs = {"local": _cpu_count(), "debug": 1, "slurm": 64}[self.executor]
        if self.executor == "debug":
            jobs = 1
        cpus = self.cpus if self.cpus is not None else (1 if self.executor == "slurm" else None)
        return ExecutorSettings(self.executor, jobs, self.partition, self.timeout_min,
                                self.mem_gb, cpus, self.points_per_job, tuple(self.setup),
                                self.wait)

    def to_json(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


@dataclass
class SweepResult:
    """What a sweep command did: the folder, and which points ran, were skipped, failed."""

    sweep_dir: Path
    resumed: bool
    total: int
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    attached: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    failures: list[dict[str, Any]] = field(default_factory=list)
    waited: bool = True
    job_ids: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def all_complete(self) -> bool:
        return self.counts.get("complete", 0) == self.total

    def describe(self) -> list[str]:
        """What happened, for the terminal: counts, then one line per failed point."""
        counts = ", ".join(f"{n} {s}" for s, n in sorted(self.counts.items()))
        done = f"{len(self.skipped)} already complete, " if self.skipped else ""
        head = (f"sweep {'resumed' if self.resumed else 'ran'}: {self.total} points "
                f"({done}{len(self.ran)} run now): {counts}")
        if not self.waited:
            live = (f", {len(self.attached)} still queued or running on SLURM"
                    if self.attached else "")
            head = (f"sweep submitted: {len(self.ran)} points as SLURM job(s) "
                    f"{', '.join(self.job_ids) or '-'}{live}; re-run the same command to "
                    "wait for them (or aoctl sweep --summarise SWEEP_DIR)")
        elif self.attached:
            head += f" ({len(self.attached)} waited for on SLURM, submitted before)"
        lines = [head]
        for rec in self.failures:
            first = (rec.get("error") or "").strip().splitlines()[:1]
            lines.append(f"point {rec['name']} {rec['status']}: {''.join(first)}")
        return lines + [f"note: {n}" for n in self.notes]


def run_sweep(
    definition: SweepDefinition,
    out: str | Path,
    settings: ExecutorSettings | None = None,
    *,
    progress: bool = True,
    poll_s: float = 0.2,
) -> SweepResult:
    """Run (or resume) the sweep under ``out``; returns when every point has finished.

    With ``settings.wait`` False (SLURM only) it returns once the array is submitted.
    """
    settings = (settings or ExecutorSettings()).checked()
    out = Path(out).resolve()
    if out.exists() and not out.is_dir():
        raise SweepError(f"--out {out}: exists and is not a folder")
    existing = find_sweep(out, definition.plan_name, definition.definition_hash)
    sweep_dir = existing or new_sweep_dir(out, definition.plan_name)
    with locked(sweep_dir):
        result = SweepResult(sweep_dir, existing is not None, len(definition.points),
                             waited=settings.wait)
        if settings.executor == "debug" and os.environ.get("OPENBLAS_NUM_THREADS") != "1":
            result.notes.append(
                "--executor debug runs points in this process, with its BLAS threads; the "
                "numbers equal local and SLURM points (1 thread) only with "
                "OPENBLAS_NUM_THREADS=1 set before aoctl starts")
        data = load_sweep(sweep_dir) if existing else _initial(definition)
        session, tasks, attach = _open_session(sweep_dir, data, definition, settings, result)
        names = [t.name for t in tasks] + list(attach)
        jobs: list[tuple[Any, list[str]]] = []
        tidy = settings.wait
        try:
            with _Progress(progress, len(names), len(result.skipped)) as ui:
                try:
                    jobs = _submit(sweep_dir, session, settings, tasks, definition.plan_name)
                except Exception as exc:  # e.g. sbatch refused the array: say why, per point
                    _fail_unfinished(sweep_dir, session, [t.name for t in tasks],
                                     f"submission failed: {type(exc).__name__}: "
                                     f"{_tail(str(exc))}")
                _record_jobs(data, jobs, settings, session)
                _write_sweep(sweep_dir, data, definition)
                jobs += [(_slurm_job(sweep_dir, job_id), [name]) for name, job_id in attach.items()]
                result.job_ids = sorted({str(j.job_id).split("_")[0] for j, _ in jobs})
                if settings.wait:
                    with _sigterm_as_interrupt():
                        _wait(sweep_dir, session, jobs, names, ui, settings, poll_s)
        except KeyboardInterrupt:
            _interrupted(sweep_dir, session, names, settings, jobs)
            tidy = False  # keep claims and the stop file: a late worker must not go on
            raise
        finally:
            data["sessions"][-1]["finished"] = now()
            records = _write_sweep(sweep_dir, data, definition)
            if tidy:
                clear_claims(sweep_dir, [t.name for t in tasks])
                stop_file(sweep_dir, session).unlink(missing_ok=True)
    result.ran = [t.name for t in tasks]
    for rec in records:
        result.counts[rec["status"]] = result.counts.get(rec["status"], 0) + 1
        if rec["status"] in ("failed", "incomplete"):
            result.failures.append(rec)
    return result


def _record_jobs(data: dict[str, Any], jobs: list[tuple[Any, list[str]]],
                 settings: ExecutorSettings, session: str) -> None:
    """Which job runs which point, in ``sweep.json`` (written by this process only)."""
    if settings.executor == "local":
        return  # local workers claim points as they go: point.json has ``worker_job_id``
    for job, names in jobs:
        for name in names:
            data["jobs"][name] = {"job_id": str(job.job_id), "executor": settings.executor,
                                  "session": session}


def _open_session(sweep_dir: Path, data: dict[str, Any], definition: SweepDefinition,
                  settings: ExecutorSettings, result: SweepResult):
    """Decide what runs now, mark it pending, record the session; ``(session, tasks,
    {point name: SLURM job id} of points to wait for)``."""
    session = uuid.uuid4().hex[:12]
    submitted = data.setdefault("jobs", {})
    todo, attach = _plan_session(sweep_dir, definition, result, submitted)
    data.setdefault("sessions", []).append({
        "session": session, "started": now(), "executor": settings.to_json(),
        "run": len(todo), "skipped": len(result.skipped), "attached": len(attach),
    })
    data["executor"] = settings.to_json()
    for point in todo:
        _mark_pending(sweep_dir, point, session, submitted.pop(point.name, None))
    _write_sweep(sweep_dir, data, definition)
    clear_claims(sweep_dir, [p.name for p in todo])
    chosen = {p.index for p in todo}
    tasks = [PointTask(p.index, p.name, lp, p.seed)
             for p, lp in zip(definition.points, definition.loaded, strict=True)
             if p.index in chosen]
    return session, tasks, attach


def _cpu_count() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _initial(definition: SweepDefinition) -> dict[str, Any]:
    return {"kind": KIND, "format_version": FORMAT_VERSION, "created": now(),
            **definition.to_json(), "sessions": []}


def _point_json(point, record: dict[str, Any] | None) -> dict[str, Any]:
    rec = dict(record or {})
    rec.update(index=point.index, name=point.name, overrides=list(point.overrides),
               assignments=point.assignments, seed=point.seed)
    rec.setdefault("status", "pending")
    return rec


def _plan_session(sweep_dir: Path, definition: SweepDefinition, result: SweepResult,
                  submitted: dict[str, dict[str, Any]]):
    """Points to run now and points to wait for (still alive on SLURM); the rest are done."""
    todo, queued = [], {}
    for point in definition.points:
        record = read_point(sweep_dir, point.name)
        if run_is_complete(sweep_dir, record):
            result.skipped.append(point.name)
            continue
        todo.append(point)
        job = submitted.get(point.name) or {}
        if (record and record.get("status") in ("pending", "running")
                and job.get("executor") == "slurm" and job.get("job_id")):
            queued[point.name] = job["job_id"]
    alive = _slurm_alive(sweep_dir, list(queued.values()))
    attach = {name: job for name, job in queued.items() if job in alive}
    result.attached = list(attach)
    return [p for p in todo if p.name not in attach], attach


def _mark_pending(sweep_dir: Path, point, session: str, job: dict[str, Any] | None) -> None:
    record = _point_json(point, read_point(sweep_dir, point.name))
    if record.get("session"):  # a previous session's attempt (run, failed, or only queued)
        record.setdefault("history", []).append({
            **{k: record.get(k) for k in ("session", "status", "run_dir", "error", "finished")},
            "job_id": (job or {}).get("job_id")})
    record.update(status="pending", session=session, run_dir=None, error=None, started=None,
                  finished=None, elapsed_s=None)
    write_point(sweep_dir, point.name, record)


def _write_sweep(sweep_dir: Path, data: dict[str, Any], definition: SweepDefinition):
    """Rewrite ``sweep.json`` with every point's current record; returns the records."""
    records = [_point_json(p, read_point(sweep_dir, p.name)) for p in definition.points]
    counts: dict[str, int] = {}
    for rec in records:
        counts[rec["status"]] = counts.get(rec["status"], 0) + 1
    submitted = data.setdefault("jobs", {})
    data.update(updated=now(), counts=counts, points=[
        {**{k: rec.get(k) for k in ("index", "name", "overrides", "assignments", "seed",
                                    "status", "run_dir", "error", "attempts", "elapsed_s")},
         "job_id": (submitted.get(rec["name"]) or {}).get("job_id")}
        for rec in records
    ])
    write_json(sweep_dir / SWEEP_FILE, data)
    return records


@contextlib.contextmanager
def _thread_env(threads: int) -> Iterator[None]:
    """Child processes started inside get one BLAS / OpenMP thread pool of ``threads``."""
    saved = {k: os.environ.get(k) for k in THREAD_VARS}
    for k in THREAD_VARS:
        os.environ.setdefault(k, str(threads))
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def make_executor(folder: Path, settings: ExecutorSettings, n_tasks: int, name: str):
    """The submitit executor for ``settings`` (``n_tasks``: points to run this session)."""
    import submitit

    settings = settings.checked()
    executor = submitit.AutoExecutor(folder=folder, cluster=settings.executor)
    if settings.executor == "local":
        # the limit is per point; a local worker may run every point of the session
        executor.update_parameters(timeout_min=settings.timeout_min * max(n_tasks, 1))
    elif settings.executor == "slurm":
        threads = [f"export {v}=${{{v}:-{WORKER_THREADS}}}" for v in THREAD_VARS]
        executor.update_parameters(
            name=f"aoctl-sweep-{name}", timeout_min=settings.timeout_min * settings.points_per_job,
            mem_gb=settings.mem_gb, cpus_per_task=settings.cpus, tasks_per_node=1, nodes=1,
            slurm_partition=settings.partition, slurm_array_parallelism=settings.jobs,
            slurm_setup=[*threads, *settings.setup],
        )
    return executor


def _submit(sweep_dir: Path, session: str, settings: ExecutorSettings,
            tasks: Sequence[PointTask], plan_name: str) -> list[tuple[Any, list[str]]]:
    """Submit this session's points; returns ``(job, point names)`` pairs."""
    if not tasks:
        return []
    executor = make_executor(sweep_dir / "submitit", settings, len(tasks), plan_name)
    where = str(sweep_dir)
    if settings.executor == "debug":
        jobs = [(executor.submit(run_points, WorkerJob(where, session, (t,), False)), [t.name])
                for t in tasks]
    elif settings.executor == "local":
        work = WorkerJob(where, session, tuple(tasks))
        with _thread_env(WORKER_THREADS):
            jobs = [(executor.submit(run_points, work), [t.name for t in tasks])
                    for _ in range(min(settings.jobs, len(tasks)))]
    else:
        chunks = [tuple(tasks[i:i + settings.points_per_job])
                  for i in range(0, len(tasks), settings.points_per_job)]
        array = executor.map_array(run_points, [WorkerJob(where, session, c) for c in chunks])
        jobs = [(job, [t.name for t in chunk]) for job, chunk in zip(array, chunks, strict=True)]
    return jobs


def _wait(sweep_dir: Path, session: str, jobs: list[tuple[Any, list[str]]], names: list[str],
          ui: _Progress, settings: ExecutorSettings, poll_s: float) -> None:
    """Until every job has ended: show progress, and record jobs that died as failures."""
    open_jobs = list(jobs)
    while open_jobs:
        if settings.executor == "debug":
            job, job_names = open_jobs.pop(0)
            _finish_job(sweep_dir, session, job, job_names, settings)
            if any((read_point(sweep_dir, n) or {}).get("status") == "incomplete"
                   for n in job_names):
                raise KeyboardInterrupt  # run_plan caught the user's Ctrl-C in this process
        else:
            for item in list(open_jobs):
                job, job_names = item
                if job.done():
                    open_jobs.remove(item)
                    _finish_job(sweep_dir, session, job, job_names, settings)
        ui.update(sweep_dir, names)
        if open_jobs and settings.executor != "debug":
            time.sleep(poll_s if settings.executor == "local" else max(poll_s, SLURM_POLL_S))
    _fail_unfinished(sweep_dir, session, names,
                     "not finished: every worker job ended before this point was done "
                     f"(see the logs in {sweep_dir / 'submitit'})")
    ui.update(sweep_dir, names)


def _finish_job(sweep_dir: Path, session: str, job, names: list[str],
                settings: ExecutorSettings) -> None:
    """A job has ended: if it failed, its unfinished points fail with submitit's message."""
    exc = job.exception()
    if exc is None:
        return
    text = f"job {job.job_id} failed: {type(exc).__name__}: {_tail(str(exc))}"
    if settings.executor == "local":
        # a local worker runs whatever it claimed: its running point is the one that died
        names = [n for n in names
                 if (read_point(sweep_dir, n) or {}).get("worker_job_id") == str(job.job_id)]
    _fail_unfinished(sweep_dir, session, names, text)


def _fail_unfinished(sweep_dir: Path, session: str, names: Sequence[str], error: str) -> None:
    for name in names:
        record = read_point(sweep_dir, name) or {}
        if record.get("session") == session and record.get("status") not in FINAL:
            record.update(status="failed", error=error[:ERROR_CHARS], finished=now())
            write_point(sweep_dir, name, record)


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM to the sweep command stops it like Ctrl-C (and so stops its local workers)."""
    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _interrupted(sweep_dir: Path, session: str, names: list[str],
                 settings: ExecutorSettings, jobs: list[tuple[Any, list[str]]]) -> None:
    """Interrupted: local workers stop at their next block (SIGTERM, which submitit's local
    controller forwards), then points still running are recorded as incomplete."""
    if settings.executor == "slurm":
        return  # the array keeps running on the cluster; re-running the command waits again
    stop_file(sweep_dir, session).touch()
    if settings.executor == "local":
        for job, _ in jobs:
            if job.done():  # ended (and reaped): its pid may belong to another process now
                continue
            with contextlib.suppress(OSError, ValueError):
                os.kill(int(job.job_id), signal.SIGTERM)  # a local job id is its pid
    deadline = time.time() + 20
    while time.time() < deadline and any(
        (read_point(sweep_dir, n) or {}).get("status") == "running" for n in names
    ):
        time.sleep(0.2)
    for name in names:
        record = read_point(sweep_dir, name) or {}
        if record.get("session") == session and record.get("status") == "running":
            record.update(status="incomplete", error="interrupted", finished=now())
            write_point(sweep_dir, name, record)


def _slurm_job(sweep_dir: Path, job_id: str):
    import submitit

    return submitit.SlurmJob(folder=sweep_dir / "submitit", job_id=job_id)


def _slurm_alive(sweep_dir: Path, job_ids: list[str]) -> set[str]:
    """The jobs SLURM (one ``sacct`` call) says are still queued or running."""
    if not job_ids or not shutil.which("sacct"):
        return set()
    try:
        jobs = [_slurm_job(sweep_dir, job_id) for job_id in job_ids]
        jobs[0].get_info(mode="force")  # one sacct call for every registered job
        states = {job.job_id: job.get_info(mode="cache").get("State", "") for job in jobs}
    except Exception:  # sacct unreachable: treat the points as interrupted
        return set()
    return {j for j, state in states.items() if state.split(" ")[0].upper() in SLURM_ALIVE}


def _tail(text: str, lines: int = 25) -> str:
    parts = text.strip().splitlines()
    return "\n".join(parts[-lines:]) if len(parts) > lines else text.strip()


class _Progress:
    """A rich progress line over points: done / failed / running (silent if disabled)."""

    def __init__(self, enabled: bool, total: int, skipped: int) -> None:
        self.enabled = enabled
        self.total = total
        self.skipped = skipped
        self._bar: Any = None
        self._task: Any = None
        self._reported: set[str] = set()

    def __enter__(self) -> _Progress:
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
            )

            self._bar = Progress(
                TextColumn("[bold]points[/]"), BarColumn(), MofNCompleteColumn(),
                TextColumn("{task.fields[states]}"), TimeElapsedColumn(),
                console=Console(stderr=True),
            )
            self._bar.__enter__()
            self._task = self._bar.add_task("", total=self.total, states=self._states({}))
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)

    def _states(self, counts: dict[str, int]) -> str:
        parts = [f"{counts.get(s, 0)} {s}" for s in ("complete", "failed", "running")
                 if counts.get(s)]
        if counts.get("incomplete"):
            parts.append(f"{counts['incomplete']} incomplete")
        if self.skipped:
            parts.append(f"{self.skipped} already done")
        return ", ".join(parts) or "starting"

    def update(self, sweep_dir: Path, names: list[str]) -> None:
        if self._bar is None:
            return
        counts: dict[str, int] = {}
        for name in names:
            record = read_point(sweep_dir, name) or {}
            status = record.get("status", "pending")
            counts[status] = counts.get(status, 0) + 1
            if status in ("failed", "incomplete") and name not in self._reported:
                self._reported.add(name)
                from rich.markup import escape

                first = (record.get("error") or "").strip().splitlines()[:1]
                self._bar.console.print(f"[red]point {escape(name)} {status}[/]: "
                                        f"{escape(''.join(first))}")
        done = sum(counts.get(s, 0) for s in FINAL)
        self._bar.update(self._task, completed=done, states=self._states(counts))

