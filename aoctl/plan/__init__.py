"""The plan: a YAML night plan composed with config groups and validated (``load_plan``)."""

from aoctl.plan.errors import PlanError
from aoctl.plan.loader import LoadedPlan, conf_dir, load_plan, validate_plan
from aoctl.plan.schema import (
    CONTROLLER_CONFIGS,
    ControllerConfig,
    Dataset,
    Plan,
    RecordConfig,
    ScienceConfig,
    Segment,
)

__all__ = [
    "CONTROLLER_CONFIGS",
    "ControllerConfig",
    "Dataset",
    "LoadedPlan",
    "Plan",
    "PlanError",
    "RecordConfig",
    "ScienceConfig",
    "Segment",
    "conf_dir",
    "load_plan",
    "validate_plan",
]
