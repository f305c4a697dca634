"""Zernike polynomials with Noll's (1976) indexing, evaluated on arbitrary points.

Noll's convention (J. Opt. Soc. Am. 66, 207): j = 1, 2, 3, ... runs over radial orders n
and, within an order, over increasing azimuthal order |m|; for m != 0 an even j carries
cos(m theta) and an odd j sin(|m| theta). The normalisation makes every polynomial have
unit mean square over the unit disk:

    Z_j = sqrt(n + 1) R_n^0(rho)                      (m = 0)
    Z_j = sqrt(2 (n + 1)) R_n^|m|(rho) cos(m theta)    (m != 0, j even)
    Z_j = sqrt(2 (n + 1)) R_n^|m|(rho) sin(|m| theta)  (m != 0, j odd)

so Z_1 = 1 (piston), Z_2 = 2 rho cos(theta) (tip, along x), Z_3 = 2 rho sin(theta) (tilt,
along y), Z_4 = sqrt(3) (2 rho^2 - 1) (focus), Z_5/Z_6 the astigmatisms, Z_7/Z_8 the comas.
Points outside the disk get the polynomial's analytic continuation (no masking): callers
choose their points. Used by the physics tests (Noll's residual variances) and for
non-common-path aberrations given as Zernike coefficients.
"""

from __future__ import annotations

import math

import numpy as np


def noll_to_nm(j: int) -> tuple[int, int]:
    """Radial order n and signed azimuthal order m of Noll index ``j`` (j >= 1).

    m > 0 is a cosine term, m < 0 a sine term (of |m| theta).
    """
    if j < 1:
        raise ValueError(f"Noll index must be >= 1, got {j}")
    n = int((math.isqrt(8 * (j - 1) + 1) - 1) // 2)
    p = j - n * (n + 1) // 2 - 1  # position within the radial order, 0 .. n
    m_abs = 2 * ((p + 1) // 2) if n % 2 == 0 else 2 * (p // 2) + 1
    if m_abs == 0:
        return n, 0
    return n, m_abs if j % 2 == 0 else -m_abs


def radial(n: int, m: int, rho: np.ndarray) -> np.ndarray:
    """Zernike radial polynomial R_n^|m|(rho) (not normalised; R_n^m(1) = 1)."""
    m = abs(m)
    if (n - m) % 2 or m > n:
        raise ValueError(f"no radial polynomial for n={n}, m={m}")
    rho = np.asarray(rho, dtype=float)
    out = np.zeros_like(rho)
    for k in range((n - m) // 2 + 1):
        c = (-1) ** k * math.factorial(n - k) / (
            math.factorial(k) * math.factorial((n + m) // 2 - k) * math.factorial((n - m) // 2 - k)
        )
        out += c * rho ** (n - 2 * k)
    return out


def zernike(j: int, x: np.ndarray, y: np.ndarray, radius: float = 1.0) -> np.ndarray:
    """Noll-normalised Zernike ``j`` at points (x, y) for a disk of ``radius`` centred at 0."""
    n, m = noll_to_nm(j)
    x = np.asarray(x, dtype=float) / radius
    y = np.asarray(y, dtype=float) / radius
    rho = np.hypot(x, y)
    r = radial(n, m, rho)
    if m == 0:
        return math.sqrt(n + 1) * r
    theta = np.arctan2(y, x)
    ang = np.cos(m * theta) if m > 0 else np.sin(-m * theta)
    return math.sqrt(2 * (n + 1)) * r * ang


def zernike_basis(j_max: int, x: np.ndarray, y: np.ndarray, radius: float = 1.0) -> np.ndarray:
    """(n_points, j_max) matrix whose column j - 1 is Z_j (Noll) at the points."""
    return np.column_stack([zernike(j, x, y, radius) for j in range(1, j_max + 1)])
