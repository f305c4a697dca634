"""Run and dataset status values shared by the recorders.

A file or dataset reads ``running`` from the moment it is opened; only ``close`` /
``end_dataset`` set one of ``END_STATUSES``. ``running`` found by a reader therefore
means the writer never finished (killed, or still writing).
"""

from __future__ import annotations

RUNNING = "running"
END_STATUSES = ("complete", "incomplete", "failed")


def check_status(status: str) -> str:
    """``status`` if it is one of ``END_STATUSES``, else a ``ValueError``."""
    if status not in END_STATUSES:
        raise ValueError(
            f"The 'status' parameter must be one of {END_STATUSES}. Got {status!r} instead."
        )
    return status
