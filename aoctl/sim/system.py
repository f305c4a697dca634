"""Assemble the AO system: grid, DM, KL modes, sensor, calibration, loop functionals.

Calibration is done as on the bench: the interaction matrix is measured by push-pull of
each KL mode through the sensor's ``measure`` (for the linear sensor this is exact), and
the command matrix is its pseudo-inverse. Everything the loop needs per frame is then a
linear functional of the open-loop phase:

* ``W_meas = CM G``: the WFS-measured modal coefficients (all DM-space modes, with
  aliasing and the sensor's pixel averaging), in nm;
* ``W_true``: the true DM-space KL coefficients (projection on the orthonormal modes).

With n controlled modes the command matrix is CM_n = pinv(D_n); since the columns of D_n
lie in the range of D_all, CM_n s = CM_n D_all CM_all s = [I | A_n] (CM_all s) with
A_n = CM_n D_rest: so the loop streams CM_all s once and reduces it per segment.

The diffractive pyramid (``wfs.model: pyramid``) is not linear: the loop then measures
every frame through it (``command_matrix(n)`` applied to the slopes minus the reference
slopes of a flat wavefront), and only the true coefficients are streamed as functionals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from . import cached
from .config import SystemConfig
from .dm import DeformableMirror, make_dm
from .grid import PupilGrid, make_grid
from .model_errors import InstrumentTruth, build_truth
from .modes import ModalBasis, make_kl_basis
from .turbulence import RAD500_TO_NM, variance_beyond_square
from .wfs import FrameSensor, LinearSensor, WavefrontSensor, make_linear_pyramid

POKE_NM = 10.0  # push-pull amplitude of the calibration [nm RMS]: 0.04 rad at 1.63 um


@dataclass
class AOSystem:
    """A calibrated single-conjugate AO system (the Keck II PyWFS by default)."""

    cfg: SystemConfig
    L0: float
    grid: PupilGrid
    dm: DeformableMirror
    basis: ModalBasis
    wfs: WavefrontSensor  # LinearSensor (streamed) or FrameSensor (frame by frame)
    interaction: np.ndarray  # (n_slopes, n_modes) slopes per nm of mode
    command: np.ndarray  # (n_modes, n_slopes)
    reference_slopes: np.ndarray | None = None  # S_ref of a flat wavefront (pyramid)
    calibration_key: str | None = None  # its key in the calibration cache (None: not cached)
    truth: InstrumentTruth | None = None  # the true DM when it differs (model_errors)
    _reductions: dict[int, np.ndarray] = field(default_factory=dict, repr=False)
    _commands: dict[int, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def linear_sensor(self) -> bool:
        """True when the sensor is linear, so the loop can stream it as functionals."""
        return isinstance(self.wfs, LinearSensor)

    @property
    def frame_sensor(self) -> FrameSensor | None:
        """The sensor when the loop measures it frame by frame (the diffractive pyramid)."""
        return self.wfs if isinstance(self.wfs, FrameSensor) else None

    @property
    def n_modes_max(self) -> int:
        """Number of KL modes of the DM space (the most that can be controlled)."""
        return self.basis.n_modes

    @property
    def area_m2(self) -> float:
        """Collecting area of the pupil [m^2]: the valid WFS pixels (74.25 m^2 at Keck).

        (Counting phase points instead would overestimate it by the pupil's edge points and
        make it depend on the grid's oversampling.)
        """
        d = self.cfg.diameter_m / self.cfg.wfs.pixels_across
        return self.grid.valid_pixels.shape[0] * d**2

    @cached_property
    def functionals(self) -> np.ndarray:
        """(2 n_modes, n_points): WFS-measured then true modal coefficients per nm of OPD.

        With the diffractive pyramid only the true coefficients (n_modes, n_points): the
        measurement is made frame by frame. The true ones are always the last n_modes rows.
        """
        def build() -> np.ndarray:
            inside = self.grid.in_pupil
            w_true = np.zeros((self.n_modes_max, self.grid.n_points))
            w_true[:, inside] = self.basis.shapes[inside].T / inside.sum()
            if not isinstance(self.wfs, LinearSensor):
                return w_true
            w_meas = self.command @ self.wfs.operator.toarray()
            if not self.cfg.wfs.aliasing:
                w_meas = w_true.copy()
            return np.vstack([w_meas, w_true])

        if self.calibration_key is None:
            return build()
        return cached.functionals(self.calibration_key, self.cfg, build)

    def command_matrix(self, n_modes: int) -> np.ndarray:
        """CM_n = pinv(D_n): modal coefficients of the n controlled modes from the slopes."""
        if n_modes >= self.n_modes_max:
            return self.command
        if n_modes not in self._commands:
            self._commands[n_modes] = cached.command_matrix(self.calibration_key,
                                                            self.interaction, n_modes)
        return self._commands[n_modes]

    def reduction(self, n_modes: int) -> np.ndarray:
        """A_n (n, n_max - n): measured coefficients of n controlled modes from all of them."""
        if n_modes not in self._reductions:
            self._reductions[n_modes] = cached.reduction(self.calibration_key,
                                                         self.interaction, n_modes)
        return self._reductions[n_modes]

    def noise_covariance(self, h_mag: float) -> np.ndarray:
        """Covariance [nm^2] of the WFS noise on the measured modal coefficients (all modes).

        The budget for uniformly lit pupil pixels (the pyramid's detector noise is drawn
        frame by frame instead; this is what a controller may assume).
        """
        sigma = self.wfs.slope_noise(h_mag, self.area_m2)  # slope units: CM makes them nm
        return sigma**2 * cached.command_gram(self.calibration_key, self.command)

    def modal_gains(self, n_modes: int, gain: float, lo_gain: float, ho_gain: float,
                    cof_lod: float) -> np.ndarray:
        """g times the LO gain below CoF (lambda/D) and the HO gain above, per mode."""
        f = self.basis.frequency_lod[:n_modes]
        return gain * np.where(f < cof_lod, lo_gain, ho_gain)

    def unresolved_variance_nm2(self, r0: float) -> float:
        """Von Karman variance beyond the grid's Nyquist frequency [nm^2].

        Not to be added to residuals measured on the screens: their points are exact point
        samples of the full-band field, so that power is already there (aliased into the
        grid's band). Useful only to say how much of the spectrum the grid cannot resolve.
        """
        return variance_beyond_square(0.5 / self.grid.pitch, r0, self.L0) * RAD500_TO_NM**2

    def delay_weights(self) -> tuple[int, float, float]:
        """(n0, w0, w1): frame j's WFS sees w0 c[j - n0] + w1 c[j - n0 - 1].

        The command computed from frame k (exposure [k, k+1)) reaches the DM at
        k + 1 + tau with tau = delay - 1/2 (the delay counts from mid-exposure) and is held one
        frame; w1 is the part of exposure j during which the older command is still on.
        """
        return delay_weights(self.cfg.delay_frames)

    def actuator_commands(self, modal: np.ndarray) -> np.ndarray:
        """Modal command vector(s) [nm] -> actuator commands [nm]."""
        return self.basis.commands[:, : modal.shape[0]] @ modal

    def dm_shape(self, modal: np.ndarray) -> np.ndarray:
        """DM surface contribution to the OPD on the support points [nm] (the true DM's)."""
        shapes = self.basis.shapes if self.truth is None else self.truth.shapes
        return shapes[:, : modal.shape[0]] @ modal


def delay_weights(delay_frames: float) -> tuple[int, float, float]:
    """(n0, w0, w1) of ``AOSystem.delay_weights`` for a delay in frames."""
    tau = delay_frames - 0.5
    n0 = int(math.floor(tau + 1e-12)) + 1
    frac = tau - (n0 - 1)
    if frac < 1e-12:
        frac = 0.0
    return n0, 1.0 - frac, frac


def build_system(cfg: SystemConfig, L0: float) -> AOSystem:
    """Build and calibrate the system (a few seconds; KL modes depend on L0 / D only)."""
    grid = make_grid(cfg.diameter_m, cfg.wfs.pixels_across, cfg.screen_oversampling,
                     cfg.obscuration, cfg.pupil)
    dm = make_dm(grid.xy, cfg.diameter_m, cfg.dm.actuators_across, cfg.dm.coupling,
                 cfg.dm.illuminated_margin)
    basis, basis_key = cached.kl_basis(
        cfg, L0, lambda: make_kl_basis(grid, dm.influence.toarray(), L0))
    wfs: WavefrontSensor
    if cfg.wfs.model == "pyramid":
        from .pyramid import DiffractivePyramid  # scipy.fft: only for the diffractive model

        wfs = DiffractivePyramid(grid, cfg.wfs, cfg.frame_rate_hz)
        reference = wfs.measure(np.zeros(grid.n_points))  # S_ref: flat wavefront
    else:
        wfs = make_linear_pyramid(grid, cfg.wfs, cfg.frame_rate_hz)
        reference = None

    def calibrate() -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        # push-pull calibration of every mode through the sensor (noise-free, as on the
        # bench with a bright source): D = (S(+a m) - S(-a m)) / 2a, a = POKE_NM
        push = wfs.measure(POKE_NM * basis.shapes)
        pull = wfs.measure(-POKE_NM * basis.shapes)
        D = np.asarray((push - pull) / (2.0 * POKE_NM))
        return D, np.linalg.pinv(D), reference

    D, CM, reference, key = cached.calibration(cfg, wfs, basis_key, calibrate)
    truth = None
    if cfg.model_errors.dm_differs:  # the true DM differs from the calibrated one
        measure = None
        if cfg.wfs.model != "pyramid":
            w_true = basis.shapes[grid.in_pupil].T / grid.in_pupil.sum()
            measure = ((lambda s: CM @ wfs.measure(s)) if cfg.wfs.aliasing
                       else (lambda s: w_true @ s[grid.in_pupil]))
        truth = cached.truth(cfg, basis_key, key, lambda: build_truth(
            cfg.model_errors, grid, dm, cfg.dm.coupling, basis, measure))
    return AOSystem(cfg, L0, grid, dm, basis, wfs, D, CM, reference, key, truth)
