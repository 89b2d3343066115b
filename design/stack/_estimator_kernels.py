"""The period of :class:`~corridornav.design.stack.estimator.Estimator` compiled: one numba kernel over N robots.

:func:`estimator_step` is the twin of the numpy reference ``Estimator._step_reference`` (which stays the oracle,
``EstimatorSettings(backend="reference")``): for each robot in turn, with scalar closed-form 2x2 algebra, it runs

1. the readings' ages and reuse counts;
2. the side pairs' sonar states (eqs. 16-18 / 10), the corridor's foreign-side check and re-measurement, the
   tracked width;
3. the fuzzy covariance factors of Table 1 and the odometric prediction (eqs. 19-20, 24) in information form;
4. the sonar covariance (first-order propagation through eqs. 16-18 / 10, scaled by R1), the one-sided ``x_tilde``,
   the chi-square gate with its relocalisation, the sonar's information (eq. 26) and the fusion (eqs. 27-28);
5. the wall-following bookkeeping, the wall-end test, and the corner, junction and side switches.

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

__all__ = ["BOOL_FIELDS", "FLOAT_CONSTANTS", "FLOAT_FIELDS", "INT_CONSTANTS", "estimator_step", "observation_ok",
           "pair_sines"]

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
    "product_lo", "product_hi", "diff_lo", "diff_hi", "max_heading",
)
(_RMIN, _RMAX, _SMAX, _SP_L, _SP_R, _XS_L, _XS_R, _Y_L, _Y_R, _FAR_L, _FAR_R, _DIFF_D, _GX_A, _GX_B, _DWALL, _TWO_DWALL,
 _NEAR_MAX, _NOISE_REL, _SONAR_FLOOR, _REUSE, _WTOL, _ONE_VAR, _THRESHOLD, _REACQ, _CORNER_REACH, _CORNER_FALLBACK,
 _HEADING_VAR, _CORNER_X_STD, _INIT_X_STD, _JREACH, _WALL_LOST, _FIRE_PERIOD, _HALF_VALIDITY, _FRONT_SPREAD, _TRACK,
 _WHEEL_NOISE, _Q_TICK, _RADIUS_ERR, _TRACK_ERR, _FLOOR_X, _FLOOR_PHI, _P_LO, _P_HI, _D_LO, _D_HI, _MAXH) = range(46)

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


# Rows of the scratch arrays passed between the stages (shape (len, N)): the previous estimate and P00, the body's
# speed, the predicted covariance and heading, the sonar information's trace; wall modes, each side's own state;
# the sonar states' covariance R; the wall ahead.
(_S_XP0, _S_XP1, _S_PP00, _S_U, _S_PQ00, _S_PQ01, _S_PQ10, _S_PQ11, _S_PHIP, _S_TI, _S_LX, _S_LP, _S_RX,
 _S_RP, _S_R00, _S_R01, _S_R10, _S_R11, _S_DF) = range(19)
_B_CONS, _B_VA0, _B_VA1, _B_LV, _B_RV, _B_AHEAD = range(6)

# Why stages: numba counts references to every array passed to a function (an atomic increment and decrement per
# argument, ~13 ns here, inlined or not), so helpers that take arrays must not be called per robot. Each stage is one
# loop over the robots that reads and writes the arrays; the per-robot arithmetic is in helpers of scalars and tuples.


@njit(cache=True, nogil=True, inline="always")
def _ok(v, rmin, rmax):  # pragma: no cover - compiled
    """A reading is valid: finite and strictly inside ``(range_min, range_max)``."""
    return math.isfinite(v) and v > rmin and v < rmax


@njit(cache=True, nogil=True, inline="always")
def _side(ra, rb, spacing, left, drop, rmin, rmax, smax):  # pragma: no cover - compiled
    """One side pair (eqs. 16-17): ``(valid, sin term, mean range)``, as ``sonar_state``'s closed form."""
    oka = (not drop) and _ok(ra, rmin, rmax)
    okb = (not drop) and _ok(rb, rmin, rmax)
    rsa = ra if oka else rmax
    rsb = rb if okb else rmax
    delta = rsa - rsb
    s = (-delta if left else delta) / spacing
    v = oka and okb and abs(s) <= smax
    return v, (s if v else 0.0), (rsa + rsb) / 2


@njit(cache=True, nogil=True, inline="always")
def _geometry(c):  # pragma: no cover - compiled
    """The constants of eqs. (16)-(18) as a tuple (passed to the per-robot helpers by value)."""
    return (c[_RMIN], c[_RMAX], c[_SMAX], c[_SP_L], c[_SP_R], c[_XS_L], c[_XS_R], c[_Y_L], c[_Y_R], c[_FAR_L],
            c[_FAR_R], c[_DIFF_D], c[_DWALL], c[_GX_A], c[_GX_B])


@njit(cache=True, nogil=True)
def observation_ok(r, wheels):  # pragma: no cover - compiled
    """Whether no reading is negative or infinite (NaN: never read) and every wheel speed is finite."""
    for i in range(r.shape[0]):
        for j in range(r.shape[1]):
            v = r[i, j]
            if v < 0.0 or v == math.inf:
                return False
        if not (math.isfinite(wheels[i, 0]) and math.isfinite(wheels[i, 1])):
            return False
    return True


