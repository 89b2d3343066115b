import numpy as np
import pytest
from corridornav.design.stack.controller import Controller
from corridornav.design.stack.information_filter import (
    DecentralizedInformationFilter,
    fuse_local_filters,
    info_from_state,
    inv2,
    observation_information,
    predict_information,
    state_from_info,
)
from filterpy.kalman import KalmanFilter
from scipy.linalg import block_diag
from scipy.stats import chi2
from synthetic_corridor import Corridor, run


def _spd(rng, n):
    A = rng.standard_normal((n, n))
    return A @ A.T + n * np.eye(n)


def test_inv2(rng):
    A = np.stack([_spd(rng, 2) for _ in range(50)])
    np.testing.assert_allclose(inv2(A), np.linalg.inv(A), rtol=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_equals_filterpy_kalman(rng, dim):
    """Two local filters (two sensors) fused by eqs. 27-28 == one Kalman update with both sensors."""
    F = np.eye(dim) + 0.1 * rng.standard_normal((dim, dim))
    Q = 0.01 * _spd(rng, dim)
    H1 = rng.standard_normal((2, dim))
    H2 = rng.standard_normal((1, dim))
    R1, R2 = 0.1 * _spd(rng, 2), np.array([[0.05]])
    x0, P0 = rng.standard_normal(dim), _spd(rng, dim)
    kf = KalmanFilter(dim_x=dim, dim_z=3)
    kf.x, kf.P, kf.F, kf.Q = x0.copy(), P0.copy(), F, Q
    kf.H, kf.R = np.vstack([H1, H2]), block_diag(R1, R2)
    dif = DecentralizedInformationFilter(dim)
    dif.reset(1, x0[None], P0[None])
    x = rng.standard_normal(dim)
    for _ in range(60):
        x = F @ x + rng.multivariate_normal(np.zeros(dim), Q)
        z1 = H1 @ x + rng.multivariate_normal(np.zeros(2), R1)
        z2 = H2 @ x + rng.multivariate_normal(np.zeros(1), R2)
        kf.predict()
        kf.update(np.concatenate([z1, z2]))
        dif.predict(F, Q)  # eq. 24 with L (linear form)
        dif.update([observation_information(z1[None], R1[None], H1), observation_information(z2[None], R2[None], H2)])
        np.testing.assert_allclose(dif.x[0], kf.x, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(dif.P[0], kf.P, rtol=1e-9, atol=1e-12)


def test_masked_component_is_subvector_information(rng):
    P0 = _spd(rng, 2)[None]
    R = _spd(rng, 2)[None] * 0.1
    z = rng.standard_normal((1, 2))
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.x, kf.P, kf.H, kf.R = np.zeros(2), P0[0].copy(), np.array([[0.0, 1.0]]), R[0, 1:, 1:]
    kf.update(z[0, 1:])
    y, Y = info_from_state(np.zeros((1, 2)), P0)
    i_obs, I_obs = observation_information(z, R, mask=np.array([[False, True]]))
    x, P = state_from_info(*fuse_local_filters(y, Y, [(i_obs, I_obs)]))
    np.testing.assert_allclose(x[0], kf.x, atol=1e-12)
    np.testing.assert_allclose(P[0], kf.P, atol=1e-12)


def test_extended_form_equals_linear_form(rng):
    y, Y = info_from_state(rng.standard_normal((5, 2)), np.stack([_spd(rng, 2) for _ in range(5)]))
    F = np.eye(2) + 0.1 * rng.standard_normal((2, 2))
    Q = 0.01 * np.eye(2)
    x = state_from_info(y, Y)[0]
    a = predict_information(y, Y, F, Q)
    b = predict_information(y, Y, F, Q, x_pred=x @ F.T)
    np.testing.assert_allclose(a[0], b[0], rtol=1e-10)
    np.testing.assert_allclose(a[1], b[1], rtol=1e-12)


def test_paper_literal_reading_stops_listening_ours_does_not(rng):
    """Q = 0, Phi = I: information grows without bound (docs/references.md); with the odometric Q it stays bounded."""
    R = np.diag([0.01**2, 0.02**2])[None]
    out = {}
    for q in (0.0, 1e-4):
        f = DecentralizedInformationFilter()
        f.reset(1, np.zeros((1, 2)), np.eye(2)[None])
        for _ in range(2000):
            f.predict(np.eye(2), q * np.eye(2))
            f.update([observation_information(np.zeros((1, 2)), R)])
        out[q] = np.trace(f.P[0])
    assert out[0.0] < out[1e-4] / 100  # shrinks like 1/k
    assert out[0.0] == pytest.approx((0.01**2 + 0.02**2) / 2000, rel=1e-3)
    # steady state of the consistent filter: bounded away from zero
    assert out[1e-4] > 1e-5


def _anees_band(m, dim=2, p=0.95):
    lo, hi = chi2.ppf([(1 - p) / 2, (1 + p) / 2], m * dim)
    return lo / m, hi / m


@pytest.mark.slow
def test_nees_consistent_on_corridor_runs(paper, pioneer):
    """Matched models (every reading fresh each period, no process floor): ANEES inside its chi-square band."""
    rng = np.random.default_rng(2024)
    M = 40
    ctl = Controller(paper, pioneer, estimator="fixed", process_floor=(0.0, 0.0), initial_std=(0.05, 0.05), gate=None)
    x0 = rng.uniform(-0.3, 0.3, M)
    out = run(ctl, Corridor(), M, 30.0, rng, x0=x0 + rng.normal(0, 0.05, M), phi0=rng.normal(0, 0.05, M), all_fresh=True)
    # the controller was told x0 as a prior; the truth starts at x0 + N(0, 0.05): prior consistent
    anees = out.nees.mean(axis=1)
    lo, hi = _anees_band(M)
    inside = (anees >= lo) & (anees <= hi)
    assert inside.mean() >= 0.85, f"ANEES inside its 95% band at {inside.mean():.0%} of the steps"
    assert 1.8 <= out.nees.mean() <= 2.2


@pytest.mark.slow
def test_nees_round_robin_not_overconfident(paper, pioneer):
    """The Pioneer's round-robin firing (held readings reused): never over-confident."""
    rng = np.random.default_rng(99)
    M = 40
    ctl = Controller(paper, pioneer, estimator="fixed", process_floor=(0.0, 0.0), initial_std=(0.05, 0.05), gate=None)
    out = run(ctl, Corridor(), M, 30.0, rng, x0=rng.uniform(-0.3, 0.3, M), phi0=np.zeros(M))
    _lo, hi = _anees_band(M)
    anees = out.nees[30:].mean(axis=1)
    assert (anees <= hi).mean() >= 0.9
    assert 1.2 <= out.nees[30:].mean() <= 2.2


def test_state_cache_follows_assignments_and_is_not_shared(rng):
    """``x`` / ``P`` are computed once per ``(y, Y)``: assigning either recomputes them; callers get copies."""
    f = DecentralizedInformationFilter()
    f.reset(3, rng.standard_normal((3, 2)), np.broadcast_to(np.eye(2), (3, 2, 2)))
    x0 = f.x
    x0[:] = 99.0  # a caller writing into its copy does not change the filter
    np.testing.assert_array_equal(f.x, state_from_info(f.y, f.Y)[0])
    f.Y = 4.0 * f.Y
    np.testing.assert_array_equal(f.P, state_from_info(f.y, f.Y)[1])
    np.testing.assert_array_equal(f.x, state_from_info(f.y, f.Y)[0])
    f.y = f.y + 1.0
    np.testing.assert_array_equal(f.x, state_from_info(f.y, f.Y)[0])
    f.predict(np.eye(2), 0.1 * np.eye(2))
    np.testing.assert_array_equal(f.x, state_from_info(f.y, f.Y)[0])
