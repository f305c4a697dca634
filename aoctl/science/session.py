"""A dataset's science camera: exposures on the schedule, images from the loop's residuals.

Lifecycle (driven by the runner, one session per dataset):

1. ``ScienceSession(cfg, system, segments, frame_rate_hz, rng, r0_m=..., wind_speed_ms=...,
   h_mag=...)`` (or ``ScienceSession.for_dataset(plan, i, system, rng)``) plans the
   exposures: back to back from the dataset start (``align="dataset"``, as NIRC2 runs a
   sequence while the controller is switched) or restarted after each segment's dropped
   frames (``align="segment"``). An exposure that spans a controller switch or overlaps a
   segment's dropped frames is dropped, as at Keck.
2. ``ClosedLoop(..., **session.loop_hooks())``; after ``loop.settle(...)`` call
   ``session.reset()`` (settling reuses frame numbers; a frame number that goes backwards
   also resets the session).
3. The loop calls ``session.add_frame(frame, opd_nm)`` every ``every_frames`` frames; only
   frames inside kept exposures are imaged, in batches, off the per-frame path.
4. ``session.pop_images()`` after each block: finished exposures for the rerun recording.
5. ``session.results()`` at the end: exposures, Strehl, contrast curves per segment.

A disabled config gives a session whose hooks are empty: the loop then computes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .bands import NIRC2_PIXEL_ARCSEC, band
from .contrast import ApertureRings
from .parallactic import target_parallactic_angles

if TYPE_CHECKING:  # the optics (scipy.fft, scipy.spatial) are imported where they are
    from .adi import ADIResult  # built, so a run without a science camera loads none
    from .camera import VortexImager
    from .pupil import SciencePupil

ARCSEC = math.pi / 180.0 / 3600.0
BATCH = 32  # instantaneous images propagated together
RATIO_SEPARATIONS = (3.0, 4.0, 5.0, 6.0)  # lambda/D of the ratio table
LYOT_INNER_MARGIN = 0.06  # default Lyot central obscuration: pupil obscuration + this (of D)
LYOT_OUTER_CIRCULAR = 0.90  # default outer diameter / D, circular pupil
LYOT_OUTER_SEGMENTED = 0.95  # default outer diameter / inscribed diameter, Keck segments

#: (start, stop, drop_frames, label) of a schedule segment, frames of the dataset.
SegmentSpec = tuple[int, int, int, str]


@dataclass
class Exposure:
    """One NIRC2-like exposure: frames [start, stop) = ``coadds`` coadds."""

    index: int
    start: int
    stop: int
    segment: int | None
    kept: bool
    reason: str = ""
    n_images: int = 0
    strehl: float = math.nan
    image: np.ndarray | None = None  # time-averaged, contrast units (off-axis peak = 1)
    parallactic_deg: float = math.nan  # at the exposure's mid-time (nan: no pointing)
    sky_start_s: float = math.nan  # its start on the sky clock, from the dataset's start
    noise: np.ndarray | None = None  # 1-sigma aperture noise / F_psf per separation
    contrast: np.ndarray | None = None  # Student-t corrected sigma-contrast per separation

    def summary(self) -> dict[str, Any]:
        """JSON-able description (no image)."""
        return {
            "index": self.index, "start": self.start, "stop": self.stop,
            "segment": self.segment, "kept": self.kept, "reason": self.reason,
            "n_images": self.n_images, "strehl": _num(self.strehl),
            "parallactic_deg": _num(self.parallactic_deg),
            "sky_start_s": _num(self.sky_start_s),
        }


def plan_exposures(segments: Sequence[SegmentSpec], frames_per_coadd: int, coadds: int,
                   align: str = "dataset") -> list[Exposure]:
    """The exposures of a dataset whose segments are ``segments`` (in order, contiguous)."""
    length = frames_per_coadd * coadds
    n_frames = segments[-1][1]
    out: list[Exposure] = []
    if align == "segment":
        for i, (start, stop, drop, _) in enumerate(segments):
            t = start + drop
            while t + length <= stop:
                out.append(Exposure(len(out), t, t + length, i, True))
                t += length
        return out
    t = 0
    while t + length <= n_frames:
        first = next(i for i, s in enumerate(segments) if s[0] <= t < s[1])
        last = next(i for i, s in enumerate(segments) if s[0] <= t + length - 1 < s[1])
        seg = segments[first]
        if first != last:
            out.append(Exposure(len(out), t, t + length, None, False,
                                "spans a controller switch"))
        elif t < seg[0] + seg[2]:
            out.append(Exposure(len(out), t, t + length, first, False,
                                "overlaps the segment's dropped frames"))
        else:
            out.append(Exposure(len(out), t, t + length, first, True))
        t += length
    return out


def sky_starts(exposures: Sequence[Exposure], frame_rate_hz: float,
               sky_interval_s: float | None) -> np.ndarray:
    """Each exposure's start on the sky [s from the dataset's start]: the sky clock.

    Without an interval, the loop's own clock (start frame / rate). With one, exposure k
    starts at k x ``sky_interval_s``: a NIRC2 sequence's exposures follow each other at
    that cadence on the sky, while the loop simulates each one's AO residual contiguously
    and back to back (the residual's statistics are stationary at fixed seeing, so what
    happens between exposures on the sky need not be simulated).
    """
    if sky_interval_s is None:
        return np.array([e.start / frame_rate_hz for e in exposures], float)
    return np.array([e.index * sky_interval_s for e in exposures], float)


def place_on_sky(exposures: Sequence[Exposure], frame_rate_hz: float,
                 sky_interval_s: float | None, target: Any, night_time_s: float) -> None:
    """Set each exposure's ``sky_start_s`` and, with a pointing, its ``parallactic_deg``
    at its mid-time on the sky clock: night time + sky start + half its length."""
    starts = sky_starts(exposures, frame_rate_hz, sky_interval_s)
    for e, t0 in zip(exposures, starts, strict=True):
        e.sky_start_s = float(t0)
    if target is None or not exposures:
        return
    half = np.array([(e.stop - e.start) / 2.0 for e in exposures]) / frame_rate_hz
    q = target_parallactic_angles(target, night_time_s + starts + half)
    if q is not None:
        for e, qe in zip(exposures, q, strict=True):
            e.parallactic_deg = float(qe)


def dataset_exposures(plan: Any, index: int) -> list[Exposure]:
    """The exposures ``plan.datasets[index]`` will take, placed on the sky clock (no images)."""
    sci, ds, rate = plan.science, plan.datasets[index], plan.system.frame_rate_hz
    segs = [(a, b, s.drop_frames, s.label or s.controller)
            for (a, b), s in zip(ds.segment_bounds(rate), ds.schedule, strict=True)]
    exps = plan_exposures(segs, max(1, round(sci.exposure_s * rate)), sci.coadds, sci.align)
    place_on_sky(exps, rate, sci.sky_interval_s, plan.target, plan.night_times()[index])
    return exps


def default_every_frames(frame_rate_hz: float, diameter_m: float, wind_speed_ms: float,
                         max_separation_lod: float) -> int:
    """Loop frames between instantaneous images so that wind-driven speckles are resolved.

    A speckle at s lambda/D comes from pupil spatial frequency s / D; frozen flow at speed v
    moves it past the static and pinned speckles it interferes with at the temporal
    frequency v s / D. Sampling at twice that for the largest analysed separation:
    dt <= D / (2 v s_max), i.e. k = floor(f D / (2 v s_max)) frames (25 at 1 kHz,
    10 m, 20 m/s, 10 lambda/D).
    """
    if wind_speed_ms <= 0:
        return max(1, int(frame_rate_hz * 0.05))
    return max(1, int(math.floor(frame_rate_hz * diameter_m
                                 / (2.0 * wind_speed_ms * max_separation_lod))))


@dataclass
class ScienceResults:
    """Everything the science camera measured in one dataset."""

    band: str
    wavelength_nm: float
    px_per_lod: float
    fwhm_lod: float
    separations_lod: np.ndarray
    threshold: np.ndarray  # Student-t corrected threshold per separation
    n_apertures: np.ndarray
    psf_flux: float  # off-axis PSF flux in one FWHM aperture (contrast units)
    every_frames: int
    frames_per_coadd: int
    coadds: int
    unresolved_factor: float  # exp(-sigma^2) of the phase beyond the grid's Nyquist
    segment_labels: list[str]
    exposures: list[Exposure] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)
    adi_cfg: Any = None  # ScienceConfig.adi when ADI is enabled
    offaxis_psf: np.ndarray | None = None  # contrast units, for fake companions
    rings: ApertureRings | None = None
    sigma: float = 5.0
    _adi: dict[tuple[int, int], tuple[ADIResult | None, ADIResult | None]] = field(
        default_factory=dict, repr=False)

    def adi_pair(self, ref: int, seg: int) -> tuple[ADIResult | None, ADIResult | None]:
        """ADI reductions of the kept exposures of ``ref`` and ``seg`` (cached).

        With ``equal_rotation`` the segment with the larger parallactic rotation loses
        exposures, the reference from its start and the segment from its end (the ones
        farthest from the switch), until its rotation is no larger than the other's, as the
        paper did (Sec. 5.2). A cube of fewer than 2 exposures gives None.
        """
        key = (ref, seg)
        if key in self._adi:
            return self._adi[key]
        cfg = self.adi_cfg
        a, b = self.kept(ref), self.kept(seg)
        if cfg.equal_rotation and len(a) >= 2 and len(b) >= 2:
            a, b = _equalise_rotation(a, b)
        out = tuple(self._reduce(exps) for exps in (a, b))
        self._adi[key] = out  # type: ignore[assignment]
        return out  # type: ignore[return-value]

    def _reduce(self, exps: list[Exposure]) -> ADIResult | None:
        if len(exps) < 2 or self.rings is None:
            return None
        from .adi import adi_contrast, reducer

        cfg = self.adi_cfg
        cube = np.stack([e.image for e in exps]).astype(float)
        angles = np.array([e.parallactic_deg for e in exps])
        reduce = reducer(cfg.method, min(cfg.ncomp, len(exps) - 1))
        return adi_contrast(cube, angles, self.offaxis_psf, self.rings, self.psf_flux, reduce,
                            sigma=self.sigma, nbranch=cfg.nbranch, fc_rad_sep=cfg.fc_rad_sep,
                            fc_snr=cfg.fc_snr, inject_step_lod=cfg.inject_step_lod)

    def kept(self, segment: int) -> list[Exposure]:
        """The kept, completed exposures of ``segment``."""
        return [e for e in self.exposures
                if e.kept and e.segment == segment and e.contrast is not None]

    def segment(self, index: int) -> dict[str, Any]:
        """Per-segment arrays: Strehl, noise and contrast curves of its exposures, medians."""
        exp = self.kept(index)
        k = self.separations_lod.size
        noise = np.array([e.noise for e in exp]).reshape(len(exp), k)
        contrast = np.array([e.contrast for e in exp]).reshape(len(exp), k)
        strehl = np.array([e.strehl for e in exp])
        nan = np.full(k, np.nan)
        return {
            "label": self.segment_labels[index],
            "n_exposures": len(exp),
            "strehl": strehl,
            "strehl_median": float(np.median(strehl)) if exp else math.nan,
            "noise_curves": noise,
            "contrast_curves": contrast,
            "median_noise": np.median(noise, axis=0) if exp else nan,
            "contrast": np.median(contrast, axis=0) if exp else nan,
        }

    def contrast_at(self, index: int, sep_lod: float) -> float:
        """The segment's (median) contrast at ``sep_lod`` (NaN without exposures)."""
        return float(np.interp(sep_lod, self.separations_lod, self.segment(index)["contrast"]))

    def adi_dicts(self, pairs: Sequence[tuple[int, int]]) -> list[dict[str, Any]]:
        """JSON-able ADI reductions of ``pairs`` (reference, segment): each side's curves
        (noise, throughput, contrast per separation, rotation, frames), None if not reduced."""
        if self.adi_cfg is None:
            return []
        out = []
        for ref, seg in pairs:
            a, b = self.adi_pair(ref, seg)
            out.append({"reference_index": ref, "segment_index": seg,
                        "method": self.adi_cfg.method,
                        "reference": a.to_dict() if a is not None else None,
                        "segment": b.to_dict() if b is not None else None})
        return out

    def to_dict(self, pairs: Sequence[tuple[int, int]] = ()) -> dict[str, Any]:
        """JSON-able summary: settings, separations, per-segment curves, exposures, and the
        ADI reductions of the compared ``pairs`` (``adi``, empty without ADI)."""
        segs = []
        for i in range(len(self.segment_labels)):
            s = self.segment(i)
            segs.append({
                "index": i, "label": s["label"], "n_exposures": s["n_exposures"],
                "strehl_median": _num(s["strehl_median"]),
                "contrast": [_num(v) for v in s["contrast"]],
                "median_noise": [_num(v) for v in s["median_noise"]],
                **{f"contrast_{int(r)}lod": _num(self.contrast_at(i, r))
                   for r in RATIO_SEPARATIONS},
            })
        return {
            "band": self.band, "wavelength_nm": self.wavelength_nm,
            "px_per_lod": self.px_per_lod, "fwhm_lod": self.fwhm_lod,
            "separations_lod": self.separations_lod.tolist(),
            "threshold": [_num(v) for v in self.threshold],
            "n_apertures": self.n_apertures.tolist(), "psf_flux": self.psf_flux,
            "every_frames": self.every_frames, "frames_per_coadd": self.frames_per_coadd,
            "coadds": self.coadds, "unresolved_factor": self.unresolved_factor,
            "settings": self.settings, "segments": segs,
            "exposures": [e.summary() for e in self.exposures],
            "adi": self.adi_dicts(pairs),
        }


