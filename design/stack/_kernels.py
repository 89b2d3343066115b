"""Compiled per-robot kernels of the controller stack (numba, ``cache=True``, serial, no fastmath).

Each kernel is the twin of a numpy reference in the public modules, which stays the oracle
(``tests/design/stack/test_kernels.py`` checks kernel == reference on random inputs to 1e-12):

- :func:`predict_information2` - eq. (24) with closed-form 2x2 algebra
  (:func:`~corridornav.design.stack.information_filter.predict_information`);
- :func:`state_from_info2` - ``x = Y^-1 y``, ``P = Y^-1`` (eqs. 22-23 inverted,
  :func:`~corridornav.design.stack.information_filter.state_from_info`);
- :func:`observation_information2` - eq. (26) read as ``I = R^-1`` with a component mask
  (:func:`~corridornav.design.stack.information_filter.observation_information`, ``H = I``);
- :func:`fuzzy_factors` - Table 1's rule base, fuzzy-mean defuzzification
  (:meth:`~corridornav.design.stack.fuzzy.FuzzyCovariance.__call__`);
- :func:`odometry_step_nb`, :func:`odometry_jacobian_nb`, :func:`odometry_noise_nb` - eqs. (19)-(20) and
  the process noise of eq. (24) (:mod:`~corridornav.design.stack.odometry`);
- :func:`law_commands` - the law of eqs. (3), (7), (9) (:func:`corridornav.analysis.law.commands`, the
  single source of the law; this twin is tested equal to it);
- :func:`avoidance_inputs`, :func:`command_glue` - the controller's glue around the avoidance (its inputs from the
  estimate; eq. 15's ``u cos(psi)``, the governor, ``omega + omega_p`` and the saturation), twins of
  ``Controller._avoidance``, ``Controller._speed`` and :func:`~corridornav.design.stack.interface.saturate`
  (``tests/design/stack/test_avoidance_kernel.py``: every ``Command.info`` field equal over whole runs).

Why compiled: at ``N = 1`` the numpy forms cost one call overhead (~1 us) per elementwise operation,
tens of operations per function; a kernel is one call. Every kernel loops over robots independently
with scalar arithmetic, so a robot's result does not depend on ``N`` (the simulator's batch equals its
single runs bit for bit). The kernels do no validation: the public functions check their input.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "avoidance_inputs",
    "command_glue",
    "fuzzy_factors",
    "info_arrays",
    "law_commands",
    "observation_information2",
    "odometry_jacobian_nb",
    "odometry_noise_nb",
    "odometry_step_nb",
    "predict_information2",
    "state_from_info2",
]


@njit(cache=True, nogil=True, inline="always")
def _np_sinc_pi(half):  # pragma: no cover - compiled
    """``numpy.sinc(half / pi)`` evaluated the way numpy does (``sin(pi x) / (pi x)``, 1e-20 at 0)."""
    x = half / math.pi
    if x == 0.0:
        x = 1.0e-20
    y = math.pi * x
    return math.sin(y) / y


@njit(cache=True, nogil=True, inline="always")
def _law_sinc(x):  # pragma: no cover - compiled
    """``sin(x)/x`` as :mod:`corridornav.analysis.backend` evaluates it (Taylor series for ``|x| < 1e-4``)."""
    if abs(x) < 1e-4:
        x2 = x * x
        return 1.0 - x2 / 6.0 + x2 * x2 / 120.0
    return math.sin(x) / x


@njit(cache=True, nogil=True, inline="always")
def predict_one(y0, y1, a, b, c, d, f00, f01, f10, f11, q00, q01, q10, q11, v0, v1, has_x_pred):  # pragma: no cover
    """Eq. (24) for one robot (the body of :func:`predict_information2`), scalars in, scalars out.

    Returns ``(y0, y1, Y00, Y01, Y10, Y11)`` of the prediction; ``(v0, v1)`` is ``f(x)``, read when ``has_x_pred``.
    """
    det = a * d - b * c
    p00, p01, p10, p11 = d / det, -b / det, -c / det, a / det  # P(k-1) = Y^-1
    # G = F P, then F P F^T + Q
    g00 = f00 * p00 + f01 * p10
    g01 = f00 * p01 + f01 * p11
    g10 = f10 * p00 + f11 * p10
    g11 = f10 * p01 + f11 * p11
    s00 = g00 * f00 + g01 * f01 + q00
    s01 = g00 * f10 + g01 * f11 + q01
    s10 = g10 * f00 + g11 * f01 + q10
    s11 = g10 * f10 + g11 * f11 + q11
    det = s00 * s11 - s01 * s10
    q00, q01, q10, q11 = s11 / det, -s01 / det, -s10 / det, s00 / det
    if not has_x_pred:  # L y = Y+ F P y = Y+ F x
        x0 = p00 * y0 + p01 * y1
        x1 = p10 * y0 + p11 * y1
        v0 = f00 * x0 + f01 * x1
        v1 = f10 * x0 + f11 * x1
    return q00 * v0 + q01 * v1, q10 * v0 + q11 * v1, q00, q01, q10, q11


@njit(cache=True, nogil=True)
def predict_information2(y, Y, F, Q, x_pred, has_x_pred):  # pragma: no cover - compiled
    """Eq. (24) for ``N`` 2-state filters: ``Y+ = [F Y^-1 F^T + Q]^-1``; ``y+ = Y+ x_pred`` or ``L y``.

    Parameters
    ----------
    y : ndarray, shape (N, 2)
    Y, F, Q : ndarray, shape (N, 2, 2)
    x_pred : ndarray, shape (N, 2)
        ``f(x)`` (used when ``has_x_pred``).
    has_x_pred : bool

    Returns
    -------
    y_pred : ndarray, shape (N, 2)
    Y_pred : ndarray, shape (N, 2, 2)
    """
    n = y.shape[0]
    yo = np.empty((n, 2))
    Yo = np.empty((n, 2, 2))
    for i in range(n):
        yo[i, 0], yo[i, 1], Yo[i, 0, 0], Yo[i, 0, 1], Yo[i, 1, 0], Yo[i, 1, 1] = predict_one(
            y[i, 0], y[i, 1], Y[i, 0, 0], Y[i, 0, 1], Y[i, 1, 0], Y[i, 1, 1], F[i, 0, 0], F[i, 0, 1], F[i, 1, 0],
            F[i, 1, 1], Q[i, 0, 0], Q[i, 0, 1], Q[i, 1, 0], Q[i, 1, 1], x_pred[i, 0], x_pred[i, 1], has_x_pred)
    return yo, Yo


@njit(cache=True, nogil=True, inline="always")
def observation_one(z0, z1, a, b, c, d, m0, m1):  # pragma: no cover - compiled
    """Eq. (26) with ``H = I`` for one robot (the body of :func:`observation_information2`).

    Returns ``(i0, i1, I00, I01, I10, I11)``; zeros for the unobserved components.
    """
    if m0 and m1:
        det = a * d - b * c
        r00, r01, r10, r11 = d / det, -b / det, -c / det, a / det
        return r00 * z0 + r01 * z1, r10 * z0 + r11 * z1, r00, r01, r10, r11
    if m0:
        r00 = 1.0 / a
        return r00 * z0 + 0.0 * 0.0, 0.0, r00, 0.0, 0.0, 0.0
    if m1:
        r11 = 1.0 / d
        return 0.0, 0.0 * 0.0 + r11 * z1, 0.0, 0.0, 0.0, r11
    return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0


@njit(cache=True, nogil=True)
def observation_information2(z, R, mask):  # pragma: no cover - compiled
    """Eq. (26) with ``H = I`` for ``N`` 2-component observations: ``I = R^-1``, ``i = R^-1 z``.

    Unobserved components (``mask`` False) contribute nothing: the information is that of the observed
    sub-vector (``1 / R_kk`` for one component).

    Parameters
    ----------
    z : ndarray, shape (N, 2)
    R : ndarray, shape (N, 2, 2)
    mask : ndarray, shape (N, 2), bool

    Returns
    -------
    i : ndarray, shape (N, 2)
    I : ndarray, shape (N, 2, 2)
    """
    n = z.shape[0]
    io = np.zeros((n, 2))
    Io = np.zeros((n, 2, 2))
    for k in range(n):
        io[k, 0], io[k, 1], Io[k, 0, 0], Io[k, 0, 1], Io[k, 1, 0], Io[k, 1, 1] = observation_one(
            z[k, 0], z[k, 1], R[k, 0, 0], R[k, 0, 1], R[k, 1, 0], R[k, 1, 1], mask[k, 0], mask[k, 1])
    return io, Io


@njit(cache=True, nogil=True, inline="always")
def _tri(x, lo, hi, n_sets, j):  # pragma: no cover - compiled
    """Degree of set ``j`` of ``n_sets`` equally spaced triangles on ``[lo, hi]`` (x clamped)."""
    x = min(max(x, lo), hi)
    h = (hi - lo) / (n_sets - 1)
    return max(0.0, 1.0 - abs(x - (lo + h * j)) / h)


@njit(cache=True, nogil=True, inline="always")
def fuzzy_one(p, d, p_lo, p_hi, d_lo, d_hi, c1, c2, use_min):  # pragma: no cover - compiled
    """Table 1's ``(R1, R2)`` for one robot (the body of :func:`fuzzy_factors`)."""
    if math.isnan(p):
        p = math.inf
    if math.isnan(d):
        d = math.inf
    d = abs(d)
    tot = 0.0
    s1 = 0.0
    s2 = 0.0
    for a in range(4):
        md = _tri(d, d_lo, d_hi, 4, a)
        for b in range(2):
            mp = _tri(p, p_lo, p_hi, 2, b)
            w = min(md, mp) if use_min else md * mp
            tot += w
            s1 += w * c1[a, b]
            s2 += w * c2[a, b]
    return s1 / tot, s2 / tot


