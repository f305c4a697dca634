"""EOF predictor: known answers (textbook Eq. EOF, least squares, batch LMMSE, frozen flow)."""

from __future__ import annotations

import numpy as np
import pytest

from aoctl.control.eof import (
    fit_eof,
    fit_eof_local,
    lagged_covariances,
    neighbourhoods,
    normal_equations,
    predict_series,
    symmetrise,
    textbook_eof,
)


@pytest.fixture(scope="module")
def small_atmosphere():
    """True KL coefficients [nm] of single-layer frozen flow (15 m/s) on a small DM, 8000 frames."""
    from aoctl.sim.atmosphere import Atmosphere
    from aoctl.sim.config import AtmosphereConfig, DMConfig, Layer, SystemConfig, WFSConfig
    from aoctl.sim.system import build_system

    sysm = build_system(SystemConfig(wfs=WFSConfig(pixels_across=20),
                                     dm=DMConfig(actuators_across=11)), 30.0)
    atm = Atmosphere(
        AtmosphereConfig(r0_m=0.16, L0_m=30, layers=[Layer(cn2_fraction=1, wind_speed_ms=15,
                                                            wind_direction_deg=30)]),
        sysm.grid.xy, sysm.grid.pitch, sysm.functionals.astype("float32"), 1000.0,
        np.random.default_rng(5),
    )
    ol, _ = atm.next_block(8000)
    nm = sysm.n_modes_max
    return ol.values[nm:].T.astype(float)


def ar_series(T, m, rng, coupled=True):
    """A stable vector AR(2) series (modes coupled through a random rotation)."""
    A1 = 1.6 * np.eye(m)
    A2 = -0.7 * np.eye(m)
    if coupled:
        Q = np.linalg.qr(rng.standard_normal((m, m)))[0]
        A1, A2 = Q @ A1 @ Q.T, Q @ A2 @ Q.T
    x = np.zeros((T, m))
    e = rng.standard_normal((T, m))
    for t in range(2, T):
        x[t] = A1 @ x[t - 1] + A2 @ x[t - 2] + e[t]
    return x


def hankel(W, n, dt):
    T, m = W.shape
    l = T - n - dt + 1
    D = np.vstack([W[a : a + l].T for a in range(n)])
    P = W[n - 1 + dt : n - 1 + dt + l].T
    return D, P


@pytest.mark.parametrize("method", ["gemm", "fft", "dft"])
@pytest.mark.parametrize(("T", "m", "n", "dt"), [(700, 4, 3, 2), (900, 5, 1, 2),
                                                  (1500, 3, 12, 1), (400, 2, 2, 4)])
def test_normal_equations_equal_the_hankel_products(method, T, m, n, dt, rng):
    W = rng.standard_normal((T, m)).cumsum(axis=0)
    G, Q = normal_equations(W, n, dt, method)
    D, P = hankel(W, n, dt)
    assert np.allclose(symmetrise(G), D @ D.T, rtol=1e-12, atol=1e-9 * np.abs(G).max())
    assert np.allclose(Q, D @ P.T, rtol=1e-12, atol=1e-9 * np.abs(Q).max())


def test_fft_and_gemm_lagged_covariances_agree(rng):
    W = rng.standard_normal((3000, 6))
    a = lagged_covariances(W, 2980, 21, "gemm")
    for method in ("fft", "dft", "auto"):
        b = lagged_covariances(W, 2980, 21, method)
        assert np.abs(a - b).max() < 1e-10 * np.abs(a).max(), method


def test_fast_eof_equals_textbook_formula(rng):
    W = ar_series(2000, 5, rng)
    F = fit_eof(W, 4, 2, 3.0)
    assert np.allclose(F, textbook_eof(W, 4, 2, 3.0), rtol=1e-8, atol=1e-10)


