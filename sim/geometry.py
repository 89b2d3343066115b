"""Planar geometry of the simulator, written once: point/segment/polygon distances (numba and numpy).

Conventions (as in :mod:`._kernels`):

- ``segs``: shape (M, 4), wall segments ``x1, y1, x2, y2`` in m (polygon edges included);
- ``circs``: shape (K, 3), circular obstacles ``cx, cy, r`` in m;
- a footprint is a simple polygon in the robot frame, shape (V, 2), m (x forward, y left, CCW),
  placed in the world by a pose ``(x, y, theta)``;
- several obstacle layouts of one map in one batch (docs/simulator.md, "Several layouts in one batch"): the
  layouts' arrays stacked, ``segs`` (L, M_max, 4) and ``circs`` (L, K_max, 3), with an int64 ``lay`` (N,) naming
  each robot's layout (:func:`stack_layouts`); a layout with fewer surfaces is padded with
  entries far outside every map that no reach test lets through (:func:`stack_layouts` says why).

The numba functions (``*_nb``) are the inner loops of the plant and sonar kernels; the numpy
functions vectorise the same formulas for the Python-level code (events, scenario checks, tests).
The *clearance* of a footprint is the Euclidean distance between the placed polygon (its boundary
and interior) and the nearest surface; it is ``<= 0`` when the polygon touches or overlaps a
surface (negative only for a circle whose centre lies inside the polygon or a polygon edge inside a
circle, where it is the signed distance of the circle's boundary).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

__all__ = [
    "BOX_SLACK",
    "PAD_BEYOND",
    "box_gap_nb",
    "footprint_clearance_nb",
    "footprint_clearances",
    "footprint_surface_distances",
    "map_vertices",
    "map_vertices_reference",
    "place_footprint",
    "point_clearance_nb",
    "point_in_polygon",
    "point_segment_distance",
    "points_surface_distance",
    "seg_point_dist_nb",
    "segment_distances",
    "stack_layouts",
]


# ---------------------------------------------------------------------- numba


@njit(cache=True, nogil=True, inline="always")
def seg_point_dist_nb(px, py, x1, y1, x2, y2):
    """Distance from point ``(px, py)`` to the segment ``(x1, y1)-(x2, y2)`` (m)."""
    ex = x2 - x1
    ey = y2 - y1
    wx = px - x1
    wy = py - y1
    L2 = ex * ex + ey * ey
    u = 0.0
    if L2 > 0.0:
        u = (wx * ex + wy * ey) / L2
        if u < 0.0:
            u = 0.0
        elif u > 1.0:
            u = 1.0
    return math.hypot(wx - u * ex, wy - u * ey)


#: How far (m) beyond every coordinate of the maps and start poses the padding of stacked layouts lies
#: (:func:`stack_layouts`): no robot travels that far in a run, so no reach test lets the padding through.
PAD_BEYOND = 1e9

#: Slack (m) of the bounding-box pre-tests over the exact distance tests they stand in front of: a pre-test only
#: rejects what the exact test would reject too (rounding at map scale is ~1e-13 m), so no result bit changes.
BOX_SLACK = 1e-7


@njit(cache=True, nogil=True, inline="always")
def box_gap_nb(px, py, x1, y1, x2, y2):
    """A lower bound of the distance from ``(px, py)`` to the segment: the larger axis gap to its bounding box (m)."""
    gx = max(min(x1, x2) - px, px - max(x1, x2), 0.0)
    gy = max(min(y1, y2) - py, py - max(y1, y2), 0.0)
    return max(gx, gy)


@njit(cache=True, nogil=True, inline="always")
def point_clearance_nb(px, py, segs, circs):
    """Distance from a point to the nearest wall segment or circle surface (negative inside a circle)."""
    best = math.inf
    for m in range(segs.shape[0]):
        best = min(best, seg_point_dist_nb(px, py, segs[m, 0], segs[m, 1], segs[m, 2], segs[m, 3]))
    for k in range(circs.shape[0]):
        best = min(best, math.hypot(px - circs[k, 0], py - circs[k, 1]) - circs[k, 2])
    return best


@njit(cache=True, nogil=True, inline="always")
def _orient(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@njit(cache=True, nogil=True, inline="always")
def _inside_nb(px, py, poly):
    inside = False
    n = poly.shape[0]
    for i in range(n):
        x1 = poly[i, 0]
        y1 = poly[i, 1]
        x2 = poly[(i + 1) % n, 0]
        y2 = poly[(i + 1) % n, 1]
        if (y1 > py) != (y2 > py):
            xc = x1 + (py - y1) * (x2 - x1) / (y2 - y1)
            if px < xc:
                inside = not inside
    return inside


@njit(cache=True, nogil=True, inline="always")
def _place_nb(x, y, th, foot, out):
    c = math.cos(th)
    s = math.sin(th)
    for v in range(foot.shape[0]):
        out[v, 0] = x + c * foot[v, 0] - s * foot[v, 1]
        out[v, 1] = y + s * foot[v, 0] + c * foot[v, 1]


@njit(cache=True, nogil=True, inline="always")
def _poly_seg_dist(P, x1, y1, x2, y2):
    """Distance from a placed polygon (boundary and interior) to a segment; 0 when they meet.

    Apart from a crossing (an edge and the segment properly intersect, or the segment lies inside),
    the distance between two polygonal sets is attained at a vertex of one of them: the polygon's
    vertices to the segment and the segment's endpoints to the polygon's edges (3V distances).
    """
    V = P.shape[0]
    best = math.inf
    ov = _orient(x1, y1, x2, y2, P[V - 1, 0], P[V - 1, 1])
    for v in range(V):
        w = v - 1 if v > 0 else V - 1  # edge w -> v
        best = min(best, seg_point_dist_nb(P[v, 0], P[v, 1], x1, y1, x2, y2))
        best = min(best, seg_point_dist_nb(x1, y1, P[w, 0], P[w, 1], P[v, 0], P[v, 1]))
        best = min(best, seg_point_dist_nb(x2, y2, P[w, 0], P[w, 1], P[v, 0], P[v, 1]))
        o = _orient(x1, y1, x2, y2, P[v, 0], P[v, 1])
        if (o > 0.0 and ov < 0.0) or (o < 0.0 and ov > 0.0):  # the edge's ends on both sides of the segment's line
            o1 = _orient(P[w, 0], P[w, 1], P[v, 0], P[v, 1], x1, y1)
            o2 = _orient(P[w, 0], P[w, 1], P[v, 0], P[v, 1], x2, y2)
            if (o1 > 0.0 and o2 < 0.0) or (o1 < 0.0 and o2 > 0.0):
                return 0.0
        ov = o
    if best > 0.0 and _inside_nb(x1, y1, P):  # a segment wholly inside the polygon crosses no edge
        return 0.0
    return best


@njit(cache=True, nogil=True, inline="always")
def _poly_circ_dist(P, cx, cy, r):
    """Signed distance from a placed polygon to a circle's boundary (negative: overlap)."""
    V = P.shape[0]
    d = math.inf
    for v in range(V):
        w = (v + 1) % V
        d = min(d, seg_point_dist_nb(cx, cy, P[v, 0], P[v, 1], P[w, 0], P[w, 1]))
    if _inside_nb(cx, cy, P):
        return -d - r
    return d - r


