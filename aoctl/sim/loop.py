"""The closed loop: streams a dataset block by block through a schedule of controllers.

Per frame j (exposure [j, j+1) of the WFS):

    e(j) = m_ol(j) - (w0 c[j - n0] + w1 c[j - n0 - 1])      measured, all DM modes
    y(j) = e_n(j) + A_n e_rest(j)                           CM_n x S: the controlled modes
    c[j] = controller(y up to j)

where m_ol is the open-loop WFS-measured modal signal (turbulence, aliasing and noise) and
(n0, w0, w1) model the fractional loop delay exactly (``AOSystem.delay_weights``). The
loop is linear in the open-loop signal, so the atmosphere is streamed as functionals
(``Atmosphere``) and the per-frame work is a handful of small vector operations.
Telescope vibrations (``vibration.py``, ``system.vibrations``) are added to the open-loop
functionals and phases as they come from the atmosphere, so the WFS and the camera see them.
A controller that is a linear filter per mode (``modal_filter``, e.g. the integrator) is
run for a whole block at once: the closed loop is then an exact IIR filter per mode.

When the true DM differs from the calibrated one (``system.model_errors``, docs/physics.md
4b) the sensor sees it through M: e(j) = m_ol(j) - M (w0 c[j - n0] + w1 c[j - n0 - 1]), the
true residual is a - K c, and with optical gains y = og . y; the integrator's block path is
then the diagonalised filter of ``coupled.py``.

With the diffractive pyramid (``AOSystem.linear_sensor`` false) the loop cannot stream the
measurement: it takes the phase of every frame from the atmosphere, subtracts the DM shape
w0 c[j - n0] + w1 c[j - n0 - 1] (the frame-averaged command: the exposure's two DM states
are not imaged separately, a second-order approximation in the command step), and
measures each frame through the sensor with photon and read noise on the detector:
y(j) = CM_n (S(j) - S_ref). Optical gains are probed every ``optical_gains.every`` frames
and, if asked, compensated: y <- diag(1 / g) y.

True residuals: over exposure j the DM shows c[j - n0] for a fraction w0 of the frame
and c[j - n0 - 1] for w1, so the frame-averaged residual variance in the DM space is
w0 |a(j) - c[j - n0]|^2 + w1 |a(j) - c[j - n0 - 1]|^2 (a: true KL coefficients).
The whole-pupil residual adds the fitting error (exact, from the full phase, every
``fitting_sample_every`` frames and held in between). The screens are exact point samples
of the full-band von Karman field, so power beyond the grid's Nyquist frequency is already
in the samples (aliased into the grid's band) and is not added again.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from ..control.base import BlockFilter, Controller, LoopHistory
from .atmosphere import Atmosphere
from .coupled import ModalCoupling, run_coupled_integrator
from .lfilter import lfilter
from .og_curve import OpticalGainTracker
from .optical_gains import OpticalGainProbe
from .prefetch import BlockPrefetch, one_blas_thread
from .system import AOSystem
from .telemetry import TelemetryBlock
from .vibration import Vibrations
from .wfs import FrameSensor

DIVERGED_NM = 1e6  # a modal command beyond this is a diverged loop
OG_HOLD = 0.05  # the coupled integrator path re-diagonalises when an optical gain moves 5 %


class LoopDivergedError(RuntimeError):
    """The loop's commands left any physical range (unstable settings)."""


@dataclass
class Segment:
    """One stretch of a schedule: frames [start, stop) run by ``controller``."""

    start: int
    stop: int
    controller: Controller
    drop_frames: int = 0


@dataclass
class Recording:
    """What to record besides the per-frame series (0 disables)."""

    command_every: int = 10
    map_every: int = 0
    modal: bool = False  # every frame's modal residual y and command c (docs/telemetry.md)


