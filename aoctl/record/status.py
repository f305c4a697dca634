"""Run and dataset status values shared by the recorders.

A file or dataset reads ``running`` from the moment it is opened; only ``close`` /
``end_dataset`` set one of ``END_STATUSES``. ``running`` found by a reader therefore
means the writer never finished (killed, or still writing).
"""

from __future__ import annotations

RUNNING = "running"
END_STATUSES = ("complete", "incomplete", "failed")


def status_for_exit(exc_type: type[BaseException] | None) -> str:
    """The end status a recorder used as a context manager closes with."""
    if exc_type is None:
        return "complete"
    return "incomplete" if issubclass(exc_type, KeyboardInterrupt) else "failed"


class ClosesOnExit:
    """Context-manager lifecycle shared by the recorders: ``close`` with the exit's status.

    Subclasses define ``close(status)``.
    """

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(status_for_exit(exc_type))


def check_status(status: str) -> str:
    """``status`` if it is one of ``END_STATUSES``, else a ``ValueError``."""
    if status not in END_STATUSES:
        raise ValueError(
            f"The 'status' parameter must be one of {END_STATUSES}. Got {status!r} instead."
        )
    return status
