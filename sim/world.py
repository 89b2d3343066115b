"""The world around the robot: walls, obstacles, the desired line, and the scenarios built from them.

A :class:`Scenario` is what a user writes in TOML (format in ``docs/simulator.md``) or builds in code:
walls as line segments, obstacles as circles and polygons, a start pose, a duration and an optional
goal, a navigation mode (``corridor``, ``wall-left``, ``wall-right``) and the *reference* polyline,
the desired line (corridor centre line, or the line at ``d_wall`` from the followed wall) from which
the true error state is computed:

- ``x_tilde``: signed distance to the reference, positive to the LEFT of its direction (m);
- ``phi``: heading minus the reference direction, wrapped to ``(-pi, pi]`` (rad).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from corridornav.analysis._io import (
    ConfigError,
    builtin_names,
    check_keys,
    check_number,
    get_number,
    get_table,
    read_toml,
    resolve_source,
)
from corridornav.design.stack.interface import MODES

from . import _kernels
from .geometry import point_in_polygon

__all__ = [
    "ReferenceTracker",
    "Scenario",
    "builtin_scenarios",
    "load_scenario",
    "scenario_from_dict",
    "wrap_angle",
]

_TOP = ("name", "description", "mode", "d_wall", "branch", "duration", "width", "start", "goal", "reference", "walls",
        "wall_chains", "obstacle")
#: The mission at junctions: the branch a corridor-mode robot takes where a wall ahead and both sides open
#: (a T-junction), or ``"straight"``: keep the corridor through every opening (never switch).
BRANCHES = ("right", "left", "straight")
_START = ("x", "y", "heading_deg")
_GOAL = ("x", "y", "radius")
_OBST = ("shape", "x", "y", "radius", "points")


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to ``(-pi, pi]``."""
    a = np.asarray(a, dtype=float)
    w = np.mod(a + np.pi, 2 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def _points(value: Any, where: str, min_len: int) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected a list of [x, y] points in m, got {value!r}") from None
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < min_len:
        raise ConfigError(f"{where}: expected a list of at least {min_len} [x, y] points in m, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: expected finite coordinates in m, got NaN or inf")
    return arr


def _segments_of_chain(pts: np.ndarray, closed: bool = False) -> np.ndarray:
    a = pts if not closed else np.vstack([pts, pts[:1]])
    return np.hstack([a[:-1], a[1:]])


def _segments_cross(p: np.ndarray, q: np.ndarray) -> bool:
    """Whether segments ``p = (x1, y1, x2, y2)`` and ``q`` cross or overlap (touching end to end does not count)."""
    a, b, c, d = p[:2], p[2:], q[:2], q[2:]

    def orient(o: np.ndarray, u: np.ndarray, v: np.ndarray) -> float:
        return float((u[0] - o[0]) * (v[1] - o[1]) - (u[1] - o[1]) * (v[0] - o[0]))

    d1, d2, d3, d4 = orient(c, d, a), orient(c, d, b), orient(a, b, c), orient(a, b, d)
    scale = 1e-12 * max(1.0, float(np.max(np.abs(np.r_[p, q]))) ** 2)
    if ((d1 > scale and d2 < -scale) or (d1 < -scale and d2 > scale)) and \
            ((d3 > scale and d4 < -scale) or (d3 < -scale and d4 > scale)):
        return True
    if max(abs(d1), abs(d2), abs(d3), abs(d4)) > scale:
        return False
    # collinear: overlapping by more than a point
    axis = 0 if abs(b[0] - a[0]) + abs(d[0] - c[0]) >= abs(b[1] - a[1]) + abs(d[1] - c[1]) else 1
    lo = max(min(a[axis], b[axis]), min(c[axis], d[axis]))
    hi = min(max(a[axis], b[axis]), max(c[axis], d[axis]))
    return hi - lo > 1e-9


def check_chain_simple(pts: np.ndarray, where: str, closed: bool = False) -> None:
    """Refuse a wall chain (or a polygon, ``closed``) whose non-adjacent pieces cross or overlap.

    Raises
    ------
    ConfigError
        ``scenario.wall_chains[0]: expected a chain that does not cross itself, got pieces 0 and 2 crossing``.
    """
    segs = _segments_of_chain(pts, closed=closed)
    m = len(segs)
    for i in range(m):
        for j in range(i + 1, m):
            adjacent = j == i + 1 or (closed and i == 0 and j == m - 1)
            if adjacent:
                # consecutive pieces share a vertex; they may not fold back onto each other
                if _collinear_backtrack(segs[i], segs[j]):
                    raise ConfigError(f"{where}: expected a {'polygon' if closed else 'chain'} that does not cross itself, "
                                      f"got pieces {i} and {j} folding back onto each other")
                continue
            if _segments_cross(segs[i], segs[j]):
                raise ConfigError(f"{where}: expected a {'polygon' if closed else 'chain'} that does not cross itself, "
                                  f"got pieces {i} and {j} crossing")


def _collinear_backtrack(p: np.ndarray, q: np.ndarray) -> bool:
    u, v = p[2:] - p[:2], q[2:] - q[:2]
    cross = float(u[0] * v[1] - u[1] * v[0])
    return abs(cross) <= 1e-12 * float(np.hypot(*u) * np.hypot(*v)) and float(u @ v) < 0


def check_goal_in_map(goal: np.ndarray | None, walls: np.ndarray, polygons: Sequence[np.ndarray],
                      circles: np.ndarray, others: Sequence[np.ndarray] = (), margin: float = 0.0) -> None:
    """Refuse a goal outside the box spanned by the map (surfaces and ``others``: start, reference path)
    grown by ``margin`` (m, the goal radius), or inside an obstacle.

    Raises
    ------
    ConfigError
        ``scenario.goal: expected a point inside the map (x in [0, 20] m, y in [-0.7, 0.7] m), got (50, 0)``.
    """
    if goal is None:
        return
    pts = [walls[:, :2], walls[:, 2:], *polygons, *(np.reshape(o, (-1, 2)) for o in others)]
    if len(circles):
        pts += [circles[:, :2] - circles[:, 2:3], circles[:, :2] + circles[:, 2:3]]
    allp = np.vstack([p for p in pts if len(p)])
    x0, y0 = allp.min(axis=0) - margin
    x1, y1 = allp.max(axis=0) + margin
    gx, gy = float(goal[0]), float(goal[1])
    if not (x0 <= gx <= x1 and y0 <= gy <= y1):
        raise ConfigError(f"scenario.goal: expected a point inside the map (x in [{x0:g}, {x1:g}] m, y in "
                          f"[{y0:g}, {y1:g}] m), got ({gx:g}, {gy:g})")
    for i, poly in enumerate(polygons):
        if _point_in_polygon(gx, gy, poly):
            raise ConfigError(f"scenario.goal: expected a point outside the obstacles, got ({gx:g}, {gy:g}) inside "
                              f"scenario.obstacle polygon {i}")
    for i, (cx, cy, r) in enumerate(circles):
        if math.hypot(gx - cx, gy - cy) < r:
            raise ConfigError(f"scenario.goal: expected a point outside the obstacles, got ({gx:g}, {gy:g}) inside "
                              f"circle {i}")


def _point_in_polygon(px: float, py: float, poly: np.ndarray) -> bool:
    inside = False
    n = len(poly)
    for i in range(n):
        x1, y1 = poly[i]
        x2, y2 = poly[(i + 1) % n]
        if (y1 > py) != (y2 > py):
            xc = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
            if px < xc:
                inside = not inside
    return inside


@dataclass(frozen=True)
class Scenario:
    """A map, a start, a task.

    Parameters
    ----------
    name, description : str
    walls : ndarray, shape (M, 4), m
        Wall segments ``x1, y1, x2, y2`` (world frame, x east, y north).
    circles : ndarray, shape (K, 3), m
        Circular obstacles ``cx, cy, radius``.
    polygons : tuple of ndarray, each shape (P, 2), m
        Polygonal obstacles (vertices in order; closed implicitly).
    start : ndarray, shape (3,)
        Start pose ``x (m), y (m), heading (rad)``.
    duration : float, s
        Longest run time.
    reference : ndarray, shape (L, 2), m
        The desired line the true error state is measured from (L >= 2).
    mode : str
        ``"corridor"``, ``"wall-left"`` or ``"wall-right"``.
    d_wall : float, m
        Desired distance to the followed wall (wall modes; also documents the reference's offset).
    goal : ndarray, shape (2,) or None, m
        A point to reach; the run ends when the robot is within ``goal_radius`` of it.
    goal_radius : float, m
    width : float or None, m
        Nominal corridor width, if the map has one (checked against the robot's diameter).
    branch : {"right", "left", "straight"}
        The mission at a junction: where a wall ahead and both sides open (a T-junction), the
        corridor-mode controller takes this branch (default ``"right"``; an L-turn takes its
        only open side); ``"straight"`` keeps the corridor through every opening.
    source : str
        Where the scenario was loaded from.
    """

    name: str
    walls: np.ndarray
    start: np.ndarray
    duration: float
    reference: np.ndarray
    circles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    polygons: tuple[np.ndarray, ...] = ()
    mode: str = "corridor"
    d_wall: float = 0.5
    goal: np.ndarray | None = None
    goal_radius: float = 0.3
    width: float | None = None
    description: str = ""
    branch: str = "right"
    source: str = "<code>"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"Scenario.name: expected a non-empty string, got {self.name!r}")
        walls = np.asarray(self.walls, dtype=float).reshape(-1, 4) if np.size(self.walls) else np.zeros((0, 4))
        if not np.all(np.isfinite(walls)):
            raise ConfigError("Scenario.walls: expected finite coordinates in m, got NaN or inf")
        lengths = np.hypot(walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1])
        bad = np.flatnonzero(lengths < 1e-6)
        if bad.size:
            i = int(bad[0])
            raise ConfigError(f"Scenario.walls[{i}]: expected a segment of positive length, got zero length at "
                              f"({walls[i, 0]:g}, {walls[i, 1]:g})")
        circles = np.asarray(self.circles, dtype=float).reshape(-1, 3) if np.size(self.circles) else np.zeros((0, 3))
        if not np.all(np.isfinite(circles)):
            raise ConfigError("Scenario.circles: expected finite numbers, got NaN or inf")
        badc = np.flatnonzero(circles[:, 2] <= 0)
        if badc.size:
            raise ConfigError(f"Scenario.circles[{int(badc[0])}].radius: expected a positive number in m, "
                              f"got {circles[badc[0], 2]!r}")
        polys = []
        for i, p in enumerate(self.polygons):
            arr = _points(p, f"Scenario.polygons[{i}]", 3)
            edges = _segments_of_chain(arr, closed=True)
            el = np.hypot(edges[:, 2] - edges[:, 0], edges[:, 3] - edges[:, 1])
            if np.any(el < 1e-6):
                raise ConfigError(f"Scenario.polygons[{i}]: expected distinct consecutive vertices, got a zero-length edge")
            arr.setflags(write=False)
            polys.append(arr)
        if walls.shape[0] == 0 and circles.shape[0] == 0 and not polys:
            raise ConfigError("Scenario.walls: expected at least one wall or obstacle, got an empty map")
        start = np.asarray(self.start, dtype=float).reshape(-1)
        if start.shape != (3,) or not np.all(np.isfinite(start)):
            raise ConfigError(f"Scenario.start: expected finite (x m, y m, heading rad), got {self.start!r}")
        check_number(self.duration, "Scenario.duration", unit="s", positive=True)
        ref = _points(self.reference, "Scenario.reference", 2)
        rl = np.hypot(*np.diff(ref, axis=0).T)
        if np.any(rl < 1e-9):
            raise ConfigError(f"Scenario.reference: expected distinct consecutive points, got a zero-length piece "
                              f"at index {int(np.argmax(rl < 1e-9))}")
        if self.mode not in MODES:
            raise ConfigError(f"Scenario.mode: expected one of {', '.join(MODES)}, got {self.mode!r}")
        check_number(self.d_wall, "Scenario.d_wall", unit="m", positive=True)
        if self.branch not in BRANCHES:
            raise ConfigError(f"Scenario.branch: expected one of {', '.join(BRANCHES)}, got {self.branch!r}")
        goal = None
        if self.goal is not None:
            goal = np.asarray(self.goal, dtype=float).reshape(-1)
            if goal.shape != (2,) or not np.all(np.isfinite(goal)):
                raise ConfigError(f"Scenario.goal: expected finite (x m, y m), got {self.goal!r}")
            goal.setflags(write=False)
        check_number(self.goal_radius, "Scenario.goal_radius", unit="m", positive=True)
        if self.width is not None:
            check_number(self.width, "Scenario.width", unit="m", positive=True)
        for name, arr in (("walls", walls), ("circles", circles), ("start", start), ("reference", ref)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "polygons", tuple(polys))
        object.__setattr__(self, "goal", goal)
        object.__setattr__(self, "duration", float(self.duration))

    # ------------------------------------------------------------------ geometry
    @property
    def segments(self) -> np.ndarray:
        """All straight surfaces: walls then polygon edges, shape (M, 4)."""
        parts = [self.walls] + [_segments_of_chain(p, closed=True) for p in self.polygons]
        return np.ascontiguousarray(np.vstack(parts)) if parts else np.zeros((0, 4))

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``xmin, ymin, xmax, ymax`` of everything in the map."""
        pts = [self.walls[:, :2], self.walls[:, 2:], self.reference, self.start[None, :2]]
        pts += list(self.polygons)
        if len(self.circles):
            c = self.circles
            pts += [c[:, :2] - c[:, 2:3], c[:, :2] + c[:, 2:3]]
        allp = np.vstack(pts)
        return (float(allp[:, 0].min()), float(allp[:, 1].min()), float(allp[:, 0].max()), float(allp[:, 1].max()))

    def surface_labels(self) -> list[str]:
        """Human names of the surfaces, in the order of :attr:`segments` then circles."""
        labels = [f"wall[{i}]" for i in range(len(self.walls))]
        for j, p in enumerate(self.polygons):
            labels += [f"polygon[{j}]"] * len(p)
        labels += [f"circle[{k}]" for k in range(len(self.circles))]
        return labels

    def inside_polygon(self, x: float, y: float) -> int | None:
        """Index of a polygon containing the point, or None."""
        for j, p in enumerate(self.polygons):
            if point_in_polygon(x, y, p):
                return j
        return None

    def check_robot(self, footprint: np.ndarray | float, poses: np.ndarray | None = None) -> None:
        """Raise :class:`ConfigError` if the robot's footprint does not fit at its start pose(s).

        Parameters
        ----------
        footprint : ndarray, shape (V, 2), m, or float, m
            The robot's footprint polygon in its own frame (``RobotProfile.footprint``), placed at each
            pose with its heading; a float is a circle of that radius.
        poses : ndarray, shape (P, 3), optional
            Poses to check (default: the scenario's start).

        Also checks that the corridor (``width``) is wider than the robot.
        """
        from .geometry import footprint_clearances

        P = self.start[None, :] if poses is None else np.asarray(poses, dtype=float).reshape(-1, 3)
        if np.ndim(footprint) == 0:
            r = float(footprint)
            a = np.linspace(0.0, 2 * math.pi, 64, endpoint=False)
            foot = r / math.cos(math.pi / 64) * np.column_stack([np.cos(a), np.sin(a)])  # contains the circle
            width, what = 2 * r, f"radius {r:g} m"
        else:
            foot = np.asarray(footprint, dtype=float)
            width = 2 * float(np.max(np.abs(foot[:, 1])))
            what = f"{len(foot)}-vertex polygon"
        if self.width is not None and width >= self.width:
            raise ConfigError(f"Scenario.width: expected a corridor wider than the robot ({width:g} m across), "
                              f"got {self.width:g} m")
        d = footprint_clearances(P, foot, self.segments, self.circles)
        for i in range(len(P)):
            where = "Scenario.start" if poses is None else f"start_poses[{i}]"
            j = self.inside_polygon(P[i, 0], P[i, 1])
            if j is not None:
                raise ConfigError(f"{where}: expected a pose outside the obstacles, got ({P[i, 0]:g}, {P[i, 1]:g}) "
                                  f"inside polygon[{j}]")
            if d[i] <= 0:
                raise ConfigError(f"{where}: expected the robot's footprint ({what}) clear of walls and "
                                  f"obstacles, got a clearance of {d[i]:+.3f} m at ({P[i, 0]:g}, {P[i, 1]:g}, "
                                  f"{math.degrees(P[i, 2]):.1f} deg)")

    def error_state(self, poses: np.ndarray) -> np.ndarray:
        """True ``(x_tilde, phi)`` of poses (N, 3) against the reference (nearest piece, from the start)."""
        tr = ReferenceTracker(self.reference, len(np.atleast_2d(poses)))
        return tr.update(np.atleast_2d(poses))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (the TOML structure; SI units, heading in degrees)."""
        d: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "mode": self.mode,
            "d_wall": self.d_wall,
            "branch": self.branch,
            "duration": self.duration,
            "start": {"x": float(self.start[0]), "y": float(self.start[1]), "heading_deg": math.degrees(self.start[2])},
            "reference": self.reference.tolist(),
            "walls": self.walls.tolist(),
            "obstacle": [{"shape": "circle", "x": float(c[0]), "y": float(c[1]), "radius": float(c[2])} for c in self.circles]
            + [{"shape": "polygon", "points": p.tolist()} for p in self.polygons],
        }
        if self.width is not None:
            d["width"] = self.width
        if self.goal is not None:
            d["goal"] = {"x": float(self.goal[0]), "y": float(self.goal[1]), "radius": self.goal_radius}
        return d


