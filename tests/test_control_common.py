"""One contract, every controller (scikit-learn's common checks, aoctl's controllers).

Each controller is driven through a synthetic loop history (no simulator): an AR(2)
disturbance per mode, measured through the 1.7-frame delay, with the integrator closing the
loop. The checks: shapes of ``step``, bumpless ``start``, the not-started / not-fitted
errors, the ``settings()`` keys, and that the predictors read exactly the POL window the
docs promise (w(t) = y(t) + c(t - lag), oldest first), which is what makes them causal.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from aoctl.control.base import LoopHistory
from aoctl.control.config import EOFConfig, IntegratorConfig, RLMMSEConfig
from aoctl.control.eof import EOFController, fit_eof
from aoctl.control.integrator import LeakyIntegrator
from aoctl.control.pol import pol_from_series
from aoctl.control.predictive import NotFittedError
from aoctl.control.rlmmse import RecursiveLMMSE, RLMMSEController

N_MAX, M = 12, 8  # DM modes, controlled modes
DELAY = (2, 0.8, 0.2)


def make(kind: str, **kw):
    g = np.full(M, 0.4)
    if kind == "integrator":
        return LeakyIntegrator(IntegratorConfig(modes=M, **kw), g, N_MAX)
    if kind == "eof":
        cfg = EOFConfig(modes=M, order=3, lag=2, train="last_frames", train_frames=500, **kw)
        return EOFController(cfg, np.full(M, 0.3), g, N_MAX, train_frames=500)
    cfg = RLMMSEConfig(modes=M, order=3, lag=2, warmup_frames=0, block=16, alpha=1.0, **kw)
    return RLMMSEController(cfg, np.full(M, 0.3), g, N_MAX)


KINDS = ["integrator", "eof", "rlmmse"]


def drive(history: LoopHistory, ctrl, disturbance: np.ndarray, commands: list | None = None):
    """Close the loop on ``disturbance`` (T x N_MAX); returns the commands (T x N_MAX)."""
    n0, w0, w1 = DELAY
    out = []
    for d in disturbance:
        c_new, c_old = history.commands.get(n0), history.commands.get(n0 + 1)
        e = d - w0 * c_new - w1 * c_old
        y = np.zeros(N_MAX)
        y[:M] = e[:M]
        history.measurements.push(y)
        c = ctrl.step(y[:M])
        history.commands.push(c)
        out.append(np.array(c))
    return np.array(out)


def ar2(T: int, rng: np.random.Generator) -> np.ndarray:
    x = np.zeros((T, N_MAX))
    e = rng.standard_normal((T, N_MAX)) * 10
    for t in range(2, T):
        x[t] = 1.8 * x[t - 1] - 0.85 * x[t - 2] + e[t]
    return x


@pytest.fixture
def history(rng):
    """600 frames of integrator-controlled loop history."""
    h = LoopHistory(N_MAX, 2000, DELAY)
    integ = make("integrator")
    integ.start(h)
    drive(h, integ, ar2(600, rng))
    return h


@pytest.mark.parametrize("kind", KINDS)
def test_step_returns_full_command_vector(kind, history, rng):
    ctrl = make(kind)
    ctrl.start(history)
    cmds = drive(history, ctrl, ar2(40, rng))
    assert cmds.shape == (40, N_MAX)
    assert np.all(np.isfinite(cmds))
    assert ctrl.n_modes == M and isinstance(ctrl.name, str)


@pytest.mark.parametrize("kind", KINDS)
def test_start_is_bumpless(kind, history):
    ctrl = make(kind)
    ctrl.start(history)
    assert np.array_equal(ctrl.command_, history.latest)
    assert not np.shares_memory(ctrl.command_, history.commands._buf)
    # a zero residual after the switch: the command moves by at most the leak / prediction
    y = np.zeros(N_MAX)
    history.measurements.push(y)
    before = history.latest.copy()
    c = ctrl.step(y[:M])
    step = np.linalg.norm(c - before)
    recent = np.linalg.norm(np.diff(history.commands.window(50), axis=0), axis=1).max()
    assert step < 3 * recent + 0.02 * np.linalg.norm(before)


@pytest.mark.parametrize("kind", KINDS)
def test_step_before_start_raises(kind):
    with pytest.raises(RuntimeError, match="before start"):
        make(kind).step(np.zeros(M))


@pytest.mark.parametrize("kind", ["eof", "rlmmse"])
def test_predict_before_fit_raises_not_fitted(kind):
    ctrl = make(kind)
    with pytest.raises(NotFittedError, match="not fitted"):
        ctrl.predict(np.zeros(3 * M))


@pytest.mark.parametrize("kind", KINDS)
def test_settings_keys(kind):
    s = make(kind).settings()
    assert {"controller", "gain", "leak", "lo_gain", "ho_gain", "cof_lod", "modes"} <= set(s)
    assert s["controller"] == kind
    if kind != "integrator":
        assert {"m", "order", "lag", "alpha", "law", "apply", "train"} <= set(s)
    json.dumps(s)


@pytest.mark.parametrize("kind", ["eof", "rlmmse"])
def test_bad_gain_shape_is_refused(kind):
    cfg = make(kind).cfg
    cls = EOFController if kind == "eof" else RLMMSEController
    with pytest.raises(ValueError, match="modal_gains"):
        cls(cfg, np.ones(M + 1), np.ones(M), N_MAX)


def _logged(history: LoopHistory, T: int):
    """The last T rows of y and c as the loop pushed them (aligned: c[t] from y[t])."""
    return history.measurements.window(T)[:, :M].copy(), history.commands.window(T)[:, :M].copy()


def test_eof_trains_on_the_documented_pol_series(history):
    ctrl = make("eof")
    y, c = _logged(history, 600)
    ctrl.start(history)
    W = pol_from_series(y, c, 2)[-500:]
    # the loop history is float32 (7 significant digits), the reference float64
    assert np.allclose(ctrl.filter_, fit_eof(W, 3, 2, ctrl.cfg.alpha), rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("kind", ["eof", "rlmmse"])
def test_prediction_uses_only_the_past_pol_window(kind, history, rng):
    """v(t) = F [w(t-2), w(t-1), w(t)] with w from pushed data only (no future, no off-by-one)."""
    ctrl = make(kind, m=1.0)  # pure predictor: the command is the prediction
    ctrl.start(history)
    cmds = drive(history, ctrl, ar2(64, rng))  # RLMMSE: 4 block updates, filter fixed after
    F = ctrl.filter_.copy()
    c_prev = cmds[-1]
    y = np.zeros(N_MAX)
    y[:M] = rng.standard_normal(M)
    history.measurements.push(y)
    c = ctrl.step(y[:M]).copy()
    ys, cs = _logged(history, 10)  # cs lags ys by one row inside the step
    w = np.array([ys[-1 - k] + history.commands.get(2 + k)[:M] for k in range(3)])[::-1]
    assert np.allclose(c[:M], F @ w.ravel(), rtol=1e-5, atol=1e-4 * np.abs(c_prev).max())


def test_rlmmse_in_the_loop_equals_the_estimator_on_explicit_pairs(history, rng):
    """The pairs the controller feeds are (h(t - lag), w(t)): the documented alignment."""
    ctrl = make("rlmmse", apply=False)
    y0, c0 = _logged(history, 600)
    ctrl.start(history)
    drive(history, ctrl, ar2(160, rng))
    y, c = _logged(history, 760)
    W = pol_from_series(y, c, 2)
    est = RecursiveLMMSE(3 * M, M, alpha=1.0, forgetting=ctrl.cfg.forgetting)
    pairs = [(W[t - 2 - 2 : t - 2 + 1].ravel(), W[t]) for t in range(600, 760)]
    H = np.array([p[0] for p in pairs])
    T = np.array([p[1] for p in pairs])
    for i in range(0, 160, 16):
        est.update(H[i : i + 16], T[i : i + 16])
    # the loop history is float32 (7 significant digits), the reference float64
    assert np.allclose(ctrl.filter_, est.filter, rtol=1e-4, atol=1e-6)