@njit(cache=True, nogil=True)
def fuzzy_factors(product, diff, p_lo, p_hi, d_lo, d_hi, c1, c2, use_min):  # pragma: no cover - compiled
    """Table 1's R1, R2 for ``N`` robots (fuzzy mean of the eight rules' singletons).

    Parameters
    ----------
    product, diff : ndarray, shape (N,)
        ``d_left d_right`` (m^2) and eq. (17)'s ``diff`` (m); NaN reads as +inf (clamped to the top set).
    p_lo, p_hi, d_lo, d_hi : float
        The product's and ``|diff|``'s ranges.
    c1, c2 : ndarray, shape (4, 2)
        Consequent singletons (rows ``|diff|`` sets, columns product sets).
    use_min : bool
        ``min`` t-norm (else the product).

    Returns
    -------
    r1, r2 : ndarray, shape (N,)
    """
    n = product.shape[0]
    r1 = np.empty(n)
    r2 = np.empty(n)
    for k in range(n):
        r1[k], r2[k] = fuzzy_one(product[k], diff[k], p_lo, p_hi, d_lo, d_hi, c1, c2, use_min)
    return r1, r2


@njit(cache=True, nogil=True, inline="always")
def odometry_one(x_tilde, phi, u, omega, dt, exact):  # pragma: no cover - compiled
    """Eq. (20) for one robot (the body of :func:`odometry_step_nb`): ``(x_tilde, phi)`` after the period."""
    po = phi + omega * dt
    if exact:
        half = omega * dt / 2
        return x_tilde + u * dt * math.sin(phi + half) * _np_sinc_pi(half), po
    return x_tilde + u * dt * math.sin(po), po


