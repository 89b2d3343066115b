"""Simulation campaigns worth trusting: many maps, the whole start envelope, faults where they hurt,
and common random numbers (evidence, not proof).

A :class:`CampaignSpec` fixes *everything random* about a campaign: which maps, how many runs, the
start states (over the task's envelope, heading included), the randomised obstacle layouts, which
robots get a sonar fault and when, and each robot's simulator seed (sensor noise, dropouts,
odometry slip). Nothing in it depends on the gains, so two gain sets run on the same spec meet
identical starts, maps, faults and noise draws (*common random numbers*): the difference between
their results is the gains' doing, not the dice's.

:func:`run_campaign` runs one gain set with the deployed stack (sonar/odometry estimator + obstacle
avoidance, :func:`estimated_controller`); :func:`run_campaigns` runs several gain sets in the same
batches (robot ``i`` of a batch equals a single run with its seed, see
:func:`corridornav.sim.simulate_batch`, so batching changes nothing but the wall time).

Randomisation (documented bounds, all from one seeded :class:`numpy.random.Generator` per map):

* **Starts**: uniform on the diamond ``|x_tilde|/x0 + |phi|/phi0 <= 1`` of the envelope
  ``(x0, phi0)``. It contains the envelope's extreme states (``x_tilde = +-x0`` parallel to the
  reference, ``phi = +-phi0`` on it) and leaves out the box's corners, a robot touching the wall and
  heading into it, which no controller can save. ``x0`` is clipped on each map to its clearance
  (corridor half-width or followed-wall distance less the footprint radius, less ``start_margin``).
* **Obstacles**: layout 0 of a map is the built-in one; the others move every obstacle by up to
  ``ObstacleBounds.along`` along and ``ObstacleBounds.across`` across the reference and scale it about
  its centre by a factor in ``ObstacleBounds.scale``; a layout that leaves no free gap of
  ``2 r + ObstacleBounds.min_gap_margin`` beside an obstacle (``r``: footprint radius) or that comes
  within ``ObstacleBounds.start_keepout`` of the start is drawn again. A map without obstacles has one
  layout. By default (``variants=None``) every run of a map with obstacles has its own layout, so the
  runs are independent draws of the map family and the campaign's bound is on a fresh layout; with
  ``variants=L`` the map has ``L`` layouts, drawn once per seed, and its runs are dealt to them in turn:
  the runs are then independent only *given* those layouts, and the bound is on them (docs/campaign.md,
  "One layout per run": ten fixed layouts ranked a design above the paper's gains that lost more robots
  than they did on fresh layouts).
* **Faults**: a share ``fault_share`` of the robots lose every side-looking sonar (no echo) for
  ``fault_duration`` s. Of those, a share ``hazard_timed_share`` have the fault timed to overlap a
  hazard: it starts when the robot, at the gain-independent ``nominal_speed``, is ``hazard_lead`` m
  before an obstacle (or, on maps without obstacles, the corner), +-1 s; the others start uniformly
  in ``[5, duration - 10]`` s. Whether a fault really overlapped a hazard pass (robot within
  :data:`HAZARD_RANGE` of it during the fault) is measured on the trajectory and reported.

References
----------
Carelli, R. and Freire, E. O., "Corridor navigation and wall-following stable control for
sonar-based mobile robots", Robotics and Autonomous Systems 45 (2003): eqs. (7), (9), (11).
Law, A. M., "Simulation Modeling and Analysis", 5th ed., McGraw-Hill (2015), section 11.2
(common random numbers).
"""

from __future__ import annotations

import contextlib
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from corridornav.analysis import GainSet, Limits, certify_region
from corridornav.analysis._io import ConfigError
from corridornav.design import Controller, RobotProfile
from corridornav.sim import (
    BatchResult,
    Scenario,
    SimOptions,
    SimResult,
    SonarFault,
    builtin_scenarios,
    load_scenario,
    simulate,
    simulate_batch,
    simulate_ideal,
)
from corridornav.sim.geometry import layout_passes_nb, points_surface_distance, polygon_table, widest_free_run
from corridornav.sim.runner import deployed_controller
from corridornav.sim.world import _segments_of_chain

from .executor import executor_for
from .safety import clopper_pearson_upper

__all__ = [
    "CAMPAIGN_MAPS",
    "DEFAULT_CHUNK",
    "HAZARD_RANGE",
    "CampaignChunk",
    "CampaignInterrupted",
    "CampaignResult",
    "CampaignSpec",
    "ChunkOutcome",
    "MapFigures",
    "ObstacleBounds",
    "RunRecord",
    "campaign_chunks",
    "campaign_spec_for",
    "campaign_spec_for_corridor",
    "empirical_roa",
    "estimated_controller",
    "run_campaign",
    "run_campaigns",
    "run_chunk",
    "run_scenarios",
    "vary_obstacles",
]

#: The maps of a default campaign (built-in scenarios of :mod:`corridornav.sim`).
CAMPAIGN_MAPS = ("paper-corridor", "cluttered", "l-turn", "t-junction", "paper-wall-following")

#: m: a robot closer than this to an obstacle's surface or a corner point is "passing a hazard".
HAZARD_RANGE = 1.5

#: rad: heading envelope of a campaign whose task has none: the sonar validity angle less this margin.
HEADING_MARGIN = math.radians(5.0)

_CORNER_TURN = math.radians(45.0)  # a reference bend of at least this much is a corner


def estimated_controller(gains: GainSet, robot: RobotProfile, scenario: Scenario) -> Controller:
    """The deployable stack (sonar-odometry estimator + obstacle avoidance) in the scenario's mode and mission.

    The simulator's own default (:func:`corridornav.sim.runner.deployed_controller`), so that a campaign runs
    exactly what ``corridornav simulate`` runs (mode, wall distance, the mission's ``branch``).
    """
    return deployed_controller(gains, robot, scenario)


def run_scenarios(gains: GainSet, robot: RobotProfile, names: list[str] | None = None, seed: int = 0,
                  progress: Callable[[str], None] | None = None) -> dict[str, SimResult]:
    """Run every built-in scenario (or ``names``) once with the estimated-state controller."""
    out = {}
    for name in names or builtin_scenarios():
        if progress:
            progress(name)
        out[name] = simulate(name, robot, gains, seed=seed, controller=estimated_controller)
    return out


