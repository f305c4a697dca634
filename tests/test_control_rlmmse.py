"""RLMMSE: the block recursion against the batch solution, forgetting, and long-run safety."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from aoctl.control.eof import fit_eof, normal_equations
from aoctl.control.rlmmse import RecursiveLMMSE


def series(T, m, rng, poles=(0.95, 0.6)):
    """AR(2) per mode with a mild mixing (fast: lfilter)."""
    a = np.poly(poles)
    x = lfilter([1.0], a, rng.standard_normal((T, m)), axis=0)
    return x @ (np.eye(m) + 0.3 * rng.standard_normal((m, m)))


def pairs(W, n, dt):
    T = W.shape[0]
    idx = np.arange(n - 1 + dt, T)
    H = np.stack([W[idx - dt - n + 1 + a] for a in range(n)], axis=1).reshape(len(idx), -1)
    return H, W[idx]


def run(est, H, Tt, block):
    for i in range(0, len(H), block):
        est.update(H[i : i + block], Tt[i : i + block])
    return est


def exact(H, Tt, lam, alpha):
    w = lam ** np.arange(len(H) - 1, -1, -1, dtype=float)
    C = (H.T * w) @ H + alpha * lam ** len(H) * np.eye(H.shape[1])
    return np.linalg.solve(C, (H.T * w) @ Tt).T


@pytest.mark.parametrize("block", [1, 7, 64])
def test_converges_to_the_batch_solution_on_the_same_data(block, rng):
    W = series(3000 if block > 1 else 800, 4, rng)
    n, dt, alpha = 3, 2, 2.0
    H, Tt = pairs(W, n, dt)
    est = run(RecursiveLMMSE(n * 4, 4, alpha, 1.0), H, Tt, block)
    F_batch = fit_eof(W, n, dt, alpha)  # Eq. EOF = Eq. batch_LMMSE with C_hh = D D^T + alpha
    assert np.allclose(est.filter, F_batch, rtol=1e-8, atol=1e-10)


def test_batch_start_then_recursion_equals_all_recursive(rng):
    W = series(2000, 3, rng)
    n, dt = 2, 1
    H, Tt = pairs(W, n, dt)
    a = run(RecursiveLMMSE(6, 3, 1.0, 1.0), H, Tt, 32)
    b = RecursiveLMMSE(6, 3, 1.0, 1.0)
    split = 1000
    G, Q = normal_equations(W[: split + n - 1 + dt], n, dt)
    b.init_batch(G, Q, split)
    run(b, H[split:], Tt[split:], 32)
    assert np.allclose(a.filter, b.filter, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("block", [1, 50])
def test_forgetting_equals_the_exponentially_weighted_solution(block, rng):
    T = 2000 if block > 1 else 500
    W = np.vstack([series(T, 3, rng), series(T, 3, rng, poles=(0.5, -0.3))])
    H, Tt = pairs(W, 2, 2)
    lam = 0.998
    est = run(RecursiveLMMSE(6, 3, 1.0, lam, refresh_frames=10**9), H, Tt, block)
    assert np.allclose(est.filter, exact(H, Tt, lam, 1.0), rtol=1e-8, atol=1e-10)


def test_tracks_a_change_of_turbulence(rng):
    """After a change of statistics the forgetting filter follows; lambda = 1 averages both."""
    W1, W2 = series(6000, 2, rng, (0.9, 0.5)), series(6000, 2, rng, (0.2, -0.5))
    H, Tt = pairs(np.vstack([W1, W2]), 2, 1)
    fast = run(RecursiveLMMSE(4, 2, 1.0, 0.998), H, Tt, 50)
    slow = run(RecursiveLMMSE(4, 2, 1.0, 1.0), H, Tt, 50)
    F2 = fit_eof(W2, 2, 1, 1.0)
    assert np.abs(fast.filter - F2).max() < 0.5 * np.abs(slow.filter - F2).max()


def test_a_lost_positive_definiteness_is_repaired(rng):
    W = series(3000, 3, rng)
    H, Tt = pairs(W, 2, 2)
    est = run(RecursiveLMMSE(6, 3, 1.0, 1.0), H[:1500], Tt[:1500], 50)
    est.P[:] = -np.eye(6)  # as if rounding had destroyed it
    run(est, H[1500:], Tt[1500:], 50)
    assert est.repairs >= 1
    assert np.allclose(est.filter, exact(H, Tt, 1.0, 1.0), rtol=1e-8, atol=1e-10)


def _long_run(n_frames, rng):
    m, n, dt, lam, alpha = 3, 2, 2, 0.999, 1e-6
    chunks = []
    for k in range(n_frames // 100000):  # statistics change every 10^5 frames
        chunks.append(series(100000, m, rng, poles=(0.9 - 0.3 * (k % 3), 0.4)))
    W = np.vstack(chunks)
    H, Tt = pairs(W, n, dt)
    est = RecursiveLMMSE(n * m, m, alpha, lam, refresh_frames=50000)
    for i in range(0, len(H), 100):
        est.update(H[i : i + 100], Tt[i : i + 100])
    tail = 30000  # lam^30000 ~ 1e-13: older frames no longer matter
    F_ref = exact(H[-tail:], Tt[-tail:], lam, 0.0)
    P = est.full_P()
    return est, F_ref, P


@pytest.mark.parametrize("n_frames", [200_000, pytest.param(1_000_000, marks=pytest.mark.slow)])
def test_stable_over_long_runs(n_frames, rng):
    """10^6 frames (10^4 block updates, lambda = 0.999, changing statistics): no drift."""
    est, F_ref, P = _long_run(n_frames, rng)
    assert est.frames == n_frames - 3
    assert np.allclose(P, P.T)
    assert np.linalg.eigvalsh(P).min() > 0
    assert np.abs(est.filter - F_ref).max() < 1e-6 * np.abs(F_ref).max()
    assert est.refreshes >= n_frames // 50000 - 1


def test_alpha_must_be_positive():
    with pytest.raises(ValueError, match="alpha"):
        RecursiveLMMSE(4, 2, 0.0)


def test_persistence_prior_matches_the_batch_filter(rng):
    from aoctl.control.eof import persistence_prior

    W = series(1500, 3, rng)
    H, Tt = pairs(W, 2, 2)
    est = RecursiveLMMSE(6, 3, 50.0, 1.0, prior=persistence_prior(2, 3))
    assert np.allclose(est.filter, persistence_prior(2, 3).T)  # before any data: w_hat = w(t)
    run(est, H, Tt, 32)
    assert np.allclose(est.filter, fit_eof(W, 2, 2, 50.0, prior="persistence"),
                       rtol=1e-8, atol=1e-10)
