"""Odometric update of the error states, eqs. (19)-(20), with its error model.

Legend: ``v_l, v_r`` wheel rim speeds (m/s), ``b`` track width (m), ``u = (v_l + v_r)/2`` (m/s),
``omega = (v_r - v_l)/b`` (rad/s), ``dt`` (s) the period over which the speeds were held.

Eq. (19) restarts the odometric states from the fused estimate; eq. (20) integrates eq. (2):
``phi2(k) = phi2(k-1) + omega dt`` and ``x2(k) = x2(k-1) + u dt sin(phi2(k))``. With ``u`` and
``omega`` held over the period, eq. (2) integrates exactly to
``x2(k) = x2(k-1) + u dt sin(phi2(k-1) + omega dt/2) sinc(omega dt/2)``
(the same closed form as :func:`corridornav.analysis.law.sampled_step`); ``scheme="exact"`` (the
default) uses it, ``scheme="paper"`` the paper's first-order form.

Error model (the process noise the information filter needs, see docs/references.md): each wheel's travel
``s_i = v_i dt`` is off by a zero-mean error of standard deviation
``sqrt((wheel_noise |s_i|)^2 + q_tick^2)`` with ``q_tick = 2 pi r_wheel / ticks_per_rev / sqrt(12)``
(encoder quantisation); the systematic radius and track errors of :class:`OdometryModel` add
``2 radius_error |s|/b`` and ``track_error |omega dt|`` of heading error per period, treated as
white (a conservative reading: the true errors are biases, small over the seconds the filter relies
on odometry alone). These map to ``(x_tilde, phi)`` through the Jacobian of eq. (20).
"""

from __future__ import annotations

import math

import numpy as np

from ..robot import RobotProfile

__all__ = ["body_velocity", "check_wheel_speeds", "odometry_jacobian", "odometry_jacobian_reference", "odometry_noise",
           "odometry_noise_reference", "odometry_step", "odometry_step_reference"]

SCHEMES = ("exact", "paper")