@njit(cache=True, nogil=True)
def pair_sines(r, idx, c):  # pragma: no cover - compiled
    """The values ``sin_phi`` of eq. (18) can take per robot: left pair, right pair, both; shape (N, 3).

    Clipped to [-1, 1] as the reference clips before ``arcsin`` (the wrapper applies ``numpy.arcsin``).
    """
    n = r.shape[0]
    out = np.empty((n, 3))
    rmin, rmax, smax, sp_l, sp_r = c[_RMIN], c[_RMAX], c[_SMAX], c[_SP_L], c[_SP_R]
    for i in range(n):
        _, sl, _ = _side(r[i, idx[0]], r[i, idx[1]], sp_l, True, False, rmin, rmax, smax)
        _, sr, _ = _side(r[i, idx[2]], r[i, idx[3]], sp_r, False, False, rmin, rmax, smax)
        out[i, 0] = min(max(0.0 + sl, -1.0), 1.0)
        out[i, 1] = min(max(0.0 + sr, -1.0), 1.0)
        out[i, 2] = min(max(((0.0 + sl) + sr) / 2.0, -1.0), 1.0)
    return out


@njit(cache=True, nogil=True, inline="always")
def _measure(rd, tab, mode, drop_l, drop_r, g):  # pragma: no cover - compiled
    """Eqs. (16)-(18) / (10) for one robot from its 4 pair readings ``rd`` and ``asin`` table ``tab``.

    Returns ``(d_left, d_right, diff, phi, x_tilde, valid0, valid1, side_left, side_right)``.
    """
    rmin, rmax, smax, sp_l, sp_r, xs_l, xs_r, y_l, y_r, far_l, far_r, diff_d, d_wall = g[:13]
    vl, sl, ml = _side(rd[0], rd[1], sp_l, True, drop_l, rmin, rmax, smax)
    vr, sr, mr = _side(rd[2], rd[3], sp_r, False, drop_r, rmin, rmax, smax)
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
    dl = ml + xs_l * sin_phi + y_l * cos_phi if vl else far_l
    dr = mr + xs_r * sin_phi + y_r * cos_phi if vr else far_r
    if mode == _CORRIDOR:
        x_ok = vl and vr
        x = (dr - dl) / 2 if x_ok else 0.0
    elif mode == _WALL_LEFT:
        x_ok = vl
        x = d_wall - dl if x_ok else 0.0
        diff_d = sp_l
    else:
        x_ok = vr
        x = -(d_wall - dr) if x_ok else 0.0
        diff_d = sp_r
    return dl, dr, sin_phi * diff_d, (phi if phi_ok else 0.0), x, x_ok and phi_ok, phi_ok, vl, vr


@njit(cache=True, nogil=True, inline="always")
def _foreign(s, x_prev0, p_prev00, width, wtol):  # pragma: no cover - compiled
    """Corridor, a locked robot: whether its left / right pair sees something the corridor cannot have there."""
    dl, dr, vl, vr = s[0], s[1], s[7], s[8]
    tol = wtol + 3.0 * math.sqrt(max(p_prev00, 0.0))
    half = width / 2
    dev_l = dl - (half - x_prev0)
    dev_r = dr - (half + x_prev0)
    if vl and vr:
        wide = abs(dl + dr - width) > wtol
        left_worse = abs(dev_l) >= abs(dev_r)
        return wide and left_worse and abs(dev_l) > tol, wide and (not left_worse) and abs(dev_r) > tol
    return vl and dev_l < -tol, vr and dev_r < -tol


@njit(cache=True, nogil=True)
def _stage_measure(r, tab, idx, y, Y, width, follow, locked, ic, c, S, B, fo, bo):  # pragma: no cover - compiled
    """Stage 1: the previous estimate, the sonar states (``Estimator._measure``, ``_drop_foreign_sides``)."""
    g = _geometry(c)
    mode, wtol = ic[_MODE], c[_WTOL]
    for i in range(r.shape[0]):
        x0, x1, p00, _, _, _ = state_one(y[i, 0], y[i, 1], Y[i, 0, 0], Y[i, 0, 1], Y[i, 1, 0], Y[i, 1, 1])
        S[_S_XP0, i], S[_S_XP1, i], S[_S_PP00, i] = x0, x1, p00
        rd = (r[i, idx[0]], r[i, idx[1]], r[i, idx[2]], r[i, idx[3]])
        tb = (tab[i, 0], tab[i, 1], tab[i, 2])
        if mode == _CORRIDOR:
            s = _measure(rd, tb, _CORRIDOR, False, False, g)
            if locked[i]:
                drop_l, drop_r = _foreign(s, x0, p00, width[i], wtol)
                if drop_l or drop_r:
                    s = _measure(rd, tb, _CORRIDOR, drop_l, drop_r, g)
        else:
            s_l = _measure(rd, tb, _WALL_LEFT, False, False, g)
            s_r = _measure(rd, tb, _WALL_RIGHT, False, False, g)
            S[_S_LX, i], S[_S_LP, i], B[_B_LV, i] = s_l[4], s_l[3], s_l[5]
            S[_S_RX, i], S[_S_RP, i], B[_B_RV, i] = s_r[4], s_r[3], s_r[5]
            s = s_l if follow[i] > 0 else s_r
        fo[_DL, i], fo[_DR, i], fo[_DIFF, i], fo[_PHI, i], fo[_XT, i] = s[0], s[1], s[2], s[3], s[4]
        bo[_V0, i], bo[_V1, i], bo[_SVL, i], bo[_SVR, i] = s[5], s[6], s[7], s[8]


@njit(cache=True, nogil=True)
def _stage_ages(fresh, dt, age, interval, reuse):  # pragma: no cover - compiled
    """Each held reading's age (s) and reuse count (periods between its last two refreshes)."""
    for i in range(age.shape[0]):
        for j in range(age.shape[1]):
            a = age[i, j]
            if fresh[i, j]:
                itv = np.rint((a + dt) / dt) if math.isfinite(a) else reuse
                interval[i, j] = max(itv, 1.0)
                age[i, j] = 0.0
            else:
                age[i, j] = a + dt


