"""NIRC2 vortex bands: wavelengths, zero points, sky and detector numbers.

Values are representative, not calibrations (docs/science.md lists their sources and
limits): zero points from the Vega magnitudes of the Mauna Kea (MKO) filters, sky surface
brightness typical of Maunakea (K: thermal + OH; L': thermal, NIRC2's high background),
read noise of NIRC2's Aladdin-3 array with correlated double sampling.
"""

from __future__ import annotations

from dataclasses import dataclass

#: NIRC2 narrow-camera pixel scale [arcsec]
NIRC2_PIXEL_ARCSEC = 0.00994


@dataclass(frozen=True)
class Band:
    """A science band: centre and width [nm], Vega zero point [photons / s / m^2]."""

    name: str
    wavelength_nm: float
    bandwidth_nm: float
    zero_point_ph: float  # photons / s / m^2 for a magnitude-0 star, whole band
    sky_mag_arcsec2: float  # sky surface brightness [mag / arcsec^2]


#: K (MKO K, 2.2 um, 667 Jy) and L' (MKO L', 3.78 um, 248 Jy): F_lambda lambda / (h c) x width.
BANDS: dict[str, Band] = {
    "K": Band("K", 2200.0, 340.0, 1.55e9, 13.0),
    "Lp": Band("Lp", 3780.0, 700.0, 6.9e8, 3.5),
}


def band(name: str) -> Band:
    """The band called ``name`` (``K`` or ``Lp``)."""
    try:
        return BANDS[name]
    except KeyError:  # pragma: no cover - guarded by the config's pattern
        raise ValueError(f"unknown band {name!r} (allowed: {', '.join(BANDS)})") from None
