"""Rerun recorder: the run as a replayable ``.rrd`` (scalar series, DM and residual maps).

Scalars go out in bulk with ``send_columns`` (one call per series per block, never a
per-frame loop) on two timelines, ``frame`` (sequence) and ``time`` (seconds). Entity
paths are listed in ``docs/telemetry.md``; the layout is ``rerun_layout``'s, the images
with their colour scales ``rerun_images``'.
"""

from __future__ import annotations

import math
import re
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from aoctl.record.rerun_images import ScaledImage, exposure_image, map_image, nice_ceil
from aoctl.record.rerun_layout import (
    HEADROOM,
    LABEL_COLOR,
    R0_COLOR,
    RMS_STYLE,
    SEGMENT_COLORS,
    SWITCH_COLOR,
    WIND_COLOR,
    DatasetLayout,
    make_blueprint,
)
from aoctl.record.rerun_space import rrd_space_needed
from aoctl.record.segments import normalise_segments
from aoctl.record.status import RUNNING, ClosesOnExit, check_status
from aoctl.sim.telemetry import TelemetryBlock

APPLICATION_ID = "aoctl"
#: Telemetry series -> entity path below ``datasets/<name>/``.
SERIES_PATHS: dict[str, str] = {
    "wfs_rms_nm": "rms/wfs",
    "wfs_rms_cm_nm": "rms/wfs_cm",
    "true_rms_controlled_nm": "rms/true_controlled",
    "true_rms_dm_nm": "rms/true_dm",
    "true_rms_pupil_nm": "rms/true_pupil",
    "r0_m": "r0",
}
MAP_PATHS = {"dm_maps": "dm_map", "residual_maps": "residual_map"}
WIND_EVERY = 10  # frames between wind samples (the wind log changes over seconds)


def new_recording_id(run_name: str = "") -> str:
    """A recording id unique to one run (two recordings with one id clash in the viewer)."""
    return f"{run_name}-{uuid.uuid4().hex}" if run_name else uuid.uuid4().hex


def entity_name(name: str) -> str:
    """A dataset name as one entity path part (``/`` and spaces become ``_``)."""
    return re.sub(r"[^A-Za-z0-9_.\-]", "_", name) or "_"