@njit(cache=True, nogil=True, inline="always")
def _track_width(dl, dr, svl, svr, width, wide, locked, wtol, lim):  # pragma: no cover - compiled
    """Corridor: track ``d_left + d_right`` (``Estimator._track_width``): ``(consistent, width, wide)``."""
    both = svl and svr
    w = dl + dr
    ok = both and abs(w - width) <= wtol
    if both and (not ok) and locked:
        wide = wide + 1
    elif ok:
        wide = 0
    renew = lim > 0 and wide >= lim
    if both and (ok or (not locked) or renew):
        width = 0.8 * width + 0.2 * w if (locked and not renew) else w
    if renew:
        wide = 0
    return ok or renew or not locked, width, wide


@njit(cache=True, nogil=True, inline="always")
def _fuzzy_product(dl, dr, vl, vr, follow, mode, lo, hi, two_d_wall):  # pragma: no cover - compiled
    """Table 1's first input (m^2) from the valid sides (``Estimator._fuzzy_product``)."""
    if mode == _CORRIDOR:
        if vl and vr:
            return dl * dr
        if vl or vr:
            one = dl if vl else dr
            return one * one
        return hi
    seen, d_side = (vl, dl) if follow > 0 else (vr, dr)
    if not seen:
        return hi
    t = d_side / two_d_wall
    return lo * (t * t)


@njit(cache=True, nogil=True)
def _stage_predict(wheels, dt, y, Y, width, wide, locked, follow, ic, c, c1, c2, S, B, fo, bo, yp,
                   Yp):  # pragma: no cover - compiled
    """Stage 2: the tracked width, Table 1's factors, the odometric prediction (eqs. 19-20, 24) in information form."""
    mode, kind, lim, exact, use_min = ic[_MODE], ic[_KIND], ic[_GATE_RESET_X], ic[_EXACT] == 1, ic[_TNORM_MIN] == 1
    wtol, b = c[_WTOL], c[_TRACK]
    for i in range(wheels.shape[0]):
        dl, dr, svl, svr = fo[_DL, i], fo[_DR, i], bo[_SVL, i], bo[_SVR, i]
        consistent = True
        if mode == _CORRIDOR:
            consistent, width[i], wide[i] = _track_width(dl, dr, svl, svr, width[i], wide[i], locked[i], wtol, lim)
        B[_B_CONS, i] = consistent
        r1, r2 = 1.0, 1.0
        if kind == _FUZZY:
            p = _fuzzy_product(dl, dr, svl, svr, follow[i], mode, c[_P_LO], c[_P_HI], c[_TWO_DWALL])
            r1, r2 = fuzzy_one(p, fo[_DIFF, i], c[_P_LO], c[_P_HI], c[_D_LO], c[_D_HI], c1, c2, use_min)
        fo[_R1, i], fo[_R2, i] = r1, r2
        v_l, v_r = wheels[i, 0], wheels[i, 1]
        u = (v_l + v_r) / 2
        w = (v_r - v_l) / b
        x0, x1 = S[_S_XP0, i], S[_S_XP1, i]
        xo0, xo1 = odometry_one(x0, x1, u, w, dt, exact)
        f01 = jacobian01_one(x1, u, w, dt, exact)
        q00, q01, q11 = noise_one(x1, v_l, v_r, dt, b, c[_WHEEL_NOISE], c[_Q_TICK], c[_RADIUS_ERR], c[_TRACK_ERR],
                                  c[_FLOOR_X], c[_FLOOR_PHI])
        yp[i, 0], yp[i, 1], Yp[i, 0, 0], Yp[i, 0, 1], Yp[i, 1, 0], Yp[i, 1, 1] = predict_one(
            y[i, 0], y[i, 1], Y[i, 0, 0], Y[i, 0, 1], Y[i, 1, 0], Y[i, 1, 1], 1.0, f01, 0.0, 1.0, q00 * r2, q01 * r2,
            q01 * r2, q11 * r2, xo0, xo1, True)
        _, xs1, p00, p01, p10, p11 = state_one(yp[i, 0], yp[i, 1], Yp[i, 0, 0], Yp[i, 0, 1], Yp[i, 1, 0], Yp[i, 1, 1])
        fo[_XO0, i], fo[_XO1, i], S[_S_U, i], S[_S_PHIP, i] = xo0, xo1, u, xs1
        S[_S_PQ00, i], S[_S_PQ01, i], S[_S_PQ10, i], S[_S_PQ11, i] = p00, p01, p10, p11


@njit(cache=True, nogil=True)
def _stage_valid(fresh, idx, follow, await_, turn, ic, c, B, bo, S):  # pragma: no cover - compiled
    """Stage 3: the components the sonar may update (``Estimator._valid``); the re-acquisition after a switch."""
    mode, corner, reacq = ic[_MODE], ic[_CORNER_SWITCH] == 1, c[_REACQ]
    for i in range(fresh.shape[0]):
        any_fresh = fresh[i, idx[0]] or fresh[i, idx[1]] or fresh[i, idx[2]] or fresh[i, idx[3]]
        turned = abs(S[_S_PHIP, i]) >= reacq
        if corner and mode != _CORRIDOR:
            seen = bo[_SVL, i] if follow[i] > 0 else bo[_SVR, i]
            await_[i] = await_[i] and (seen or turned)
            if (not await_[i]) and seen:
                turn[i] = 0.0
        elif corner:
            await_[i] = await_[i] and (turned or not (bo[_SVL, i] and bo[_SVR, i]))
            if not await_[i]:
                turn[i] = 0.0
        ok = any_fresh and not await_[i]
        B[_B_VA0, i] = bo[_V0, i] and ok and B[_B_CONS, i]
        B[_B_VA1, i] = bo[_V1, i] and ok


