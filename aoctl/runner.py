"""Run a validated plan: build the system, stream every dataset to the records, summarise.

A run is a folder ``<UTC timestamp>-<plan name>`` under the output root holding the plan
as given, the resolved plan, ``telemetry.h5``, ``recording.rrd``, ``summary.json``,
``summary.md`` and figures. Everything that can be checked before simulating (including
what needs the built system, such as the number of KL modes) is checked before the folder
exists. SIGINT / SIGTERM stop the run at the next block: what was recorded stays readable
and the status says "incomplete"; a diverging loop ends the run with status "failed".
"""

from __future__ import annotations

import datetime as dt
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import __version__
from .control.integrator import LeakyIntegrator
from .plan import LoadedPlan, PlanError
from .plan.schema import Dataset, Plan
from .sim.atmosphere import Atmosphere
from .sim.loop import ClosedLoop, LoopDivergedError, Recording, Segment
from .sim.system import AOSystem, build_system

#: Frames the loop runs closed, unrecorded, before each dataset (as at the telescope the
#: loop is closed before a sequence starts): removes the loop-closing transient.
SETTLE_FRAMES = 500


@dataclass
class RunResult:
    """Where the run went and how it ended."""

    run_dir: Path
    status: str
    summary: dict[str, Any]


def make_controller(cfg: Any, system: AOSystem):
    """A controller object for a validated controller config (dispatch on ``kind``)."""
    if cfg.kind == "integrator":
        gains = system.modal_gains(cfg.modes, cfg.gain, cfg.lo_gain, cfg.ho_gain, cfg.cof_lod)
        return LeakyIntegrator(cfg, gains, system.n_modes_max)
    raise PlanError(f"controller kind {cfg.kind!r} is not available")  # pragma: no cover


def check_against_system(plan: Plan, system: AOSystem) -> None:
    """Checks that need the built system: controlled modes against the DM's KL modes."""
    problems = []
    for i, ds in enumerate(plan.datasets):
        for name, c in ds.controllers.items():
            modes = getattr(c, "modes", None)
            if modes is not None and modes > system.n_modes_max:
                problems.append(
                    f"datasets.{i}.controllers.{name}.modes: more modes than this DM has KL modes "
                    f"(got {modes}; allowed 1..{system.n_modes_max})"
                )
    if problems:
        raise PlanError("\n".join(problems))


def new_run_dir(out_root: Path, plan_name: str) -> Path:
    """Create a unique run folder inside ``out_root`` (never outside it)."""
    out_root.mkdir(parents=True, exist_ok=True)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    base = f"{stamp}-{plan_name}"
    for k in range(1000):
        path = out_root / (base if k == 0 else f"{base}-{k}")
        try:
            path.mkdir()
        except FileExistsError:
            continue
        if path.resolve().parent != out_root.resolve():  # pragma: no cover - names are checked
            raise PlanError(f"run folder {path} would leave {out_root}")
        return path
    raise PlanError(f"could not make a unique run folder under {out_root}")  # pragma: no cover


class _StopFlag:
    """Set by SIGINT / SIGTERM; the loop checks it between blocks."""

    def __init__(self) -> None:
        self.raised: str | None = None

    def __call__(self) -> bool:
        return self.raised is not None


