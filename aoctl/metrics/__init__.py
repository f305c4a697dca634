"""RMS statistics and ratio tables of a run, its summary files, and run comparison."""

from aoctl.metrics.compare import CompareError, compare_runs
from aoctl.metrics.stats import dataset_table, ratio_rows, segment_stats
from aoctl.metrics.summary import build_summary, render_table, write_summary

__all__ = [
    "CompareError",
    "build_summary",
    "compare_runs",
    "dataset_table",
    "ratio_rows",
    "render_table",
    "segment_stats",
    "write_summary",
]
