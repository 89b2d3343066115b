"""Impedance obstacle avoidance, eqs. (11)-(15), batched over N robots.

Legend: ``d`` (m) range of an obstacle echo; ``f = a - b (d - d_min)^2`` (eq. 12) the fictitious
force's magnitude, ``b = a/(d_max - d_min)^2`` so that ``f(d_max) = 0``; ``f_t`` its longitudinal
(along the heading) and ``f_r`` its perpendicular component; ``x_a = Z^-1(p) f_t`` with
``Z(p) = B p + K`` (eqs. 13-14); ``psi = x_a sign(f_r)`` (eq. 15) the rotation of the target
point; ``omega_p = k_psi psi + gamma sin(psi) cos(psi)`` (eq. 11,
:func:`corridornav.analysis.law.avoidance_turn_rate`) and ``u_new = u cos(psi)``.

Choices (the paper leaves them open; documented in ``docs/controller.md``)
---------------------------------------------------------------------------
- **Which sonars see an obstacle.** In a corridor the walls are within ``d_max`` of the side and
  diagonal sonars all the time; counting them would make the avoidance fight the corridor law.
  An echo counts as an *obstacle* only if it comes from a forward-looking transducer
  (``|heading| < sector``, default 90 deg, so never a side pair) and its echo point, placed on the
  transducer's axis, lies in the robot's forward lane: ``x > 0`` and ``|y| <= lane`` in the robot
  frame, ``lane`` defaulting to the footprint's half-width plus 0.10 m. A wall parallel to the robot is
  outside the lane; an obstacle or a wall across the path (a corner) is inside.
- **Force components.** Each obstacle echo ``j`` from a transducer with heading ``beta_j`` pushes
  the robot away: ``f_t = max_j f_j cos(beta_j)`` (the strongest longitudinal push, so
  ``0 <= f_t <= a``) and ``f_r = -sum_j f_j sin(beta_j)`` (positive when the obstacles are on the
  right, so the target rotates to the left, away from them).
- **Impedance discretised exactly.** With ``f_t`` held over a period (zero-order hold),
  ``x_a(k+1) = e^{-K dt/B} x_a(k) + (1 - e^{-K dt/B}) f_t(k)/K``: a convex combination of
  ``x_a(k)`` and ``f_t/K``, so ``0 <= x_a <= a/K`` at every sample from rest, the bound the claim
  ``omega_bound_with_avoidance`` (``psi_max = a/K``) relies on.
- **The sign of f_r (policy ``legacy``).** ``sign(0) = 0`` would not steer round an obstacle dead
  ahead; the side is latched when an avoidance episode starts (``x_a`` below 5 % of ``a/K``;
  ``sign(f_r)``, or on a tie (``|f_r| <= 0.1 f_t``) toward the centre line, ``-sign(x_tilde)``,
  left if ``x_tilde = 0``; away from the wall when following one) and switched only when
  ``|f_r| > flip * a`` points the other way.
- **Side by free space, obstacle kept until passed (policy ``free-space``, the default).** The
  side is where the clear gap beside the obstacle is wider (:func:`free_gaps`: the echo points of
  every transducer, side sonars included, against the obstacle's lateral extent), re-decided only
  until the swerve has begun (``x_a <= decide a/K``), with a hysteresis; equal gaps go by
  ``sign(f_r)``, a symmetric scene by the tie-break above. A latched side whose gap shrinks below
  the lane's width (``2 lane``, a new obstacle) yields to a wider gap on the other side.
  Each transducer's last obstacle echo point is remembered, moved with the measured ``(u, omega)``
  (odometric frame), and acts as an echo (eq. 12 at its distance, its bearing for the components)
  while no transducer sees it, until it is ``pass_margin`` behind the robot's rear, out of the lane
  or ``memory_time`` old; the side is released only then. A side can be imposed (``force``): away
  from a followed wall in wall modes, the branch after a junction switch. ``x_a`` still follows the
  exact impedance step, so ``0 <= x_a <= a/K`` holds as before.

The period runs as numba stages over the robots (:mod:`._avoidance_kernels`, ``AvoidanceSettings.backend =
"compiled"``, the default); the numpy code below (:meth:`Avoidance._step_reference`) stays as their oracle
(``docs/controller.md``, "The compiled period").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from corridornav.analysis.gains import GainSet
from corridornav.analysis.law import avoidance_turn_rate

from ..robot import SonarRing

__all__ = ["BACKENDS", "POLICIES", "Avoidance", "AvoidanceSettings", "ObstacleSelector", "force_magnitude", "free_gaps",
           "impedance_step", "swing_hits"]

#: ``free-space``: side by the wider clear gap, obstacle remembered until passed (default);
#: ``legacy``: side latched from ``sign(f_r)`` of the first echo, no memory (the first build's).
POLICIES = ("free-space", "legacy")
#: How :meth:`Avoidance.step` runs: numba stages over the robots, or the numpy reference (their oracle).
BACKENDS = ("compiled", "reference")
#: The values of :attr:`AvoidanceSettings.gap_window`.
GAP_WINDOWS = ("footprint", "rear")


_KERNELS: list[Any] = []


def _avoidance_kernels() -> Any:
    """The compiled period (imported on first use: numba loads only when an avoidance runs compiled)."""
    if not _KERNELS:
        from . import _avoidance_kernels as k

        _KERNELS.append(k)
    return _KERNELS[0]


def force_magnitude(d: np.ndarray, gains: GainSet) -> np.ndarray:
    """Eq. (12): ``f = a - b (d - d_min)^2`` for ``d_min <= d <= d_max``; ``a`` below ``d_min``, 0 beyond ``d_max``."""
    d = np.asarray(d, dtype=float)
    dc = np.clip(d, gains.d_min, gains.d_max)
    f = gains.a - gains.b * (dc - gains.d_min) ** 2
    return np.where(np.isfinite(d) & (d <= gains.d_max), np.maximum(f, 0.0), 0.0)


def impedance_step(x_a: np.ndarray, f_t: np.ndarray, gains: GainSet, dt: float) -> np.ndarray:
    """Exact zero-order-hold step of ``B x_a' + K x_a = f_t`` (eqs. 13-14)."""
    e = math.exp(-gains.K * dt / gains.B)
    return e * x_a + (1.0 - e) * f_t / gains.K


@dataclass(frozen=True)
class ObstacleSelector:
    """Which echoes count as obstacles (see the module docstring).

    Parameters
    ----------
    sector : float, rad
        Only transducers with ``|heading| < sector`` are used.
    lane : float, m
        Half-width of the forward lane in the robot frame.
    """

    sector: float
    lane: float

    def mask(self, ring: SonarRing, ranges: np.ndarray) -> np.ndarray:
        """Obstacle echoes, shape (N, n_sonar), bool (finite readings in ``[range_min, range_max)`` only)."""
        px, py, beta = ring.poses[:, 0], ring.poses[:, 1], ring.poses[:, 2]
        fwd = np.abs(np.angle(np.exp(1j * beta))) < self.sector
        r = np.asarray(ranges, dtype=float)
        ok = np.isfinite(r) & (r < ring.range_max)
        rr = np.where(ok, r, 0.0)
        ex = px + rr * np.cos(beta)
        ey = py + rr * np.sin(beta)
        return ok & fwd[None, :] & (ex > 0) & (np.abs(ey) <= self.lane)