class RerunRecorder(ClosesOnExit):
    """Write a run's playback recording to ``path``; same lifecycle as ``HDF5Recorder``.

    ``sinks`` (rerun sinks, e.g. a gRPC server for live viewing) replace the file when
    ``path`` is None; ``every`` > 1 sends only every ``every``-th frame of the per-frame
    series (and each switch frame), ``maps_every`` > 1 only every ``maps_every``-th of
    the recorded maps (exposures and contrast curves are all sent).
    """

    def __init__(self, path: str | Path | None, recording_id: str, run_name: str, *,
                 sinks: list[Any] | None = None, every: int = 1, maps_every: int = 1) -> None:
        if (path is None) == (sinks is None):
            raise ValueError("give either a path or sinks")
        if every < 1 or maps_every < 1:
            raise ValueError(f"every and maps_every must be >= 1. Got {every}, {maps_every}.")
        self.path = Path(path) if path is not None else None
        self.recording_id = recording_id
        self.every, self.maps_every = int(every), int(maps_every)
        self._maps_seen = 0
        self._scales: dict[str, list[str]] = {}
        self._rec: rr.RecordingStream | None = rr.RecordingStream(
            application_id=APPLICATION_ID, recording_id=recording_id
        )
        if self.path is not None:
            self._rec.save(self.path, default_blueprint=make_blueprint([]))
        else:
            self._rec.set_sinks(*sinks, default_blueprint=make_blueprint([]))
        self._rec.send_recording_name(run_name)
        self._rec.send_property("aoctl", rr.AnyValues(run_name=run_name, status=RUNNING))
        self._run_name = run_name
        self._layouts: list[DatasetLayout] = []
        self._current: str | None = None
        self._segments: list[dict[str, Any]] = []
        self._last: tuple[int, float] | None = None
        self._wind: tuple[float, list | None, float] | None = None

    @property
    def _datasets(self) -> list[str]:
        return [d.ent for d in self._layouts]

    @property
    def _layout(self) -> DatasetLayout:
        return self._layouts[-1]

    def _send_blueprint(self) -> None:
        self._require_rec().send_blueprint(make_blueprint(self._layouts), make_active=True,
                                           make_default=True)

    def begin_dataset(
        self, name: str, attrs: Mapping[str, Any], n_frames: int, segments: Sequence[Mapping]
    ) -> None:
        """Announce a dataset: static description, series names, updated blueprint."""
        rec = self._require_rec()
        if self._current is not None:
            raise RuntimeError(f"dataset {self._current!r} is still open: call end_dataset first")
        ent = entity_name(name)
        if ent in self._datasets:
            raise ValueError(f"dataset {name!r} (entity {ent!r}) was already recorded")
        self._current, self._segments, self._last = ent, normalise_segments(segments), None
        self._maps_seen = 0
        self._layouts.append(DatasetLayout(ent, name))
        rec.log(f"datasets/{ent}/info", rr.TextDocument(
            _describe(name, attrs, n_frames, self._segments), media_type="text/markdown"
        ), static=True)
        for sub, (label, color) in RMS_STYLE.items():
            rec.log(f"datasets/{ent}/{sub}", rr.SeriesLines(names=label, colors=[color],
                                                            widths=[1.2]), static=True)
        rec.log(f"datasets/{ent}/r0", rr.SeriesLines(names="r0 [m]", colors=[R0_COLOR]),
                static=True)
        rec.log(f"datasets/{ent}/segment", rr.SeriesLines(names=f"{name} segment"), static=True)
        for seg in self._segments[1:]:
            rec.log(f"datasets/{ent}/rms/switch_{seg['index']}", rr.SeriesLines(
                names=f"switch to {_state(seg)}", colors=[SWITCH_COLOR], widths=[2.0],
                aggregation_policy="Off"), static=True)  # "Off": both rows, a vertical line
        states = [_state(s) for s in self._segments]
        rec.log(f"datasets/{ent}/controller", rr.StateConfiguration(
            values=states, labels=states,
            colors=[SEGMENT_COLORS[i % len(SEGMENT_COLORS)] for i in range(len(states))],
        ), static=True)
        self._wind = None
        if attrs.get("wind_speed_ms") is not None:
            self._wind = (float(attrs["wind_speed_ms"]), attrs.get("wind_speed_log"),
                          float(attrs.get("night_time_s") or 0.0))
            rec.log(f"datasets/{ent}/wind", rr.SeriesLines(names="wind [m/s]",
                                                           colors=[WIND_COLOR]), static=True)
        self._send_blueprint()

    def write(self, block: TelemetryBlock) -> None:
        """Send one block: every scalar series in bulk, switch messages, decimated maps."""
        rec, ent = self._require_rec(), self._require_dataset()
        if block.n == 0:
            return
        frame = np.asarray(block.frame, np.int64)
        time_s = np.asarray(block.time_s, np.float64)
        self._update_rms_range(block)
        kept = self._kept(frame)
        for field, values in block.series.items():
            sub = SERIES_PATHS.get(field, f"series/{entity_name(field)}")
            values = np.asarray(values, np.float64)
            ok = np.isfinite(values) & kept  # sampled series (fitting error): NaN between
            if ok.any():
                rec.send_columns(
                    f"datasets/{ent}/{sub}", indexes=_indexes(frame[ok], time_s[ok]),
                    columns=rr.Scalars.columns(scalars=values[ok]),
                )
        rec.send_columns(
            f"datasets/{ent}/segment", indexes=_indexes(frame[kept], time_s[kept]),
            columns=rr.Scalars.columns(scalars=np.asarray(block.segment, np.float64)[kept]),
        )
        self._log_wind(rec, ent, frame, time_s)
        self._log_switches(rec, ent, frame, time_s)
        self._log_maps(rec, ent, block, frame, time_s)
        self._log_gains(rec, ent, block, frame, time_s)
        self._log_wind_walk(rec, ent, block, frame, time_s)
        self._last = (int(frame[-1]), float(time_s[-1]))
        rec.flush()

    def _kept(self, frame: np.ndarray) -> np.ndarray:
        """Frames whose series are sent: all, or every ``every``-th and each switch."""
        if self.every == 1:
            return np.ones(frame.shape, bool)
        kept = frame % self.every == 0
        kept |= np.isin(frame, [s["start"] for s in self._segments])
        return kept

    def _update_rms_range(self, block: TelemetryBlock) -> None:
        """Keep the RMS axis at HEADROOM x the largest RMS (99.5th percentile) so far."""
        values = [np.asarray(block.series[f], np.float64) for f, sub in SERIES_PATHS.items()
                  if sub.startswith("rms/") and f in block.series]
        finite = np.concatenate(values)[np.isfinite(np.concatenate(values))] if values else []
        if not len(finite):
            return
        need = HEADROOM * float(np.percentile(finite, 99.5))
        step = nice_ceil(need / 10.0)
        top = math.ceil(need / step) * step
        if self._layout.rms_top is None or top > self._layout.rms_top:
            self._layout.rms_top = top
            self._send_blueprint()

    def _log_wind(self, rec, ent: str, frame: np.ndarray, time_s: np.ndarray) -> None:
        """Wind speed (the layers' 5/3-moment times the wind log's factor) every WIND_EVERY."""
        if self._wind is None:
            return
        speed, log, night_t0 = self._wind
        sel = frame % WIND_EVERY == 0
        if not sel.any():
            return
        factor = np.ones(int(sel.sum()))
        if log:
            ts, fs = zip(*log, strict=True)
            factor = np.interp(night_t0 + time_s[sel], ts, fs)
        rec.send_columns(f"datasets/{ent}/wind", indexes=_indexes(frame[sel], time_s[sel]),
                         columns=rr.Scalars.columns(scalars=speed * factor))

    def _log_wind_walk(self, rec, ent: str, block: TelemetryBlock, frame, time_s) -> None:
        """The wind walk's log (HDF5 ``wind_*``): each screen's speed and direction, at the
        frames the loop logged them (``atmosphere.wind_walk.log_every``)."""
        if not block.wind_frame.size:
            return
        n_screens = block.wind_speed_ms.shape[1]
        if not self._layout.wind_walk:
            self._layout.wind_walk = True
            for i in range(n_screens):
                rec.log(f"datasets/{ent}/wind/screen_{i}",
                        rr.SeriesLines(names=f"screen {i} [m/s]"), static=True)
                rec.log(f"datasets/{ent}/wind_direction/screen_{i}",
                        rr.SeriesLines(names=f"screen {i} [deg]"), static=True)
            self._send_blueprint()
        idx = _indexes(block.wind_frame, np.interp(block.wind_frame, frame, time_s))
        for i in range(n_screens):
            for sub, values in (("wind", block.wind_speed_ms), ("wind_direction",
                                                                 block.wind_direction_deg)):
                rec.send_columns(f"datasets/{ent}/{sub}/screen_{i}", indexes=idx,
                                 columns=rr.Scalars.columns(
                                     scalars=np.asarray(values[:, i], np.float64)))

    def _log_gains(self, rec, ent: str, block: TelemetryBlock, frame, time_s) -> None:
        """The diffractive pyramid's optical gains, one scalar series per probed KL mode."""
        if not block.gain_frame.size:
            return
        if not self._layout.gains:
            self._layout.gains = True
            self._send_blueprint()
        times = np.interp(block.gain_frame, frame, time_s)
        for col in range(block.gain_modes.shape[1]):
            modes = block.gain_modes[:, col]
            for mode in np.unique(modes[modes >= 0]):
                sel = modes == mode
                rec.send_columns(
                    f"datasets/{ent}/optical_gains/mode_{int(mode):03d}",
                    indexes=_indexes(block.gain_frame[sel], times[sel]),
                    columns=rr.Scalars.columns(
                        scalars=np.asarray(block.optical_gains[sel, col], np.float64)),
                )

    def write_exposures(self, frames: np.ndarray, images: np.ndarray,
                        frame_rate_hz: float = 1000.0) -> None:
        """Science exposures (log10 contrast, with the scale) at the frame each one ends."""
        rec, ent = self._require_rec(), self._require_dataset()
        for f, img in zip(frames, images, strict=True):
            rec.set_time("frame", sequence=int(f))
            rec.set_time("time", duration=float(f) / frame_rate_hz)
            self._log_image(rec, f"datasets/{ent}/science/exposure", "science/exposure",
                            exposure_image(img))
        rec.reset_time()
        if len(frames) and not self._layout.science:
            self._layout.science = True
            self._send_blueprint()
        rec.flush()

    def write_attrs(self, attrs: Mapping[str, Any]) -> None:
        """The science camera's contrast curves, when given (other results: HDF5 only)."""
        science = attrs.get("science")
        if not isinstance(science, Mapping) or not science.get("segments"):
            return
        rec, ent = self._require_rec(), self._require_dataset()
        from aoctl.record.rerun_contrast import contrast_plot

        plot = contrast_plot(science)
        if plot is None:
            return
        base = f"datasets/{ent}/science/contrast"
        rec.log(f"{base}/axes", rr.LineStrips2D(plot.axes, colors=[(150, 150, 150)],
                                                radii=[0.012]), static=True)
        rec.log(f"{base}/ticks", rr.Points2D(plot.tick_xy, labels=plot.tick_labels,
                                             radii=[0.02], colors=[LABEL_COLOR],
                                             show_labels=True), static=True)
        rec.log(f"{base}/curves", rr.LineStrips2D(
            plot.curves, labels=plot.labels, radii=[0.03], show_labels=True,
            colors=[SEGMENT_COLORS[i % len(SEGMENT_COLORS)] for i in plot.segment_index],
        ), static=True)
        self._layout.contrast_bounds = plot.bounds
        self._send_blueprint()
        rec.flush()

    def end_dataset(self, status: str, error: str | None = None) -> None:
        """Log the dataset's final status (and the error that ended it) and flush."""
        rec, ent = self._require_rec(), self._require_dataset()
        check_status(status)
        if self._last is not None or error:
            if self._last is not None:
                rec.set_time("frame", sequence=self._last[0])
                rec.set_time("time", duration=self._last[1])
            text = f"dataset ended: {status}" + (f" ({error})" if error else "")
            rec.log(f"datasets/{ent}/events",
                    rr.TextLog(text, level="ERROR" if error else "INFO"))
            rec.reset_time()
        self._current = None
        rec.flush()

    def close(self, status: str = "complete", error: str | None = None) -> None:
        """End an open dataset, record the run status, flush and finish the file."""
        if self._rec is None:
            return
        check_status(status)
        if self._current is not None:
            self.end_dataset(status, error)
        props = {"run_name": self._run_name, "status": status} | ({"error": error} if error else {})
        self._rec.send_property("aoctl", rr.AnyValues(**props))
        self._rec.flush()
        self._rec.disconnect()
        self._rec = None

    def leave(self) -> None:
        """Flush and finish the file without an end status (the run went away without
        closing it: readers see ``running``, as for a killed writer)."""
        if self._rec is not None:
            self._rec.flush()
            self._rec.disconnect()
            self._rec = None

    def space_needed(self, block: TelemetryBlock | None = None,
                     exposures: np.ndarray | None = None) -> int:
        """Bytes the next write may add to the file (``rerun_space.rrd_space_needed``)."""
        if self.path is None:  # a live stream to a viewer writes nothing here
            return 0
        return rrd_space_needed(block, exposures)

    # -- helpers ---------------------------------------------------------------------
    def _log_switches(
        self, rec: rr.RecordingStream, ent: str, frame: np.ndarray, time_s: np.ndarray
    ) -> None:
        """At the first frame of every segment that starts in this block: a text event,
        the segment state and (for a switch) a vertical line across the RMS axis."""
        for seg in self._segments:
            hit = np.flatnonzero(frame == seg["start"])
            if hit.size:
                f, t = int(frame[hit[0]]), float(time_s[hit[0]])
                rec.set_time("frame", sequence=f)
                rec.set_time("time", duration=t)
                text = f"segment {seg['index']} '{seg['label']}': controller {seg['controller']}"
                if seg["drop_frames"]:
                    text += f", {seg['drop_frames']} frames dropped"
                rec.log(f"datasets/{ent}/events", rr.TextLog(text, level="INFO"))
                rec.log(f"datasets/{ent}/controller", rr.StateChange(state=_state(seg)))
                if seg["index"] > 0:
                    top = self._layout.rms_top or 1.0
                    rec.send_columns(
                        f"datasets/{ent}/rms/switch_{seg['index']}",
                        indexes=_indexes(np.array([f, f]), np.array([t, t])),
                        columns=rr.Scalars.columns(scalars=np.array([0.0, top])),
                    )
        rec.reset_time()

    def _log_maps(
        self, rec: rr.RecordingStream, ent: str, block: TelemetryBlock,
        frame: np.ndarray, time_s: np.ndarray,
    ) -> None:
        """Each decimated map as an image with its nm scale at its frame (NaN: grey)."""
        if not block.map_frame.size:
            return
        times = np.interp(block.map_frame, frame, time_s)
        for field, sub in MAP_PATHS.items():
            maps = getattr(block, field)
            if not maps.size:
                continue
            for k, (f, t) in enumerate(zip(block.map_frame, times, strict=True)):
                if (self._maps_seen + k) % self.maps_every:
                    continue
                rec.set_time("frame", sequence=int(f))
                rec.set_time("time", duration=float(t))
                self._log_image(rec, f"datasets/{ent}/{sub}", sub, map_image(maps[k]))
        self._maps_seen += int(block.map_frame.size)
        rec.reset_time()

    def _log_image(self, rec: rr.RecordingStream, path: str, sub: str,
                   image: ScaledImage) -> None:
        """An image with its colour bar, and the bar's labels beside it."""
        rec.log(path, rr.Image(image.rgb))
        if self._scales.get(path) != image.tick_labels:  # latest-at: log only changes
            self._scales[path] = image.tick_labels
            rec.log(f"{path}/scale", rr.Points2D(image.tick_xy, labels=image.tick_labels,
                                                 radii=[0.02], colors=[LABEL_COLOR],
                                                 show_labels=True))
        if sub not in self._layout.map_bounds:
            self._layout.map_bounds[sub] = (float(image.width), float(image.rgb.shape[0]))
            self._send_blueprint()

    def _require_rec(self) -> rr.RecordingStream:
        if self._rec is None:
            raise RuntimeError(f"recorder for {self.path or 'the live view'} is closed")
        return self._rec

    def _require_dataset(self) -> str:
        if self._current is None:
            raise RuntimeError("no dataset is open: call begin_dataset first")
        return self._current


def _indexes(frame: np.ndarray, time_s: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn("frame", sequence=frame), rr.TimeColumn("time", duration=time_s)]


def _state(seg: Mapping[str, Any]) -> str:
    """The state timeline's text for a segment: its label and controller."""
    if seg["label"] == seg["controller"]:
        return str(seg["label"])
    return f"{seg['label']} ({seg['controller']})"



def _describe(name: str, attrs: Mapping[str, Any], n_frames: int, segments: list[dict]) -> str:
    lines = [f"# dataset {name}", "", f"{n_frames} frames", ""]
    lines += [f"- **{k}**: `{v}`" for k, v in attrs.items()]
    lines += ["", "| # | label | controller | start | stop | drop | compare_to | settings |",
              "|---|---|---|---|---|---|---|---|"]
    for s in segments:
        ref = "" if s["compare_to"] is None else s["compare_to"]
        lines.append(
            f"| {s['index']} | {s['label']} | {s['controller']} | {s['start']} | {s['stop']} "
            f"| {s['drop_frames']} | {ref} | `{s['settings']}` |"
        )
    return "\n".join(lines)