# ---------------------------------------------------------------------------------------- the spec
def _check_fraction(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= float(value) <= 1.0:
        raise ConfigError(f"{where}: expected a fraction in [0, 1], got {value!r}")
    return float(value)


def _check_positive(value: Any, where: str, unit: str, allow_zero: bool = False) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        kind = "non-negative" if allow_zero else "positive"
        raise ConfigError(f"{where}: expected a {kind} number in {unit}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class ObstacleBounds:
    """How far the randomised layouts move and resize a map's obstacles.

    Parameters
    ----------
    along : float, m
        Largest shift along the reference's local direction (uniform in ``[-along, along]``).
    across : float, m
        Largest shift across it.
    scale : (float, float)
        Range of the size factor (radius of a circle, extent of a polygon about its centroid).
    min_gap_margin : float, m
        A layout must leave a free gap of at least ``2 r + min_gap_margin`` beside every obstacle.
    start_keepout : float, m
        No obstacle surface within this distance of the start point.
    """

    along: float = 0.30
    across: float = 0.08
    scale: tuple[float, float] = (0.8, 1.2)
    min_gap_margin: float = 0.10
    start_keepout: float = 1.0

    def __post_init__(self) -> None:
        _check_positive(self.along, "ObstacleBounds.along", "m", allow_zero=True)
        _check_positive(self.across, "ObstacleBounds.across", "m", allow_zero=True)
        _check_positive(self.min_gap_margin, "ObstacleBounds.min_gap_margin", "m", allow_zero=True)
        _check_positive(self.start_keepout, "ObstacleBounds.start_keepout", "m", allow_zero=True)
        lo, hi = (*tuple(self.scale), math.nan, math.nan)[:2] if isinstance(self.scale, (tuple, list)) else (0, -1)
        if not (isinstance(lo, (int, float)) and isinstance(hi, (int, float)) and 0 < lo <= hi and math.isfinite(hi)):
            raise ConfigError(f"ObstacleBounds.scale: expected (low, high) with 0 < low <= high, got {self.scale!r}")
        object.__setattr__(self, "scale", (float(lo), float(hi)))


@dataclass(frozen=True)
class CampaignSpec:
    """Everything random about a campaign (nothing here depends on the gains).

    Parameters
    ----------
    maps : tuple of str
        Built-in scenario names or TOML paths.
    runs : int
        Robots in total, split as evenly as possible over the maps (earlier maps take the remainder).
    seed : int
        Root seed: with it, every start, layout, fault and simulator seed is fixed.
    envelope : (float, float), (m, rad)
        ``(x0, phi0)``: starts uniform on ``|x_tilde|/x0 + |phi|/phi0 <= 1`` (see the module docstring).
    fault_share : float
        Fraction of robots with a side-sonar fault.
    hazard_timed_share : float
        Fraction of the faulted robots whose fault is timed to overlap a hazard pass.
    fault_duration : float, s
    variants : int or None
        Obstacle layouts per map with obstacles (layout 0: the built-in one). Default None: one per run, so
        that the runs are independent draws of the map family (see the module docstring).
    obstacles : ObstacleBounds
    nominal_speed : float, m/s
        Speed used to time the hazard faults (the task's cruise speed; not the gains', so that
        two gain sets meet the same faults).
    hazard_lead : float, m
        A hazard-timed fault starts when the robot is this far before the hazard (at ``nominal_speed``).
    start_margin : float, m
        Clearance left at the start between the footprint and the nearest wall.
    duration : float or None, s
        Overrides every map's duration.
    """

    maps: tuple[str, ...] = CAMPAIGN_MAPS
    runs: int = 300
    seed: int = 0
    envelope: tuple[float, float] = (0.45, math.radians(12.0))
    fault_share: float = 0.25
    hazard_timed_share: float = 0.5
    fault_duration: float = 3.0
    variants: int | None = None
    obstacles: ObstacleBounds = field(default_factory=ObstacleBounds)
    nominal_speed: float = 0.3
    hazard_lead: float = 1.0
    start_margin: float = 0.01
    duration: float | None = None

    def __post_init__(self) -> None:
        maps = (self.maps,) if isinstance(self.maps, str) else tuple(self.maps)
        if not maps or not all(isinstance(m, str) and m for m in maps):
            raise ConfigError(f"CampaignSpec.maps: expected a non-empty list of scenario names, got {self.maps!r}")
        object.__setattr__(self, "maps", maps)
        for name in ("runs", "seed", "variants"):
            v = getattr(self, name)
            if name == "variants" and v is None:
                continue
            low = 0 if name == "seed" else 1
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                kind = "non-negative" if low == 0 else "positive"
                raise ConfigError(f"CampaignSpec.{name}: expected a {kind} integer, got {v!r}")
            object.__setattr__(self, name, int(v))
        env = tuple(self.envelope) if isinstance(self.envelope, (tuple, list)) else ()
        if len(env) != 2:
            raise ConfigError(f"CampaignSpec.envelope: expected (x0 in m, phi0 in rad), got {self.envelope!r}")
        x0 = _check_positive(env[0], "CampaignSpec.envelope[0]", "m", allow_zero=True)
        p0 = _check_positive(env[1], "CampaignSpec.envelope[1]", "rad", allow_zero=True)
        if p0 >= math.pi / 2:
            raise ConfigError(f"CampaignSpec.envelope[1]: expected a heading below pi/2 rad, got {p0!r}")
        object.__setattr__(self, "envelope", (x0, p0))
        _check_fraction(self.fault_share, "CampaignSpec.fault_share")
        _check_fraction(self.hazard_timed_share, "CampaignSpec.hazard_timed_share")
        _check_positive(self.fault_duration, "CampaignSpec.fault_duration", "s")
        _check_positive(self.nominal_speed, "CampaignSpec.nominal_speed", "m/s")
        _check_positive(self.hazard_lead, "CampaignSpec.hazard_lead", "m", allow_zero=True)
        _check_positive(self.start_margin, "CampaignSpec.start_margin", "m", allow_zero=True)
        if self.duration is not None:
            _check_positive(self.duration, "CampaignSpec.duration", "s")
        if not isinstance(self.obstacles, ObstacleBounds):
            raise ConfigError(f"CampaignSpec.obstacles: expected an ObstacleBounds, got {type(self.obstacles).__name__}")

    def runs_per_map(self) -> dict[str, int]:
        """How many robots each map gets (sums to :attr:`runs`)."""
        base, extra = divmod(self.runs, len(self.maps))
        return {m: base + (1 if i < extra else 0) for i, m in enumerate(self.maps)}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (angles in rad, as stored)."""
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "obstacles"}
        d["obstacles"] = {f.name: getattr(self.obstacles, f.name) for f in fields(self.obstacles)}
        d["maps"] = list(self.maps)
        d["envelope"] = list(self.envelope)
        return d


def campaign_spec_for(task: Any, robot: RobotProfile, *, runs: int = 300, seed: int = 0, **changes: Any) -> CampaignSpec:
    """The campaign a deployment of ``task`` on ``robot`` must pass.

    The envelope is the task's (:meth:`Task.envelope`), with the heading range widened to the sonar
    validity angle less :data:`HEADING_MARGIN` when the task's is smaller (a robot put down by hand has a
    heading error, and the sonar model of eq. (10) still reads the walls there). The faults are timed at
    the task's cruise speed ``u_d`` (0.3 m/s when the task maximises it).

    Parameters
    ----------
    task : Task
    robot : RobotProfile
    runs : int
    seed : int
    **changes
        Any other :class:`CampaignSpec` field.
    """
    x0, phi0 = task.envelope(robot)
    phi0 = max(phi0, robot.sonar.validity_angle - HEADING_MARGIN)
    kw: dict[str, Any] = {"envelope": (x0, phi0), "nominal_speed": task.u_d if task.u_d is not None else 0.3}
    kw.update(changes)
    return CampaignSpec(runs=runs, seed=seed, **kw)


def campaign_spec_for_corridor(robot: RobotProfile, corridor_width: float, envelope: tuple[float, float] | None = None, *,
                               runs: int = 300, seed: int = 0, **changes: Any) -> CampaignSpec:
    """The campaign of :func:`campaign_spec_for` without a task (``corridornav verify --campaign N``).

    ``x0`` is the envelope's (default: the wall clearance in ``corridor_width``), the heading range at
    least the sonar validity angle less :data:`HEADING_MARGIN`; faults timed at 0.3 m/s.
    """
    x0 = float(envelope[0]) if envelope is not None else robot.clearance(corridor_width)
    phi0 = max(float(envelope[1]) if envelope is not None else 0.0, robot.sonar.validity_angle - HEADING_MARGIN)
    return CampaignSpec(runs=runs, seed=seed, envelope=(x0, phi0), **changes)


def narrowest_corner(spec: CampaignSpec) -> float | None:
    """Width (m) of the narrowest corner the campaign's maps contain, for the design's corner bound.

    A wall-following map's corner is taken as a corridor of twice its wall distance (the robot keeps ``d_wall``
    from both walls of a concave corner: :meth:`corridornav.design.Task.corner_width_for` does the same for a
    wall task); a corridor map counts when its reference turns by 45 deg or more (its width). ``None``: no map has
    a corner.
    """
    widths: list[float] = []
    for name in spec.maps:
        sc = load_scenario(name)
        if sc.mode != "corridor":
            widths.append(2.0 * float(sc.d_wall))
        elif _corner_point(sc) is not None and sc.width is not None:
            widths.append(float(sc.width))
    return min(widths) if widths else None


# ------------------------------------------------------------------------------- map geometry
def _arclength(ref: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(ref, axis=0).T))])


def _project(ref: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray]:
    """Arc length of the point of the reference polyline nearest to ``p`` and the direction there."""
    a, b = ref[:-1], ref[1:]
    d = b - a
    L2 = np.maximum(np.sum(d * d, axis=1), 1e-18)
    s = np.clip(np.sum((p - a) * d, axis=1) / L2, 0.0, 1.0)
    q = a + s[:, None] * d
    j = int(np.argmin(np.hypot(*(q - p).T)))
    return float(_arclength(ref)[j] + s[j] * math.sqrt(L2[j])), d[j] / math.sqrt(L2[j])


def _obstacle_centres(sc: Scenario) -> list[np.ndarray]:
    return [c[:2].copy() for c in sc.circles] + [np.mean(p, axis=0) for p in sc.polygons]


def _corner_point(sc: Scenario) -> np.ndarray | None:
    """Where the reference has turned half of its total turn, if it turns by at least 45 deg."""
    d = np.diff(sc.reference, axis=0)
    ang = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    turn = np.abs(ang - ang[0])
    if turn.max() < _CORNER_TURN:
        return None
    j = int(np.argmax(turn >= turn.max() / 2))
    return np.asarray(sc.reference[j + 1], dtype=float)


def _surface_distance(sc: Scenario | _Surfaces, pts: np.ndarray) -> np.ndarray:
    """Distance from each point (shape (P, 2)) to the nearest wall or obstacle surface, shape (P,): one compiled pass
    (:func:`corridornav.sim.geometry.points_surface_distance`, equal to :func:`_surface_distance_reference`)."""
    return points_surface_distance(pts, sc.segments, sc.circles, sc.polygons)


def _surface_distance_reference(sc: Scenario | _Surfaces, pts: np.ndarray) -> np.ndarray:
    """:func:`_surface_distance` by numpy broadcasting (its oracle)."""
    segs = sc.segments
    a, b = segs[None, :, :2], segs[None, :, 2:]
    d = b - a
    L2 = np.maximum(np.sum(d * d, axis=2), 1e-18)
    s = np.clip(np.sum((pts[:, None, :] - a) * d, axis=2) / L2, 0.0, 1.0)
    q = a + s[..., None] * d
    out = np.min(np.hypot(*(q - pts[:, None, :]).transpose(2, 0, 1)), axis=1) if len(segs) else np.full(len(pts), np.inf)
    if len(sc.circles):
        c = sc.circles
        dc = np.hypot(pts[:, None, 0] - c[None, :, 0], pts[:, None, 1] - c[None, :, 1]) - c[None, :, 2]
        out = np.minimum(out, np.min(dc, axis=1))
    if sc.polygons:  # a point inside a polygon is inside an obstacle
        inside = np.zeros(len(pts), dtype=bool)
        for poly in sc.polygons:
            inside |= _in_polygon(pts, np.asarray(poly, dtype=float))
        out = np.where(inside, 0.0, out)
    return out


def _in_polygon(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """The even-odd rule of :func:`corridornav.sim.geometry.point_in_polygon` for points (P, 2) at once, (P,) bool
    (the same arithmetic per edge, so the same answers)."""
    px, py = pts[:, 0], pts[:, 1]
    inside = np.zeros(len(pts), dtype=bool)
    for i in range(len(poly)):
        (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % len(poly)]
        if y1 == y2:
            continue  # a horizontal edge never straddles py
        cross = (y1 > py) != (y2 > py)
        inside ^= cross & (px < x1 + (py - y1) * (x2 - x1) / (y2 - y1))
    return inside


def _direction(ref: np.ndarray, p: np.ndarray) -> np.ndarray:
    """:func:`_project`'s direction: of a one-segment reference without the projection (the same arithmetic)."""
    if len(ref) != 2:
        return _project(ref, p)[1]
    d = ref[1:] - ref[:-1]
    L2 = np.maximum(np.sum(d * d, axis=1), 1e-18)
    return d[0] / math.sqrt(L2[0])


