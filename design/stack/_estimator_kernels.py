"""The period of :class:`~corridornav.design.stack.estimator.Estimator` compiled: one numba kernel over N robots.

:func:`estimator_step` is the twin of the numpy reference ``Estimator._step_reference`` (which stays the oracle,
``EstimatorSettings(backend="reference")``): for each robot in turn, with scalar closed-form 2x2 algebra, it runs

1. the readings' ages and reuse counts;
2. the side pairs' sonar states (eqs. 16-18 / 10), the corridor's foreign-side check and re-measurement, the
   tracked width;
3. the fuzzy covariance factors of Table 1 and the odometric prediction (eqs. 19-20, 24) in information form;
4. the sonar covariance (first-order propagation through eqs. 16-18 / 10, scaled by R1), the one-sided ``x_tilde``,
   the chi-square gate with its relocalisation, the sonar's information (eq. 26) and the fusion (eqs. 27-28);
5. the wall-following bookkeeping and the corner, junction and side switches.

Every expression is written in the reference's order of operations, so the two agree to the last bit where the
elementary functions agree. One does not: numpy's ``arcsin`` (a SIMD implementation on AVX-512 machines) and the
C library's ``asin`` that numba calls differ in the last bit for about one argument in ten. The heading
``phi = asin(sin_phi)`` of eq. (18) therefore comes from numpy: :func:`pair_sines` returns, per robot, the three
values ``sin_phi`` can take (left pair only, right pair only, both), the wrapper applies ``numpy.arcsin``, and the
kernel picks the entry its masks select (dropping a foreign side, wall modes, never changes the other side's
value). Everything else (``sin``, ``cos``, ``sqrt``, the four arithmetic operations) is correctly rounded or
identical in both.

The kernels serve the closed form of eqs. (16)-(18): rings whose side transducers are one pair per side at equal
``|y|`` (:attr:`~corridornav.design.stack.sonar_state.SideGeometry.closed_form`, a Pioneer's ring). Other rings
run the reference. Constants come in two arrays built by the estimator, ``c`` (float, indexed by the names of
:data:`FLOAT_CONSTANTS`) and ``ic`` (int, :data:`INT_CONSTANTS`); the per-robot state arrays are updated in place.
The kernels do no validation: :meth:`Estimator.check` checks the observation first.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._kernels import (
    fuzzy_one,
    jacobian01_one,
    noise_one,
    observation_one,
    odometry_one,
    predict_one,
    state_one,
)

__all__ = ["BOOL_FIELDS", "FLOAT_CONSTANTS", "FLOAT_FIELDS", "INT_CONSTANTS", "estimator_step", "pair_sines"]

#: Names of the float constants, in the order of the array ``c`` (m, rad, s or dimensionless).
FLOAT_CONSTANTS = (
    "range_min", "range_max", "sin_max", "spacing_left", "spacing_right",
    "xs_left", "xs_right",  # sgn x_mean per side in eq. (16): +x_mean left, -x_mean right
    "y_left", "y_right",  # mean |y| per side
    "far_left", "far_right",  # range_max + y_mean: an invalid side's distance
    "diff_d",  # eq. (17)'s spacing for the mode: the pairs' mean (corridor) or the followed side's
    "gx_a", "gx_b",  # corridor covariance: -(x_R + x_L) and (y_R - y_L)
    "d_wall", "two_d_wall", "near_max",  # wall modes: d_wall, 2 d_wall, min(2 d_wall, range_max)
    "noise_rel", "sonar_floor", "reuse", "width_tolerance", "one_sided_var", "threshold",
    "reacquire", "corner_reach", "corner_fallback", "heading_var", "corner_x_std", "initial_x_std",
    "junction_reach", "wall_lost", "fire_period", "half_validity", "front_spread",
    "track_width", "wheel_noise", "q_tick", "radius_error", "track_error", "floor_x", "floor_phi",
    "product_lo", "product_hi", "diff_lo", "diff_hi",
)
(_RMIN, _RMAX, _SMAX, _SP_L, _SP_R, _XS_L, _XS_R, _Y_L, _Y_R, _FAR_L, _FAR_R, _DIFF_D, _GX_A, _GX_B, _DWALL, _TWO_DWALL,
 _NEAR_MAX, _NOISE_REL, _SONAR_FLOOR, _REUSE, _WTOL, _ONE_VAR, _THRESHOLD, _REACQ, _CORNER_REACH, _CORNER_FALLBACK,
 _HEADING_VAR, _CORNER_X_STD, _INIT_X_STD, _JREACH, _WALL_LOST, _FIRE_PERIOD, _HALF_VALIDITY, _FRONT_SPREAD, _TRACK,
 _WHEEL_NOISE, _Q_TICK, _RADIUS_ERR, _TRACK_ERR, _FLOOR_X, _FLOOR_PHI, _P_LO, _P_HI, _D_LO, _D_HI) = range(45)

#: Names of the int constants, in the order of the array ``ic``.
INT_CONSTANTS = (
    "mode",  # 0 corridor, 1 wall-left, 2 wall-right
    "kind",  # 0 fuzzy, 1 fixed, 2 sonar, 3 odometry
    "gate",  # 1: the chi-square gate is on
    "gate_reset", "gate_reset_x",  # 0: None
    "corner_switch", "n_geoms", "one_sided_x",
    "branch",  # 0 right, 1 left, 2 straight
    "exact", "tnorm_min", "confirm",
)
(_MODE, _KIND, _GATE, _GATE_RESET, _GATE_RESET_X, _CORNER_SWITCH, _N_GEOMS, _ONE_SIDED, _BRANCH, _EXACT, _TNORM_MIN,
 _CONFIRM) = range(12)
_CORRIDOR, _WALL_LEFT, _WALL_RIGHT = 0, 1, 2
_FUZZY, _FIXED, _SONAR, _ODOMETRY = 0, 1, 2, 3

#: Rows of the float output ``fo`` (shape (len, N)).
FLOAT_FIELDS = ("x0", "x1", "x_odo0", "x_odo1", "d_left", "d_right", "diff", "phi", "x_tilde", "r1", "r2",
                "weight_sonar")
_X0, _X1, _XO0, _XO1, _DL, _DR, _DIFF, _PHI, _XT, _R1, _R2, _WS = range(12)
#: Rows of the bool output ``bo`` (shape (len, N)).
BOOL_FIELDS = ("valid0", "valid1", "side_left", "side_right", "used0", "used1", "rejected0", "rejected1",
               "relocalised0", "relocalised1", "switched", "wall_lost")
_V0, _V1, _SVL, _SVR, _U0, _U1, _J0, _J1, _L0, _L1, _SW, _WL = range(12)


@njit(cache=True)
def _ok(v, c):  # pragma: no cover - compiled
    """A reading is valid: finite and strictly inside ``(range_min, range_max)``."""
    return math.isfinite(v) and v > c[_RMIN] and v < c[_RMAX]


@njit(cache=True)
def _side(ri, a, b, spacing, left, drop, c):  # pragma: no cover - compiled
    """One side pair (eqs. 16-17): ``(valid, sin term, mean range)``, as ``sonar_state``'s closed form."""
    oka = (not drop) and _ok(ri[a], c)
    okb = (not drop) and _ok(ri[b], c)
    rsa = ri[a] if oka else c[_RMAX]
    rsb = ri[b] if okb else c[_RMAX]
    delta = rsa - rsb
    s = (-delta if left else delta) / spacing
    v = oka and okb and abs(s) <= c[_SMAX]
    return v, (s if v else 0.0), (rsa + rsb) / 2