def _num(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _equalise_rotation(a: list[Exposure], b: list[Exposure]
                       ) -> tuple[list[Exposure], list[Exposure]]:
    """Trim ``a`` from its start or ``b`` from its end to the other's parallactic rotation."""
    def span(exps: list[Exposure]) -> float:
        q = [e.parallactic_deg for e in exps]
        return max(q) - min(q)
    while len(a) > 2 and span(a) > span(b) + 1e-9:
        a = a[1:]
    while len(b) > 2 and span(b) > span(a) + 1e-9:
        b = b[:-1]
    return a, b


def build_science_optics(cfg: Any, system: Any, wavelength_nm: float
                         ) -> tuple[SciencePupil, VortexImager]:
    """The science path's operators: its pupil sampling (with the OPD interpolation) and the
    vortex imager built on it. The one place they are constructed (cacheable per config)."""
    from .camera import VortexImager
    from .pupil import science_pupil

    outer, inner = lyot_sizes(cfg, system)
    pupil = science_pupil(system, cfg.pupil_samples, outer, inner)
    imager = VortexImager(pupil.amplitude, pupil.lyot, pupil.pitch_D, wavelength_nm,
                          cfg.pixels_per_lod, cfg.fov_lod)
    return pupil, imager


class ScienceSession:
    """The science camera over one dataset (see the module docstring for the call order)."""

    def __init__(self, cfg: Any, system: Any, segments: Sequence[SegmentSpec],
                 frame_rate_hz: float, rng: np.random.Generator, *,
                 r0_m: float | None = None, wind_speed_ms: float | None = None,
                 h_mag: float | None = None, night_time_s: float = 0.0,
                 target: Any = None) -> None:
        self.cfg = cfg
        self.enabled = bool(cfg.enabled)
        self.segments = [tuple(s) for s in segments]
        self.frame_rate_hz = frame_rate_hz
        self.rng = rng
        self._new: list[Exposure] = []
        if not self.enabled:
            self.every_frames = 0
            return
        from .aberrations import QuasiStatic, ncpa_maps

        b = band(cfg.band)
        self.band = b
        self.wavelength_nm = cfg.wavelength_nm or b.wavelength_nm
        D = system.grid.diameter
        self.lyot_outer, self.lyot_inner = lyot_sizes(cfg, system)
        self.pupil, self.imager = build_science_optics(cfg, system, self.wavelength_nm)
        xy, pitch = self.pupil.xy, self.pupil.pitch_m
        ncpa, corrected = ncpa_maps(xy, pitch, D / 2.0, cfg.ncpa_rms_nm, cfg.ncpa_psd_exponent,
                                    cfg.ncpa_astig_nm, cfg.ncpa_ref_modes, cfg.ncpa_ref_error,
                                    np.random.default_rng(cfg.ncpa_seed))
        self.ncpa_nm = ncpa.astype(np.float32)
        self.ncpa_corrected_rms_nm = float(np.sqrt(np.mean(corrected**2)))
        self.quasi_static = None
        if cfg.quasi_static_rms_nm > 0:  # one seeded instrument, continued to this night time
            self.quasi_static = QuasiStatic(xy, pitch, cfg.quasi_static_rms_nm,
                                            cfg.quasi_static_tau_s, cfg.quasi_static_psd_exponent,
                                            np.random.default_rng(cfg.quasi_static_seed))
            self.quasi_static.advance(night_time_s)
        self.night_time_s = night_time_s
        self.target = target
        # The screens are point samples of the full-band von Karman field: the power beyond
        # the grid's Nyquist is already in the residual (folded into the grid's band), so no
        # further Strehl factor is applied (kept at 1 for the records' field).
        self.unresolved_factor = 1.0
        seps = np.arange(cfg.contrast_min_lod, cfg.contrast_max_lod + 1e-9, cfg.contrast_step_lod)
        self.fwhm_lod = self.imager.offaxis_fwhm_lod()
        self.rings = ApertureRings(self.imager.shape, cfg.pixels_per_lod, self.fwhm_lod, seps)
        self.psf_flux = self.rings.centre_flux(self.imager.offaxis_psf)
        self.threshold = self.rings.threshold(cfg.sigma)
        self.frames_per_coadd = max(1, round(cfg.exposure_s * frame_rate_hz))
        self.t_coadd = self.frames_per_coadd / frame_rate_hz  # [s], the frames it spans
        self.coadds = cfg.coadds
        if cfg.every_frames is not None:
            self.every_frames = int(cfg.every_frames)
        else:
            v = wind_speed_ms if wind_speed_ms is not None else 20.0
            self.every_frames = min(self.frames_per_coadd, default_every_frames(
                frame_rate_hz, D, v, cfg.contrast_max_lod))
        if self.every_frames > self.frames_per_coadd:
            raise ValueError(
                f"science.every_frames ({self.every_frames}) is longer than one coadd "
                f"({self.frames_per_coadd} frames): some coadds would get no image")
        self._setup_detector(cfg, system, b, h_mag)
        self.exposures = plan_exposures(self.segments, self.frames_per_coadd, cfg.coadds,
                                        cfg.align)
        self.sky_interval_s = cfg.sky_interval_s
        place_on_sky(self.exposures, frame_rate_hz, cfg.sky_interval_s, target, night_time_s)
        self._starts = np.array([e.start for e in self.exposures], np.int64)
        self.reset()

    # -- construction helpers -------------------------------------------------------------
    @classmethod
    def for_dataset(cls, plan: Any, index: int, system: Any,
                    rng: np.random.Generator) -> ScienceSession:
        """The session of ``plan.datasets[index]``: segments, r0, wind and H mag from the plan."""
        ds = plan.datasets[index]
        rate = plan.system.frame_rate_hz
        segs = [(start, stop, seg.drop_frames, seg.label or seg.controller)
                for (start, stop), seg in zip(ds.segment_bounds(rate), ds.schedule, strict=True)]
        atm = plan.atmosphere
        wind = max(layer.wind_speed_ms for layer in atm.layers)
        if atm.wind_speed_log:
            wind *= max(f for _, f in atm.wind_speed_log)
        return cls(plan.science, system, segs, rate, rng, r0_m=atm.r0_los_500nm(),
                   wind_speed_ms=wind, h_mag=plan.target.h_mag,
                   night_time_s=plan.night_times()[index], target=plan.target)

    def _setup_detector(self, cfg: Any, system: Any, b: Any, h_mag: float | None) -> None:
        from .camera import Detector

        noisy = cfg.photon_noise or cfg.sky_background or cfg.read_noise
        mag = cfg.star_mag if cfg.star_mag is not None else h_mag
        if noisy and mag is None:
            raise ValueError("science camera noise needs science.star_mag or the target's H mag")
        mag = 0.0 if mag is None else mag
        area = system.area_m2
        self.star_e_s = b.zero_point_ph * 10 ** (-0.4 * mag) * area * cfg.throughput
        pix_arcsec = self.wavelength_nm * 1e-9 / system.grid.diameter / ARCSEC / cfg.pixels_per_lod
        sky_mag = cfg.sky_mag_arcsec2 if cfg.sky_mag_arcsec2 is not None else b.sky_mag_arcsec2
        self.sky_e_s = (b.zero_point_ph * 10 ** (-0.4 * sky_mag) * area * cfg.throughput
                        * self.imager.lyot_fraction * pix_arcsec**2) if cfg.sky_background else 0.0
        self.dark_e_s = (cfg.dark_current_e_s * (pix_arcsec / NIRC2_PIXEL_ARCSEC) ** 2
                         if cfg.dark_current else 0.0)
        self.read_noise_px = (cfg.read_noise_e * pix_arcsec / NIRC2_PIXEL_ARCSEC
                              if cfg.read_noise else 0.0)
        self._e_scale = self.star_e_s * self.imager.peak  # contrast units -> e-/s per pixel
        self.detector = Detector(self.imager.shape, self.rng, photon_noise=cfg.photon_noise,
                                 background_e_s=self.sky_e_s + self.dark_e_s,
                                 read_noise_e=self.read_noise_px)

    # -- the runner's hooks --------------------------------------------------------------
    def loop_hooks(self) -> dict[str, Any]:
        """Keyword arguments for ``ClosedLoop``: ``{"opd_every": k, "opd_sink": add_frame}``.

        Empty when the camera is disabled, so the loop computes no residual maps.
        """
        if not self.enabled:
            return {}
        return {"opd_every": self.every_frames, "opd_sink": self.add_frame}

    def reset(self) -> None:
        """Forget every image taken so far (call after the loop's settling phase)."""
        if not self.enabled:
            return
        from .camera import Detector

        for e in self.exposures:
            e.n_images, e.strehl, e.image, e.noise, e.contrast = 0, math.nan, None, None, None
        self._buffer: list[tuple[int, int, int, np.ndarray]] = []
        self._last = -1
        self._coadd: tuple[int, int] | None = None
        self._coadd_n = 0
        self._exp_sum: dict[int, np.ndarray] = {}
        self._exp_coadds: dict[int, int] = {}
        self._strehl: dict[int, list[float]] = {}
        self._broken: set[int] = set()
        self.detector = Detector(self.imager.shape, self.rng,
                                 photon_noise=self.cfg.photon_noise,
                                 background_e_s=self.sky_e_s + self.dark_e_s,
                                 read_noise_e=self.read_noise_px)
        self._new = []
        self._qs_t: float | None = None  # sky time [s] the quasi-static map is at

    def add_frame(self, frame: int, opd_nm: np.ndarray) -> None:
        """The loop's ``opd_sink``: residual OPD [nm] on the grid points at ``frame``."""
        if not self.enabled:
            return
        if frame <= self._last:  # the loop restarted its frame count (settling): start over
            self.reset()
        self._last = frame
        e = int(np.searchsorted(self._starts, frame, side="right")) - 1
        if e < 0:
            return
        exp = self.exposures[e]
        if not exp.kept or frame >= exp.stop:
            return
        coadd = (frame - exp.start) // self.frames_per_coadd
        opd = np.asarray(opd_nm, np.float32)
        self._buffer.append((frame, e, coadd, opd))
        if len(self._buffer) >= BATCH:
            self._flush()

    def pop_images(self) -> list[tuple[int, np.ndarray, dict[str, Any]]]:
        """Exposures finished since the last call: ``(frame, image, info)`` for playback.

        ``frame`` is the exposure's last frame, ``image`` a 2-D float32 array in contrast
        units (off-axis PSF peak = 1), ``info`` the exposure summary plus its contrast at
        3 lambda/D and Strehl.
        """
        if not self.enabled:
            return []
        self._flush()
        out = []
        for e in self._new:
            info = e.summary()
            info["contrast_3lod"] = _num(np.interp(3.0, self.rings.separations_lod, e.contrast))
            out.append((e.stop - 1, e.image, info))
        self._new = []
        return out

    def results(self) -> ScienceResults | None:
        """Everything measured (None when disabled). Unfinished exposures become dropped."""
        if not self.enabled:
            return None
        self._flush()
        self._close_coadd()
        for e in self.exposures:
            if e.kept and e.image is None:
                e.kept, e.reason = False, "incomplete (the dataset ended or stopped)"
        cfg = self.cfg
        return ScienceResults(
            band=cfg.band, wavelength_nm=self.wavelength_nm, px_per_lod=cfg.pixels_per_lod,
            fwhm_lod=self.fwhm_lod, separations_lod=self.rings.separations_lod.copy(),
            threshold=self.threshold, n_apertures=self.rings.n_apertures,
            psf_flux=self.psf_flux, every_frames=self.every_frames,
            frames_per_coadd=self.frames_per_coadd, coadds=self.coadds,
            unresolved_factor=self.unresolved_factor,
            segment_labels=[s[3] for s in self.segments], exposures=self.exposures,
            settings={"lyot_outer": self.lyot_outer, "lyot_inner": self.lyot_inner,
                      "star_e_s": self.star_e_s, "sky_e_s_per_pixel": self.sky_e_s,
                      "dark_e_s_per_pixel": self.dark_e_s,
                      "read_noise_e_per_pixel": self.read_noise_px,
                      "ncpa_rms_nm": cfg.ncpa_rms_nm, "ncpa_astig_nm": cfg.ncpa_astig_nm,
                      "ncpa_seen_rms_nm": float(np.sqrt(np.mean(self.ncpa_nm**2))),
                      "ncpa_corrected_rms_nm": self.ncpa_corrected_rms_nm,
                      "quasi_static_rms_nm": cfg.quasi_static_rms_nm,
                      "quasi_static_tau_s": cfg.quasi_static_tau_s,
                      "pupil_samples": self.pupil.n, "method": self.imager.method,
                      "adi": cfg.adi.model_dump() if cfg.adi.enabled else None},
            adi_cfg=cfg.adi if cfg.adi.enabled else None,
            offaxis_psf=self.imager.offaxis_psf, rings=self.rings, sigma=cfg.sigma,
        )

    # -- internals ---------------------------------------------------------------------------
    def _images_in_coadd(self, exp: Exposure, coadd: int) -> int:
        k = self.every_frames
        a = exp.start + coadd * self.frames_per_coadd
        b = a + self.frames_per_coadd
        return -(-b // k) - (-(-a // k))

    def _flush(self) -> None:
        if not self._buffer:
            return
        opd = self.pupil.opd(np.stack([b[3] for b in self._buffer])) + self.ncpa_nm
        if self.quasi_static is not None:
            self._add_quasi_static(opd)
        imgs, strehl = self.imager.coronagraphic_and_strehl(opd)
        for (_, e, coadd, _), img, s in zip(self._buffer, imgs, strehl, strict=True):
            if self._coadd != (e, coadd):
                self._close_coadd()
                self._coadd, self._coadd_n = (e, coadd), 0
            exp = self.exposures[e]
            n_exp = self._images_in_coadd(exp, coadd)
            dt = self.t_coadd / n_exp
            self.detector.integrate(img * np.float32(self._e_scale * self.unresolved_factor), dt)
            self._coadd_n += 1
            exp.n_images += 1
            self._strehl.setdefault(e, []).append(float(s))
            if self._coadd_n == n_exp:
                self._close_coadd()
        self._buffer = []

    def _add_quasi_static(self, opd: np.ndarray) -> None:
        """Add the quasi-static map, advanced at the start of each coadd (tau >> a coadd)
        to the coadd's time on the sky clock (``sky_interval_s``)."""
        qs = self.quasi_static
        current = None
        last_key = None
        for i, (_frame, e, coadd, _) in enumerate(self._buffer):
            if (e, coadd) != last_key or current is None:
                start = self.exposures[e].sky_start_s + coadd * self.t_coadd
                if self._qs_t is not None and start > self._qs_t:
                    qs.advance(start - self._qs_t)
                if self._qs_t is None or start > self._qs_t:
                    self._qs_t = start
                current = qs.opd().astype(np.float32)
                last_key = (e, coadd)
            opd[i] += current

    def _close_coadd(self) -> None:
        """Read out the current coadd (complete) or discard it (incomplete)."""
        if self._coadd is None:
            return
        e, coadd = self._coadd
        exp = self.exposures[e]
        img = self.detector.read_out()
        self._coadd = None
        if self._coadd_n != self._images_in_coadd(exp, coadd):
            self._broken.add(e)
            return
        self._exp_sum[e] = self._exp_sum.get(e, 0.0) + img
        self._exp_coadds[e] = self._exp_coadds.get(e, 0) + 1
        if self._exp_coadds[e] == self.coadds and e not in self._broken:
            self._finish(exp)

    def _finish(self, exp: Exposure) -> None:
        total = self._e_scale * self.t_coadd * self.coadds
        image = (self._exp_sum.pop(exp.index) / total).astype(np.float32)
        noise, _ = self.rings.noise(image)
        exp.image = image
        exp.noise = noise / self.psf_flux
        exp.contrast = self.threshold * exp.noise
        exp.strehl = float(np.mean(self._strehl.pop(exp.index))) * self.unresolved_factor
        self._new.append(exp)


def lyot_sizes(cfg: Any, system: Any) -> tuple[float, float]:
    """(outer, inner) Lyot-stop diameters in units of D from the config or the defaults.

    Circular pupil: outer 0.90 D; Keck segments: 0.95 x the inscribed circle of the
    hexagonal pattern (0.95 x 9.50 m = 9.02 m on the 10 m grid). Inner: the pupil's
    central obscuration + 0.06 D (0.30 D for Keck's 0.24).
    """
    D = system.cfg.diameter_m
    if cfg.lyot_outer is not None:
        outer = cfg.lyot_outer
    elif system.cfg.pupil == "keck_segmented":
        from .optics import keck_inscribed_diameter

        outer = LYOT_OUTER_SEGMENTED * keck_inscribed_diameter(D / 10.95) / D
    else:
        outer = LYOT_OUTER_CIRCULAR
    inner = cfg.lyot_inner if cfg.lyot_inner is not None else \
        system.cfg.obscuration + LYOT_INNER_MARGIN
    if inner >= outer:
        raise ValueError(f"science.lyot_inner ({inner:g}) must be below lyot_outer ({outer:g})")
    return outer, inner


def exposure_problems(plan: Any) -> list[tuple[tuple[Any, ...], str, Any]]:
    """Plan checks before simulating: (location, problem, value) like ``PlanProblems``.

    With the camera enabled: every compared segment (and its reference) must hold at least
    one kept exposure, and ``every_frames`` must not exceed one coadd.
    """
    sci = plan.science
    if not sci.enabled:
        return []
    rate = plan.system.frame_rate_hz
    per_coadd = max(1, round(sci.exposure_s * rate))
    out: list[tuple[tuple[Any, ...], str, Any]] = []
    if sci.every_frames is not None and sci.every_frames > per_coadd:
        out.append((("science", "every_frames"),
                    f"longer than one coadd ({per_coadd} frames at {rate:g} Hz)",
                    sci.every_frames))
    length_s = per_coadd * sci.coadds / rate
    if sci.sky_interval_s is not None and sci.sky_interval_s < length_s - 1e-9:
        out.append((("science", "sky_interval_s"),
                    f"shorter than one exposure ({sci.coadds} x {per_coadd} frames at "
                    f"{rate:g} Hz = {length_s:g} s); allowed: at least that, or null for "
                    "the loop's own clock", sci.sky_interval_s))
    if sci.adi.enabled and not plan.target.has_pointing():
        out.append((("science", "adi", "enabled"),
                    "needs the target's pointing; allowed: target.dec_deg with ra_deg "
                    "and night_start_utc, or with hour_angle_start_h, or "
                    "science.adi.enabled: false", True))
    for i, ds in enumerate(plan.datasets):
        segs = [(a, b, s.drop_frames, s.label or s.controller)
                for (a, b), s in zip(ds.segment_bounds(rate), ds.schedule, strict=True)]
        exps = plan_exposures(segs, per_coadd, sci.coadds, sci.align)
        used = {j for pair in ds.comparisons() for j in pair}
        for j in sorted(used):
            if not any(e.kept and e.segment == j for e in exps):
                out.append((("datasets", i, "schedule", j),
                            f"holds no complete science exposure of "
                            f"{per_coadd * sci.coadds} frames "
                            f"({sci.coadds} x {sci.exposure_s:g} s) after its dropped frames",
                            segs[j][1] - segs[j][0]))
            elif sci.adi.enabled and sum(e.kept and e.segment == j for e in exps) < 2:
                out.append((("datasets", i, "schedule", j),
                            "holds fewer than 2 complete science exposures, too few for "
                            "science.adi", segs[j][1] - segs[j][0]))
    return out


__all__ = [
    "Exposure",
    "dataset_exposures",
    "ScienceResults",
    "ScienceSession",
    "default_every_frames",
    "exposure_problems",
    "lyot_sizes",
    "place_on_sky",
    "plan_exposures",
    "sky_starts",
]
