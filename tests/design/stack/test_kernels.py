"""The compiled kernels of the stack (design/stack/_kernels.py) equal their numpy references to 1e-12.

Each public function dispatches to its kernel; the numpy form it replaced stays as the oracle. Inputs are random
(seeded), including the edge cases the formulas special-case: ``omega = 0`` (the sinc), ``phi = 0`` (the law's
``sin(phi)/phi``), one or no observed component, NaN fuzzy inputs, negative linear-speed factors (the clip).
"""

import numpy as np
import pytest
from corridornav.analysis.law import commands
from corridornav.design.stack import _kernels
from corridornav.design.stack.controller import Controller
from corridornav.design.stack.fuzzy import FuzzyCovariance
from corridornav.design.stack.information_filter import (
    _observation_information_reference,
    _predict_information_reference,
    _state_from_info_reference,
    info_from_state,
    observation_information,
    predict_information,
    state_from_info,
)
from corridornav.design.stack.odometry import (
    odometry_jacobian,
    odometry_jacobian_reference,
    odometry_noise,
    odometry_noise_reference,
    odometry_step,
    odometry_step_reference,
)

TOL = {"rtol": 1e-12, "atol": 1e-12}


def _spd(rng, n):
    A = rng.standard_normal((n, 2, 2))
    return A @ A.transpose(0, 2, 1) + 0.1 * np.eye(2)


@pytest.mark.parametrize("extended", [False, True])
def test_predict_information_equals_reference(rng, extended):
    n = 500
    y, Y = info_from_state(rng.standard_normal((n, 2)), _spd(rng, n))
    F = np.eye(2) + 0.3 * rng.standard_normal((n, 2, 2))
    Q = 0.01 * _spd(rng, n)
    xp = rng.standard_normal((n, 2)) if extended else None
    got = predict_information(y, Y, F, Q, xp)
    ref = _predict_information_reference(y, Y, F, Q, xp)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_allclose(a, b, **TOL)
    # a shared (2, 2) F and Q broadcast like the reference
    got = predict_information(y, Y, F[0], Q[0], xp)
    ref = _predict_information_reference(y, Y, F[0], Q[0], xp)
    np.testing.assert_allclose(got[1], ref[1], **TOL)


def test_state_from_info_equals_reference(rng):
    y, Y = info_from_state(rng.standard_normal((300, 2)), _spd(rng, 300))
    for a, b in zip(state_from_info(y, Y), _state_from_info_reference(y, Y), strict=True):
        np.testing.assert_allclose(a, b, **TOL)


def test_observation_information_equals_reference(rng):
    n = 400
    z = rng.standard_normal((n, 2))
    R = 0.05 * _spd(rng, n)
    mask = rng.random((n, 2)) < 0.6  # both, one or none observed
    assert {tuple(m) for m in mask} == {(True, True), (True, False), (False, True), (False, False)}
    for m in (mask, None):
        got = observation_information(z, R, mask=m)
        ref = _observation_information_reference(z, R, mask=m)
        for a, b in zip(got, ref, strict=True):
            np.testing.assert_allclose(a, b, **TOL)
            assert a.shape == b.shape


@pytest.mark.parametrize("tnorm", ["min", "product"])
def test_fuzzy_factors_equal_reference(rng, tnorm):
    fz = FuzzyCovariance(tnorm=tnorm)
    n = 600
    product = rng.uniform(0.0, 2.0, n)
    diff = rng.uniform(-0.1, 0.1, n)
    product[:20] = np.nan
    diff[20:40] = np.nan
    product[40:50] = np.inf
    diff[50:60] = -np.inf
    r1, r2 = fz(product, diff)
    q1, q2 = fz.reference(product, diff)
    np.testing.assert_allclose(r1, q1, **TOL)
    np.testing.assert_allclose(r2, q2, **TOL)


@pytest.mark.parametrize("scheme", ["exact", "paper"])
def test_odometry_kernels_equal_reference(rng, pioneer, scheme):
    n = 500
    x, phi = rng.uniform(-0.7, 0.7, n), rng.uniform(-1.5, 1.5, n)
    u, w = rng.uniform(-0.1, 0.6, n), rng.uniform(-2.0, 2.0, n)
    w[:50] = 0.0  # the sinc at 0
    wheels = rng.uniform(-0.3, 0.7, (n, 2))
    for a, b in zip(odometry_step(x, phi, u, w, 0.1, scheme), odometry_step_reference(x, phi, u, w, 0.1, scheme),
                    strict=True):
        np.testing.assert_allclose(a, b, **TOL)
    np.testing.assert_allclose(odometry_jacobian(phi, u, w, 0.1, scheme),
                               odometry_jacobian_reference(phi, u, w, 0.1, scheme), **TOL)
    np.testing.assert_allclose(odometry_noise(phi, wheels, 0.1, pioneer, (5e-4, 1e-3)),
                               odometry_noise_reference(phi, wheels, 0.1, pioneer, (5e-4, 1e-3)), **TOL)


def test_odometry_scheme_still_checked():
    with pytest.raises(ValueError, match="scheme: expected one of exact, paper, got 'euler'"):
        odometry_jacobian(np.zeros(1), np.zeros(1), np.zeros(1), 0.1, scheme="euler")


def test_law_twin_equals_the_single_source(rng, paper):
    """The compiled law equals :func:`corridornav.analysis.law.commands` (eqs. 3, 7, 9), clip and sinc included."""
    n = 2000
    x = rng.uniform(-3.0, 3.0, n)  # |x| > u_d/k: the first factor of eq. (9) is clipped
    phi = rng.uniform(-3.0, 3.0, n)  # |phi| > pi/2: the cosine is clipped
    phi[:30] = 0.0
    phi[30:60] = rng.uniform(-1e-5, 1e-5, 30)  # the Taylor branch of sin(phi)/phi
    x[60] = np.nan
    u, w = _kernels.law_commands(x, phi, paper.k1, paper.k2, paper.a1, paper.a2, paper.k, paper.u_d)
    uu, ww = commands(x, phi, paper)
    np.testing.assert_allclose(u, uu, **TOL)
    np.testing.assert_allclose(w, ww, **TOL)
    assert np.isnan(u[60]) and np.isnan(w[60])  # a non-finite state gives a non-finite command, as in numpy


def test_controller_nees_from_information_equals_inverse_of_covariance(rng, paper, pioneer):
    """The NEES uses ``Y`` (eq. 22) instead of inverting ``P``; both readings agree."""
    from corridornav.design import Observation

    ctl = Controller(paper, pioneer)
    n = 20
    ctl.reset(n, rng.uniform(-0.1, 0.1, (n, 2)))
    for k in range(5):
        r = np.full((n, 16), 5.0)
        r[:, [0, 15, 7, 8]] = 0.564 + 0.01 * rng.standard_normal((n, 4))
        cmd = ctl.step(Observation(t=0.1 * k, ranges=r, fresh=np.ones((n, 16), bool),
                                   wheel_speeds=np.full((n, 2), 0.3), true_state=np.zeros((n, 2))))
        e = -cmd.info["state_estimate"]
        ref = np.einsum("ni,nij,nj->n", e, np.linalg.inv(cmd.info["covariance"]), e)
        np.testing.assert_allclose(cmd.info["nees"], ref, rtol=1e-9)