@njit(cache=True)
def pair_sines(r, idx, c):  # pragma: no cover - compiled
    """The values ``sin_phi`` of eq. (18) can take per robot: left pair, right pair, both; shape (N, 3).

    Clipped to [-1, 1] as the reference clips before ``arcsin`` (the wrapper applies ``numpy.arcsin``).
    """
    n = r.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        _, sl, _ = _side(r[i], idx[0], idx[1], c[_SP_L], True, False, c)
        _, sr, _ = _side(r[i], idx[2], idx[3], c[_SP_R], False, False, c)
        out[i, 0] = min(max(0.0 + sl, -1.0), 1.0)
        out[i, 1] = min(max(0.0 + sr, -1.0), 1.0)
        out[i, 2] = min(max(((0.0 + sl) + sr) / 2.0, -1.0), 1.0)
    return out


@njit(cache=True)
def _measure(ri, tab, idx, mode, drop_l, drop_r, c):  # pragma: no cover - compiled
    """Eqs. (16)-(18) / (10) for one robot: ``(d_left, d_right, diff, phi, x_tilde, valid0, valid1, side_l, side_r)``."""
    vl, sl, ml = _side(ri, idx[0], idx[1], c[_SP_L], True, drop_l, c)
    vr, sr, mr = _side(ri, idx[2], idx[3], c[_SP_R], False, drop_r, c)
    use_l = vl and mode != _WALL_RIGHT
    use_r = vr and mode != _WALL_LEFT
    if use_l and use_r:
        sin_phi, phi = ((0.0 + sl) + sr) / 2.0, tab[2]
    elif use_l:
        sin_phi, phi = 0.0 + sl, tab[0]
    elif use_r:
        sin_phi, phi = 0.0 + sr, tab[1]
    else:
        sin_phi, phi = 0.0, 0.0
    phi_ok = use_l or use_r
    cos_phi = math.cos(phi)
    dl = ml + c[_XS_L] * sin_phi + c[_Y_L] * cos_phi if vl else c[_FAR_L]
    dr = mr + c[_XS_R] * sin_phi + c[_Y_R] * cos_phi if vr else c[_FAR_R]
    if mode == _CORRIDOR:
        x_ok = vl and vr
        x = (dr - dl) / 2 if x_ok else 0.0
        diff_d = c[_DIFF_D]
    elif mode == _WALL_LEFT:
        x_ok = vl
        x = c[_DWALL] - dl if x_ok else 0.0
        diff_d = c[_SP_L]
    else:
        x_ok = vr
        x = -(c[_DWALL] - dr) if x_ok else 0.0
        diff_d = c[_SP_R]
    return dl, dr, sin_phi * diff_d, (phi if phi_ok else 0.0), x, x_ok and phi_ok, phi_ok, vl, vr