def _normal(ref: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The unit normal (left of the direction) of the reference polyline at the point nearest to ``p``."""
    d = _direction(ref, p)
    return np.array([-d[1], d[0]])


#: The spacing of :func:`_widest_gap`'s points, m.
_GAP_STEP = 0.01


def _widest_gap(sc: Scenario | _Surfaces, centre: np.ndarray, normal: np.ndarray, half_span: float,
                step: float = _GAP_STEP) -> float:
    """Longest free run (m) of a robot-centre-free line across the map through ``centre``."""
    s = np.arange(-half_span, half_span + step, step)
    # one compiled pass (the same points and tests as _widest_gap_reference)
    return widest_free_run(centre, normal, s, step, sc.segments, sc.circles, sc.polygons) * step


def _widest_gap_reference(sc: Scenario | _Surfaces, centre: np.ndarray, normal: np.ndarray, half_span: float,
                          step: float = _GAP_STEP) -> float:
    """:func:`_widest_gap` in numpy (its oracle)."""
    s = np.arange(-half_span, half_span + step, step)
    pts = centre[None, :] + s[:, None] * normal[None, :]
    free = _surface_distance(_near(sc, pts, step), pts) > step
    # the longest run of True: between consecutive blocked points (the ends count as blocked)
    edges = np.flatnonzero(np.concatenate([[True], ~free, [True]]))
    best = int(np.max(np.diff(edges)) - 1) if edges.size > 1 else 0
    return best * step


def _near(sc: Scenario | _Surfaces, pts: np.ndarray, reach: float) -> _Surfaces:
    """``sc``'s segments and circles whose bounding boxes come within ``reach`` of the points' box (the
    others are farther than ``reach`` from every point, so whether a point is within ``reach`` of a surface is
    unchanged); polygons are kept whole (their inside test)."""
    lo, hi = pts.min(axis=0) - reach, pts.max(axis=0) + reach
    w = sc.segments
    keep = ((np.minimum(w[:, 0], w[:, 2]) <= hi[0]) & (np.maximum(w[:, 0], w[:, 2]) >= lo[0])
            & (np.minimum(w[:, 1], w[:, 3]) <= hi[1]) & (np.maximum(w[:, 1], w[:, 3]) >= lo[1]))
    c = sc.circles
    near_c = ((c[:, 0] + c[:, 2] >= lo[0]) & (c[:, 0] - c[:, 2] <= hi[0]) & (c[:, 1] + c[:, 2] >= lo[1])
              & (c[:, 1] - c[:, 2] <= hi[1]))
    return _Surfaces(segments=w[keep], circles=c[near_c], polygons=sc.polygons)


@dataclass(frozen=True)
class _Surfaces:
    """What :func:`_surface_distance` reads of a scenario: its segments (walls and polygon edges), circles, polygons."""

    segments: np.ndarray
    circles: np.ndarray
    polygons: tuple[np.ndarray, ...]


def vary_obstacles(sc: Scenario, rng: np.random.Generator, bounds: ObstacleBounds, half_width: float,
                   label: int = 1, attempts: int = 20) -> Scenario:
    """A copy of ``sc`` with every obstacle moved and resized inside ``bounds``.

    Parameters
    ----------
    sc : Scenario
    rng : numpy.random.Generator
    bounds : ObstacleBounds
    half_width : float, m
        The robot's half-width (a gap must pass the footprint).
    label : int
        The layout's number: the copy is named ``<name>~<label>``.
    attempts : int
        Layouts drawn before giving up and returning ``sc`` unchanged.

    Returns
    -------
    Scenario
        Named ``<name>~<label>``; the first draw that passes the gap and keep-out checks.
    """
    n_obs = len(sc.circles) + len(sc.polygons)
    if n_obs == 0:
        return sc
    ref = np.asarray(sc.reference, dtype=float)
    lo, hi = bounds.scale
    need = 2 * half_width + bounds.min_gap_margin
    span = (sc.width or 2 * (sc.d_wall + 1.0)) * 1.5
    # what does not change from one draw to the next: the reference's direction at each obstacle, the start's clearance
    dirs = [_direction(ref, c) for c in _obstacle_centres(sc)]
    keepout = min(bounds.start_keepout, _surface_distance(sc, sc.start[None, :2])[0])
    start = np.ascontiguousarray(sc.start[None, :2], dtype=float)
    step = _GAP_STEP
    line = np.arange(-span, span + step, step)  # _widest_gap's points along each line, offsets from the centre
    for _ in range(attempts):
        shifts, factors = [], []
        for d in dirs:
            nrm = np.array([-d[1], d[0]])
            shifts.append(d * rng.uniform(-bounds.along, bounds.along) + nrm * rng.uniform(-bounds.across, bounds.across))
            factors.append(rng.uniform(lo, hi))
        circles = sc.circles.copy()
        for i in range(len(circles)):
            circles[i, :2] += shifts[i]
            circles[i, 2] *= factors[i]
        polys = []
        for j, p in enumerate(sc.polygons):
            i = len(sc.circles) + j
            cen = np.mean(p, axis=0)
            polys.append(cen + shifts[i] + (p - cen) * factors[i])
        # the candidate's surfaces as the Scenario would hold them (Scenario.segments: walls, then each polygon's
        # edges), tested before the Scenario is built (only the accepted draw is): the start's keep-out, then the gap
        # through each obstacle (_obstacle_centres' order, _widest_gap's test) in one compiled call
        segs = np.ascontiguousarray(np.vstack([sc.walls] + [_segments_of_chain(p, closed=True) for p in polys]))
        centres = [c[:2].copy() for c in circles] + [np.mean(p, axis=0) for p in polys]
        verts, off = polygon_table(polys)
        verdict = layout_passes_nb(start, keepout, segs, np.ascontiguousarray(circles), verts, off,
                                   np.ascontiguousarray(centres, dtype=float),
                                   np.ascontiguousarray([_normal(ref, c) for c in centres], dtype=float), line, step, need)
        if verdict == 2:
            return replace(sc, name=f"{sc.name}~{label}", circles=circles, polygons=tuple(polys))
        # (the checks draw nothing: a rejected draw leaves the next as it was)
    return sc


# ------------------------------------------------------------------------------------- records
@dataclass(frozen=True)
class RunRecord:
    """One robot of a campaign.

    Attributes
    ----------
    map : str
        The built-in map (scenario) name.
    layout : str
        The obstacle layout actually run (``<map>`` or ``<map>~k``).
    index : int
        Index of the run in the campaign (same for every gain set on the same spec).
    seed : int
        The simulator seed of this robot (sensor noise, dropouts, odometry).
    x0 : float, m
    phi0 : float, rad
        Start error state.
    fault : (float, float) or None, s
        Side-sonar fault window, if any.
    fault_timed : bool
        The fault was timed to a hazard pass.
    fault_overlapped : bool
        During the fault the robot was within :data:`HAZARD_RANGE` of an obstacle or corner (measured).
    status : str
        ``"goal"``, ``"duration"``, ``"collision"`` or ``"diverged"``.
    min_clearance : float, m
        Smallest footprint clearance over the run.
    t_end : float, s
    position : (float, float), m
        Where the run ended (the collision pose for a collision).
    phase : str
        What the robot was doing when it ended: ``"start"``, ``"obstacle pass"``, ``"corner"``,
        ``"straight"``, with ``" (sonar fault)"`` when the fault was active; ``""`` for a success.
    detail : str
        The simulator's event text for a failure.
    """

    map: str
    layout: str
    index: int
    seed: int
    x0: float
    phi0: float
    fault: tuple[float, float] | None
    fault_timed: bool
    fault_overlapped: bool
    status: str
    min_clearance: float
    t_end: float
    position: tuple[float, float]
    phase: str = ""
    detail: str = ""

    @property
    def collided(self) -> bool:
        return self.status == "collision"

    @property
    def failed(self) -> bool:
        """Collided or diverged."""
        return self.status in ("collision", "diverged")

    @property
    def succeeded(self) -> bool:
        """Reached the map's goal."""
        return self.status == "goal"

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class MapFigures:
    """Campaign figures on one map.

    Attributes
    ----------
    map : str
    runs, goals, collisions, collisions_no_fault, collisions_fault, faulted, fault_overlaps : int
    success_rate : float
        ``goals / runs``.
    median_min_clearance, min_clearance : float, m
    """

    map: str
    runs: int
    goals: int
    collisions: int
    collisions_no_fault: int
    collisions_fault: int
    faulted: int
    fault_overlaps: int
    success_rate: float
    median_min_clearance: float
    min_clearance: float

    @classmethod
    def of(cls, name: str, runs: Sequence[RunRecord]) -> MapFigures:
        clear = np.array([r.min_clearance for r in runs], dtype=float)
        finite = clear[np.isfinite(clear)]
        return cls(map=name, runs=len(runs), goals=sum(r.succeeded for r in runs),
                   collisions=sum(r.collided for r in runs),
                   collisions_no_fault=sum(r.collided and r.fault is None for r in runs),
                   collisions_fault=sum(r.collided and r.fault is not None for r in runs),
                   faulted=sum(r.fault is not None for r in runs), fault_overlaps=sum(r.fault_overlapped for r in runs),
                   success_rate=(sum(r.succeeded for r in runs) / len(runs)) if runs else math.nan,
                   median_min_clearance=float(np.median(finite)) if finite.size else math.nan,
                   min_clearance=float(np.min(finite)) if finite.size else math.nan)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class CampaignResult:
    """One gain set's campaign: every run's record, and the traces to draw them.

    Attributes
    ----------
    spec : CampaignSpec
    gains : GainSet
    robot : RobotProfile
    runs : tuple of RunRecord
        In :attr:`RunRecord.index` order.
    traces : tuple of (Scenario, BatchResult, ndarray of int, ndarray of int)
        Per chunk: the layout, the batch, the rows of this gain set's robots in it and their run indices. Empty
        when the traces were not kept (``run_campaigns(keep_traces=False)``, the default on a Dask cluster).
    partial : bool
        The campaign was interrupted: :attr:`runs` holds the completed chunks' runs only (:attr:`n_runs` is what
        ran, and every figure and bound is computed over those).
    layouts : tuple of Scenario
        Every layout of the campaign (what :meth:`trace` needs to re-simulate a run).
    options : SimOptions or None
        The simulator options the campaign ran with.
    controller : callable or None
        The controller factory it ran with.
    """

    spec: CampaignSpec
    gains: GainSet
    robot: RobotProfile
    runs: tuple[RunRecord, ...]
    traces: tuple[tuple[Scenario, BatchResult, np.ndarray, np.ndarray], ...] = ()
    partial: bool = False
    layouts: tuple[Scenario, ...] = ()
    options: SimOptions | None = None
    controller: Callable[..., Any] | None = None

    @property
    def n_runs(self) -> int:
        return len(self.runs)

    @property
    def n_collisions(self) -> int:
        return sum(r.collided for r in self.runs)

    @property
    def n_failures(self) -> int:
        """Collisions and divergences (what the safety bound counts)."""
        return sum(r.failed for r in self.runs)

    @property
    def success_rate(self) -> float:
        """Fraction of runs that reached their map's goal."""
        return sum(r.succeeded for r in self.runs) / self.n_runs if self.runs else math.nan

    @property
    def collisions_no_fault(self) -> int:
        return sum(r.collided and r.fault is None for r in self.runs)

    @property
    def collisions_fault(self) -> int:
        return sum(r.collided and r.fault is not None for r in self.runs)

    @property
    def median_min_clearance(self) -> float:
        c = np.array([r.min_clearance for r in self.runs], dtype=float)
        c = c[np.isfinite(c)]
        return float(np.median(c)) if c.size else math.nan

    @property
    def failures(self) -> tuple[RunRecord, ...]:
        """The runs that collided or diverged."""
        return tuple(r for r in self.runs if r.failed)

    @property
    def per_map(self) -> dict[str, MapFigures]:
        """:class:`MapFigures` for each map, in the spec's order."""
        return {m: MapFigures.of(m, [r for r in self.runs if r.map == m]) for m in self.spec.maps}

    def upper_bound(self, confidence: float = 0.95) -> float:
        """One-sided Clopper-Pearson upper bound on the per-run failure probability
        (:func:`corridornav.verification.safety.clopper_pearson_upper`)."""
        return clopper_pearson_upper(self.n_failures, self.n_runs, confidence)

    def trace(self, index: int) -> SimResult:
        """The full run of campaign run ``index``: from the kept traces, else simulated again.

        A run depends on its seed, start, fault and layout only, so the run simulated alone equals the
        campaign's run bit for bit (``tests/verification/test_executor.py``).

        Raises
        ------
        IndexError
            No run with that index in this result.
        """
        for _, batch, rows, idx in self.traces:
            hit = np.flatnonzero(idx == index)
            if hit.size:
                return batch[int(rows[hit[0]])]
        rec = next((r for r in self.runs if r.index == index), None)
        sc = next((s for s in self.layouts if rec is not None and s.name == rec.layout), None)
        if rec is None or sc is None:
            raise IndexError(f"CampaignResult.trace: no run with index {index}")
        side = _side_transducers(self.robot)
        faults = [[SonarFault(side, *rec.fault)]] if rec.fault is not None and side else [[]]
        return simulate_batch(sc, self.robot, self.gains, seeds=[rec.seed],
                              start_poses=_start_poses(sc, np.array([rec.x0]), np.array([rec.phi0])),
                              controller=self.controller or estimated_controller, options=self.options or SimOptions(),
                              faults=faults, duration=self.spec.duration, layouts=(sc,))[0]  # recorded as in a chunk

    def worst(self) -> RunRecord:
        """A failed run if any, else the run with the smallest clearance."""
        if self.failures:
            return self.failures[0]
        return min(self.runs, key=lambda r: r.min_clearance if math.isfinite(r.min_clearance) else math.inf)

    def summary(self) -> dict[str, Any]:
        """Headline figures, JSON-ready."""
        return {"n_runs": self.n_runs, "n_collisions": self.n_collisions, "n_failures": self.n_failures,
                "success_rate": self.success_rate, "collisions_no_fault": self.collisions_no_fault,
                "collisions_fault": self.collisions_fault, "median_min_clearance": self.median_min_clearance,
                "upper_bound_95": self.upper_bound(0.95), "maps": list(self.spec.maps), "seed": self.spec.seed,
                "partial": self.partial, "runs_planned": self.spec.runs}

    def to_dict(self) -> dict[str, Any]:
        return {"spec": self.spec.to_dict(), "gains": self.gains.name, "robot": self.robot.name, **self.summary(),
                "per_map": {k: v.to_dict() for k, v in self.per_map.items()},
                "failures": [r.to_dict() for r in self.failures]}


# ------------------------------------------------------------------------------------ draws
@dataclass(frozen=True)
class _MapDraws:
    """Everything random on one map (gain-independent)."""

    layouts: tuple[Scenario, ...]
    layout_of: np.ndarray  # (n,), int
    x0: np.ndarray  # (n,), m
    phi0: np.ndarray  # (n,), rad
    seeds: np.ndarray  # (n,), int
    faults: tuple[tuple[float, float] | None, ...]
    timed: np.ndarray  # (n,), bool
    index: np.ndarray  # (n,), campaign-wide run index


def _lateral_limits(sc: Scenario, robot: RobotProfile, margin: float) -> tuple[float, float]:
    """Largest start offsets (right, left) of ``x_tilde`` from the reference that keep the footprint clear."""
    r = robot.reach(robot.sonar.validity_angle)  # the footprint's lateral reach at headings within sonar validity
    if sc.width is not None:
        half = sc.width / 2 - r - margin
        return half, half
    wall = sc.d_wall - r - margin  # the followed wall is on the mode's side; the other side is open
    return (wall, math.inf) if sc.mode == "wall-right" else (math.inf, wall)


def _hazard_times(sc: Scenario, spec: CampaignSpec) -> list[float]:
    ref = np.asarray(sc.reference, dtype=float)
    s0, _ = _project(ref, sc.start[:2])
    pts = _obstacle_centres(sc)
    corner = _corner_point(sc)
    if not pts and corner is not None:
        pts = [corner]
    return [max(0.5, (_project(ref, p)[0] - s0 - spec.hazard_lead) / spec.nominal_speed) for p in pts]


def _draw_map(name: str, map_index: int, n: int, first_index: int, spec: CampaignSpec, robot: RobotProfile) -> _MapDraws:
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, map_index]))
    base = load_scenario(name)
    # a map without obstacles has one layout (its variants would all be the built-in map); by default a run each
    variants = (max(n, 1) if spec.variants is None else spec.variants) if len(base.circles) + len(base.polygons) else 1
    layouts = [base] + [vary_obstacles(base, rng, spec.obstacles, robot.half_width, label=v)
                        for v in range(1, variants)]
    layout_of = np.arange(n) % variants
    ex, ep = spec.envelope
    right, left = _lateral_limits(base, robot, spec.start_margin)
    a, b = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    x0 = np.clip(ex * (a + b) / 2, -right, left)  # (a+b)/2, (a-b)/2: uniform on the diamond |u| + |v| <= 1
    phi0 = ep * (a - b) / 2
    seeds = rng.integers(0, 2**31 - 1, n)
    faulted = rng.random(n) < spec.fault_share
    timed = faulted & (rng.random(n) < spec.hazard_timed_share)
    dur = spec.duration or base.duration
    rand_start = rng.uniform(5.0, max(6.0, dur - 10.0), n)
    jitter = rng.uniform(-1.0, 1.0, n)
    pick = rng.random(n)
    faults: list[tuple[float, float] | None] = []
    for i in range(n):
        if not faulted[i]:
            faults.append(None)
            continue
        start = rand_start[i]
        hz = _hazard_times(layouts[layout_of[i]], spec) if timed[i] else []
        if hz:
            start = max(0.5, hz[int(pick[i] * len(hz))] + jitter[i])
        else:
            timed[i] = False
        faults.append((float(start), float(start + spec.fault_duration)))
    return _MapDraws(layouts=tuple(layouts), layout_of=layout_of, x0=x0, phi0=phi0, seeds=seeds, faults=tuple(faults),
                     timed=timed, index=first_index + np.arange(n))


