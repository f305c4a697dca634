"""Multi-layer frozen flow, streamed as the linear functionals the loop needs.

The open-loop turbulence does not depend on the control and the sensor is linear, so the
loop never needs the full phase every frame: only a fixed set of linear functionals of it
(the WFS-measured modal coefficients, with aliasing, and the true DM-space coefficients).
For each layer those functionals are evaluated on its extruded screen at whole-column
shifts in one matrix product per block, and brought to every frame by band-limited
(Lanczos, 8 lobes) interpolation along the wind. Since the screen is a sampled random
field, interpolating the functionals is the same as shifting the screen by a fraction of a
pixel with a windowed sinc: at a half-pixel shift the structure function at one pixel is
3.8 % low along the wind (what the kernel's response predicts), against ~25 % for a
bilinear shift.

The layer frame has its x axis along the wind; the pupil's phase points are mapped into it
once by a separable Lanczos-3 interpolation (exact for winds along the grid axes).
Seeing changes scale the phase as (r0_ref / r0(t))^(5/6) frame by frame, continuously.
Optional: a boiling share of each layer's Cn2 (``boiling.py``, added before that scaling)
and wind vectors that wander (``wind_walk.py``: speed per frame, the layer frame turned to
the new direction at steps; see ``LayerStream.turn``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import as_strided
from scipy import sparse

from .. import cache
from . import cached
from .boiling import BoilingStream, ScaleBoilingStream, alpha_of
from .config import R0_WAVELENGTH_NM, AtmosphereConfig, seeing_to_r0
from .prefetch import share
from .screens import InfiniteScreen
from .turbulence import RAD500_TO_NM
from .wind_walk import WindWalk

TIME_TAPS = 8  # Lanczos half-width for the interpolation along the wind (columns)
SPACE_TAPS = 3  # Lanczos half-width for mapping pupil points into the layer frame


def lanczos(x: np.ndarray, a: int) -> np.ndarray:
    """Lanczos kernel sinc(x) sinc(x/a) on |x| < a."""
    x = np.asarray(x, dtype=float)
    out = np.sinc(x) * np.sinc(x / a)
    out[np.abs(x) >= a] = 0.0
    return out


def interpolation_matrix(u: np.ndarray, j0: int, n_j: int, a: int = TIME_TAPS) -> np.ndarray:
    """(n_j, len(u)) weights that take samples at integers j0..j0+n_j-1 to positions ``u``."""
    base = np.floor(u).astype(np.int64)
    k = np.arange(-a + 1, a + 1)
    jj = base[None, :] + k[:, None]  # (2a, T)
    w = lanczos(u[None, :] - jj, a)
    w /= w.sum(axis=0, keepdims=True)
    H = np.zeros((n_j, u.size), dtype=np.float32)
    cols = np.broadcast_to(np.arange(u.size), jj.shape)
    H[jj - j0, cols] = w
    return H


class LayerStream:
    """One frozen-flow layer: its endless screen and its functionals in the layer frame."""

    def __init__(
        self, points: np.ndarray, pitch: float, functionals: np.ndarray, r0: float, L0: float,
        speed: float, direction_deg: float, rng: np.random.Generator, turns: bool = False,
        keys: dict[str, object] | None = None,
    ) -> None:
        """``keys``: a dict shared by the layers of one atmosphere (same functionals), in
        which the functionals' cache-key hash is kept once computed."""
        self.pitch = pitch
        self._keys = {} if keys is None else keys
        self.speed = speed
        self.direction_deg = direction_deg
        self._points = points
        self._functionals_nm = functionals.T * RAD500_TO_NM  # (n_points, n_func)
        self.turns = turns  # the wind may turn: a layer frame that holds the pupil at any angle
        self._map(direction_deg)
        self.screen = InfiniteScreen(self.ny, pitch, r0, L0, rng)
        self.u = 0.0  # column shift at the previous frame's end
        self._keep_from = -TIME_TAPS
        self._cache_j0 = 0
        self._cache = np.zeros((functionals.shape[0], 0), dtype=np.float32)

    def _map(self, direction_deg: float) -> None:
        """Map the pupil points into the layer frame (x along the wind) for a direction."""
        points, pitch = self._points, self.pitch
        th = math.radians(direction_deg)
        wind = np.array([math.cos(th), math.sin(th)])
        perp = np.array([-math.sin(th), math.cos(th)])
        s = np.round(points @ wind / pitch, 9)  # along the wind [px]
        r = np.round(points @ perp / pitch, 9)  # across [px]
        a = SPACE_TAPS
        if self.turns:  # the disk around the pupil's centre fits the frame at any angle
            c = points.mean(axis=0)
            R = float(np.max(np.hypot(*(points - c).T))) / pitch
            self.col_of = (c @ wind / pitch + R + a) - s
            self.row_of = r - (c @ perp / pitch - R) + a
            self.Lx = self.ny = int(math.ceil(2.0 * R)) + 2 * a + 1
        else:
            self.col_of = (s.max() + a) - s  # layer column of each point at shift 0
            self.row_of = r - r.min() + a
            self.Lx = int(math.ceil(self.col_of.max())) + a + 1
            self.ny = int(math.ceil(self.row_of.max())) + a + 1
        self.P = _separable_map(self.col_of, self.row_of, self.Lx, self.ny, a)
        if self.turns:  # functionals through the map at every block: a turn rebuilds P only
            self.W = None
            self._P32 = self.P.astype(np.float32)  # the block product P X^T in float32
            self._F = np.ascontiguousarray(self._functionals_nm.T, dtype=np.float32)
            return
        # functionals (n_func, n_points) -> layer frame (n_func, Lx * ny), in nm per rad
        if "functionals_nm" not in self._keys:  # ~4 MB hashed: once per atmosphere
            self._keys["functionals_nm"] = cache.array_field(self._functionals_nm)
        self.W = cached.layer_functionals(
            points, pitch, direction_deg, self._keys["functionals_nm"],
            lambda: np.ascontiguousarray((self.P.T @ self._functionals_nm).T, dtype=np.float32))

    def turn(self, direction_deg: float) -> None:
        """Point the layer frame along a new wind direction (``turns`` layers only).

        The screen turns with the wind about the pupil's centre: the motion is along the
        new direction from now on; the pattern under the pupil rotates by the change
        (a point at radius rho moves by rho x the angle, once).
        """
        if direction_deg == self.direction_deg:
            return
        if not self.turns:
            raise ValueError("this layer was built without turns=True")
        self.direction_deg = direction_deg
        self._map(direction_deg)
        self._cache = np.zeros((self._F.shape[0], 0), dtype=np.float32)

    def positions(self, speed_factor: np.ndarray, dt: float) -> np.ndarray:
        """Column shifts at the middle of each frame for per-frame speed factors."""
        step = self.speed * speed_factor * dt / self.pitch
        end = self.u + np.cumsum(step)
        mid = end - 0.5 * step
        self.u = float(end[-1])
        return mid

    def evaluate(self, u: np.ndarray, sub: int = 256, with_phase: bool = False
                 ) -> tuple[np.ndarray, np.ndarray | None]:
        """Functionals (n_func, T) at column shifts ``u`` (non-decreasing), in nm at r0_ref.

        The interpolation runs on sub-blocks of ``sub`` frames so that its dense weight
        matrices stay small (each column of weights has only 2 x TIME_TAPS non-zeros).
        ``with_phase`` also returns the phase on every point at every frame (n_points, T),
        interpolated in the same way (what a non-linear sensor needs each frame).
        """
        a = TIME_TAPS
        ja = int(math.floor(u[0])) - a + 1
        jb = int(math.floor(u[-1])) + a + 1
        self._keep_from = ja  # phase() may still need any column of this block
        A = self._functionals(ja, jb)
        phase = None
        if with_phase:
            S = self.screen.columns(ja, jb - 1 + self.Lx)
            X = as_strided(S, shape=(jb - ja, self.Lx * self.ny), strides=(self.ny * 4, 4))
            whole = np.asarray(self.P @ X.T, dtype=np.float32) * np.float32(RAD500_TO_NM)
            phase = self._interpolate(whole, ja, u, sub)
        return self._interpolate(A, ja, u, sub), phase

    def _interpolate(self, A: np.ndarray, ja: int, u: np.ndarray, sub: int) -> np.ndarray:
        """Columns of ``A`` (whole shifts ja, ja+1, ...) at the fractional shifts ``u``."""
        a = TIME_TAPS
        out = np.empty((A.shape[0], u.size), dtype=np.float32)
        for t0 in range(0, u.size, sub):
            us = u[t0 : t0 + sub]
            j0 = int(math.floor(us[0])) - a + 1
            j1 = int(math.floor(us[-1])) + a + 1
            out[:, t0 : t0 + sub] = A[:, j0 - ja : j1 - ja] @ interpolation_matrix(us, j0, j1 - j0)
        return out

    def phase(self, u: float, exact: bool = True) -> np.ndarray:
        """Phase [nm at r0_ref] on the points at column shift ``u``.

        ``exact=False`` takes the nearest whole-column shift (one sparse product instead of
        sixteen window sums): statistically identical, off by at most half a pixel in time.
        """
        if not exact:
            j = int(round(u))
            self.screen.ensure(j + self.Lx, keep_from=self._keep_from)
            return (self.P @ self.screen.columns(j, j + self.Lx).ravel()) * RAD500_TO_NM
        a = TIME_TAPS
        j0 = int(math.floor(u)) - a + 1
        w = lanczos(u - np.arange(j0, j0 + 2 * a), a)
        w /= w.sum()
        self.screen.ensure(j0 + 2 * a + self.Lx, keep_from=self._keep_from)
        win = np.zeros((self.Lx, self.ny))
        for k in range(2 * a):
            win += w[k] * self.screen.columns(j0 + k, j0 + k + self.Lx)
        return (self.P @ win.ravel()) * RAD500_TO_NM

    def phases(self, u: np.ndarray, exact: np.ndarray) -> np.ndarray:
        """``phase`` at several column shifts ``u`` (non-decreasing) at once: (n_points, F).

        Each frame's window (2 TIME_TAPS weights, or one for ``exact=False``) becomes a row
        of one weight matrix over the whole columns the frames span, so the windows are
        summed by one product and the map by one sparse product (the science camera's
        frames of a block: ~5x cheaper than one ``phase`` call each).
        """
        u = np.asarray(u, float)
        exact = np.asarray(exact, bool)
        if u.size == 0:
            return np.zeros((self.P.shape[0], 0))
        a = TIME_TAPS
        j0 = np.where(exact, np.floor(u).astype(np.int64) - a + 1,
                      np.round(u).astype(np.int64))
        width = np.where(exact, 2 * a, 1)
        lo, hi = int(j0.min()), int((j0 + width).max())
        # the columns ``phase`` would have made exist, frame after frame
        self.screen.ensure(int(np.max(j0 + np.where(exact, 2 * a, 0))) + self.Lx,
                           keep_from=self._keep_from)
        S = self.screen.columns(lo, hi - 1 + self.Lx)
        X = as_strided(S, shape=(hi - lo, self.Lx * self.ny), strides=S.strides)
        taps = j0[:, None] + np.arange(2 * a)[None, :]  # (F, 2a) whole-column shifts
        w = lanczos(u[:, None] - taps, a)
        w /= w.sum(axis=1, keepdims=True)
        w[~exact] = 0.0  # nearest column: its one tap, weight 1
        w[~exact, 0] = 1.0
        taps = np.minimum(taps, hi - 1) - lo  # the nearest-column rows' unused taps
        W = sparse.csr_matrix((w.ravel(), taps.ravel(), np.arange(0, w.size + 1, 2 * a)),
                              shape=(u.size, hi - lo))
        win = W @ X  # (F, Lx * ny) window sums, float64 as ``phase``
        return np.asarray(self.P @ win.T) * RAD500_TO_NM

    def _functionals(self, ja: int, jb: int) -> np.ndarray:
        """Functionals at whole-column shifts ja..jb-1 (cached across blocks)."""
        c0, c1 = self._cache_j0, self._cache_j0 + self._cache.shape[1]
        start = max(ja, c1) if c0 <= ja <= c1 else ja
        parts = []
        if c0 <= ja < c1:
            parts.append(self._cache[:, ja - c0 : min(jb, c1) - c0])
        if start < jb:
            self.screen.ensure(jb + self.Lx, keep_from=ja)
            S = self.screen.columns(start, jb - 1 + self.Lx)
            ny = self.ny
            X = as_strided(S, shape=(jb - start, self.Lx * ny), strides=(ny * 4, 4))
            if self.W is not None:
                parts.append(self.W @ X.T)
            else:  # (F P) X^T as F (P X^T): the cheaper order, and no W to rebuild on a turn
                parts.append(self._F @ (self._P32 @ X.T))
        A = np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0]
        keep = 2 * TIME_TAPS
        self._cache = np.ascontiguousarray(A[:, -keep:])
        self._cache_j0 = jb - self._cache.shape[1]
        return A


