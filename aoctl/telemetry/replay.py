"""Predictors trained and run offline on a recorded POL sequence (``aoctl replay``).

The POL w(t) of the telemetry is the open-loop measurement the WFS would have made (its
noise included), exactly: w(j) = y(j) + w0 c[j - n0] + w1 c[j - n0 - 1]. So the closed loop
of any linear-sensor controller can be re-run on it frame by frame with the same delay
model as the simulator (``aoctl.sim.loop``):

    y(j) = w(j) - (w0 c[j - n0] + w1 c[j - n0 - 1]),    c[j] = controller.step(y(j)).

Windows: with two or more segments, the predictor takes over at the start of the last
segment (as the schedule did) and trains on the frames before it with its own rule
(``train``, ``train_frames``); the evaluation window is the last segment minus its
``drop_frames``. With one segment the switch is half way. The reference is the controller
that ran before the switch (its recorded settings; the paper's integrator, keck_nominal,
when the file does not say).

Results: per mode and in total the open-loop prediction error of w(t + lag) on the
evaluation window (the filter the controller had at the end of the re-run) against the
persistence predictor w(t) and against the residual the reference controller left
(measured); and the expected closed-loop ratio: median RMS of the re-run reference over
median RMS of the re-run predictor on the evaluation window (the summary's convention,
> 1: the predictor is better).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import ValidationError
from threadpoolctl import threadpool_limits

from aoctl.control.base import LoopHistory
from aoctl.control.config import IntegratorConfig
from aoctl.control.eof import predict_series
from aoctl.sim.lfilter import lfilter
from aoctl.sim.system import delay_weights

from .format import Telemetry, TelemetryError


@dataclass
class TelemetrySystem:
    """What ``control.registry.make_controller`` needs of a system, from the telemetry's
    modes. The recorded POL already carries the instrument's errors, so no controller's
    model (``system.model_errors``) is added on replay."""

    n_modes_max: int
    frequency_lod: np.ndarray

    def modal_gains(self, n_modes: int, gain: float, lo_gain: float, ho_gain: float,
                    cof_lod: float) -> np.ndarray:
        """g times the LO gain below CoF (lambda/D) and the HO gain above, per mode."""
        f = self.frequency_lod[:n_modes]
        return gain * np.where(f < cof_lod, lo_gain, ho_gain)


def windows(tel: Telemetry) -> tuple[int, int, int]:
    """(switch, eval_start, previous_segment_frames): where the predictor takes over, where
    the evaluation starts (after the last segment's dropped frames) and the training pool."""
    segs = tel.segments
    if len(segs) >= 2:
        last, prev = segs[-1], segs[-2]
        return last["start"], last["start"] + int(last.get("drop_frames", 0)), \
            prev["stop"] - prev["start"]
    half = tel.n_frames // 2
    return half, half, half - tel.first_valid


def reference_config(tel: Telemetry, modes: int) -> tuple[IntegratorConfig, str]:
    """The integrator that ran before the switch, and where its settings came from."""
    segs = tel.segments
    ran = segs[-2] if len(segs) >= 2 else (segs[0] if segs else None)
    settings = dict((ran or {}).get("settings") or {})
    if settings.get("controller") == "integrator":
        keys = set(IntegratorConfig.model_fields) - {"kind"}
        try:
            cfg = IntegratorConfig(**{k: v for k, v in settings.items() if k in keys})
        except ValidationError as err:
            raise TelemetryError(f"controller settings of segment {ran.get('label')!r}: not a "
                                 f"valid integrator ({err.errors()[0]['msg']})") from None
        return cfg, f"recorded settings of segment {ran.get('label')!r}"
    return IntegratorConfig(modes=modes), ("the paper's integrator (keck_nominal: g 0.4, "
                                           "k 0.99, LO 1 / HO 0.4 at CoF 5): the file does "
                                           "not say which integrator ran")


def integrator_run(w: np.ndarray, ctrl: Any, delay_frames: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The leaky integrator's closed loop on the POL from a flat DM, as an exact IIR per mode:
    c[j] - k c[j-1] + g w0 c[j-n0] + g w1 c[j-n0-1] = g w(j) (the law of ``step`` with
    y = w - w0 c[j-n0] - w1 c[j-n0-1]); returns the commands C and residuals Y (T, m)."""
    n0, w0, w1 = delay_weights(delay_frames)
    T, m = w.shape
    g = np.zeros(m)
    g[: ctrl.n_modes] = ctrl.gains
    C = np.zeros((T, m))
    for gain in np.unique(g[g != 0]):
        cols = np.nonzero(g == gain)[0]
        a = np.zeros(n0 + 2)
        a[0] = 1.0
        a[1] -= ctrl.leak
        a[n0] += gain * w0
        a[n0 + 1] += gain * w1
        C[:, cols] = lfilter([gain], a, w[:, cols].astype(np.float64), axis=0)
    P = np.zeros((T, m))
    P[n0:] += w0 * C[: T - n0]
    P[n0 + 1 :] += w1 * C[: T - n0 - 1]
    return C, w - P


def emulate(w: np.ndarray, delay_frames: float, schedule: list[tuple[int, Any]],
            history_frames: int, stop: int | None = None,
            state: tuple[LoopHistory, Any] | None = None, start: int = 0) -> dict[str, Any]:
    """Re-run the closed loop on the POL ``w`` (T, m): residual RMS per frame.

    ``schedule``: (first frame, controller) pairs; each controller ``start``s from the loop
    history when its frame comes. ``state`` continues an earlier run from frame ``start``;
    ``snapshot_at`` returns a deep copy of (history, controller) taken at that frame.
    """
    T, m = w.shape
    stop = T if stop is None else stop
    n0, w0, w1 = delay_weights(delay_frames)
    if state is None:
        history = LoopHistory(m, max(history_frames, n0 + 2), (n0, w0, w1))
    else:
        history = state[0]
    rms = np.zeros(stop - start)
    cmds, meas = history.commands, history.measurements
    y_full = np.zeros(m)
    ctrl = state[1] if state is not None else None
    starts = dict(schedule)
    for j in range(start, stop):
        if j in starts:
            ctrl = starts[j]
            ctrl.start(history)
        n = ctrl.n_modes
        y = w[j] - w0 * cmds.get(n0) - w1 * cmds.get(n0 + 1)  # c[j - n0], c[j - n0 - 1]
        y_full[:n] = y[:n]
        meas.push(y_full)
        c = ctrl.step(y[:n].astype(float))
        cmds.push(c)
        rms[j - start] = math.sqrt(float(np.dot(y[:n], y[:n])))
        if not np.isfinite(rms[j - start]) or rms[j - start] > 1e7:
            raise TelemetryError(f"the replayed loop diverged at frame {j} (unstable settings "
                                 f"for this telemetry)")
    return {"rms": rms, "state": (history, ctrl)}


def replay(tel: Telemetry, cfg: Any, name: str | None = None) -> dict[str, Any]:
    """Train ``cfg``'s controller on the telemetry's POL and evaluate it (module docstring)."""
    with threadpool_limits(1, user_api="blas"):
        return _replay(tel, cfg, name or cfg.kind)


def _replay(tel: Telemetry, cfg: Any, name: str) -> dict[str, Any]:
    from aoctl.control.registry import make_controller

    if cfg.modes > tel.n_modes:
        raise TelemetryError(f"controller.modes: the telemetry has {tel.n_modes} modes "
                             f"(got {cfg.modes}; allowed 1..{tel.n_modes})")
    if getattr(cfg, "neighbourhood_pitch", None) is not None:
        raise TelemetryError("controller.neighbourhood_pitch: replay solves the modal filter "
                             "only (got a neighbourhood; allowed: null)")
    if not tel.has_loop:
        raise TelemetryError(f"{tel.source}: replay needs the residual and the commands per "
                             "frame (the file carries the POL only)")
    if tel.modes is not None and tel.modes.frequency_lod is not None:
        freq = tel.modes.frequency_lod
    else:
        freq = np.zeros(tel.n_modes)  # unknown: every mode gets the LO gain
    system = TelemetrySystem(tel.n_modes, freq)
    w = tel.pol()
    T = w.shape[0]
    switch, eval_start, prev = windows(tel)
    if T - eval_start < 1000 or switch - tel.first_valid < 1000:
        raise TelemetryError(f"{tel.source}: too short for replay: {switch} frames before the "
                             f"switch and {T - eval_start} after (allowed: >= 1000 each)")
    ref_cfg, ref_source = reference_config(tel, cfg.modes)
    ref_cfg = ref_cfg.model_copy(update={"modes": min(ref_cfg.modes, tel.n_modes)})
    need = cfg.history_frames(prev) if hasattr(cfg, "history_frames") else 64

    t0 = time.perf_counter()
    ref = make_controller(ref_cfg, system)
    C, Y = integrator_run(w, ref, tel.delay_frames)
    rms_base = np.sqrt(np.sum(Y[:, : ref.n_modes] ** 2, axis=1))
    history = LoopHistory(tel.n_modes, max(need, 64), delay_weights(tel.delay_frames))
    history.commands.extend(C[:switch].astype(np.float32))
    history.measurements.extend(Y[:switch].astype(np.float32))
    ref.command_ = C[switch - 1].copy()
    base = {"rms": rms_base}
    ctrl = make_controller(cfg, system, prev)
    pred = emulate(w, tel.delay_frames, [(switch, ctrl)], need, state=(history, ref),
                   start=switch)
    seconds = time.perf_counter() - t0
    k = eval_start - switch
    rms_ref, rms_pred = base["rms"][eval_start:], pred["rms"][k:]
    out: dict[str, Any] = {
        "source": tel.source, "controller": name, "settings": _settings(ctrl),
        "reference": {"settings": ref.settings(), "from": ref_source},
        "frames": {"switch": switch, "eval_start": eval_start, "eval_stop": T,
                   "train_frames": getattr(ctrl, "n_train_", 0) or None},
        "closed_loop": {
            "reference_median_rms_nm": float(np.median(rms_ref)),
            "predictor_median_rms_nm": float(np.median(rms_pred)),
            "expected_ratio": float(np.median(rms_ref) / np.median(rms_pred)),
            "replay_seconds": seconds,
        },
    }
    measured = _measured(tel, switch, eval_start)
    if measured:
        out["measured"] = measured
        # the re-run reference against the residual measured while it ran (same frames)
        seg = tel.segments[-2] if len(tel.segments) >= 2 else None
        if seg is not None:
            lo, hi = seg["start"] + int(seg.get("drop_frames", 0)), seg["stop"]
            lo = max(lo, 1000)  # after the re-run loop's start-up transient
            if hi - lo > 100:
                out["closed_loop"]["reference_rerun_vs_measured"] = float(
                    np.median(base["rms"][lo:hi]) / measured["reference_median_rms_nm"])
    if hasattr(ctrl, "filter_") and getattr(cfg, "train", "none") != "none":
        out["open_loop"] = _prediction_errors(tel, w, ctrl, cfg, switch, eval_start, prev)
    return out


def _measured(tel: Telemetry, switch: int, eval_start: int) -> dict[str, float] | None:
    """What the recorded loop measured: the reference before the switch, the controller
    that ran after it, and their ratio (the run's own closed-loop ratio)."""
    if len(tel.segments) < 2:
        return None
    prev, last = tel.segments[-2], tel.segments[-1]
    y = tel.residual.astype(np.float64)
    rms = np.sqrt(np.sum(y * y, axis=1))
    a = rms[prev["start"] + int(prev.get("drop_frames", 0)) : prev["stop"]]
    b = rms[eval_start : last["stop"]]
    return {"reference_median_rms_nm": float(np.median(a)),
            "after_switch_median_rms_nm": float(np.median(b)),
            "after_switch_controller": (last.get("settings") or {}).get("controller"),
            "ratio": float(np.median(a) / np.median(b))}


def _prediction_errors(tel: Telemetry, w: np.ndarray, ctrl: Any, cfg: Any, switch: int,
                       eval_start: int, prev: int) -> dict[str, Any]:
    """Open-loop errors of w(t + lag) per mode on the evaluation window [nm^2]."""
    m, L, n = cfg.modes, cfg.lag, cfg.order
    lo = max(tel.first_valid, switch - (cfg.training_frames(prev) or switch))
    W = w[:, :m].astype(np.float64)
    E = W[eval_start:]
    pred = predict_series(ctrl.filter_, E[: len(E) - L], n)  # row i: t = eval_start + n-1+i
    target = E[n - 1 + L :]
    err = target - pred
    persist = E[n - 1 + L :] - E[n - 1 : len(E) - L]
    seg = tel.segments[-2] if len(tel.segments) >= 2 else None
    ref_res = tel.residual[(seg["start"] if seg else lo) : (seg["stop"] if seg else switch), :m]
    v_pred, v_pers = err.var(axis=0), persist.var(axis=0)
    v_ref = ref_res.astype(np.float64).var(axis=0)
    return {
        "train_frames": int(getattr(ctrl, "n_train_", 0)), "eval_frames": int(err.shape[0]),
        "total_rms_nm": {"predictor": float(math.sqrt(v_pred.sum())),
                         "persistence": float(math.sqrt(v_pers.sum())),
                         "reference_residual": float(math.sqrt(v_ref.sum()))},
        "per_mode_variance_nm2": {"predictor": [float(x) for x in v_pred],
                                  "persistence": [float(x) for x in v_pers],
                                  "reference_residual": [float(x) for x in v_ref]},
    }


def _settings(ctrl: Any) -> dict[str, Any]:
    out = dict(ctrl.settings())
    return {k: (float(v) if isinstance(v, np.floating) else v) for k, v in out.items()}
