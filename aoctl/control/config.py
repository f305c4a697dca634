"""Validated settings of the controllers a schedule can switch between."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class IntegratorConfig(BaseModel):
    """Leaky integrator with Fourier-space modal gains (the paper's Eq. leaky_int).

    gain is g, leak is k; modes with spatial frequency below ``cof_lod`` (lambda/D) get
    ``lo_gain``, the others ``ho_gain``; ``modes`` is the number of controlled modes.
    """

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    kind: Literal["integrator"] = "integrator"
    gain: float = Field(0.4, ge=0.0, le=2.0, description="g")
    leak: float = Field(0.99, gt=0.0, le=1.0, description="k")
    lo_gain: float = Field(1.0, ge=0.0, le=2.0)
    ho_gain: float = Field(0.4, ge=0.0, le=2.0)
    cof_lod: float = Field(5.0, ge=0.0, le=50.0, description="cut-off frequency CoF in lambda/D")
    modes: int = Field(300, ge=1, le=10000)