@njit(cache=True, nogil=True, inline="always")
def _variance(rv, age, interval, u, motion, noise_rel, floor):  # pragma: no cover - compiled
    """A held reading's variance (m^2) and its ``sqrt(.)**2`` as ``sonar_covariance`` squares its sigma."""
    age = age if math.isfinite(age) else 0.0
    rv = rv if math.isfinite(rv) else 0.0
    a = max(noise_rel * rv, floor)
    ua = u * age
    sig2 = a * a * interval + ua * ua * motion
    sd = math.sqrt(sig2)
    v = sd * sd
    return sig2, (0.0 if (math.isnan(v) or v == math.inf) else v)


@njit(cache=True, nogil=True, inline="always")
def _covariance(phi, svl, svr, mode, sq, g):  # pragma: no cover - compiled
    """``(C00, C01, C11)``: ``sonar_covariance``'s closed form for one robot; ``sq`` the 4 pair readings' variances."""
    sp = (g[3], g[4])
    xs_l, xs_r, y_l, y_r, gx_a, gx_b = g[5], g[6], g[7], g[8], g[13], g[14]
    count = 0.0
    if mode != _WALL_RIGHT:
        count = count + (1.0 if svl else 0.0)
    if mode != _WALL_LEFT:
        count = count + (1.0 if svr else 0.0)
    inv_count = 1.0 / max(count, 1.0)
    sin_phi = math.sin(phi)
    cos_phi = max(math.cos(phi), 1e-6)
    tan_phi = sin_phi / cos_phi
    c00, c01, c11 = 0.0, 0.0, 0.0
    for side in range(2):
        sv = 1.0 if (svl if side == 0 else svr) else 0.0
        used = mode != (_WALL_RIGHT if side == 0 else _WALL_LEFT)
        w = (sv * inv_count) / sp[side] if used else 0.0
        sgn = -1.0 if side == 0 else 1.0
        for k in range(2):
            dsk = sgn * w if k == 0 else -sgn * w
            dphi = dsk / cos_phi
            if mode == _CORRIDOR:
                gx = gx_a - gx_b * tan_phi
                dx = 0.5 * ((0.5 if side == 1 else -0.5) * sv + gx * dsk)
            elif mode == _WALL_LEFT:
                dx = -((0.5 * sv if side == 0 else 0.0) + (xs_l - y_l * tan_phi) * dsk)
            else:
                dx = (0.5 * sv if side == 1 else 0.0) + (xs_r - y_r * tan_phi) * dsk
            s2 = sq[2 * side + k]
            c00 = c00 + dx * dx * s2
            c01 = c01 + dx * dphi * s2
            c11 = c11 + dphi * dphi * s2
    return c00, c01, c11


@njit(cache=True, nogil=True, inline="always")
def _gate(nu0, nu1, s0, s1, v0, v1, consistent, locked, n0, n1, thr, gr, grx, meas):  # pragma: no cover - compiled
    """Per-component chi-square(1) gate with its counters ``n0, n1`` (``Estimator._gate``); ``meas``: the predicted
    heading is within the pairs' range (no relocalisation otherwise).

    Returns ``(rejected0, rejected1, relocalise0, relocalise1, n0, n1)``.
    """
    rej0 = v0 and (nu0 * nu0 / s0 > thr) and locked
    rej1 = v1 and (nu1 * nu1 / s1 > thr) and locked
    if rej0 and consistent:
        n0 = n0 + 1
    elif v0 and not rej0:
        n0 = 0
    if rej1:
        n1 = n1 + 1
    elif v1 and not rej1:
        n1 = 0
    reloc1 = rej1 and gr > 0 and n1 >= gr
    reloc0 = ((rej0 and grx > 0 and n0 >= grx) or (reloc1 and rej0)) and meas
    return rej0, rej1, reloc0, reloc1 and meas, n0, n1


@njit(cache=True, nogil=True, inline="always")
def _widened(pp, nu0, nu1, reloc0, reloc1, xo0, xo1):  # pragma: no cover - compiled
    """The prediction with the relocalised components' variances widened by their innovations: ``(y, Y)`` as 6."""
    a = pp[0] + (nu0 * nu0 if reloc0 else 0.0)
    b = pp[1] + 0.0
    cc = pp[2] + 0.0
    d = pp[3] + (nu1 * nu1 if reloc1 else 0.0)
    det = a * d - b * cc
    q00, q01, q10, q11 = d / det, -b / det, -cc / det, a / det
    return q00 * xo0 + q01 * xo1, q10 * xo0 + q11 * xo1, q00, q01, q10, q11




