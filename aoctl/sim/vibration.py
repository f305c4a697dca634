"""Telescope vibrations: tip/tilt lines added to the open-loop phase the loop streams.

Each line is the jitter angle x(t) [mas on the sky] of a damped harmonic oscillator
driven by white noise, sampled at the frame rate: an AR(2) process with the
oscillator's poles z = exp((-zeta +- i sqrt(1 - zeta^2)) omega_0 dt),

    x(t) = phi1 x(t-1) + phi2 x(t-2) + sigma e(t),
    phi1 = 2 exp(-zeta omega_0 dt) cos(omega_0 sqrt(1 - zeta^2) dt),
    phi2 = -exp(-2 zeta omega_0 dt),

whose spectrum is a Lorentzian-like line at f_0 = omega_0 / 2 pi with a full width at
half maximum of about 2 zeta f_0; sigma is set so that the stationary RMS is the line's
amplitude: Var x = sigma^2 (1 - phi2) / ((1 + phi2) ((1 - phi2)^2 - phi1^2)).
A jitter x along the unit vector d tilts the wavefront: OPD(p) = x (p - p_c) . d
(p_c the pupil centre). The loop adds its functionals W OPD (the WFS-measured and true
modal coefficients) and, at the frames where the phase is needed (fitting error, the
science camera, the diffractive pyramid), the OPD itself; both see the same x(t).
Not modelled: the WFS exposure's averaging of the line (sinc(f_0 dt) = 0.9986 at 29 Hz
and 1 kHz), segment-level vibrations (piston/tip/tilt of single segments).
"""

from __future__ import annotations

import math

import numpy as np

from .config import VibrationLine
from .lfilter import lfilter, lfiltic
from .prefetch import BlockPrefetch

MAS = math.pi / 180.0 / 3600.0 / 1000.0  # one milliarcsecond [rad]


def ar2_coefficients(frequency_hz: float, damping: float, frame_rate_hz: float
                     ) -> tuple[float, float, float]:
    """(phi1, phi2, sigma) of the AR(2) line with unit stationary variance."""
    w0dt = 2.0 * math.pi * frequency_hz / frame_rate_hz
    rho = math.exp(-damping * w0dt)
    phi1 = 2.0 * rho * math.cos(w0dt * math.sqrt(1.0 - damping**2))
    phi2 = -rho * rho
    sigma = math.sqrt((1.0 + phi2) * ((1.0 - phi2) ** 2 - phi1**2) / (1.0 - phi2))
    return phi1, phi2, sigma


class Vibrations:
    """All vibration lines of a dataset: jitter series, their functionals and OPD maps."""

    def __init__(self, lines: list[VibrationLine], points: np.ndarray, functionals: np.ndarray,
                 frame_rate_hz: float, rng: np.random.Generator, prefetch: bool = False) -> None:
        """``prefetch``: draw each next block's jitter and its functionals on the worker
        thread (``prefetch.BlockPrefetch``: the same numbers as drawn when asked)."""
        centre = points.mean(axis=0)
        self.lines = list(lines)
        self.shapes = np.stack([
            ((points - centre) @ np.array([math.cos(math.radians(ln.direction_deg)),
                                            math.sin(math.radians(ln.direction_deg))]))
            * MAS * 1e9 for ln in self.lines
        ], axis=1)  # (n_points, n_lines): OPD [nm] per mas of jitter
        self.F = (np.asarray(functionals, np.float64) @ self.shapes).astype(np.float32)
        self.rng = rng
        self._ar = [ar2_coefficients(ln.frequency_hz, ln.damping, frame_rate_hz)
                    for ln in self.lines]
        self._state = []
        for (phi1, phi2, _), ln in zip(self._ar, self.lines, strict=True):
            # stationary start: (x[-1], x[-2]) with variance 1 and lag-1 correlation
            r1 = phi1 / (1.0 - phi2)
            x1 = rng.standard_normal()
            x2 = r1 * x1 + math.sqrt(max(0.0, 1.0 - r1 * r1)) * rng.standard_normal()
            self._state.append(ln.amplitude_mas * np.array([x1, x2]))
        self._ahead = BlockPrefetch(self._draw, rng) if prefetch else None

    def next_block(self, T: int) -> np.ndarray:
        """Jitter [mas] of every line over the next ``T`` frames, (n_lines, T)."""
        draw = self._draw if self._ahead is None else self._ahead.take
        (x, _), self._state = draw(T, self._state)
        return x

    def _draw(self, T: int, state: list[np.ndarray]
              ) -> tuple[tuple[np.ndarray, np.ndarray], list[np.ndarray]]:
        """((jitter (n_lines, T), its functionals), the lines' last two values) from ``state``."""
        out = np.empty((len(self.lines), T))
        e = self.rng.standard_normal((len(self.lines), T))
        end = []
        for i, ((phi1, phi2, sigma), ln) in enumerate(zip(self._ar, self.lines, strict=True)):
            b, a = [sigma * ln.amplitude_mas], [1.0, -phi1, -phi2]
            zi = lfiltic(b, a, state[i])
            out[i] = lfilter(b, a, e[i], zi=zi)[0]
            end.append(np.array([out[i, -1], out[i, -2] if T > 1 else state[i][0]]))
        return (out, self.F @ out.astype(np.float32)), end

    def add_to(self, values: np.ndarray, phases: dict[int, np.ndarray],
               full: np.ndarray | None) -> np.ndarray:
        """Add the next block's vibrations to open-loop functionals (in place), the phases
        at the sample frames and, if given, the phase at every frame; returns the jitter."""
        draw = self._draw if self._ahead is None else self._ahead.take
        (x, fx), self._state = draw(values.shape[1], self._state)
        values += fx
        for j in phases:
            phases[j] = phases[j] + self.shapes @ x[:, j]
        if full is not None:
            full += (self.shapes @ x).astype(np.float32)
        return x
