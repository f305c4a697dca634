"""The science camera: vortex coronagraph imaging, exposures, contrast metrics, intervals.

One session per dataset (``ScienceSession``) takes the loop's residual OPD maps, forms
NIRC2-like exposures aligned to the schedule and measures Strehl and Student-t corrected
contrast curves; ``contrast_rows`` adds the contrast columns to the ratio table and
``ratio_intervals`` the bootstrap intervals of the RMS ratios; figures are in
``aoctl.science.figures`` (imports matplotlib). Model: docs/science.md.
"""

from importlib import import_module
from typing import TYPE_CHECKING, Any

#: Public name -> the module that defines it. Imported on first use (PEP 562), so that
#: ``import aoctl.science`` (the runner's) loads neither scipy.stats (``ratios``, the
#: intervals after the run) nor the camera's optics when the plan has no science camera.
_WHERE = {
    "block_length": "bootstrap", "ratio_intervals": "bootstrap",
    "Detector": "camera", "VortexImager": "camera",
    "ApertureRings": "contrast", "halo_anisotropy": "contrast",
    "student_t_threshold": "contrast",
    "KernelVortex": "optics", "MultiScaleVortex": "optics",
    "contrast_rows": "ratios", "gain_curve": "ratios",
    "Exposure": "session", "ScienceResults": "session", "ScienceSession": "session",
    "exposure_problems": "session", "plan_exposures": "session",
}

if TYPE_CHECKING:
    from .bootstrap import block_length, ratio_intervals
    from .camera import Detector, VortexImager
    from .contrast import ApertureRings, halo_anisotropy, student_t_threshold
    from .optics import KernelVortex, MultiScaleVortex
    from .ratios import contrast_rows, gain_curve
    from .session import (
        Exposure,
        ScienceResults,
        ScienceSession,
        exposure_problems,
        plan_exposures,
    )


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f".{_WHERE[name]}", __name__), name)
    globals()[name] = value
    return value


__all__ = [
    "ApertureRings",
    "Detector",
    "Exposure",
    "KernelVortex",
    "MultiScaleVortex",
    "ScienceResults",
    "ScienceSession",
    "VortexImager",
    "block_length",
    "contrast_rows",
    "exposure_problems",
    "gain_curve",
    "halo_anisotropy",
    "plan_exposures",
    "ratio_intervals",
    "student_t_threshold",
]
