"""An atmosphere that plays a recorded POL sequence (``atmosphere: {replay: path}``).

Same interface as ``Atmosphere.next_block``, so the loop does not change. What it plays:

* the recorded modes: the POL w(t) of the telemetry (``aoctl.telemetry``), mapped onto this
  system's KL modes by the projection (1/N) S_ours^T S_file on the shared pupil points
  (exact when the file's modes are this system's), with the night's WFS noise removed by a
  Wiener filter per mode (gain max(0, 1 - N / S(f)) from the PSD and its white floor:
  the loop adds the plan's own noise, so the recorded noise is not counted twice). The
  WFS-measured and the true coefficients of these modes are both the POL: the night's
  aliasing cannot be separated from the turbulence;
* looped without a jump: a sequence of T frames plays with period T - B; the first B frames
  of every pass are the last B blended into the first B with weights cos and sin of a
  quarter period (which keep the variance of uncorrelated stretches);
* everything the telemetry cannot give (the DM-space modes beyond the recorded ones, the
  phase beyond the DM for the fitting error and the science camera, and the aliasing of
  those orders into the measured modes) is filled statistically by a synthetic
  frozen-flow atmosphere with the turbulence ``aoctl analyze`` found in the telemetry
  (r0, L0 and the frozen-flow layers), whose recorded modes are replaced by the POL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .atmosphere import Atmosphere, OpenLoopBlock
from .config import AtmosphereConfig, Layer

BLEND_FRAMES = 500  # frames blended at the loop point (0.5 s at 1 kHz)


@dataclass
class ReplaySource:
    """The recorded sequence on this system's modes, and the turbulence found in it."""

    pol: np.ndarray  # (T, n) denoised POL on this system's first n KL modes [nm]
    fill: AtmosphereConfig  # the analysed turbulence for the statistical fill
    notes: list[str]


def load_source(cfg: AtmosphereConfig, system: Any, frame_rate_hz: float) -> ReplaySource:
    """Read, check, analyse and project the telemetry named by ``cfg.replay``."""
    from aoctl.telemetry import TelemetryError, read_telemetry
    from aoctl.telemetry.analyze import analyze, noise_variance, welch_psd

    path = Path(cfg.replay)
    tel = read_telemetry(path)
    if tel.modes is None:
        raise TelemetryError(f"{tel.source}: a replayed atmosphere needs the modal basis "
                             "(modes/shapes and modes/xy)")
    if abs(tel.frame_rate_hz - frame_rate_hz) > 1e-6 * frame_rate_hz:
        raise TelemetryError(f"{tel.source}: recorded at {tel.frame_rate_hz:g} Hz; the plan "
                             f"runs at {frame_rate_hz:g} Hz (allowed: the same rate)")
    P = _projection(tel.modes, system)
    w = tel.pol()[tel.first_valid :]
    if w.shape[0] < 4 * BLEND_FRAMES:
        raise TelemetryError(f"{tel.source}: {w.shape[0]} frames are too few to loop "
                             f"(allowed: >= {4 * BLEND_FRAMES})")
    result = analyze(tel)
    if result.r0_m is None or not result.layers:
        raise TelemetryError(f"{tel.source}: no r0 or frozen-flow layer found for the "
                             "statistical fill of the unrecorded orders")
    f, S = welch_psd(w, tel.frame_rate_hz)
    clean = wiener(w, f, S, noise_variance(f, S, tel.frame_rate_hz), tel.frame_rate_hz)
    total = sum(l["fraction"] for l in result.layers)
    fill = cfg.model_copy(update={
        "r0_m": result.r0_m, "seeing_arcsec": None, "L0_m": result.L0_m, "zenith_deg": 0.0,
        "seeing_log": None, "replay": None,
        "layers": [Layer(cn2_fraction=l["fraction"] / total, wind_speed_ms=l["speed_ms"],
                         wind_direction_deg=l["direction_deg"]) for l in result.layers]})
    notes = [f"atmosphere replayed from {tel.source}: {w.shape[0]} frames of {tel.n_modes} "
             f"recorded modes, looped every {w.shape[0] - BLEND_FRAMES} frames with a "
             f"{BLEND_FRAMES}-frame blend",
             f"filled statistically (not recorded): KL modes beyond the recorded ones, the phase "
             f"beyond the DM, and their aliasing, from r0 {result.r0_m:.3f} m, L0 "
             f"{result.L0_m:.0f} m and {len(result.layers)} frozen-flow layers found in it"]
    return ReplaySource((clean @ P.T).astype(np.float32), fill, notes)


def _projection(modes: Any, system: Any) -> np.ndarray:
    """(n_ours, n_file) map of modal coefficients onto this system's KL modes."""
    from aoctl.telemetry import TelemetryError

    grid = system.grid
    inside = grid.in_pupil
    ours = grid.xy[inside]
    key = {tuple(np.round(p, 6)): i for i, p in enumerate(ours)}
    idx = [key.get(tuple(np.round(p, 6))) for p in modes.xy]
    if any(i is None for i in idx) or len(set(idx)) != len(ours):
        raise TelemetryError("modes/xy: the recorded modes are not on this system's pupil "
                             f"points ({len(ours)} points of pitch {grid.pitch:g} m; allowed: "
                             "the same points, e.g. a run of the same system)")
    S = np.zeros((len(ours), modes.shapes.shape[1]))
    S[idx] = modes.shapes
    n = min(system.n_modes_max, modes.shapes.shape[1])
    return system.basis.shapes[inside, :n].T @ S / len(ours)