class ClosedLoop:
    """Runs one dataset through ``segments`` on ``system`` and ``atmosphere``."""

    def __init__(
        self, system: AOSystem, atmosphere: Atmosphere, h_mag: float, rng: np.random.Generator,
        recording: Recording | None = None, history_frames: int = 64,
        reference: np.ndarray | None = None,
        opd_every: int = 0, opd_sink: Callable[[int, np.ndarray], None] | None = None,
    ) -> None:
        """``reference``: CM x S_ref in modal coordinates [nm] (the NCPA slot; zero default).

        ``opd_sink(frame, opd_nm)`` receives the residual OPD on the grid points every
        ``opd_every`` frames (for a science camera); nothing is computed when it is unset.
        """
        self.system = system
        self.atm = atmosphere
        self.rng = rng
        self.rec = recording or Recording()
        nm = system.n_modes_max
        self.n0, self.w0, self.w1 = system.delay_weights()
        self.history = LoopHistory(nm, max(history_frames, self.n0 + 2),
                                   (self.n0, self.w0, self.w1))
        self.linear = system.linear_sensor
        truth = system.truth  # the true DM when it differs from the calibrated one
        self.K = None if truth is None else truth.K  # true KL coefficients per command
        self._K32T = None if truth is None else np.ascontiguousarray(truth.K.T, np.float32)
        self.M = truth.M if truth is not None and self.linear else None  # measured per command
        og_cfg = system.cfg.model_errors.optical_gains
        # the linear sensor's model of the pyramid's optical gains; the diffractive pyramid
        # has its own, from its optics, so the model is not applied to it
        self.og = (OpticalGainTracker(og_cfg, system.basis.frequency_lod)
                   if og_cfg.enabled and system.linear_sensor else None)
        self._coupling = ModalCoupling()
        self._og_held: np.ndarray | None = None  # the optical gains the coupled path uses
        self._og_held_version = 0
        self._oos_var = 0.0  # held variance of the true DM surface outside the DM space
        self.noise_chol = None
        if self.linear:
            cov = system.noise_covariance(h_mag)
            if np.any(cov):
                self.noise_chol = np.linalg.cholesky(
                    cov + 1e-12 * np.trace(cov) / nm * np.eye(nm)).astype(np.float32)
            # the noise does not depend on the loop: drawn a block ahead with the atmosphere's
            # worker, if it has one (prefetch.py: the same numbers as drawn when asked)
            self._noise_ahead = (BlockPrefetch(self._draw_noise, rng) if self.noise_chol is not None
                                 and getattr(atmosphere, "uses_worker", False) else None)
        else:
            wfs = system.frame_sensor
            if wfs is None:
                raise TypeError(f"{type(system.wfs).__name__} is neither a LinearSensor nor a "
                                "FrameSensor (aoctl/sim/wfs.py): the loop cannot run it")
            self._sensor: FrameSensor = wfs
            if system.reference_slopes is None:
                raise TypeError("a FrameSensor needs its calibrated S_ref (build_system)")
            self._s_ref: np.ndarray = system.reference_slopes
            self.photons = wfs.photons(h_mag, system.area_m2) if system.cfg.wfs.noise else None
            # DM surface on the pyramid's pupil samples from actuator commands (sparse)
            influence = system.dm.influence if truth is None else truth.influence
            self._dm_pupil = (wfs.interp @ influence).tocsr()
            self._og_cfg = system.cfg.wfs.optical_gains
            self._probes: dict[int, OpticalGainProbe] = {}
            self._og_frames: list[int] = []
            self._og_values: list[np.ndarray] = []
        self._fit_var: float | None = None
        lines = system.cfg.vibrations  # telescope vibrations: seen by the WFS and the camera
        self.vibrations = None if not lines else Vibrations(
            lines, system.grid.xy, system.functionals, system.cfg.frame_rate_hz,
            np.random.default_rng(rng.integers(2**63)),
            prefetch=getattr(atmosphere, "uses_worker", False))
        self.reference = None if reference is None else np.asarray(reference, float)
        self.opd_every = opd_every if opd_sink is not None else 0
        self.opd_sink = opd_sink
        stroke = system.cfg.dm.stroke_nm
        self._stroke = stroke
        if stroke is not None:  # actuator space <-> modes, for clipping the commands
            self._to_act = system.basis.commands
            self._to_modes = np.linalg.pinv(system.basis.commands)

    def settle(self, controller: Controller, n_frames: int) -> None:
        """Close the loop for ``n_frames`` before the dataset starts (not recorded).

        At the telescope a dataset starts with the loop already closed; this removes the
        loop-closing transient from the statistics. The atmosphere moves on meanwhile.
        """
        block = self.system.cfg.block_frames
        controller.start(self.history)
        done = 0
        while done < n_frames:
            T = min(block, n_frames - done)
            self._step(0, T, [Segment(0, T, controller)])
            done += T

    def run(
        self, segments: list[Segment], block_frames: int | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> Iterator[TelemetryBlock]:
        """Yield one ``TelemetryBlock`` per block until the last segment ends (or a stop)."""
        n_frames = segments[-1].stop
        block = block_frames or self.system.cfg.block_frames
        start = 0
        segments[0].controller.start(self.history)
        while start < n_frames:
            if should_stop is not None and should_stop():
                return
            T = min(block, n_frames - start)
            yield self._step(start, T, segments)
            start += T

    def _step(self, start: int, T: int, segments: list[Segment]) -> TelemetryBlock:
        """``_block``; with one BLAS thread while the atmosphere shares its blocks with the
        worker thread (``Atmosphere.uses_worker``, ``prefetch.one_blas_thread``)."""
        if not getattr(self.atm, "uses_worker", False):
            return self._block(start, T, segments)
        with one_blas_thread():
            return self._block(start, T, segments)

    # -- one block ----------------------------------------------------------------------
    def _block(self, start: int, T: int, segments: list[Segment]) -> TelemetryBlock:
        sysm, nm, n0 = self.system, self.system.n_modes_max, self.n0
        frames = start + np.arange(T)
        fit_rel = np.nonzero(frames % sysm.cfg.fitting_sample_every == 0)[0]
        map_rel: np.ndarray | list[int] = (np.nonzero(frames % self.rec.map_every == 0)[0]
                                           if self.rec.map_every else [])
        opd_rel: np.ndarray | list[int] = (np.nonzero(frames % self.opd_every == 0)[0]
                                           if self.opd_every else [])
        exact_rel = np.union1d(map_rel, opd_rel)
        want = np.union1d(fit_rel, exact_rel).astype(int)
        extra = {} if self.linear else {"every_frame": True}
        ol, phases = self.atm.next_block(T, want, exact=np.isin(want, exact_rel), **extra)
        if self.vibrations is not None:
            self.vibrations.add_to(ol.values, phases, ol.phase)
        m = None
        if self.linear:
            m = ol.values[:nm]
            if self.noise_chol is not None:
                draw = self._draw_noise if self._noise_ahead is None else self._noise_ahead.take
                m = m + draw(T, None)[0]
            m = np.ascontiguousarray(m.T, dtype=np.float64)  # (T, nm)
            if self.reference is not None:  # y = CM (S - S_ref)
                m -= self.reference
        a = np.ascontiguousarray(ol.values[-nm:].T, dtype=np.float64)

        Y = np.zeros((T, nm))  # measured residual in the controlled modes (zero-padded)
        C = np.empty((T + n0 + 1, nm))  # commands c[start - n0 - 1 .. start + T - 1]
        for k in range(n0 + 1):
            C[k] = self.history.commands.get(n0 + 1 - k)
        seg_of = np.empty(T, dtype=np.int16)
        dropped = np.zeros(T, dtype=bool)
        n_of = np.empty(T, dtype=np.int64)
        W = np.zeros((T, nm))  # the command matrix's modal gains (LO / HO) per frame and mode
        for i, seg in enumerate(segments):
            lo, hi = max(seg.start - start, 0), min(seg.stop - start, T)
            if lo >= hi:
                continue
            if seg.start - start == lo and seg.start > 0:
                seg.controller.start(self.history)
            seg_of[lo:hi] = i
            n_of[lo:hi] = seg.controller.n_modes
            weights = seg.controller.cm_weights
            W[lo:hi, : seg.controller.n_modes] = 1.0 if weights is None else weights
            dropped[lo : max(lo, min(hi, seg.start + seg.drop_frames - start))] = True
            if not self.linear:
                if ol.phase is None:  # every_frame asks the atmosphere for it
                    raise RuntimeError("the atmosphere gave no per-frame phase for the sensor")
                self._run_sensor(seg.controller, ol.phase, frames, C, Y, lo, hi)
            elif isinstance(seg.controller, BlockFilter) and self._stroke is None:
                self._run_filter(seg.controller, m, C, Y, lo, hi)
            else:
                self._run_frames(seg.controller, m, C, Y, lo, hi)
        if not np.all(np.isfinite(C)) or np.abs(C).max() > DIVERGED_NM:
            raise LoopDivergedError(f"DM commands diverged in frames {start}..{start + T - 1}")
        if self.opd_sink is not None and self.opd_every:
            for j in opd_rel:
                cmd = self.w0 * C[1 + j] + self.w1 * C[j]
                self.opd_sink(int(frames[j]), phases[int(j)] - self.system.dm_shape(cmd))
        return self._telemetry(frames, a, Y, C, n_of, seg_of, dropped, ol, phases, W)

    def _draw_noise(self, T: int, state: None) -> tuple[np.ndarray, None]:
        """The WFS noise in the modes for ``T`` frames, (n_modes_max, T) float32."""
        if self.noise_chol is None:
            raise RuntimeError("no noise to draw (noise-free sensor)")
        nm = self.system.n_modes_max
        return self.noise_chol @ self.rng.standard_normal((nm, T), dtype=np.float32), state

    def _run_frames(self, ctrl: Controller, m, C, Y, lo: int, hi: int) -> None:
        """Generic path: one controller step per frame."""
        n0, w0, w1 = self.n0, self.w0, self.w1
        cmds, meas = self.history.commands, self.history.measurements
        n = ctrl.n_modes
        A_n = self.system.reduction(n) if n < self.system.n_modes_max else None
        M, og = self.M, None if self.og is None else self.og.gains[:n]
        for j in range(lo, hi):
            if M is None:
                e = m[j] - w0 * C[j + 1] - w1 * C[j]
            else:  # the true DM as the WFS sees it
                e = m[j] - M @ (w0 * C[j + 1] + w1 * C[j])
            y = e if A_n is None else e[:n] + A_n @ e[n:]
            if og is not None:  # the pyramid's optical gains
                y = y * og
            Y[j, :n] = y
            meas.push(Y[j])
            c = self._saturate(ctrl.step(y))
            cmds.push(c)
            C[n0 + 1 + j] = c

    def _held_gains(self, og: np.ndarray | None) -> np.ndarray | None:
        """The optical gains for the coupled path: held until one moves by more than
        ``OG_HOLD`` (relative), so that B is re-diagonalised only when it matters."""
        if og is None:
            return None
        held = self._og_held
        if held is None or np.max(np.abs(og - held) / held) > OG_HOLD:
            self._og_held = og.copy()
            self._og_held_version += 1
        return self._og_held

    def _saturate(self, c: np.ndarray) -> np.ndarray:
        """The DM's stroke limit, if any: clip in actuator space and go back to the KL modes
        (piston and unseen directions drop out); the controller keeps the clipped value."""
        if self._stroke is not None:
            act = np.clip(self._to_act @ c, -self._stroke, self._stroke)
            c[:] = self._to_modes @ act
        return c

    def _run_sensor(self, ctrl: Controller, phase: np.ndarray, frames: np.ndarray,
                    C, Y, lo: int, hi: int) -> None:
        """Non-linear sensor path: image, slopes and one controller step per frame."""
        sysm, wfs = self.system, self._sensor
        n = ctrl.n_modes
        cm = sysm.command_matrix(n).astype(np.float32)
        atm = wfs.interp @ phase[:, lo:hi]  # open-loop OPD on the pupil samples
        og = self._og_cfg
        probe = self._probe(n) if og.every else None
        # the pyramid's own threads use both cores; BLAS threads spinning between the small
        # per-frame products would steal one (measured: 168 -> 237 frames/s with one)
        with threadpool_limits(1, user_api="blas"):
            self._sensor_frames(ctrl, atm, frames, C, Y, lo, hi, cm, probe)

    def _sensor_frames(self, ctrl, atm, frames, C, Y, lo, hi, cm, probe) -> None:
        """Frames lo..hi-1: residual on the pupil samples, image, noise, y = CM (S - S_ref)."""
        sysm, wfs, og = self.system, self._sensor, self._og_cfg
        n0, w0, w1 = self.n0, self.w0, self.w1
        cmds, meas = self.history.commands, self.history.measurements
        s_ref, to_act, n = sysm.reference_slopes, sysm.basis.commands, ctrl.n_modes
        for j in range(lo, hi):
            cmd = w0 * C[j + 1] + w1 * C[j]
            opd = atm[:, j - lo] - self._dm_pupil @ (to_act @ cmd)
            images = wfs.images(opd)
            if probe is not None and frames[j] % og.every == 0:
                self._og_frames.append(int(frames[j]))
                self._og_values.append(probe.measure(opd))
            if self.photons is not None:
                images = wfs.detect(images, self.photons, self.rng)
            y = cm @ (wfs.slopes(images) - s_ref).astype(np.float32)
            if probe is not None and og.compensate:
                y = y * probe.compensation()
            Y[j, :n] = y
            meas.push(Y[j])
            c = self._saturate(ctrl.step(np.asarray(y, dtype=float)))
            cmds.push(c)
            C[n0 + 1 + j] = c

    def _probe(self, n: int) -> OpticalGainProbe:
        """The optical-gain probe for n controlled modes (one per mode count, kept)."""
        if n not in self._probes:
            sysm = self.system
            self._probes[n] = OpticalGainProbe(self._sensor, sysm.basis.shapes,
                                               sysm.command_matrix(n), self._s_ref,
                                               self._og_cfg)
        return self._probes[n]

    def _run_filter(self, ctrl: BlockFilter, m, C, Y, lo: int, hi: int) -> None:
        """Block path for a modal linear controller A_i(z) c_i = b_i y_i: exact IIR per mode.

        The uncontrolled modes (b = 0) evolve on their own, so their measured residual and
        hence the input u = e_n + A_n e_rest of the controlled ones is known for the block;
        each controlled mode then obeys (A_i(z) + b_i P(z)) c_i = b_i u_i with the plant
        P(z) = w0 z^-n0 + w1 z^-(n0+1).
        """
        n0, w0, w1 = self.n0, self.w0, self.w1
        nm, n = self.system.n_modes_max, ctrl.n_modes
        b, A = ctrl.modal_filter()  # b: (nm,), A: (nm, na) with A[:, 0] == 1
        og = None if self.og is None else self.og.gains
        if self.M is not None:  # the DM couples the modes: diagonalise (coupled.py)
            if not np.all(A[0] == A):  # a leak per mode: no common A(z)
                return self._run_frames(ctrl, m, C, Y, lo, hi)
            A_n = None if n == nm else self.system.reduction(n)
            og = self._held_gains(og)
            key = (n, self._og_held_version, b[:n].tobytes())
            if not run_coupled_integrator(m, C, Y, lo, hi, (n0, w0, w1), b[:n], A[0], self.M,
                                          A_n, og, self._coupling, key):
                return self._run_frames(ctrl, m, C, Y, lo, hi)
            new = slice(n0 + 1 + lo, n0 + 1 + hi)
            # two passes without temporaries; a NaN fails both comparisons, so it raises too
            if not (np.min(C[new]) >= -DIVERGED_NM and np.max(C[new]) <= DIVERGED_NM):
                raise LoopDivergedError(f"DM commands diverged in block frames {lo}..{hi - 1}")
            self.history.measurements.extend(Y[lo:hi])
            self.history.commands.extend(C[new])
            ctrl.resume(C[n0 + hi].copy())
            return None
        if og is not None:  # optical gains: y = og e, so the loop gain is g og
            b = b * og
        ncl = max(A.shape[1], n0 + 2)
        acl = np.zeros((nm, ncl))  # closed-loop denominators A + b P
        acl[:, : A.shape[1]] = A
        acl[:, n0] += b * w0
        acl[:, n0 + 1] += b * w1
        past = C[lo : lo + n0 + 1][::-1]  # c[j-1], c[j-2], ... for the block's first frame j
        new = slice(n0 + 1 + lo, n0 + 1 + hi)  # rows of C written here
        if n < nm:  # uncontrolled modes first: their residual feeds the controlled ones
            C[new, n:] = _filter_groups(np.zeros((hi - lo, nm - n)), b[n:], acl[n:], past[:, n:])
            e_rest = m[lo:hi, n:] - w0 * C[lo + 1 : hi + 1, n:] - w1 * C[lo:hi, n:]
            u = m[lo:hi, :n] + e_rest @ self.system.reduction(n).T
        else:
            u = m[lo:hi]
        C[new, :n] = _filter_groups(u, b[:n], acl[:n], past[:, :n])
        Y[lo:hi, :n] = u - w0 * C[lo + 1 : hi + 1, :n] - w1 * C[lo:hi, :n]
        if og is not None:
            Y[lo:hi, :n] *= og[:n]
        if not np.all(np.isfinite(C[new])) or np.abs(C[new]).max() > DIVERGED_NM:
            raise LoopDivergedError(f"DM commands diverged in block frames {lo}..{hi - 1}")
        self.history.measurements.extend(Y[lo:hi])
        self.history.commands.extend(C[new])
        ctrl.resume(C[n0 + hi].copy())

    # -- telemetry ----------------------------------------------------------------------
    def _telemetry(self, frames, a, Y, C, n_of, seg_of, dropped, ol, phases, W) -> TelemetryBlock:
        sysm = self.system
        n0, w0, w1 = self.n0, self.w0, self.w1
        T = frames.size
        # the true DM's KL coefficients (float32 product: the series are stored as float32)
        KC = C if self.K is None else C.astype(np.float32) @ self._K32T
        r_new = a - KC[1 : 1 + T]  # a(j) - c[j - n0]
        r_old = a - KC[0:T]  # a(j) - c[j - n0 - 1]
        cum = np.cumsum(w0 * r_new**2 + w1 * r_old**2, axis=1)
        var_ctrl = cum[np.arange(T), n_of - 1]
        var_dm = cum[:, -1]
        fit = self._fitting_series(frames, phases)
        if self.system.truth is not None:
            fit = fit + self._outside_series(frames, C)
        if self.og is not None:
            self.og.observe(var_dm + fit)
        blk = TelemetryBlock(
            frame=frames.astype(np.int64), time_s=frames / sysm.cfg.frame_rate_hz,
            series={
                "wfs_rms_nm": np.sqrt(np.sum(Y**2, axis=1)).astype(np.float32),
                "wfs_rms_cm_nm": np.sqrt(np.sum((W * Y) ** 2, axis=1)).astype(np.float32),
                "true_rms_controlled_nm": np.sqrt(var_ctrl).astype(np.float32),
                "true_rms_dm_nm": np.sqrt(var_dm).astype(np.float32),
                "true_rms_pupil_nm": np.sqrt(var_dm + fit).astype(np.float32),
                "r0_m": ol.r0.astype(np.float32),
            },
            segment=seg_of, dropped=dropped,
        )
        if not self.linear and self._og_frames:
            probes = {p.modes.size: p for p in self._probes.values()}
            blk.gain_frame = np.asarray(self._og_frames, dtype=np.int64)
            width = max(v.size for v in self._og_values)
            gains = np.full((len(self._og_values), width), np.nan, dtype=np.float32)
            modes = np.full((len(self._og_values), width), -1, dtype=np.int32)
            for r, v in enumerate(self._og_values):
                gains[r, : v.size] = v
                modes[r, : v.size] = probes[v.size].modes
            blk.optical_gains, blk.gain_modes = gains, modes
            self._og_frames, self._og_values = [], []
        if self.rec.modal:  # per frame: y(j) and the command c[j] computed from it
            blk.modal_residual = Y.astype(np.float32)
            blk.modal_commands = C[n0 + 1 : n0 + 1 + T].astype(np.float32)
        if ol.wind_speed_ms is not None:  # the wind walk's log, like the seeing's r0_m
            walk = self.atm.cfg.wind_walk
            if walk is None:
                raise RuntimeError("the atmosphere logged wind speeds without a wind walk")
            sel = np.nonzero(frames % walk.log_every == 0)[0]
            blk.wind_frame = frames[sel].astype(np.int64)
            blk.wind_speed_ms = ol.wind_speed_ms[:, sel].T.astype(np.float32)
            blk.wind_direction_deg = ol.wind_direction_deg[:, sel].T.astype(np.float32)
        ce = self.rec.command_every
        if ce:
            sel = np.nonzero(frames % ce == 0)[0]
            blk.command_frame = frames[sel].astype(np.int64)
            blk.commands = sysm.actuator_commands(C[n0 + 1 + sel].T).T.astype(np.float32)
        me = self.rec.map_every
        if me:
            map_sel = [j for j in sorted(phases) if frames[j] % me == 0]
            blk.map_frame = frames[map_sel].astype(np.int64)
            if map_sel:
                dm_maps, res_maps = [], []
                for j in map_sel:
                    cmd = w0 * C[1 + j] + w1 * C[j]
                    dm_maps.append(sysm.dm.to_image(sysm.actuator_commands(cmd)))
                    res = phases[j] - sysm.dm_shape(cmd)
                    res -= res[sysm.grid.in_pupil].mean()
                    res_maps.append(sysm.grid.to_image(res))
                blk.dm_maps = np.stack(dm_maps)
                blk.residual_maps = np.stack(res_maps)
        return blk

    def _outside_series(self, frames: np.ndarray, C: np.ndarray) -> np.ndarray:
        """The true DM surface's variance outside the DM space [nm^2], c^T Q c frame-averaged:
        exact at the fitting-sample frames, held in between (as the fitting error)."""
        truth = self.system.truth
        if truth is None:
            raise RuntimeError("_outside_series needs the instrument truth (model_errors)")
        Q, w0, w1 = truth.Q, self.w0, self.w1
        rel = np.nonzero(frames % self.system.cfg.fitting_sample_every == 0)[0]
        out = np.empty(frames.size)
        held, last = self._oos_var, 0
        # c^T Q c of the rows c[j - n0] and c[j - n0 - 1] of every sample frame, one product
        rows = np.concatenate([rel + 1, rel])
        cq = np.sum((C[rows] @ Q) * C[rows], axis=1)
        for k, j in enumerate(rel):
            out[last:j] = held
            held = float(w0 * cq[k] + w1 * cq[rel.size + k])
            last = int(j)
        out[last:] = held
        self._oos_var = held
        return out

    def _fitting_series(self, frames: np.ndarray, phases: dict[int, np.ndarray]) -> np.ndarray:
        """Fitting error [nm^2] per frame: exact at sample frames, held in between.

        Fitting error = piston-removed phase variance over the pupil minus its part in the
        DM space (the squared norm of its KL coefficients).
        """
        sysm, nm = self.system, self.system.n_modes_max
        every = sysm.cfg.fitting_sample_every
        samples = [j for j in sorted(phases) if frames[j] % every == 0]
        fit = np.empty(frames.size)
        held = self._fit_var
        if samples:
            inside = sysm.grid.in_pupil
            P = np.stack([phases[j] for j in samples], axis=1)  # (n_points, k)
            Pin = P[inside] - P[inside].mean(axis=0)
            kl = sysm.functionals[-nm:] @ P
            values = np.maximum(0.0, np.mean(Pin**2, axis=0) - np.sum(kl**2, axis=0))
            last = 0
            for j, value in zip(samples, values, strict=True):
                fit[last:j] = value if held is None else held
                held, last = float(value), j
            fit[last:] = held
        else:
            fit[:] = held if held is not None else 0.0
        self._fit_var = held
        return fit


def _filter_groups(u: np.ndarray, b: np.ndarray, acl: np.ndarray, past: np.ndarray) -> np.ndarray:
    """Run ``acl(z) c = b u`` per column, grouping columns with identical coefficients.

    ``past`` holds c[-1], c[-2], ... (rows) for the initial conditions (scipy's lfiltic
    for a constant numerator, vectorised over columns).
    """
    out = np.empty_like(u)
    keys = np.column_stack([b, acl])
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    N = acl.shape[1] - 1
    for g, row in enumerate(uniq):
        cols = np.nonzero(inv.ravel() == g)[0]
        bg, ag = np.zeros(N + 1), row[1:]
        bg[0] = row[0]
        zi = np.zeros((N, cols.size))
        for k in range(N):
            zi[k] = -np.sum(ag[k + 1 :, None] * past[: N - k, cols], axis=0)
        out[:, cols] = lfilter(bg, ag, u[:, cols], axis=0, zi=zi)[0]
    return out
