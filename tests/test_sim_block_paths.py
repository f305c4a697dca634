"""The fast block paths of the realistic loop against their references.

* ``boiling.ar1_rows`` (one vector AR(1) step per frame) against scipy's lfilter per mode;
* ``coupled.iir_columns`` (chunked batched products) against lfilter per column, for the
  delays the loop uses (closed-loop orders 2-4), complex coefficients and block lengths
  that are not a multiple of the chunk;
* ``prefetch.BlockPrefetch``: the boiling field drawn one block ahead on a worker thread
  is the field drawn when asked, bit for bit, also when the block length changes;
* ``prefetch.share``: the atmosphere's layers and boiling shared with the worker, and the
  realistic loop with its worker (atmosphere shared, WFS noise drawn ahead, one BLAS
  thread) give the numbers of the same run without a worker, bit for bit, with block
  lengths that change, phases asked at changing frames and a loop stopped early.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter

from aoctl.plan import load_plan
from aoctl.sim.atmosphere import Atmosphere
from aoctl.sim.boiling import ScaleBoilingStream, ar1_rows
from aoctl.sim.config import AtmosphereConfig, BoilingConfig, Layer, WindWalkConfig
from aoctl.sim.coupled import SCAN_FRAMES, iir_columns
from aoctl.sim.grid import make_grid
from aoctl.sim.prefetch import share

ROOT = Path(__file__).resolve().parents[1]


def test_ar1_rows_matches_lfilter():
    """float32 recursion: within a few eps / (1 - alpha) of the float64 filter."""
    rng = np.random.default_rng(3)
    n, T = 200, 777
    alpha = np.exp(-1.0 / rng.uniform(5.0, 500.0, n))
    scale = rng.uniform(0.5, 2.0, n)
    x0 = rng.standard_normal(n)
    e = rng.standard_normal((T, n)).astype(np.float32)
    ref = np.stack([lfilter([s], [1.0, -a], e[:, i].astype(float), zi=[a * x0[i]])[0]
                    for i, (a, s) in enumerate(zip(alpha, scale, strict=True))], axis=1)
    out = ar1_rows(e.copy(), alpha.astype(np.float32), scale.astype(np.float32),
                   x0.astype(np.float32))
    bound = 8 * np.finfo(np.float32).eps / (1 - alpha.max()) * np.abs(ref).max()
    assert np.abs(out - ref).max() < bound


@pytest.mark.parametrize("N", [1, 2, 3])
@pytest.mark.parametrize("T", [1, SCAN_FRAMES, 1000])
def test_iir_columns_matches_lfilter(N, T):
    """Stable complex closed-loop filters 1 / acl_i(z) from given past outputs (rounding)."""
    rng = np.random.default_rng(N * 1000 + T)
    k = 40
    radius = 0.95 * np.sqrt(rng.uniform(0, 1, (k, N)))
    poles = radius * np.exp(2j * np.pi * rng.uniform(0, 1, (k, N)))
    acl = np.array([np.poly(p) for p in poles])  # (k, N + 1), acl[:, 0] == 1
    u = rng.standard_normal((T, k)) + 1j * rng.standard_normal((T, k))
    past = rng.standard_normal((N, k)) + 1j * rng.standard_normal((N, k))
    ref = np.empty_like(u)
    for i in range(k):
        zi = np.array([-np.sum(acl[i, m + 1:] * past[: N - m, i]) for m in range(N)])
        ref[:, i] = lfilter(np.r_[1.0, np.zeros(N)], acl[i], u[:, i], zi=zi)[0]
    out = iir_columns(u, acl, past)
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def _small_stream(prefetch: bool) -> ScaleBoilingStream:
    """The per-scale boiling field on a 14 x 14 grid with 30 random functionals."""
    g = (np.arange(14) - 6.5) * 0.5
    xy = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    fun = np.random.default_rng(0).standard_normal((30, xy.shape[0])).astype(np.float32)
    return ScaleBoilingStream(xy, 0.5, fun, 0.2, 20.0, 10.0, 1000.0,
                              np.random.default_rng(11), prefetch=prefetch)


def test_prefetched_boiling_is_the_same_field():
    """Same functionals and phases bit for bit, block lengths changing on the way."""
    runs = []
    for prefetch in (False, True):
        bs = _small_stream(prefetch)
        got = []
        for T in (500, 500, 123, 500, 64, 64, 500):
            v, ph, full = bs.next_block(T, np.array([0, T - 1]), every_frame=T == 64)
            got.append((v.copy(), ph[0], ph[T - 1], full))
        runs.append(got)
    for a, b in zip(*runs, strict=True):
        for x, y in zip(a, b, strict=True):
            assert (x is None and y is None) or np.array_equal(x, y)


def test_share_is_the_calls_in_order():
    """Every index once, results in index order, the worker's error re-raised."""
    assert share(7, lambda i: i * i) == [i * i for i in range(7)]
    assert share(4, lambda i: i + 1, order=[3, 1, 0, 2]) == [1, 2, 3, 4]
    assert share(0, lambda i: i) == []
    with pytest.raises(ValueError, match="permutation"):
        share(3, lambda i: i, order=[0, 0, 1])

    def bad(i):
        if i == 3:
            raise ValueError("three")
        return i

    with pytest.raises(ValueError, match="three"):
        share(6, bad)