@contextmanager
def _stop_on_signals(flag: _StopFlag) -> Iterator[None]:
    def handler(signum, _frame):
        flag.raised = signal.Signals(signum).name

    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for s in old:
            signal.signal(s, handler)
    except ValueError:  # not the main thread: no signal handling
        old = {}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def run_plan(
    loaded: LoadedPlan, out_root: Path, *, seed: int | None = None, progress: bool = True,
) -> RunResult:
    """Run every dataset of the plan; returns the run folder, status and summary."""
    plan = loaded.plan if seed is None else loaded.plan.model_copy(update={"seed": seed})
    system = build_system(plan.system, plan.atmosphere.L0_m)
    check_against_system(plan, system)
    run_dir = new_run_dir(Path(out_root), plan.name)
    (run_dir / "plan.yaml").write_text(loaded.source_text)
    resolved = dict(loaded.resolved, seed=plan.seed)
    (run_dir / "resolved.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))

    from .record.hdf5 import HDF5Recorder

    recorders: list[Any] = [HDF5Recorder(
        run_dir / "telemetry.h5",
        {"plan": plan.name, "seed": plan.seed, "aoctl_version": __version__, "config": resolved},
    )]
    if plan.record.rerun:
        from .record.rerun_rec import RerunRecorder, new_recording_id

        recorders.append(RerunRecorder(
            run_dir / "recording.rrd", new_recording_id(run_dir.name), run_dir.name
        ))
    flag = _StopFlag()
    status, message = "complete", ""
    ui = _Progress(progress, plan)
    with _stop_on_signals(flag), ui:
        try:
            for i, (ds, t0) in enumerate(zip(plan.datasets, plan.night_times(), strict=True)):
                ds_status = _run_dataset(plan, i, ds, t0, system, recorders, flag, ui)
                if ds_status != "complete":
                    status = ds_status
                    break
        except LoopDivergedError as exc:
            status, message = "failed", str(exc)
            for r in recorders:
                r.end_dataset("failed")
        finally:
            if flag.raised and status == "complete":
                status = "incomplete"
            for r in recorders:
                r.close(status)
    summary = _summarise(run_dir, plan, status, message)
    return RunResult(run_dir, status, summary)


def _run_dataset(
    plan: Plan, index: int, ds: Dataset, night_time_s: float, system: AOSystem,
    recorders: list[Any], flag: _StopFlag, ui: _Progress,
) -> str:
    rate = plan.system.frame_rate_hz
    n_frames = ds.n_frames(rate)
    seq = np.random.SeedSequence([plan.seed, index])
    atm_rng, noise_rng = (np.random.default_rng(s) for s in seq.spawn(2))
    atm = Atmosphere(plan.atmosphere, system.grid.xy, system.grid.pitch,
                     system.functionals.astype(np.float32), rate, atm_rng,
                     night_time_s - SETTLE_FRAMES / rate)
    segments, seg_meta = [], []
    bounds = ds.segment_bounds(rate)
    for j, ((start, stop), seg) in enumerate(zip(bounds, ds.schedule, strict=True)):
        cfg = ds.controllers[seg.controller]
        ctrl = make_controller(cfg, system)
        segments.append(Segment(start, stop, ctrl, seg.drop_frames))
        seg_meta.append({
            "index": j, "label": seg.label or seg.controller, "controller": seg.controller,
            "start": start, "stop": stop, "drop_frames": seg.drop_frames,
            "compare_to": ds.reference_index(j), "settings": ctrl.settings(),
        })
    attrs = {"night_time_s": night_time_s, "frame_rate_hz": rate, "target": plan.target.name,
             "h_mag": plan.target.h_mag, "n_modes_max": system.n_modes_max,
             "n_actuators": system.dm.n_actuators, "delay_frames": plan.system.delay_frames}
    for r in recorders:
        r.begin_dataset(ds.name, attrs, n_frames, seg_meta)
    loop = ClosedLoop(system, atm, plan.target.h_mag, noise_rng,
                      Recording(plan.record.command_every, plan.record.map_every))
    loop.settle(segments[0].controller, SETTLE_FRAMES)
    ui.start_dataset(ds.name, n_frames)
    written = 0
    for block in loop.run(segments, should_stop=flag):
        for r in recorders:
            r.write(block)
        written += block.n
        ui.advance(block.n, seg_meta[int(block.segment[-1])]["label"])
    status = "complete" if written == n_frames else "incomplete"
    for r in recorders:
        r.end_dataset(status)
    return status


def _summarise(run_dir: Path, plan: Plan, status: str, message: str) -> dict[str, Any]:
    from .figures import plot_rms_pdfs, plot_rms_timeseries
    from .metrics.stats import ratio_rows
    from .metrics.summary import build_summary, write_summary

    h5 = run_dir / "telemetry.h5"
    rows = ratio_rows(h5)
    extra = {"message": message} if message else None
    summary = build_summary(plan.name, status, plan.seed, rows, extra)
    write_summary(run_dir, summary)
    try:
        plot_rms_timeseries(h5, run_dir / "rms_timeseries.png")
        plot_rms_pdfs(h5, run_dir / "rms_pdfs.png")
    except ValueError:  # nothing recorded yet (interrupted in the first block)
        pass
    return summary


class _Progress:
    """A rich progress bar per dataset: segment, frames/s and ETA (silent if disabled)."""

    def __init__(self, enabled: bool, plan: Plan) -> None:
        self.enabled = enabled
        self._bar = None
        self._task = None
        self._t0 = 0.0
        self._done = 0

    def __enter__(self) -> _Progress:
        if self.enabled:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(
                TextColumn("[bold]{task.fields[dataset]}[/] {task.fields[segment]}"),
                BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[fps]} frames/s"),
                TimeRemainingColumn(),
            )
            self._bar.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)

    def start_dataset(self, name: str, n_frames: int) -> None:
        if self._bar is not None:
            self._task = self._bar.add_task("", total=n_frames, dataset=name, segment="", fps="-")
        self._t0, self._done = time.perf_counter(), 0

    def advance(self, n: int, segment: str) -> None:
        self._done += n
        if self._bar is not None:
            fps = self._done / max(time.perf_counter() - self._t0, 1e-9)
            self._bar.update(self._task, advance=n, segment=segment, fps=f"{fps:,.0f}")