@njit(cache=True)
def _covariance(phi, svl, svr, mode, sig, c):  # pragma: no cover - compiled
    """``(C00, C01, C11)``: ``sonar_covariance``'s closed form for one robot; ``sig`` the 4 pair readings' variances."""
    count = 0.0
    if mode != _WALL_RIGHT:
        count = count + (1.0 if svl else 0.0)
    if mode != _WALL_LEFT:
        count = count + (1.0 if svr else 0.0)
    inv_count = 1.0 / max(count, 1.0)
    sin_phi = math.sin(phi)
    cos_phi = max(math.cos(phi), 1e-6)
    tan_phi = sin_phi / cos_phi
    c00 = 0.0
    c01 = 0.0
    c11 = 0.0
    for side in range(2):
        sv = 1.0 if (svl if side == 0 else svr) else 0.0
        used = mode != (_WALL_RIGHT if side == 0 else _WALL_LEFT)
        w = (sv * inv_count) / (c[_SP_L] if side == 0 else c[_SP_R]) if used else 0.0
        sgn = -1.0 if side == 0 else 1.0
        for k in range(2):
            dsk = sgn * w if k == 0 else -sgn * w
            dphi = dsk / cos_phi
            if mode == _CORRIDOR:
                gx = c[_GX_A] - c[_GX_B] * tan_phi
                dx = 0.5 * ((0.5 if side == 1 else -0.5) * sv + gx * dsk)
            elif mode == _WALL_LEFT:
                dD = (0.5 * sv if side == 0 else 0.0) + (c[_XS_L] - c[_Y_L] * tan_phi) * dsk
                dx = -dD
            else:
                dD = (0.5 * sv if side == 1 else 0.0) + (c[_XS_R] - c[_Y_R] * tan_phi) * dsk
                dx = dD
            s2 = sig[2 * side + k]
            c00 = c00 + dx * dx * s2
            c01 = c01 + dx * dphi * s2
            c11 = c11 + dphi * dphi * s2
    return c00, c01, c11


@njit(cache=True)
def _front_wall(ri, front_idx, front_x, front_cos, c):  # pragma: no cover - compiled
    """A surface square to the path ahead: ``(ahead, d_front)`` (m, from the robot's centre)."""
    all_ok = True
    lo = math.inf
    hi = -math.inf
    for k in range(front_idx.shape[0]):
        v = ri[front_idx[k]]
        ok = _ok(v, c)
        ex = front_x[k] + (v if ok else 0.0) * front_cos[k]
        if ok:
            lo = min(lo, ex)
            hi = max(hi, ex)
        else:
            all_ok = False
    return all_ok and (hi - lo < c[_FRONT_SPREAD]), lo


@njit(cache=True)
def _switch_to(i, yo, Yo, x0, x1, x_std, rejects, locked, c):  # pragma: no cover - compiled
    """Restart robot ``i``'s filter at ``(x0, x1)``: ``x_tilde`` std ``x_std``, the heading's variance widened."""
    _, _, _, _, _, p11 = state_one(yo[i, 0], yo[i, 1], Yo[i, 0, 0], Yo[i, 0, 1], Yo[i, 1, 0], Yo[i, 1, 1])
    a = x_std * x_std
    d = p11 + c[_HEADING_VAR]
    det = a * d - 0.0 * 0.0
    q00, q01, q10, q11 = d / det, -0.0 / det, -0.0 / det, a / det
    yo[i, 0] = q00 * x0 + q01 * x1
    yo[i, 1] = q10 * x0 + q11 * x1
    Yo[i, 0, 0], Yo[i, 0, 1], Yo[i, 1, 0], Yo[i, 1, 1] = q00, q01, q10, q11
    locked[i] = False
    rejects[i, 0] = 0
    rejects[i, 1] = 0


@njit(cache=True)
def _ages(i, fresh, dt, age, interval, c):  # pragma: no cover - compiled
    """Each held reading's age (s) and reuse count (periods between its last two refreshes)."""
    for j in range(age.shape[1]):
        a = age[i, j]
        if fresh[i, j]:
            itv = np.rint((a + dt) / dt) if math.isfinite(a) else c[_REUSE]
            interval[i, j] = max(itv, 1.0)
            age[i, j] = 0.0
        else:
            age[i, j] = a + dt


@njit(cache=True)
def _foreign(st, x_prev0, p_prev00, width, c):  # pragma: no cover - compiled
    """Corridor, a locked robot: whether its left / right pair sees something the corridor cannot have there."""
    dl, dr, vl, vr = st[0], st[1], st[7], st[8]
    tol = c[_WTOL] + 3.0 * math.sqrt(max(p_prev00, 0.0))
    half = width / 2
    dev_l = dl - (half - x_prev0)
    dev_r = dr - (half + x_prev0)
    if vl and vr:
        wide = abs(dl + dr - width) > c[_WTOL]
        left_worse = abs(dev_l) >= abs(dev_r)
        return wide and left_worse and abs(dev_l) > tol, wide and (not left_worse) and abs(dev_r) > tol
    return vl and dev_l < -tol, vr and dev_r < -tol


