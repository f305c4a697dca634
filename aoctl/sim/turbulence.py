"""Von Karman turbulence statistics: covariance, structure function, spectrum, time scales.

Phase is in radians at the wavelength where r0 is given (500 nm); ``RAD500_TO_NM``
converts to optical path difference in nm, which is what the simulator carries.
References: Assemat, Wilson & Gendron 2006 (Opt. Express 14, 988) for the covariance,
Fried 1966 / Roddier 1981 for the structure function and spectrum.
"""

from __future__ import annotations

import math

import numpy as np

RAD500_TO_NM = 500.0 / (2.0 * math.pi)

#: scipy.special.gamma(6/5), (11/6), (5/6) to the bit (tests/test_physics_screens.py checks
#: them), written out so that a warm start does not import scipy.special (~0.1 s) for three
#: numbers; math.gamma differs in the last bit, which would change every screen's bits.
#: The covariance imports scipy.special for its Bessel function K_(5/6).
GAMMA_6_5, GAMMA_11_6, GAMMA_5_6 = 0.9181687423997608, 0.9406558582567717, 1.1287870299081262
# (24/5 Gamma(6/5))^(5/6): the constant that makes D(r) = 6.88 (r/r0)^(5/3).
_K = (24.0 / 5.0 * GAMMA_6_5) ** (5.0 / 6.0)
#: Variance of von Karman phase: C(0) = VK_VARIANCE_COEF (L0/r0)^(5/3) [rad^2].
VK_VARIANCE_COEF = GAMMA_11_6 * GAMMA_5_6 / (2.0 * math.pi ** (8.0 / 3.0)) * _K
#: Phase power spectrum: Phi(f) = PSD_COEF r0^(-5/3) (f^2 + 1/L0^2)^(-11/6) [rad^2 m^2].
PSD_COEF = _K * GAMMA_11_6 ** 2 / (2.0 * math.pi ** (11.0 / 3.0))


def phase_covariance(r: np.ndarray, r0: float, L0: float) -> np.ndarray:
    """Von Karman phase covariance C(r) [rad^2] at separations ``r`` [m].

    C(r) = (L0/r0)^(5/3) Gamma(11/6) / (2^(5/6) pi^(8/3)) (24/5 Gamma(6/5))^(5/6)
           (2 pi r / L0)^(5/6) K_(5/6)(2 pi r / L0)
    """
    from scipy.special import kv

    r = np.asarray(r, dtype=float)
    x = 2.0 * math.pi * r / L0
    scale = (L0 / r0) ** (5.0 / 3.0)
    out = np.empty_like(x)
    small = x < 1e-10
    xs = x[~small]
    out[~small] = (
        scale * 2.0 ** (-5.0 / 6.0) * GAMMA_11_6 / math.pi ** (8.0 / 3.0) * _K
        * xs ** (5.0 / 6.0) * kv(5.0 / 6.0, xs)
    )
    out[small] = scale * VK_VARIANCE_COEF
    return out


def covariance_matrix(pos_a: np.ndarray, pos_b: np.ndarray, r0: float, L0: float) -> np.ndarray:
    """Phase covariance [rad^2] between point sets ``pos_a`` (n, 2) and ``pos_b`` (m, 2) [m]."""
    d = np.hypot(pos_a[:, None, 0] - pos_b[None, :, 0], pos_a[:, None, 1] - pos_b[None, :, 1])
    # Evaluate the Bessel function once per distinct distance: grids repeat distances a lot.
    flat = np.round(d.ravel(), 9)
    uniq, inv = np.unique(flat, return_inverse=True)
    return phase_covariance(uniq, r0, L0)[inv].reshape(d.shape)


def structure_function(r: np.ndarray, r0: float, L0: float = math.inf) -> np.ndarray:
    """Phase structure function D(r) [rad^2].

    6.88 (r/r0)^(5/3) for L0 = inf, else 2 (C(0) - C(r)) for von Karman.
    """
    r = np.asarray(r, dtype=float)
    if math.isinf(L0):
        return 6.883877 * (r / r0) ** (5.0 / 3.0)
    return 2.0 * (phase_covariance(np.zeros(1), r0, L0)[0] - phase_covariance(r, r0, L0))


def psd(f: np.ndarray, r0: float, L0: float) -> np.ndarray:
    """Von Karman phase power spectral density [rad^2 m^2] at spatial frequency ``f`` [1/m].

    Phi(f) = 0.023 r0^(-5/3) (f^2 + L0^-2)^(-11/6); the exact constant is
    (24/5 Gamma(6/5))^(5/6) Gamma(11/6)^2 / (2 pi^(11/3)) = 0.02289.
    """
    f = np.asarray(f, dtype=float)
    return PSD_COEF * r0 ** (-5.0 / 3.0) * (f**2 + 1.0 / L0**2) ** (-11.0 / 6.0)


def variance_beyond_square(half_width: float, r0: float, L0: float, n: int = 2048) -> float:
    """Phase variance [rad^2] at spatial frequencies outside the square |fx|, |fy| < half_width.

    This is what a grid of pitch 1/(2 half_width) cannot hold; it is added analytically to
    the whole-pupil residual. Integrated in polar coordinates with the square's boundary.
    """
    # variance = integral over the plane minus integral inside the square
    theta = np.linspace(0.0, math.pi / 4.0, n)  # 1/8 of the square by symmetry
    fmax = half_width / np.cos(theta)  # distance to the square's edge along theta
    # integral_0^R Phi(f) 2 pi f df over a full circle has a closed form for von Karman:
    c = PSD_COEF * r0 ** (-5.0 / 3.0)
    a = 1.0 / L0**2

    def radial(R: np.ndarray) -> np.ndarray:
        # int_0^R (f^2 + a)^(-11/6) f df = 3/5 [a^(-5/6) - (R^2 + a)^(-5/6)]
        return 0.6 * (a ** (-5.0 / 6.0) - (R**2 + a) ** (-5.0 / 6.0))

    inside = 8.0 * np.trapezoid(radial(fmax), theta) * c
    total = 2.0 * math.pi * 0.6 * a ** (-5.0 / 6.0) * c
    return float(total - inside)


def effective_wind_speed(wind_speeds: np.ndarray | list, cn2_fractions: np.ndarray | list) -> float:
    """The (5/3)-moment of the layers' wind speeds, v_eff = (sum w v^(5/3) / sum w)^(3/5)
    (Roddier 1981, the speed in tau0 = 0.314 r0 / v_eff) [m/s]."""
    v = np.asarray(wind_speeds, float)
    w = np.asarray(cn2_fractions, float)
    return float((np.sum(w * v ** (5.0 / 3.0)) / np.sum(w)) ** (3.0 / 5.0))


def coherence_time(r0: float, wind_speeds: np.ndarray, cn2_fractions: np.ndarray) -> float:
    """Coherence time tau0 = 0.314 r0 / v_eff with v_eff the (5/3)-moment of the wind [s]."""
    v = np.asarray(wind_speeds, float)
    w = np.asarray(cn2_fractions, float)
    v_eff = (np.sum(w * v ** (5.0 / 3.0)) / np.sum(w)) ** (3.0 / 5.0)
    return 0.314 * r0 / v_eff if v_eff > 0 else math.inf


def r0_at(r0_500: float, wavelength_nm: float) -> float:
    """Fried parameter at another wavelength: r0 scales as lambda^(6/5)."""
    return r0_500 * (wavelength_nm / 500.0) ** 1.2