@dataclass(frozen=True)
class AvoidanceSettings:
    """Named constants of :class:`Avoidance` (which echoes count, which side, how long ``psi`` is held).

    Attributes
    ----------
    policy : {"free-space", "legacy"}
        ``free-space`` (default): the side where the clear gap beside the obstacle is wider, the
        obstacle's echo points remembered (moved with the odometry) and acting as echoes until the
        robot is past them; ``legacy``: the first build's selection (side from ``sign(f_r)`` of
        the first echo, no memory), kept for comparison.
    sector : float, rad
        Only transducers with ``|heading| < sector`` (default 90 deg) give obstacle echoes.
    lane : float or None, m
        Half-width of the forward lane (default: the footprint's half-width + ``lane_margin``).
    lane_margin : float, m
        Default 0.10 m.
    flip, relatch, tie : float
        ``legacy``: ``|f_r| > flip a`` switches the latched side (0.2); a new episode once
        ``x_a < relatch a/K`` (0.05); ``|f_r| <= tie f_t`` is a tie (0.1).
    decide : float
        ``free-space``: the side follows the gaps while ``x_a <= decide a/K`` (default 0.25,
        before the swerve has begun), then it is kept for the episode.
    gap_hysteresis : float, m
        One gap must be wider by this (default 0.10 m) to win; otherwise the tie-break side.
    gap_ahead : float, m
        The gaps are measured from echo points up to this far (default 0.5 m) beyond the farthest
        obstacle point.
    gap_window : {"footprint", "rear"}
        Where the surfaces that bound the gaps begin. ``footprint`` (default): at the footprint's length
        (``front + rear``) behind the obstacle's nearest point; a surface farther back is behind the robot's rear
        by the time its front reaches the obstacle, so it does not narrow the way past it (a pillar being passed
        beside the body made the way between it and a cabinet 1 m ahead look closed, and the robot took the
        cabinet's wall side; docs/controller.md, "Which surfaces bound a gap"). ``rear``: every surface from the
        robot's rear on (the first free-space build), kept for comparison. Surfaces beside the body still
        refuse a flip that would swing the footprint into them (``swing_margin``).
    reroute : float or None, m
        ``free-space``: once decided, the side yields to the other gap when that one fits (``2 lane``) and is wider
        by this much (default 0.3 m), at any time of the episode; without it (``None``) the side yields only when
        its own gap has become too narrow for the robot. The gaps first measured about an obstacle can miss what
        narrows them: a surface beside the body inside the window at first sight (the pillar just passed, when a
        cabinet ahead comes into view) or the wall side of an obstacle against a wall, which no transducer sees
        (docs/controller.md, "When the side yields"). The flip still has to pass ``swing_margin``.
    memory_time : float, s
        A remembered obstacle point is forgotten after this long (default 10 s; odometric drift).
    memory_range : float, m
        Lane echoes up to this range (default 2.0 m, beyond ``d_max``) are remembered: a surface
        seen once far ahead pushes (eq. 12) when it comes within ``d_max`` even if no transducer
        sees it then (a specular or edge target lost as the robot approaches).
    pass_margin : float, m
        A remembered point is passed once it is this far (default 0.10 m) behind the robot's rear.
    same_target : float, m
        Two angular neighbours whose sensitive cones overlap and whose readings agree within this
        (default 0.15 m: range noise plus the ring's staggered firing at cruise speed, 0.3 m/s x
        0.32 s) see one target, placed between their axes (see ``Avoidance._echo_points``).
    slow_range, stop_range : float, m
        ``free-space``: the speed governor, an addition to the paper (docs/controller.md). With
        ``c`` the clearance from the circle through the footprint's front corners to the nearest
        obstacle point (seen or remembered) ahead whose lateral extent (the sensitive cone's, see
        ``Avoidance._echo_points``) meets the robot's own width, ``u`` is scaled by
        ``clip((c - stop_range) / (slow_range - stop_range), 0, 1)`` (defaults 0.5 m and 0.05 m):
        the robot slows where a swerve no longer clears the obstacle and turns on the spot
        (``omega`` of eq. 7 and ``omega_p`` stay) rather than drive into it. ``None``: off
        (the paper's ``u cos(psi)`` alone). Slowing only lowers ``u``: the bound ``|omega| <
        k1 + k2 u_d`` and the Lyapunov argument (``u >= 0``) are untouched.
    stuck_time : float, s
        ``free-space``: held by the governor (speed factor below 0.25) this long (default 1.5 s) before
        a face, the side is set once to the tie-break's (toward the centre line, or away from the
        followed wall: where the corridor has room) and kept for the episode. Turning on the spot
        before a face, the gaps change with the heading (a surface beside the robot enters and leaves
        the window), and the blocked-side flip turned the robot back and forth until the run's end.
    swing_margin : float or None, m
        ``free-space``: a side flip is refused while turning the footprint on the spot toward the new
        side, by the flip's change of the target's direction (``2 x_a``), would bring a surface point
        beside the body within this margin (default 0.05 m) of the footprint
        (:func:`swing_hits`): turning right swings the rear overhang (0.30 m on a Pioneer) to the
        left, into a pillar being passed there. ``None``: off.
    contact_depth, contact_lateral : float, m
        ``free-space``: the wall-contact test of :func:`free_gaps` (defaults 0.2 m and 0.1 m; the
        estimate's wall bounds are needed, so corridor mode only): a surface point at the obstacle's
        depth whose extent meets the wall bound closes the gap on that side. ``contact_depth=None``:
        off.
    target_speed : bool
        ``free-space``: while ``psi != 0`` the :class:`~corridornav.design.stack.controller.Controller`
        drives at the speed along the rotated target, ``max(u_d - k |x_tilde|, 0) cos(psi)``,
        instead of eq. (9)'s ``u`` (which carries ``cos(phi)``, zero once an obstacle has turned the
        robot 90 deg from the corridor); in corridor mode, about an obstacle only (not a corner's or
        junction's turn). Default True since the campaign draws ten layouts per map (measured:
        docs/controller.md, "Speed along the rotated target").
    backend : {"compiled", "reference"}
        ``"compiled"`` (default): :meth:`Avoidance.step` runs as numba stages over the robots
        (:mod:`._avoidance_kernels`); ``"reference"``: the numpy implementation below, the kernels' oracle (the two
        agree to the last bit, ``tests/design/stack/test_avoidance_kernel.py``; docs/controller.md, "The compiled
        period"). Input the kernels do not take (other dtypes or shapes) runs the reference.
    """

    policy: str = "free-space"
    sector: float = math.radians(90.0)
    lane: float | None = None
    lane_margin: float = 0.10
    flip: float = 0.2
    relatch: float = 0.05
    tie: float = 0.1
    decide: float = 0.25
    gap_hysteresis: float = 0.10
    gap_ahead: float = 0.5
    gap_window: str = "footprint"
    reroute: float | None = 0.3
    memory_time: float = 10.0
    memory_range: float = 2.0
    pass_margin: float = 0.10
    same_target: float = 0.15
    slow_range: float | None = 0.5
    stop_range: float = 0.05
    stuck_time: float = 1.5
    swing_margin: float | None = 0.05
    contact_depth: float | None = None
    contact_lateral: float = 0.15
    contact_angle_margin: float = math.radians(5.0)
    keep_near: bool = True
    target_speed: bool = True
    backend: str = "compiled"

    def __post_init__(self) -> None:
        if self.policy not in POLICIES:
            raise ValueError(f"AvoidanceSettings.policy: expected one of {', '.join(POLICIES)}, got {self.policy!r}")
        if self.gap_window not in GAP_WINDOWS:
            raise ValueError(f"AvoidanceSettings.gap_window: expected one of {', '.join(GAP_WINDOWS)}, "
                             f"got {self.gap_window!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"AvoidanceSettings.backend: expected one of {', '.join(BACKENDS)}, got {self.backend!r}")
        if self.lane is not None and not (math.isfinite(self.lane) and self.lane > 0):
            raise ValueError(f"Avoidance.lane: expected a positive half-width in m, got {self.lane!r}")
        if not (0 < self.sector <= math.pi):
            raise ValueError(f"Avoidance.sector: expected an angle in (0, pi] rad, got {self.sector!r}")
        units = (("lane_margin", "m"), ("contact_lateral", "m"), ("contact_angle_margin", "rad"), ("stop_range", "m"),
                 ("gap_hysteresis", "m"), ("gap_ahead", "m"),
                 ("memory_time", "s"), ("memory_range", "m"), ("pass_margin", "m"), ("same_target", "m"),
                 ("stuck_time", "s"), ("flip", "1"), ("relatch", "1"), ("tie", "1"), ("decide", "1"))
        for name, unit in units:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"AvoidanceSettings.{name}: expected a non-negative number in {unit}, got {v!r}")
        if self.reroute is not None and not (isinstance(self.reroute, (int, float)) and not isinstance(self.reroute, bool)
                                             and math.isfinite(self.reroute) and self.reroute >= 0):
            raise ValueError(f"AvoidanceSettings.reroute: expected None or a non-negative number in m, got {self.reroute!r}")
        if self.contact_depth is not None and not (isinstance(self.contact_depth, (int, float))
                                                    and math.isfinite(self.contact_depth) and self.contact_depth >= 0):
            raise ValueError(f"AvoidanceSettings.contact_depth: expected None or a non-negative number in m, "
                             f"got {self.contact_depth!r}")
        for name in ("target_speed", "keep_near"):
            if not isinstance(getattr(self, name), bool):
                raise TypeError(f"AvoidanceSettings.{name}: expected a bool, got {getattr(self, name)!r}")
        if self.swing_margin is not None and not (isinstance(self.swing_margin, (int, float))
                                                   and math.isfinite(self.swing_margin) and self.swing_margin >= 0):
            raise ValueError(f"AvoidanceSettings.swing_margin: expected None or a non-negative number in m, "
                             f"got {self.swing_margin!r}")
        if self.slow_range is not None and not (isinstance(self.slow_range, (int, float))
                                                 and math.isfinite(self.slow_range) and self.slow_range > self.stop_range):
            raise ValueError(f"AvoidanceSettings.slow_range: expected None or a distance in m above stop_range "
                             f"({self.stop_range!r}), got {self.slow_range!r}")


