"""Run and sweep folders: unique, timestamped, and never outside the folder they are made in."""

from __future__ import annotations

import datetime as dt
from pathlib import Path


def unique_folder(parent: Path, name: str, error: type[Exception]) -> Path:
    """Create ``parent/<UTC time>-<name>`` (``-1``, ``-2``, ... if taken) and return it.

    ``name`` comes from validated plan names; the check that the folder sits directly in
    ``parent`` is the last guard against a name escaping it (raises ``error``).
    """
    parent.mkdir(parents=True, exist_ok=True)
    base = f"{dt.datetime.now(dt.UTC).strftime('%Y%m%dT%H%M%SZ')}-{name}"
    for k in range(1000):
        path = parent / (base if k == 0 else f"{base}-{k}")
        try:
            path.mkdir()
        except FileExistsError:
            continue
        if path.resolve().parent != parent.resolve():  # pragma: no cover - names are checked
            raise error(f"folder {path} would leave {parent}")
        return path
    raise error(f"could not make a unique folder under {parent}")  # pragma: no cover