@njit(cache=True)
def _track_width(i, st, width, wide, locked, ic, c):  # pragma: no cover - compiled
    """Corridor: track ``d_left + d_right``; returns whether ``x_tilde`` may be measured (``Estimator._track_width``)."""
    both = st[7] and st[8]
    w = st[0] + st[1]
    ok = both and abs(w - width[i]) <= c[_WTOL]
    if both and (not ok) and locked[i]:
        wide[i] = wide[i] + 1
    elif ok:
        wide[i] = 0
    lim = ic[_GATE_RESET_X]
    renew = lim > 0 and wide[i] >= lim
    if both and (ok or (not locked[i]) or renew):
        width[i] = 0.8 * width[i] + 0.2 * w if (locked[i] and not renew) else w
    if renew:
        wide[i] = 0
    return ok or renew or not locked[i]


@njit(cache=True)
def _fuzzy_product(st, follow, ic, c):  # pragma: no cover - compiled
    """Table 1's first input (m^2) from the valid sides (``Estimator._fuzzy_product``)."""
    dl, dr, vl, vr = st[0], st[1], st[7], st[8]
    if ic[_MODE] == _CORRIDOR:
        if vl and vr:
            return dl * dr
        if vl or vr:
            one = dl if vl else dr
            return one * one
        return c[_P_HI]
    if follow > 0:
        seen, d_side = vl, dl
    else:
        seen, d_side = vr, dr
    if not seen:
        return c[_P_HI]
    t = d_side / c[_TWO_DWALL]
    return c[_P_LO] * (t * t)


@njit(cache=True)
def _predict(i, x_prev, wheels, dt, r2, y, Y, yp, Yp, ic, c):  # pragma: no cover - compiled
    """Eqs. (19)-(20), (24) for robot ``i`` from its last estimate ``x_prev``; writes ``yp``, ``Yp``.

    Returns ``(x_odo0, x_odo1, u, P_pred00, P_pred01, P_pred10, P_pred11, phi_pred)`` (``phi_pred`` the heading of
    ``Y_pred^-1 y_pred``, what ``filter.x`` reads after the prediction).
    """
    v_l, v_r = wheels[i, 0], wheels[i, 1]
    u = (v_l + v_r) / 2
    w = (v_r - v_l) / c[_TRACK]
    exact = ic[_EXACT] == 1
    xo0, xo1 = odometry_one(x_prev[0], x_prev[1], u, w, dt, exact)
    f01 = jacobian01_one(x_prev[1], u, w, dt, exact)
    q00, q01, q11 = noise_one(x_prev[1], v_l, v_r, dt, c[_TRACK], c[_WHEEL_NOISE], c[_Q_TICK], c[_RADIUS_ERR],
                              c[_TRACK_ERR], c[_FLOOR_X], c[_FLOOR_PHI])
    yp[i, 0], yp[i, 1], Yp[i, 0, 0], Yp[i, 0, 1], Yp[i, 1, 0], Yp[i, 1, 1] = predict_one(
        y[i, 0], y[i, 1], Y[i, 0, 0], Y[i, 0, 1], Y[i, 1, 0], Y[i, 1, 1], 1.0, f01, 0.0, 1.0, q00 * r2, q01 * r2,
        q01 * r2, q11 * r2, xo0, xo1, True)
    _, xs1, p00, p01, p10, p11 = state_one(yp[i, 0], yp[i, 1], Yp[i, 0, 0], Yp[i, 0, 1], Yp[i, 1, 0], Yp[i, 1, 1])
    return xo0, xo1, u, p00, p01, p10, p11, xs1


@njit(cache=True)
def _valid(i, st, fresh, idx, phi_pred, consistent, follow, await_, turn, ic, c):  # pragma: no cover - compiled
    """Components the sonar may update (``Estimator._valid``); updates the re-acquisition flags. ``(v0, v1)``."""
    any_fresh = fresh[i, idx[0]] or fresh[i, idx[1]] or fresh[i, idx[2]] or fresh[i, idx[3]]
    if ic[_CORNER_SWITCH] == 1:
        if ic[_MODE] != _CORRIDOR:
            seen = st[7] if follow[i] > 0 else st[8]
            await_[i] = await_[i] and (seen or abs(phi_pred) >= c[_REACQ])
            if (not await_[i]) and seen:
                turn[i] = 0.0
        else:
            await_[i] = await_[i] and abs(phi_pred) >= c[_REACQ]
            if not await_[i]:
                turn[i] = 0.0
    ok = any_fresh and not await_[i]
    return st[5] and ok and consistent, st[6] and ok


@njit(cache=True)
def _reading_variances(ri, agei, intervali, idx, u, phi_odo, p_pred11, c):  # pragma: no cover - compiled
    """The four pair readings' variances (m^2), and their ``sqrt(.)**2`` as ``sonar_covariance`` squares its sigma."""
    sig2 = np.empty(4)
    sq = np.empty(4)
    s = math.sin(phi_odo)
    motion = s * s + p_pred11
    for k in range(4):
        j = idx[k]
        age = agei[j] if math.isfinite(agei[j]) else 0.0
        rv = ri[j] if math.isfinite(ri[j]) else 0.0
        a = max(c[_NOISE_REL] * rv, c[_SONAR_FLOOR])
        ua = u * age
        sig2[k] = a * a * intervali[j] + ua * ua * motion
        sd = math.sqrt(sig2[k])
        v = sd * sd
        sq[k] = 0.0 if (math.isnan(v) or v == math.inf) else v
    return sig2, sq