def free_gaps(ex: np.ndarray, ey: np.ndarray, echo: np.ndarray, obstacle: np.ndarray, rear: float, ahead: float,
              cap: float | np.ndarray, extent: tuple[np.ndarray, np.ndarray] | None = None,
              contact: tuple[float, float] | None = None,
              witness: np.ndarray | None = None, behind: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
    """Clear width beside the obstacle on its left and right, robot frame.

    Parameters
    ----------
    ex, ey : ndarray, shape (N, M), m
        Points in the robot frame (echo points on their transducers' axes, remembered points).
    echo : ndarray, shape (N, M), bool
        Which points are real surfaces (a reading with an echo, or a remembered obstacle point).
    obstacle : ndarray, shape (N, M), bool
        Which of them belong to the obstacle being avoided.
    rear, ahead : float, m
        The window: points with ``max(-rear, min(obstacle ex) - behind) <= ex <= max(obstacle ex) + ahead``.
    cap : float or ndarray, shape (N, 2), m
        Lateral distance of the farthest boundary on the left and right (the ring's range, or the
        walls where the estimate knows them): an echo-free side ends there, and no boundary is
        taken farther.
    extent : (ndarray, ndarray), shape (N, M) each, m, optional
        Lowest and highest ``ey`` each point may have (a sonar echo is known only within its
        transducer's sensitive cone); the obstacle spans these. Default: ``ey`` for both.
    contact : (float, float), m, optional
        ``(depth, lateral)`` tolerances of the wall-contact test: a side whose wall bound (``cap``) is
        met, within ``lateral``, by the extent of a surface point at the obstacle's depth (its ``ex``
        within ``depth`` of the obstacle's points' ``ex`` range) has no gap (0). That echo is the
        concave corner where the obstacle's face meets the wall (concave corners retro-reflect;
        Kuc & Siegel 1987, Leonard & Durrant-Whyte 1992), while the face beyond the part seen
        square gives no echo at a slant: a cabinet against the wall otherwise looks like a gap
        between its seen end and the wall. Default: no test.
    witness : ndarray, shape (N, M), bool, optional
        Which points may show a contact (default: every surface point). The
        :class:`Avoidance` passes the echoes no plane wall could have returned specularly (their
        beam's incidence on the walls beyond the sensitive cone's half-angle): a corner or an edge.
    behind : float, m
        See ``rear``: the :class:`Avoidance` passes the footprint's length (``AvoidanceSettings.gap_window``);
        default ``inf`` (the window starts at ``-rear``).

    Returns
    -------
    gap_left, gap_right : ndarray, shape (N,), m
        ``min(ey of surfaces left of the obstacle) - max(obstacle ey)`` and the mirror on the right;
        0 where the robot has no obstacle (or, with ``contact``, where the obstacle meets the wall).
    """
    has = obstacle.any(axis=1)
    lo, hi = (ey, ey) if extent is None else extent
    y_hi = np.where(obstacle, hi, -np.inf).max(axis=1, initial=-np.inf)
    y_lo = np.where(obstacle, lo, np.inf).min(axis=1, initial=np.inf)
    x_far = np.where(obstacle, ex, -np.inf).max(axis=1, initial=-np.inf) + ahead
    x_near = np.where(obstacle, ex, np.inf).min(axis=1, initial=np.inf)
    low = np.maximum(-rear, x_near - behind) if math.isfinite(behind) else np.full(ex.shape[0], -rear)
    inwin = echo & ~obstacle & (ex >= low[:, None]) & (ex <= x_far[:, None])
    left = np.where(inwin & (ey > y_hi[:, None]), ey, np.inf).min(axis=1, initial=np.inf)
    right = np.where(inwin & (ey < y_lo[:, None]), ey, -np.inf).max(axis=1, initial=-np.inf)
    c = np.broadcast_to(np.asarray(cap, dtype=float), (ex.shape[0], 2)) if np.ndim(cap) else np.full((ex.shape[0], 2), cap)
    gl = np.minimum(left, c[:, 0]) - y_hi
    gr = y_lo - np.maximum(right, -c[:, 1])
    if contact is not None:
        depth, lateral = contact
        wit = echo if witness is None else echo & witness
        at_depth = wit & ~obstacle & (ex >= (x_near - depth)[:, None]) & (ex <= (x_far - ahead + depth)[:, None])
        touch_l = (at_depth & (ey > y_hi[:, None]) & (np.abs(ey - c[:, :1]) <= lateral)).any(axis=1)
        touch_r = (at_depth & (ey < y_lo[:, None]) & (np.abs(ey + c[:, 1:]) <= lateral)).any(axis=1)
        gl = np.where(touch_l, 0.0, gl)
        gr = np.where(touch_r, 0.0, gr)
    return np.where(has, gl, 0.0), np.where(has, gr, 0.0)


def swing_hits(px: np.ndarray, py: np.ndarray, surf: np.ndarray, theta: np.ndarray, front: float, rear: float,
               half_width: float, margin: float, samples: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Would turning on the spot by ``theta`` sweep the footprint over a surface point beside it?

    The footprint is the rectangle ``-rear <= x <= front``, ``|y| <= half_width`` about the rotation
    centre (robot frame). Turning by ``+theta`` (left) moves a world-fixed point ``p`` to
    ``R(-theta) p`` in the robot frame, turning right to ``R(theta) p``; the sweep is sampled at
    ``theta k / samples``, ``k = 1..samples``. Only points outside the rectangle grown by ``margin``
    count (a point already that close is being passed and is no reason to refuse a turn away from
    it), and only those beside the body (``-rear <= x <= front``).

    Parameters
    ----------
    px, py : ndarray, shape (N, M), m
        Surface points in the robot frame.
    surf : ndarray, shape (N, M), bool
        Which points are real surfaces.
    theta : ndarray, shape (N,), rad
        The turn's magnitude (``>= 0``).
    front, rear, half_width, margin : float, m
    samples : int

    Returns
    -------
    hit_left, hit_right : ndarray, shape (N,), bool
        Turning left (right) by ``theta`` brings some point within ``margin`` of the footprint.
    """
    x_hi, x_lo, y_hi = front + margin, -rear - margin, half_width + margin
    beside = surf & (px >= -rear) & (px <= front) & ~((px <= x_hi) & (px >= x_lo) & (np.abs(py) <= y_hi))
    hit_l = np.zeros(px.shape[0], dtype=bool)
    hit_r = np.zeros(px.shape[0], dtype=bool)
    for k in range(1, samples + 1):
        th = (np.asarray(theta, dtype=float) * k / samples)[:, None]
        c, s = np.cos(th), np.sin(th)
        for sign, hit in ((1.0, hit_l), (-1.0, hit_r)):
            qx = c * px + sign * s * py
            qy = -sign * s * px + c * py
            inside = beside & (qx <= x_hi) & (qx >= x_lo) & (np.abs(qy) <= y_hi)
            hit |= inside.any(axis=1)
    return hit_l, hit_r


_EMPTY = np.zeros(0)
_EMPTY2 = np.zeros((0, 2))
_NO_WITNESS = np.zeros((0, 0), dtype=bool)


def _vector(v: Any, n: int, broadcast: bool = False) -> np.ndarray | None:
    """``v`` as a contiguous float64 array of shape (n,) (broadcast from a scalar where allowed), None for None or
    another shape (the compiled step then defers to the reference, which raises what it raises)."""
    if v is None:
        return None
    a = np.asarray(v, dtype=float)
    if a.shape != (n,):
        if not broadcast:
            return None
        a = np.broadcast_to(a, (n,))
    return np.ascontiguousarray(a)


def _or_empty(a: np.ndarray | None) -> np.ndarray:
    return _EMPTY if a is None else a


def _or_empty2(a: np.ndarray | None) -> np.ndarray:
    return _EMPTY2 if a is None else a


def _move_points(px: np.ndarray, py: np.ndarray, u: np.ndarray, w: np.ndarray,
                 dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Points fixed in the world, seen from the robot frame after it moved by ``(u, w)`` for ``dt`` (exact arc)."""
    th = w * dt
    small = np.abs(th) < 1e-9
    safe = np.where(small, 1.0, w)
    dx = np.where(small, u * dt, u / safe * np.sin(th))
    dy = np.where(small, 0.5 * u * dt * th, u / safe * (1.0 - np.cos(th)))
    c, s = np.cos(th)[:, None], np.sin(th)[:, None]
    qx, qy = px - dx[:, None], py - dy[:, None]
    return c * qx + s * qy, -s * qx + c * qy


class Avoidance:
    """The impedance avoidance of eqs. (11)-(15) with its state ``x_a``, its side and its memory.

    Parameters
    ----------
    gains : GainSet
        ``k_psi, gamma, B, K, a, d_min, d_max`` (``b`` derived).
    ring : SonarRing
    lane : float, m, optional
        Forward lane half-width (overrides ``settings.lane``; one of them is needed; the Controller's
        default is the footprint's half-width plus ``settings.lane_margin``).
    sector : float, rad, optional
        Overrides ``settings.sector``.
    flip : float, optional
        Overrides ``settings.flip``.
    settings : AvoidanceSettings, optional
    rear : float, m, optional
        Distance from the centre to the robot's rear (the Controller passes its footprint's rear).
    front, half_width : float, m, optional
        The footprint's front edge and half-width, for the speed governor (default: the ring's
        foremost transducer and the lane less ``settings.lane_margin``).

    Examples
    --------
    >>> from corridornav.analysis import load_gains
    >>> from corridornav.design import load_robot
    >>> robot = load_robot("pioneer-2dx")
    >>> av = Avoidance(load_gains("paper"), robot.sonar, lane=0.35)
    >>> av.reset(1)
    >>> r = np.full((1, 16), 5.0)          # nothing in sight
    >>> out = av.step(r, np.zeros(1), 0.1)
    >>> float(out["psi"][0]), float(out["omega_p"][0])
    (0.0, 0.0)
    """

    def __init__(self, gains: GainSet, ring: SonarRing, lane: float | None = None, sector: float | None = None,
                 flip: float | None = None, settings: AvoidanceSettings | None = None, rear: float | None = None,
                 front: float | None = None, half_width: float | None = None) -> None:
        st = settings if settings is not None else AvoidanceSettings()
        if not isinstance(st, AvoidanceSettings):
            raise TypeError(f"Avoidance.settings: expected an AvoidanceSettings, got {type(st).__name__}")
        over: dict[str, Any] = {k: v for k, v in (("lane", lane), ("sector", sector), ("flip", flip)) if v is not None}
        if over:
            if "lane" in over and not (isinstance(lane, (int, float)) and math.isfinite(lane) and lane > 0):
                raise ValueError(f"Avoidance.lane: expected a positive half-width in m, got {lane!r}")
            st = AvoidanceSettings(**{**st.__dict__, **over})
        if st.lane is None:
            raise ValueError("Avoidance.lane: expected a positive half-width in m, got None")
        self.gains = gains
        self.ring = ring
        self.settings = st
        self._lane = float(st.lane)
        self.selector = ObstacleSelector(sector=float(st.sector), lane=self._lane)
        self.flip, self.relatch, self.tie = float(st.flip), float(st.relatch), float(st.tie)
        self._cos = np.cos(ring.poses[:, 2])
        self._sin = np.sin(ring.poses[:, 2])
        # angular neighbours whose sensitive cones (validity_angle about the axis) overlap
        beta = ring.poses[:, 2]
        sep = np.abs(np.angle(np.exp(1j * (beta[:, None] - beta[None, :]))))
        self._neighbours = [(j, k) for j in range(ring.n) for k in range(j + 1, ring.n)
                            if 0 < sep[j, k] < 2 * ring.validity_angle]
        # the same as a table: transducer a's neighbours b in the pairs' order (padded; ``_nb_has`` marks the real
        # ones), b's bearing unwrapped about a's axis, and whether b lies on a's counter-clockwise side
        lists: list[list[int]] = [[] for _ in range(ring.n)]
        for j, k in self._neighbours:
            lists[j].append(k)
            lists[k].append(j)
        depth = max([len(x) for x in lists] + [1])
        self._nb = np.array([x + [0] * (depth - len(x)) for x in lists], dtype=int)
        self._nb_has = np.array([[d < len(x) for d in range(depth)] for x in lists])
        self._nb_bearing = beta[:, None] + np.angle(np.exp(1j * (beta[self._nb] - beta[:, None])))
        self._nb_up = self._nb_bearing > beta[:, None]
        radius = np.hypot(ring.poses[:, 0], ring.poses[:, 1])
        self._radius = float(np.mean(radius))
        self.rear = float(np.max(radius)) if rear is None else float(rear)
        self.front = float(np.max(ring.poses[:, 0])) if front is None else float(front)
        self.half_width = self._lane - float(st.lane_margin) if half_width is None else float(half_width)
        #: What runs :meth:`step`: ``"compiled"`` (numba stages, :mod:`._avoidance_kernels`) or ``"reference"``.
        self.backend = st.backend
        self._kernel_args = self._kernel_constants() if self.backend == "compiled" else ()
        self.reset(0)

    def reset(self, n: int) -> None:
        """Start ``n`` robots: no avoidance in progress, nothing remembered."""
        m = self.ring.n
        self.x_a = np.zeros(n)
        self.side = np.zeros(n)
        self._stuck = np.zeros(n)  # s held by the governor in this episode
        self._committed = np.zeros(n, dtype=bool)  # the side was fixed after being stuck
        self._mx = np.zeros((n, m))
        self._my = np.zeros((n, m))
        self._mem = np.zeros((n, m), dtype=bool)
        self._age = np.zeros((n, m))
        self._mlo = np.zeros((n, m))  # lateral extent of a remembered point below / above its my
        self._mhi = np.zeros((n, m))
        if self.backend == "compiled":  # the kernels' per-robot scratch, allocated once per batch
            self._scratch = (np.zeros((6, n, m)), np.zeros((4, n, m), dtype=bool), np.zeros((2, n)),
                             np.zeros((6, n), dtype=bool), np.zeros((4, n, 2 * m)), np.zeros((3, n, 2 * m), dtype=bool),
                             np.zeros(n * m), np.zeros(n * m))

    def _kernel_constants(self) -> tuple[np.ndarray, ...]:
        """The constant arguments of the compiled step (:data:`._avoidance_kernels.FLOAT_CONSTANTS`, the ring's tables)."""
        k = _avoidance_kernels()
        g, st, ring = self.gains, self.settings, self.ring
        values = {
            "d_min": g.d_min, "d_max": g.d_max, "a": g.a, "b": g.b, "K": g.K, "k_psi": g.k_psi, "gamma": g.gamma,
            "range_max": ring.range_max, "validity": ring.validity_angle, "lane": self._lane,
            "same_target": st.same_target, "memory_range": st.memory_range, "memory_time": st.memory_time,
            "pass_margin": st.pass_margin, "rear": self.rear, "front": self.front, "half_width": self.half_width,
            "radius": self._radius, "gap_ahead": st.gap_ahead, "gap_hysteresis": st.gap_hysteresis, "tie": self.tie,
            "flip": self.flip, "relatch_a": self.relatch * g.a, "decide_ak": st.decide * g.a / g.K,
            "relatch_ak": st.relatch * g.a / g.K, "stuck_time": st.stuck_time,
            "swing_margin": float(st.swing_margin) if st.swing_margin is not None else 0.0,
            "stop_range": st.stop_range,
            "slow_span": st.slow_range - st.stop_range if st.slow_range is not None else 1.0,
            "corner": math.hypot(self.front, self.half_width), "reach_tan": math.tan(min(g.a / g.K, 1.5)),
            "contact_depth": float(st.contact_depth) if st.contact_depth is not None else 0.0,
            "contact_lateral": st.contact_lateral, "gap_behind": self._gap_behind(),
            "reroute": float(st.reroute) if st.reroute is not None else math.inf,
        }
        ints = {"legacy": int(st.policy == "legacy"), "keep_near": int(st.keep_near), "swing": int(st.swing_margin is not None),
                "slow": int(st.slow_range is not None), "samples": 12}
        c = np.array([float(values[name]) for name in k.FLOAT_CONSTANTS])
        ic = np.array([int(ints[name]) for name in k.INT_CONSTANTS], dtype=np.int64)
        beta = ring.poses[:, 2]
        fwd = np.abs(np.angle(np.exp(1j * beta))) < self.selector.sector
        v = ring.validity_angle
        tab = np.ascontiguousarray(np.stack([ring.poses[:, 0], ring.poses[:, 1], beta, self._cos, self._sin,
                                             fwd.astype(float), np.sin(beta - v), np.sin(beta + v)]), dtype=float)
        nbi = np.ascontiguousarray(np.stack([self._nb, self._nb_has, self._nb_up]), dtype=np.int64)
        return c, ic, tab, nbi, np.ascontiguousarray(self._nb_bearing, dtype=float)

    def _gap_behind(self) -> float:
        """How far behind the obstacle's nearest point the gaps' surfaces begin (``settings.gap_window``), m."""
        return self.front + self.rear if self.settings.gap_window == "footprint" else math.inf

    def _echo_points(self, ranges: np.ndarray) -> tuple[np.ndarray, ...]:
        """Echo points (robot frame), which readings had an echo, and each point's lateral extent, (N, n_sonar).

        A sonar echo is known only within its transducer's sensitive cone (``validity_angle`` about
        the axis: a cylinder echoes up to there, :mod:`corridornav.sim.sonar`). Where an angular
        neighbour whose cone overlaps (:attr:`_neighbours`) reads the same range within
        ``settings.same_target``, both see one target in the overlap of their cones (Leonard &
        Durrant-Whyte's regions of constant depth): the point goes on the mean bearing of the
        transducers that agree, its bearing interval is the intersection of their cones (the span
        between their axes if that is empty, a wide target). Alone, the point is on the axis and the
        interval the whole cone. Returns ``ex, ey, echo, ey_lo, ey_hi``.
        """
        ring = self.ring
        r = np.asarray(ranges, dtype=float)
        echo = np.isfinite(r) & (r < ring.range_max)
        rr = np.where(echo, r, 0.0)
        beta = ring.poses[:, 2]
        v = ring.validity_angle
        total = np.broadcast_to(beta, r.shape).copy()
        count = np.ones(r.shape)
        lo, hi = total - v, total + v
        amin, amax = total.copy(), total.copy()
        nb, has, bk, up = self._nb, self._nb_has, self._nb_bearing, self._nb_up
        tol = self.settings.same_target
        echo_nb, rr_nb = echo[:, nb], rr[:, nb]  # (N, n_sonar, D): each transducer's neighbours
        agree = has & echo[:, :, None] & echo_nb & (np.abs(rr[:, :, None] - rr_nb) <= tol)
        # a neighbour that reads nothing as near sees no target where its cone overlaps (a cylinder, the target
        # that echoes off the axis, echoes in every cone that holds its centre's direction): not there
        clear = has & echo[:, :, None] & ~(echo_nb & (rr_nb <= rr[:, :, None] + tol))
        for d in range(nb.shape[1]):  # the neighbours in the pairs' order: the sums are those of one pair at a time
            ag = agree[:, :, d]
            total += np.where(ag, bk[:, d], 0.0)
            count += ag
            lo = np.where(ag, np.maximum(lo, bk[:, d] - v), lo)
            hi = np.where(ag, np.minimum(hi, bk[:, d] + v), hi)
            amin = np.where(ag, np.minimum(amin, bk[:, d]), amin)
            amax = np.where(ag, np.maximum(amax, bk[:, d]), amax)
        for d in range(nb.shape[1]):
            cl = clear[:, :, d]
            hi = np.where(cl & up[:, d], np.minimum(hi, np.maximum(bk[:, d] - v, beta)), hi)
            lo = np.where(cl & ~up[:, d], np.maximum(lo, np.minimum(bk[:, d] + v, beta)), lo)
        empty = lo > hi
        lo, hi = np.where(empty, amin, lo), np.where(empty, amax, hi)
        mean_bearing = total / count
        px, py = ring.poses[:, 0], ring.poses[:, 1]
        # ey over the bearing interval [lo, hi] (|interval| < pi): its extremes are at the ends or at +-pi/2
        ys = np.stack([py + rr * np.sin(lo), py + rr * np.sin(hi)])
        up = (lo < np.pi / 2) & (hi > np.pi / 2)
        down = (lo < -np.pi / 2) & (hi > -np.pi / 2)
        ey_lo = np.where(down, py - rr, ys.min(axis=0))
        ey_hi = np.where(up, py + rr, ys.max(axis=0))
        return px + rr * np.cos(mean_bearing), py + rr * np.sin(mean_bearing), echo, ey_lo, ey_hi

    def step(self, ranges: np.ndarray, x_tilde: np.ndarray, dt: float, prefer: float | np.ndarray | None = None,
             motion: tuple[np.ndarray, np.ndarray] | None = None, force: np.ndarray | None = None,
             bounds: np.ndarray | None = None, heading: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """One period: readings in, ``psi`` and ``omega_p`` out (plus ``x_a``, ``f_t``, ``f_r``, ``obstacle``, ...).

        Runs the numba stages (``settings.backend = "compiled"``, :mod:`._avoidance_kernels`) or the numpy
        reference (:meth:`_step_reference`, whose documentation lists the parameters); both give the same numbers.
        The compiled backend returns rows of two per-period buffers (new arrays every period, but copy a field
        before writing into it).
        """
        if self.backend == "compiled":
            out = self._step_compiled(ranges, x_tilde, dt, prefer, motion, force, bounds, heading)
            if out is not None:
                return out
        return self._step_reference(ranges, x_tilde, dt, prefer, motion, force, bounds, heading)

    def _step_compiled(self, ranges: Any, x_tilde: Any, dt: float, prefer: Any, motion: Any, force: Any, bounds: Any,
                       heading: Any) -> dict[str, np.ndarray] | None:
        """:meth:`step` as the numba stages over the robots; None for input they do not take (the reference runs)."""
        n, m = self.x_a.shape[0], self.ring.n
        r = ranges
        if not (type(r) is np.ndarray and r.dtype == np.float64 and r.shape == (n, m) and self._scratch[2].shape[1] == n):
            return None
        x = _vector(x_tilde, n)
        p, f = _vector(prefer, n, broadcast=True), _vector(force, n, broadcast=True)
        u_m, w_m = (None, None) if motion is None else (_vector(motion[0], n), _vector(motion[1], n))
        b = None if bounds is None else np.ascontiguousarray(bounds, dtype=float)
        if x is None or (motion is not None and (u_m is None or w_m is None)) or (b is not None and b.shape != (n, 2)):
            return None
        st, g, k = self.settings, self.gains, _avoidance_kernels()
        contact = st.contact_depth is not None and bounds is not None and heading is not None
        witness = self._witness(heading) if contact else _NO_WITNESS
        c, ic, tab, nbi, nbb = self._kernel_args
        sm, bm, sn, bn, pf, pb, push_x, push_y = self._scratch
        dt = float(dt)
        r = np.ascontiguousarray(r)
        fo, bo, n_push = k.avoidance_begin(
            r, x, _or_empty(p), p is not None, dt, _or_empty(u_m), _or_empty(w_m), motion is not None, c, ic, tab, nbi,
            nbb, sm, bm, sn, bn, self.x_a, self.side, self._mx, self._my, self._mem, self._age, self._mlo, self._mhi,
            push_x, push_y)
        # the bearings of the remembered points that push: numpy's arctan2, as the reference (module docstring)
        push_b = np.arctan2(push_y[:n_push], push_x[:n_push]) if n_push else _EMPTY
        k.avoidance_end(dt, math.exp(-g.K * dt / g.B), c, ic, tab, sm, bm, sn, bn, bn, self.x_a, self.side, self._stuck,
                        self._committed, self._mx, self._my, self._mem, self._mlo, self._mhi, push_b, fo, bo, pf, pb,
                        _or_empty2(b), b is not None, witness, contact, _or_empty(f), f is not None)
        return {"psi": fo[0], "omega_p": fo[1], "x_a": fo[2], "f_t": fo[3], "f_r": fo[4], "obstacle": bo[0],
                "remembered": bo[1], "gap_left": fo[5], "gap_right": fo[6], "speed": fo[7], "swing_refused": bo[2]}

    def _witness(self, heading: Any) -> np.ndarray:
        """The wall-contact test's witnesses, shape (N, n_sonar), bool, for headings (N,): the echoes no plane wall
        could have returned, since a plane echoes only within the cone's half-angle of its normal (+-90 deg from the
        corridor). Both backends use it."""
        beam = self.ring.poses[None, :, 2] + np.asarray(heading, dtype=float)[:, None]
        incidence = np.abs(np.angle(np.exp(1j * (np.abs(np.angle(np.exp(1j * beam))) - np.pi / 2))))
        return np.ascontiguousarray(incidence > self.ring.validity_angle + self.settings.contact_angle_margin)

    def _step_reference(self, ranges: np.ndarray, x_tilde: np.ndarray, dt: float, prefer: float | np.ndarray | None = None,
                        motion: tuple[np.ndarray, np.ndarray] | None = None, force: np.ndarray | None = None,
                        bounds: np.ndarray | None = None, heading: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The numpy reference of :meth:`step` (the compiled stages' oracle): ``psi``, ``omega_p``, ``x_a``, ``f_t``, ...

        Parameters
        ----------
        ranges : ndarray, shape (N, n_sonar), m
        x_tilde : ndarray, shape (N,), m
            The estimate; only breaks a tie (toward the centre line).
        dt : float, s
        prefer : float or ndarray, shape (N,), optional
            Tie-break side (+1 left, -1 right; 0 or None: toward the centre line).
        motion : (ndarray, ndarray), shape (N,) each, (m/s, rad/s), optional
            The robot's measured ``(u, omega)`` over the period, to move the remembered points.
        force : ndarray, shape (N,), optional
            ``free-space``: a side imposed for the episode where non-zero (+1 left, -1 right), e.g.
            away from a followed wall or toward a junction's branch.
        bounds : ndarray, shape (N, 2), m, optional
            ``free-space``: lateral distances of the walls on the left and right as the estimator
            knows them; a side without an echo ends there (a specular wall seen at a slant gives
            no echo, which is not free space). Default: the ring's range.
        heading : ndarray, shape (N,), rad, optional
            ``free-space``: the robot's heading against the walls of ``bounds`` (the estimate's
            ``phi``), for the wall-contact test (``AvoidanceSettings.contact_depth``).
        """
        g = self.gains
        r = np.asarray(ranges, dtype=float)
        n = r.shape[0]
        obst = self.selector.mask(self.ring, r) & (r <= g.d_max)
        f = np.where(obst, force_magnitude(np.where(obst, r, np.inf), g), 0.0)
        tie = -np.sign(x_tilde) + (x_tilde == 0)  # toward the centre line, left at 0
        if prefer is not None:
            p = np.broadcast_to(np.asarray(prefer, dtype=float), (n,))
            tie = np.where(p != 0, np.sign(p), tie)
        if self.settings.policy == "legacy":
            f_t = np.clip(np.max(f * self._cos[None, :], axis=1, initial=0.0), 0.0, g.a)
            f_r = -(f * self._sin[None, :]).sum(axis=1)
            self._legacy_side(f_t, f_r, tie)
            extra: dict[str, np.ndarray] = {"remembered": np.zeros(n, dtype=bool), "gap_left": np.zeros(n),
                                            "gap_right": np.zeros(n), "speed": np.ones(n),
                                            "swing_refused": np.zeros(n, dtype=bool)}
        else:
            f_t, f_r, extra = self._free_space(r, obst, f, tie, dt, motion, force, bounds, heading)
        self.x_a = impedance_step(self.x_a, f_t, g, dt)
        psi = self.x_a * self.side
        return {"psi": psi, "omega_p": np.asarray(avoidance_turn_rate(psi, g), dtype=float), "x_a": self.x_a.copy(),
                "f_t": f_t, "f_r": f_r, "obstacle": obst.any(axis=1), **extra}

    def _legacy_side(self, f_t: np.ndarray, f_r: np.ndarray, tie: np.ndarray) -> None:
        """The first build's latch: ``sign(f_r)`` when an episode starts, a tie to ``tie``, flips on ``|f_r| > flip a``."""
        g = self.gains
        starting = (self.side == 0) | (self.x_a <= self.relatch * g.a)
        side_new = np.where(np.abs(f_r) > self.tie * f_t, np.sign(f_r), tie)
        strong_flip = (np.abs(f_r) > self.flip * g.a) & (np.sign(f_r) != self.side)
        self.side = np.where((f_t > 0) & (starting | strong_flip), side_new, self.side)

    def _free_space(self, r: np.ndarray, obst: np.ndarray, f: np.ndarray, tie: np.ndarray, dt: float,
                    motion: tuple[np.ndarray, np.ndarray] | None,
                    force: np.ndarray | None,
                    bounds: np.ndarray | None,
                    heading: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Forces with the remembered obstacle, and the side by the wider gap; returns ``f_t``, ``f_r``, extras."""
        g, st = self.gains, self.settings
        n = r.shape[0]
        self._age += dt
        seen = self.selector.mask(self.ring, r) & (r <= st.memory_range)
        # only robots with an obstacle in sight or in memory need the rest (most robots, most periods, have none)
        rows = np.flatnonzero(self._mem.any(axis=1) | seen.any(axis=1) | obst.any(axis=1))
        f_t, f_r, gl, gr, speed = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.ones(n)
        virt_any, near_any, front_any = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        hit_l, hit_r, near_side = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool), np.zeros(n)
        if rows.size:
            (f_t[rows], f_r[rows], gl[rows], gr[rows], virt_any[rows], near_any[rows], front_any[rows],
             speed[rows], hit_l[rows], hit_r[rows], near_side[rows]) = self._forces_and_gaps(
                rows, r[rows], obst[rows], f[rows], seen[rows], dt, motion, bounds, heading)
        h = st.gap_hysteresis
        # equal gaps: away from the echoes' side (sign f_r) unless they are symmetric, then the tie-break
        even = np.where(np.abs(f_r) > self.tie * f_t, np.sign(f_r), tie)
        by_gap = np.where(gl > gr + h, 1.0, np.where(gr > gl + h, -1.0, even))
        fits = 2.0 * self._lane
        if st.keep_near:
            # an obstacle wholly on one side of the robot's axis is passed on the robot's side when that gap fits:
            # the wider gap beyond it is reached only by crossing in front of it
            near_fits = ((near_side > 0) & (gl >= fits + h)) | ((near_side < 0) & (gr >= fits + h))
            by_gap = np.where(near_fits, near_side, by_gap)
        episode = near_any | (f_t > 0)
        # the side is (re)decided only about an obstacle ahead of the front edge (one beside the body is being passed)
        deciding = episode & front_any & ((self.side == 0) | (self.x_a <= st.decide * g.a / g.K))
        # a latched side whose gap has become too narrow for the robot (a new obstacle) yields to a wider one
        g_cur = np.where(self.side > 0, gl, gr)
        g_oth = np.where(self.side > 0, gr, gl)
        # (only toward a gap the robot fits through: flipping between two narrow gaps reverses psi back and forth)
        # ... and, with settings.reroute, to one wider by that much: the gaps first measured about an obstacle can
        # miss what narrows them (a surface beside the body in the window at first sight, a wall side never seen)
        reroute = math.inf if st.reroute is None else float(st.reroute)
        blocked = ((self.side != 0) & (((g_cur < fits) & (g_oth > g_cur + h)) | (g_oth > g_cur + reroute))
                   & (g_oth >= fits) & episode & front_any)
        side = np.where(deciding, by_gap, np.where(blocked, -self.side, self.side))
        # no flip whose turn would swing the footprint (the rear overhang) into a surface beside the body
        refused = (self.side != 0) & (side == -self.side) & np.where(side > 0, hit_l, hit_r)
        side = np.where(refused, self.side, side)
        # held by the governor before a face for stuck_time: the gaps beside it are not seen (specular faces,
        # surfaces beside the robot entering and leaving the window as it turns), so the side goes toward the
        # corridor's room (the tie-break: the centre line, or away from the followed wall) and stays
        self._stuck = np.where(episode & (speed < 0.25), self._stuck + dt, 0.0)
        newly = (self._stuck >= st.stuck_time) & ~self._committed
        side = np.where(self._committed, self.side, np.where(newly, tie, side))
        self._committed |= newly
        if force is not None:
            fz = np.broadcast_to(np.asarray(force, dtype=float), (n,))
            side = np.where(episode & (fz != 0), np.sign(fz), side)
        # released once nothing is remembered and the swerve has died down
        done = ~episode & (self.x_a <= st.relatch * g.a / g.K)
        self.side = np.where(done, 0.0, side)
        self._committed &= ~done
        return f_t, f_r, {"remembered": virt_any, "gap_left": gl, "gap_right": gr, "speed": speed,
                          "swing_refused": refused}

    def _forces_and_gaps(self, rows: np.ndarray, r: np.ndarray, obst: np.ndarray, f: np.ndarray, seen: np.ndarray, dt: float,
                         motion: tuple[np.ndarray, np.ndarray] | None, bounds: np.ndarray | None,
                         heading: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        """For the robots ``rows``: move and refresh the memory, eq. (12) with the remembered points, the gaps."""
        g, st = self.gains, self.settings
        mx, my = self._mx[rows], self._my[rows]
        if motion is not None:
            mx, my = _move_points(mx, my, np.asarray(motion[0], float)[rows], np.asarray(motion[1], float)[rows], dt)
        ex, ey, echo, ey_lo, ey_hi = self._echo_points(r)
        mx, my = np.where(seen, ex, mx), np.where(seen, ey, my)
        mlo = np.where(seen, ey - ey_lo, self._mlo[rows])
        mhi = np.where(seen, ey_hi - ey, self._mhi[rows])
        self._mlo[rows], self._mhi[rows] = mlo, mhi
        age = np.where(seen, 0.0, self._age[rows])
        mem = (self._mem[rows] | seen) & (mx > -(self.rear + st.pass_margin)) & (np.abs(my) <= self._lane)
        mem &= age <= st.memory_time
        self._mx[rows], self._my[rows], self._age[rows], self._mem[rows] = mx, my, age, mem
        # points beside the body (behind the footprint's front edge) are being passed: turning away from them would
        # swing the rear into them, so they neither push nor count as the obstacle of the gaps; kept until passed
        ahead = mx > self.front
        virt = mem & ~obst  # remembered points no transducer sees now ...
        push = virt & ahead  # ... act as echoes while ahead
        d_v = np.maximum(np.hypot(mx, my) - self._radius, 0.0)
        b_v = np.arctan2(my, mx)
        f_v = np.where(push, force_magnitude(np.where(push, d_v, np.inf), g), 0.0)
        f_t = np.maximum(np.max(f * self._cos[None, :], axis=1, initial=0.0), np.max(f_v * np.cos(b_v), axis=1, initial=0.0))
        f_t = np.clip(f_t, 0.0, g.a)
        f_r = -(f * self._sin[None, :]).sum(axis=1) - (f_v * np.sin(b_v)).sum(axis=1)
        near = mem & (d_v <= g.d_max)  # remembered points within reach of the force: the episode (its side) goes on
        px = np.concatenate([ex, mx], axis=1)
        py = np.concatenate([ey, my], axis=1)
        surf = np.concatenate([echo, mem], axis=1)
        ob = np.concatenate([obst & (ex > self.front), near & ahead], axis=1)
        cap = self.ring.range_max if bounds is None else np.clip(np.asarray(bounds, dtype=float)[rows], 0.0, self.ring.range_max)
        extent = (np.concatenate([ey_lo, my - mlo], axis=1), np.concatenate([ey_hi, my + mhi], axis=1))
        contact, witness = None, None
        if st.contact_depth is not None and bounds is not None and heading is not None:
            contact = (float(st.contact_depth), float(st.contact_lateral))
            witness = np.concatenate([self._witness(np.asarray(heading, dtype=float)[rows]),
                                      np.zeros(mx.shape, dtype=bool)], axis=1)
        gl, gr = free_gaps(px, py, surf, ob, self.rear, st.gap_ahead, cap, extent, contact, witness, self._gap_behind())
        # the side of the robot's axis the whole obstacle (its points' lateral extents) is on: +1 right of it (the
        # robot is on its left), -1 left of it, 0 where it straddles the axis
        o_hi = np.where(ob, extent[1], -np.inf).max(axis=1, initial=-np.inf)
        o_lo = np.where(ob, extent[0], np.inf).min(axis=1, initial=np.inf)
        near_side = np.where(ob.any(axis=1) & (o_hi < 0.0), 1.0, np.where(ob.any(axis=1) & (o_lo > 0.0), -1.0, 0.0))
        # ... and whether crossing in front of it to its far side is out of reach: the lateral shift that takes
        # (the footprint's far edge past the obstacle's far extent) exceeds what the swerve's largest heading,
        # psi_max = a/K, gains over the distance left before the footprint's front meets it
        shift = self.half_width + np.where(near_side > 0, -o_lo, o_hi)
        room = np.where(ob, px, np.inf).min(axis=1, initial=np.inf) - self.front
        near_side = np.where(np.maximum(room, 0.0) * math.tan(min(g.a / g.K, 1.5)) < shift, near_side, 0.0)
        if st.swing_margin is None:
            hit_l = hit_r = np.zeros(len(rows), dtype=bool)
        else:
            hit_l, hit_r = swing_hits(px, py, surf, 2.0 * self.x_a[rows], self.front, self.rear, self.half_width,
                                      float(st.swing_margin))
        return (f_t, f_r, gl, gr, np.asarray(virt.any(axis=1)), np.asarray(near.any(axis=1)), np.asarray(ob.any(axis=1)),
                self._governor(px, py, ob, extent), hit_l, hit_r, near_side)

    def _governor(self, px: np.ndarray, py: np.ndarray, ob: np.ndarray, extent: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """The speed factor of ``settings.slow_range`` from obstacle points ``(px, py)`` (robot frame, m), (N,).

        A point blocks when the lateral interval it may occupy (``extent``, see :func:`free_gaps`) meets
        the robot's width ``[-half_width, half_width]``.
        """
        st = self.settings
        if st.slow_range is None:
            return np.ones(px.shape[0])
        lo, hi = extent
        block = ob & (px > 0) & (hi >= -self.half_width) & (lo <= self.half_width)
        # from the circle through the front corners: stopped at stop_range, the robot can turn on the spot
        c = np.where(block, np.hypot(px, py) - math.hypot(self.front, self.half_width), np.inf).min(axis=1, initial=np.inf)
        return np.clip((c - st.stop_range) / (st.slow_range - st.stop_range), 0.0, 1.0)