def _start_poses(sc: Scenario, x0: np.ndarray, phi0: np.ndarray) -> np.ndarray:
    """Offset the scenario's start laterally to ``x_tilde = x0`` and in heading by ``phi0``, shape (n, 3)."""
    ref = np.asarray(sc.reference, dtype=float)
    _, d = _project(ref, sc.start[:2])
    left = np.array([-d[1], d[0]])
    base_state = sc.error_state(sc.start[None, :])[0]
    shift = x0 - base_state[0]
    poses = np.empty((x0.size, 3))
    poses[:, 0] = sc.start[0] + shift * left[0]
    poses[:, 1] = sc.start[1] + shift * left[1]
    poses[:, 2] = math.atan2(d[1], d[0]) + phi0
    return poses


# ------------------------------------------------------------------------------------- running
def _metric(m: Any, key: str, default: Any = math.nan) -> Any:
    v = m.get(key, default) if isinstance(m, Mapping) else getattr(m, key, default)
    return default if v is None else v


def _phase(sc: Scenario, pos: np.ndarray, t: float, fault: tuple[float, float] | None) -> str:
    centres = _obstacle_centres(sc)
    corner = _corner_point(sc)
    if t < 3.0:
        ph = "start"
    elif centres and min(_obstacle_distance(sc, pos)) < 1.0:
        ph = "obstacle pass"
    elif corner is not None and math.hypot(*(pos - corner)) < HAZARD_RANGE:
        ph = "corner"
    else:
        ph = "straight"
    if fault is not None and fault[0] <= t <= fault[1] + 1.0:
        ph += " (sonar fault)"
    return ph