def _separable_map(col: np.ndarray, row: np.ndarray, Lx: int, ny: int, a: int) -> sparse.csr_matrix:
    """Sparse (n_points, Lx * ny) Lanczos-a interpolation from the layer grid to the points."""
    n = col.size
    k = np.arange(-a + 1, a + 1)
    c_idx = np.floor(col).astype(int)[:, None] + k[None, :]
    r_idx = np.floor(row).astype(int)[:, None] + k[None, :]
    wc = lanczos(col[:, None] - c_idx, a)
    wr = lanczos(row[:, None] - r_idx, a)
    wc /= wc.sum(axis=1, keepdims=True)
    wr /= wr.sum(axis=1, keepdims=True)
    w = (wc[:, :, None] * wr[:, None, :]).reshape(n, -1)
    idx = (c_idx[:, :, None] * ny + r_idx[:, None, :]).reshape(n, -1)
    # each row's (2a)^2 columns are distinct and ascending: the CSR arrays directly
    indptr = np.arange(0, idx.size + 1, idx.shape[1])
    m = sparse.csr_matrix((w.ravel(), idx.ravel(), indptr), shape=(n, Lx * ny))
    m.has_sorted_indices = True
    m.eliminate_zeros()
    return m


def _interp_log(log: list[tuple[float, float]] | None, t: np.ndarray, default: float) -> np.ndarray:
    if not log:
        return np.full(t.shape, default)
    ts = np.array([p[0] for p in log])
    vs = np.array([p[1] for p in log])
    return np.interp(t, ts, vs)