@njit(cache=True, nogil=True, inline="always")
def jacobian01_one(phi, u, omega, dt, exact):  # pragma: no cover - compiled
    """The one non-trivial entry ``F[0, 1]`` of eq. (20)'s Jacobian for one robot (``F[0, 0] = F[1, 1] = 1``)."""
    if exact:
        half = omega * dt / 2
        return u * dt * math.cos(phi + half) * _np_sinc_pi(half)
    return u * dt * math.cos(phi + omega * dt)


@njit(cache=True, nogil=True, inline="always")
def noise_one(phi, v_l, v_r, dt, b, wheel_noise, q_tick, radius_error, track_error, f0, f1):  # pragma: no cover
    """``(Q00, Q01, Q11)`` of eq. (24)'s process noise for one robot (the body of :func:`odometry_noise_nb`)."""
    qt2 = q_tick**2
    sl = v_l * dt
    sr = v_r * dt
    vl = (wheel_noise * abs(sl)) ** 2 + qt2
    vr = (wheel_noise * abs(sr)) ** 2 + qt2
    ds = (sl + sr) / 2
    dth = (sr - sl) / b
    var_s = (vl + vr) / 4
    var_t = (vl + vr) / b**2 + (2 * radius_error * abs(ds) / b) ** 2 + (track_error * dth) ** 2
    cov_st = (vr - vl) / (2 * b)
    a = math.sin(phi + dth / 2)
    c = ds * math.cos(phi + dth / 2) / 2
    return (a * a * var_s + 2 * a * c * cov_st + c * c * var_t + f0**2 * dt, a * cov_st + c * var_t,
            var_t + f1**2 * dt)