def _obstacle_distance(sc: Scenario, pos: np.ndarray) -> list[float]:
    out = [math.hypot(*(pos - c[:2])) - c[2] for c in sc.circles]
    for p in sc.polygons:
        out.append(float(np.min(np.hypot(*(p - pos).T))))  # vertex distance: enough to say "near"
    return out


def _overlapped(sc: Scenario, res: SimResult, fault: tuple[float, float] | None) -> bool:
    if fault is None:
        return False
    sel = (res.t >= fault[0]) & (res.t <= fault[1])
    if not sel.any():
        return False
    pts = res.pose[sel, :2]
    hazards = [c[:2] for c in sc.circles] + [np.mean(p, axis=0) for p in sc.polygons]
    corner = _corner_point(sc)
    if corner is not None:
        hazards.append(corner)
    return any(np.min(np.hypot(*(pts - h).T)) < HAZARD_RANGE for h in hazards)


def _record(chunk: CampaignChunk, res: SimResult, j: int) -> RunRecord:
    """The record of run ``j`` of ``chunk`` (``res``: its simulation with one gain set)."""
    sc, fault = chunk.layouts[int(chunk.layout_of[j])], chunk.faults[j]
    status = str(res.status)
    pos = np.asarray(res.pose[-1, :2], dtype=float)
    t_end = float(res.t[-1])
    phase, detail = "", ""
    if status in ("collision", "diverged"):
        ev = [e for e in res.events if _metric(e, "kind", "") == status]
        if ev:
            t_end = float(_metric(ev[0], "t", t_end))
            detail = str(_metric(ev[0], "detail", ""))
            pose = _metric(ev[0], "pose", None)
            if pose is not None:
                pos = np.asarray(pose[:2], dtype=float)
        phase = _phase(sc, pos, t_end, fault)
    return RunRecord(map=chunk.map, layout=sc.name, index=int(chunk.index[j]), seed=int(chunk.seeds[j]),
                     x0=float(chunk.x0[j]), phi0=float(chunk.phi0[j]), fault=fault, fault_timed=bool(chunk.timed[j]),
                     fault_overlapped=_overlapped(sc, res, fault), status=status,
                     min_clearance=float(_metric(res.metrics, "min_clearance")), t_end=t_end,
                     position=(float(pos[0]), float(pos[1])), phase=phase, detail=detail)


