"""Bytes a write may add to a run's ``recording.rrd`` (the free-space guard's figure).

Without rerun imported, so that the guard of a recorder opened on a worker thread
(``background.BackgroundRecorder``) can ask before the SDK is loaded.
"""

from __future__ import annotations

import numpy as np

from aoctl.sim.telemetry import TelemetryBlock


def rrd_space_needed(block: TelemetryBlock | None = None,
                     exposures: np.ndarray | None = None) -> int:
    """Bytes the next write may add to the file: its arrays uncompressed, twice, + 64 KiB.

    Each scalar is sent with two time indexes (24 bytes a sample); rerun's encoding
    is smaller, so this bounds it from above.
    """
    need = 64 << 10
    if block is not None:
        need += 24 * block.n * (len(block.series) + 1)
        need += 2 * sum(np.asarray(getattr(block, f)).nbytes
                        for f in ("dm_maps", "residual_maps", "optical_gains"))
    if exposures is not None:
        need += 2 * np.asarray(exposures, np.float32).nbytes
    return need