@njit(cache=True, nogil=True)
def odometry_step_nb(x_tilde, phi, u, omega, dt, exact):  # pragma: no cover - compiled
    """Eq. (20) over ``N`` robots (all (N,) arrays; ``exact``: the closed form, else the paper's)."""
    n = x_tilde.shape[0]
    xo = np.empty(n)
    po = np.empty(n)
    for i in range(n):
        xo[i], po[i] = odometry_one(x_tilde[i], phi[i], u[i], omega[i], dt, exact)
    return xo, po


@njit(cache=True, nogil=True)
def odometry_jacobian_nb(phi, u, omega, dt, exact):  # pragma: no cover - compiled
    """Jacobian of eq. (20), shape (N, 2, 2)."""
    n = phi.shape[0]
    F = np.zeros((n, 2, 2))
    for i in range(n):
        F[i, 0, 0] = 1.0
        F[i, 1, 1] = 1.0
        F[i, 0, 1] = jacobian01_one(phi[i], u[i], omega[i], dt, exact)
    return F


@njit(cache=True, nogil=True)
def odometry_noise_nb(phi, wheels, dt, b, wheel_noise, q_tick, radius_error, track_error, f0, f1):  # pragma: no cover
    """Process noise ``Q`` of eq. (24) for one period, shape (N, 2, 2) (see :func:`.odometry.odometry_noise`)."""
    n = phi.shape[0]
    Q = np.empty((n, 2, 2))
    for i in range(n):
        q00, q01, q11 = noise_one(phi[i], wheels[i, 0], wheels[i, 1], dt, b, wheel_noise, q_tick, radius_error, track_error,
                                  f0, f1)
        Q[i, 0, 0] = q00
        Q[i, 0, 1] = q01
        Q[i, 1, 0] = q01
        Q[i, 1, 1] = q11
    return Q


@njit(cache=True, nogil=True)
def law_commands(x_tilde, phi, k1, k2, a1, a2, k, u_d):  # pragma: no cover - compiled
    """Eqs. (3), (7), (9) (clipped linear speed) over ``N`` robots: ``(u, omega)``, each shape (N,)."""
    n = x_tilde.shape[0]
    u = np.empty(n)
    w = np.empty(n)
    for i in range(n):
        x = x_tilde[i]
        p = phi[i]
        a = u_d - k * abs(x)
        c = math.cos(p)
        # numpy.maximum propagates NaN (a non-finite command must stay visible to the caller)
        ui = (a if (a >= 0.0 or math.isnan(a)) else 0.0) * (c if (c >= 0.0 or math.isnan(c)) else 0.0)
        u[i] = ui
        w[i] = -(k1 / (a1 + abs(p))) * p - (k2 / (a2 + abs(x))) * x * ui * _law_sinc(p)
    return u, w


@njit(cache=True, nogil=True, inline="always")
def state_one(y0, y1, a, b, c, d):  # pragma: no cover - compiled
    """``(x0, x1, P00, P01, P10, P11)`` of ``(Y^-1 y, Y^-1)`` for one robot (the body of :func:`state_from_info2`)."""
    det = a * d - b * c
    p00, p01, p10, p11 = d / det, -b / det, -c / det, a / det
    return p00 * y0 + p01 * y1, p10 * y0 + p11 * y1, p00, p01, p10, p11


@njit(cache=True, nogil=True)
def state_from_info2(y, Y):  # pragma: no cover - compiled
    """``(x, P) = (Y^-1 y, Y^-1)`` for ``N`` 2-state filters (closed-form inverse), shapes (N, 2), (N, 2, 2)."""
    n = y.shape[0]
    x = np.empty((n, 2))
    P = np.empty((n, 2, 2))
    for i in range(n):
        x[i, 0], x[i, 1], P[i, 0, 0], P[i, 0, 1], P[i, 1, 0], P[i, 1, 1] = state_one(
            y[i, 0], y[i, 1], Y[i, 0, 0], Y[i, 0, 1], Y[i, 1, 0], Y[i, 1, 1])
    return x, P