@njit(cache=True)
def _gate(i, nu0, nu1, R00, R11, pp, v0, v1, consistent, rejects, locked, ic, c):  # pragma: no cover - compiled
    """Per-component chi-square(1) gate with its counters (``Estimator._gate``): ``(rej0, rej1, reloc0, reloc1)``."""
    thr = c[_THRESHOLD]
    rej0 = v0 and (nu0 * nu0 / (pp[0] + R00) > thr) and locked[i]
    rej1 = v1 and (nu1 * nu1 / (pp[3] + R11) > thr) and locked[i]
    if rej0 and consistent:
        rejects[i, 0] += 1
    elif v0 and not rej0:
        rejects[i, 0] = 0
    if rej1:
        rejects[i, 1] += 1
    elif v1 and not rej1:
        rejects[i, 1] = 0
    gr, grx = ic[_GATE_RESET], ic[_GATE_RESET_X]
    reloc1 = rej1 and gr > 0 and rejects[i, 1] >= gr
    reloc0 = (rej0 and grx > 0 and rejects[i, 0] >= grx) or (reloc1 and rej0)
    return rej0, rej1, reloc0, reloc1


@njit(cache=True)
def _relocalise(i, nu0, nu1, reloc0, reloc1, pp, xo0, xo1, yp, Yp, rejects):  # pragma: no cover - compiled
    """Accept a persistently rejected component with the prior widened by its innovation (``Estimator._gate``)."""
    a = pp[0] + (nu0 * nu0 if reloc0 else 0.0)
    b = pp[1] + 0.0
    cc = pp[2] + 0.0
    d = pp[3] + (nu1 * nu1 if reloc1 else 0.0)
    det = a * d - b * cc
    q00, q01, q10, q11 = d / det, -b / det, -cc / det, a / det
    Yp[i, 0, 0], Yp[i, 0, 1], Yp[i, 1, 0], Yp[i, 1, 1] = q00, q01, q10, q11
    yp[i, 0] = q00 * xo0 + q01 * xo1
    yp[i, 1] = q10 * xo0 + q11 * xo1
    if reloc0:
        rejects[i, 0] = 0
    if reloc1:
        rejects[i, 1] = 0


@njit(cache=True)
def _one_sided(i, st, v0, v1, sig2, r1, width, locked, c):  # pragma: no cover - compiled
    """Corridor: ``x_tilde`` from one wall and the tracked width (``Estimator._one_sided_x``): ``(one, x, var)``."""
    vl, vr = st[7], st[8]
    one = (vl != vr) and locked[i] and v1 and not v0
    if not one:
        return False, 0.0, 0.0
    half = width[i] / 2
    x1 = half - st[0] if vl else st[1] - half
    var = ((sig2[0] * r1 + sig2[1] * r1) / 4.0 if vl else (sig2[2] * r1 + sig2[3] * r1) / 4.0) + c[_ONE_VAR]
    return True, x1, var


@njit(cache=True)
def _sonar_update(i, st, v0, v1, consistent, r, idx, age, interval, xo, pp, r1, width, follow, rejects,
                  locked, held, held_P, yp, Yp, fo, bo, ic, c):  # pragma: no cover - compiled
    """Covariance, one-sided ``x_tilde``, gate and the sonar's information (eq. 26) for robot ``i``.

    Writes the sonar state and masks into ``fo`` / ``bo``; returns ``(i0, i1, I00, I01, I10, I11)``.
    """
    xo0, xo1, u = xo[0], xo[1], xo[2]
    sig2, sq = _reading_variances(r[i], age[i], interval[i], idx, u, xo1, pp[3], c)
    mode = ic[_MODE]
    if mode != _CORRIDOR:
        mode = _WALL_LEFT if follow[i] > 0 else _WALL_RIGHT
    c00, c01, c11 = _covariance(st[3], st[7], st[8], mode, sq, c)
    R00, R01, R10, R11 = c00 * r1 + 1e-12, c01 * r1, c01 * r1, c11 * r1 + 1e-12
    x_tilde, sv0 = st[4], st[5]
    if ic[_MODE] == _CORRIDOR and ic[_ONE_SIDED] == 1:
        one, x1, var = _one_sided(i, st, v0, v1, sig2, r1, width, locked, c)
        if one:
            x_tilde, sv0, v0 = x1, True, True
            R00, R01, R10 = var, 0.0, 0.0
    fo[_XT, i], bo[_V0, i] = x_tilde, sv0
    phi = st[3]
    rej0 = rej1 = reloc0 = reloc1 = False
    if ic[_GATE] == 1 and (ic[_KIND] == _FUZZY or ic[_KIND] == _FIXED):
        nu0 = x_tilde - xo0 if v0 else 0.0
        nu1 = phi - xo1 if v1 else 0.0
        rej0, rej1, reloc0, reloc1 = _gate(i, nu0, nu1, R00, R11, pp, v0, v1, consistent, rejects, locked, ic, c)
        if reloc0 or reloc1:
            _relocalise(i, nu0, nu1, reloc0, reloc1, pp, xo0, xo1, yp, Yp, rejects)
            rej0 = rej0 and not reloc0
            rej1 = rej1 and not reloc1
    u0, u1 = v0 and not rej0, v1 and not rej1
    if u0 and u1:
        locked[i] = True
    bo[_U0, i], bo[_U1, i], bo[_J0, i], bo[_J1, i], bo[_L0, i], bo[_L1, i] = u0, u1, rej0, rej1, reloc0, reloc1
    if ic[_KIND] == _SONAR:  # hold the last valid measurement per component
        if v0:
            held[i, 0] = x_tilde
        if v1:
            held[i, 1] = phi
        Rm = ((R00, R01), (R10, R11))
        vv = (v0, v1)
        for a in range(2):
            for b in range(2):
                if vv[a] and vv[b]:
                    held_P[i, a, b] = Rm[a][b]
    return observation_one(x_tilde, phi, R00, R01, R10, R11, u0, u1)