class ReferenceTracker:
    """Follows ``N`` robots along the reference polyline and returns their true ``(x_tilde, phi)``.

    Each robot keeps the index of its current piece, which only moves forward (to the next piece
    once that one is at least as near), so a polyline that folds back is handled. ``x_tilde`` is
    the signed distance to the current piece's line (positive to the left), ``phi`` the heading
    minus the piece's direction. Corners of the reference should be rounded (a sharp corner makes
    ``phi`` jump by the corner angle when the piece changes).
    """

    def __init__(self, reference: np.ndarray, n: int) -> None:
        ref = np.asarray(reference, dtype=float)
        self.a = np.ascontiguousarray(ref[:-1])
        d = np.diff(ref, axis=0)
        self.length = np.hypot(d[:, 0], d[:, 1])
        self.dir = d / self.length[:, None]
        self.heading = np.arctan2(self.dir[:, 1], self.dir[:, 0])
        self.idx = np.zeros(int(n), dtype=np.int64)
        self.n_pieces = len(self.length)
        self.progress = np.zeros(int(n))
        self._cum = np.concatenate([[0.0], np.cumsum(self.length)])  # arc length at each piece's start, m

    def _dist(self, p: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = p - self.a[idx]
        along = np.einsum("ij,ij->i", w, self.dir[idx])
        cross = self.dir[idx, 0] * w[:, 1] - self.dir[idx, 1] * w[:, 0]
        clamped = np.clip(along, 0.0, self.length[idx])
        off = along - clamped
        return np.hypot(off, cross), cross, along

    def update(self, poses: np.ndarray) -> np.ndarray:
        """Advance the pieces and return ``(x_tilde, phi)``, shape (N, 2).

        One compiled pass over the robots (:func:`._kernels.track_reference`); :meth:`update_reference` is the numpy
        form it replaced (``tests/sim/test_world.py`` checks both agree bit for bit).
        """
        p = np.asarray(poses, dtype=float)
        if p.ndim != 2 or p.shape[0] != self.idx.shape[0] or p.shape[1] < 3:
            raise ConfigError(f"ReferenceTracker.update.poses: expected shape ({self.idx.shape[0]}, 3), got {p.shape}")
        return _kernels.track_reference(p, self.a, self.dir, self.length, self.heading, self._cum, self.idx,
                                        self.progress)

    def update_reference(self, poses: np.ndarray) -> np.ndarray:
        """:meth:`update` in numpy (the reference implementation)."""
        p = poses[:, :2]
        for _ in range(self.n_pieces if self.n_pieces > 1 else 0):  # one piece: nowhere to advance
            nxt = np.minimum(self.idx + 1, self.n_pieces - 1)
            can = nxt > self.idx
            if not np.any(can):
                break
            d_cur, _, _ = self._dist(p, self.idx)
            d_nxt, _, _ = self._dist(p, nxt)
            move = can & (d_nxt <= d_cur)
            if not np.any(move):
                break
            self.idx = np.where(move, nxt, self.idx)
        _, cross, along = self._dist(p, self.idx)
        self.progress = self._cum[self.idx] + along
        phi = wrap_angle(poses[:, 2] - self.heading[self.idx])
        return np.column_stack([cross, phi])


# ---------------------------------------------------------------------- TOML

def scenario_from_dict(data: dict[str, Any], origin: str = "<dict>") -> Scenario:
    """Build a :class:`Scenario` from the TOML structure (see ``docs/simulator.md``).

    Raises
    ------
    ConfigError
        Unknown or missing keys, bad numbers, zero-length walls, an empty map.
    """
    w = "scenario"
    check_keys(data, _TOP, w, required=("name", "start", "reference", "duration"))
    if not isinstance(data["name"], str) or not data["name"]:
        raise ConfigError(f"scenario.name: expected a non-empty string, got {data['name']!r}")
    st = get_table(data, "start", w)
    check_keys(st, _START, "scenario.start", required=("x", "y"))
    start = (get_number(st, "x", "scenario.start", unit="m"), get_number(st, "y", "scenario.start", unit="m"),
             math.radians(get_number(st, "heading_deg", "scenario.start", unit="deg", default=0.0)))
    walls: list[np.ndarray] = []
    raw_walls = data.get("walls", [])
    if not isinstance(raw_walls, list):
        raise ConfigError(f"scenario.walls: expected a list of [x1, y1, x2, y2], got {raw_walls!r}")
    for i, seg in enumerate(raw_walls):
        try:
            s = np.asarray(seg, dtype=float)
        except (TypeError, ValueError):
            s = np.zeros(0)
        if s.shape != (4,) or not np.all(np.isfinite(s)):
            raise ConfigError(f"scenario.walls[{i}]: expected [x1, y1, x2, y2] in m, got {seg!r}")
        if math.hypot(s[2] - s[0], s[3] - s[1]) < 1e-6:
            raise ConfigError(f"scenario.walls[{i}]: expected a segment of positive length, got zero length at "
                              f"({s[0]:g}, {s[1]:g})")
        walls.append(s[None, :])
    chains = data.get("wall_chains", [])
    if not isinstance(chains, list):
        raise ConfigError(f"scenario.wall_chains: expected a list of point lists, got {chains!r}")
    for i, ch in enumerate(chains):
        pts = _points(ch, f"scenario.wall_chains[{i}]", 2)
        segs = _segments_of_chain(pts)
        el = np.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1])
        if np.any(el < 1e-6):
            j = int(np.argmax(el < 1e-6))
            raise ConfigError(f"scenario.wall_chains[{i}]: expected distinct consecutive points, got a zero-length "
                              f"wall at point {j} ({pts[j, 0]:g}, {pts[j, 1]:g})")
        check_chain_simple(pts, f"scenario.wall_chains[{i}]")
        walls.append(segs)
    circles, polygons = [], []
    obst = data.get("obstacle", [])
    if not isinstance(obst, list):
        raise ConfigError(f"scenario.obstacle: expected an array of tables ([[obstacle]]), got {obst!r}")
    for i, o in enumerate(obst):
        where = f"scenario.obstacle[{i}]"
        if not isinstance(o, dict):
            raise ConfigError(f"{where}: expected a table, got {o!r}")
        check_keys(o, _OBST, where, required=("shape",))
        if o["shape"] == "circle":
            check_keys(o, ("shape", "x", "y", "radius"), where, required=("x", "y", "radius"))
            circles.append([get_number(o, "x", where, unit="m"), get_number(o, "y", where, unit="m"),
                            get_number(o, "radius", where, unit="m", positive=True)])
        elif o["shape"] == "polygon":
            check_keys(o, ("shape", "points"), where, required=("points",))
            polygons.append(_points(o["points"], f"{where}.points", 3))
            check_chain_simple(polygons[-1], f"{where}.points", closed=True)
        else:
            raise ConfigError(f"{where}.shape: expected 'circle' or 'polygon', got {o['shape']!r}")
    goal = None
    goal_radius = 0.3
    if "goal" in data:
        g = get_table(data, "goal", w)
        check_keys(g, _GOAL, "scenario.goal", required=("x", "y"))
        goal = (get_number(g, "x", "scenario.goal", unit="m"), get_number(g, "y", "scenario.goal", unit="m"))
        goal_radius = get_number(g, "radius", "scenario.goal", unit="m", positive=True, default=0.3)
    width = get_number(data, "width", w, unit="m", positive=True) if "width" in data else None
    mode = data.get("mode", "corridor")
    if mode not in MODES:
        raise ConfigError(f"scenario.mode: expected one of {', '.join(MODES)}, got {mode!r}")
    circ = np.array(circles).reshape(-1, 3)
    wall_arr = np.vstack(walls) if walls else np.zeros((0, 4))
    if len(wall_arr) or polygons or len(circ):
        ref = _points(data["reference"], "scenario.reference", 2)
        check_goal_in_map(None if goal is None else np.array(goal), wall_arr, polygons, circ,
                          others=(ref, np.array(start[:2])), margin=goal_radius)
    return Scenario(
        name=data["name"],
        description=str(data.get("description", "")),
        walls=np.vstack(walls) if walls else np.zeros((0, 4)),
        circles=np.array(circles).reshape(-1, 3),
        polygons=tuple(polygons),
        start=np.array(start),
        duration=get_number(data, "duration", w, unit="s", positive=True),
        reference=_points(data["reference"], "scenario.reference", 2),
        mode=mode,
        d_wall=get_number(data, "d_wall", w, unit="m", positive=True, default=0.5),
        branch=str(data.get("branch", "right")),
        goal=None if goal is None else np.array(goal),
        goal_radius=goal_radius,
        width=width,
        source=origin,
    )


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """Load a scenario by built-in name (see :func:`builtin_scenarios`) or from a TOML file.

    Examples
    --------
    >>> s = load_scenario("paper-corridor")
    >>> s.mode, s.width
    ('corridor', 1.4)
    """
    if isinstance(name_or_path, Scenario):
        return name_or_path
    text, origin = resolve_source(name_or_path, "corridornav.sim", "data/scenarios", "scenario")
    return scenario_from_dict(read_toml(text, origin, "scenario"), origin)


def builtin_scenarios() -> list[str]:
    """Names of the built-in scenarios."""
    return builtin_names("corridornav.sim", "data/scenarios")
