"""The pupil-plane sampling: phase points at the corners of the WFS pixels, and pupil masks.

The phase is sampled on a square grid of (N + 1) x (N + 1) points spanning the diameter,
N = WFS pixels across x oversampling, so each WFS pixel has phase points on its edges (the
linear sensor needs exactly those) and the DM actuators sit on grid points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PupilGrid:
    """Phase sample points of the pupil plane.

    ``xy`` (n, 2) are the coordinates [m] of the points (corners and interior points of the
    valid WFS pixels), ``ij`` their integer grid indices; ``in_pupil`` marks the points over
    which residuals are averaged (all of them for the pixelated pupil).
    """

    n_across: int  # grid intervals across the diameter (points: n_across + 1)
    pitch: float  # [m]
    diameter: float  # [m]
    xy: np.ndarray
    ij: np.ndarray
    in_pupil: np.ndarray
    valid_pixels: np.ndarray  # (n_valid, 2) WFS pixel indices (x, y) seen by the sensor

    @property
    def n_points(self) -> int:
        """Number of support points."""
        return int(self.xy.shape[0])

    @property
    def n_pupil(self) -> int:
        """Number of points inside the pupil."""
        return int(self.in_pupil.sum())

    def to_image(self, values: np.ndarray, fill: float = math.nan) -> np.ndarray:
        """Scatter per-point ``values`` into a 2-D (n+1, n+1) image, ``fill`` outside the pupil."""
        img = np.full((self.n_across + 1, self.n_across + 1), fill, dtype=np.float32)
        sel = self.in_pupil
        img[self.ij[sel, 1], self.ij[sel, 0]] = values[sel]
        return img


def keck_segment_mask(x: np.ndarray, y: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Keck's 36 hexagonal segments (1.8 m flat to flat) in three rings, centre one missing.

    ``scale`` maps the 10.95 m-wide hexagonal aperture onto the simulated diameter; the
    3 mm gaps are far below the sampling and are not drawn.
    """
    flat = 1.8 * scale
    r_hex = flat / math.sqrt(3.0)  # centre-to-vertex
    mask = np.zeros(x.shape, dtype=bool)
    # axial coordinates of a hex lattice with flat-topped cells
    for q in range(-3, 4):
        for r in range(-3, 4):
            s = -q - r
            ring = max(abs(q), abs(r), abs(s))
            if ring == 0 or ring > 3:
                continue
            cx = 1.5 * r_hex * q
            cy = flat * (r + q / 2.0)
            dx = np.abs(x - cx)
            dy = np.abs(y - cy)
            inside = (dy <= flat / 2.0) & (dx * math.sqrt(3.0) + dy <= math.sqrt(3.0) * r_hex)
            mask |= inside
    return mask


def make_grid(
    diameter: float,
    wfs_pixels: int,
    oversampling: int,
    obscuration: float,
    pupil: str = "circular",
) -> PupilGrid:
    """Build the phase sample grid of a telescope of ``diameter`` [m].

    The pupil is pixelated the way the PyWFS sees it: a WFS pixel is valid when its centre
    lies in the aperture (annulus, or Keck's segments), and the pupil is the union of the
    valid pixels, so the sensor, the DM fit and the residual RMS all use the same region.
    """
    n = wfs_pixels * oversampling
    pitch = diameter / n
    d = diameter / wfs_pixels
    radius = diameter / 2.0
    centres = (np.arange(wfs_pixels) + 0.5 - wfs_pixels / 2.0) * d
    cx, cy = np.meshgrid(centres, centres)
    rc = np.hypot(cx, cy)
    valid = (rc <= radius) & (rc >= obscuration * radius)
    if pupil == "keck_segmented":
        valid &= keck_segment_mask(cx, cy, scale=diameter / 10.95)
    elif pupil != "circular":  # pragma: no cover - guarded by the config's Literal
        raise ValueError(f"unknown pupil {pupil!r}")
    inside = np.zeros((n + 1, n + 1), dtype=bool)
    for py, px in zip(*np.nonzero(valid), strict=True):
        inside[py * oversampling : (py + 1) * oversampling + 1,
               px * oversampling : (px + 1) * oversampling + 1] = True
    idx = np.arange(n + 1)
    ii, jj = np.meshgrid(idx, idx)  # ii: x index, jj: y index
    x = (ii - n / 2.0) * pitch
    y = (jj - n / 2.0) * pitch
    sel = inside.ravel()
    xy = np.column_stack([x.ravel()[sel], y.ravel()[sel]])
    ij = np.column_stack([ii.ravel()[sel], jj.ravel()[sel]]).astype(np.int32)
    vy, vx = np.nonzero(valid)
    return PupilGrid(n, pitch, diameter, xy, ij, np.ones(sel.sum(), dtype=bool),
                     np.column_stack([vx, vy]).astype(np.int32))
