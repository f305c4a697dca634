"""The science camera: vortex coronagraph imaging, exposures, contrast metrics, intervals.

One session per dataset (``ScienceSession``) takes the loop's residual OPD maps, forms
NIRC2-like exposures aligned to the schedule and measures Strehl and Student-t corrected
contrast curves; ``contrast_rows`` adds the contrast columns to the ratio table and
``ratio_intervals`` the bootstrap intervals of the RMS ratios; figures are in
``aoctl.science.figures`` (imports matplotlib). Model: docs/science.md.
"""

from .bootstrap import block_length, ratio_intervals
from .camera import Detector, VortexImager
from .contrast import ApertureRings, halo_anisotropy, student_t_threshold
from .optics import KernelVortex, MultiScaleVortex
from .ratios import contrast_rows, gain_curve
from .session import Exposure, ScienceResults, ScienceSession, exposure_problems, plan_exposures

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