def check_wheel_speeds(wheel_speeds: object, n: int | None = None, name: str = "Observation.wheel_speeds") -> np.ndarray:
    """Validate wheel speeds: finite, shape ``(N, 2)`` (left, right) in m/s.

    Raises
    ------
    ValueError
        Wrong shape, NaN or infinite values.
    """
    try:
        w = np.asarray(wheel_speeds, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected a numeric array of shape (N, 2), got {type(wheel_speeds).__name__}") from exc
    if w.ndim == 1 and w.shape == (2,) and n in (None, 1):
        w = w[None, :]
    if w.ndim != 2 or w.shape[1] != 2 or (n is not None and w.shape[0] != n):
        raise ValueError(f"{name}: expected shape ({n if n is not None else 'N'}, 2) (left, right wheel in m/s), got shape "
                         f"{w.shape}")
    if not np.all(np.isfinite(w)):
        i = int(np.argwhere(~np.isfinite(w))[0, 0])
        raise ValueError(f"{name}: expected finite wheel speeds in m/s, got {w[i].tolist()} for robot {i}")
    return w


def body_velocity(wheel_speeds: np.ndarray, track_width: float) -> tuple[np.ndarray, np.ndarray]:
    """``(u, omega)`` from left/right wheel speeds, shape (N, 2) -> two (N,) arrays."""
    w = np.asarray(wheel_speeds, dtype=float)
    return (w[:, 0] + w[:, 1]) / 2, (w[:, 1] - w[:, 0]) / track_width


def odometry_step(
    x_tilde: np.ndarray, phi: np.ndarray, u: np.ndarray, omega: np.ndarray, dt: float, scheme: str = "exact"
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (20): the error states after one period of ``(u, omega)`` held.

    Parameters
    ----------
    x_tilde, phi : ndarray, shape (N,), m and rad
        States at the period's start (eq. 19: the fused estimate).
    u, omega : ndarray, shape (N,), m/s and rad/s
    dt : float, s
    scheme : {"exact", "paper"}

    Returns
    -------
    x_tilde, phi : ndarray, shape (N,)

    Examples
    --------
    >>> x, p = odometry_step(np.array([0.0]), np.array([0.0]), np.array([0.3]), np.array([0.0]), 0.1)
    >>> float(x[0]), float(p[0])
    (0.0, 0.0)
    """
    if scheme not in SCHEMES:
        raise ValueError(f"scheme: expected one of {', '.join(SCHEMES)}, got {scheme!r}")
    args = _vectors(x_tilde, phi, u, omega)
    if args is None:
        return odometry_step_reference(x_tilde, phi, u, omega, dt, scheme)
    from ._kernels import odometry_step_nb

    xv, pv, uv, wv = args
    return odometry_step_nb(xv, pv, uv, wv, float(dt), scheme == "exact")


def odometry_step_reference(
    x_tilde: np.ndarray, phi: np.ndarray, u: np.ndarray, omega: np.ndarray, dt: float, scheme: str = "exact"
) -> tuple[np.ndarray, np.ndarray]:
    """The numpy form of :func:`odometry_step` (any broadcastable shapes): the compiled kernel's oracle."""
    phi_new = phi + omega * dt
    if scheme == "exact":
        half = omega * dt / 2
        return x_tilde + u * dt * np.sin(phi + half) * np.sinc(half / np.pi), phi_new
    if scheme == "paper":
        return x_tilde + u * dt * np.sin(phi_new), phi_new
    raise ValueError(f"scheme: expected one of {', '.join(SCHEMES)}, got {scheme!r}")


def _vectors(*arrays: object) -> tuple[np.ndarray, ...] | None:
    """The arguments as contiguous float64 vectors of one length (the kernels' input), else None."""
    out = tuple(np.ascontiguousarray(a, dtype=float) for a in arrays)
    n = out[0].shape
    return out if len(n) == 1 and all(a.shape == n for a in out) else None


def odometry_jacobian(phi: np.ndarray, u: np.ndarray, omega: np.ndarray, dt: float, scheme: str = "exact") -> np.ndarray:
    """Jacobian ``F = d(x+, phi+)/d(x, phi)`` of :func:`odometry_step`, shape (N, 2, 2)."""
    if scheme not in SCHEMES:
        raise ValueError(f"scheme: expected one of {', '.join(SCHEMES)}, got {scheme!r}")
    args = _vectors(phi, u, omega)
    if args is None:
        return odometry_jacobian_reference(phi, u, omega, dt, scheme)
    from ._kernels import odometry_jacobian_nb

    pv, uv, wv = args
    return odometry_jacobian_nb(pv, uv, wv, float(dt), scheme == "exact")


def odometry_jacobian_reference(phi: np.ndarray, u: np.ndarray, omega: np.ndarray, dt: float,
                                scheme: str = "exact") -> np.ndarray:
    """The numpy form of :func:`odometry_jacobian`: the compiled kernel's oracle."""
    n = np.shape(phi)[0]
    F = np.zeros((n, 2, 2))
    F[:, 0, 0] = 1.0
    F[:, 1, 1] = 1.0
    if scheme == "exact":
        half = omega * dt / 2
        F[:, 0, 1] = u * dt * np.cos(phi + half) * np.sinc(half / np.pi)
    elif scheme == "paper":
        F[:, 0, 1] = u * dt * np.cos(phi + omega * dt)
    else:
        raise ValueError(f"scheme: expected one of {', '.join(SCHEMES)}, got {scheme!r}")
    return F


def odometry_noise(
    phi: np.ndarray, wheel_speeds: np.ndarray, dt: float, robot: RobotProfile, floor: tuple[float, float] = (1e-4, 1e-4)
) -> np.ndarray:
    """Process noise ``Q`` of eq. (24) for one odometric period, shape (N, 2, 2).

    Parameters
    ----------
    phi : ndarray, shape (N,), rad
        Heading at the period's start.
    wheel_speeds : ndarray, shape (N, 2), m/s
    dt : float, s
    robot : RobotProfile
        Its :class:`OdometryModel`, track width and wheel radius.
    floor : (float, float), (m, rad) per sqrt(s)
        Standard deviations per square root of a second added to ``x_tilde`` and ``phi``
        (model mismatch: walls not exactly straight, wheel slip); a random walk of
        ``floor^2 dt`` per period.
    """
    om = robot.odometry
    q_tick = 2 * math.pi * robot.wheel_radius / om.ticks_per_rev / math.sqrt(12.0)
    ph = np.ascontiguousarray(phi, dtype=float)
    w = np.ascontiguousarray(wheel_speeds, dtype=float)
    if ph.ndim != 1 or w.shape != (ph.shape[0], 2):
        return odometry_noise_reference(phi, wheel_speeds, dt, robot, floor)
    from ._kernels import odometry_noise_nb

    return odometry_noise_nb(ph, w, float(dt), float(robot.track_width), float(om.wheel_noise), q_tick,
                             float(om.radius_error), float(om.track_error), float(floor[0]), float(floor[1]))


def odometry_noise_reference(
    phi: np.ndarray, wheel_speeds: np.ndarray, dt: float, robot: RobotProfile, floor: tuple[float, float] = (1e-4, 1e-4)
) -> np.ndarray:
    """The numpy form of :func:`odometry_noise`: the compiled kernel's oracle."""
    om = robot.odometry
    b = robot.track_width
    s = np.asarray(wheel_speeds, dtype=float) * dt
    q_tick = 2 * math.pi * robot.wheel_radius / om.ticks_per_rev / math.sqrt(12.0)
    var_w = (om.wheel_noise * np.abs(s)) ** 2 + q_tick**2  # (N, 2)
    ds = (s[:, 0] + s[:, 1]) / 2
    dth = (s[:, 1] - s[:, 0]) / b
    var_s = (var_w[:, 0] + var_w[:, 1]) / 4
    var_t = (var_w[:, 0] + var_w[:, 1]) / b**2 + (2 * om.radius_error * np.abs(ds) / b) ** 2 + (om.track_error * dth) ** 2
    cov_st = (var_w[:, 1] - var_w[:, 0]) / (2 * b)
    # x+ = x + ds sin(phi + dth/2) (to first order), phi+ = phi + dth
    a = np.sin(phi + dth / 2)
    c = ds * np.cos(phi + dth / 2) / 2
    Q = np.empty((s.shape[0], 2, 2))
    Q[:, 0, 0] = a * a * var_s + 2 * a * c * cov_st + c * c * var_t + floor[0] ** 2 * dt
    Q[:, 0, 1] = a * cov_st + c * var_t
    Q[:, 1, 0] = Q[:, 0, 1]
    Q[:, 1, 1] = var_t + floor[1] ** 2 * dt
    return Q