# --------------------------------------------------------------------------------- jobs and chunks
#: Robots (runs x gain sets) per chunk when ``run_campaigns(chunk=None)``. Measured with
#: ``benchmarks/bench_campaign_scale.py --runs 4096 --no-cluster --no-sequential --chunk K`` on this project's 2-core
#: reference machine (in-process, 2 threads): 215-248 runs/s with 256, 295-340 with 512, 327-348 with 1,024 robots.
#: The per-period Python around the kernels is paid per chunk, so larger chunks pay less of it per robot. At 512 a
#: paper-corridor chunk records about 0.22 GB of traces (:func:`corridornav.sim.runner.memory_estimate`; four threads'
#: chunks at once stay under the 2 GiB recording budget) and takes a few seconds. The default 300-run campaign (60 runs
#: per map) gives one chunk per map for up to 8 gain sets.
DEFAULT_CHUNK = 512


@dataclass(frozen=True)
class CampaignChunk:
    """One unit of campaign work: some runs of one map (each in its obstacle layout), simulated for every gain set in
    one batch (:func:`corridornav.sim.simulate_batch` with ``layouts``).

    Everything a worker needs travels in the chunk (nothing is looked up on the worker but the code).

    Attributes
    ----------
    number : int
        Position in the campaign's chunk list.
    map : str
        The map's name in the spec.
    layouts : tuple of Scenario
        The obstacle layouts of the map that the chunk's runs use (layout 0 of the batch is its base scenario).
    layout_of : ndarray of int, shape (m,)
        Each run's layout, an index into ``layouts``.
    index : ndarray of int, shape (m,)
        Campaign-wide run indices (:attr:`RunRecord.index`).
    seeds : ndarray of int, shape (m,)
        Simulator seeds.
    x0, phi0 : ndarray, shape (m,), m and rad
        Start error states.
    starts : ndarray, shape (m, 3), (m, m, rad)
        Start poses.
    faults : tuple of (float, float) or None
        Side-sonar fault window per run, s.
    timed : ndarray of bool, shape (m,)
        The fault was timed to a hazard.
    gains : tuple of GainSet
    robot : RobotProfile
    options : SimOptions
    controller : callable
        Controller factory ``(gains, robot, scenario)``.
    duration : float or None, s
    keep_trace : bool
        Return the batch's traces with the records.
    """

    number: int
    map: str
    layouts: tuple[Scenario, ...]
    layout_of: np.ndarray
    index: np.ndarray
    seeds: np.ndarray
    x0: np.ndarray
    phi0: np.ndarray
    starts: np.ndarray
    faults: tuple[tuple[float, float] | None, ...]
    timed: np.ndarray
    gains: tuple[GainSet, ...]
    robot: RobotProfile
    options: SimOptions
    controller: Callable[..., Any]
    duration: float | None
    keep_trace: bool

    @property
    def robots(self) -> int:
        """Robots simulated: runs x gain sets."""
        return len(self.index) * len(self.gains)


