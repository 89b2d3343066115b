"""The state estimator of section 5: sonar states + fuzzy covariances + decentralized information filter.

:class:`Estimator` owns everything between the readings and the estimate of ``(x_tilde, phi)``
for ``N`` robots at once (``step(observation) -> Estimate``, as FilterPy's ``predict/update`` or
do-mpc's ``estimator.make_step(y)``):

1. the side pairs give the sonar states ``(x_tilde_1, phi_1)`` (eqs. 16-18 / 10,
   :mod:`.sonar_state`), the fuzzy rules of Table 1 the covariance factors R1, R2 (:mod:`.fuzzy`);
2. the odometric update (eqs. 19-20, :mod:`.odometry`) predicts the state from the last estimate,
   in information form, with the odometric process noise scaled by R2 (eq. 24);
3. the sonar local filter adds its information (covariance from the range noise, scaled by R1),
   the global filter fuses (eqs. 27-28); a per-component chi-square innovation gate rejects gross
   outliers and relocalises after persistent rejections;
4. corners and junctions: the followed wall or corridor changes (see :class:`EstimatorSettings`).

The period runs as one numba kernel over the robots (:mod:`._estimator_kernels`, ``EstimatorSettings.backend =
"compiled"``, the default); the numpy code below (:meth:`Estimator._step_reference`) stays as its oracle and as the
path of rings whose side transducers are not one pair per side (``docs/controller.md``, "The compiled period").

Legend: ``x_tilde`` (m) lateral error (eq. 18, or ``d_tilde`` of eq. 10 along a wall), ``phi``
(rad) heading error, ``W`` (m) the corridor's width as measured, ``turn`` +1 left / -1 right.
The choices are documented in ``docs/controller.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from statistics import NormalDist
from typing import Any

import numpy as np
from corridornav.analysis.law import wall_error

from ..robot import RobotProfile
from .fuzzy import FuzzyCovariance
from .information_filter import DecentralizedInformationFilter, info_from_state, inv2, observation_information
from .interface import Mode, Observation
from .odometry import body_velocity, check_wheel_speeds, odometry_jacobian, odometry_noise, odometry_step
from .sonar_state import SonarState, check_ranges, side_geometry, sonar_covariance, sonar_state

__all__ = ["BACKENDS", "BRANCHES", "ESTIMATORS", "Estimate", "Estimator", "EstimatorSettings"]

#: ``fuzzy``: information filter with Table 1's covariances; ``fixed``: the model covariances
#: (R1 = R2 = 1); ``sonar``: the latest valid sonar states, held; ``odometry``: dead reckoning.
ESTIMATORS = ("fuzzy", "fixed", "sonar", "odometry")
#: The mission at junctions (corridor mode): the branch taken where a wall ahead and both sides open (a
#: T-junction; an L-turn takes its only open side), or ``"straight"``: keep the corridor, never switch (a
#: corridor with side branches and doors, the paper's first experiment).
BRANCHES = ("right", "left", "straight")
#: How :meth:`Estimator.step` runs: the numba kernel of one period, or the numpy reference (its oracle).
BACKENDS = ("compiled", "reference")


_KERNELS: list[Any] = []


def _estimator_kernels() -> Any:
    """The compiled period (imported on first use: numba loads only when an estimator runs compiled; kept, since an
    import statement costs microseconds every period)."""
    if not _KERNELS:
        from . import _estimator_kernels as k

        _KERNELS.append(k)
    return _KERNELS[0]


_PERIOD: list[Any] = []


def _period_kernels() -> Any:
    """The controller's period in three compiled calls (imported on first use, then kept)."""
    if not _PERIOD:
        from . import _period_kernels as k

        _PERIOD.append(k)
    return _PERIOD[0]