def merge_layers(cfg: AtmosphereConfig) -> list[tuple[float, float, float]]:
    """(speed, direction, Cn2 fraction) of the distinct wind vectors' frozen flow.

    On-axis, layers that move with the same velocity add up to one frozen-flow layer whose
    Cn2 is their sum (independent Gaussian screens with a common motion), so they are
    simulated as one: exact, and it saves a screen per duplicate. With boiling only the
    frozen share of each layer is counted here (see ``boiling_fraction``); wind vectors
    left with no frozen flow are dropped.
    """
    merged: dict[tuple[float, float], float] = {}
    frozen = cfg.frozen_fractions()
    for layer, ff in zip(cfg.layers, frozen, strict=True):
        key = (round(layer.wind_speed_ms, 9), round(layer.wind_direction_deg % 360.0, 9))
        merged[key] = merged.get(key, 0.0) + layer.cn2_fraction * ff
    total = sum(merged.values()) + _boiling_cn2(cfg)
    return [(v, d, f / total) for (v, d), f in merged.items() if f > 0]


def _boiling_cn2(cfg: AtmosphereConfig) -> float:
    return sum(la.cn2_fraction * (1.0 - ff)
               for la, ff in zip(cfg.layers, cfg.frozen_fractions(), strict=True))


def boiling_speed(cfg: AtmosphereConfig) -> float:
    """The layers' Cn2-weighted 5/3-moment wind speed (the v_eff of tau0) [m/s]."""
    w = np.array([la.cn2_fraction for la in cfg.layers])
    v = np.array([la.wind_speed_ms for la in cfg.layers])
    v_eff = float((np.sum(w * v ** (5.0 / 3.0)) / np.sum(w)) ** 0.6)
    if v_eff <= 0:
        raise ValueError("boiling needs moving layers or boiling.speed_ms (v_eff = 0)")
    return v_eff