@dataclass(frozen=True)
class ChunkOutcome:
    """What a chunk sends back: each gain set's records, and the batch only when asked for (``keep_trace``).

    Attributes
    ----------
    number : int
    records : tuple of tuple of RunRecord
        Per gain set (in :attr:`CampaignChunk.gains` order), per run of the chunk.
    batch : BatchResult or None
        Rows ``g * m .. (g + 1) * m - 1`` are gain set ``g``'s robots.
    """

    number: int
    records: tuple[tuple[RunRecord, ...], ...]
    batch: BatchResult | None = None


def run_chunk(chunk: CampaignChunk) -> ChunkOutcome:
    """Simulate one chunk (every gain set on the same draws) and reduce it to records (module level: picklable)."""
    m, side = len(chunk.index), _side_transducers(chunk.robot)
    fl = [[SonarFault(side, *f)] if f is not None and side else [] for f in chunk.faults]
    gl = list(chunk.gains)
    batch = simulate_batch(chunk.layouts[0], chunk.robot, [g for g in gl for _ in range(m)],
                           seeds=[int(s) for s in chunk.seeds] * len(gl), start_poses=np.tile(chunk.starts, (len(gl), 1)),
                           controller=chunk.controller, options=chunk.options, faults=fl * len(gl),
                           duration=chunk.duration, layouts=chunk.layouts, layout_of=np.tile(chunk.layout_of, len(gl)))
    records = tuple(tuple(_record(chunk, batch[gi * m + j], j) for j in range(m)) for gi in range(len(gl)))
    return ChunkOutcome(number=chunk.number, records=records, batch=batch if chunk.keep_trace else None)


def _side_transducers(robot: RobotProfile) -> tuple[int, ...]:
    return tuple(sorted({i for pair in robot.sonar.side_pairs().values() for i in pair}))


def _check_chunk(chunk: Any) -> int:
    if chunk is None:
        return DEFAULT_CHUNK
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ConfigError(f"run_campaigns.chunk: expected a positive integer (robots per chunk), got {chunk!r}")
    return int(chunk)