def _positive(value: Any, where: str, unit: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected a positive number in {unit}, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{where}: expected a positive number in {unit}, got {value!r}")
    return v


@dataclass(frozen=True)
class EstimatorSettings:
    """Named constants of :class:`Estimator`, with their units and defaults.

    Attributes
    ----------
    kind : {"fuzzy", "fixed", "sonar", "odometry"}
        The estimator (the last three are ablations).
    initial_std : (float, float), (m, rad)
        Prior standard deviation of ``(x_tilde, phi)`` at :meth:`Estimator.reset`.
    process_floor : (float, float), (m, rad) per sqrt(s)
        Random-walk process noise added to the odometric model (model mismatch, wheel slip).
    sonar_floor : float, m
        Smallest standard deviation of a reading (on top of ``noise_rel * range``).
    gate : float or None
        Probability of the per-component chi-square(1) innovation gate (None: no gate). It applies
        once a robot has had its first full sonar fix (before, the prior may be far off).
    gate_reset : int or None
        Heading relocalisation: after this many consecutive sonar updates whose heading the gate
        rejected, accept them with the prior widened (None: never). A persistent heading
        disagreement means the followed wall changed.
    gate_reset_x : int or None
        The same for ``x_tilde`` (default 30 updates, about 3 s): a persistent lateral
        disagreement means the estimate drifted (None: never). In a corridor a rejection counts
        only while the measured width ``d_left + d_right`` agrees with the width tracked so far
        (within ``width_tolerance``): a door recess or a branch falsifies ``x_tilde`` for as long
        as the robot passes it, and widens the corridor as seen by the pairs.
    width_tolerance : float, m
        Corridor mode: ``x_tilde`` is measured only while ``d_left + d_right`` agrees with the
        tracked width within this (default 0.15 m); see ``gate_reset_x``.
    max_heading : float, rad
        Sonar pairs implying a larger heading are inconsistent (:func:`.sonar_state`).
    scheme : {"exact", "paper"}
        Integration of eq. (20).
    corner_switch : bool
        Corners (wall modes) and junctions (corridor mode), see below.
    front_half_angle : float, rad
        The transducers with ``|heading| <= front_half_angle`` (default 20 deg) see "ahead".
    front_spread : float, m
        A wall ahead: every front transducer echoes and their echo points' longitudinal spread is
        below this (default 0.15 m, a surface square to the path).
    corner_distance : float, m
        Wall modes: a wall ahead closer than ``d_wall + corner_distance`` (default 0.6 m) becomes
        the followed wall.
    corner_fallback : float, rad
        Wall modes: fallback switch once the heading has turned past this (default 45 deg) away
        from a wall no longer seen.
    corner_heading_std : float, rad
        Added to the heading's standard deviation at a switch (default 10 deg: walls meet at
        about right angles).
    corner_x_std : float, m
        Standard deviation of the new wall distance from the front sonars (default 0.05 m).
    junction_reach : float, m
        Corridor mode: a wall ahead closer than ``W/2 + junction_reach`` (default 0.5 m) with a
        side open is a corner or junction: the robot switches to the branch.
    reacquire_heading : float, rad
        After a junction or corner switch the sonar is ignored until ``|phi|`` is below this
        (default 30 deg: the old walls are still in view while the robot turns); after a corridor junction
        also until both side pairs see a wall.
    width : float, m
        The corridor width assumed before the first two-sided fix (default 1.40 m, the paper's).
    branch : {"right", "left", "straight"}
        The branch taken where both sides open (default ``"right"``); an L-turn takes its open side.
        ``"straight"`` never switches: the robot keeps its corridor through openings (a wall end seen
        ahead beside a branch, which the physical sonar model echoes, is then not taken for a corner).
    side_switch : bool
        Wall modes, the end of the followed wall (a convex corner): once the followed wall has been
        lost for ``wall_lost`` seconds, a wall seen by the other side pair becomes the followed
        wall, on that side (the paper's second experiment: the wall followed on the right, a wall
        ahead, the new wall then followed on the left). Needs side pairs on both sides.
    wall_lost : float, s
        See ``side_switch`` (default 1.0 s); also, while the followed wall is lost, a wall ahead is
        not a concave corner (there is no followed wall to meet it) and the avoidance turns toward
        the old wall's side, round its end.
    one_sided_x : bool
        Corridor mode: where one side is open (a door, a branch) ``x_tilde`` is measured from the other
        wall and the tracked width (default True; see ``Estimator._one_sided_x``). False: only two-sided
        fixes measure it (the paper's eq. 18).
    backend : {"compiled", "reference"}
        ``"compiled"`` (default): one numba kernel runs the period for all robots
        (:mod:`._estimator_kernels`) where the ring's side transducers are one pair per side (the closed form of
        eqs. 16-18, a Pioneer's ring; other rings run the reference, :attr:`Estimator.backend` says which runs);
        ``"reference"``: the numpy implementation, the kernel's oracle (the two agree to the last bit on the
        built-in scenarios, ``tests/design/stack/test_estimator_kernel.py``).
    """

    kind: str = "fuzzy"
    initial_std: tuple[float, float] = (0.3, 0.3)
    process_floor: tuple[float, float] = (0.0005, 0.001)
    sonar_floor: float = 0.003
    gate: float | None = 0.9999
    gate_reset: int | None = 10
    gate_reset_x: int | None = 30
    width_tolerance: float = 0.15
    max_heading: float = math.radians(45.0)
    scheme: str = "exact"
    corner_switch: bool = True
    front_half_angle: float = math.radians(20.0)
    front_spread: float = 0.15
    corner_distance: float = 0.6
    corner_fallback: float = math.radians(45.0)
    corner_heading_std: float = math.radians(10.0)
    corner_x_std: float = 0.05
    junction_reach: float = 0.5
    reacquire_heading: float = math.radians(30.0)
    width: float = 1.4
    branch: str = "right"
    side_switch: bool = True
    wall_lost: float = 1.0
    one_sided_x: bool = True
    backend: str = "compiled"

    def __post_init__(self) -> None:
        w = "EstimatorSettings"
        if self.kind not in ESTIMATORS:
            raise ValueError(f"{w}.kind: expected one of {', '.join(ESTIMATORS)}, got {self.kind!r}")
        if self.scheme not in ("exact", "paper"):
            raise ValueError(f"{w}.scheme: expected 'exact' or 'paper', got {self.scheme!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"{w}.backend: expected one of {', '.join(BACKENDS)}, got {self.backend!r}")
        if self.branch not in BRANCHES:
            raise ValueError(f"{w}.branch: expected one of {', '.join(BRANCHES)}, got {self.branch!r}")
        if self.gate is not None and not (0 < float(self.gate) < 1):
            raise ValueError(f"{w}.gate: expected a probability in (0, 1) or None, got {self.gate!r}")
        for name in ("gate_reset", "gate_reset_x"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1):
                raise ValueError(f"{w}.{name}: expected a positive integer (sonar updates) or None, got {v!r}")
        _positive(self.initial_std[0], f"{w}.initial_std[0]", "m")
        _positive(self.initial_std[1], f"{w}.initial_std[1]", "rad")
        units = {"sonar_floor": "m", "max_heading": "rad", "front_half_angle": "rad", "front_spread": "m",
                 "corner_distance": "m", "corner_fallback": "rad", "corner_heading_std": "rad", "corner_x_std": "m",
                 "junction_reach": "m", "reacquire_heading": "rad", "width": "m", "wall_lost": "s",
                 "width_tolerance": "m"}
        for name, unit in units.items():
            _positive(getattr(self, name), f"{w}.{name}", unit)


@dataclass(frozen=True)
class Estimate:
    """What :meth:`Estimator.step` returns for ``N`` robots.

    Attributes
    ----------
    x : ndarray, shape (N, 2)
        Estimate of ``(x_tilde (m), phi (rad))``.
    P : ndarray, shape (N, 2, 2)
        Its covariance.
    sonar : SonarState
        The side pairs' measurement (eqs. 16-18 / 10).
    x_odo : ndarray, shape (N, 2)
        Odometric prediction (eq. 20 from the last estimate).
    used, rejected : ndarray, shape (N, 2), bool
        Components the sonar update used / the gate rejected.
    relocalised : ndarray, shape (N, 2), bool
        Components relocalised after persistent rejections.
    switched : ndarray, shape (N,), bool
        A corner or junction switch this period.
    turn : ndarray, shape (N,)
        Direction of the turn in progress after a switch (+1 left, -1 right, 0 none).
    follow : ndarray, shape (N,)
        Wall modes: the followed wall's side (+1 left, -1 right); 0 in a corridor.
    wall_lost : ndarray, shape (N,), bool
        Wall modes: the followed wall has not been seen for ``settings.wall_lost`` seconds.
    r1, r2 : ndarray, shape (N,)
        Fuzzy covariance factors (Table 1).
    weight_sonar : ndarray, shape (N,)
        The sonar's share ``tr(I_sonar)/tr(Y)`` of the fused information.

    Notes
    -----
    The compiled backend returns views of a few per-period buffers (``x`` and ``x_odo`` are columns of one, the
    masks of another): new arrays every period, but copy a field before writing into it.
    """

    x: np.ndarray
    P: np.ndarray
    sonar: SonarState
    x_odo: np.ndarray
    used: np.ndarray
    rejected: np.ndarray
    relocalised: np.ndarray
    switched: np.ndarray
    turn: np.ndarray
    follow: np.ndarray
    wall_lost: np.ndarray
    r1: np.ndarray
    r2: np.ndarray
    weight_sonar: np.ndarray


class Estimator:
    """Sonar-odometry fusion of section 5 for ``N`` robots, with corner and junction switching.

    Parameters
    ----------
    robot : RobotProfile
        Sonar ring, odometry error model, control period.
    mode : Mode or {"corridor", "wall-left", "wall-right"}
    d_wall : float, m
        Desired wall distance (wall modes).
    settings : EstimatorSettings, optional
    fuzzy : FuzzyCovariance, optional
        Rule base; default :meth:`FuzzyCovariance.for_ring` of the robot's side pairs.

    Examples
    --------
    >>> from corridornav.design import load_robot
    >>> est = Estimator(load_robot("pioneer-2dx"))
    >>> est.reset(1)
    >>> r = np.full((1, 16), 5.0); r[0, [0, 15, 7, 8]] = 0.564
    >>> e = est.step(Observation(t=0.0, ranges=r, fresh=np.ones((1, 16), bool), wheel_speeds=np.zeros((1, 2))))
    >>> np.round(e.x, 6).tolist(), e.used.tolist()
    ([[0.0, 0.0]], [[True, True]])
    """

    def __init__(self, robot: RobotProfile, mode: Mode | str = Mode.CORRIDOR, d_wall: float | None = None,
                 settings: EstimatorSettings | None = None, fuzzy: FuzzyCovariance | None = None) -> None:
        if not isinstance(robot, RobotProfile):
            raise TypeError(f"Estimator.robot: expected a RobotProfile, got {type(robot).__name__}")
        self.mode = Mode.parse(mode, "Estimator.mode")
        self.settings = settings if settings is not None else EstimatorSettings()
        if not isinstance(self.settings, EstimatorSettings):
            raise TypeError(f"Estimator.settings: expected an EstimatorSettings, got {type(self.settings).__name__}")
        if self.mode is not Mode.CORRIDOR:
            d_wall = _positive(d_wall, "Estimator.d_wall", "m")
        self.d_wall = d_wall
        self.robot = robot
        self.geometry = side_geometry(robot.sonar, self.mode.value)  # raises if the ring lacks the pairs
        self._geoms: dict[str, Any] = {}
        if self.mode is not Mode.CORRIDOR:
            self._geoms[str(self.mode.side)] = self.geometry
            other = "left" if self.mode.side == "right" else "right"
            if self.settings.side_switch and other in robot.sonar.side_pairs():
                self._geoms[other] = side_geometry(robot.sonar, f"wall-{other}")
        if fuzzy is None:
            spacing = float(np.mean([self.geometry.spacing[s] for s in self.mode.sides]))
            fuzzy = FuzzyCovariance.for_ring(spacing, robot.sonar.validity_angle)
        self.fuzzy = fuzzy
        st = self.settings
        # chi-square(1) quantile: the square of the standard normal's (1 + p)/2 quantile (no scipy import on the robot)
        self._threshold = NormalDist().inv_cdf((1.0 + float(st.gate)) / 2.0) ** 2 if st.gate is not None else None
        # A held reading is reused until refreshed: each use gets its variance times the number of
        # uses (its last refresh interval in periods; the ring's fire period before the first),
        # so the information it contributes in total is that of one reading.
        self._reuse = float(max(1.0, math.ceil(robot.sonar.fire_period / robot.dt - 1e-9)))
        heading = np.angle(np.exp(1j * robot.sonar.poses[:, 2]))
        self._front = np.flatnonzero(np.abs(heading) <= st.front_half_angle)
        # the diagonal front transducers per side (heading 20-70 deg), for the junction's wall-runs-on test
        self._diag = {side: np.flatnonzero((sgn * heading > math.radians(20.0)) & (sgn * heading < math.radians(70.0)))
                      for side, sgn in (("left", 1.0), ("right", -1.0))}
        self.corner_switch = bool(st.corner_switch) and self._front.size > 0
        self._confirm = int(self._reuse)
        self.filter = DecentralizedInformationFilter(2)
        self.n = 0
        self._t: float | None = None
        g = self.geometry
        compiled = st.backend == "compiled" and g.closed_form and all(len(g.index.get(k, ())) == 2 for k in ("left", "right"))
        #: What runs :meth:`step`: ``"compiled"`` or ``"reference"`` (``settings.backend``, or the reference for a ring
        #: without one side pair per side).
        self.backend = "compiled" if compiled else "reference"
        self._kernel_args = self._kernel_constants() if compiled else ()
        self._kernel_ends = self._kernel_end_tables() if compiled else ()

    # ------------------------------------------------------------------ state
    def reset(self, n: int, initial_state: np.ndarray | None = None) -> None:
        """Start ``n`` robots; ``initial_state`` (n, 2) is the prior guess of ``(x_tilde, phi)`` (default 0)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"Controller.reset.n: expected a positive integer, got {n!r}")
        n = int(n)
        if initial_state is None:
            x0 = np.zeros((n, 2))
        else:
            x0 = np.asarray(initial_state, dtype=float)
            if x0.shape != (n, 2) or not np.all(np.isfinite(x0)):
                raise ValueError(f"Controller.reset.initial_state: expected a finite array of shape ({n}, 2), "
                                 f"got shape {x0.shape}")
        s0, s1 = self.settings.initial_std
        P0 = np.diag([s0**2, s1**2])
        self.n = n
        self.filter.reset(n, x0, np.broadcast_to(P0, (n, 2, 2)).copy())
        self._t = None
        m = self.robot.sonar.n
        self._age = np.full((n, m), np.inf)
        self._interval = np.full((n, m), self._reuse)
        self._held = x0.copy()  # "sonar" estimator: the last valid measurement
        self._held_P = np.broadcast_to(P0, (n, 2, 2)).copy()
        self._rejects = np.zeros((n, 2), dtype=int)
        self._locked = np.zeros(n, dtype=bool)
        self._await_new_wall = np.zeros(n, dtype=bool)
        self._turn = np.zeros(n)
        self._width = np.full(n, float(self.settings.width))
        self._wide = np.zeros(n, dtype=int)
        self._follow = np.full(n, {"left": 1.0, "right": -1.0, None: 0.0}[self.mode.side])
        self._lost = np.zeros(n)
        # per side: the wall seen to end (``_ended``), its front transducer has lost it (``_gone``), the rear
        # one has read no wall since (``_broke``: no end, a blinded pair)
        # (rows: left, right; the dicts are views of them, which the compiled step updates in place)
        self._ended_k, self._gone_k, self._broke_k = (np.zeros((2, n), dtype=bool) for _ in range(3))
        self._ended = {"left": self._ended_k[0], "right": self._ended_k[1]}
        self._gone = {"left": self._gone_k[0], "right": self._gone_k[1]}
        self._broke = {"left": self._broke_k[0], "right": self._broke_k[1]}
        self._open = {"left": np.zeros(n, dtype=int), "right": np.zeros(n, dtype=int)}

    @property
    def x(self) -> np.ndarray:
        """Current estimate of ``(x_tilde, phi)``, shape (N, 2)."""
        return self._held.copy() if self.settings.kind == "sonar" else self.filter.x

    @property
    def P(self) -> np.ndarray:
        """Current covariance of the estimate, shape (N, 2, 2)."""
        return self._held_P.copy() if self.settings.kind == "sonar" else self.filter.P

    @property
    def width(self) -> np.ndarray:
        """Corridor width as tracked from two-sided fixes, shape (N,), m (``settings.width`` before the first)."""
        return self._width.copy()

    # ------------------------------------------------------------------ input
    def check(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Validate an observation; returns ``(ranges, fresh, wheel_speeds, dt)``."""
        if self.n == 0:
            raise ValueError("Controller.step: call reset(n) before the first step")
        if not isinstance(obs, Observation):
            raise TypeError(f"Controller.step: expected an Observation, got {type(obs).__name__}")
        arrays = self._checked_arrays(obs)
        if arrays is None:  # the full checks, which name what is wrong
            r = check_ranges(obs.ranges, self.robot.sonar, self.n)
            fresh = np.asarray(obs.fresh, dtype=bool)
            if fresh.shape != r.shape:
                raise ValueError(f"Observation.fresh: expected shape {r.shape} like ranges, got shape {fresh.shape}")
            w = check_wheel_speeds(obs.wheel_speeds, self.n)
        else:
            r, fresh, w = arrays
        try:
            t = float(obs.t)
        except (TypeError, ValueError):
            raise ValueError(f"Observation.t: expected a time in s, got {obs.t!r}") from None
        if not math.isfinite(t):
            raise ValueError(f"Observation.t: expected a finite time in s, got {obs.t!r}")
        dt = self.robot.dt if self._t is None else t - self._t
        if not dt > 0:
            raise ValueError(f"Observation.t: expected a time later than the previous step's {self._t} s, got {t}")
        if obs.true_state is not None:
            ts = np.asarray(obs.true_state, dtype=float)
            if ts.shape != (self.n, 2):
                raise ValueError(f"Observation.true_state: expected shape ({self.n}, 2), got shape {ts.shape}")
        return r, fresh, w, dt

    def _common_arrays(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(ranges, fresh, wheel_speeds)`` if they are numpy arrays of the common case (float64, bool, float64) and of
        this estimator's shapes; None otherwise (the values are not looked at)."""
        r, fresh, w = obs.ranges, obs.fresh, obs.wheel_speeds
        shape = (self.n, self.robot.sonar.n)
        if (type(r) is np.ndarray and type(fresh) is np.ndarray and type(w) is np.ndarray
                and r.dtype == np.float64 and fresh.dtype == np.bool_ and w.dtype == np.float64
                and r.shape == shape and fresh.shape == shape and w.shape == (self.n, 2)):
            return r, fresh, w
        return None

    def _checked_arrays(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The compiled backend's check of the common case: float64 readings and wheel speeds, bool ``fresh``, of the
        right shapes, readings neither negative nor infinite, wheel speeds finite (one compiled pass,
        :func:`._estimator_kernels.observation_ok`); ``(ranges, fresh, wheel_speeds)``, or None to run the full checks
        of :func:`.check_ranges` and :func:`.check_wheel_speeds`."""
        if self.backend != "compiled":
            return None
        arrays = self._common_arrays(obs)
        if arrays is None:
            return None
        r, fresh, w = arrays
        return (r, fresh, w) if _estimator_kernels().observation_ok(r, w) else None

    def _measure(self, r: np.ndarray) -> tuple[SonarState, dict[str, SonarState]]:
        """The sonar states for each robot's followed wall (eqs. 16-18 / 10); also each side's own, wall modes."""
        ring, st = self.robot.sonar, self.settings
        if self.mode is Mode.CORRIDOR:
            s = sonar_state(r, ring, self.mode.value, self.d_wall, st.max_heading, self.geometry)
            return s, {}
        per = {side: sonar_state(r, ring, f"wall-{side}", self.d_wall, st.max_heading, g) for side, g in self._geoms.items()}
        if len(per) == 1:
            return next(iter(per.values())), per
        left = self._follow > 0
        a, b = per["left"], per["right"]
        pick = {f: np.where(left if getattr(a, f).ndim == 1 else left[:, None], getattr(a, f), getattr(b, f))
                for f in ("d_left", "d_right", "diff", "phi", "x_tilde", "valid")}
        return SonarState(**pick, side_valid=a.side_valid), per

    @property
    def _wall_distance(self) -> float:
        """``d_wall`` as a float (the wall-following modes, which always have one)."""
        assert self.d_wall is not None, "the wall-following modes have a wall distance"
        return float(self.d_wall)

    def _fuzzy_product(self, s: SonarState) -> np.ndarray:
        """Table 1's first input, m^2, from the valid sides only.

        Corridor: ``d_left d_right`` when both pairs see a wall; from one valid side ``d^2`` (as if
        the robot were as far from the unseen wall), never the ``range_max`` placeholder of an
        invalid side. Wall modes: ``product_range[0] (d_side / (2 d_wall))^2`` (the followed wall up
        to ``2 d_wall`` counts as "small", as both walls of a corridor).
        """
        lo, hi = self.fuzzy.product_range
        if self.mode is Mode.CORRIDOR:
            vl, vr = s.side_valid["left"], s.side_valid["right"]
            one = np.where(vl, s.d_left, s.d_right) ** 2
            return np.where(vl & vr, s.d_left * s.d_right, np.where(vl | vr, one, hi))
        left = self._follow > 0
        d_side = np.where(left, s.d_left, s.d_right)
        seen = np.where(left, s.side_valid["left"], s.side_valid["right"])
        return np.where(seen, lo * (d_side / (2 * self._wall_distance)) ** 2, hi)

    # ------------------------------------------------------------------ step
    def step(self, obs: Observation) -> Estimate:
        """One period: readings and wheel speeds in, the fused estimate out (eqs. 16-28).

        Raises
        ------
        ValueError
            Readings of the wrong shape or negative, NaN wheel speeds, time not increasing.
        """
        r, fresh, wheels, dt = self.check(obs)
        self._t = float(obs.t)
        if self.backend == "compiled":
            return self._step_compiled(r, fresh, wheels, dt)
        return self._step_reference(r, fresh, wheels, dt)

    def _step_compiled(self, r: np.ndarray, fresh: np.ndarray, wheels: np.ndarray, dt: float) -> Estimate:
        """:meth:`step` as one numba kernel over the robots (:func:`._estimator_kernels.estimator_step`)."""
        k = _estimator_kernels()
        ic, c, idx, front_idx, front_x, front_cos, c1, c2 = self._kernel_args
        # eq. (18)'s asin from numpy, as the reference computes it (see the kernels' module docstring)
        tab = np.arcsin(k.pair_sines(r, idx, c))
        f = self.filter
        fo, bo, P, y, Y, y_pred, Y_pred = k.estimator_step(
            r, fresh, wheels, dt, tab, f.y, f.Y, self._age, self._interval, self._held, self._held_P, self._rejects,
            self._locked, self._await_new_wall, self._turn, self._width, self._wide, self._follow, self._lost,
            self._gone_k, self._broke_k, self._ended_k, self._open["left"], self._open["right"], ic, c, idx, front_idx,
            front_x, front_cos, c1, c2, *self._kernel_ends)
        return self._compiled_estimate(fo, bo, P, y, Y, y_pred, Y_pred)

    def _compiled_estimate(self, fo: np.ndarray, bo: np.ndarray, P: np.ndarray, y: np.ndarray, Y: np.ndarray,
                           y_pred: np.ndarray, Y_pred: np.ndarray) -> Estimate:
        """The filter's new state and the :class:`Estimate` from :func:`._estimator_kernels.estimator_step`'s outputs."""
        f = self.filter
        f.y, f.Y, f.y_pred, f.Y_pred = y, Y, y_pred, Y_pred
        sonar = SonarState(d_left=fo[4], d_right=fo[5], diff=fo[6], phi=fo[7], x_tilde=fo[8], valid=bo[0:2].T,
                           side_valid={"left": bo[2], "right": bo[3]})
        return Estimate(x=fo[0:2].T, P=P, sonar=sonar, x_odo=fo[2:4].T, used=bo[4:6].T, rejected=bo[6:8].T,
                        relocalised=bo[8:10].T, switched=bo[10], turn=self._turn.copy(), follow=self._follow.copy(),
                        wall_lost=bo[11], r1=fo[9], r2=fo[10], weight_sonar=fo[11])

    def fused_inputs(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, np.ndarray] | None:
        """For the compiled period in three calls (:mod:`._period_kernels`): :meth:`check`'s checks of the common case
        and eq. (18)'s arcsines, ``(ranges, fresh, wheel_speeds, dt, tab)``, with the time taken as :meth:`step` takes
        it; None for anything else (then :meth:`step` runs and names what is wrong)."""
        if self.backend != "compiled" or self.n == 0 or not isinstance(obs, Observation):
            return None
        arrays = self._common_arrays(obs)
        if arrays is None:
            return None
        r, fresh, w = arrays
        try:
            t = float(obs.t)
        except (TypeError, ValueError):
            return None
        dt = self.robot.dt if self._t is None else t - self._t
        if not (math.isfinite(t) and dt > 0):
            return None
        ts = obs.true_state
        if ts is not None and np.shape(ts) != (self.n, 2):
            return None
        ok, sines = _period_kernels().period_begin(r, w, self._kernel_args[2], self._kernel_args[1])
        if not ok:
            return None
        self._t = t
        return r, fresh, w, dt, np.arcsin(sines)  # numpy's asin, as the reference computes it

    def _kernel_constants(self) -> tuple[np.ndarray, ...]:
        """The constant arguments of the compiled step (:data:`._estimator_kernels.FLOAT_CONSTANTS`, ...)."""
        k = _estimator_kernels()
        st, ring, g, robot = self.settings, self.robot.sonar, self.geometry, self.robot
        om = robot.odometry
        d_wall = float(self.d_wall) if self.d_wall is not None else 0.0
        side = self.mode.side
        values = {
            "range_min": ring.range_min, "range_max": ring.range_max, "sin_max": math.sin(st.max_heading),
            "spacing_left": g.spacing["left"], "spacing_right": g.spacing["right"],
            "xs_left": 1.0 * g.x_mean["left"], "xs_right": -1.0 * g.x_mean["right"],
            "y_left": g.y_mean["left"], "y_right": g.y_mean["right"],
            "far_left": ring.range_max + g.y_mean["left"], "far_right": ring.range_max + g.y_mean["right"],
            "diff_d": (g.spacing["left"] + g.spacing["right"]) / 2 if side is None else g.spacing[side],
            "gx_a": -(g.x_mean["right"] + g.x_mean["left"]), "gx_b": g.y_mean["right"] - g.y_mean["left"],
            "d_wall": d_wall, "two_d_wall": 2 * d_wall, "near_max": min(2.0 * d_wall, ring.range_max),
            "noise_rel": ring.noise_rel, "sonar_floor": st.sonar_floor, "reuse": self._reuse,
            "width_tolerance": st.width_tolerance, "one_sided_var": (st.width_tolerance / 2) ** 2 / 4.0,
            "threshold": self._threshold if self._threshold is not None else 0.0,
            "reacquire": st.reacquire_heading, "corner_reach": d_wall + st.corner_distance,
            "corner_fallback": st.corner_fallback, "heading_var": st.corner_heading_std**2,
            "corner_x_std": st.corner_x_std, "initial_x_std": st.initial_std[0], "junction_reach": st.junction_reach,
            "wall_lost": st.wall_lost, "fire_period": ring.fire_period, "half_validity": 0.5 * ring.validity_angle,
            "front_spread": st.front_spread, "track_width": robot.track_width, "wheel_noise": om.wheel_noise,
            "q_tick": 2 * math.pi * robot.wheel_radius / om.ticks_per_rev / math.sqrt(12.0),
            "radius_error": om.radius_error, "track_error": om.track_error, "floor_x": st.process_floor[0],
            "floor_phi": st.process_floor[1], "product_lo": self.fuzzy.product_range[0], "max_heading": st.max_heading,
            "product_hi": self.fuzzy.product_range[1], "diff_lo": self.fuzzy.diff_range[0],
            "diff_hi": self.fuzzy.diff_range[1],
        }
        ints = {
            "mode": {"corridor": 0, "wall-left": 1, "wall-right": 2}[self.mode.value],
            "kind": ESTIMATORS.index(st.kind), "gate": int(self._threshold is not None),
            "gate_reset": st.gate_reset or 0, "gate_reset_x": st.gate_reset_x or 0,
            "corner_switch": int(self.corner_switch), "n_geoms": len(self._geoms), "one_sided_x": int(st.one_sided_x),
            "branch": {"right": 0, "left": 1, "straight": 2}[st.branch], "exact": int(st.scheme == "exact"),
            "tnorm_min": int(self.fuzzy.tnorm == "min"), "confirm": self._confirm,
        }
        c = np.array([float(values[name]) for name in k.FLOAT_CONSTANTS])
        ic = np.array([int(ints[name]) for name in k.INT_CONSTANTS], dtype=np.int64)
        idx = np.array([*g.index["left"], *g.index["right"]], dtype=np.int64)
        fr = self._front.astype(np.int64)
        c1, c2 = self.fuzzy.consequents
        return ic, c, idx, fr, np.ascontiguousarray(ring.poses[fr, 0], dtype=float), np.cos(ring.poses[fr, 2]), c1, c2

    def _kernel_end_tables(self) -> tuple[np.ndarray, ...]:
        """The wall-end test's and the junction test's tables for the compiled step (as the reference reads them).

        ``eidx`` (4,): each side's front and rear transducers in the geometry :meth:`_track_wall_ends` uses, ``track``
        (2,): which sides it tracks; ``diag``, ``diag_sgn``, ``diag_y``, ``diag_sin``: :meth:`_wall_runs_on`'s
        transducers (heading 20-70 deg to either side), their side, ``y`` and ``sin(heading)``.
        """
        ring = self.robot.sonar
        eidx, track = np.zeros(4, dtype=np.int64), np.zeros(2, dtype=np.int64)
        for k, side in enumerate(("left", "right")):
            g = self._geoms.get(side, self.geometry if self.mode is Mode.CORRIDOR else None)
            if g is not None and side in g.index:
                eidx[2 * k], eidx[2 * k + 1], track[k] = g.index[side][0], g.index[side][-1], 1
        diag = np.concatenate([self._diag["left"], self._diag["right"]]).astype(np.int64)
        sgn = np.concatenate([np.ones(len(self._diag["left"])), -np.ones(len(self._diag["right"]))])
        return (eidx, track, diag, sgn, np.ascontiguousarray(ring.poses[diag, 1], dtype=float),
                np.sin(ring.poses[diag, 2]))

    def _step_reference(self, r: np.ndarray, fresh: np.ndarray, wheels: np.ndarray, dt: float) -> Estimate:
        """:meth:`step` in numpy: the compiled kernel's oracle (and the path of rings without side pairs)."""
        st = self.settings
        interval = np.where(np.isfinite(self._age), np.round((self._age + dt) / dt), self._reuse)
        self._interval = np.where(fresh, np.maximum(interval, 1.0), self._interval)
        self._age = np.where(fresh, 0.0, self._age + dt)
        s, per_side = self._measure(r)
        s = self._drop_foreign_sides(r, s)
        consistent = self._track_width(s)
        if st.kind == "fuzzy":
            r1, r2 = self.fuzzy(self._fuzzy_product(s), s.diff)
        else:
            r1, r2 = np.ones(self.n), np.ones(self.n)
        u_m, w_m = body_velocity(wheels, self.robot.track_width)
        x_odo, P_pred = self._predict(u_m, w_m, wheels, dt, r2)
        valid = self._valid(s, fresh)
        valid[:, 0] &= consistent  # a box beside the robot, a door recess: the pairs' x_tilde is not the corridor's
        sig2 = self._reading_variance(r, u_m, x_odo, P_pred)
        R = self._sonar_covariance(s, per_side, sig2, r1)
        s, R, valid = self._one_sided_x(s, R, valid, sig2 * r1[:, None])
        used, rejected, reloc = self._gate(s.z, R, x_odo, P_pred, valid, consistent)
        i_s, I_s = observation_information(s.z, R, mask=used)
        if st.kind in ("fuzzy", "fixed"):
            self.filter.update([(i_s, I_s)])
        else:
            self.filter.update([])
            if st.kind == "sonar":  # hold the last valid measurement per component
                self._held = np.where(valid, s.z, self._held)
                self._held_P = np.where(valid[:, :, None] & valid[:, None, :], R, self._held_P)
        switched = np.zeros(self.n, dtype=bool)
        if self.mode is not Mode.CORRIDOR:
            followed = np.where(self._follow > 0, s.side_valid["left"], s.side_valid["right"])
            self._lost = np.where(followed | (self._turn != 0), 0.0, self._lost + dt)
        self._track_wall_ends(r, fresh, s)
        if self.corner_switch and st.kind != "sonar":
            switched = self._switch_corner(r, s) if self.mode is not Mode.CORRIDOR else self._switch_junction(r, s)
        if len(self._geoms) == 2 and st.kind != "sonar":
            switched |= self._switch_side(per_side)
        Y = self.filter.Y
        return Estimate(x=self.x, P=self.P, sonar=s, x_odo=x_odo, used=used, rejected=rejected, relocalised=reloc,
                        switched=switched, turn=self._turn.copy(), follow=self._follow.copy(),
                        wall_lost=self._lost >= st.wall_lost, r1=r1, r2=r2,
                        weight_sonar=np.trace(I_s, axis1=1, axis2=2) / np.trace(Y, axis1=1, axis2=2))

    def _drop_foreign_sides(self, r: np.ndarray, s: SonarState) -> SonarState:
        """Corridor: a side pair whose wall distance the corridor cannot have is not a wall; measure without it.

        Once a robot has had its first full fix, the left wall is expected at ``W/2 - x_tilde`` and the
        right one at ``W/2 + x_tilde`` (``W`` the tracked width, ``x_tilde`` the last estimate). A valid
        pair (consistent with a straight surface) that sees something else (a bin, a box face, a door
        recess) measures that object's heading, not the corridor's: the side's readings are dropped and
        the state re-measured from the other side. Foreign is: with both pairs valid and the width
        ``d_left + d_right`` off the tracked one by more than ``width_tolerance``, the side that deviates
        more from its expected distance, if by more than ``width_tolerance + 3 sigma_x`` (a drifted
        estimate moves both walls and keeps the width: the gate relocalises it); with one pair valid, a
        surface nearer than the wall by more than that (an object beside the robot). Without
        this a lone pair beside an obstacle, accepted once the prior has widened (a long turn with no
        wall in the beam), rotates the estimate by tens of degrees. Wall modes: unchanged.
        """
        if self.mode is not Mode.CORRIDOR or not np.any(self._locked):
            return s
        st, g = self.settings, self.geometry
        x_prev = self.filter.x
        tol = st.width_tolerance + 3.0 * np.sqrt(np.maximum(self.filter.P[:, 0, 0], 0.0))
        half = self._width / 2
        vl, vr = s.side_valid["left"] & self._locked, s.side_valid["right"] & self._locked
        dev_l = s.d_left - (half - x_prev[:, 0])  # < 0: nearer than the wall
        dev_r = s.d_right - (half + x_prev[:, 0])
        # both sides: a drifted estimate moves both walls, the width stays; a foreign surface changes the width,
        # and it is the side that deviates more
        both = vl & vr
        wide = np.abs(s.d_left + s.d_right - self._width) > st.width_tolerance
        left_worse = np.abs(dev_l) >= np.abs(dev_r)
        # one side: something nearer than the wall is not the wall (a farther surface may be the wall of a
        # drifted estimate, which the gate and its relocalisation handle)
        foreign = {
            "left": np.where(both, wide & left_worse & (np.abs(dev_l) > tol), vl & (dev_l < -tol)),
            "right": np.where(both, wide & ~left_worse & (np.abs(dev_r) > tol), vr & (dev_r < -tol)),
        }
        if not (np.any(foreign["left"]) or np.any(foreign["right"])):
            return s
        mask = np.ones(r.shape, dtype=bool)
        for side, rows in foreign.items():
            mask[np.ix_(rows, list(g.index[side]))] = False
        return sonar_state(r, self.robot.sonar, self.mode.value, self.d_wall, st.max_heading, g, valid_mask=mask)

    def _one_sided_x(self, s: SonarState, R: np.ndarray, valid: np.ndarray,
                     sig2: np.ndarray) -> tuple[SonarState, np.ndarray, np.ndarray]:
        """Corridor: ``x_tilde`` from one wall and the tracked width where the other side is open (a door, a branch).

        ``x_tilde = W/2 - D_left`` or ``D_right - W/2`` (eq. 18 with the unseen wall where the width puts it),
        once the robot has had a full fix (``W`` tracked). Its variance is that of the side's distance (the
        mean of the pair's readings, ``(sigma_f^2 + sigma_r^2)/4``, ``sig2`` the readings' variances with
        R1 applied) plus ``(width_tolerance/2)^2 / 4`` for the width (a narrowing within the tolerance biases
        it by up to half that); uncorrelated with the heading (equal variances cancel). Without it
        ``x_tilde`` was dead-reckoned past every opening: a robot whose estimate was 0.1 m off after a
        narrowing swerved round a bin beside a branch and drove along the far wall, too close for its pair
        (below ``range_min``), on an estimate 0.25 m off (``paper-corridor``).
        """
        if self.mode is not Mode.CORRIDOR or not self.settings.one_sided_x:
            return s, R, valid
        vl, vr = s.side_valid["left"], s.side_valid["right"]
        one = (vl ^ vr) & self._locked & valid[:, 1] & ~valid[:, 0]
        if not np.any(one):
            return s, R, valid
        half = self._width / 2
        x1 = np.where(vl, half - s.d_left, s.d_right - half)
        g = self.geometry
        var_l = sig2[:, list(g.index["left"])].sum(axis=1) / 4.0
        var_r = sig2[:, list(g.index["right"])].sum(axis=1) / 4.0
        var = np.where(vl, var_l, var_r) + (self.settings.width_tolerance / 2) ** 2 / 4.0
        s = SonarState(d_left=s.d_left, d_right=s.d_right, diff=s.diff, phi=s.phi,
                       x_tilde=np.where(one, x1, s.x_tilde), valid=s.valid | np.stack([one, np.zeros_like(one)], axis=1),
                       side_valid=s.side_valid, gain=s.gain)
        R = R.copy()
        R[:, 0, 0] = np.where(one, var, R[:, 0, 0])
        R[:, 0, 1] = np.where(one, 0.0, R[:, 0, 1])
        R[:, 1, 0] = np.where(one, 0.0, R[:, 1, 0])
        valid = valid.copy()
        valid[:, 0] |= one
        return s, R, valid

    def _track_width(self, s: SonarState) -> np.ndarray:
        """Corridor: track the width ``d_left + d_right`` (m); returns where ``x_tilde`` may be measured, (N,) bool.

        Before the first fix any two-sided measurement is taken; later only those within
        ``width_tolerance`` (a door recess, a branch or a box beside the robot changes the width the
        pairs see, and falsifies their ``x_tilde``); a width that disagrees for ``gate_reset_x``
        two-sided fixes is taken as the corridor's new width. Wall modes: all True.
        """
        if self.mode is not Mode.CORRIDOR:
            return np.ones(self.n, dtype=bool)
        both = s.side_valid["left"] & s.side_valid["right"]
        w = s.d_left + s.d_right
        ok = both & (np.abs(w - self._width) <= self.settings.width_tolerance)
        # a width that keeps disagreeing is a new corridor width (a narrowing, another corridor)
        self._wide = np.where(both & ~ok & self._locked, self._wide + 1, np.where(ok, 0, self._wide))
        lim = self.settings.gate_reset_x
        renew = (self._wide >= lim) if lim is not None else np.zeros(self.n, dtype=bool)
        take = both & (ok | ~self._locked | renew)
        self._width = np.where(take, np.where(self._locked & ~renew, 0.8 * self._width + 0.2 * w, w), self._width)
        self._wide = np.where(renew, 0, self._wide)
        return ok | renew | ~self._locked

    def _predict(self, u_m: np.ndarray, w_m: np.ndarray, wheels: np.ndarray, dt: float,
                 r2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Odometric prediction (eqs. 19-20, 24) from the last estimate; returns ``x_odo`` and ``P_pred``."""
        x_prev = self.filter.x
        xo, po = odometry_step(x_prev[:, 0], x_prev[:, 1], u_m, w_m, dt, self.settings.scheme)
        x_odo = np.stack([xo, po], axis=1)
        F = odometry_jacobian(x_prev[:, 1], u_m, w_m, dt, self.settings.scheme)
        Q = odometry_noise(x_prev[:, 1], wheels, dt, self.robot, self.settings.process_floor) * r2[:, None, None]
        self.filter.predict(F, Q, x_odo)
        return x_odo, self.filter.P

    def _valid(self, s: SonarState, fresh: np.ndarray) -> np.ndarray:
        """Components the sonar may update this period, shape (N, 2), bool."""
        idx = [i for side in self.geometry.sides for i in self.geometry.index[side]]
        any_fresh = np.asarray(fresh[:, idx].any(axis=1))
        if self.corner_switch and self.mode is not Mode.CORRIDOR:
            # after a corner the old wall is still in view of the side pair: ignore it until it is lost
            # ... and until the robot has mostly turned (the pair may see the old wall at a slant)
            seen = np.where(self._follow > 0, s.side_valid["left"], s.side_valid["right"])
            self._await_new_wall &= seen | (np.abs(self.filter.x[:, 1]) >= self.settings.reacquire_heading)
            self._turn = np.where(~self._await_new_wall & seen, 0.0, self._turn)
        elif self.corner_switch:
            # after a junction the old corridor's walls are in view until the robot has turned, and a lone pair may
            # still see the old corridor's wall or its end at a slant: re-acquire on a two-sided fix
            both = s.side_valid["left"] & s.side_valid["right"]
            self._await_new_wall &= (np.abs(self.filter.x[:, 1]) >= self.settings.reacquire_heading) | ~both
            self._turn = np.where(self._await_new_wall, self._turn, 0.0)
        return s.valid & any_fresh[:, None] & ~self._await_new_wall[:, None]

    def _sonar_covariance(self, s: SonarState, per_side: dict[str, SonarState], sig2: np.ndarray,
                          r1: np.ndarray) -> np.ndarray:
        """Covariance of the sonar states from the readings' variances ``sig2`` (:meth:`_reading_variance`), scaled
        by R1; shape (N, 2, 2)."""
        if len(per_side) == 2:
            RL = sonar_covariance(per_side["left"], np.sqrt(sig2), "wall-left", self._geoms["left"])
            RR = sonar_covariance(per_side["right"], np.sqrt(sig2), "wall-right", self._geoms["right"])
            R = np.where((self._follow > 0)[:, None, None], RL, RR) * r1[:, None, None]
        else:
            R = sonar_covariance(s, np.sqrt(sig2), self.mode.value, self.geometry) * r1[:, None, None]
        R[:, 0, 0] += 1e-12
        R[:, 1, 1] += 1e-12
        return R

    def _reading_variance(self, r: np.ndarray, u_m: np.ndarray, x_odo: np.ndarray, P_pred: np.ndarray) -> np.ndarray:
        """Variance of each held reading (range noise times its reuse count, plus its age's motion), (N, n_sonar), m^2."""
        ring = self.robot.sonar
        age = np.where(np.isfinite(self._age), self._age, 0.0)
        sig2 = (np.maximum(ring.noise_rel * np.where(np.isfinite(r), r, 0.0), self.settings.sonar_floor)) ** 2 * self._interval
        return sig2 + (u_m[:, None] * age) ** 2 * (np.sin(x_odo[:, 1]) ** 2 + P_pred[:, 1, 1])[:, None]

    def _gate(self, z: np.ndarray, R: np.ndarray, x_odo: np.ndarray, P_pred: np.ndarray,
              valid: np.ndarray, consistent: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-component chi-square(1) gate with relocalisation; returns ``(used, rejected, relocalised)``, (N, 2)."""
        st, n = self.settings, self.n
        rejected = np.zeros((n, 2), dtype=bool)
        reloc = np.zeros((n, 2), dtype=bool)
        if self._threshold is not None and st.kind in ("fuzzy", "fixed"):
            nu = np.where(valid, z - x_odo, 0.0)
            S_diag = np.stack([P_pred[:, 0, 0] + R[:, 0, 0], P_pred[:, 1, 1] + R[:, 1, 1]], axis=1)
            # no gate before the first sonar fix: the prior may be far off (a wrong initial guess)
            rejected = valid & (nu**2 / S_diag > self._threshold) & self._locked[:, None]
            counts = rejected & np.stack([consistent, np.ones(n, dtype=bool)], axis=1)
            self._rejects = np.where(counts, self._rejects + 1, np.where(valid & ~rejected, 0, self._rejects))
            limits = [st.gate_reset, st.gate_reset_x]
            for k, lim in ((1, limits[0]), (0, limits[1])):
                if lim is not None:
                    reloc[:, k] = rejected[:, k] & (self._rejects[:, k] >= lim)
            # the heading relocalises x_tilde with it when both disagree (a new wall)
            reloc[:, 0] |= reloc[:, 1] & rejected[:, 0]
            # ... but only where the sonar can measure the corridor at all: a robot the odometry puts (beyond
            # 3 sigma) past the pairs' heading range (max_heading) has its pairs on another surface, not the
            # corridor's walls (turned on the spot before a cabinet, the right pair on its face gave phi ~ 0 at a
            # true 93 deg, and the relocalised robot turned on into the cabinet)
            reloc &= (np.abs(x_odo[:, 1]) <= st.max_heading + 3.0 * np.sqrt(P_pred[:, 1, 1]))[:, None]
            if np.any(reloc):
                widen = np.zeros((n, 2, 2))
                widen[:, 0, 0] = np.where(reloc[:, 0], nu[:, 0] ** 2, 0.0)
                widen[:, 1, 1] = np.where(reloc[:, 1], nu[:, 1] ** 2, 0.0)
                any_r = np.asarray(reloc.any(axis=1))
                Yn = inv2(P_pred + widen)
                self.filter.Y_pred = np.where(any_r[:, None, None], Yn, self.filter.Y_pred)
                self.filter.y_pred = np.where(any_r[:, None], np.einsum("nij,nj->ni", Yn, x_odo), self.filter.y_pred)
                self._rejects = np.where(reloc, 0, self._rejects)
                rejected = rejected & ~reloc
        used = valid & ~rejected
        self._locked |= used.all(axis=1)
        return used, rejected, reloc

    # ------------------------------------------------------------------ corners and junctions
    def _front_wall(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A surface square to the path ahead: ``(ahead (N,) bool, d_front (N,) m from the robot's centre)``."""
        ring, fr = self.robot.sonar, self._front
        rf = r[:, fr]
        ok = np.isfinite(rf) & (rf > ring.range_min) & (rf < ring.range_max)
        ex = ring.poses[fr, 0] + np.where(ok, rf, 0.0) * np.cos(ring.poses[fr, 2])
        d_front = np.where(ok, ex, np.inf).min(axis=1)
        spread = np.where(ok, ex, -np.inf).max(axis=1) - d_front
        return ok.all(axis=1) & (spread < self.settings.front_spread), d_front

    def _apply_switch(self, switched: np.ndarray, x_new: np.ndarray, x_std: np.ndarray) -> None:
        """Restart the filter of the ``switched`` robots at ``x_new`` (N, 2) with std ``x_std`` on ``x_tilde``."""
        P_new = np.zeros((self.n, 2, 2))
        P_new[:, 0, 0] = x_std**2
        P_new[:, 1, 1] = self.filter.P[:, 1, 1] + self.settings.corner_heading_std**2
        y_new, Y_new = info_from_state(x_new, P_new)
        self.filter.y = np.where(switched[:, None], y_new, self.filter.y)
        self.filter.Y = np.where(switched[:, None, None], Y_new, self.filter.Y)
        self._locked &= ~switched
        self._rejects[switched] = 0

    def _switch_corner(self, r: np.ndarray, s: SonarState) -> np.ndarray:
        """Wall modes: make a wall ahead the followed wall (concave corner). Returns the robots switched.

        It triggers when the front transducers see a wall closer than ``d_wall + corner_distance``
        while the robot is aligned with the old wall and its side pair sees that wall in this
        period (``d_tilde`` then comes from that front
        distance), or, as a fallback, when the heading has turned past ``corner_fallback`` away from
        a wall no longer seen (``d_tilde`` restarts at 0 with the prior's uncertainty). The new wall
        is taken perpendicular to the old one (``phi -= 90 deg`` toward the turn).
        """
        st = self.settings
        left = self._follow > 0
        turn = -self._follow  # away from the followed wall
        x_f = self.filter.x
        ahead, d_front = self._front_wall(r)
        lost = self._lost >= st.wall_lost  # the followed wall ended: a wall ahead is no concave corner
        front = ahead & (d_front <= self._wall_distance + st.corner_distance) & (np.abs(x_f[:, 1]) < math.pi / 4)
        # a concave corner: the followed wall runs up to the wall ahead, so the side pair sees it now
        front &= self._locked & (self._lost == 0)
        late = (turn * x_f[:, 1] > st.corner_fallback) & ~np.where(left, s.side_valid["left"], s.side_valid["right"]) & ~lost
        # the end of the followed wall and a wall ahead: turn round the end, toward the old side, and
        # follow the wall ahead on the other side (the paper's second experiment)
        convex = ahead & (d_front <= self._wall_distance + st.corner_distance) & (np.abs(x_f[:, 1]) < math.pi / 4)
        end_seen = np.where(left, self._ended["left"], self._ended["right"])
        convex &= (self._lost > self.robot.sonar.fire_period) & (len(self._geoms) == 2) & ~front & end_seen
        if np.any(convex):
            turn = np.where(convex, self._follow, turn)
            self._follow = np.where(convex, -self._follow, self._follow)
            left = self._follow > 0
            self._lost = np.where(convex, 0.0, self._lost)
            self._turn = np.where(convex, turn, self._turn)  # until the new wall is seen
        front = front | convex
        switched = front | late
        if np.any(switched):
            d_use = np.where(front, d_front, self._wall_distance)
            d_wall = self._wall_distance
            d_new = np.where(left, wall_error(d_use, d_wall, "left"), wall_error(d_use, d_wall, "right"))
            x_new = np.stack([np.where(front, d_new, 0.0), x_f[:, 1] - turn * math.pi / 2], axis=1)
            self._apply_switch(switched, x_new, np.where(front, st.corner_x_std, st.initial_std[0]))
            self._await_new_wall |= front
            self._turn = np.where(front, turn, self._turn)  # the avoidance turns this way until the new wall is seen
        return switched

    def _track_wall_ends(self, r: np.ndarray, fresh: np.ndarray, s: SonarState) -> None:
        """Per side: whether its wall was seen to *end* (``self._ended``), cleared once the pair sees a wall again.

        A wall's end passes a side pair's transducers front to rear: for ``d / u`` seconds (0.75 s on a
        Pioneer at 0.3 m/s, two or more firings) the rear one still reads a surface within the reach
        (``2 d_wall`` in wall modes, the tracked width in corridor mode) while the front one reads nothing
        that near. The test uses *fresh* readings only: the front transducer's firing loses the wall, the
        rear one's last reading then still saw it, and its next firing sees it again. A blinded pair (a
        side-sonar fault, a dropout burst) fails this: the rear transducer's next firing reads nothing
        either. (A first build compared the held readings: with the ring's staggered firing, a fault that
        began between the front and the rear transducer's firings looked like a wall end, and a robot
        following a wall turned round an end that was not there at the corner ahead, ``paper-wall-following``.)
        """
        ring = self.robot.sonar
        reach = np.full(self.n, 2.0 * self._wall_distance) if self.mode is not Mode.CORRIDOR else self._width
        near = np.isfinite(r) & (r > ring.range_min) & (r < np.minimum(reach, ring.range_max)[:, None])
        for side in ("left", "right"):
            g = self._geoms.get(side, self.geometry if self.mode is Mode.CORRIDOR else None)
            if g is None or side not in g.index:
                continue
            f0, f1 = g.index[side][0], g.index[side][-1]
            gone = self._gone[side]
            rear_near, rear_far = fresh[:, f1] & near[:, f1], fresh[:, f1] & ~near[:, f1]
            self._ended[side][...] = np.where(s.side_valid[side], False,
                                              self._ended[side] | (gone & ~self._broke[side] & rear_near))
            broke = gone & (self._broke[side] | rear_far)
            lost, back = fresh[:, f0] & ~near[:, f0], fresh[:, f0] & near[:, f0]
            # the rear transducer's latest reading must still see the wall when the front one loses it
            self._broke[side][...] = np.where(lost & ~gone, ~near[:, f1], broke)
            self._gone[side][...] = np.where(lost, True, np.where(back, False, gone))

    def _switch_side(self, per_side: dict[str, SonarState]) -> np.ndarray:
        """Wall modes: the followed wall lost for ``wall_lost`` s and a wall on the other side: follow that one.

        The new wall's sonar state is the new prior (``initial_std``), and the gate waits for the
        next full fix. Returns the robots switched.
        """
        st = self.settings
        left = self._follow > 0
        other_ok = np.where(left, per_side["right"].valid.all(axis=1), per_side["left"].valid.all(axis=1))
        flip = (self._lost >= st.wall_lost) & other_ok & ~self._await_new_wall
        if np.any(flip):
            z = np.where(left[:, None], per_side["right"].z, per_side["left"].z)
            self._follow = np.where(flip, -self._follow, self._follow)
            self._apply_switch(flip, np.where(flip[:, None], z, self.filter.x), np.full(self.n, st.initial_std[0]))
            self._lost = np.where(flip, 0.0, self._lost)
        return flip

    def _wall_runs_on(self, r: np.ndarray, side: str, x: np.ndarray, W: np.ndarray) -> np.ndarray:
        """Whether a diagonal front transducer on ``side`` (heading 20-70 deg) echoes from that side's wall line ahead.

        The wall is expected ``W/2 -+ x_tilde`` to the left / right of the robot's centre (the robot aligned:
        the junction switch's own condition); an echo point ahead whose lateral offset is within
        ``width_tolerance`` of it is the wall running on (an L-turn's outer wall), not an opening. Shape (N,).
        """
        ring = self.robot.sonar
        beta = ring.poses[:, 2]
        sgn = 1.0 if side == "left" else -1.0
        idx = self._diag[side]
        if idx.size == 0:
            return np.zeros(self.n, dtype=bool)
        rd = r[:, idx]
        ok = np.isfinite(rd) & (rd > ring.range_min) & (rd < ring.range_max)
        lateral = sgn * (ring.poses[idx, 1] + np.where(ok, rd, 0.0) * np.sin(beta[idx]))
        expected = (W / 2 - sgn * x[:, 0])[:, None]
        return (ok & (np.abs(lateral - expected) <= self.settings.width_tolerance)).any(axis=1)

    def _switch_junction(self, r: np.ndarray, s: SonarState) -> np.ndarray:
        """Corridor mode: at an L-turn or T-junction take the branch. Returns the robots switched.

        A wall ahead closer than ``W/2 + junction_reach`` with one side open (its pair sees no
        consistent wall, neither transducer anything within ``W``, for a firing cycle), while the robot is aligned
        within half the sonar's validity angle, is a corner: the robot
        switches to the open side; both open, to ``settings.branch``. The new corridor is taken
        perpendicular with the width measured so far: ``x_tilde = turn (d_front - W/2)``,
        ``phi -= turn 90 deg``; the sonar is ignored until ``|phi| < reacquire_heading`` and both side
        pairs see a wall (:meth:`_valid`), then the first fix is accepted without the gate (re-acquisition).

        An open side counts where its wall was seen to end (:meth:`_track_wall_ends`) or the other side's
        pair sees its wall; with both pairs blind (a side-sonar fault: no echo reads as free space), where no
        diagonal transducer on that side sees its wall running on ahead (:meth:`_wall_runs_on`). Before this,
        a 3 s side-sonar fault at an L-turn took the blind wall side for the branch (``branch``, the choice
        where both look open) and turned the robot into it.
        """
        st, ring = self.settings, self.robot.sonar
        if st.branch == "straight":
            return np.zeros(self.n, dtype=bool)
        x_f = self.filter.x
        ahead, d_front = self._front_wall(r)
        W = self._width
        is_open = {}
        for side in ("left", "right"):
            rp = r[:, list(self.geometry.index[side])]
            far = (~np.isfinite(rp) | (rp >= np.minimum(W, ring.range_max)[:, None])).all(axis=1)
            self._open[side] = np.where(~s.side_valid[side] & far, self._open[side] + 1, 0)
            # for the direction, a side is opening once its front transducer sees nothing within W
            rf = rp[:, 0]
            is_open[side] = (self._open[side] > 0) | ~np.isfinite(rf) | (rf >= np.minimum(W, ring.range_max))
        # an opening is credible where its wall was seen to end or the other pair sees its wall (the ring
        # works); with both pairs blind (a side-sonar fault reads as free space), where no diagonal transducer
        # on that side sees its wall running on ahead
        for side, other in (("left", "right"), ("right", "left")):
            is_open[side] &= self._ended[side] | s.side_valid[other] | ~self._wall_runs_on(r, side, x_f, W)
        # an opening counts once it has lasted a firing cycle (held readings lag by up to one), by
        # when the other side of a T-junction has opened too
        some = np.zeros(self.n, dtype=bool)
        for side in ("left", "right"):
            some |= (self._open[side] >= self._confirm) & is_open[side]
        # aligned well inside the sonar's validity angle: a wall beside the robot would echo, so no
        # echo means an opening (at a slant, a specular wall gives none either)
        aligned = np.abs(x_f[:, 1]) < 0.5 * ring.validity_angle
        switched = ahead & some & (d_front <= W / 2 + st.junction_reach) & aligned
        switched &= ~self._await_new_wall
        if np.any(switched):
            pref = 1.0 if st.branch == "left" else -1.0
            turn = np.where(is_open["left"] & is_open["right"], pref, np.where(is_open["left"], 1.0, -1.0))
            x_new = np.stack([np.clip(turn * (d_front - W / 2), -W / 2, W / 2), x_f[:, 1] - turn * math.pi / 2], axis=1)
            self._apply_switch(switched, np.where(switched[:, None], x_new, x_f), W / 2)
            self._await_new_wall |= switched
            self._turn = np.where(switched, turn, self._turn)
        return switched


def settings_from_kwargs(kwargs: dict[str, Any], where: str = "Controller") -> EstimatorSettings:
    """An :class:`EstimatorSettings` from the legacy keyword names (``estimator=`` is ``kind``)."""
    names = {f.name for f in fields(EstimatorSettings)}
    values = {("kind" if k == "estimator" else k): v for k, v in kwargs.items()}
    unknown = sorted(set(values) - names)
    if unknown:
        raise TypeError(f"{where}: unexpected keyword {unknown[0]!r}; accepted: {', '.join(sorted(names))}")
    try:
        return EstimatorSettings(**values)
    except ValueError as exc:
        raise ValueError(str(exc).replace("EstimatorSettings.kind", f"{where}.estimator")
                         .replace("EstimatorSettings.", f"{where}.")) from None
