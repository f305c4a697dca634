"""``aoctl.sim.lfilter`` against ``scipy.signal.lfilter`` / ``lfiltic``: the same bits.

The module runs scipy's own compiled filter loaded without the scipy.signal package, so
the comparison is exact equality (``tobytes``), not a tolerance: any difference means it
ran another routine. The cases are the loop's (``loop._filter_groups``: closed-loop
orders 2-4 along axis 0 with initial state), the vibrations' (1-D AR(2) with ``lfiltic``
state) and the telemetry replay's (no state), in float64, float32 and complex.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from aoctl.sim import lfilter as own
from aoctl.sim import loop, vibration


def test_the_compiled_filter_is_loaded_without_scipy_signal():
    assert own._linear_filter() is not None  # else every call would fall back to scipy


@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.complex128])
@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_lfilter_gives_scipy_signal_bits(dtype, order):
    rng = np.random.default_rng(order)
    a = np.r_[1.0, 0.3 * rng.standard_normal(order)]
    b = np.r_[rng.uniform(0.2, 0.6), np.zeros(order)]
    x = rng.standard_normal((777, 13)).astype(dtype)
    zi = rng.standard_normal((order, 13)).astype(dtype)
    for args, kw in [((b, a, x), {"axis": 0, "zi": zi}), ((b, a, x), {"axis": 0}),
                     ((list(b), list(a), x[:, 3]), {}), ((b, 2 * a, x.T), {"axis": -1})]:
        ours, ref = own.lfilter(*args, **kw), scipy.signal.lfilter(*args, **kw)
        for o, r in zip(ours if "zi" in kw else [ours], ref if "zi" in kw else [ref],
                        strict=True):
            assert o.dtype == r.dtype and o.shape == r.shape
            assert o.tobytes() == r.tobytes()


def test_fir_filters_go_to_scipy_signal():
    x = np.random.default_rng(0).standard_normal(50)
    assert own.lfilter([0.5, 0.5], [1.0], x).tobytes() == \
        scipy.signal.lfilter([0.5, 0.5], [1.0], x).tobytes()


@pytest.mark.parametrize("y", [[0.7, -0.2], [0.7], [1, 2, 3]])
def test_lfiltic_gives_scipy_signal_bits(y):
    b, a = [0.37], [1.0, -1.6, 0.81]
    assert own.lfiltic(b, a, y).tobytes() == scipy.signal.lfiltic(b, a, y).tobytes()
    assert own.lfiltic([1.0, 0.5], [2.0, 0.4], y).tobytes() == \
        scipy.signal.lfiltic([1.0, 0.5], [2.0, 0.4], y).tobytes()


def test_the_loop_filter_is_the_same_with_scipy_signal(monkeypatch: pytest.MonkeyPatch):
    """``_filter_groups`` (the integrator's block path) as it runs, and with scipy's."""
    rng = np.random.default_rng(5)
    nm, n0 = 40, 1
    b = np.where(np.arange(nm) < 10, 0.5, 0.4)  # two gain groups
    acl = np.zeros((nm, n0 + 2))
    acl[:, 0], acl[:, 1] = 1.0, -0.99
    acl[:, n0] += b * 0.3
    acl[:, n0 + 1] += b * 0.7
    u = rng.standard_normal((1000, nm))
    past = rng.standard_normal((n0 + 1, nm))
    ours = loop._filter_groups(u, b, acl, past)
    monkeypatch.setattr(loop, "lfilter", scipy.signal.lfilter)
    assert ours.tobytes() == loop._filter_groups(u, b, acl, past).tobytes()


def test_the_vibrations_are_the_same_with_scipy_signal(monkeypatch: pytest.MonkeyPatch):
    from aoctl.sim.config import VibrationLine

    lines = [VibrationLine(frequency_hz=29.0, amplitude_mas=3.0),
             VibrationLine(frequency_hz=111.0, amplitude_mas=1.0, direction_deg=90.0)]
    xy = np.random.default_rng(1).standard_normal((20, 2))
    fun = np.random.default_rng(2).standard_normal((5, 20))

    def series() -> np.ndarray:
        vib = vibration.Vibrations(lines, xy, fun, 1000.0, np.random.default_rng(3))
        return np.concatenate([vib.next_block(T) for T in (500, 1, 733)], axis=1)

    ours = series()
    monkeypatch.setattr(vibration, "lfilter", scipy.signal.lfilter)
    monkeypatch.setattr(vibration, "lfiltic", scipy.signal.lfiltic)
    assert ours.tobytes() == series().tobytes()