@njit(cache=True, nogil=True)
def footprint_clearance_nb(x, y, th, foot, radius, segs, circs, work):
    """Clearance of the footprint ``foot`` (V, 2) placed at pose ``(x, y, th)``: distance to the nearest surface.

    ``radius`` is the footprint's circumscribed radius about the robot origin (prunes surfaces whose
    distance from the origin minus ``radius`` already exceeds the best so far); ``work`` is a (V, 2)
    scratch array. Returns m; ``<= 0`` when the footprint touches or overlaps a surface.
    """
    _place_nb(x, y, th, foot, work)
    best = math.inf
    # the segment nearest the origin first: its distance prunes most others (the minimum is the same in any order,
    # and d0 - radius is a lower bound of a pruned segment's distance). A bounding-box gap (box_gap_nb) beyond what
    # the exact test accepts skips a segment before its distance is computed: the same segments are pruned.
    first = -1
    d_first = math.inf
    for m in range(segs.shape[0]):
        if box_gap_nb(x, y, segs[m, 0], segs[m, 1], segs[m, 2], segs[m, 3]) > d_first + BOX_SLACK:
            continue
        d0 = seg_point_dist_nb(x, y, segs[m, 0], segs[m, 1], segs[m, 2], segs[m, 3])
        if d0 < d_first:
            d_first = d0
            first = m
    if first >= 0:
        best = _poly_seg_dist(work, segs[first, 0], segs[first, 1], segs[first, 2], segs[first, 3])
    for m in range(segs.shape[0]):
        if m == first:
            continue
        if box_gap_nb(x, y, segs[m, 0], segs[m, 1], segs[m, 2], segs[m, 3]) - radius >= best + BOX_SLACK:
            continue
        d0 = seg_point_dist_nb(x, y, segs[m, 0], segs[m, 1], segs[m, 2], segs[m, 3])
        if d0 - radius >= best:
            continue
        best = min(best, _poly_seg_dist(work, segs[m, 0], segs[m, 1], segs[m, 2], segs[m, 3]))
    for k in range(circs.shape[0]):
        d0 = math.hypot(x - circs[k, 0], y - circs[k, 1]) - circs[k, 2]
        if d0 - radius >= best:
            continue
        best = min(best, _poly_circ_dist(work, circs[k, 0], circs[k, 1], circs[k, 2]))
    return best


