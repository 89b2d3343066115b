"""The task a gain set is designed for: corridor or wall, cruise speed, initial-error envelope, margins.

A :class:`Task` is what a user writes in TOML (``corridornav tune --task task.toml``); with a
:class:`~corridornav.design.robot.RobotProfile` it fixes every limit the tuner must respect
(:mod:`corridornav.design.tuning.constraints`).

Example TOML (every key optional; the values shown are the defaults of the paper's corridor)::

    name = "paper-corridor"
    corridor_width = 1.40        # m  (or: wall_distance = 0.50, m, for wall following)
    u_d = 0.3                    # m/s; "max" to maximise it (up to u_d_max)
    envelope_x = 0.45            # m, largest initial |x_tilde| (default: the wall clearance)
    envelope_phi_deg = 0.0       # deg, largest initial |phi|
    avoidance_allowance = 0.55   # rad/s of turn rate reserved for obstacle avoidance (eq. 11)
    turn_authority = 0.12        # rad/s the heading term must command at |phi| = the sonar validity angle
    caution = 0.45               # fraction of u_d the robot slows down by at the wall clearance (k of eq. 9)
    noise_gain_heading = 0.0     # 1/s: cap on k1/a1, the gain from a heading-estimate error to omega (0: off)
    noise_gain_lateral = 0.0     # 1/(m s): cap on k2 u_d/a2, the gain from a lateral-estimate error to omega (0: off)
    turn_rate_bound = "eq8"      # "eq8": k1 + k2 u_d (+ allowance) <= omega_max; "tight": sup over states of |omega|
    safety_target = 0.01         # largest per-run collision probability (95 % upper bound) the campaign must show

    [margins]
    turn_rate = 0.02             # rad/s below omega_max
    wheel_speed = 0.02           # m/s below the wheel limit
    forward_motion = 0.10        # fraction: k |x_tilde| <= (1 - 0.10) u_d on the operating set
    sonar_validity_deg = 0.5     # deg below the validity angle
    spectral_radius = 0.01       # rho(A_d) <= 1 - 0.01 at the robot's dt
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from typing import Any

from corridornav.analysis._io import ConfigError, builtin_names, check_keys, check_number, read_toml, resolve_source

from .robot import RobotProfile

__all__ = ["SONAR_BOUNDS", "TURN_RATE_BOUNDS", "Margins", "Task", "builtin_tasks", "load_task", "task_from_dict"]


#: How the turn-rate constraint bounds ``|omega|`` (:attr:`Task.turn_rate_bound`).
TURN_RATE_BOUNDS = ("eq8", "tight")
#: How the sonar-validity constraint bounds ``|phi(t)|`` from the envelope (:attr:`Task.sonar_bound`).
SONAR_BOUNDS = ("level-set", "trajectory")


@dataclass(frozen=True)
class Margins:
    """How far inside each limit the design must stay (SI units, radians).

    Parameters
    ----------
    turn_rate : float, rad/s
        ``k1 + k2 u_d + max|omega_p| <= omega_max - turn_rate``.
    wheel_speed : float, m/s
        ``sup (u + |omega + omega_p| track/2) <= wheel_speed_max - wheel_speed``.
    forward_motion : float
        Fraction: ``k x_op <= (1 - forward_motion) u_d`` (so ``u >= forward_motion u_d cos(phi)``).
    sonar_validity : float, rad
        ``sqrt(2 V(x0)) <= validity_angle - sonar_validity`` over the envelope.
    spectral_radius : float
        ``rho(A_d) <= 1 - spectral_radius`` for the linearised loop sampled at the robot's dt.
    chatter : float
        Fraction of the bound ``alpha_max dt`` kept free: ``|w(n+1) - w(n)| <= (1 - chatter) alpha_max dt``.
    """

    turn_rate: float = 0.02
    wheel_speed: float = 0.02
    forward_motion: float = 0.10
    sonar_validity: float = math.radians(0.5)
    spectral_radius: float = 0.01
    chatter: float = 0.0

    def __post_init__(self) -> None:
        check_number(self.turn_rate, "Margins.turn_rate", unit="rad/s", nonnegative=True)
        check_number(self.wheel_speed, "Margins.wheel_speed", unit="m/s", nonnegative=True)
        check_number(self.sonar_validity, "Margins.sonar_validity", unit="rad", nonnegative=True)
        for f in ("forward_motion", "spectral_radius", "chatter"):
            v = check_number(getattr(self, f), f"Margins.{f}", nonnegative=True)
            if v >= 1:
                raise ConfigError(f"Margins.{f}: expected a fraction in [0, 1), got {v!r}")


@dataclass(frozen=True)
class Task:
    """Corridor navigation (``corridor_width``) or wall following (``wall_distance``) with a robot.

    Parameters
    ----------
    name : str
        Identity (recorded in the gain set's provenance).
    corridor_width : float or None, m
        Width of the corridor; the desired line is its centre.
    wall_distance : float or None, m
        Desired distance to the followed wall (exactly one of ``corridor_width``, ``wall_distance``).
    u_d : float or None, m/s
        Cruise speed of eq. (9); ``None`` means "maximise it" up to ``u_d_max``.
    u_d_max : float or None, m/s
        Upper bound when ``u_d`` is maximised (default: the robot's wheel-speed limit).
    envelope_x : float or None, m
        Largest initial ``|x_tilde|`` the design must handle (default: the wall clearance).
    envelope_phi : float, rad
        Largest initial ``|phi|``.
    avoidance_allowance : float, rad/s
        Turn rate reserved for the avoidance term of eq. (11); the avoidance constants of the tuned
        set are scaled so that ``max|omega_p| <= avoidance_allowance``. The default 0.55 rad/s lets the paper's
        avoidance constants (``k_psi = 1.0``, ``gamma = 0.1``, ``a/K = 0.5``, ``max|omega_p| = 0.542`` rad/s) fit
        unscaled: weaker avoidance collides with the paper corridor's obstacles in simulation.
    turn_authority : float, rad/s
        Smallest turn rate the heading term of eq. (7) must command at ``|phi| = `` the sonar validity angle:
        ``k1 phi_v/(a1 + phi_v) >= turn_authority`` (constraint ``turn_authority``). Without it the tuner
        saturates the heading term at a tiny ``k1`` and the deployed robot cannot turn out of avoidance
        manoeuvres, doors and corners (see docs/tuning.md). The paper's gains give 0.103 rad/s. 0: off.
    caution : float
        Fraction of ``u_d`` by which eq. (9) slows the robot at the wall clearance:
        ``k x_op >= caution u_d`` (constraint ``caution``; the paper's gains with ``k = 0.3``: 0.45). Full
        speed at the wall (``k = 0``) collides at the wall-following corner in simulation. 0: off.
    noise_gain_heading, noise_gain_lateral : float, 1/s and 1/(m s)
        Caps on the slopes of eq. (7) at the origin, the gains from an estimate error to ``omega``:
        ``k1/a1 <= noise_gain_heading`` (rad/s per rad of heading error) and ``k2 u_d/a2 <= noise_gain_lateral``
        (rad/s per m of lateral error) (constraint ``noise_gain``). Steep slopes amplify the sonar/odometry
        estimate noise (the paper's gains: 0.4 and 0.12). 0: off (default).
    swerve_margin : float, m
        Clearance the footprint must keep from an obstacle edge on its path in the nominal encounter (first
        detection at ``d_max``; constraint ``swerve``, docs/tuning.md). Default 0.05 m.
    corner_width : float or None, m
        Width of the narrowest corridor at a 90 deg corner of the task (constraint ``corner``); default the
        corridor width (wall following: twice the wall distance).
    corner_bound : bool
        Replace the calibrated ``turn_authority`` by the derived corner bound (``k1 phi/(a1 + phi) >= u_d cos(phi)/R``
        at ``phi = pi/4``, ``R`` the largest arc through the narrowest corner; docs/tuning.md). Default False.
    sonar_bound : {"level-set", "trajectory"}
        How the constraint ``sonar_validity`` bounds the heading error reached from the envelope:
        ``"level-set"`` (default) by the Lyapunov level, ``sqrt(2 V(x0, phi0))`` (V of eq. 5 is non-increasing,
        so ``|phi(t)|`` stays below it; for the paper's gains 13.9 deg from x0 = 0.409 m where the trajectory
        reaches 3.3 deg: it caps ``k2`` far below what the sensor needs); ``"trajectory"``: the largest ``|phi|``
        along the sampled loop (zero-order hold at ``dt``) from a grid of envelope states (numeric; the CasADi
        stage imposes the same as path constraints along its trajectories), to be certified afterwards by the
        paved invariant set (claim ``certified_invariant_set``, interval-rigorous, whose cells keep the sonar
        validity for all time). docs/tuning.md.
    turn_rate_bound : {"eq8", "tight"}
        How the turn-rate and wheel-speed constraints bound ``|omega|``: ``"eq8"`` by eq. (8),
        ``k1 + k2 u_d`` (each factor bounded separately, very conservative; the claim
        ``omega_bound_with_avoidance`` then holds too), or ``"tight"`` by the law's actual ``sup |omega|`` over
        every state (linear in ``(k1, k2)`` on a state grid for fixed ``(a1, a2, k)``; re-checked by the
        interval-rigorous claim ``turn_rate_limit``; ``omega_bound_with_avoidance`` may then fail, as it does for
        the paper's gains). Default ``"eq8"`` (see docs/tuning.md).
    settle_tol : float
        Band of the settling time: ``|x_tilde| <= settle_tol envelope_x`` (and, with ``settle_on = "state"``,
        ``|phi| <= settle_tol validity_angle``).
    robustness : float
        Relative gain error the settling design must tolerate: the shooting problem also simulates
        ``(k1, k2, a1, a2)`` scaled by ``(1 - d, 1 + d, 1 + d, 1 - d)`` (less damping, more stiffness: the
        direction that enlarges the overshoot) and keeps that trajectory in the band too (0: off).
    settle_on : {"x_tilde", "state"}
        What must stay in the band: the lateral error (the output of the corridor task, default) or the
        whole state.
    horizon : float, s
        Horizon of the shooting problem and of the settling simulation.
    safety_target : float
        Largest per-run failure (collision or divergence) probability the deployed stack may have: the
        claim ``deployed_safety`` holds when the campaign's one-sided 95 % Clopper-Pearson upper bound
        is at most this (0.01 needs at least 299 failure-free runs).
    margins : Margins
    description : str
    """

    name: str = "custom"
    corridor_width: float | None = 1.40
    wall_distance: float | None = None
    u_d: float | None = 0.3
    u_d_max: float | None = None
    envelope_x: float | None = None
    envelope_phi: float = 0.0
    avoidance_allowance: float = 0.55
    turn_authority: float = 0.12
    caution: float = 0.45
    noise_gain_heading: float = 0.0
    noise_gain_lateral: float = 0.0
    swerve_margin: float = 0.05
    corner_width: float | None = None
    corner_bound: bool = False
    turn_rate_bound: str = "eq8"
    sonar_bound: str = "level-set"
    settle_tol: float = 0.02
    settle_on: str = "x_tilde"
    robustness: float = 0.01
    horizon: float = 25.0
    safety_target: float = 0.01
    margins: Margins = field(default_factory=Margins)
    description: str = ""

    def __post_init__(self) -> None:
        if (self.corridor_width is None) == (self.wall_distance is None):
            raise ConfigError(
                "Task: expected exactly one of corridor_width (m) and wall_distance (m), got "
                f"corridor_width={self.corridor_width!r}, wall_distance={self.wall_distance!r}"
            )
        if self.corridor_width is not None:
            check_number(self.corridor_width, "Task.corridor_width", unit="m", positive=True)
        if self.wall_distance is not None:
            check_number(self.wall_distance, "Task.wall_distance", unit="m", positive=True)
        if self.u_d is not None:
            check_number(self.u_d, "Task.u_d", unit="m/s", positive=True)
        if self.u_d_max is not None:
            check_number(self.u_d_max, "Task.u_d_max", unit="m/s", positive=True)
        if self.envelope_x is not None:
            check_number(self.envelope_x, "Task.envelope_x", unit="m", nonnegative=True)
        check_number(self.envelope_phi, "Task.envelope_phi", unit="rad", nonnegative=True)
        if self.envelope_phi >= math.pi / 2:
            raise ConfigError(f"Task.envelope_phi: expected less than pi/2 rad (90 deg), got {self.envelope_phi!r}")
        check_number(self.avoidance_allowance, "Task.avoidance_allowance", unit="rad/s", nonnegative=True)
        check_number(self.turn_authority, "Task.turn_authority", unit="rad/s", nonnegative=True)
        c = check_number(self.caution, "Task.caution", nonnegative=True)
        if c >= 1:
            raise ConfigError(f"Task.caution: expected a fraction in [0, 1), got {c!r}")
        tol = check_number(self.settle_tol, "Task.settle_tol", positive=True)
        if tol >= 1:
            raise ConfigError(f"Task.settle_tol: expected a fraction in (0, 1), got {tol!r}")
        check_number(self.horizon, "Task.horizon", unit="s", positive=True)
        st = check_number(self.safety_target, "Task.safety_target", positive=True)
        if st >= 1:
            raise ConfigError(f"Task.safety_target: expected a probability in (0, 1), got {st!r}")
        r = check_number(self.robustness, "Task.robustness", nonnegative=True)
        if r >= 0.5:
            raise ConfigError(f"Task.robustness: expected a fraction below 0.5, got {r!r}")
        check_number(self.noise_gain_heading, "Task.noise_gain_heading", unit="1/s", nonnegative=True)
        check_number(self.noise_gain_lateral, "Task.noise_gain_lateral", unit="1/(m s)", nonnegative=True)
        check_number(self.swerve_margin, "Task.swerve_margin", unit="m", nonnegative=True)
        if self.corner_width is not None:
            check_number(self.corner_width, "Task.corner_width", unit="m", positive=True)
        if not isinstance(self.corner_bound, bool):
            raise ConfigError(f"Task.corner_bound: expected true or false, got {self.corner_bound!r}")
        if self.turn_rate_bound not in TURN_RATE_BOUNDS:
            raise ConfigError(f"Task.turn_rate_bound: expected 'eq8' or 'tight', got {self.turn_rate_bound!r}")
        if self.sonar_bound not in SONAR_BOUNDS:
            raise ConfigError(f"Task.sonar_bound: expected 'level-set' or 'trajectory', got {self.sonar_bound!r}")
        if self.settle_on not in ("x_tilde", "state"):
            raise ConfigError(f"Task.settle_on: expected 'x_tilde' or 'state', got {self.settle_on!r}")
        if not isinstance(self.margins, Margins):
            raise ConfigError(f"Task.margins: expected a Margins, got {type(self.margins).__name__}")

    @property
    def maximise_speed(self) -> bool:
        """Whether ``u_d`` is a design variable."""
        return self.u_d is None

    def clearance(self, robot: RobotProfile) -> float:
        """Largest ``|x_tilde|`` before the footprint touches a wall (m)."""
        if self.corridor_width is not None:
            return robot.clearance(self.corridor_width)
        reach = robot.reach(robot.sonar.validity_angle)  # the footprint's reach at headings within validity
        c = float(self.wall_distance) - reach  # type: ignore[arg-type]
        if c <= 0:
            raise ConfigError(
                f"Task.wall_distance: expected more than the robot's reach {reach:.4g} m, "
                f"got {self.wall_distance}"
            )
        return c

    def corner_width_for(self, robot: RobotProfile) -> float:
        """Width (m) of the narrowest corridor at a corner: ``corner_width``, else the corridor width, else twice
        the wall distance."""
        del robot  # the width is the task's; the robot's footprint enters the corner bound itself
        if self.corner_width is not None:
            return float(self.corner_width)
        return float(self.corridor_width if self.corridor_width is not None else 2 * self.wall_distance)  # type: ignore[operator]

    def envelope(self, robot: RobotProfile) -> tuple[float, float]:
        """``(x0, phi0)``: the initial-error box ``|x_tilde| <= x0, |phi| <= phi0`` (m, rad)."""
        clear = self.clearance(robot)
        x0 = clear if self.envelope_x is None else float(self.envelope_x)
        if x0 > clear * (1 + 1e-12):
            raise ConfigError(
                f"Task.envelope_x: expected at most the wall clearance {clear:.4g} m of robot {robot.name!r}, got {x0}"
            )
        return min(x0, clear), float(self.envelope_phi)

    def limits(self, robot: RobotProfile):
        """The :class:`~corridornav.analysis.limits.Limits` of ``robot`` in this task."""
        from corridornav.analysis.limits import Limits

        footprint = robot.footprint
        assert footprint is not None, "RobotProfile.__post_init__ always sets the footprint polygon"
        return Limits(omega_max=robot.omega_max, wheel_speed_max=robot.wheel_speed_max, track_width=robot.track_width,
                      validity_angle=robot.sonar.validity_angle, clearance=self.clearance(robot), dt=robot.dt,
                      footprint=tuple((float(x), float(y)) for x, y in footprint))

    def replace(self, **changes: Any) -> Task:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The TOML structure (SI units; angles in degrees where the key says so)."""
        d: dict[str, Any] = {"name": self.name}
        if self.description:
            d["description"] = self.description
        if self.corridor_width is not None:
            d["corridor_width"] = self.corridor_width
        else:
            d["wall_distance"] = self.wall_distance
        d["u_d"] = self.u_d if self.u_d is not None else "max"
        if self.u_d_max is not None:
            d["u_d_max"] = self.u_d_max
        if self.envelope_x is not None:
            d["envelope_x"] = self.envelope_x
        d["envelope_phi_deg"] = math.degrees(self.envelope_phi)
        d["avoidance_allowance"] = self.avoidance_allowance
        d["turn_authority"] = self.turn_authority
        d["caution"] = self.caution
        d["noise_gain_heading"] = self.noise_gain_heading
        d["noise_gain_lateral"] = self.noise_gain_lateral
        d["swerve_margin"] = self.swerve_margin
        if self.corner_width is not None:
            d["corner_width"] = self.corner_width
        d["corner_bound"] = self.corner_bound
        d["turn_rate_bound"] = self.turn_rate_bound
        d["sonar_bound"] = self.sonar_bound
        d["settle_tol"] = self.settle_tol
        d["settle_on"] = self.settle_on
        d["robustness"] = self.robustness
        d["horizon"] = self.horizon
        d["safety_target"] = self.safety_target
        m = self.margins
        d["margins"] = {"turn_rate": m.turn_rate, "wheel_speed": m.wheel_speed, "forward_motion": m.forward_motion,
                        "sonar_validity_deg": math.degrees(m.sonar_validity), "spectral_radius": m.spectral_radius,
                        "chatter": m.chatter}
        return d


_TOP = ("name", "description", "corridor_width", "wall_distance", "u_d", "u_d_max", "envelope_x", "envelope_phi_deg",
        "avoidance_allowance", "turn_authority", "caution", "noise_gain_heading",
        "noise_gain_lateral", "swerve_margin", "corner_width", "corner_bound", "turn_rate_bound", "sonar_bound",
        "settle_tol", "settle_on",
        "robustness", "horizon", "safety_target", "margins")
_MARGINS = ("turn_rate", "wheel_speed", "forward_motion", "sonar_validity_deg", "spectral_radius", "chatter")


def task_from_dict(data: dict[str, Any], origin: str = "<dict>") -> Task:
    """Build a :class:`Task` from the TOML structure, validating every key.

    Raises
    ------
    ConfigError
        Unknown keys, non-numeric or out-of-range values, both or neither of corridor_width / wall_distance.
    """
    check_keys(data, _TOP, "task")
    kw: dict[str, Any] = {}
    for key in ("name", "description"):
        if key in data:
            if not isinstance(data[key], str):
                raise ConfigError(f"task.{key}: expected a string, got {data[key]!r}")
            kw[key] = data[key]
    kw.setdefault("name", os.path.splitext(os.path.basename(origin))[0] or "custom")
    if "wall_distance" in data:
        kw["wall_distance"] = check_number(data["wall_distance"], "task.wall_distance", unit="m", positive=True)
        kw["corridor_width"] = None
        if "corridor_width" in data:
            raise ConfigError("task.corridor_width: expected either corridor_width or wall_distance, got both")
    elif "corridor_width" in data:
        kw["corridor_width"] = check_number(data["corridor_width"], "task.corridor_width", unit="m", positive=True)
    if "u_d" in data:
        if data["u_d"] == "max":
            kw["u_d"] = None
        else:
            if isinstance(data["u_d"], str):
                raise ConfigError(f"task.u_d: expected a positive number in m/s or \"max\", got {data['u_d']!r}")
            kw["u_d"] = check_number(data["u_d"], "task.u_d", unit="m/s", positive=True)
    for key, unit in (("u_d_max", "m/s"), ("horizon", "s"), ("corner_width", "m")):
        if key in data:
            kw[key] = check_number(data[key], f"task.{key}", unit=unit, positive=True)
    for key, unit in (("envelope_x", "m"), ("avoidance_allowance", "rad/s"), ("turn_authority", "rad/s"),
                      ("noise_gain_heading", "1/s"), ("noise_gain_lateral", "1/(m s)"), ("swerve_margin", "m")):
        if key in data:
            kw[key] = check_number(data[key], f"task.{key}", unit=unit, nonnegative=True)
    if "envelope_phi_deg" in data:
        kw["envelope_phi"] = math.radians(check_number(data["envelope_phi_deg"], "task.envelope_phi_deg", unit="deg",
                                                       nonnegative=True))
    if "caution" in data:
        kw["caution"] = check_number(data["caution"], "task.caution", nonnegative=True)
    if "robustness" in data:
        kw["robustness"] = check_number(data["robustness"], "task.robustness", nonnegative=True)
    if "safety_target" in data:
        kw["safety_target"] = check_number(data["safety_target"], "task.safety_target", positive=True)
    if "corner_bound" in data:
        if not isinstance(data["corner_bound"], bool):
            raise ConfigError(f"task.corner_bound: expected true or false, got {data['corner_bound']!r}")
        kw["corner_bound"] = data["corner_bound"]
    if "settle_tol" in data:
        kw["settle_tol"] = check_number(data["settle_tol"], "task.settle_tol", positive=True)
    if "settle_on" in data:
        if data["settle_on"] not in ("x_tilde", "state"):
            raise ConfigError(f"task.settle_on: expected \"x_tilde\" or \"state\", got {data['settle_on']!r}")
        kw["settle_on"] = data["settle_on"]
    if "turn_rate_bound" in data:
        if data["turn_rate_bound"] not in TURN_RATE_BOUNDS:
            raise ConfigError(f"task.turn_rate_bound: expected \"eq8\" or \"tight\", got {data['turn_rate_bound']!r}")
        kw["turn_rate_bound"] = data["turn_rate_bound"]
    if "sonar_bound" in data:
        if data["sonar_bound"] not in SONAR_BOUNDS:
            raise ConfigError(f"task.sonar_bound: expected \"level-set\" or \"trajectory\", got {data['sonar_bound']!r}")
        kw["sonar_bound"] = data["sonar_bound"]
    if "margins" in data:
        m = data["margins"]
        if not isinstance(m, dict):
            raise ConfigError(f"task.margins: expected a table, got {m!r}")
        check_keys(m, _MARGINS, "task.margins")
        mk: dict[str, float] = {}
        for key in _MARGINS:
            if key in m:
                v = check_number(m[key], f"task.margins.{key}", nonnegative=True)
                deg = key == "sonar_validity_deg"
                mk["sonar_validity" if deg else key] = math.radians(v) if deg else v
        kw["margins"] = Margins(**mk)
    return Task(**kw)


def load_task(name_or_path: str | os.PathLike[str]) -> Task:
    """Load a task by built-in name (see :func:`builtin_tasks`) or from a TOML file.

    Examples
    --------
    >>> t = load_task("paper-corridor")
    >>> t.corridor_width, t.u_d
    (1.4, 0.3)
    """
    text, origin = resolve_source(name_or_path, "corridornav.design", "data/tasks", "task")
    return task_from_dict(read_toml(text, origin, "task"), origin)


def builtin_tasks() -> list[str]:
    """Names of the built-in tasks."""
    return builtin_names("corridornav.design", "data/tasks")