@njit(cache=True, nogil=True)
def _stage_noise(r, idx, age, interval, width, follow, locked, ic, c, S, B, fo, bo):  # pragma: no cover - compiled
    """Stage 4: the readings' variances, the sonar states' covariance scaled by R1, the one-sided ``x_tilde``."""
    g = _geometry(c)
    mode, noise_rel, floor = ic[_MODE], c[_NOISE_REL], c[_SONAR_FLOOR]
    one_sided = mode == _CORRIDOR and ic[_ONE_SIDED] == 1
    for i in range(r.shape[0]):
        s = math.sin(fo[_XO1, i])
        motion = s * s + S[_S_PQ11, i]
        u = S[_S_U, i]
        j0, j1, j2, j3 = idx[0], idx[1], idx[2], idx[3]
        v0, q0 = _variance(r[i, j0], age[i, j0], interval[i, j0], u, motion, noise_rel, floor)
        v1, q1 = _variance(r[i, j1], age[i, j1], interval[i, j1], u, motion, noise_rel, floor)
        v2, q2 = _variance(r[i, j2], age[i, j2], interval[i, j2], u, motion, noise_rel, floor)
        v3, q3 = _variance(r[i, j3], age[i, j3], interval[i, j3], u, motion, noise_rel, floor)
        cov_mode = mode if mode == _CORRIDOR else (_WALL_LEFT if follow[i] > 0 else _WALL_RIGHT)
        svl, svr = bo[_SVL, i], bo[_SVR, i]
        c00, c01, c11 = _covariance(fo[_PHI, i], svl, svr, cov_mode, (q0, q1, q2, q3), g)
        r1 = fo[_R1, i]
        R00, R01, R11 = c00 * r1 + 1e-12, c01 * r1, c11 * r1 + 1e-12
        R10 = R01
        if one_sided and (svl != svr) and locked[i] and B[_B_VA1, i] and not B[_B_VA0, i]:  # Estimator._one_sided_x
            half = width[i] / 2
            fo[_XT, i] = half - fo[_DL, i] if svl else fo[_DR, i] - half
            var = (v0 * r1 + v1 * r1) / 4.0 if svl else (v2 * r1 + v3 * r1) / 4.0
            R00, R01, R10 = var + c[_ONE_VAR], 0.0, 0.0
            bo[_V0, i], B[_B_VA0, i] = True, True
        S[_S_R00, i], S[_S_R01, i], S[_S_R10, i], S[_S_R11, i] = R00, R01, R10, R11


@njit(cache=True, nogil=True)
def _stage_fuse(rejects, locked, held, held_P, yp, Yp, yo, Yo, ic, c, S, B, fo, bo):  # pragma: no cover - compiled
    """Stage 5: the gate and its relocalisation, the sonar's information (eq. 26), the fusion (eqs. 27-28)."""
    kind = ic[_KIND]
    gated = ic[_GATE] == 1 and kind in (_FUZZY, _FIXED)
    fused = kind in (_FUZZY, _FIXED)
    for i in range(yp.shape[0]):
        R00, R01, R10, R11 = S[_S_R00, i], S[_S_R01, i], S[_S_R10, i], S[_S_R11, i]
        v0, v1 = B[_B_VA0, i], B[_B_VA1, i]
        z0, z1 = fo[_XT, i], fo[_PHI, i]
        rej0, rej1, reloc0, reloc1 = False, False, False, False
        if gated:
            pp = (S[_S_PQ00, i], S[_S_PQ01, i], S[_S_PQ10, i], S[_S_PQ11, i])
            nu0 = z0 - fo[_XO0, i] if v0 else 0.0
            nu1 = z1 - fo[_XO1, i] if v1 else 0.0
            rej0, rej1, reloc0, reloc1, rejects[i, 0], rejects[i, 1] = _gate(
                nu0, nu1, pp[0] + R00, pp[3] + R11, v0, v1, B[_B_CONS, i], locked[i], rejects[i, 0], rejects[i, 1],
                c[_THRESHOLD], ic[_GATE_RESET], ic[_GATE_RESET_X], abs(fo[_XO1, i]) <= c[_MAXH] + 3.0 * math.sqrt(pp[3]))
            if reloc0 or reloc1:
                yp[i, 0], yp[i, 1], Yp[i, 0, 0], Yp[i, 0, 1], Yp[i, 1, 0], Yp[i, 1, 1] = _widened(
                    pp, nu0, nu1, reloc0, reloc1, fo[_XO0, i], fo[_XO1, i])
                if reloc0:
                    rejects[i, 0] = 0
                    rej0 = False
                if reloc1:
                    rejects[i, 1] = 0
                    rej1 = False
        u0, u1 = v0 and not rej0, v1 and not rej1
        locked[i] = locked[i] or (u0 and u1)
        bo[_U0, i], bo[_U1, i], bo[_J0, i], bo[_J1, i], bo[_L0, i], bo[_L1, i] = u0, u1, rej0, rej1, reloc0, reloc1
        if kind == _SONAR:  # hold the last valid measurement per component, and its covariance entries
            if v0:
                held[i, 0], held_P[i, 0, 0] = z0, R00
            if v1:
                held[i, 1], held_P[i, 1, 1] = z1, R11
            if v0 and v1:
                held_P[i, 0, 1], held_P[i, 1, 0] = R01, R10
        i0, i1, I00, I01, I10, I11 = observation_one(z0, z1, R00, R01, R10, R11, u0, u1)
        S[_S_TI, i] = I00 + I11
        if fused:
            i0, i1 = yp[i, 0] + i0, yp[i, 1] + i1
            I00, I01, I10, I11 = Yp[i, 0, 0] + I00, Yp[i, 0, 1] + I01, Yp[i, 1, 0] + I10, Yp[i, 1, 1] + I11
        else:
            i0, i1, I00, I01, I10, I11 = yp[i, 0], yp[i, 1], Yp[i, 0, 0], Yp[i, 0, 1], Yp[i, 1, 0], Yp[i, 1, 1]
        yo[i, 0], yo[i, 1], Yo[i, 0, 0], Yo[i, 0, 1], Yo[i, 1, 0], Yo[i, 1, 1] = i0, i1, I00, I01, I10, I11