def wiener(w: np.ndarray, f: np.ndarray, S: np.ndarray, noise: np.ndarray,
           rate: float) -> np.ndarray:
    """Remove white noise of variance ``noise`` per mode: X(f) max(0, 1 - N / S(f))."""
    T = w.shape[0]
    level = noise * 2.0 / rate  # one-sided white PSD of that variance
    out = np.empty(w.shape, dtype=np.float32)
    ff = np.fft.rfftfreq(T, 1.0 / rate)
    for c0 in range(0, w.shape[1], 32):
        c1 = min(w.shape[1], c0 + 32)
        X = np.fft.rfft(w[:, c0:c1].astype(np.float64), axis=0)
        gain = np.clip(1.0 - level[c0:c1] / np.maximum(S[:, c0:c1], 1e-30), 0.0, 1.0)
        X *= np.column_stack([np.interp(ff, f, gain[:, k]) for k in range(c1 - c0)])
        out[:, c0:c1] = np.fft.irfft(X, n=T, axis=0)
    return out


class ReplayAtmosphere:
    """Plays ``source.pol`` on the recorded modes; a synthetic atmosphere fills the rest."""

    def __init__(self, source: ReplaySource, system: Any, frame_rate_hz: float,
                 rng: np.random.Generator, start_time_s: float = 0.0) -> None:
        self.source = source
        self.notes = source.notes
        self.synthetic = Atmosphere(source.fill, system.grid.xy, system.grid.pitch,
                                    system.functionals.astype(np.float32), frame_rate_hz,
                                    rng, start_time_s)
        self.n_func = system.functionals.shape[0]
        self.nm = system.n_modes_max
        self.n = source.pol.shape[1]
        self.shapes = system.basis.shapes[:, : self.n]
        T = source.pol.shape[0]
        self.period = T - BLEND_FRAMES
        self.offset = int(round(start_time_s * frame_rate_hz))
        self.frame = 0
        self.r0 = float(source.fill.r0_m)

    @property
    def uses_worker(self) -> bool:
        """As ``Atmosphere.uses_worker``: the synthetic fill's."""
        return self.synthetic.uses_worker

    def sequence(self, frames: np.ndarray) -> np.ndarray:
        """POL (len(frames), n) at absolute frames, period T - B: frames t < B of a pass are
        cos(pi t / 2B) w(T - B + t) + sin(pi t / 2B) w(t), the rest w(t)."""
        pol, B, L = self.source.pol, BLEND_FRAMES, self.period
        t = np.mod(np.asarray(frames), L)  # periodic: every pass, the first included
        out = pol[t].astype(np.float32)
        blend = t < B
        if np.any(blend):
            th = (0.5 * math.pi * t[blend] / B)[:, None]
            out[blend] = (np.cos(th) * pol[L + t[blend]] + np.sin(th) * pol[t[blend]])
        return out

    def next_block(
        self, T: int, phase_frames: np.ndarray | None = None, exact: np.ndarray | None = None,
        every_frame: bool = False,
    ) -> tuple[OpenLoopBlock, dict]:
        """As ``Atmosphere.next_block``: the recorded modes replaced by the played POL."""
        syn, phases = self.synthetic.next_block(T, phase_frames, exact, every_frame)
        a = self.sequence(self.offset + self.frame + np.arange(T)).T  # (n, T)
        values = syn.values
        n, nm = self.n, self.nm
        true = slice(self.n_func - nm, self.n_func - nm + n)  # true coefficients: last nm rows
        true_syn = values[true].copy()
        values[true] = a
        if self.n_func > nm:  # the linear sensor's measured coefficients come first
            values[:n] = a
        delta = a - true_syn  # what the recorded modes change in the phase
        if syn.phase is not None:
            syn.phase += (self.shapes @ delta).astype(np.float32)
        for f in phases:
            phases[f] = phases[f] + self.shapes @ delta[:, f]
        self.frame += T
        block = OpenLoopBlock(values, np.full(T, self.r0), np.ones(T), syn.phase)
        return block, phases


_SOURCES: dict[tuple, ReplaySource] = {}


def replay_source(cfg: AtmosphereConfig, system: Any, frame_rate_hz: float) -> ReplaySource:
    """``load_source`` once per file, system and rate in this process (datasets share it)."""
    path = Path(cfg.replay).resolve()
    key = (str(path), path.stat().st_mtime_ns if path.exists() else 0, id(system), frame_rate_hz)
    if key not in _SOURCES:
        _SOURCES.clear()
        _SOURCES[key] = load_source(cfg, system, frame_rate_hz)
    return _SOURCES[key]


def replay_notes() -> list[str]:
    """What the loaded replayed atmosphere plays and fills (for the run's summary)."""
    return [n for src in _SOURCES.values() for n in src.notes]


def check_replay(cfg: AtmosphereConfig, system: Any, frame_rate_hz: float) -> list[str]:
    """Load the replayed telemetry before a run starts; problems as ``PlanError`` lines."""
    from aoctl.plan import PlanError
    from aoctl.telemetry import TelemetryError

    try:
        return replay_source(cfg, system, frame_rate_hz).notes
    except TelemetryError as exc:
        raise PlanError([f"atmosphere.replay: {p}" for p in exc.problems]) from None


def replay_atmosphere(cfg: AtmosphereConfig, system: Any, frame_rate_hz: float,
                      rng: np.random.Generator, start_time_s: float) -> ReplayAtmosphere:
    """The replayed atmosphere of a dataset (the source is loaded once per run)."""
    return ReplayAtmosphere(replay_source(cfg, system, frame_rate_hz), system, frame_rate_hz,
                            rng, start_time_s)