@njit(cache=True)
def _wall_bookkeeping(i, r, idx, dt, followed, follow, turn, lost, end_seen, c):  # pragma: no cover - compiled
    """Wall modes: time since the followed wall was last seen; whether it was seen to end (front pair first)."""
    lost[i] = 0.0 if (followed or turn[i] != 0) else lost[i] + dt
    f0, f1 = (idx[0], idx[1]) if follow[i] == 1.0 else (idx[2], idx[3])
    a, b = r[i, f0], r[i, f1]
    near_a = math.isfinite(a) and a > c[_RMIN] and a < c[_NEAR_MAX]
    near_b = math.isfinite(b) and b > c[_RMIN] and b < c[_NEAR_MAX]
    end = (not near_a) and near_b
    end_seen[i] = False if followed else (end_seen[i] or end)


@njit(cache=True)
def _switch_corner(i, ri, st, yo, Yo, follow, turn, lost, end_seen, await_, rejects, locked, front, ic,
                   c):  # pragma: no cover - compiled
    """Wall modes: a wall ahead becomes the followed wall (concave corner), or round a wall's end (convex)."""
    xf1 = state_one(yo[i, 0], yo[i, 1], Yo[i, 0, 0], Yo[i, 0, 1], Yo[i, 1, 0], Yo[i, 1, 1])[1]
    tr = -follow[i]
    ahead, d_front = _front_wall(ri, front[0], front[1], front[2], c)
    was_lost = lost[i] >= c[_WALL_LOST]
    near = ahead and d_front <= c[_CORNER_REACH] and abs(xf1) < math.pi / 4
    concave = near and locked[i] and lost[i] == 0.0
    seen = st[7] if follow[i] > 0 else st[8]
    late = (tr * xf1 > c[_CORNER_FALLBACK]) and (not seen) and not was_lost
    convex = near and lost[i] > c[_FIRE_PERIOD] and ic[_N_GEOMS] == 2 and (not concave) and end_seen[i]
    if convex:
        tr = follow[i]
        follow[i] = -follow[i]
        lost[i] = 0.0
        turn[i] = tr
    concave = concave or convex
    if not (concave or late):
        return False
    d_use = d_front if concave else c[_DWALL]
    d_new = c[_DWALL] - d_use if follow[i] > 0 else -(c[_DWALL] - d_use)
    _switch_to(i, yo, Yo, d_new if concave else 0.0, xf1 - tr * math.pi / 2, c[_CORNER_X_STD] if concave else
               c[_INIT_X_STD], rejects, locked, c)
    if concave:
        await_[i] = True
        turn[i] = tr
    return True


@njit(cache=True)
def _opening(i, front, rear, side_ok, lim, counter):  # pragma: no cover - compiled
    """Count the periods a side has been open (no consistent pair, nothing within ``lim``); whether it is opening."""
    far = ((not math.isfinite(front)) or front >= lim) and ((not math.isfinite(rear)) or rear >= lim)
    counter[i] = counter[i] + 1 if ((not side_ok) and far) else 0
    return counter[i] > 0 or (not math.isfinite(front)) or front >= lim


@njit(cache=True)
def _switch_junction(i, ri, st, idx, yo, Yo, width, open_l, open_r, await_, turn, rejects, locked, front, ic,
                     c):  # pragma: no cover - compiled
    """Corridor: at an L-turn or T-junction take the branch (``Estimator._switch_junction``)."""
    xf1 = state_one(yo[i, 0], yo[i, 1], Yo[i, 0, 0], Yo[i, 0, 1], Yo[i, 1, 0], Yo[i, 1, 1])[1]
    ahead, d_front = _front_wall(ri, front[0], front[1], front[2], c)
    W = width[i]
    lim = min(W, c[_RMAX])
    open_left = _opening(i, ri[idx[0]], ri[idx[1]], st[7], lim, open_l)
    open_right = _opening(i, ri[idx[2]], ri[idx[3]], st[8], lim, open_r)
    some = open_l[i] >= ic[_CONFIRM] or open_r[i] >= ic[_CONFIRM]
    aligned = abs(xf1) < c[_HALF_VALIDITY]
    if not (ahead and some and d_front <= W / 2 + c[_JREACH] and aligned and not await_[i]):
        return False
    pref = 1.0 if ic[_BRANCH] == 1 else -1.0
    tr = pref if (open_left and open_right) else (1.0 if open_left else -1.0)
    half = W / 2
    _switch_to(i, yo, Yo, min(max(tr * (d_front - half), -W / 2), half), xf1 - tr * math.pi / 2, half, rejects,
               locked, c)
    await_[i] = True
    turn[i] = tr
    return True


