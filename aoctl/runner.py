"""Run a validated plan: build the system, stream every dataset to the records, summarise.

A run is a folder ``<UTC timestamp>-<plan name>`` under the output root holding the plan
as given, the resolved plan, ``telemetry.h5``, ``recording.rrd``, ``summary.json``,
``summary.md`` and figures. Everything that can be checked before simulating (including
what needs the built system, such as the number of KL modes) is checked before the folder
exists. SIGINT / SIGTERM stop the run at the next block: what was recorded stays readable
and the status says "incomplete". Any error inside a dataset (a diverging loop, an
exception in a controller or the science camera) ends that dataset "failed" with the
error recorded, and the next dataset runs (``on_failure: continue``) or the run ends
(``stop``); the run is then "failed". A full disk or an I/O error ends the run "failed"
with the files readable up to the last good block (``record.fanout``). summary.json /
summary.md always say what was measured, and each dataset's true frame count.
"""

from __future__ import annotations

import signal
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import __version__
from .control import registry
from .paths import check_out_root, unique_folder
from .plan import LoadedPlan, PlanError
from .plan.check import check, checked_system
from .plan.schema import Dataset, Plan
from .record.fanout import RecordError, Records, SpaceGuard
from .science import ScienceSession
from .sim.atmosphere import Atmosphere
from .sim.loop import ClosedLoop, Recording, Segment
from .sim.system import AOSystem, delay_weights
from .timings import SetupClock

#: Frames the loop runs closed, unrecorded, before each dataset (as at the telescope the
#: loop is closed before a sequence starts): removes the loop-closing transient.
SETTLE_FRAMES = 500
#: A set-up stage shorter than this that built or read nothing gets no progress row [s].
QUIET_STAGE_S = 0.1
#: What made the contrast ratios' intervals (``summary.json`` ``ci_method``).
CONTRAST_CI_METHOD = ("moving-block bootstrap over exposures (Politis-White blocks), "
                      "percentile")


@dataclass
class RunResult:
    """Where the run went and how it ended."""

    run_dir: Path
    status: str
    summary: dict[str, Any]


def make_controller(cfg: Any, system: AOSystem, previous_segment_frames: int = 0):
    """A controller object for a validated controller config (``control.registry``).

    ``previous_segment_frames``: length of the segment before this one, the training
    length of a predictor with ``train: previous_segment``.
    """
    ctrl = registry.make_controller(cfg, system, previous_segment_frames)
    if cfg.kind in ("eof", "rlmmse"):
        set_pol_model(ctrl, cfg, system)
    return ctrl


def set_pol_model(ctrl: Any, cfg: Any, system: AOSystem) -> None:
    """The controller's model for its POL (``system.model_errors``): the assumed delay and
    the CM-filtered reading (the CM's LO/HO modal gains on y)."""
    me = system.cfg.model_errors
    if me.assumed_delay_frames is not None:
        ctrl.pol_plant = delay_weights(me.assumed_delay_frames)
    if me.pol_reading == "cm_filtered":
        ctrl.pol_weights = system.modal_gains(cfg.modes, 1.0, cfg.lo_gain, cfg.ho_gain,
                                              cfg.cof_lod)


def history_frames(ds: Dataset, rate: float) -> int:
    """Loop history a dataset's controllers read (the longest training length and more)."""
    need = 64
    bounds = ds.segment_bounds(rate)
    for j, seg in enumerate(ds.schedule):
        cfg = ds.controllers[seg.controller]
        if hasattr(cfg, "history_frames"):
            prev = bounds[j - 1][1] - bounds[j - 1][0] if j else 0
            need = max(need, cfg.history_frames(prev))
    return need


def check_against_system(plan: Plan, system: AOSystem) -> None:
    """The checks that need the built system: ``aoctl.plan.check.check`` (kept name)."""
    check(plan, system)


