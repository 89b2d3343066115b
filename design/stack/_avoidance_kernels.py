"""The period of :class:`~corridornav.design.stack.avoidance.Avoidance` compiled: numba stages over N robots.

:func:`avoidance_begin` and :func:`avoidance_end` are the twin of the numpy reference ``Avoidance.step`` (which stays
the oracle, ``AvoidanceSettings(backend="reference")``). Each stage is one loop over the robots, named after the
reference function it reproduces, with scalar per-robot arithmetic written in the reference's order of operations:

1. :func:`mask_and_force` - ``ObstacleSelector.mask``, eq. (12)'s ``force_magnitude`` on the obstacle echoes, the
   remembered-echo mask and the tie-break side;
2. ``legacy`` policy: :func:`legacy_side` - the forces and the first build's latch;
3. ``free-space`` policy: :func:`echo_points` (``Avoidance._echo_points``), :func:`refresh_memory` (the first half of
   ``Avoidance._forces_and_gaps`` with ``_move_points``), then in :func:`avoidance_end` :func:`forces` (eq. 12 with the
   remembered points and the points of the gaps), :func:`free_gaps`, :func:`near_side`, :func:`swing_hits`,
   :func:`governor` and :func:`free_space` (the side, ``Avoidance._free_space``);
4. :func:`impedance` - the exact step of eqs. (13)-(14), ``psi`` (eq. 15) and ``omega_p`` (eq. 11).

Only the robots with an obstacle in sight or in memory run the free-space stages (the reference's ``rows``); the
others keep their memory as the reference keeps it (ages advanced, points not moved).

Agreement to the last bit. numpy's ``sum`` over a row of 16 is pairwise (eight partial sums, then a tree):
:func:`_pairwise16` adds in that order. numpy's ``arctan2`` (a SIMD implementation on AVX-512 machines) and the C
library's ``atan2`` that numba calls differ in the last bit for about one argument in twelve, so the bearing of
a remembered point that pushes comes from numpy: :func:`avoidance_begin` returns those points (few, most periods
none), the wrapper applies ``numpy.arctan2`` and :func:`avoidance_end` reads the bearings in the same order. The
wall-contact test's incidence (``np.angle`` of a complex exponential, ``AvoidanceSettings.contact_depth``, off by
default) is computed by the wrapper in numpy as well. ``sin``, ``cos``, ``hypot`` and the four arithmetic operations
agree between numpy and numba on this machine (checked by ``tests/design/stack/test_avoidance_kernel.py``); the
constants that come from Python's ``math`` (``exp`` of the impedance step, ``tan``, ``hypot``) are computed by the
wrapper with Python's ``math``.

Constants come in ``c`` (float, indexed by :data:`FLOAT_CONSTANTS`) and ``ic`` (int, :data:`INT_CONSTANTS`); the ring's
tables in ``tab`` (float, shape (8, n_sonar): the transducers' x, y, heading, its cos and sin, the forward mask, and
the sines of the cone's edges, heading -+ validity_angle, all numpy's) and the
neighbour tables ``nbi`` (int, shape (3, n_sonar, D): index, real, counter-clockwise side) and ``nbb`` (float,
shape (n_sonar, D): unwrapped bearing). The per-robot state arrays are updated in place. The kernels do no
validation: the wrapper checks shapes and dtypes first and runs the reference otherwise.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["BOOL_FIELDS", "FLOAT_CONSTANTS", "FLOAT_FIELDS", "INT_CONSTANTS", "avoidance_begin", "avoidance_end"]

#: Names of the float constants, in the order of the array ``c`` (m, s, rad or dimensionless).
FLOAT_CONSTANTS = (
    "d_min", "d_max", "a", "b", "K", "k_psi", "gamma",  # the gains of eqs. (11)-(14)
    "range_max", "validity", "lane", "same_target", "memory_range", "memory_time", "pass_margin",
    "rear", "front", "half_width", "radius", "gap_ahead", "gap_hysteresis", "tie", "flip",
    "relatch_a",  # legacy: relatch a
    "decide_ak", "relatch_ak",  # free-space: decide a / K, relatch a / K
    "stuck_time", "swing_margin", "stop_range", "slow_span",  # slow_range - stop_range
    "corner",  # hypot(front, half_width), Python's math
    "reach_tan",  # tan(min(a / K, 1.5)), Python's math
    "contact_depth", "contact_lateral",
    "gap_behind",  # the gaps' surfaces begin this far behind the obstacle's nearest point (inf: at -rear)
    "reroute",  # a latched side yields to a gap wider by this (inf: only when its own gap is too narrow)
)
(_DMIN, _DMAX, _A, _B, _K, _KPSI, _GAMMA, _RMAX, _VALID, _LANE, _SAME, _MEMR, _MEMT, _PASS, _REAR, _FRONT, _HW, _RADIUS,
 _AHEAD, _HYST, _TIE, _FLIP, _RELATCH_A, _DECIDE_AK, _RELATCH_AK, _STUCK, _SWING, _STOP, _SPAN, _CORNER, _REACH_TAN,
 _CDEPTH, _CLAT, _BEHIND, _REROUTE) = range(35)

#: Names of the int constants, in the order of the array ``ic``.
INT_CONSTANTS = ("legacy", "keep_near", "swing", "slow", "samples")
_LEGACY, _KEEP_NEAR, _SWING_ON, _SLOW_ON, _SAMPLES = range(5)

#: Rows of the float output ``fo`` (shape (len, N)).
FLOAT_FIELDS = ("psi", "omega_p", "x_a", "f_t", "f_r", "gap_left", "gap_right", "speed")
_PSI, _OMEGA_P, _XA, _FT, _FR, _GL, _GR, _SPEED = range(8)
#: Rows of the bool output ``bo`` (shape (len, N)).
BOOL_FIELDS = ("obstacle", "remembered", "swing_refused")
_OBSTACLE, _REMEMBERED, _REFUSED = range(3)

# Rows of the ring table ``tab``.
_TX, _TY, _TBETA, _TCOS, _TSIN, _TFWD, _TSLO, _TSHI = range(8)
# Rows of the per-robot float scratch ``sn`` (shape (len, N)) and bool scratch ``bn``.
_S_TIE, _S_NEAR_SIDE = range(2)
_B_ROW, _B_VIRT, _B_NEAR, _B_FRONT, _B_HIT_L, _B_HIT_R = range(6)
# Planes of the (N, n_sonar) float scratch ``sm``: forces, echo points and their lateral extents.
_M_F, _M_EX, _M_EY, _M_LO, _M_HI, _M_DV = range(6)
# Planes of the (N, n_sonar) bool scratch ``bm``.
_M_OBST, _M_SEEN, _M_ECHO, _M_PUSH = range(4)
# Planes of the (N, 2 n_sonar) scratch of the points of the gaps: echo points then remembered points.
_P_X, _P_Y, _P_LO, _P_HI = range(4)
_P_SURF, _P_OB, _P_WIT = range(3)

# Why stages: numba counts references to every array passed to a function (an atomic increment and decrement per
# argument), so the helpers called per robot or per point take scalars only; each stage is one loop over the robots.


@njit(cache=True, nogil=True, inline="always")
def _sign(x):  # pragma: no cover - compiled
    """``numpy.sign`` of a float: -1, 0, 1, or NaN."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return x  # 0 (keeping its sign, as numpy) or NaN


