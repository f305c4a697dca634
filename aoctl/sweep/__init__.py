"""Sweeps: one plan run over a grid of overrides, locally, in-process or as SLURM arrays.

``define_sweep`` expands Hydra sweep overrides (``a=1,2``, ``choice()``, ``range()``,
``glob()``) into points and validates every one; ``run_sweep`` runs (or resumes) them
through submitit, each as an ordinary run folder inside one sweep folder; ``summarise``
writes the table of every point's ratios and its figures. See docs/sweeps.md.
"""

from aoctl.sweep.definition import SweepDefinition, SweepPoint, define_sweep, point_seed
from aoctl.sweep.execute import EXECUTORS, ExecutorSettings, SweepResult, run_sweep
from aoctl.sweep.expand import Axis, Expansion, expand
from aoctl.sweep.state import SweepError, load_sweep, resolve_run
from aoctl.sweep.summary import check_sort, render_terminal, summarise

__all__ = [
    "EXECUTORS",
    "Axis",
    "ExecutorSettings",
    "Expansion",
    "SweepDefinition",
    "SweepError",
    "SweepPoint",
    "SweepResult",
    "check_sort",
    "define_sweep",
    "expand",
    "load_sweep",
    "point_seed",
    "render_terminal",
    "resolve_run",
    "run_sweep",
    "summarise",
]