def _small_atmosphere(worker: bool) -> Atmosphere:
    """Three layers with a wind walk that turns them every 0.2 s, boiling per scale."""
    grid = make_grid(4.0, 16, 1, 0.0, "circular")
    cfg = AtmosphereConfig(r0_m=0.12, L0_m=20.0, layers=[
        Layer(cn2_fraction=0.5, wind_speed_ms=7.0, wind_direction_deg=10.0),
        Layer(cn2_fraction=0.3, wind_speed_ms=15.0, wind_direction_deg=100.0),
        Layer(cn2_fraction=0.2, wind_speed_ms=25.0, wind_direction_deg=250.0)],
        boiling=BoilingConfig(frozen_fraction=0.4),
        wind_walk=WindWalkConfig(rms_10s_ms=2.0, direction_step_s=0.2, log_every=50))
    fun = np.random.default_rng(1).standard_normal((24, grid.n_points)).astype(np.float32)
    return Atmosphere(cfg, grid.xy, grid.pitch, fun, 1000.0, np.random.default_rng(4),
                      prefetch=worker)


def test_shared_atmosphere_is_the_same_sky():
    """Layers and boiling on two threads: functionals, phases, every-frame phase and the
    wind log bit for bit as on one thread, with changing block lengths and phase frames."""
    runs = []
    for worker in (False, True):
        atm = _small_atmosphere(worker)
        assert atm.uses_worker is worker
        got = []
        for T, every in ((300, False), (300, False), (177, False), (300, True), (64, False)):
            want = np.arange(T % 7, T, 37)
            blk, ph = atm.next_block(T, want, exact=want % 2 == 0, every_frame=every)
            got.append((blk.values, blk.phase, blk.wind_speed_ms, blk.wind_direction_deg,
                        [ph[int(f)] for f in want]))
        runs.append(got)
    for a, b in zip(*runs, strict=True):
        for x, y in zip(a[:4], b[:4], strict=True):
            assert (x is None and y is None) or np.array_equal(x, y)
        assert all(np.array_equal(x, y) for x, y in zip(a[4], b[4], strict=True))


def _realistic_loop(worker: bool):
    """The benchmark's loop (bench plan, realism=keck2021) with or without the worker."""
    from aoctl.control.config import IntegratorConfig
    from aoctl.control.integrator import LeakyIntegrator
    from aoctl.sim.loop import ClosedLoop, Recording
    from aoctl.sim.system import build_system

    plan = load_plan(ROOT / "experiments" / "bench-integrator.yaml", ["realism=keck2021"]).plan
    system = build_system(plan.system, plan.atmosphere.L0_m)
    rng = np.random.default_rng(5)
    atm = Atmosphere(plan.atmosphere, system.grid.xy, system.grid.pitch,
                     system.functionals.astype(np.float32), plan.system.frame_rate_hz, rng,
                     prefetch=worker)
    loop = ClosedLoop(system, atm, 6.1, rng, Recording(command_every=10, map_every=0))
    gains = system.modal_gains(300, 0.4, 1.0, 0.4, 5.0)
    ctrl = LeakyIntegrator(IntegratorConfig(gain=0.4, modes=300), gains, system.n_modes_max)
    return loop, ctrl


def test_realistic_loop_with_its_worker_is_the_same_run():
    """Settling (a short last block), blocks of 700 and a stop after 1750 frames: every
    series and command the same bit for bit with and without the worker thread."""
    from aoctl.sim.loop import Segment

    runs = []
    for worker in (False, True):
        loop, ctrl = _realistic_loop(worker)
        assert loop.atm.uses_worker is worker
        loop.settle(ctrl, 1300)
        asks = iter([False, False, False, True])
        blocks = list(loop.run([Segment(0, 5000, ctrl)], block_frames=700,
                               should_stop=lambda asks=asks: next(asks)))
        runs.append(blocks)
    assert len(runs[0]) == len(runs[1]) == 3
    for a, b in zip(*runs, strict=True):
        assert a.series.keys() == b.series.keys()
        for name in a.series:
            assert np.array_equal(a.series[name], b.series[name]), name
        assert np.array_equal(a.commands, b.commands)
        assert np.array_equal(a.wind_speed_ms, b.wind_speed_ms)


def test_one_blas_thread_holds_while_any_thread_is_inside(monkeypatch):
    """Overlapping uses from two threads: one BLAS thread from the first entry until the
    last one leaves, then the count from before (BLAS's thread count is one setting for the
    process). A stand-in controller records the settings (the tests run BLAS on one
    thread already, conftest.py)."""
    import threading

    from aoctl.sim import prefetch as pf

    class Controller:
        threads, calls = 2, []

        def limit(self, limits, user_api):
            before, Controller.threads = Controller.threads, limits
            Controller.calls.append(limits)

            class Limit:
                def restore_original_limits(self):
                    Controller.threads = before
                    Controller.calls.append(before)

            return Limit()

    pf.drain()  # no task of an earlier test still inside
    assert pf._BLAS_USERS == 0
    monkeypatch.setattr(pf, "_BLAS", Controller())
    entered, release = threading.Event(), threading.Event()

    def other() -> None:
        with pf.one_blas_thread():
            entered.set()
            release.wait(10)

    t = threading.Thread(target=other)
    with pf.one_blas_thread():
        assert Controller.threads == 1
        t.start()
        assert entered.wait(10)
        with pf.one_blas_thread():  # nested
            assert Controller.threads == 1
    assert Controller.threads == 1  # the other thread is still inside
    release.set()
    t.join(10)
    assert Controller.threads == 2
    assert Controller.calls == [1, 2]  # set once, put back once
