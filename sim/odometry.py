"""Encoder-level odometry of a differential drive: what the robot's encoders report, and the true motion.

The robot's firmware turns a rim-speed set-point ``v`` into a wheel rotation ``v / r`` with the
*nominal* radius ``r`` (``RobotProfile.wheel_radius``); the encoders count that rotation
(``ticks_per_rev`` per turn) and report it back as ``ticks * 2 pi r / ticks_per_rev``. The ground
sees something else (:class:`~corridornav.design.robot.OdometryModel`):

- systematic radius errors: the true radii are ``r / (1 + e)`` (right) and ``r / (1 - e)`` (left),
  ``e = radius_error``, so the odometry over-reads the right wheel and under-reads the left;
- a systematic track error: the true track is ``b / (1 + track_error)``;
- per-wheel noise: each period, each wheel's ground travel is scaled by ``1 + wheel_noise * N(0, 1)``;
- slip: with probability ``slip_prob`` per period, a wheel loses a fraction ``U(0, slip_max)`` of its
  travel (the encoder still counts the rotation).

So reported / true travel of a wheel has mean ``(1 + e)`` (right), ``(1 - e)`` (left) to first order,
and relative spread ``wheel_noise``; ``tests/sim/test_odometry.py`` checks these statistics.
"""

from __future__ import annotations

import math

import numpy as np
from corridornav.design.robot import RobotProfile

from . import _kernels

__all__ = ["SLIP_MAX", "Odometry"]

#: Largest fraction of a period's travel lost in one slip.
SLIP_MAX = 0.5

#: Random numbers the model draws per robot and period (normals for the two wheels, uniforms for slip).
N_DRAWS = 6


class Odometry:
    """Wheel ground-travel factors and encoder counts for ``N`` robots.

    Parameters
    ----------
    robot : RobotProfile
    n : int
        Number of robots.
    enabled : bool
        False: perfect wheels (true = nominal radii and track, no noise, no slip, no quantisation).
    """

    def __init__(self, robot: RobotProfile, n: int, enabled: bool = True) -> None:
        m = robot.odometry
        self.enabled = bool(enabled)
        self.robot = robot
        e = m.radius_error if enabled else 0.0
        self.radius_factor = np.array([1.0 / (1.0 - e), 1.0 / (1.0 + e)])  # true / nominal radius, left, right
        self.true_track = robot.track_width / (1.0 + (m.track_error if enabled else 0.0))
        self.tick = 2 * math.pi * robot.wheel_radius / m.ticks_per_rev  # m of nominal rim travel per tick
        self.count = np.zeros((n, 2))  # cumulative nominal travel, m
        self.ticks = np.zeros((n, 2), dtype=np.int64)

    def ground_factors(self, draws: np.ndarray) -> np.ndarray:
        """True ground travel per nominal wheel travel, (N, 2), from ``draws`` (N, N_DRAWS) in this period.

        ``draws[:, 0:2]`` standard normals, ``draws[:, 2:6]`` uniforms on [0, 1).
        """
        d = np.asarray(draws, dtype=float)
        return self.ground_factors_from(d[:, 0:2], d[:, 2:6])

    def ground_factors_from(self, normal: np.ndarray, uniform: np.ndarray) -> np.ndarray:
        """:meth:`ground_factors` from the period's normals (N, >= 2) and uniforms (N, >= 4) as drawn (no copy).

        ``normal[:, 0:2]`` are the wheels' noise, ``uniform[:, 0:2]`` their slip draws, ``uniform[:, 2:4]`` the
        fractions lost (one compiled pass, :func:`._kernels.ground_factors`).
        """
        m = self.robot.odometry
        return _kernels.ground_factors(self.radius_factor, float(m.wheel_noise), float(m.slip_prob), SLIP_MAX, normal,
                                       uniform, self.enabled)

    def report(self, nominal_travel: np.ndarray, dt: float) -> np.ndarray:
        """Wheel rim speeds the encoders report for this period, (N, 2) m/s (left, right).

        ``nominal_travel`` (N, 2): wheel rotation in the period times the nominal radius, m.
        """
        if not self.enabled:
            return nominal_travel / dt
        return _kernels.encoder_counts(self.count, self.ticks, nominal_travel, self.tick, self.tick / dt)