@njit(cache=True, nogil=True, inline="always")
def _restart(y0, y1, a, b, cc, d, x0, x1, x_std, heading_var):  # pragma: no cover - compiled
    """The filter restarted at ``(x0, x1)`` (``Estimator._apply_switch``): ``x_tilde`` std ``x_std``, the heading's
    variance widened by ``heading_var``; ``(y, Y)`` as 6 from the current ``(y, Y)``."""
    p11 = state_one(y0, y1, a, b, cc, d)[5]
    a = x_std * x_std
    d = p11 + heading_var
    det = a * d - 0.0 * 0.0
    q00, q01, q10, q11 = d / det, -0.0 / det, -0.0 / det, a / det
    return q00 * x0 + q01 * x1, q10 * x0 + q11 * x1, q00, q01, q10, q11


@njit(cache=True, nogil=True, inline="always")
def _corner(xf1, ahead, d_front, follow, lost, locked, end_seen, seen, two_geoms, c):  # pragma: no cover - compiled
    """Wall modes (``Estimator._switch_corner``): ``(switched, concave, convex, turn, x_new0, x_new1, x_std)``.

    ``follow`` is the followed side before a convex corner flips it; ``turn`` the direction of the turn that
    follows. ``c`` is a tuple ``(d_wall, corner_reach, corner_fallback, wall_lost, fire_period, corner_x_std,
    initial_x_std)``.
    """
    d_wall, reach, fallback, wall_lost, fire_period, corner_x_std, initial_x_std = c
    tr = -follow
    near = ahead and d_front <= reach and abs(xf1) < math.pi / 4
    concave = near and locked and lost == 0.0
    late = (tr * xf1 > fallback) and (not seen) and not (lost >= wall_lost)
    convex = near and lost > fire_period and two_geoms and (not concave) and end_seen
    if convex:
        tr = follow
        follow = -follow
    concave = concave or convex
    d_use = d_front if concave else d_wall
    d_new = d_wall - d_use if follow > 0 else -(d_wall - d_use)
    return (concave or late, concave, convex, tr, d_new if concave else 0.0, xf1 - tr * math.pi / 2,
            corner_x_std if concave else initial_x_std)


@njit(cache=True, nogil=True, inline="always")
def _opening(front, rear, side_ok, lim, count):  # pragma: no cover - compiled
    """A side open (no consistent pair, nothing within ``lim``) for ``count`` periods; whether it is opening."""
    far = ((not math.isfinite(front)) or front >= lim) and ((not math.isfinite(rear)) or rear >= lim)
    count = count + 1 if ((not side_ok) and far) else 0
    return count, count > 0 or (not math.isfinite(front)) or front >= lim


@njit(cache=True, nogil=True)
def _stage_ahead(r, front_idx, front_x, front_cos, c, S, B):  # pragma: no cover - compiled
    """A surface square to the path ahead (``Estimator._front_wall``): ``B[ahead]``, ``S[d_front]`` (m, from the
    robot's centre)."""
    rmin, rmax, spread = c[_RMIN], c[_RMAX], c[_FRONT_SPREAD]
    for i in range(r.shape[0]):
        all_ok = True
        lo = math.inf
        hi = -math.inf
        for k in range(front_idx.shape[0]):
            v = r[i, front_idx[k]]
            ok = _ok(v, rmin, rmax)
            ex = front_x[k] + (v if ok else 0.0) * front_cos[k]
            if ok:
                lo = min(lo, ex)
                hi = max(hi, ex)
            else:
                all_ok = False
        B[_B_AHEAD, i] = all_ok and (hi - lo < spread)
        S[_S_DF, i] = lo


@njit(cache=True, nogil=True)
def _switch_to(i, yo, Yo, x0, x1, x_std, rejects, locked, heading_var):  # pragma: no cover - compiled
    """Restart robot ``i``'s filter at ``(x0, x1)`` (a switch: rare, so the array arguments' cost does not matter)."""
    yo[i, 0], yo[i, 1], Yo[i, 0, 0], Yo[i, 0, 1], Yo[i, 1, 0], Yo[i, 1, 1] = _restart(
        yo[i, 0], yo[i, 1], Yo[i, 0, 0], Yo[i, 0, 1], Yo[i, 1, 0], Yo[i, 1, 1], x0, x1, x_std, heading_var)
    locked[i] = False
    rejects[i, 0] = 0
    rejects[i, 1] = 0


@njit(cache=True, nogil=True)
def _stage_ends(r, fresh, eidx, track, width, gone, broke, ended, ic, c, bo):  # pragma: no cover - compiled
    """Per side, whether its wall was seen to end (``Estimator._track_wall_ends``): rows 0 left, 1 right of
    ``gone``, ``broke``, ``ended``; ``eidx`` the pairs' front and rear transducers (left front, left rear, right
    front, right rear); ``track`` which sides the reference tracks."""
    rmin, rmax, near_max = c[_RMIN], c[_RMAX], c[_NEAR_MAX]
    corridor = ic[_MODE] == _CORRIDOR
    for i in range(r.shape[0]):
        lim = min(width[i], rmax) if corridor else near_max
        for sd in range(2):
            if track[sd] == 0:
                continue
            f0, f1 = eidx[2 * sd], eidx[2 * sd + 1]
            valid = bo[_SVL, i] if sd == 0 else bo[_SVR, i]
            g = gone[sd, i]
            n0, n1 = _ok(r[i, f0], rmin, lim), _ok(r[i, f1], rmin, lim)
            rear_near = fresh[i, f1] and n1
            rear_far = fresh[i, f1] and not n1
            ended[sd, i] = False if valid else (ended[sd, i] or (g and (not broke[sd, i]) and rear_near))
            b = g and (broke[sd, i] or rear_far)
            lost = fresh[i, f0] and not n0
            back = fresh[i, f0] and n0
            broke[sd, i] = (not n1) if (lost and not g) else b
            gone[sd, i] = True if lost else (False if back else g)