def campaign_chunks(gains: Sequence[GainSet], robot: RobotProfile, spec: CampaignSpec, *, chunk: int | None = None,
                    options: SimOptions | None = None, controller: Callable[..., Any] = estimated_controller,
                    keep_traces: bool = False) -> list[CampaignChunk]:
    """The campaign cut into chunks of at most ``chunk`` robots (runs x gain sets; at least one run each).

    A map's runs are cut in index order (a chunk holds the runs of several layouts of its map, simulated in one
    batch); the chunks are then interleaved round-robin over the maps (map 1 chunk 0, map 2 chunk 0, ..., map 1
    chunk 1, ...), so that a campaign stopped early has covered every map.

    Parameters
    ----------
    gains : list of GainSet
    robot : RobotProfile
    spec : CampaignSpec
    chunk : int, optional
        Robots per chunk (default :data:`DEFAULT_CHUNK`).
    options, controller, keep_traces
        As :func:`run_campaigns`.

    Returns
    -------
    list of CampaignChunk
        Numbered in order; together they hold every run of the spec exactly once.
    """
    per_chunk = max(1, _check_chunk(chunk) // len(gains))
    lanes: list[list[dict[str, Any]]] = []
    first = 0
    for mi, (name, n) in enumerate(spec.runs_per_map().items()):
        dr = _draw_map(name, mi, n, first, spec, robot)
        first += n
        # the start poses of a map's layouts are the same (they differ in their obstacles only)
        poses = _start_poses(dr.layouts[0], dr.x0, dr.phi0) if n else np.zeros((0, 3))
        lane = []
        for lo in range(0, n, per_chunk):
            part = np.arange(lo, min(n, lo + per_chunk))
            used, local = np.unique(dr.layout_of[part], return_inverse=True)
            lane.append({"map": name, "layouts": tuple(dr.layouts[int(u)] for u in used), "layout_of": local.reshape(-1),
                         "index": dr.index[part], "seeds": dr.seeds[part], "x0": dr.x0[part], "phi0": dr.phi0[part],
                         "starts": poses[part], "faults": tuple(dr.faults[i] for i in part), "timed": dr.timed[part]})
        lanes.append(lane)
    order = [c for row in itertools.zip_longest(*lanes) for c in row if c is not None]
    return [CampaignChunk(number=k, gains=tuple(gains), robot=robot, options=options or SimOptions(),
                          controller=controller, duration=spec.duration, keep_trace=keep_traces, **c)
            for k, c in enumerate(order)]


class CampaignInterrupted(KeyboardInterrupt):
    """A campaign stopped by an interrupt; :attr:`results` holds the completed runs (each result marked partial).

    Attributes
    ----------
    results : list of CampaignResult
        One per gain set, over the chunks that completed (``partial=True``; ``n_runs`` is what ran).
    """

    def __init__(self, results: list[CampaignResult]) -> None:
        super().__init__(f"campaign interrupted after {results[0].n_runs if results else 0} runs")
        self.results = results


def run_campaigns(gains: Sequence[GainSet], robot: RobotProfile, spec: CampaignSpec,
                  progress: Callable[[str], None] | None = None, *, options: SimOptions | None = None,
                  controller: Callable[..., Any] = estimated_controller, executor: Any = None, chunk: int | None = None,
                  keep_traces: bool | None = None,
                  stop: Callable[[Sequence[RunRecord]], bool] | None = None) -> list[CampaignResult]:
    """Run several gain sets on the same campaign draws (common random numbers), in chunks, on an executor.

    The result does not depend on ``chunk`` or ``executor``: each run's outcome depends on its seed, start,
    fault and layout only (tested bit for bit, ``tests/verification/test_executor.py``), and the records are
    merged by run index.

    Parameters
    ----------
    gains : list of GainSet
    robot : RobotProfile
    spec : CampaignSpec
    progress : callable, optional
        Called with ``"<layout> (k/K chunks, n/N runs)"`` after each chunk completes (an exception it raises stops
        the campaign like an interrupt: ``KeyboardInterrupt`` gives :class:`CampaignInterrupted`).
    options : SimOptions, optional
        Simulator realism (default: everything on); e.g. a legacy sonar model for comparison.
    controller : callable
        Controller factory ``(gains, robot, scenario)`` (default: the deployed stack). It is called for every chunk,
        on the thread or worker that runs the chunk, so it must return a new controller each call, as the built-in
        factories do.
    executor : None, str, distributed.Client or executor, optional
        Where the chunks run (:mod:`corridornav.verification.executor`): ``None`` in this process, a chunk per thread
        (:class:`~corridornav.verification.executor.InProcessExecutor`; ``InProcessExecutor(1)`` one after the
        other), a scheduler address ``tcp://HOST:PORT`` or a ``distributed.Client`` on a Dask cluster.
    chunk : int, optional
        Robots (runs x gain sets) per chunk, default :data:`DEFAULT_CHUNK`.
    keep_traces : bool, optional
        Keep every batch's per-step recordings (:attr:`CampaignResult.traces`). Default: kept in-process
        (figures, :meth:`CampaignResult.trace`), not shipped back from a Dask cluster; without them
        :meth:`CampaignResult.trace` re-simulates the run (bit-identical, see above).
    stop : callable, optional
        ``stop(records) -> bool``, called with a gain set's records of the first ``j`` chunks, for ``j = 1, 2, ...``
        as those chunks are done: at the first ``j`` where it is true for every gain set the campaign stops and the
        results hold those ``j`` chunks only (``partial=True``; the same on every executor, whatever the completion
        order), e.g. a design candidate that has already failed more runs than it may
        (``corridornav.verification.selection``). The chunks are interleaved over the maps, so a stopped campaign
        has covered every map about equally.

    Returns
    -------
    list of CampaignResult
        One per gain set, in order.

    Raises
    ------
    ConfigError
        Bad input (naming the field), e.g. a map that does not exist.
    CampaignInterrupted
        On ``KeyboardInterrupt``: carries the results over the completed chunks (``partial=True``).
    """
    gl: list[GainSet] = [gains] if isinstance(gains, GainSet) else list(gains)
    if not gl or not all(isinstance(g, GainSet) for g in gl):
        raise ConfigError(f"run_campaigns.gains: expected a non-empty list of GainSet, got {gains!r}")
    if not isinstance(spec, CampaignSpec):
        raise ConfigError(f"run_campaign.spec: expected a CampaignSpec, got {type(spec).__name__}")
    ex = executor_for(executor)
    owned = ex is not executor and hasattr(ex, "close")
    try:
        keep = (ex.name == "in-process") if keep_traces is None else bool(keep_traces)
        chunks = campaign_chunks(gl, robot, spec, chunk=chunk, options=options, controller=controller, keep_traces=keep)
        done: dict[int, ChunkOutcome] = {}
        prefix = 0  # chunks 0 .. prefix-1 are all done: ``stop`` is decided on them, whatever the completion order
        try:
            stream = ex.run(run_chunk, chunks)
            with contextlib.ExitStack() as stack:
                stack.callback(getattr(stream, "close", lambda: None))  # closing it cancels what is left
                for k, outcome in stream:
                    done[k] = outcome
                    if progress is not None:
                        runs = sum(len(chunks[j].index) for j in done)
                        progress(f"{chunks[k].map} ({len(done)}/{len(chunks)} chunks, {runs}/{spec.runs} runs)")
                    stopped = False
                    while stop is not None and prefix in done and not stopped:
                        prefix += 1
                        stopped = prefix < len(chunks) and all(
                            stop([r for j in range(prefix) for r in done[j].records[gi]]) for gi in range(len(gl)))
                    if stopped:
                        done = {j: done[j] for j in range(prefix)}  # the same partial result on every executor
                        break
        except KeyboardInterrupt:
            raise CampaignInterrupted(_merge(gl, robot, spec, chunks, done, options, controller)) from None
        except SystemError as exc:  # Ctrl-C landing inside numba's runtime (e.g. _numba_unpickle) arrives wrapped
            if not _is_interrupt(exc):
                raise
            raise CampaignInterrupted(_merge(gl, robot, spec, chunks, done, options, controller)) from None
        return _merge(gl, robot, spec, chunks, done, options, controller)
    finally:
        if owned:
            ex.close()


def _is_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` was caused by a ``KeyboardInterrupt`` (its ``__cause__`` / ``__context__`` chain): a SIGINT
    delivered while numba's runtime runs Python code for a compiled function surfaces as a ``SystemError`` ("returned a
    result with an exception set") whose chain holds the ``KeyboardInterrupt``."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def _merge(gl: list[GainSet], robot: RobotProfile, spec: CampaignSpec, chunks: list[CampaignChunk],
           done: Mapping[int, ChunkOutcome], options: SimOptions | None, controller: Callable[..., Any]) -> list[CampaignResult]:
    """Each gain set's result from the completed chunks, records in run-index order."""
    partial = len(done) < len(chunks)
    layouts = tuple({sc.name: sc for c in chunks for sc in c.layouts}.values())
    out = []
    for gi, g in enumerate(gl):
        runs = tuple(sorted((r for k in sorted(done) for r in done[k].records[gi]), key=lambda r: r.index))
        traces = []
        for k in sorted(done):
            batch = done[k].batch
            if batch is not None:  # one entry per layout of the chunk: its rows of gain set gi's robots
                ck = chunks[k]
                for li, sc in enumerate(ck.layouts):
                    sel = np.flatnonzero(ck.layout_of == li)
                    traces.append((sc, batch, gi * len(ck.index) + sel, ck.index[sel]))
        out.append(CampaignResult(spec=spec, gains=g, robot=robot, runs=runs, traces=tuple(traces), partial=partial,
                                  layouts=layouts, options=options or SimOptions(), controller=controller))
    return out


def run_campaign(gains: GainSet, robot: RobotProfile, spec: CampaignSpec, progress: Callable[[str], None] | None = None,
                 **kw: Any) -> CampaignResult:
    """Run the campaign ``spec`` for one gain set with the deployed stack (see the module docstring).

    Parameters
    ----------
    gains : GainSet
    robot : RobotProfile
    spec : CampaignSpec
        Built from a task by :func:`campaign_spec_for`.
    progress : callable, optional
        Called with a short text before each batch.
    **kw
        ``options`` / ``controller`` of :func:`run_campaigns`.

    Returns
    -------
    CampaignResult

    Examples
    --------
    >>> from corridornav import load_gains, load_robot
    >>> spec = CampaignSpec(maps=("paper-corridor",), runs=2, variants=1, duration=5.0)
    >>> res = run_campaign(load_gains("paper"), load_robot("pioneer-2dx"), spec)
    >>> res.n_runs
    2
    """
    if not isinstance(gains, GainSet):
        raise ConfigError(f"run_campaign.gains: expected a GainSet, got {type(gains).__name__}")
    return run_campaigns([gains], robot, spec, progress, **kw)[0]


def sub_batch(batch: BatchResult, rows: np.ndarray) -> BatchResult:
    """The robots ``rows`` of a batch as a batch of their own (for plotting one gain set's runs)."""
    n = len(batch)
    rows = np.asarray(rows, dtype=int)
    changes: dict[str, Any] = {}
    for f in fields(batch):
        v = getattr(batch, f.name)
        if f.name == "t":
            continue
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == n:
            changes[f.name] = v[rows]
        elif isinstance(v, list) and len(v) == n:
            changes[f.name] = [v[int(i)] for i in rows]
    return replace(batch, **changes)


def empirical_roa(gains: GainSet, limits: Limits, n_grid: int = 41, horizon: float = 120.0) -> dict[str, np.ndarray]:
    """Initial states on a grid around the certified set, simulated with the batch ROA sampler
    (:func:`corridornav.sim.simulate_ideal`): ``ok`` when the run converges while keeping
    ``|x_tilde| <= clearance`` and ``|phi| <= validity angle`` all along."""
    reg = certify_region(gains, limits)
    xr = max(reg.x_extent * 1.6, min(limits.clearance * 1.15, 5.0))
    pr = max(reg.phi_extent * 1.8, limits.validity_angle * 1.3)
    X, P = np.meshgrid(np.linspace(-xr, xr, n_grid), np.linspace(-pr, pr, n_grid))
    x0 = np.stack([X.ravel(), P.ravel()], axis=1)
    res = simulate_ideal(gains, x0, horizon)
    st = res.states  # (N, T, 2)
    conv = (np.abs(st[:, -1, 0]) < 0.02) & (np.abs(st[:, -1, 1]) < 0.02)
    inside = ((np.max(np.abs(st[:, :, 0]), axis=1) <= limits.clearance)
              & (np.max(np.abs(st[:, :, 1]), axis=1) <= limits.validity_angle))
    return {"x0": x0[:, 0], "phi0": x0[:, 1], "ok": conv & inside}