@njit(cache=True, nogil=True)
def avoidance_inputs(wheels, x_use, turn, wall_lost, follow, corridor, width, track):  # pragma: no cover - compiled
    """The avoidance's inputs from the estimate (``Controller._avoidance``), each (N,) or (N, 2).

    Returns ``(rows, bounds)``: ``rows`` (5, N) holds ``u_m, omega_m, x_tilde, phi, force``, the measured body velocity
    (:func:`~corridornav.design.stack.odometry.body_velocity`), the state used (contiguous columns), the walls'
    lateral distances ``(W/2 - x_tilde, W/2 + x_tilde)`` of the tracked width ``width`` (N,) (corridor mode) and the
    imposed side: the turn in
    progress in a corridor; in a wall mode the turn, else toward the followed wall's side once it has ended, else
    away from it.
    """
    n = wheels.shape[0]
    rows, bounds = np.empty((5, n)), np.empty((n, 2))  # one array each: numba boxes every array it returns
    for i in range(n):
        rows[0, i] = (wheels[i, 0] + wheels[i, 1]) / 2
        rows[1, i] = (wheels[i, 1] - wheels[i, 0]) / track
        x = x_use[i, 0]
        rows[2, i], rows[3, i] = x, x_use[i, 1]
        half = width[i] / 2
        bounds[i, 0], bounds[i, 1] = half - x, half + x
        t = turn[i]
        if corridor:
            rows[4, i] = t
        else:
            rows[4, i] = t if t != 0.0 else (follow[i] if wall_lost[i] else -follow[i])
    return rows, bounds


@njit(cache=True, nogil=True)
def command_glue(u, w, psi, omega_p, speed, x_tilde, turn, target, u_d, k, omega_max, half_track,
                 wheel_max):  # pragma: no cover - compiled
    """The commands after the law (``Controller._speed``, ``w + omega_p``, :func:`.interface.saturate`).

    ``u_c = u cos(psi) speed`` (``u`` replaced by ``max(u_d - k |x_tilde|, 0)`` where ``target`` and ``psi != 0``
    with no turn in progress), ``w_c = w + omega_p``; then ``|omega| <= omega_max`` and the wheel speeds' limit
    (``u`` and ``omega`` scaled together). Returns ``(rows, saturated)``: ``rows`` (4, N) holds ``u_c, w_c, u_s, w_s``.
    """
    n = u.shape[0]
    out = np.empty((4, n))
    u_c, w_c, u_s, w_s = out[0], out[1], out[2], out[3]
    sat = np.empty(n, dtype=np.bool_)
    for i in range(n):
        ui, p = u[i], psi[i]
        if target and p != 0.0 and turn[i] == 0.0:
            a = u_d - k * abs(x_tilde[i])
            ui = a if (a >= 0.0 or math.isnan(a)) else 0.0  # numpy.maximum(a, 0): NaN propagates
        uc = ui * math.cos(p) * speed[i]
        wc = w[i] + omega_p[i]
        # numpy.clip: NaN propagates
        wl = wc if (wc != wc or wc > -omega_max) else -omega_max
        wl = wl if (wl != wl or wl < omega_max) else omega_max
        peak = abs(uc) + abs(wl) * half_track
        scale = wheel_max / max(peak, 1e-300) if peak > wheel_max else 1.0
        u_c[i], w_c[i], u_s[i], w_s[i] = uc, wc, uc * scale, wl * scale
        sat[i] = (wl != wc) or scale < 1.0
    return out, sat


@njit(cache=True, nogil=True)
def info_arrays(x_tilde, phi, used, rejected, relocalised):  # pragma: no cover - compiled
    """``Command.info``'s ``sonar_state`` (N, 2) (``SonarState.z``) and, as rows of one (3, N) bool array,
    ``sonar_used``, ``gate_rejected`` and ``relocalised`` (each mask's ``any`` over its two components)."""
    n = x_tilde.shape[0]
    z = np.empty((n, 2))
    masks = np.empty((3, n), dtype=np.bool_)
    for i in range(n):
        z[i, 0], z[i, 1] = x_tilde[i], phi[i]
        masks[0, i] = used[i, 0] or used[i, 1]
        masks[1, i] = rejected[i, 0] or rejected[i, 1]
        masks[2, i] = relocalised[i, 0] or relocalised[i, 1]
    return z, masks


@njit(cache=True, nogil=True)
def nees_2x2(true_state, x, Y):  # pragma: no cover - compiled
    """The normalised estimation error squared ``e^T Y e``, ``e = true_state - x`` (N, 2), ``Y`` (N, 2, 2) the
    information matrix (the inverse covariance), shape (N,): the closed form of ``einsum("ni,nij,nj->n", e, Y, e)``."""
    n = x.shape[0]
    out = np.empty(n)
    for i in range(n):
        e0 = true_state[i, 0] - x[i, 0]
        e1 = true_state[i, 1] - x[i, 1]
        out[i] = e0 * (Y[i, 0, 0] * e0 + Y[i, 0, 1] * e1) + e1 * (Y[i, 1, 0] * e0 + Y[i, 1, 1] * e1)
    return out