@njit(cache=True, nogil=True)
def _stage_lost(dt, follow, turn, lost, bo):  # pragma: no cover - compiled
    """Wall modes: how long the followed wall has been lost (``Estimator._lost``, s)."""
    for i in range(follow.shape[0]):
        left = follow[i] > 0
        followed = bo[_SVL, i] if left else bo[_SVR, i]
        lost[i] = 0.0 if (followed or turn[i] != 0) else lost[i] + dt


@njit(cache=True, nogil=True)
def _stage_switch_corner(yo, Yo, follow, turn, lost, ended, await_, rejects, locked, ic, c, S, B,
                         bo):  # pragma: no cover - compiled
    """Wall modes: the corner switch (``Estimator._switch_corner``), after :func:`_stage_ends`."""
    cc = (c[_DWALL], c[_CORNER_REACH], c[_CORNER_FALLBACK], c[_WALL_LOST], c[_FIRE_PERIOD], c[_CORNER_X_STD],
          c[_INIT_X_STD])
    two_geoms = ic[_N_GEOMS] == 2
    for i in range(yo.shape[0]):
        left = follow[i] > 0
        followed = bo[_SVL, i] if left else bo[_SVR, i]
        end_seen = ended[0, i] if left else ended[1, i]
        xf1 = state_one(yo[i, 0], yo[i, 1], Yo[i, 0, 0], Yo[i, 0, 1], Yo[i, 1, 0], Yo[i, 1, 1])[1]
        sw, concave, convex, tr, x0, x1, x_std = _corner(xf1, B[_B_AHEAD, i], S[_S_DF, i], follow[i], lost[i],
                                                         locked[i], end_seen, followed, two_geoms, cc)
        if convex:
            follow[i] = -follow[i]
            lost[i] = 0.0
            turn[i] = tr
        if sw:
            _switch_to(i, yo, Yo, x0, x1, x_std, rejects, locked, c[_HEADING_VAR])
            bo[_SW, i] = True
        if concave:
            await_[i] = True
            turn[i] = tr


@njit(cache=True, nogil=True)
def _stage_junction(r, idx, yo, Yo, width, open_l, open_r, ended, diag, diag_sgn, diag_y, diag_sin, await_, turn,
                    rejects, locked, ic, c, S, B, bo):  # pragma: no cover - compiled
    """Corridor: at an L-turn or T-junction take the branch (``Estimator._switch_junction``); an open side counts where
    its wall was seen to end, the other pair sees its wall, or no diagonal transducer sees its wall running on
    (``Estimator._wall_runs_on``; ``diag`` the transducers, ``diag_sgn`` +1 left / -1 right, their ``y`` and
    ``sin(heading)``)."""
    rmin, rmax, confirm, half_validity, reach = c[_RMIN], c[_RMAX], ic[_CONFIRM], c[_HALF_VALIDITY], c[_JREACH]
    wtol = c[_WTOL]
    pref = 1.0 if ic[_BRANCH] == 1 else -1.0
    for i in range(yo.shape[0]):
        xf0, xf1 = state_one(yo[i, 0], yo[i, 1], Yo[i, 0, 0], Yo[i, 0, 1], Yo[i, 1, 0], Yo[i, 1, 1])[0:2]
        W = width[i]
        lim = min(W, rmax)
        open_l[i], is_l = _opening(r[i, idx[0]], r[i, idx[1]], bo[_SVL, i], lim, open_l[i])
        open_r[i], is_r = _opening(r[i, idx[2]], r[i, idx[3]], bo[_SVR, i], lim, open_r[i])
        runs_l = False
        runs_r = False
        for k in range(diag.shape[0]):
            v = r[i, diag[k]]
            ok = _ok(v, rmin, rmax)
            sg = diag_sgn[k]
            lateral = sg * (diag_y[k] + (v if ok else 0.0) * diag_sin[k])
            hit = ok and abs(lateral - (W / 2 - sg * xf0)) <= wtol
            if sg > 0:
                runs_l = runs_l or hit
            else:
                runs_r = runs_r or hit
        is_l = is_l and (ended[0, i] or bo[_SVR, i] or not runs_l)
        is_r = is_r and (ended[1, i] or bo[_SVL, i] or not runs_r)
        some = (open_l[i] >= confirm and is_l) or (open_r[i] >= confirm and is_r)
        d_front = S[_S_DF, i]
        if B[_B_AHEAD, i] and some and d_front <= W / 2 + reach and abs(xf1) < half_validity and not await_[i]:
            tr = pref if (is_l and is_r) else (1.0 if is_l else -1.0)
            half = W / 2
            _switch_to(i, yo, Yo, min(max(tr * (d_front - half), -W / 2), half), xf1 - tr * math.pi / 2, half,
                       rejects, locked, c[_HEADING_VAR])
            await_[i] = True
            turn[i] = tr
            bo[_SW, i] = True