@njit(cache=True, nogil=True)
def _footprint_clearances_nb(poses, foot, radius, segs, circs):
    out = np.empty(poses.shape[0])
    work = np.empty((foot.shape[0], 2))
    for i in range(poses.shape[0]):
        out[i] = footprint_clearance_nb(poses[i, 0], poses[i, 1], poses[i, 2], foot, radius, segs, circs, work)
    return out


@njit(cache=True, nogil=True)
def _footprint_clearances_stacked_nb(poses, foot, radius, segs, circs, lay):
    """:func:`_footprint_clearances_nb` of stacked layouts (L, M, 4), (L, K, 3): pose ``i`` in layout ``lay[i]``."""
    out = np.empty(poses.shape[0])
    work = np.empty((foot.shape[0], 2))
    for i in range(poses.shape[0]):
        out[i] = footprint_clearance_nb(poses[i, 0], poses[i, 1], poses[i, 2], foot, radius, segs[lay[i]],
                                        circs[lay[i]], work)
    return out


@njit(cache=True, nogil=True)
def _footprint_surface_distances_nb(pose, foot, segs, circs):
    work = np.empty((foot.shape[0], 2))
    _place_nb(pose[0], pose[1], pose[2], foot, work)
    out = np.empty(segs.shape[0] + circs.shape[0])
    for m in range(segs.shape[0]):
        out[m] = _poly_seg_dist(work, segs[m, 0], segs[m, 1], segs[m, 2], segs[m, 3])
    for k in range(circs.shape[0]):
        out[segs.shape[0] + k] = _poly_circ_dist(work, circs[k, 0], circs[k, 1], circs[k, 2])
    return out