def new_run_dir(out_root: Path, plan_name: str) -> Path:
    """Create a unique run folder ``<UTC time>-<plan name>`` inside ``out_root``."""
    return unique_folder(out_root, plan_name, PlanError)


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
    max_memory_gb: float | None = None, live: Any | None = None,
) -> RunResult:
    """Run every dataset of the plan; returns the run folder, status and summary.

    ``live``: a recorder streaming to a viewer as the run goes (``aoctl.record.live``);
    it gets the same blocks as the files and is closed with the run's status.

    The plan is checked (``aoctl.plan.check``) and ``out_root`` tested for writing before
    the run folder is made; both raise ``PlanError`` / ``UsageError``-like user errors.
    """
    plan = loaded.plan if seed is None else loaded.with_seed(seed).plan  # seed bounds checked
    check_out_root(Path(out_root))
    ui = _Progress(progress, plan)
    with ui.stage("system"):  # grid, DM, KL basis, calibration: set-up rows from the start
        system = checked_system(plan, max_memory_gb)
    if plan.atmosphere.replay:  # telemetry-driven turbulence: read and checked up front
        from .sim.replay_atmosphere import check_replay

        check_replay(plan.atmosphere, system, plan.system.frame_rate_hz)
    run_dir = new_run_dir(Path(out_root), plan.name)
    outcomes: list[DatasetOutcome] = []
    run_error = ""
    records: Records | None = None
    frame_sensor = system.frame_sensor  # the diffractive pyramid records its FFT engine
    engine = frame_sensor.engine if frame_sensor is not None else None
    try:
        (run_dir / "plan.yaml").write_text(loaded.source_text)
        resolved = dict(loaded.resolved, seed=plan.seed)
        (run_dir / "resolved.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))
        records = _open_records(run_dir, plan, resolved, engine, live, loaded.overrides)
    except (OSError, RecordError) as exc:
        run_error = _describe_error(exc)
    flag = _StopFlag()
    science_results: dict[str, Any] = {}
    if records is not None:
        with _stop_on_signals(flag), ui:
            try:
                for i, (ds, t0) in enumerate(zip(plan.datasets, plan.night_times(),
                                                 strict=True)):
                    if flag():
                        break
                    outcome = _run_dataset_safely(plan, i, ds, t0, system, records, flag, ui,
                                                  science_results)
                    outcomes.append(outcome)
                    if outcome.status == "incomplete":  # stopped by SIGINT / SIGTERM
                        break
                    if outcome.status == "failed" and plan.on_failure == "stop":
                        break
            except RecordError as exc:  # the records can take no more: the run ends here
                run_error = _describe_error(exc)
                if records.open is not None:
                    name = records.open
                    outcomes.append(DatasetOutcome(name, "failed", records.frames[name],
                                                   records.n_frames[name], run_error))
            finally:
                status = run_status(outcomes, run_error, flag.raised)
                close_problems = records.close(status, run_error or None)
                if close_problems and not run_error:
                    run_error = "; ".join(close_problems)
    status = run_status(outcomes, run_error, flag.raised)
    summary = _summarise(run_dir, plan, status, run_error, science_results, engine, outcomes,
                         ui.clock.timings())
    return RunResult(run_dir, status, summary)


@dataclass
class DatasetOutcome:
    """How one dataset ended: status, frames really recorded, and the error if it failed."""

    name: str
    status: str
    frames_written: int
    n_frames: int
    error: str = ""


def run_status(outcomes: list[DatasetOutcome], run_error: str, interrupted: str | None) -> str:
    """``failed`` if any dataset (or the records) failed, ``incomplete`` if one was cut
    short or the run was interrupted, else ``complete``."""
    if run_error or any(o.status == "failed" for o in outcomes):
        return "failed"
    if interrupted or any(o.status != "complete" for o in outcomes):
        return "incomplete"
    return "complete"


def _describe_error(exc: BaseException) -> str:
    """One line naming an error: ``ValueError: ...`` (a RecordError is its own message)."""
    text = " ".join(str(exc).split()) or "no message"
    return text if isinstance(exc, RecordError) else f"{type(exc).__name__}: {text}"


def _open_records(run_dir: Path, plan: Plan, resolved: dict[str, Any], engine: str | None,
                  live: Any | None = None, overrides: Sequence[str] = ()) -> Records:
    """The run's recorders (HDF5, and rerun if asked) behind the free-space guard."""
    from .record.hdf5 import HDF5Recorder

    guard = SpaceGuard(run_dir)
    meta: dict[str, Any] = {"plan": plan.name, "seed": plan.seed, "aoctl_version": __version__,
                            "config": resolved, "overrides": list(overrides)}
    if engine:
        meta["wfs_fft_engine"] = engine
    recorders: list[Any] = [HDF5Recorder(run_dir / "telemetry.h5", meta)]
    if plan.record.rerun:  # written by a child process, fed from a thread: the loop goes on
        from .record.background import BackgroundRecorder
        from .record.rerun_space import rrd_space_needed
        from .record.rrd_process import open_rrd

        rrd = run_dir / "recording.rrd"
        recorders.append(BackgroundRecorder(lambda: open_rrd(rrd, run_dir.name), rrd,
                                            rrd_space_needed))
    if live is not None:
        recorders.append(live)
    return Records(recorders, guard)


def _run_dataset_safely(
    plan: Plan, index: int, ds: Dataset, night_time_s: float, system: AOSystem,
    records: Records, flag: _StopFlag, ui: _Progress, science_results: dict[str, Any],
) -> DatasetOutcome:
    """Run one dataset; any error but the records' own ends it ``failed``, with the error.

    A ``RecordError`` (disk full, I/O) propagates: no later dataset could be recorded.
    """
    rate = plan.system.frame_rate_hz
    try:
        status = _run_dataset(plan, index, ds, night_time_s, system, [records], flag, ui,
                              science_results)
    except RecordError:
        raise
    except Exception as exc:
        error = _describe_error(exc)
        if records.open is None:  # failed before the dataset was begun: record it empty
            records.begin_dataset(ds.name, {"frame_rate_hz": rate}, ds.n_frames(rate),
                                  _plan_segments(ds, rate))
        records.end_dataset("failed", error)
        return DatasetOutcome(ds.name, "failed", records.frames[ds.name],
                              records.n_frames[ds.name], error)
    return DatasetOutcome(ds.name, status, records.frames[ds.name], records.n_frames[ds.name])


def _plan_segments(ds: Dataset, rate: float) -> list[dict[str, Any]]:
    """The schedule as recorders store it, from the plan alone (no controller settings)."""
    return [
        {"index": j, "label": seg.label or seg.controller, "controller": seg.controller,
         "start": start, "stop": stop, "drop_frames": seg.drop_frames,
         "compare_to": ds.reference_index(j), "settings": {}}
        for j, ((start, stop), seg) in enumerate(zip(ds.segment_bounds(rate), ds.schedule,
                                                      strict=True))
    ]


def _run_dataset(
    plan: Plan, index: int, ds: Dataset, night_time_s: float, system: AOSystem,
    recorders: list[Any], flag: _StopFlag, ui: _Progress,
    science_results: dict[str, Any],
) -> str:
    rate = plan.system.frame_rate_hz
    n_frames = ds.n_frames(rate)
    seq = np.random.SeedSequence([plan.seed, index])
    atm_rng, noise_rng, sci_rng = (np.random.default_rng(s) for s in seq.spawn(3))
    with ui.stage("screens", ds.name):
        atm = Atmosphere(plan.atmosphere, system.grid.xy, system.grid.pitch,
                         system.functionals.astype(np.float32), rate, atm_rng,
                         night_time_s - SETTLE_FRAMES / rate)
        if plan.atmosphere.replay:
            from .sim.replay_atmosphere import replay_atmosphere

            atm = replay_atmosphere(plan.atmosphere, system, rate, atm_rng,
                                    night_time_s - SETTLE_FRAMES / rate)
    segments, seg_meta = [], []
    bounds = ds.segment_bounds(rate)
    last_of: dict[str, Any] = {}  # controller name -> its latest segment's controller
    for j, ((start, stop), seg) in enumerate(zip(bounds, ds.schedule, strict=True)):
        cfg = ds.controllers[seg.controller]
        with ui.stage("calibration", ds.name):
            ctrl = make_controller(cfg, system, bounds[j - 1][1] - bounds[j - 1][0] if j else 0)
            _command_matrices(system, cfg.modes)
        if getattr(cfg, "train", None) == "keep":  # checked: an earlier one trained it
            ctrl.filter_source = last_of[cfg.filter_from]
        last_of[seg.controller] = ctrl
        ctrl.cm_weights = system.modal_gains(cfg.modes, 1.0, cfg.lo_gain, cfg.ho_gain, cfg.cof_lod)
        segments.append(Segment(start, stop, ctrl, seg.drop_frames))
        seg_meta.append({
            "index": j, "label": seg.label or seg.controller, "controller": seg.controller,
            "start": start, "stop": stop, "drop_frames": seg.drop_frames,
            "compare_to": ds.reference_index(j), "settings": ctrl.settings(),
        })
    attrs = {"night_time_s": night_time_s, "frame_rate_hz": rate, "target": plan.target.name,
             "h_mag": plan.target.h_mag, "n_modes_max": system.n_modes_max,
             "n_actuators": system.dm.n_actuators, "delay_frames": plan.system.delay_frames,
             **_wind_attrs(plan)}
    for r in recorders:
        r.begin_dataset(ds.name, attrs, n_frames, seg_meta)
    with ui.stage("science", ds.name):
        science = ScienceSession.for_dataset(plan, index, system, sci_rng)
    with ui.stage("loop", ds.name):
        loop = ClosedLoop(system, atm, plan.target.h_mag, noise_rng,
                          Recording(plan.record.command_every, plan.record.map_every,
                                    plan.record.modal),
                          history_frames=history_frames(ds, rate), **science.loop_hooks())
    ui.clock.first_frame()
    loop.settle(segments[0].controller, SETTLE_FRAMES)
    science.reset()  # the settling frames are not part of the dataset
    ui.start_dataset(ds.name, n_frames)
    written = 0
    for block in loop.run(segments, should_stop=flag):
        for r in recorders:
            r.write(block)
        _write_exposures(science.pop_images(), recorders, rate)
        written += block.n
        ui.advance(block.n, seg_meta[int(block.segment[-1])]["label"])
    status = "complete" if written == n_frames else "incomplete"
    results = science.results()
    if results is not None:
        science_results[ds.name] = results
        for r in recorders:
            r.write_attrs({"science": results.to_dict(ds.comparisons())})
    for r in recorders:
        r.end_dataset(status)
    return status


def _wind_attrs(plan: Plan) -> dict[str, Any]:
    """The wind the recorders show: the layers' 5/3-moment speed and the wind log."""
    from .sim.turbulence import effective_wind_speed

    layers = plan.atmosphere.layers
    speed = effective_wind_speed([la.wind_speed_ms for la in layers],
                                 [la.cn2_fraction for la in layers])
    return {"wind_speed_ms": speed, "wind_speed_log": plan.atmosphere.wind_speed_log}


def _command_matrices(system: AOSystem, n_modes: int) -> None:
    """Make (or read from the cache) what the loop will ask of the system for n modes:
    A_n for the linear sensor's streamed measurements, CM_n for a sensor measured frame by
    frame (so the set-up, not the first block, pays for them)."""
    if system.linear_sensor:
        if n_modes < system.n_modes_max:
            system.reduction(n_modes)
    else:
        system.command_matrix(n_modes)


def _write_exposures(images: list, recorders: list[Any], rate: float) -> None:
    """Coronagraphic exposures to the records (HDF5 and rerun playback)."""
    if not images:
        return
    frames = np.array([f for f, _, _ in images], dtype=np.int64)
    stack = np.stack([img for _, img, _ in images]).astype(np.float32)
    for r in recorders:
        r.write_exposures(frames, stack, rate)


def _summarise(
    run_dir: Path, plan: Plan, status: str, message: str, science: dict[str, Any],
    wfs_engine: str | None = None, outcomes: list[DatasetOutcome] | None = None,
    timings: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """summary.json / summary.md of what was measured, whatever the run's end.

    Each step (ratios, intervals, optical gains, figures) that fails is named under
    ``summary_problems`` instead of leaving the run without a summary.
    """
    from .figures import plot_rms_pdfs, plot_rms_timeseries
    from .metrics.stats import ratio_rows
    from .metrics.summary import build_summary, write_summary

    h5 = run_dir / "telemetry.h5"
    problems: list[str] = []
    rows: list[dict[str, Any]] = []
    extra: dict[str, Any] = {"wfs_model": plan.system.wfs.model}
    try:
        rows = ratio_rows(h5)
        _add_intervals(rows, h5, plan, science, run_dir)
    except Exception as exc:
        problems.append(f"ratios: {_describe_error(exc)}")
    if wfs_engine:
        extra["wfs_fft_engine"] = wfs_engine
    if message or (outcomes and any(o.error for o in outcomes)):
        extra["message"] = message or next(f"{o.name}: {o.error}" for o in outcomes or []
                                           if o.error)
    if outcomes is not None:
        extra["dataset_status"] = [
            {"name": o.name, "status": o.status, "frames_written": o.frames_written,
             "n_frames": o.n_frames, "error": o.error or None} for o in outcomes
        ]
    if plan.atmosphere.replay:
        from .sim.replay_atmosphere import replay_notes

        extra["atmosphere_notes"] = replay_notes()
    if timings:
        extra["timings"] = timings
    if plan.system.wfs.optical_gains.every:
        from .metrics.optical_gains import optical_gain_table, plot_optical_gains

        try:
            gains = optical_gain_table(h5)
            if gains:
                extra["optical_gains"] = gains
                plot_optical_gains(gains, run_dir / "optical_gains.png")
        except Exception as exc:
            problems.append(f"optical gains: {_describe_error(exc)}")
    try:
        plot_rms_timeseries(h5, run_dir / "rms_timeseries.png")
        plot_rms_pdfs(h5, run_dir / "rms_pdfs.png")
    except ValueError:  # nothing recorded yet (interrupted in the first block)
        pass
    except Exception as exc:
        problems.append(f"figures: {_describe_error(exc)}")
    if problems:
        extra["summary_problems"] = problems
    summary = build_summary(plan.name, status, plan.seed, rows, extra)
    try:
        write_summary(run_dir, summary)
    except OSError as exc:
        summary["summary_problems"] = [*problems, f"summary files: {_describe_error(exc)}"]
    return summary


def _add_intervals(
    rows: list[dict[str, Any]], h5: Path, plan: Plan, science: dict[str, Any], run_dir: Path,
) -> None:
    """The contrast columns where imaged (the RMS ratios' intervals come with the rows)."""
    from .science import contrast_rows
    from .science.ratios import ADI_CI_METHOD, segment_contrast

    rng = np.random.default_rng(np.random.SeedSequence([plan.seed, 7]))
    for name, results in science.items():
        from .science.figures import plot_contrast_curves, plot_contrast_gain

        pairs = [(r["reference_index"], r["segment_index"]) for r in rows
                 if r["dataset"] == name and r["reference_index"] is not None]
        by_pair = {(c["reference_index"], c["segment_index"]): c
                   for c in contrast_rows(results, pairs, rng, n_boot=500)}
        for row in rows:
            if row["dataset"] == name and row["reference_index"] is None:
                row.update(segment_contrast(results, row["segment_index"]))
            c = by_pair.get((row["reference_index"], row["segment_index"]))
            if row["dataset"] == name and c is not None:
                row.update({k: v for k, v in c.items() if k not in row or k.startswith("contrast")})
                row["ci_method"] |= {k: ADI_CI_METHOD if k.endswith("_adi_ci") else
                                     CONTRAST_CI_METHOD for k in c if k.endswith("_ci")}
        plot_contrast_curves(results, run_dir / f"contrast_curves_{name}.png", pairs=pairs)
        if pairs:
            plot_contrast_gain(results, pairs, run_dir / f"contrast_gain_{name}.png", rng)


class _Progress:
    """A rich progress bar per dataset: segment, frames/s and ETA (silent if disabled);
    before it, one row per set-up stage with what the calibration cache did and its time."""

    def __init__(self, enabled: bool, plan: Plan) -> None:
        self.enabled = enabled
        self._bar = None
        self._task = None
        self._t0 = 0.0
        self._done = 0
        self._inside = False
        self._row = None
        self._rows: dict[tuple[str, str], tuple[Any, float, list[str]]] = {}
        self._products: list[str] = []
        self.clock = SetupClock(self._on_cache)
        if enabled:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(
                TextColumn("[bold]{task.fields[dataset]}[/] {task.fields[segment]}"),
                BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[fps]}"),
                TimeRemainingColumn(),
            )

    def __enter__(self) -> _Progress:
        if self._bar is not None:
            self._bar.__enter__()
        self._inside = True
        return self

    def __exit__(self, *exc) -> None:
        self._inside = False
        if self._bar is not None:
            self._bar.__exit__(*exc)

    @contextmanager
    def stage(self, name: str, dataset: str = "") -> Iterator[None]:
        """A set-up stage: a row while it runs (what is being built or read), then its time.

        Outside the ``with`` block (the system, before the run folder exists) the display
        runs for the stage only, so an error after it leaves no live display behind.
        """
        bar = self._bar
        if bar is not None and not self._inside:
            bar.start()
        title = f"set-up {dataset}".rstrip()
        row, before, self._products = self._rows.get((title, name), (None, 0.0, []))
        if bar is not None and row is None:  # one row per stage and dataset (segments add up)
            row = bar.add_task("", total=1, dataset=title, segment=name, fps="")
        self._row = row
        t0 = time.perf_counter()
        try:
            with self.clock.stage(name):
                yield
        finally:
            took = before + time.perf_counter() - t0
            self._rows[title, name] = (row, took, self._products)
            if bar is not None:
                bar.update(row, completed=1, segment=self._describe(name), fps=f"{took:.2f} s")
                if not self._products and took < QUIET_STAGE_S:
                    bar.update(row, visible=False)  # nothing to say (e.g. no science camera)
                if not self._inside:
                    bar.stop()  # the finished row stays printed above the loop's display
                    bar.remove_task(row)
                    self._rows.pop((title, name))
            self._row = None

    def _describe(self, name: str, running: str = "") -> str:
        done = Counter(self._products)
        parts = [f"{n} {s}" if n > 1 else s for s, n in done.items()]
        text = name + (f" ({', '.join(parts)})" if parts else "")
        return text + (f" {running}" if running else "")

    def _on_cache(self, stage: str, event) -> None:
        if self._bar is None or self._row is None:
            return
        if event.status == "start":
            self._bar.update(self._row, segment=self._describe(stage, f"{event.kind}…"))
            return
        word = {"hit": "cache hit", "built": "built", "rebuilt": "rebuilt", "off": "built"}
        self._products.append(f"{event.kind} {word.get(event.status, event.status)}")
        self._bar.update(self._row, segment=self._describe(stage))

    def start_dataset(self, name: str, n_frames: int) -> None:
        if self._bar is not None:
            self._task = self._bar.add_task("", total=n_frames, dataset=name, segment="",
                                            fps="- frames/s")
        self._t0, self._done = time.perf_counter(), 0

    def advance(self, n: int, segment: str) -> None:
        self._done += n
        if self._bar is not None:
            fps = self._done / max(time.perf_counter() - self._t0, 1e-9)
            self._bar.update(self._task, advance=n, segment=segment,
                             fps=f"{fps:,.0f} frames/s")
