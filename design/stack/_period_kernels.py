"""The deployed controller's period in three compiled calls (``Controller`` with the compiled backend).

:meth:`corridornav.design.stack.controller.Controller.step` ran nine numba kernels a period with numpy glue between
them. Here they run in three, cut where numpy itself must compute (the kernels' module docstrings say why: the
compiled twins take numpy's ``arcsin`` and ``arctan2`` so that they equal the numpy reference bit for bit):

1. :func:`period_begin`: the readings' and wheel speeds' fast check and eq. (18)'s sines; then ``numpy.arcsin``;
2. :func:`period_middle`: the estimator's period, the state the law is fed, the law, the avoidance's inputs and the
   avoidance up to its remembered points; then ``numpy.arctan2`` of those points' bearings;
3. :func:`period_end`: the rest of the avoidance, eq. (15)'s speed, the governor, the saturation, the diagnostics.

Each stage calls the very kernels the separate calls ran, in the same order on the same arrays, so the period's
numbers are unchanged (``tests/design/stack/test_avoidance_kernel.py`` checks the whole period against the numpy
reference, and ``tests/design/stack/test_controller.py`` the three calls against the nine).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._avoidance_kernels import avoidance_begin, avoidance_end
from ._estimator_kernels import estimator_step, observation_ok, pair_sines
from ._kernels import avoidance_inputs, command_glue, info_arrays, law_commands, nees_2x2


@njit(cache=True, nogil=True)
def period_begin(r, wheels, idx, c):  # pragma: no cover - compiled
    """``(ok, sines)``: :func:`observation_ok`, and where it holds :func:`pair_sines` (else an empty (0, 3))."""
    if not observation_ok(r, wheels):
        return False, np.empty((0, 3))
    return True, pair_sines(r, idx, c)


@njit(cache=True, nogil=True)
def period_middle(r, fresh, wheels, dt, tab, y, Y, age, interval, held, held_P, rejects, locked, await_, turn, width,
                  wide, follow, lost, gone, broke, ended, open_l, open_r, ic, c, idx, front_idx, front_x, front_cos, c1,
                  c2, eidx, track, diag, diag_sgn, diag_y, diag_sin, true_x, use_true, k1, k2, a1, a2, k, u_d, corridor,
                  track_width, av_c, av_ic, av_tab, nbi, nbb, sm, bm, sn, bn, x_a, side, mx, my, mem, av_age, mlo, mhi,
                  push_x, push_y):  # pragma: no cover - compiled
    """The estimator (:func:`estimator_step`), the state used (the estimate, or ``true_x`` where ``use_true``), the law
    (:func:`law_commands`), the avoidance's inputs (:func:`avoidance_inputs`) and :func:`avoidance_begin` (corridor
    mode: no preferred side; a wall mode: the imposed side), as ``Controller.step`` ran them one by one."""
    fo, bo, P, y_new, Y_new, y_pred, Y_pred = estimator_step(
        r, fresh, wheels, dt, tab, y, Y, age, interval, held, held_P, rejects, locked, await_, turn, width, wide, follow,
        lost, gone, broke, ended, open_l, open_r, ic, c, idx, front_idx, front_x, front_cos, c1, c2, eidx, track, diag,
        diag_sgn, diag_y, diag_sin)
    n = r.shape[0]
    x_use = np.empty((n, 2))
    for i in range(n):
        if use_true:
            x_use[i, 0], x_use[i, 1] = true_x[i, 0], true_x[i, 1]
        else:
            x_use[i, 0], x_use[i, 1] = fo[0, i], fo[1, i]
    u, w = law_commands(x_use[:, 0].copy(), x_use[:, 1].copy(), k1, k2, a1, a2, k, u_d)
    rows, bounds = avoidance_inputs(wheels, x_use, turn, bo[11], follow, corridor, width, track_width)
    prefer = np.empty(0) if corridor else rows[4].copy()
    av_fo, av_bo, n_push = avoidance_begin(r, rows[2].copy(), prefer, not corridor, dt, rows[0].copy(), rows[1].copy(),
                                           True, av_c, av_ic, av_tab, nbi, nbb, sm, bm, sn, bn, x_a, side, mx, my, mem,
                                           av_age, mlo, mhi, push_x, push_y)
    return fo, bo, P, y_new, Y_new, y_pred, Y_pred, x_use, u, w, rows, bounds, av_fo, av_bo, n_push


@njit(cache=True, nogil=True)
def period_end(dt, e, av_c, av_ic, av_tab, sm, bm, sn, bn, x_a, side, stuck, committed, mx, my, mem, mlo, mhi, push_b,
               av_fo, av_bo, pf, pb, bounds, has_bounds, witness, has_contact, rows, u, w, x_use, turn, target, u_d, k,
               omega_max, half_track, wheel_max, fo, bo, true_x, has_true, Y):  # pragma: no cover - compiled
    """:func:`avoidance_end` (imposed side ``rows[4]``), :func:`command_glue`, :func:`info_arrays` and, with a true
    state, :func:`nees_2x2`; returns ``(commands (4, N), saturated, sonar_state, masks, nees)``."""
    avoidance_end(dt, e, av_c, av_ic, av_tab, sm, bm, sn, bn, bn, x_a, side, stuck, committed, mx, my, mem, mlo, mhi,
                  push_b, av_fo, av_bo, pf, pb, bounds, has_bounds, witness, has_contact, rows[4].copy(), True)
    out, sat = command_glue(u, w, av_fo[0], av_fo[1], av_fo[7], x_use[:, 0].copy(), turn.copy(), target, u_d, k,
                            omega_max, half_track, wheel_max)
    z, masks = info_arrays(fo[8], fo[7], bo[4:6].T, bo[6:8].T, bo[8:10].T)
    nees = nees_2x2(true_x, fo[0:2].T, Y) if has_true else np.empty(0)
    return out, sat, z, masks, nees
