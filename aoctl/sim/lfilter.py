"""``scipy.signal.lfilter`` and ``lfiltic`` without importing the scipy.signal package.

For ``len(a) > 1``, ``scipy.signal.lfilter(b, a, x, axis, zi)`` converts its arguments
with ``np.atleast_1d`` / ``np.asarray`` and makes one call of the compiled
``scipy.signal._sigtools._linear_filter`` (direct form II transposed, normalised by
``a[0]``; scipy 1.17 ``signal/_signaltools.py``). Importing it the usual way runs
``scipy/signal/__init__``, which imports scipy.stats, interpolate, optimize, ndimage and
integrate whole: ~0.5 s of a warm start, for a filter the loop runs from its first
settling frame (the integrator's block path, ``loop._filter_groups``). Here the same
extension module is loaded from scipy's own folder without its package, so the loop runs
the same compiled routine on the same arrays, hence the same bits
(``tests/test_lfilter.py`` checks them against ``scipy.signal.lfilter``). Where that
module cannot be loaded (another scipy layout) and for an FIR filter (``len(a) == 1``, a
Python path in scipy) ``scipy.signal.lfilter`` itself runs.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

_LINEAR_FILTER: list[Callable[..., Any] | None] = []  # loaded on first use


def _linear_filter() -> Callable[..., Any] | None:
    """scipy's compiled ``_linear_filter``, loaded from scipy/signal without its package."""
    if not _LINEAR_FILTER:
        _LINEAR_FILTER.append(_load())
    return _LINEAR_FILTER[0]


def _load() -> Callable[..., Any] | None:
    try:
        scipy_spec = importlib.util.find_spec("scipy")
        if scipy_spec is None or not scipy_spec.submodule_search_locations:
            return None
        folder = Path(next(iter(scipy_spec.submodule_search_locations)), "signal")
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            path = folder / f"_sigtools{suffix}"
            if path.is_file():
                spec = importlib.util.spec_from_file_location("_sigtools", path)
                if spec is None or spec.loader is None:
                    return None
                module = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(module)
                return module._linear_filter
    except (ImportError, OSError, AttributeError):
        pass
    return None


def lfilter(b: Any, a: Any, x: Any, axis: int = -1, zi: Any = None) -> Any:
    """``scipy.signal.lfilter(b, a, x, axis, zi)``: the same routine, the same result."""
    b, a, x = np.atleast_1d(b), np.atleast_1d(a), np.asarray(x)
    run = None if len(a) == 1 else _linear_filter()
    if run is None or b.ndim != 1 or a.ndim != 1 or not b.size:
        from scipy.signal import lfilter as scipy_lfilter

        return scipy_lfilter(b, a, x, axis=axis, zi=zi)
    if zi is None:
        return run(b, a, x, axis)
    return run(b, a, x, axis, np.asarray(zi))


def lfiltic(b: Any, a: Any, y: Any) -> np.ndarray:
    """``scipy.signal.lfiltic(b, a, y)`` (no past inputs, i.e. ``x = None``): the state
    ``zi`` that continues the output ``y = (y[-1], y[-2], ...)``; the same sums in the same
    order as scipy's."""
    a, b = np.atleast_1d(np.asarray(a)), np.atleast_1d(np.asarray(b))
    if a.ndim > 1 or b.ndim > 1:
        raise ValueError("Filter coefficients `a` and `b` must be 1-D.")
    N, M = a.shape[0] - 1, b.shape[0] - 1
    if N < 0:
        raise ValueError("There must be at least one `a` coefficient.")
    y = np.asarray(y)
    dtype = np.result_type(b, a, y)
    if dtype.kind in "biu":
        dtype = np.dtype(np.float64)
    x = np.zeros(M, dtype=dtype)
    y = y.astype(dtype)
    zi = np.zeros(max(M, N), dtype=dtype)
    if y.size < N:
        y = np.concatenate((y, np.zeros(N - y.size)))
    for m in range(M):
        zi[m] = np.sum(b[m + 1:] * x[:M - m], axis=0)
    for m in range(N):
        zi[m] -= np.sum(a[m + 1:] * y[:N - m], axis=0)
    if a[0] != 1.0:
        if a[0] == 0.0:
            raise ValueError("First `a` filter coefficient must be non-zero.")
        zi /= a[0]
    return zi