@njit(cache=True)
def _switch_side(i, st_l, st_r, yo, Yo, follow, lost, await_, rejects, locked, c):  # pragma: no cover - compiled
    """Wall modes: the followed wall lost for ``wall_lost`` s and a wall on the other side: follow that one."""
    left = follow[i] > 0
    other = st_r if left else st_l
    if not (lost[i] >= c[_WALL_LOST] and other[5] and not await_[i]):
        return False
    follow[i] = -follow[i]
    _switch_to(i, yo, Yo, other[4], other[3], c[_INIT_X_STD], rejects, locked, c)
    lost[i] = 0.0
    return True


@njit(cache=True)
def _measure_robot(i, r, tab, idx, x_prev, p_prev00, width, follow, locked, ic, c):  # pragma: no cover - compiled
    """The sonar states of robot ``i``: ``(s, s_left, s_right)`` (``Estimator._measure`` and the foreign check)."""
    ri = r[i]
    mode = ic[_MODE]
    if mode == _CORRIDOR:
        s = _measure(ri, tab[i], idx, _CORRIDOR, False, False, c)
        if locked[i]:
            drop_l, drop_r = _foreign(s, x_prev[0], p_prev00, width[i], c)
            if drop_l or drop_r:
                s = _measure(ri, tab[i], idx, _CORRIDOR, drop_l, drop_r, c)
        return s, s, s
    s_l = _measure(ri, tab[i], idx, _WALL_LEFT, False, False, c)
    s_r = _measure(ri, tab[i], idx, _WALL_RIGHT, False, False, c)
    return (s_l if follow[i] > 0 else s_r), s_l, s_r


@njit(cache=True)
def _robot(i, r, fresh, wheels, dt, tab, y, Y, age, interval, held, held_P, rejects, locked, await_, turn, width,
           wide, follow, lost, end_seen, open_l, open_r, ic, c, idx, front, c1, c2, fo, bo, yo, Yo, yp,
           Yp):  # pragma: no cover - compiled
    """One period of robot ``i`` (``Estimator._step_reference`` for one row)."""
    _ages(i, fresh, dt, age, interval, c)
    x_prev = state_one(y[i, 0], y[i, 1], Y[i, 0, 0], Y[i, 0, 1], Y[i, 1, 0], Y[i, 1, 1])
    s, s_l, s_r = _measure_robot(i, r, tab, idx, x_prev, x_prev[2], width, follow, locked, ic, c)
    consistent = _track_width(i, s, width, wide, locked, ic, c) if ic[_MODE] == _CORRIDOR else True
    r1, r2 = 1.0, 1.0
    if ic[_KIND] == _FUZZY:
        r1, r2 = fuzzy_one(_fuzzy_product(s, follow[i], ic, c), s[2], c[_P_LO], c[_P_HI], c[_D_LO], c[_D_HI], c1, c2,
                           ic[_TNORM_MIN] == 1)
    pred = _predict(i, x_prev, wheels, dt, r2, y, Y, yp, Yp, ic, c)
    pp = (pred[3], pred[4], pred[5], pred[6])
    v0, v1 = _valid(i, s, fresh, idx, pred[7], consistent, follow, await_, turn, ic, c)
    fo[_DL, i], fo[_DR, i], fo[_DIFF, i], fo[_PHI, i] = s[0], s[1], s[2], s[3]
    bo[_V1, i], bo[_SVL, i], bo[_SVR, i] = s[6], s[7], s[8]
    fo[_XO0, i], fo[_XO1, i], fo[_R1, i], fo[_R2, i] = pred[0], pred[1], r1, r2
    info = _sonar_update(i, s, v0, v1, consistent, r, idx, age, interval, (pred[0], pred[1], pred[2]), pp,
                         r1, width, follow, rejects, locked, held, held_P, yp, Yp, fo, bo, ic, c)
    if ic[_KIND] == _FUZZY or ic[_KIND] == _FIXED:
        yo[i, 0], yo[i, 1] = yp[i, 0] + info[0], yp[i, 1] + info[1]
        Yo[i, 0, 0], Yo[i, 0, 1] = Yp[i, 0, 0] + info[2], Yp[i, 0, 1] + info[3]
        Yo[i, 1, 0], Yo[i, 1, 1] = Yp[i, 1, 0] + info[4], Yp[i, 1, 1] + info[5]
    else:
        yo[i, 0], yo[i, 1] = yp[i, 0], yp[i, 1]
        Yo[i, 0, 0], Yo[i, 0, 1], Yo[i, 1, 0], Yo[i, 1, 1] = Yp[i, 0, 0], Yp[i, 0, 1], Yp[i, 1, 0], Yp[i, 1, 1]
    _switches(i, r, s, s_l, s_r, idx, dt, yo, Yo, width, follow, turn, lost, end_seen, await_, open_l, open_r,
              rejects, locked, front, bo, ic, c)
    return info[2] + info[5]