@njit(cache=True, nogil=True, inline="always")
def _nmin(a, b):  # pragma: no cover - compiled
    """``numpy.minimum`` of two floats (NaN propagates)."""
    if a < b or a != a:
        return a
    return b


@njit(cache=True, nogil=True, inline="always")
def _nmax(a, b):  # pragma: no cover - compiled
    """``numpy.maximum`` of two floats (NaN propagates)."""
    if a > b or a != a:
        return a
    return b


@njit(cache=True, nogil=True, inline="always")
def _clip(x, lo, hi):  # pragma: no cover - compiled
    """``numpy.clip`` of a float."""
    return _nmin(_nmax(x, lo), hi)


@njit(cache=True, nogil=True, inline="always")
def _force(d, d_min, d_max, a, b):  # pragma: no cover - compiled
    """Eq. (12) as ``force_magnitude``: ``a - b (d - d_min)^2`` clipped, 0 beyond ``d_max`` or for no echo."""
    if not (math.isfinite(d) and d <= d_max):
        return 0.0
    dc = _clip(d, d_min, d_max) - d_min
    return _nmax(a - b * (dc * dc), 0.0)


@njit(cache=True, nogil=True)
def _pairwise16(v, n):  # pragma: no cover - compiled
    """``numpy.sum`` of the first ``n`` (8 <= n <= 128) entries of ``v`` in numpy's pairwise order."""
    r0, r1, r2, r3, r4, r5, r6, r7 = v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7]
    i = 8
    while i < n - n % 8:
        r0 += v[i]
        r1 += v[i + 1]
        r2 += v[i + 2]
        r3 += v[i + 3]
        r4 += v[i + 4]
        r5 += v[i + 5]
        r6 += v[i + 6]
        r7 += v[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += v[i]
        i += 1
    return 0.0 + res


@njit(cache=True, nogil=True)
def _row_sum(v, n):  # pragma: no cover - compiled
    """``numpy.sum`` of a row of ``n`` entries (0.0 plus the sequential sum below 8, pairwise from 8)."""
    if n >= 8:
        return _pairwise16(v, n)
    res = -0.0
    for i in range(n):
        res += v[i]
    return 0.0 + res


@njit(cache=True, nogil=True)
def mask_and_force(r, x_tilde, prefer, has_prefer, c, tab, sm, bm, sn, bn, mem):  # pragma: no cover - compiled
    """``ObstacleSelector.mask``, the obstacle echoes' force (eq. 12), the echoes to remember, the tie-break side.

    Writes ``sm[_M_F]``, ``bm[_M_OBST]``, ``bm[_M_SEEN]``, ``sn[_S_TIE]`` and ``bn[_B_ROW]`` (the robots with an
    obstacle in sight or in memory). Returns whether any robot has one.
    """
    n, m = r.shape
    d_min, d_max, a, b = c[_DMIN], c[_DMAX], c[_A], c[_B]
    rmax, lane, memr = c[_RMAX], c[_LANE], c[_MEMR]
    any_row = False
    for i in range(n):
        row = False
        for j in range(m):
            v = r[i, j]
            ok = math.isfinite(v) and v < rmax
            rr = v if ok else 0.0
            ex = tab[_TX, j] + rr * tab[_TCOS, j]
            ey = tab[_TY, j] + rr * tab[_TSIN, j]
            sel = ok and tab[_TFWD, j] != 0.0 and ex > 0.0 and abs(ey) <= lane
            ob = sel and v <= d_max
            se = sel and v <= memr
            bm[_M_OBST, i, j] = ob
            bm[_M_SEEN, i, j] = se
            sm[_M_F, i, j] = _force(v, d_min, d_max, a, b) if ob else 0.0
            row = row or ob or se or mem[i, j]
        bn[_B_ROW, i] = row
        any_row = any_row or row
        x = x_tilde[i]
        tie = -_sign(x) + (1.0 if x == 0.0 else 0.0)  # toward the centre line, left at 0
        if has_prefer:
            p = prefer[i]
            if p != 0.0:
                tie = _sign(p)
        sn[_S_TIE, i] = tie
    return any_row


@njit(cache=True, nogil=True)
def legacy_side(c, tab, sm, bm, sn, x_a, side, fo, bo):  # pragma: no cover - compiled
    """``Avoidance._legacy_side`` with its forces: the strongest longitudinal push, ``f_r``, the latch."""
    n, m = sm.shape[1], sm.shape[2]
    a, tie_k, flip, relatch = c[_A], c[_TIE], c[_FLIP], c[_RELATCH_A]
    terms = np.empty(m)
    for i in range(n):
        f_t = 0.0
        obstacle = False
        for j in range(m):
            f = sm[_M_F, i, j]
            f_t = _nmax(f_t, f * tab[_TCOS, j])
            terms[j] = f * tab[_TSIN, j]
            obstacle = obstacle or bm[_M_OBST, i, j]
        f_t = _clip(f_t, 0.0, a)
        f_r = -_row_sum(terms, m)
        s = side[i]
        starting = s == 0.0 or x_a[i] <= relatch
        sg = _sign(f_r)
        side_new = sg if abs(f_r) > tie_k * f_t else sn[_S_TIE, i]
        strong_flip = abs(f_r) > flip * a and sg != s
        if f_t > 0.0 and (starting or strong_flip):
            side[i] = side_new
        fo[_FT, i], fo[_FR, i] = f_t, f_r
        fo[_GL, i], fo[_GR, i], fo[_SPEED, i] = 0.0, 0.0, 1.0
        bo[_OBSTACLE, i], bo[_REMEMBERED, i], bo[_REFUSED, i] = obstacle, False, False


@njit(cache=True, nogil=True)
def echo_points(r, c, tab, nbi, nbb, sm, bm, bn):  # pragma: no cover - compiled
    """``Avoidance._echo_points`` for the robots with an obstacle: echo points, echoes, lateral extents.

    A transducer without an echo is its own position (``rr = 0``); a cone edge no neighbour moves, and the axis of a
    point no neighbour agrees with, take their sines and cosines from ``tab`` (numpy's, as the reference computes).
    """
    n, m = r.shape
    depth = nbi.shape[2]
    rmax, v, tol = c[_RMAX], c[_VALID], c[_SAME]
    half_pi = np.pi / 2
    for i in range(n):
        if not bn[_B_ROW, i]:
            continue
        for j in range(m):
            x = r[i, j]
            bm[_M_ECHO, i, j] = math.isfinite(x) and x < rmax
        for j in range(m):
            px, py = tab[_TX, j], tab[_TY, j]
            if not bm[_M_ECHO, i, j]:  # rr = 0: the point is the transducer, its extent nil
                sm[_M_EX, i, j], sm[_M_EY, i, j], sm[_M_LO, i, j], sm[_M_HI, i, j] = px, py, py, py
                continue
            rr = r[i, j]
            beta = tab[_TBETA, j]
            total, count = beta, 1.0
            lo, hi = beta - v, beta + v
            amin, amax = beta, beta
            new_lo, new_hi = False, False
            for d in range(depth):  # the neighbours in the pairs' order: the sums are those of one pair at a time
                k = nbi[0, j, d]
                rk = r[i, k] if bm[_M_ECHO, i, k] else 0.0
                if nbi[1, j, d] != 0 and bm[_M_ECHO, i, k] and abs(rr - rk) <= tol:
                    bk = nbb[j, d]
                    total += bk
                    count += 1.0
                    lo = _nmax(lo, bk - v)
                    hi = _nmin(hi, bk + v)
                    amin = _nmin(amin, bk)
                    amax = _nmax(amax, bk)
                    new_lo, new_hi = True, True
            for d in range(depth):
                k = nbi[0, j, d]
                rk = r[i, k] if bm[_M_ECHO, i, k] else 0.0
                if nbi[1, j, d] != 0 and not (bm[_M_ECHO, i, k] and rk <= rr + tol):
                    bk = nbb[j, d]
                    if nbi[2, j, d] != 0:
                        hi = _nmin(hi, _nmax(bk - v, beta))
                        new_hi = True
                    else:
                        lo = _nmax(lo, _nmin(bk + v, beta))
                        new_lo = True
            if lo > hi:
                lo, hi = amin, amax
                new_lo, new_hi = True, True
            s_lo = math.sin(lo) if new_lo else tab[_TSLO, j]
            s_hi = math.sin(hi) if new_hi else tab[_TSHI, j]
            if count > 1.0:
                mean_bearing = total / count
                c_mb, s_mb = math.cos(mean_bearing), math.sin(mean_bearing)
            else:  # total / 1 = the axis
                c_mb, s_mb = tab[_TCOS, j], tab[_TSIN, j]
            y0, y1 = py + rr * s_lo, py + rr * s_hi
            up = lo < half_pi and hi > half_pi
            down = lo < -half_pi and hi > -half_pi
            sm[_M_LO, i, j] = py - rr if down else _nmin(y0, y1)
            sm[_M_HI, i, j] = py + rr if up else _nmax(y0, y1)
            sm[_M_EX, i, j] = px + rr * c_mb
            sm[_M_EY, i, j] = py + rr * s_mb


@njit(cache=True, nogil=True)
def refresh_memory(dt, u_m, w_m, has_motion, c, sm, bm, bn, mx, my, mem, age, mlo, mhi, push_x, push_y):  # pragma: no cover
    """``_move_points`` and the memory's refresh of ``Avoidance._forces_and_gaps``; the pushing points listed.

    Every robot's ages advance by ``dt``; the robots with an obstacle move their points with the measured motion
    (exact arc), take this period's echo points, forget the passed, the out-of-lane and the old ones. The remembered
    points no transducer sees now that are ahead of the front edge push (``bm[_M_PUSH]``): their ``(x, y)`` are
    appended to ``push_x``, ``push_y`` in the robots' and transducers' order for numpy's ``arctan2``; returns their
    number.
    """
    n, m = mx.shape
    behind, lane, memt, front, radius = -(c[_REAR] + c[_PASS]), c[_LANE], c[_MEMT], c[_FRONT], c[_RADIUS]
    count = 0
    for i in range(n):
        for j in range(m):
            age[i, j] += dt
        if not bn[_B_ROW, i]:
            continue
        moving = has_motion
        cth = sth = dx = dy = 0.0
        if moving:
            u, w = u_m[i], w_m[i]
            th = w * dt
            if abs(th) < 1e-9:
                dx, dy = u * dt, 0.5 * u * dt * th
            else:
                dx, dy = u / w * math.sin(th), u / w * (1.0 - math.cos(th))
            cth, sth = math.cos(th), math.sin(th)
        for j in range(m):
            x, y = mx[i, j], my[i, j]
            if moving:
                qx, qy = x - dx, y - dy
                x, y = cth * qx + sth * qy, -sth * qx + cth * qy
            seen = bm[_M_SEEN, i, j]
            if seen:
                x, y = sm[_M_EX, i, j], sm[_M_EY, i, j]
                mlo[i, j] = sm[_M_EY, i, j] - sm[_M_LO, i, j]
                mhi[i, j] = sm[_M_HI, i, j] - sm[_M_EY, i, j]
                age[i, j] = 0.0
            keep = (mem[i, j] or seen) and x > behind and abs(y) <= lane and age[i, j] <= memt
            mx[i, j], my[i, j], mem[i, j] = x, y, keep
            push = keep and not bm[_M_OBST, i, j] and x > front
            bm[_M_PUSH, i, j] = push
            sm[_M_DV, i, j] = _nmax(math.hypot(x, y) - radius, 0.0)
            if push:
                push_x[count], push_y[count] = x, y
                count += 1
    return count


@njit(cache=True, nogil=True)
def avoidance_begin(r, x_tilde, prefer, has_prefer, dt, u_m, w_m, has_motion, c, ic, tab, nbi, nbb, sm, bm, sn, bn,
                    x_a, side, mx, my, mem, age, mlo, mhi, push_x, push_y):  # pragma: no cover - compiled
    """The period up to the remembered points' bearings; returns ``(fo, bo, n_push)``.

    ``legacy``: the whole period but the impedance step. ``free-space``: the echoes, the echo points and the memory
    (the bearings of the ``n_push`` points listed in ``push_x``, ``push_y`` are the wrapper's, numpy's ``arctan2``).
    """
    n = r.shape[0]
    fo = np.empty((len(FLOAT_FIELDS), n))
    bo = np.empty((len(BOOL_FIELDS), n), dtype=np.bool_)
    any_row = mask_and_force(r, x_tilde, prefer, has_prefer, c, tab, sm, bm, sn, bn, mem)
    if ic[_LEGACY] != 0:
        legacy_side(c, tab, sm, bm, sn, x_a, side, fo, bo)
        return fo, bo, 0
    if any_row:
        echo_points(r, c, tab, nbi, nbb, sm, bm, bn)
    return fo, bo, refresh_memory(dt, u_m, w_m, has_motion, c, sm, bm, bn, mx, my, mem, age, mlo, mhi, push_x, push_y)


@njit(cache=True, nogil=True)
def forces(c, tab, sm, bm, bn, mx, my, mem, mlo, mhi, push_b, fo, bo, pf, pb):  # pragma: no cover - compiled
    """Eq. (12) with the remembered points (``Avoidance._forces_and_gaps``): ``f_t``, ``f_r``, the points of the gaps.

    ``push_b``: numpy's bearings of the pushing points, in :func:`refresh_memory`'s order. Fills ``pf`` (x, y, lateral
    extents) and ``pb`` (surface, obstacle) with the echo points then the remembered points.
    """
    n, m = mx.shape
    d_min, d_max, a, b, front = c[_DMIN], c[_DMAX], c[_A], c[_B], c[_FRONT]
    t_echo, t_virt = np.empty(m), np.empty(m)
    k = 0
    for i in range(n):
        obstacle = False
        for j in range(m):
            obstacle = obstacle or bm[_M_OBST, i, j]
        bo[_OBSTACLE, i] = obstacle
        if not bn[_B_ROW, i]:
            bn[_B_VIRT, i] = bn[_B_NEAR, i] = bn[_B_FRONT, i] = False
            fo[_FT, i] = fo[_FR, i] = 0.0
            continue
        ft_e, ft_v = 0.0, 0.0
        virt_any, near_any, front_any = False, False, False
        for j in range(m):
            f = sm[_M_F, i, j]
            ft_e = _nmax(ft_e, f * tab[_TCOS, j])
            t_echo[j] = f * tab[_TSIN, j]
            x, y, d_v = mx[i, j], my[i, j], sm[_M_DV, i, j]
            t_virt[j] = 0.0
            if bm[_M_PUSH, i, j]:
                f_v, bearing = _force(d_v, d_min, d_max, a, b), push_b[k]
                k += 1
                ft_v = _nmax(ft_v, f_v * math.cos(bearing))
                t_virt[j] = f_v * math.sin(bearing)
            virt_any = virt_any or (mem[i, j] and not bm[_M_OBST, i, j])
            near = mem[i, j] and d_v <= d_max
            near_any = near_any or near
            ob_e = bm[_M_OBST, i, j] and sm[_M_EX, i, j] > front
            ob_v = near and x > front
            front_any = front_any or ob_e or ob_v
            ey = sm[_M_EY, i, j]
            pf[_P_X, i, j], pf[_P_Y, i, j] = sm[_M_EX, i, j], ey
            pf[_P_LO, i, j], pf[_P_HI, i, j] = sm[_M_LO, i, j], sm[_M_HI, i, j]
            pb[_P_SURF, i, j], pb[_P_OB, i, j] = bm[_M_ECHO, i, j], ob_e
            pf[_P_X, i, m + j], pf[_P_Y, i, m + j] = x, y
            pf[_P_LO, i, m + j], pf[_P_HI, i, m + j] = y - mlo[i, j], y + mhi[i, j]
            pb[_P_SURF, i, m + j], pb[_P_OB, i, m + j] = mem[i, j], ob_v
        fo[_FT, i] = _clip(_nmax(ft_e, ft_v), 0.0, a)
        fo[_FR, i] = -_row_sum(t_echo, m) - _row_sum(t_virt, m)
        bn[_B_VIRT, i], bn[_B_NEAR, i], bn[_B_FRONT, i] = virt_any, near_any, front_any


@njit(cache=True, nogil=True, inline="always")
def _near_side(has, o_lo, o_hi, x_near, front, half_width, reach_tan):  # pragma: no cover - compiled
    """The side of the robot's axis the whole obstacle is on (+1 right of it, -1 left, 0), if crossing it is out of reach.

    As ``Avoidance._forces_and_gaps``: 0 where the obstacle straddles the axis, or where the lateral shift that takes
    the footprint's far edge past the obstacle's far extent is within what ``psi_max = a/K`` gains before the front
    meets it.
    """
    ns = 1.0 if has and o_hi < 0.0 else (-1.0 if has and o_lo > 0.0 else 0.0)
    shift = half_width + (-o_lo if ns > 0.0 else o_hi)
    room = x_near - front
    return ns if _nmax(room, 0.0) * reach_tan < shift else 0.0


@njit(cache=True, nogil=True)
def free_gaps(c, bn, pf, pb, bounds, has_bounds, witness, has_contact, fo, sn):  # pragma: no cover - compiled
    """:func:`~corridornav.design.stack.avoidance.free_gaps` (and the obstacle's side of the axis) per robot.

    The points are ``pf``/``pb`` of :func:`forces`; the wall bounds ``bounds`` (N, 2) clipped to the ring's range cap
    the gaps (the ring's range without them); ``witness`` (N, n_sonar): the echoes that may show a wall contact.
    Writes ``fo[_GL]``, ``fo[_GR]`` and ``sn[_S_NEAR_SIDE]``.
    """
    n, mm = pf.shape[1], pf.shape[2]
    m = mm // 2
    rmax, rear, ahead, front = c[_RMAX], c[_REAR], c[_AHEAD], c[_FRONT]
    depth, lateral = c[_CDEPTH], c[_CLAT]
    for i in range(n):
        if not bn[_B_ROW, i]:
            fo[_GL, i] = fo[_GR, i] = sn[_S_NEAR_SIDE, i] = 0.0
            continue
        has = False
        y_hi, y_lo, x_far, x_near = -np.inf, np.inf, -np.inf, np.inf
        for j in range(mm):
            if pb[_P_OB, i, j]:
                has = True
                y_hi = _nmax(y_hi, pf[_P_HI, i, j])
                y_lo = _nmin(y_lo, pf[_P_LO, i, j])
                x_far = _nmax(x_far, pf[_P_X, i, j])
                x_near = _nmin(x_near, pf[_P_X, i, j])
        x_far = x_far + ahead
        low = _nmax(-rear, x_near - c[_BEHIND]) if has and c[_BEHIND] < np.inf else -rear
        left, right = np.inf, -np.inf
        for j in range(mm):
            x, y = pf[_P_X, i, j], pf[_P_Y, i, j]
            if pb[_P_SURF, i, j] and not pb[_P_OB, i, j] and x >= low and x <= x_far:
                if y > y_hi:
                    left = _nmin(left, y)
                if y < y_lo:
                    right = _nmax(right, y)
        c0 = _clip(bounds[i, 0], 0.0, rmax) if has_bounds else rmax
        c1 = _clip(bounds[i, 1], 0.0, rmax) if has_bounds else rmax
        gl = _nmin(left, c0) - y_hi
        gr = y_lo - _nmax(right, -c1)
        if has_contact:
            touch_l, touch_r = False, False
            for j in range(m):  # the remembered points are no witnesses
                x, y = pf[_P_X, i, j], pf[_P_Y, i, j]
                if (pb[_P_SURF, i, j] and witness[i, j] and not pb[_P_OB, i, j] and x >= x_near - depth
                        and x <= x_far - ahead + depth):
                    touch_l = touch_l or (y > y_hi and abs(y - c0) <= lateral)
                    touch_r = touch_r or (y < y_lo and abs(y + c1) <= lateral)
            if touch_l:
                gl = 0.0
            if touch_r:
                gr = 0.0
        fo[_GL, i] = gl if has else 0.0
        fo[_GR, i] = gr if has else 0.0
        sn[_S_NEAR_SIDE, i] = _near_side(has, y_lo, y_hi, x_near, front, c[_HW], c[_REACH_TAN])


@njit(cache=True, nogil=True)
def swing_hits(c, ic, bn, pf, pb, x_a, bh):  # pragma: no cover - compiled
    """:func:`~corridornav.design.stack.avoidance.swing_hits` per robot, the turn ``2 x_a`` (the side flip's).

    Writes ``bh[_B_HIT_L]``, ``bh[_B_HIT_R]``: turning left (right) on the spot would bring a surface point beside
    the body within ``swing_margin`` of the footprint. Only points a rotation can bring into the grown footprint are
    swept (their distance from the centre within its corners', with a 1e-9 relative guard far above rounding), and
    none for a nil turn (the rotation is then the identity and a point beside the body is outside by definition):
    shortcuts that give the reference's answer.
    """
    n, mm = pf.shape[1], pf.shape[2]
    front, rear, hw, margin = c[_FRONT], c[_REAR], c[_HW], c[_SWING]
    samples = ic[_SAMPLES]
    x_hi, x_lo, y_hi = front + margin, -rear - margin, hw + margin
    reach2 = (max(x_hi * x_hi, x_lo * x_lo) + y_hi * y_hi) * (1.0 + 1e-9)
    cand = np.empty(mm, dtype=np.int64)
    for i in range(n):
        hit_l, hit_r = False, False
        theta = 2.0 * x_a[i]
        if bn[_B_ROW, i] and ic[_SWING_ON] != 0 and theta != 0.0:
            nc = 0
            for j in range(mm):
                x, y = pf[_P_X, i, j], pf[_P_Y, i, j]
                if (pb[_P_SURF, i, j] and x >= -rear and x <= front and not (x <= x_hi and x >= x_lo and abs(y) <= y_hi)
                        and x * x + y * y <= reach2):
                    cand[nc] = j
                    nc += 1
            for k in range(1, samples + 1 if nc else 1):
                if hit_l and hit_r:
                    break
                th = theta * k / samples
                cs, s_th = math.cos(th), math.sin(th)
                for q in range(nc):
                    x, y = pf[_P_X, i, cand[q]], pf[_P_Y, i, cand[q]]
                    qx, qy = cs * x + s_th * y, -s_th * x + cs * y
                    hit_l = hit_l or (qx <= x_hi and qx >= x_lo and abs(qy) <= y_hi)
                    qx, qy = cs * x + -1.0 * s_th * y, 1.0 * s_th * x + cs * y
                    hit_r = hit_r or (qx <= x_hi and qx >= x_lo and abs(qy) <= y_hi)
        bh[_B_HIT_L, i], bh[_B_HIT_R, i] = hit_l, hit_r


@njit(cache=True, nogil=True)
def governor(c, ic, bn, pf, pb, fo):  # pragma: no cover - compiled
    """``Avoidance._governor``: the speed factor from the obstacle points ahead that meet the robot's width."""
    n, mm = pf.shape[1], pf.shape[2]
    hw, corner, stop, span = c[_HW], c[_CORNER], c[_STOP], c[_SPAN]
    for i in range(n):
        if not bn[_B_ROW, i] or ic[_SLOW_ON] == 0:
            fo[_SPEED, i] = 1.0
            continue
        cmin = np.inf
        for j in range(mm):
            x = pf[_P_X, i, j]
            if pb[_P_OB, i, j] and x > 0.0 and pf[_P_HI, i, j] >= -hw and pf[_P_LO, i, j] <= hw:
                cmin = _nmin(cmin, math.hypot(x, pf[_P_Y, i, j]) - corner)
        fo[_SPEED, i] = _clip((cmin - stop) / span, 0.0, 1.0)


@njit(cache=True, nogil=True, inline="always")
def _decide_side(f_t, f_r, gl, gr, ns, near_any, front_any, hit_l, hit_r, speed, tie, side, x_a, stuck, committed,
                 dt, fz, k):  # pragma: no cover - compiled
    """One robot of ``Avoidance._free_space``: ``(side, stuck, committed, refused)`` after this period.

    ``k``: the constants ``(gap_hysteresis, 2 lane, tie, decide a/K, stuck_time, relatch a/K, keep_near, reroute)``.
    """
    h, fits, tie_k, decide_ak, stuck_time, relatch_ak, keep_near, reroute = k
    # equal gaps: away from the echoes' side (sign f_r) unless they are symmetric, then the tie-break
    even = _sign(f_r) if abs(f_r) > tie_k * f_t else tie
    by_gap = 1.0 if gl > gr + h else (-1.0 if gr > gl + h else even)
    if keep_near and ((ns > 0.0 and gl >= fits + h) or (ns < 0.0 and gr >= fits + h)):
        by_gap = ns
    episode = near_any or f_t > 0.0
    deciding = episode and front_any and (side == 0.0 or x_a <= decide_ak)
    g_cur = gl if side > 0.0 else gr
    g_oth = gr if side > 0.0 else gl
    blocked = (side != 0.0 and ((g_cur < fits and g_oth > g_cur + h) or g_oth > g_cur + reroute) and g_oth >= fits
               and episode and front_any)
    new = by_gap if deciding else (-side if blocked else side)
    refused = side != 0.0 and new == -side and (hit_l if new > 0.0 else hit_r)
    if refused:
        new = side
    stuck = stuck + dt if episode and speed < 0.25 else 0.0
    newly = stuck >= stuck_time and not committed
    new = side if committed else (tie if newly else new)
    committed = committed or newly
    if episode and fz != 0.0:
        new = _sign(fz)
    done = not episode and x_a <= relatch_ak
    return (0.0 if done else new), stuck, committed and not done, refused


@njit(cache=True, nogil=True)
def free_space(dt, c, ic, sn, bn, bh, force, has_force, x_a, side, stuck, committed, fo, bo):  # pragma: no cover
    """``Avoidance._free_space``'s side: by the wider gap, kept, flipped when blocked, refused, committed, released."""
    n = x_a.shape[0]
    k = (c[_HYST], 2.0 * c[_LANE], c[_TIE], c[_DECIDE_AK], c[_STUCK], c[_RELATCH_AK], ic[_KEEP_NEAR] != 0, c[_REROUTE])
    for i in range(n):
        fz = force[i] if has_force else 0.0
        side[i], stuck[i], committed[i], refused = _decide_side(
            fo[_FT, i], fo[_FR, i], fo[_GL, i], fo[_GR, i], sn[_S_NEAR_SIDE, i], bn[_B_NEAR, i], bn[_B_FRONT, i],
            bh[_B_HIT_L, i], bh[_B_HIT_R, i], fo[_SPEED, i], sn[_S_TIE, i], side[i], x_a[i], stuck[i], committed[i],
            dt, fz, k)
        bo[_REMEMBERED, i], bo[_REFUSED, i] = bn[_B_VIRT, i], refused


@njit(cache=True, nogil=True)
def impedance(e, c, x_a, side, fo):  # pragma: no cover - compiled
    """Eqs. (13)-(14) stepped exactly (``impedance_step``, ``e = exp(-K dt / B)``), eq. (15)'s ``psi``, eq. (11)."""
    k_gain, k_psi, gamma = c[_K], c[_KPSI], c[_GAMMA]
    for i in range(x_a.shape[0]):
        x = e * x_a[i] + (1.0 - e) * fo[_FT, i] / k_gain
        x_a[i] = x
        psi = x * side[i]
        fo[_XA, i], fo[_PSI, i] = x, psi
        fo[_OMEGA_P, i] = k_psi * psi + gamma * math.sin(psi) * math.cos(psi)


@njit(cache=True, nogil=True)
def avoidance_end(dt, e, c, ic, tab, sm, bm, sn, bn, bh, x_a, side, stuck, committed, mx, my, mem, mlo, mhi, push_b,
                  fo, bo, pf, pb, bounds, has_bounds, witness, has_contact, force, has_force):  # pragma: no cover
    """The rest of the period after :func:`avoidance_begin`: fills ``fo`` and ``bo``, updates the state in place."""
    if ic[_LEGACY] == 0:
        forces(c, tab, sm, bm, bn, mx, my, mem, mlo, mhi, push_b, fo, bo, pf, pb)
        free_gaps(c, bn, pf, pb, bounds, has_bounds, witness, has_contact, fo, sn)
        swing_hits(c, ic, bn, pf, pb, x_a, bh)
        governor(c, ic, bn, pf, pb, fo)
        free_space(dt, c, ic, sn, bn, bh, force, has_force, x_a, side, stuck, committed, fo, bo)
    impedance(e, c, x_a, side, fo)