def boiling_fraction(cfg: AtmosphereConfig) -> float:
    """Share of the total Cn2 in the boiling (non-frozen) field: sum_l w_l (1 - ff_l)."""
    frozen = sum(la.cn2_fraction * ff
                 for la, ff in zip(cfg.layers, cfg.frozen_fractions(), strict=True))
    boil = _boiling_cn2(cfg)
    return boil / (frozen + boil)


@dataclass
class OpenLoopBlock:
    """Open-loop functionals for ``T`` frames [nm], and the seeing at each frame."""

    values: np.ndarray  # (n_func, T) float32
    r0: np.ndarray  # (T,) r0 at 500 nm along the line of sight [m]
    amplitude: np.ndarray  # (T,) phase scale relative to r0_ref
    phase: np.ndarray | None = None  # (n_points, T) float32 [nm], when asked for
    # with a wind walk: each screen's speed [m/s] and direction [deg] per frame (n_screens, T)
    wind_speed_ms: np.ndarray | None = None
    wind_direction_deg: np.ndarray | None = None


class Atmosphere:
    """All layers of one dataset, streamed block by block from ``start_time_s`` in the night."""

    def __init__(
        self, cfg: AtmosphereConfig, points: np.ndarray, pitch: float, functionals: np.ndarray,
        frame_rate_hz: float, rng: np.random.Generator, start_time_s: float = 0.0,
        prefetch: bool | None = None,
    ) -> None:
        """``prefetch``: use the worker thread (``uses_worker``; None: on more than one core,
        when the boiling per scale is on); the numbers are the same either way."""
        self.cfg = cfg
        self.dt = 1.0 / frame_rate_hz
        self.r0_ref = cfg.r0_los_500nm()
        self.L0 = cfg.L0_m
        self.start_time_s = start_time_s
        self.frame = 0
        walk = cfg.wind_walk
        keys: dict[str, object] = {}  # the layers' functionals are the same: hashed once
        self.layers = [
            LayerStream(
                points, pitch, functionals, self.r0_ref * frac ** (-3.0 / 5.0),
                cfg.L0_m, speed, direction, np.random.default_rng(rng.integers(2**63)),
                turns=walk is not None and speed > 0, keys=keys,
            )
            for speed, direction, frac in merge_layers(cfg)
        ]
        self.boiling = None
        if cfg.boiling is not None and (frac := boiling_fraction(cfg)) > 0:
            r0_b, b_rng = self.r0_ref * frac ** (-3.0 / 5.0), np.random.default_rng(
                rng.integers(2**63))
            if cfg.boiling.time_s is not None:
                self.boiling = BoilingStream(points, functionals, r0_b, cfg.L0_m,
                                             alpha_of(cfg.boiling.time_s, frame_rate_hz), b_rng)
            else:
                self.boiling = ScaleBoilingStream(
                    points, pitch, functionals, r0_b, cfg.L0_m,
                    cfg.boiling.speed_ms or boiling_speed(cfg), frame_rate_hz, b_rng,
                    prefetch=prefetch)
        self.wind_walk = None
        if walk is not None:
            self.wind_walk = WindWalk(walk, [(la.speed, la.direction_deg) for la in self.layers],
                                      frame_rate_hz, np.random.default_rng(rng.integers(2**63)))
        # the worker thread that draws the boiling ahead also takes a share of each block
        self._share_layers = self.uses_worker
        # the fastest layers (most screen columns per block) first, the boiling last
        by_speed = sorted(range(len(self.layers)), key=lambda i: -self.layers[i].speed)
        self._share_order = [*by_speed, len(self.layers)] if self.boiling is not None else by_speed

    @property
    def uses_worker(self) -> bool:
        """Whether blocks are drawn partly on the worker thread (``prefetch.py``): the
        boiling field one block ahead, and then some of each block's layers."""
        return getattr(self.boiling, "_ahead", None) is not None

    def _layer_block(self, i: int, T: int, speed: np.ndarray, w_speed: np.ndarray | None,
                     w_dir: np.ndarray | None, wind: tuple[np.ndarray, np.ndarray] | None,
                     phase_frames: np.ndarray | None, exact: np.ndarray | None,
                     every_frame: bool) -> tuple[np.ndarray, dict, np.ndarray | None]:
        """Layer i over the next ``T`` frames: (functionals, phases at ``phase_frames``,
        the phase at every frame if asked), as ``BoilingStream.next_block``; writes row i of
        ``wind``. Touches layer i only."""
        layer = self.layers[i]
        factor, chunks, cuts = speed, [(0, T)], []
        if wind is not None and layer.turns:
            if w_speed is None or w_dir is None:
                raise RuntimeError("a wind log without the wind walk's speeds and directions")
            factor = speed * w_speed[i] / layer.speed
            step = self.wind_walk.step_frames
            at = self.frame + np.arange(T)
            cuts = np.nonzero((at % step == 0) & (at > 0))[0].tolist()
            chunks = list(zip([0, *cuts], [*cuts, T], strict=True))
            chunks = [(a, b) for a, b in chunks if b > a]
        u = layer.positions(factor, self.dt)
        vs, fulls = [], []
        phases: dict[int, np.ndarray] = {}
        for c0, c1 in chunks:
            if c0 in cuts:  # a direction step of the wind walk
                layer.turn(float(w_dir[i, c0]))
            v, ph = layer.evaluate(u[c0:c1], with_phase=every_frame)
            vs.append(v)
            fulls.append(ph)
            if not every_frame and phase_frames is not None:
                sel = [(k, int(f)) for k, f in enumerate(phase_frames) if c0 <= f < c1]
                ex = [True if exact is None else bool(exact[k]) for k, _ in sel]
                ps = layer.phases(u[[f for _, f in sel]], np.array(ex, bool))
                for (_, f), p in zip(sel, ps.T, strict=True):
                    phases[f] = p
            if wind is not None:
                wind[0][i, c0:c1] = factor[c0:c1] * layer.speed
                wind[1][i, c0:c1] = layer.direction_deg
        v = vs[0] if len(vs) == 1 else np.concatenate(vs, axis=1)
        full = None
        if every_frame:
            full = fulls[0] if len(fulls) == 1 else np.concatenate(fulls, axis=1)
        return v, phases, full

    def r0_series(self, t_s: np.ndarray) -> np.ndarray:
        """r0 at 500 nm along the line of sight at night times ``t_s`` [m]."""
        if not self.cfg.seeing_log:
            return np.full(t_s.shape, self.r0_ref)
        seeing = _interp_log(self.cfg.seeing_log, t_s, 1.0)
        cosz = math.cos(math.radians(self.cfg.zenith_deg))
        return seeing_to_r0(1.0, R0_WAVELENGTH_NM) / seeing * cosz**0.6

    def next_block(
        self, T: int, phase_frames: np.ndarray | None = None, exact: np.ndarray | None = None,
        every_frame: bool = False,
    ) -> tuple[OpenLoopBlock, dict]:
        """Advance ``T`` frames; optionally the full phase [nm] at some of them (block-relative).

        ``exact`` flags, per requested frame, whether the fractional shift is interpolated
        (maps, science images) or taken at the nearest column (fitting-error samples).
        ``every_frame`` puts the phase at every frame in ``OpenLoopBlock.phase`` (one sparse
        product per whole-column shift and the same Lanczos interpolation as the
        functionals); the requested frames are then taken from it.
        """
        frames = self.frame + np.arange(T)
        t_s = self.start_time_s + (frames + 0.5) * self.dt
        r0 = self.r0_series(t_s)
        amp = (self.r0_ref / r0) ** (5.0 / 6.0)
        speed = _interp_log(self.cfg.wind_speed_log, t_s, 1.0)
        total = None
        phases: dict[int, np.ndarray] = {}
        full = None
        wind, w_speed, w_dir = None, None, None
        if self.wind_walk is not None:
            w_speed, w_dir = self.wind_walk.next_block(T)
            wind = (np.empty((len(self.layers), T)), np.empty((len(self.layers), T)))

        n_layers = len(self.layers)

        def one(i: int) -> tuple:
            if i == n_layers:  # the boiling field (independent of the layers)
                return self.boiling.next_block(T, phase_frames, every_frame)
            return self._layer_block(i, T, speed, w_speed, w_dir, wind, phase_frames, exact,
                                     every_frame)

        # the layers and the boiling are independent (each its own screen and generator):
        # with a worker thread they are shared with it (``prefetch.share``); the sums below
        # run in the order of the list
        n_parts = n_layers + (self.boiling is not None)
        parts = (share(n_parts, one, self._share_order) if self._share_layers
                 else [one(i) for i in range(n_parts)])
        for v, part_phases, ph in parts:
            total = v if total is None else total + v
            if every_frame:
                full = ph if full is None else full + ph
            else:
                for f, p in part_phases.items():
                    phases[f] = phases[f] + p if f in phases else p
        total *= amp[None, :].astype(np.float32)
        if full is not None:
            full *= amp[None, :].astype(np.float32)
            for f in (phase_frames if phase_frames is not None else []):
                phases[int(f)] = full[:, int(f)].astype(np.float64)
        for f in phases if full is None else []:
            phases[f] *= amp[f]
        self.frame += T
        blk = OpenLoopBlock(total, r0, amp, full)
        if wind is not None:
            blk.wind_speed_ms, blk.wind_direction_deg = wind
        return blk, phases