@njit(cache=True)
def _switches(i, r, s, s_l, s_r, idx, dt, yo, Yo, width, follow, turn, lost, end_seen, await_, open_l, open_r,
              rejects, locked, front, bo, ic, c):  # pragma: no cover - compiled
    """Wall bookkeeping, then the corner / junction and side switches of robot ``i``; writes ``bo[switched]``."""
    mode, kind = ic[_MODE], ic[_KIND]
    if mode != _CORRIDOR:
        _wall_bookkeeping(i, r, idx, dt, s[7] if follow[i] > 0 else s[8], follow, turn, lost, end_seen, c)
    switched = False
    if ic[_CORNER_SWITCH] == 1 and kind != _SONAR:
        if mode != _CORRIDOR:
            switched = _switch_corner(i, r[i], s, yo, Yo, follow, turn, lost, end_seen, await_, rejects, locked,
                                      front, ic, c)
        elif ic[_BRANCH] != 2:
            switched = _switch_junction(i, r[i], s, idx, yo, Yo, width, open_l, open_r, await_, turn, rejects,
                                        locked, front, ic, c)
    if ic[_N_GEOMS] == 2 and kind != _SONAR:
        switched = _switch_side(i, s_l, s_r, yo, Yo, follow, lost, await_, rejects, locked, c) or switched
    bo[_SW, i] = switched
    bo[_WL, i] = lost[i] >= c[_WALL_LOST]


@njit(cache=True)
def estimator_step(r, fresh, wheels, dt, tab, y, Y, age, interval, held, held_P, rejects, locked, await_, turn,
                   width, wide, follow, lost, end_seen, open_l, open_r, ic, c, idx, front_idx, front_x, front_cos,
                   c1, c2):  # pragma: no cover - compiled
    """One period of the estimator for ``N`` robots (the compiled twin of ``Estimator._step_reference``).

    Parameters
    ----------
    r : ndarray, shape (N, n_sonar), m
        Held readings (validated; NaN never read).
    fresh : ndarray, shape (N, n_sonar), bool
    wheels : ndarray, shape (N, 2), m/s
    dt : float, s
    tab : ndarray, shape (N, 3), rad
        ``numpy.arcsin`` of :func:`pair_sines`.
    y, Y : ndarray, shapes (N, 2), (N, 2, 2)
        The filter's information vector and matrix (eqs. 22-23), read only.
    age, interval : ndarray, shape (N, n_sonar)
        The readings' ages (s) and reuse counts, updated in place.
    held, held_P : ndarray, shapes (N, 2), (N, 2, 2)
        The ``"sonar"`` estimator's held measurement, updated in place.
    rejects, locked, await_, turn, width, wide, follow, lost, end_seen, open_l, open_r : ndarray, shape (N,) or (N, 2)
        The estimator's per-robot state (``Estimator.reset``), updated in place.
    ic, c : ndarray
        The constants (:data:`INT_CONSTANTS`, :data:`FLOAT_CONSTANTS`).
    idx : ndarray, shape (4,), int
        The pairs' transducers: left front, left rear, right front, right rear.
    front_idx, front_x, front_cos : ndarray, shape (F,)
        The transducers that look ahead, their ``x`` (m) and the cosine of their heading.
    c1, c2 : ndarray, shape (4, 2)
        Table 1's consequent singletons of R1 and R2.

    Returns
    -------
    fo : ndarray, shape (12, N)
        :data:`FLOAT_FIELDS`.
    bo : ndarray, shape (12, N), bool
        :data:`BOOL_FIELDS`.
    P, y, Y, y_pred, Y_pred : ndarray, shapes (N, 2, 2), (N, 2), (N, 2, 2), (N, 2), (N, 2, 2)
        The estimate's covariance (the held one for the ``"sonar"`` estimator), the filter after the period and
        its prediction.
    """
    n = r.shape[0]
    fo = np.empty((12, n))
    bo = np.zeros((12, n), dtype=np.bool_)
    P = np.empty((n, 2, 2))
    yo = np.empty((n, 2))
    Yo = np.empty((n, 2, 2))
    yp = np.empty((n, 2))
    Yp = np.empty((n, 2, 2))
    front = (front_idx, front_x, front_cos)
    for i in range(n):
        tr_info = _robot(i, r, fresh, wheels, dt, tab, y, Y, age, interval, held, held_P, rejects, locked, await_,
                         turn, width, wide, follow, lost, end_seen, open_l, open_r, ic, c, idx, front, c1, c2, fo, bo,
                         yo, Yo, yp, Yp)
        x0, x1, p00, p01, p10, p11 = state_one(yo[i, 0], yo[i, 1], Yo[i, 0, 0], Yo[i, 0, 1], Yo[i, 1, 0], Yo[i, 1, 1])
        fo[_WS, i] = tr_info / (Yo[i, 0, 0] + Yo[i, 1, 1])
        if ic[_KIND] == _SONAR:
            x0, x1 = held[i, 0], held[i, 1]
            p00, p01, p10, p11 = held_P[i, 0, 0], held_P[i, 0, 1], held_P[i, 1, 0], held_P[i, 1, 1]
        fo[_X0, i], fo[_X1, i] = x0, x1
        P[i, 0, 0], P[i, 0, 1], P[i, 1, 0], P[i, 1, 1] = p00, p01, p10, p11
    return fo, bo, P, yo, Yo, yp, Yp