def test_alpha_to_zero_is_least_squares_and_batch_lmmse(rng):
    W = ar_series(3000, 4, rng)
    n, dt = 3, 2
    D, P = hankel(W, n, dt)
    ols = np.linalg.lstsq(D.T, P.T, rcond=None)[0].T
    C_hh, c_hw = D @ D.T / D.shape[1], D @ P.T / D.shape[1]  # Eq. batch_LMMSE, sample moments
    lmmse = (np.linalg.pinv(C_hh) @ c_hw).T
    F = fit_eof(W, n, dt, 1e-10)
    assert np.allclose(F, ols, rtol=1e-7, atol=1e-9)
    assert np.allclose(F, lmmse, rtol=1e-7, atol=1e-9)


def test_singular_system_falls_back_to_least_squares(rng):
    W = np.repeat(ar_series(600, 2, rng), 2, axis=1)  # duplicated modes: D D^T singular
    F = fit_eof(W, 2, 1, 0.0)
    D, P = hankel(W, 2, 1)
    assert np.allclose(F @ D, P @ D.T @ np.linalg.pinv(D @ D.T) @ D, atol=1e-6 * np.abs(P).max())


def test_frozen_flow_prediction_beats_last_measurement(small_atmosphere):
    """Pure frozen flow, no noise: prediction error far below 'use the last measurement'."""
    W = small_atmosphere[:, :40]
    for lag in (1, 2):
        F = fit_eof(W[:6000], 3, lag, 1e-6)
        pred = predict_series(F, W[6000:], 3)
        tgt = W[6000 + 2 + lag :]
        last = W[6000 + 2 : 6000 + 2 + len(tgt)]
        err = np.sqrt(np.mean((pred[: len(tgt)] - tgt) ** 2))
        err_last = np.sqrt(np.mean((last - tgt) ** 2))
        assert err < err_last / 20, (lag, err, err_last)


def test_prediction_is_causal(rng):
    """Perturbing a future sample does not change any prediction made before it."""
    W = ar_series(800, 3, rng)
    F = fit_eof(W[:600], 4, 2, 1.0)
    p0 = predict_series(F, W, 4)
    t = 700
    W2 = W.copy()
    W2[t + 1 :] += 100.0
    p1 = predict_series(F, W2, 4)
    # row i predicts from h(3 + i) = w(i .. 3 + i): rows with 3 + i <= t see no change
    assert np.array_equal(p0[: t - 3 + 1], p1[: t - 3 + 1])
    assert not np.allclose(p0[t - 3 + 1], p1[t - 3 + 1])


def test_neighbourhood_covering_everything_matches_the_full_filter(rng):
    """Actuator-space filter with every actuator as neighbour = the modal full filter."""
    m, n_act = 4, 6
    B = rng.standard_normal((n_act, m))  # modes -> actuators, full column rank
    W = ar_series(3000, m, rng)
    hoods = [np.arange(n_act)] * n_act
    F_full = fit_eof(W, 2, 2, 1e-9)
    F_loc = fit_eof_local(W, 2, 2, 1e-9, B, hoods)
    p_full = predict_series(F_full, W, 2)
    p_loc = predict_series(F_loc, W, 2)
    assert np.allclose(p_loc, p_full, rtol=1e-5, atol=1e-5 * np.abs(p_full).max())


def test_neighbourhoods_by_radius():
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 1.0]])
    hoods = neighbourhoods(pos, 1.0, 1.0)
    assert [h.tolist() for h in hoods] == [[0, 1, 3], [0, 1, 2], [1, 2], [0, 3]]
    assert [h.tolist() for h in neighbourhoods(pos, 1.0, 0.0)] == [[0], [1], [2], [3]]


def test_too_short_series_is_refused(rng):
    with pytest.raises(ValueError, match="too few"):
        normal_equations(rng.standard_normal((5, 2)), 4, 2)


def test_persistence_prior_limits(rng):
    """alpha -> 0: least squares whatever the prior; alpha -> inf: w_hat(t + dt) = w(t)."""
    W = ar_series(2000, 3, rng)
    assert np.allclose(fit_eof(W, 3, 2, 1e-10, prior="persistence"), fit_eof(W, 3, 2, 1e-10),
                       rtol=1e-7, atol=1e-9)
    F = fit_eof(W, 3, 2, 1e12, prior="persistence")
    assert np.allclose(F, np.hstack([np.zeros((3, 6)), np.eye(3)]), atol=1e-4)