@njit(cache=True, nogil=True)
def _stage_side(yo, Yo, follow, lost, await_, rejects, locked, c, S, B, bo):  # pragma: no cover - compiled
    """Wall modes, both pairs: the followed wall lost for ``wall_lost`` s and a wall on the other side: follow it."""
    wall_lost = c[_WALL_LOST]
    for i in range(yo.shape[0]):
        left = follow[i] > 0
        other_ok = B[_B_RV, i] if left else B[_B_LV, i]
        if lost[i] >= wall_lost and other_ok and not await_[i]:
            z0, z1 = (S[_S_RX, i], S[_S_RP, i]) if left else (S[_S_LX, i], S[_S_LP, i])
            follow[i] = -follow[i]
            _switch_to(i, yo, Yo, z0, z1, c[_INIT_X_STD], rejects, locked, c[_HEADING_VAR])
            lost[i] = 0.0
            bo[_SW, i] = True


@njit(cache=True, nogil=True)
def estimator_step(r, fresh, wheels, dt, tab, y, Y, age, interval, held, held_P, rejects, locked, await_, turn,
                   width, wide, follow, lost, gone, broke, ended, open_l, open_r, ic, c, idx, front_idx, front_x,
                   front_cos, c1, c2, eidx, track, diag, diag_sgn, diag_y, diag_sin):  # pragma: no cover - compiled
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
    age, interval, held, held_P, rejects, locked, await_, turn, width, wide, follow, lost, gone, broke, ended, open_l,
    open_r
        The estimator's per-robot state (:meth:`Estimator.reset`: the readings' ages (s) and reuse counts, the
        ``"sonar"`` estimator's held measurement, ...), updated in place.
    ic, c : ndarray
        The constants (:data:`INT_CONSTANTS`, :data:`FLOAT_CONSTANTS`).
    idx : ndarray, shape (4,), int
        The pairs' transducers: left front, left rear, right front, right rear.
    front_idx, front_x, front_cos : ndarray, shape (F,)
        The transducers that look ahead, their ``x`` (m) and the cosine of their heading.
    c1, c2 : ndarray, shape (4, 2)
        Table 1's consequent singletons of R1 and R2.
    eidx, track : ndarray, shape (4,), (2,), int
        The wall-end test's transducers (left front, left rear, right front, right rear) and which sides it tracks.
    diag, diag_sgn, diag_y, diag_sin : ndarray, shape (D,)
        The diagonal front transducers of the junction test (:func:`_stage_junction`).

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
    fo, bo = np.empty((12, n)), np.zeros((12, n), dtype=np.bool_)
    S, B = np.empty((19, n)), np.zeros((6, n), dtype=np.bool_)
    yo, Yo, yp, Yp = np.empty((n, 2)), np.empty((n, 2, 2)), np.empty((n, 2)), np.empty((n, 2, 2))
    mode, kind = ic[_MODE], ic[_KIND]
    switches = ic[_CORNER_SWITCH] == 1 and kind != _SONAR
    _stage_ages(fresh, dt, age, interval, c[_REUSE])
    _stage_measure(r, tab, idx, y, Y, width, follow, locked, ic, c, S, B, fo, bo)
    _stage_predict(wheels, dt, y, Y, width, wide, locked, follow, ic, c, c1, c2, S, B, fo, bo, yp, Yp)
    _stage_valid(fresh, idx, follow, await_, turn, ic, c, B, bo, S)
    _stage_noise(r, idx, age, interval, width, follow, locked, ic, c, S, B, fo, bo)
    _stage_fuse(rejects, locked, held, held_P, yp, Yp, yo, Yo, ic, c, S, B, fo, bo)
    if switches:
        _stage_ahead(r, front_idx, front_x, front_cos, c, S, B)
    if mode != _CORRIDOR:
        _stage_lost(dt, follow, turn, lost, bo)
    _stage_ends(r, fresh, eidx, track, width, gone, broke, ended, ic, c, bo)
    if mode != _CORRIDOR:
        if switches:
            _stage_switch_corner(yo, Yo, follow, turn, lost, ended, await_, rejects, locked, ic, c, S, B, bo)
    elif switches and ic[_BRANCH] != 2:
        _stage_junction(r, idx, yo, Yo, width, open_l, open_r, ended, diag, diag_sgn, diag_y, diag_sin, await_, turn,
                        rejects, locked, ic, c, S, B, bo)
    if ic[_N_GEOMS] == 2 and kind != _SONAR:
        _stage_side(yo, Yo, follow, lost, await_, rejects, locked, c, S, B, bo)
    P = np.empty((n, 2, 2))
    _stage_output(yo, Yo, held, held_P, lost, kind == _SONAR, c[_WALL_LOST], S, fo, bo, P)
    return fo, bo, P, yo, Yo, yp, Yp


@njit(cache=True, nogil=True)
def _stage_output(yo, Yo, held, held_P, lost, hold, wall_lost, S, fo, bo, P):  # pragma: no cover - compiled
    """The estimate ``(Y^-1 y, Y^-1)`` (the held one for the ``"sonar"`` estimator) and the sonar's share of Y."""
    for i in range(yo.shape[0]):
        x0, x1, p00, p01, p10, p11 = state_one(yo[i, 0], yo[i, 1], Yo[i, 0, 0], Yo[i, 0, 1], Yo[i, 1, 0], Yo[i, 1, 1])
        fo[_WS, i] = S[_S_TI, i] / (Yo[i, 0, 0] + Yo[i, 1, 1])
        if hold:
            x0, x1 = held[i, 0], held[i, 1]
            p00, p01, p10, p11 = held_P[i, 0, 0], held_P[i, 0, 1], held_P[i, 1, 0], held_P[i, 1, 1]
        fo[_X0, i], fo[_X1, i] = x0, x1
        P[i, 0, 0], P[i, 0, 1], P[i, 1, 0], P[i, 1, 1] = p00, p01, p10, p11
        bo[_WL, i] = lost[i] >= wall_lost