# ---------------------------------------------------------------------- numpy


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``p`` to segments ``a-b`` (broadcast over leading axes; last axis 2), m."""
    p, a, b = (np.asarray(v, dtype=float) for v in (p, a, b))
    d = b - a
    L2 = np.einsum("...i,...i->...", d, d)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(L2 > 0, np.einsum("...i,...i->...", p - a, d) / np.where(L2 > 0, L2, 1.0), 0.0)
    u = np.clip(u, 0.0, 1.0)
    q = p - a - u[..., None] * d
    return np.hypot(q[..., 0], q[..., 1])


def segment_distances(p: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """Distance from one point ``p`` (2,) to each segment of ``segs`` (M, 4); shape (M,), m."""
    segs = np.asarray(segs, dtype=float).reshape(-1, 4)
    return point_segment_distance(np.asarray(p, dtype=float)[None, :], segs[:, :2], segs[:, 2:])


def point_in_polygon(px: float, py: float, poly: np.ndarray) -> bool:
    """Even-odd rule: whether ``(px, py)`` lies inside the polygon ``poly`` (P, 2)."""
    return bool(_inside_nb(float(px), float(py), np.ascontiguousarray(poly, dtype=float)))


def place_footprint(pose: np.ndarray, foot: np.ndarray) -> np.ndarray:
    """World coordinates (V, 2) of the footprint ``foot`` (V, 2, robot frame) at ``pose`` (x, y, theta)."""
    x, y, th = (float(v) for v in pose)
    c, s = math.cos(th), math.sin(th)
    f = np.asarray(foot, dtype=float)
    return np.column_stack([x + c * f[:, 0] - s * f[:, 1], y + s * f[:, 0] + c * f[:, 1]])


def footprint_clearances(poses: np.ndarray, foot: np.ndarray, segs: np.ndarray, circs: np.ndarray,
                         lay: np.ndarray | None = None) -> np.ndarray:
    """Clearance (m) of the footprint at each pose (P, 3) to the nearest surface, shape (P,).

    Parameters
    ----------
    poses : ndarray, shape (P, 3)
    foot : ndarray, shape (V, 2), m
    segs, circs : ndarray, shapes (M, 4) and (K, 3), m; or stacked layouts (L, M, 4) and (L, K, 3) with ``lay``
    lay : ndarray of int64, shape (P,), optional
        The layout of each pose (stacked ``segs`` / ``circs`` only; :func:`stack_layouts`).
    """
    foot = np.ascontiguousarray(foot, dtype=float)
    radius = float(np.max(np.hypot(foot[:, 0], foot[:, 1])))
    P = np.ascontiguousarray(np.asarray(poses, dtype=float).reshape(-1, 3))
    if lay is None:
        return _footprint_clearances_nb(P, foot, radius, np.ascontiguousarray(segs, dtype=float).reshape(-1, 4),
                                        np.ascontiguousarray(circs, dtype=float).reshape(-1, 3))
    return _footprint_clearances_stacked_nb(P, foot, radius, np.ascontiguousarray(segs, dtype=float),
                                            np.ascontiguousarray(circs, dtype=float),
                                            _layout_index(lay, len(P), len(segs)))


def _layout_index(lay: np.ndarray, n: int, n_layouts: int) -> np.ndarray:
    """``lay`` as the kernels' C-contiguous int64 (n,), checked against ``n_layouts`` (a bad index would read
    outside the stacked arrays in compiled code)."""
    out = np.ascontiguousarray(lay, dtype=np.int64)
    if out.shape != (n,) or (n and (out.min() < 0 or out.max() >= n_layouts)):
        raise ValueError(f"footprint_clearances.lay: expected {n} layout indices in 0..{n_layouts - 1}, got shape {out.shape}"
                         + (f", values {out.min()}..{out.max()}" if out.size else ""))
    return out


def stack_layouts(segments: list[np.ndarray], circles: list[np.ndarray], far: float) -> tuple[np.ndarray, np.ndarray]:
    """The segments and circles of ``L`` layouts stacked for the kernels: (L, M_max, 4) and (L, K_max, 3).

    A layout with fewer segments (circles) than the most has its rows filled with the point segment
    ``(far, far, far, far)`` (the circle ``(far, far, 1)``). These are inert: every kernel's reach test (the sonar's
    culling disc and bounding boxes, the plant's and clearances' pruning by distance) rejects a surface ``far``
    away before it could be hit or seen, and a candidate that far never wins a nearest-surface minimum while a
    real surface is nearer. A point segment has no vertex of its own either (:func:`map_vertices` drops its two
    opposite directions as a flat joint). ``far`` must exceed, by more than any robot travels, every coordinate
    of the maps and start poses (the runner puts it :data:`PAD_BEYOND` beyond them).

    Parameters
    ----------
    segments : list of L ndarray, each shape (M_l, 4), m
    circles : list of L ndarray, each shape (K_l, 3), m
    far : float, m

    Returns
    -------
    segs : ndarray, shape (L, M_max, 4), m
    circs : ndarray, shape (L, K_max, 3), m
    """
    L = len(segments)
    segs = np.full((L, max(len(s) for s in segments), 4), float(far))
    circs = np.full((L, max(len(c) for c in circles), 3), float(far))
    circs[:, :, 2] = 1.0
    for j in range(L):
        segs[j, :len(segments[j])] = segments[j]
        circs[j, :len(circles[j])] = circles[j]
    return segs, circs


def footprint_surface_distances(pose: np.ndarray, foot: np.ndarray, segs: np.ndarray, circs: np.ndarray) -> np.ndarray:
    """Distance from the footprint at ``pose`` to every surface: segments then circles, shape (M + K,), m."""
    return _footprint_surface_distances_nb(np.asarray(pose, dtype=float).reshape(3), np.ascontiguousarray(foot, dtype=float),
                                           np.ascontiguousarray(segs, dtype=float).reshape(-1, 4),
                                           np.ascontiguousarray(circs, dtype=float).reshape(-1, 3))


def points_surface_distance(pts: np.ndarray, segs: np.ndarray, circs: np.ndarray,
                            polygons: Sequence[np.ndarray] = ()) -> np.ndarray:
    """Distance from each point (P, 2) to the nearest segment (M, 4) or circle (K, 3) surface, 0 inside a polygon,
    shape (P,), m; ``inf`` with no surface. One compiled pass (the same arithmetic as the numpy broadcast of
    ``verification/campaign.py``'s ``_surface_distance``, which ``tests/sim/test_geometry.py`` checks it against).

    Inside a polygon: the even-odd rule of :func:`point_in_polygon` (its compiled test, ``_inside_nb``).
    """
    P = np.ascontiguousarray(np.asarray(pts, dtype=float).reshape(-1, 2))
    S = np.ascontiguousarray(np.asarray(segs, dtype=float).reshape(-1, 4))
    C = np.ascontiguousarray(np.asarray(circs, dtype=float).reshape(-1, 3))
    polys = [np.asarray(q, dtype=float).reshape(-1, 2) for q in polygons]
    verts = np.ascontiguousarray(np.vstack(polys)) if polys else np.zeros((0, 2))
    off = np.concatenate([[0], np.cumsum([len(q) for q in polys])]).astype(np.int64)
    return _points_surface_distance_nb(P, S, C, verts, off)


@njit(cache=True, nogil=True)
def _points_surface_distance_nb(pts, segs, circs, verts, off):  # pragma: no cover - compiled
    n = pts.shape[0]
    out = np.empty(n)
    for i in range(n):
        px, py = pts[i, 0], pts[i, 1]
        best = np.inf
        for k in range(segs.shape[0]):
            ax, ay = segs[k, 0], segs[k, 1]
            dx, dy = segs[k, 2] - ax, segs[k, 3] - ay
            L2 = max(dx * dx + dy * dy, 1e-18)
            s = min(max(((px - ax) * dx + (py - ay) * dy) / L2, 0.0), 1.0)
            qx, qy = ax + s * dx, ay + s * dy
            best = min(best, math.hypot(qx - px, qy - py))
        for k in range(circs.shape[0]):
            best = min(best, math.hypot(px - circs[k, 0], py - circs[k, 1]) - circs[k, 2])
        inside = False
        for q in range(off.shape[0] - 1):
            inside = inside or _inside_nb(px, py, verts[off[q]:off[q + 1]])
        out[i] = 0.0 if inside else best
    return out


def widest_free_run(centre: np.ndarray, normal: np.ndarray, s: np.ndarray, step: float, segs: np.ndarray,
                    circs: np.ndarray, polygons: Sequence[np.ndarray] = ()) -> int:
    """The longest run of consecutive points ``centre + s[j] normal`` farther than ``step`` from every surface (not
    inside a polygon), in points. One compiled pass: each point's test is :func:`points_surface_distance`'s distance
    against ``step``, with a surface skipped when its bounding box lies farther than ``step`` from the point (its
    distance is then beyond ``step`` too, so no answer changes)."""
    polys = [np.asarray(q, dtype=float).reshape(-1, 2) for q in polygons]
    verts = np.ascontiguousarray(np.vstack(polys)) if polys else np.zeros((0, 2))
    off = np.concatenate([[0], np.cumsum([len(q) for q in polys])]).astype(np.int64)
    c = np.asarray(centre, dtype=float).reshape(2)
    nrm = np.asarray(normal, dtype=float).reshape(2)
    return int(_widest_free_run_nb(float(c[0]), float(c[1]), float(nrm[0]), float(nrm[1]),
                                   np.ascontiguousarray(s, dtype=float), float(step),
                                   np.ascontiguousarray(np.asarray(segs, dtype=float).reshape(-1, 4)),
                                   np.ascontiguousarray(np.asarray(circs, dtype=float).reshape(-1, 3)), verts, off))


@njit(cache=True, nogil=True)
def _widest_free_run_nb(cx, cy, nx, ny, s, step, segs, circs, verts, off):  # pragma: no cover - compiled
    n = s.shape[0]
    xs = np.empty(n)
    ys = np.empty(n)
    for j in range(n):
        xs[j] = cx + s[j] * nx  # numpy's centre[None, :] + s[:, None] * normal[None, :], element by element
        ys[j] = cy + s[j] * ny
    # the segments whose bounding box comes within step of the points' box (the others are farther than step from
    # every point)
    lox, hix = np.min(xs) - step, np.max(xs) + step
    loy, hiy = np.min(ys) - step, np.max(ys) + step
    near = np.empty(segs.shape[0], dtype=np.int64)
    m = 0
    for k in range(segs.shape[0]):
        if (min(segs[k, 0], segs[k, 2]) <= hix and max(segs[k, 0], segs[k, 2]) >= lox
                and min(segs[k, 1], segs[k, 3]) <= hiy and max(segs[k, 1], segs[k, 3]) >= loy):
            near[m] = k
            m += 1
    best = 0
    run = 0
    for j in range(n):
        px = xs[j]
        py = ys[j]
        free = True
        for q in range(m):
            k = near[q]
            if box_gap_nb(px, py, segs[k, 0], segs[k, 1], segs[k, 2], segs[k, 3]) > step:
                continue
            ax, ay = segs[k, 0], segs[k, 1]
            dx, dy = segs[k, 2] - ax, segs[k, 3] - ay
            L2 = max(dx * dx + dy * dy, 1e-18)
            t = min(max(((px - ax) * dx + (py - ay) * dy) / L2, 0.0), 1.0)
            if not math.hypot(ax + t * dx - px, ay + t * dy - py) > step:
                free = False
                break
        if free:
            for k in range(circs.shape[0]):
                if not math.hypot(px - circs[k, 0], py - circs[k, 1]) - circs[k, 2] > step:
                    free = False
                    break
        if free:
            for q in range(off.shape[0] - 1):
                if _inside_nb(px, py, verts[off[q]:off[q + 1]]):
                    free = False
                    break
        if free:
            run += 1
            best = max(best, run)
        else:
            run = 0
    return best


def polygon_table(polygons: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The polygons' vertices stacked (V, 2) and each polygon's offset into them (P + 1,): the compiled tests' form."""
    polys = [np.asarray(q, dtype=float).reshape(-1, 2) for q in polygons]
    verts = np.ascontiguousarray(np.vstack(polys)) if polys else np.zeros((0, 2))
    return verts, np.concatenate([[0], np.cumsum([len(q) for q in polys])]).astype(np.int64)


@njit(cache=True, nogil=True)
def layout_passes_nb(start, keepout, segs, circs, verts, off, centres, normals, s, step, need):  # pragma: no cover
    """A drawn obstacle layout's checks in one compiled call (``verification/campaign.py``'s ``vary_obstacles``):
    the start ``start`` (1, 2) at least ``keepout`` from every surface, then through each obstacle centre (K, 2)
    across the map along its normal (K, 2) a free run of at least ``need`` m (:func:`_widest_free_run_nb` over the
    offsets ``s`` times ``step``), the centres in order and stopping at the first that fails. 0: the start is too
    near; 1: a gap is too narrow; 2: the layout passes."""
    if _points_surface_distance_nb(start, segs, circs, verts, off)[0] < keepout:
        return 0
    for k in range(centres.shape[0]):
        best = _widest_free_run_nb(centres[k, 0], centres[k, 1], normals[k, 0], normals[k, 1], s, step, segs, circs,
                                   verts, off)
        if not best * step >= need:
            return 1
    return 2


def map_vertices(segs: np.ndarray, tol: float = 1e-6, max_dirs: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The vertices of a map of segments and the surface directions leaving each (compiled).

    :func:`map_vertices_reference`'s tables, computed by one compiled pass (:func:`_map_vertices_nb`, the same
    arithmetic step by step; ``tests/sim/test_geometry.py`` checks the two equal on the campaign's obstacle layouts).
    A campaign with a layout per run needs one table per layout (1.6 ms each in Python for ``paper-corridor``).
    """
    segs = np.ascontiguousarray(np.asarray(segs, dtype=float).reshape(-1, 4))
    if not (isinstance(max_dirs, int) and max_dirs >= 1):
        raise ValueError(f"map_vertices.max_dirs: expected a whole number >= 1, got {max_dirs!r}")
    verts, angles, count = _map_vertices_nb(segs, float(tol), int(max_dirs))
    return verts, angles, count


@njit(cache=True, nogil=True)
def _map_vertices_nb(segs, tol, max_dirs):  # pragma: no cover - compiled
    """:func:`map_vertices_reference` compiled: the same vertex order, directions and drops."""
    m = segs.shape[0]
    two_pi = 2.0 * math.pi
    vx = np.empty(2 * m)
    vy = np.empty(2 * m)
    cap = 4 * m + 2
    dirs = np.empty((2 * m, cap))
    nd = np.zeros(2 * m, dtype=np.int64)
    nv = 0
    for k in range(m):
        x1, y1, x2, y2 = segs[k, 0], segs[k, 1], segs[k, 2], segs[k, 3]
        a = math.atan2(y2 - y1, x2 - x1) % two_pi
        for e in range(2):
            px, py = (x1, y1) if e == 0 else (x2, y2)
            ang = a if e == 0 else (a + math.pi) % two_pi
            j = -1
            for q in range(nv):
                if abs(px - vx[q]) <= tol and abs(py - vy[q]) <= tol:
                    j = q
                    break
            if j < 0:
                vx[nv], vy[nv] = px, py
                j = nv
                nv += 1
            dirs[j, nd[j]] = ang
            nd[j] += 1
    # a vertex on a segment's interior takes both of its directions (point_segment_distance's arithmetic)
    for j in range(nv):
        px, py = vx[j], vy[j]
        for k in range(m):
            x1, y1, x2, y2 = segs[k, 0], segs[k, 1], segs[k, 2], segs[k, 3]
            dx, dy = x2 - x1, y2 - y1
            L2 = dx * dx + dy * dy
            u = ((px - x1) * dx + (py - y1) * dy) / L2 if L2 > 0 else 0.0
            u = min(max(u, 0.0), 1.0)
            qx, qy = px - x1 - u * dx, py - y1 - u * dy
            if math.hypot(qx, qy) <= tol and math.hypot(px - x1, py - y1) > tol and math.hypot(px - x2, py - y2) > tol:
                a = math.atan2(dy, dx) % two_pi
                dirs[j, nd[j]] = a
                dirs[j, nd[j] + 1] = (a + math.pi) % two_pi
                nd[j] += 2
    keep = np.zeros(nv, dtype=np.bool_)
    uniq = np.full((nv, max_dirs), np.nan)
    ucount = np.zeros(nv, dtype=np.int64)
    for j in range(nv):
        u_all = np.unique(np.round(np.sort(dirs[j, :nd[j]]), 12))
        c = min(len(u_all), max_dirs)
        if c == 2 and abs(abs(u_all[1] - u_all[0]) - math.pi) <= 1e-9:
            continue  # a flat joint of a wall split in pieces: no echo of its own, dropped
        keep[j] = True
        uniq[j, :c] = u_all[:c]
        ucount[j] = c
    V = int(keep.sum())
    verts = np.empty((V, 2))
    angles = np.full((V, max_dirs), np.nan)
    count = np.zeros(V, dtype=np.int64)
    i = 0
    for j in range(nv):
        if keep[j]:
            verts[i, 0], verts[i, 1] = vx[j], vy[j]
            angles[i, :] = uniq[j, :]
            count[i] = ucount[j]
            i += 1
    return verts, angles, count


def map_vertices_reference(segs: np.ndarray, tol: float = 1e-6,
                           max_dirs: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The vertices of a map of segments and the surface directions leaving each (numpy; the compiled
    :func:`map_vertices`' oracle).

    A vertex is a segment endpoint (endpoints within ``tol`` are one vertex). Its directions are those
    of the segments that end there, pointing away from it, plus both directions of a segment on whose
    interior it lies (a wall ending on another wall, a T). To a viewer the vertex is then a concave
    corner, a convex edge or a flat joint, depending on the sector between consecutive directions the
    viewer lies in (narrower than pi, wider, or pi; see :mod:`.sonar`). Vertices that are flat to
    every viewer (two opposite directions: a wall split in pieces) are left out.

    Parameters
    ----------
    segs : ndarray, shape (M, 4), m
    tol : float, m
    max_dirs : int
        Directions kept per vertex (the nearest-in-angle duplicates beyond it are dropped).

    Returns
    -------
    verts : ndarray, shape (V, 2), m
    angles : ndarray, shape (V, max_dirs), rad
        Directions sorted ascending in ``[0, 2 pi)``, padded with NaN.
    count : ndarray, shape (V,), int64
    """
    segs = np.asarray(segs, dtype=float).reshape(-1, 4)
    pts: list[np.ndarray] = []
    dirs: list[list[float]] = []

    seen: dict[tuple[float, float], int] = {}

    def index(p: np.ndarray) -> int:
        # an endpoint met before exactly: its answer (the first vertex within tol; a stored vertex has no earlier
        # one within tol, or it would not have been stored); else the scan
        key = (float(p[0]), float(p[1]))
        if key in seen:
            return seen[key]
        for j, q in enumerate(pts):
            if abs(p[0] - q[0]) <= tol and abs(p[1] - q[1]) <= tol:
                seen[key] = j
                return j
        pts.append(p)
        dirs.append([])
        seen[key] = len(pts) - 1
        return len(pts) - 1

    for x1, y1, x2, y2 in segs:
        a = math.atan2(y2 - y1, x2 - x1) % (2 * math.pi)
        dirs[index(np.array([x1, y1]))].append(a)
        dirs[index(np.array([x2, y2]))].append((a + math.pi) % (2 * math.pi))
    # every vertex against every segment at once (the same elementwise arithmetic as one segment_distances call each)
    dist = point_segment_distance(np.array(pts, dtype=float).reshape(-1, 1, 2), segs[None, :, :2], segs[None, :, 2:])
    for j, p in enumerate(pts):
        for m in np.flatnonzero(dist[j] <= tol):
            x1, y1, x2, y2 = segs[m]
            if math.hypot(p[0] - x1, p[1] - y1) > tol and math.hypot(p[0] - x2, p[1] - y2) > tol:
                a = math.atan2(y2 - y1, x2 - x1) % (2 * math.pi)
                dirs[j] += [a, (a + math.pi) % (2 * math.pi)]
    keep_pts, keep_dirs = [], []
    for p, p_dirs in zip(pts, dirs, strict=True):
        u = np.unique(np.round(np.sort(np.asarray(p_dirs)), 12))[:max_dirs]
        if len(u) == 2 and abs(abs(u[1] - u[0]) - math.pi) <= 1e-9:
            continue  # a flat joint of a wall split in pieces: no echo of its own, dropped
        keep_pts.append(p)
        keep_dirs.append(u)
    V = len(keep_pts)
    verts = np.array(keep_pts, dtype=float).reshape(V, 2)
    angles = np.full((V, max_dirs), np.nan)
    count = np.zeros(V, dtype=np.int64)
    for j, u in enumerate(keep_dirs):
        angles[j, : len(u)] = u
        count[j] = len(u)
    return verts, angles, count
