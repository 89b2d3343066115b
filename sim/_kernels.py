"""Compiled inner loops of the simulator (numba, ``cache=True``): ray casting, distances, the plant.

Everything here works on plain float64 arrays; the public modules (:mod:`.sonar`, :mod:`.runner`)
validate input and document the meaning. Geometry:

- ``segs``: shape (M, 4), wall segments ``x1, y1, x2, y2`` (polygon edges included);
- ``circs``: shape (K, 3), circular obstacles ``cx, cy, r``;
- several obstacle layouts of one map at once (the ``*_stacked_*`` kernels): ``segs`` (L, M, 4), ``circs``
  (L, K, 3) and the vertex tables (L, V, ...) stacked and padded (:func:`.geometry.stack_layouts`), with ``lay``
  (N,) int64 the layout of each robot; robot ``i`` works on the views ``segs[lay[i]]``, ``circs[lay[i]]`` with the
  same per-robot code as the one-map kernels, which are left as they were (a batch of one layout runs them).

The choice of numba over numpy broadcasting was made by measurement (``benchmarks/bench_sim.py``
prints both): the broadcast ray cast allocates (rays x segments) temporaries and is ~50x slower.
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
from collections.abc import Iterator

# Idle OpenMP workers must not spin on the core the numpy glue needs (2-core machines, shared CI):
# measured 2x faster batches with a passive wait policy. A user's own setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np
from numba import njit, prange

from .geometry import BOX_SLACK, box_gap_nb, footprint_clearance_nb, point_clearance_nb, seg_point_dist_nb

_EPS = 1e-12

#: Batches at least this large use the multi-threaded kernels (thread start-up costs more below).
PARALLEL_MIN = 64

_LOCAL = threading.local()


@contextlib.contextmanager
def serial_kernels() -> Iterator[None]:
    """Within the block, this thread runs the single-threaded kernels whatever the batch size.

    For callers that run several batches at once on threads of their own (the in-process campaign executor,
    :class:`corridornav.verification.executor.InProcessExecutor`): every kernel is compiled ``nogil``, so the threads
    overlap, and numba's own thread pool stays out of it. The kernels give the same numbers either way (each robot's
    result is computed by the same per-robot code; ``tests/verification/test_executor.py``).
    """
    before = getattr(_LOCAL, "serial", False)
    _LOCAL.serial = True
    try:
        yield
    finally:
        _LOCAL.serial = before


def parallel_for(n: int) -> bool:
    """Whether a batch of ``n`` robots runs the multi-threaded kernels in this thread."""
    return n >= PARALLEL_MIN and not getattr(_LOCAL, "serial", False)


#: Slack (m) of the cheap pre-tests over the exact tests they stand in front of (:data:`.geometry.BOX_SLACK`): a
#: pre-test only rejects what the exact test would reject too, so culling never changes a result bit.
_SLACK = BOX_SLACK
#: Angular slack (rad) of a transducer's wedge beyond the widest ray it casts.
_WEDGE_SLACK = 1e-6
#: Robots per chunk of the multi-threaded kernels' scratch buffers (allocated once per chunk, not per robot).
_CHUNKS = 64


@njit(cache=True, nogil=True, fastmath=False, inline="always")
def _ray_hit(ox, oy, dx, dy, tmax, edges, circs):
    """Nearest hit along one ray: (t, nx, ny, kind, index); t = inf when nothing within tmax.

    ``edges`` (M, 4) are the wall segments as ``x1, y1, x2 - x1, y2 - y1`` (:func:`_edges`). The normal ``(nx, ny)``
    is the unit surface normal facing the ray origin. ``kind`` 0 wall, 1 circle.
    """
    best = math.inf
    bnx = 0.0
    bny = 0.0
    kind = -1
    idx = -1
    for m in range(edges.shape[0]):
        x1 = edges[m, 0]
        y1 = edges[m, 1]
        ex = edges[m, 2]
        ey = edges[m, 3]
        den = dx * ey - dy * ex
        if abs(den) < _EPS:
            continue
        wx = x1 - ox
        wy = y1 - oy
        t = (wx * ey - wy * ex) / den
        if t <= 1e-9 or t >= best or t > tmax:
            continue
        s = (wx * dy - wy * dx) / den
        if s < 0.0 or s > 1.0:
            continue
        best = t
        L = math.sqrt(ex * ex + ey * ey)
        nx = -ey / L
        ny = ex / L
        if nx * dx + ny * dy > 0.0:
            nx = -nx
            ny = -ny
        bnx = nx
        bny = ny
        kind = 0
        idx = m
    for k in range(circs.shape[0]):
        cx = circs[k, 0] - ox
        cy = circs[k, 1] - oy
        r = circs[k, 2]
        b = cx * dx + cy * dy
        c = cx * cx + cy * cy - r * r
        disc = b * b - c
        if disc < 0.0:
            continue
        sq = math.sqrt(disc)
        t = b - sq
        if t <= 1e-9:
            t = b + sq  # origin inside the circle: exit point
            if t <= 1e-9:
                continue
        if t >= best or t > tmax:
            continue
        best = t
        hx = ox + t * dx - circs[k, 0]
        hy = oy + t * dy - circs[k, 1]
        nx = hx / r
        ny = hy / r
        if nx * dx + ny * dy > 0.0:
            nx = -nx
            ny = -ny
        bnx = nx
        bny = ny
        kind = 1
        idx = k
    return best, bnx, bny, kind, idx


@njit(cache=True, nogil=True)
def _edges(segs):
    """Segments ``x1, y1, x2, y2`` (M, 4) as the ray cast's edges ``x1, y1, x2 - x1, y2 - y1`` (M, 4)."""
    out = np.empty((segs.shape[0], 4))
    for m in range(segs.shape[0]):
        out[m, 0] = segs[m, 0]
        out[m, 1] = segs[m, 1]
        out[m, 2] = segs[m, 2] - segs[m, 0]
        out[m, 3] = segs[m, 3] - segs[m, 1]
    return out


@njit(cache=True, nogil=True)
def cast_rays(origins, dirs, tmax, segs, circs):
    """Nearest hit of each ray. Returns ``t`` (R,) (inf: no hit within tmax) and normals (R, 2)."""
    R = origins.shape[0]
    t = np.empty(R)
    nrm = np.zeros((R, 2))
    edges = _edges(segs)
    for i in range(R):
        tt, nx, ny, _, _ = _ray_hit(origins[i, 0], origins[i, 1], dirs[i, 0], dirs[i, 1], tmax, edges, circs)
        t[i] = tt
        nrm[i, 0] = nx
        nrm[i, 1] = ny
    return t, nrm


@njit(cache=True, nogil=True, inline="always")
def _cull_disc(i, poses, tr_pose, range_max):
    """Centre and radius of the disc outside which no surface can echo for robot ``i`` this period.

    Every echo path (bounce included) stays within ``range_max`` of its transducer, so only surfaces within
    ``range_max`` + the ring's reach + the period's travel of the robot matter.
    """
    reach = 0.0
    for f in range(tr_pose.shape[0]):
        reach = max(reach, math.hypot(tr_pose[f, 0], tr_pose[f, 1]))
    cx = poses[i, 0, 0]
    cy = poses[i, 0, 1]
    lim = range_max + reach + 0.2
    for f in range(tr_pose.shape[0]):
        lim = max(lim, range_max + reach + math.hypot(poses[i, f, 0] - cx, poses[i, f, 1] - cy))
    return cx, cy, lim


@njit(cache=True, nogil=True, inline="always")
def _cull_surfaces(cx, cy, lim, segs_all, circs_all, ebuf, cbuf):
    """Segments (as edges, :func:`_edges`) whose bounding box and circles that lie within ``lim`` of ``(cx, cy)``, in
    map order, into the buffers ``ebuf`` (M, 4) and ``cbuf`` (K, 3): what a ring can echo from in one period (a few
    segments more than those within ``lim``, which cannot be hit: culling keeps a superset). Returns the two counts.
    """
    ms = 0
    for j in range(segs_all.shape[0]):
        x1 = segs_all[j, 0]
        y1 = segs_all[j, 1]
        x2 = segs_all[j, 2]
        y2 = segs_all[j, 3]
        if box_gap_nb(cx, cy, x1, y1, x2, y2) > lim + _SLACK:
            continue
        ebuf[ms, 0] = x1
        ebuf[ms, 1] = y1
        ebuf[ms, 2] = x2 - x1
        ebuf[ms, 3] = y2 - y1
        ms += 1
    mc = 0
    for j in range(circs_all.shape[0]):
        qx = circs_all[j, 0] - cx
        qy = circs_all[j, 1] - cy
        if max(abs(qx), abs(qy)) - circs_all[j, 2] > lim + _SLACK:
            continue
        if math.hypot(qx, qy) - circs_all[j, 2] <= lim:
            cbuf[mc, 0] = circs_all[j, 0]
            cbuf[mc, 1] = circs_all[j, 1]
            cbuf[mc, 2] = circs_all[j, 2]
            mc += 1
    return ms, mc


@njit(cache=True, nogil=True, inline="always")
def _cull_vertices(cx, cy, lim, verts_all, vbuf):
    """Indices of the vertices within ``lim`` of ``(cx, cy)`` (in map order) into ``vbuf`` (V,); the count."""
    mv = 0
    for j in range(verts_all.shape[0]):
        qx = verts_all[j, 0] - cx
        qy = verts_all[j, 1] - cy
        if max(abs(qx), abs(qy)) > lim + _SLACK:
            continue
        if math.hypot(qx, qy) <= lim:
            vbuf[mv] = j
            mv += 1
    return mv


@njit(cache=True, nogil=True, inline="always")
def _wedge_edges(ox, oy, axx, axy, cw, sw, edges, wbuf):
    """The edges a ray from ``(ox, oy)`` within the wedge ``axis +- a`` can hit, in order, into ``wbuf``; the count.

    ``(axx, axy)`` is the unit axis, ``cw, sw`` the cosine and sine of the wedge's half-angle ``a < pi / 2``. An
    edge is left out when both its ends lie beyond one of the wedge's boundary lines or behind the origin (by more
    than :data:`_SLACK`): then no ray of the wedge meets it, whatever the rounding.
    """
    lx = axx * cw - axy * sw  # the left boundary (axis turned by +a)
    ly = axy * cw + axx * sw
    rx = axx * cw + axy * sw  # the right boundary (axis turned by -a)
    ry = axy * cw - axx * sw
    mw = 0
    for m in range(edges.shape[0]):
        px = edges[m, 0] - ox
        py = edges[m, 1] - oy
        qx = px + edges[m, 2]
        qy = py + edges[m, 3]
        if lx * py - ly * px > _SLACK and lx * qy - ly * qx > _SLACK:
            continue
        if rx * py - ry * px < -_SLACK and rx * qy - ry * qx < -_SLACK:
            continue
        if axx * px + axy * py < -_SLACK and axx * qx + axy * qy < -_SLACK:
            continue
        wbuf[mw, 0] = edges[m, 0]
        wbuf[mw, 1] = edges[m, 1]
        wbuf[mw, 2] = edges[m, 2]
        wbuf[mw, 3] = edges[m, 3]
        mw += 1
    return mw


@njit(cache=True, nogil=True, inline="always")
def _outside_wedge(qx, qy, axx, axy, cw, sw):
    """Whether the point ``(qx, qy)`` (relative to the origin) lies outside the wedge ``axis +- a`` by > _SLACK."""
    if axx * qx + axy * qy < -_SLACK:
        return True
    if (axx * cw - axy * sw) * qy - (axy * cw + axx * sw) * qx > _SLACK:
        return True
    return (axx * cw + axy * sw) * qy - (axy * cw - axx * sw) * qx < -_SLACK


@njit(cache=True, nogil=True, inline="always")
def _half_angle(offsets, cone):
    """The wedge half-angle of a transducer casting rays at ``offsets`` within a cone of half-angle ``cone`` (rad),
    and whether it is narrow enough (< 80 deg) to cull by."""
    a = cone
    for j in range(offsets.shape[0]):
        a = max(a, abs(offsets[j]))
    a += _WEDGE_SLACK
    return math.cos(a), math.sin(a), a < 1.4


@njit(cache=True, nogil=True, inline="always")
def _sonar_one(i, poses, tr_pose, offsets, segs_all, circs_all, range_max, cos_valid, multipath, out, ebuf, cbuf, wbuf):
    F = tr_pose.shape[0]
    nr = offsets.shape[0]
    if F == 0:
        return
    cx, cy, lim = _cull_disc(i, poses, tr_pose, range_max)
    ms, mc = _cull_surfaces(cx, cy, lim, segs_all, circs_all, ebuf, cbuf)
    segs = ebuf[:ms]
    circs = cbuf[:mc]
    cw, sw, narrow = _half_angle(offsets, 0.0)
    for f in range(F):
        x = poses[i, f, 0]
        y = poses[i, f, 1]
        th = poses[i, f, 2]
        c = math.cos(th)
        s = math.sin(th)
        ox = x + c * tr_pose[f, 0] - s * tr_pose[f, 1]
        oy = y + s * tr_pose[f, 0] + c * tr_pose[f, 1]
        ax = th + tr_pose[f, 2]
        axx = math.cos(ax)
        axy = math.sin(ax)
        wsegs = wbuf[:_wedge_edges(ox, oy, axx, axy, cw, sw, segs, wbuf)] if narrow else segs
        best = math.inf
        for j in range(nr):
            a = ax + offsets[j]
            dx = math.cos(a)
            dy = math.sin(a)
            t, nx, ny, kind, _ = _ray_hit(ox, oy, dx, dy, range_max, wsegs, circs)
            # specular limit: the surface normal must lie within validity_angle of the axis
            if kind >= 0 and t < best and -(nx * axx + ny * axy) >= cos_valid:
                best = t
        if best == math.inf and multipath:
            best = _bounce(ox, oy, axx, axy, range_max, wsegs, segs, circs, cos_valid)
        out[i, f] = best


@njit(cache=True, nogil=True, inline="always")
def _vertex_kind(vx, vy, ox, oy, vang, vcnt, j):
    """What vertex ``j`` is to a viewer at ``(ox, oy)``: 1 concave corner, 2 convex edge, 0 flat joint.

    ``vang[j, :vcnt[j]]`` are the directions (rad, sorted ascending in [0, 2 pi)) of the surfaces
    leaving the vertex; the viewer lies in one of the sectors between consecutive directions, and the
    vertex is a concave corner to it when that sector is narrower than pi, an edge when wider.
    """
    n = vcnt[j]
    a = math.atan2(oy - vy, ox - vx)
    if a < 0.0:
        a += 2.0 * math.pi
    width = 2.0 * math.pi
    if n > 1:
        k = n - 1  # the sector from the last direction round to the first, unless a is inside another
        for q in range(n - 1):
            if vang[j, q] <= a < vang[j, q + 1]:
                k = q
        width = vang[j, (k + 1) % n] - vang[j, k]
        if width <= 0.0:
            width += 2.0 * math.pi
    if width < math.pi - 1e-6:
        return 1
    if width > math.pi + 1e-6:
        return 2
    return 0


@njit(cache=True, nogil=True, inline="always")
def _planes(ox, oy, ax, offsets, range_max, cos_ray, wsegs, circs):
    """Nearest plane echo of the cone's rays (each ray against its own incidence), or inf."""
    best = math.inf
    for j in range(offsets.shape[0]):
        dx = math.cos(ax + offsets[j])
        dy = math.sin(ax + offsets[j])
        t, nx, ny, kind, _ = _ray_hit(ox, oy, dx, dy, range_max, wsegs, circs)
        if kind == 0 and t < best and -(nx * dx + ny * dy) >= cos_ray:
            best = t
    return best


@njit(cache=True, nogil=True, inline="always")
def _cylinders(ox, oy, axx, axy, best, range_max, cos_cyl, segs, circs):
    """``best`` lowered to the nearest cylinder's specular point in sight whose direction is accepted."""
    for k in range(circs.shape[0]):
        qx = circs[k, 0] - ox
        qy = circs[k, 1] - oy
        dc = math.hypot(qx, qy)
        r = dc - circs[k, 2]
        if r <= 0.0 or r >= best or r > range_max or (qx * axx + qy * axy) < cos_cyl * dc:
            continue
        t, _, _, _, _ = _ray_hit(ox, oy, qx / dc, qy / dc, range_max, segs, circs)
        if t >= r - 1e-6 * max(1.0, r):
            best = r
    return best


@njit(cache=True, nogil=True, inline="always")
def _vertices(ox, oy, axx, axy, cw, sw, narrow, best, prm, u, vidx, verts, vang, vcnt, wsegs, circs):
    """``best`` lowered to the nearest vertex echo in the cone: concave corners retro-reflect, convex edges diffract
    (weaker, nearer: seen when the ping's uniform ``u`` is below their detection probability). ``narrow``: the
    wedge ``cw, sw`` (:func:`_half_angle`) pre-tests the vertices; ``vidx`` the indices of those in reach."""
    range_max = prm[0]
    cos_cone = prm[3]
    edge_range = prm[5]
    edge_full = prm[6]
    edge_p = prm[7]
    for q in range(vidx.shape[0]):
        j = vidx[q]
        qx = verts[j, 0] - ox
        qy = verts[j, 1] - oy
        if narrow and _outside_wedge(qx, qy, axx, axy, cw, sw):
            continue  # the exact cone test below would reject it too
        r = math.hypot(qx, qy)
        if r < 1e-9 or r >= best or r > range_max or (qx * axx + qy * axy) < cos_cone * r:
            continue
        kind = _vertex_kind(verts[j, 0], verts[j, 1], ox, oy, vang, vcnt, j)
        if kind == 0:
            continue
        if kind == 2:
            p = edge_p if r <= edge_full else edge_p * max(0.0, (edge_range - r) / (edge_range - edge_full))
            if not u < p:
                continue
        t, _, _, _, _ = _ray_hit(ox, oy, qx / r, qy / r, range_max, wsegs, circs)
        if t >= r - 1e-6 * max(1.0, r):
            best = r
    return best


@njit(cache=True, nogil=True, inline="always")
def _sonar_phys_one(i, poses, tr_pose, offsets, segs_all, circs_all, verts_all, vang_all, vcnt_all, prm, multipath,
                    u_edge, out, bufs):
    """One robot's transducers in the physical model (see :mod:`.sonar`); ``prm`` as in :func:`sonar_ranges_phys`,
    ``bufs`` the scratch buffers of :func:`_phys_buffers`."""
    F = tr_pose.shape[0]
    if F == 0:
        return
    ebuf, cbuf, wbuf, vbuf = bufs
    range_max = prm[0]
    cx, cy, lim = _cull_disc(i, poses, tr_pose, range_max)
    ms, mc = _cull_surfaces(cx, cy, lim, segs_all, circs_all, ebuf, cbuf)
    vidx = vbuf[:_cull_vertices(cx, cy, lim, verts_all, vbuf)]
    segs = ebuf[:ms]
    circs = cbuf[:mc]
    cw, sw, narrow = _half_angle(offsets, math.acos(min(1.0, max(-1.0, prm[3]))))
    for f in range(F):
        c = math.cos(poses[i, f, 2])
        s = math.sin(poses[i, f, 2])
        ox = poses[i, f, 0] + c * tr_pose[f, 0] - s * tr_pose[f, 1]
        oy = poses[i, f, 1] + s * tr_pose[f, 0] + c * tr_pose[f, 1]
        ax = poses[i, f, 2] + tr_pose[f, 2]
        axx = math.cos(ax)
        axy = math.sin(ax)
        # the plane rays and the vertices' lines of sight lie in the cone: only the edges in its wedge can meet them
        wsegs = wbuf[:_wedge_edges(ox, oy, axx, axy, cw, sw, segs, wbuf)] if narrow else segs
        best = _planes(ox, oy, ax, offsets, range_max, prm[1], wsegs, circs)
        # cylinders are accepted wider than the cone (cos_cylinder): their lines of sight against every edge
        best = _cylinders(ox, oy, axx, axy, best, range_max, prm[4], segs, circs)
        best = _vertices(ox, oy, axx, axy, cw, sw, narrow, best, prm, u_edge[i, f], vidx, verts_all, vang_all, vcnt_all,
                         wsegs, circs)
        if best == math.inf and multipath:
            best = _bounce(ox, oy, axx, axy, range_max, wsegs, segs, circs, prm[2])
        out[i, f] = best


@njit(cache=True, nogil=True, inline="always")
def _bounce(ox, oy, axx, axy, range_max, wsegs, segs, circs, cos_valid):
    """Length of the axis ray's single specular bounce path back from a second surface, or inf (the axis ray against
    the edges of its wedge ``wsegs``, the mirrored ray against all ``segs`` within reach)."""
    t1, nx, ny, kind, _ = _ray_hit(ox, oy, axx, axy, range_max, wsegs, circs)
    if kind < 0:
        return math.inf
    dot = axx * nx + axy * ny
    rx = axx - 2.0 * dot * nx
    ry = axy - 2.0 * dot * ny
    hx = ox + t1 * axx + 1e-6 * rx
    hy = oy + t1 * axy + 1e-6 * ry
    t2, mx, my, kind2, _ = _ray_hit(hx, hy, rx, ry, range_max - t1, segs, circs)
    if kind2 >= 0 and -(mx * rx + my * ry) >= cos_valid:
        return t1 + t2
    return math.inf


@njit(cache=True, nogil=True, inline="always")
def _phys_buffers(segs, circs, verts):
    """Scratch buffers of :func:`_sonar_phys_one` for a map or stacked layouts (edges, circles, wedge edges, vertex
    indices; sized by the largest layout), allocated once per batch (serial) or per chunk of robots (multi-threaded)."""
    m = segs.shape[-2]
    return np.empty((m, 4)), np.empty((circs.shape[-2], 3)), np.empty((m, 4)), np.empty(verts.shape[-2], dtype=np.int64)


@njit(cache=True, nogil=True)
def _sonar_phys_serial(poses, tr_pose, offsets, segs, circs, verts, vang, vcnt, prm, multipath, u_edge):
    out = np.empty((poses.shape[0], tr_pose.shape[0]))
    bufs = _phys_buffers(segs, circs, verts)
    for i in range(poses.shape[0]):
        _sonar_phys_one(i, poses, tr_pose, offsets, segs, circs, verts, vang, vcnt, prm, multipath, u_edge, out, bufs)
    return out


@njit(cache=True, nogil=True, parallel=True)
def _sonar_phys_parallel(poses, tr_pose, offsets, segs, circs, verts, vang, vcnt, prm, multipath, u_edge):
    n = poses.shape[0]
    out = np.empty((n, tr_pose.shape[0]))
    nch = min(n, _CHUNKS)
    for c in prange(nch):
        bufs = _phys_buffers(segs, circs, verts)
        for i in range(c * n // nch, (c + 1) * n // nch):
            _sonar_phys_one(i, poses, tr_pose, offsets, segs, circs, verts, vang, vcnt, prm, multipath, u_edge, out,
                            bufs)
    return out


@njit(cache=True, nogil=True)
def _sonar_phys_stacked_serial(poses, tr_pose, offsets, segs, circs, verts, vang, vcnt, prm, multipath, u_edge, lay):
    out = np.empty((poses.shape[0], tr_pose.shape[0]))
    bufs = _phys_buffers(segs, circs, verts)
    for i in range(poses.shape[0]):
        j = lay[i]
        _sonar_phys_one(i, poses, tr_pose, offsets, segs[j], circs[j], verts[j], vang[j], vcnt[j], prm, multipath,
                        u_edge, out, bufs)
    return out


@njit(cache=True, nogil=True, parallel=True)
def _sonar_phys_stacked_parallel(poses, tr_pose, offsets, segs, circs, verts, vang, vcnt, prm, multipath, u_edge, lay):
    n = poses.shape[0]
    out = np.empty((n, tr_pose.shape[0]))
    nch = min(n, _CHUNKS)
    for c in prange(nch):
        bufs = _phys_buffers(segs, circs, verts)
        for i in range(c * n // nch, (c + 1) * n // nch):
            j = lay[i]
            _sonar_phys_one(i, poses, tr_pose, offsets, segs[j], circs[j], verts[j], vang[j], vcnt[j], prm, multipath,
                            u_edge, out, bufs)
    return out


def sonar_ranges_phys(poses, tr_pose, offsets, segs, circs, verts, vang, vcnt, prm, multipath, u_edge, lay=None):
    """Echo range of each (robot, transducer) pair in the physical model (:mod:`.sonar`).

    Parameters
    ----------
    poses : (N, F, 3) robot poses (x, y, theta) at which transducer f fires.
    tr_pose : (F, 3) transducer poses in the robot frame.
    offsets : (n_rays,) ray angles relative to the transducer axis (beam cone samples).
    verts : (V, 2) map vertices; ``vang`` (V, D) the sorted directions (rad, [0, 2 pi)) of the surfaces
        leaving each, ``vcnt`` (V,) how many of them are used.
    prm : (8,) ``range_max, cos_ray, cos_valid, cos_cone, cos_cylinder, edge_range, edge_full, edge_p``:
        a ray echoes from a plane when its own incidence has cosine >= cos_ray; the multipath bounce
        needs cos_valid at the second surface; a vertex echoes when inside the cone (cos_cone = cos of half
        the beam width); a cylinder when its specular point's direction has cosine >= cos_cylinder; an edge
        at range r is detected with probability edge_p up to edge_full, falling linearly to 0 at edge_range.
    multipath : when nothing echoes, follow the axis ray's specular bounce once.
    u_edge : (N, F) uniforms in [0, 1): the ping's detection draw (edge seen when u < p(r)).
    lay : (N,) int64, optional
        Each robot's layout when ``segs``, ``circs``, ``verts``, ``vang``, ``vcnt`` are stacked layouts (a leading
        axis L; see the module docstring).

    Returns
    -------
    out : (N, F) range; ``inf`` for no echo within range_max.

    Notes
    -----
    Per robot the surfaces within reach of the period are culled once (:func:`_cull_disc`), per transducer the edges
    outside its cone's wedge (:func:`_wedge_edges`); both pre-tests reject only what the exact tests reject, so the
    ranges are those of casting every ray against the whole map (``tests/sim/test_kernels.py`` checks it bit for bit
    against that reference).
    """
    if lay is not None:
        g = _sonar_phys_stacked_parallel if parallel_for(poses.shape[0]) else _sonar_phys_stacked_serial
        return g(poses, tr_pose, offsets, segs, circs, verts, vang, vcnt, prm, multipath, u_edge, lay)
    f = _sonar_phys_parallel if parallel_for(poses.shape[0]) else _sonar_phys_serial
    return f(poses, tr_pose, offsets, segs, circs, verts, vang, vcnt, prm, multipath, u_edge)


@njit(cache=True, nogil=True)
def sonar_ranges_serial(poses, tr_pose, offsets, segs, circs, range_max, cos_valid, multipath):
    out = np.empty((poses.shape[0], tr_pose.shape[0]))
    ebuf, cbuf, wbuf = np.empty((segs.shape[0], 4)), np.empty((circs.shape[0], 3)), np.empty((segs.shape[0], 4))
    for i in range(poses.shape[0]):
        _sonar_one(i, poses, tr_pose, offsets, segs, circs, range_max, cos_valid, multipath, out, ebuf, cbuf, wbuf)
    return out


@njit(cache=True, nogil=True, parallel=True)
def sonar_ranges_parallel(poses, tr_pose, offsets, segs, circs, range_max, cos_valid, multipath):
    n = poses.shape[0]
    out = np.empty((n, tr_pose.shape[0]))
    nch = min(n, _CHUNKS)
    for c in prange(nch):
        ebuf, cbuf, wbuf = np.empty((segs.shape[0], 4)), np.empty((circs.shape[0], 3)), np.empty((segs.shape[0], 4))
        for i in range(c * n // nch, (c + 1) * n // nch):
            _sonar_one(i, poses, tr_pose, offsets, segs, circs, range_max, cos_valid, multipath, out, ebuf, cbuf, wbuf)
    return out


@njit(cache=True, nogil=True)
def sonar_ranges_stacked_serial(poses, tr_pose, offsets, segs, circs, range_max, cos_valid, multipath, lay):
    out = np.empty((poses.shape[0], tr_pose.shape[0]))
    ebuf, cbuf, wbuf = np.empty((segs.shape[1], 4)), np.empty((circs.shape[1], 3)), np.empty((segs.shape[1], 4))
    for i in range(poses.shape[0]):
        j = lay[i]
        _sonar_one(i, poses, tr_pose, offsets, segs[j], circs[j], range_max, cos_valid, multipath, out, ebuf, cbuf,
                   wbuf)
    return out


@njit(cache=True, nogil=True, parallel=True)
def sonar_ranges_stacked_parallel(poses, tr_pose, offsets, segs, circs, range_max, cos_valid, multipath, lay):
    n = poses.shape[0]
    out = np.empty((n, tr_pose.shape[0]))
    nch = min(n, _CHUNKS)
    for c in prange(nch):
        ebuf, cbuf, wbuf = np.empty((segs.shape[1], 4)), np.empty((circs.shape[1], 3)), np.empty((segs.shape[1], 4))
        for i in range(c * n // nch, (c + 1) * n // nch):
            j = lay[i]
            _sonar_one(i, poses, tr_pose, offsets, segs[j], circs[j], range_max, cos_valid, multipath, out, ebuf, cbuf,
                       wbuf)
    return out


def sonar_ranges(poses, tr_pose, offsets, segs, circs, range_max, cos_valid, multipath, lay=None):
    """Echo range of each (robot, transducer) pair.

    Parameters
    ----------
    poses : (N, F, 3) robot poses (x, y, theta) at which transducer f fires.
    tr_pose : (F, 3) transducer poses in the robot frame.
    offsets : (n_rays,) ray angles relative to the transducer axis (beam cone samples).
    cos_valid : cosine of the validity angle; an echo needs cos(angle(axis, -normal)) >= cos_valid.
    multipath : when no ray echoes, follow the axis ray's specular bounce once.
    lay : (N,) int64, optional
        Each robot's layout when ``segs`` (L, M, 4) and ``circs`` (L, K, 3) are stacked layouts.

    Returns
    -------
    out : (N, F) range; ``inf`` for no echo within range_max.
    """
    if lay is not None:
        g = sonar_ranges_stacked_parallel if parallel_for(poses.shape[0]) else sonar_ranges_stacked_serial
        return g(poses, tr_pose, offsets, segs, circs, range_max, cos_valid, multipath, lay)
    f = sonar_ranges_parallel if parallel_for(poses.shape[0]) else sonar_ranges_serial
    return f(poses, tr_pose, offsets, segs, circs, range_max, cos_valid, multipath)


@njit(cache=True, nogil=True)
def _clearances_serial(points, segs, circs):
    out = np.empty(points.shape[0])
    for i in range(points.shape[0]):
        out[i] = point_clearance_nb(points[i, 0], points[i, 1], segs, circs)
    return out


@njit(cache=True, nogil=True, parallel=True)
def _clearances_parallel(points, segs, circs):
    out = np.empty(points.shape[0])
    for i in prange(points.shape[0]):
        out[i] = point_clearance_nb(points[i, 0], points[i, 1], segs, circs)
    return out


def clearances(points, segs, circs):
    """Distance of each point (P, 2) to the nearest surface."""
    f = _clearances_parallel if parallel_for(points.shape[0]) else _clearances_serial
    return f(points, segs, circs)


@njit(cache=True, nogil=True, inline="always")
def _near_surfaces(x, y, lim, segs, circs, sbuf, cbuf):
    """The segments and circles within ``lim`` of ``(x, y)`` (exact distances; a bounding-box gap beyond ``lim`` by
    more than :data:`_SLACK` skips the exact test), in map order, as views of ``sbuf`` (M, 4) and ``cbuf`` (K, 3)."""
    ms = 0
    for m in range(segs.shape[0]):
        if box_gap_nb(x, y, segs[m, 0], segs[m, 1], segs[m, 2], segs[m, 3]) > lim + _SLACK:
            continue
        if seg_point_dist_nb(x, y, segs[m, 0], segs[m, 1], segs[m, 2], segs[m, 3]) <= lim:
            for q in range(4):
                sbuf[ms, q] = segs[m, q]
            ms += 1
    mc = 0
    for k in range(circs.shape[0]):
        if math.hypot(x - circs[k, 0], y - circs[k, 1]) - circs[k, 2] <= lim:
            for q in range(3):
                cbuf[mc, q] = circs[k, q]
            mc += 1
    return sbuf[:ms], cbuf[:mc]


@njit(cache=True, nogil=True, inline="always")
def _plant_buffers(foot, segs, circs):
    """Scratch of :func:`_plant_one`: the placed footprint (V, 2) and the surfaces near a robot (sized by the largest
    layout), allocated once per batch (serial) or per chunk of robots (multi-threaded)."""
    return np.empty((foot.shape[0], 2)), np.empty((segs.shape[-2], 4)), np.empty((circs.shape[-2], 3))


@njit(cache=True, nogil=True, inline="always")
def _plant_one(i, state, cmd, active, gains_w, params, n_sub, fire_sub, segs, circs, foot, pose_fire, enc, clear_min, hit,
               bufs):
    F = fire_sub.shape[0]
    h = params[0]
    acc = params[1]
    alp = params[2]
    vmax = params[3]
    hb = params[4]
    tb = params[5]
    rad = params[6]
    guard = params[7]
    x = state[i, 0]
    y = state[i, 1]
    th = state[i, 2]
    ua = state[i, 3]
    wa = state[i, 4]
    el = 0.0
    er = 0.0
    hit[i] = False
    if not active[i]:
        for f in range(F):
            pose_fire[i, f, 0] = x
            pose_fire[i, f, 1] = y
            pose_fire[i, f, 2] = th
        enc[i, 0] = 0.0
        enc[i, 1] = 0.0
        clear_min[i] = math.inf
        return
    # Conservative advancement: a robot farther from every surface than any point of its footprint can
    # travel in this period cannot collide, so its sub-steps skip the distance computation. The speeds
    # move monotonically from the current set-points toward the command (rate limits), the wheel clip
    # only scales them down, so |u| + |omega| R over the period is bounded from the larger ends.
    su = max(abs(ua), abs(cmd[i, 0]))
    sw = max(abs(wa), abs(cmd[i, 1]))
    g_l = gains_w[i, 0]
    g_r = gains_w[i, 1]
    w_bound = (abs(g_r - g_l) * su + (abs(g_l) + abs(g_r)) * sw * hb) / tb
    travel = (max(abs(g_l), abs(g_r)) * su + w_bound * rad) * h * n_sub
    work, sbuf, cbuf = bufs
    d0 = footprint_clearance_nb(x, y, th, foot, rad, segs, circs, work)
    clear_min[i] = d0
    reach = 1.25 * travel + guard  # how far any point of the footprint may move in the period, m
    check = d0 <= reach
    if check:
        # the sub-steps' nearest surfaces (and the surface nearest the origin, which footprint_clearance_nb takes
        # first) lie within d0 + 2 reach + radius of this pose's origin: only those are searched, in map order, so
        # every sub-step's clearance is the same number the whole map gives
        segs, circs = _near_surfaces(x, y, d0 + 2.0 * reach + rad, segs, circs, sbuf, cbuf)
    for j in range(n_sub):
        for f in range(F):
            if fire_sub[f] == j:
                pose_fire[i, f, 0] = x
                pose_fire[i, f, 1] = y
                pose_fire[i, f, 2] = th
        if not active[i]:
            continue
        du = cmd[i, 0] - ua
        if du > acc * h:
            du = acc * h
        elif du < -acc * h:
            du = -acc * h
        ua += du
        dw = cmd[i, 1] - wa
        if dw > alp * h:
            dw = alp * h
        elif dw < -alp * h:
            dw = -alp * h
        wa += dw
        vl = ua - wa * hb
        vr = ua + wa * hb
        pk = max(abs(vl), abs(vr))
        if pk > vmax:
            vl *= vmax / pk
            vr *= vmax / pk
        el += vl * h
        er += vr * h
        gl = vl * gains_w[i, 0]
        gr = vr * gains_w[i, 1]
        u = 0.5 * (gl + gr)
        w = (gr - gl) / tb
        dth = w * h
        half = 0.5 * dth
        sc = 1.0 if abs(half) < 1e-9 else math.sin(half) / half
        nx = x + u * h * math.cos(th + half) * sc
        ny = y + u * h * math.sin(th + half) * sc
        nth = th + dth
        if check:
            d = footprint_clearance_nb(nx, ny, nth, foot, rad, segs, circs, work)
            if d <= 0.0:
                hit[i] = True
                active[i] = False
                ua = 0.0
                wa = 0.0
                continue
            clear_min[i] = min(clear_min[i], d)
        x = nx
        y = ny
        th = nth
    state[i, 0] = x
    state[i, 1] = y
    state[i, 2] = th
    state[i, 3] = ua
    state[i, 4] = wa
    enc[i, 0] = el
    enc[i, 1] = er


@njit(cache=True, nogil=True)
def _plant_serial(state, cmd, active, gains_w, params, n_sub, fire_sub, segs, circs, foot, pose_fire, enc, clear_min, hit):
    bufs = _plant_buffers(foot, segs, circs)
    for i in range(state.shape[0]):
        _plant_one(i, state, cmd, active, gains_w, params, n_sub, fire_sub, segs, circs, foot, pose_fire, enc, clear_min, hit,
                   bufs)


@njit(cache=True, nogil=True, parallel=True)
def _plant_parallel(state, cmd, active, gains_w, params, n_sub, fire_sub, segs, circs, foot, pose_fire, enc, clear_min, hit):
    n = state.shape[0]
    nch = min(n, _CHUNKS)
    for c in prange(nch):
        bufs = _plant_buffers(foot, segs, circs)
        for i in range(c * n // nch, (c + 1) * n // nch):
            _plant_one(i, state, cmd, active, gains_w, params, n_sub, fire_sub, segs, circs, foot, pose_fire, enc,
                       clear_min, hit, bufs)


@njit(cache=True, nogil=True)
def _plant_stacked_serial(state, cmd, active, gains_w, params, n_sub, fire_sub, segs, circs, foot, pose_fire, enc,
                          clear_min, hit, lay):
    bufs = _plant_buffers(foot, segs, circs)
    for i in range(state.shape[0]):
        _plant_one(i, state, cmd, active, gains_w, params, n_sub, fire_sub, segs[lay[i]], circs[lay[i]], foot, pose_fire,
                   enc, clear_min, hit, bufs)


@njit(cache=True, nogil=True, parallel=True)
def _plant_stacked_parallel(state, cmd, active, gains_w, params, n_sub, fire_sub, segs, circs, foot, pose_fire, enc,
                            clear_min, hit, lay):
    n = state.shape[0]
    nch = min(n, _CHUNKS)
    for c in prange(nch):
        bufs = _plant_buffers(foot, segs, circs)
        for i in range(c * n // nch, (c + 1) * n // nch):
            _plant_one(i, state, cmd, active, gains_w, params, n_sub, fire_sub, segs[lay[i]], circs[lay[i]], foot,
                       pose_fire, enc, clear_min, hit, bufs)


def plant_period(state, cmd, active, gains_w, params, n_sub, fire_sub, segs, circs, foot, pose_fire, enc, clear_min, hit,
                 n_active=None, lay=None):
    """Integrate ``N`` robots over one control period in ``n_sub`` sub-steps.

    Parameters (all modified in place unless stated)
    -----------------------------------------------
    state : (N, 5) ``x, y, theta, u_act, w_act``: pose and the firmware's current speed set-points.
    cmd : (N, 2) commanded ``(u, omega)`` (held over the period, zero-order hold).
    active : (N,) bool; inactive robots do not move. Cleared on collision.
    gains_w : (N, 2) true ground travel per unit of nominal wheel travel, left/right
        (wheel-radius error, per-period noise and slip folded in).
    params : (8,) ``h, accel_max, alpha_max, v_wheel_max, half_track, true_track, radius, guard``
        (``radius``: the footprint's circumscribed radius, m; ``guard``: a margin, m, added to the
        bound on the footprint's travel in the period below which sub-steps are checked).
    foot : (V, 2) the footprint polygon in the robot frame (m); collisions and clearances are the polygon's
        (:func:`.geometry.footprint_clearance_nb`): a hit when its distance to a surface is ``<= 0``.
    fire_sub : (F,) sub-step index at which each transducer event fires (pose recorded before the sub-step).
    pose_fire : (N, F, 3) out: poses at the firing sub-steps.
    enc : (N, 2) out: wheel rotation over the period times the nominal radius (what ideal encoders count), m.
    clear_min : (N,) out: the smallest footprint clearance seen in the period (at the period's start pose
        only while no surface is within reach; inf for an inactive robot).
    hit : (N,) out: True where the robot collided in this period (it stops at its last free pose).
    n_active : int, optional
        Number of active robots (chooses the multi-threaded kernel from PARALLEL_MIN up).
    lay : (N,) int64, optional
        Each robot's layout when ``segs`` (L, M, 4) and ``circs`` (L, K, 3) are stacked layouts.
    """
    n = state.shape[0] if n_active is None else n_active
    if lay is not None:
        g = _plant_stacked_parallel if parallel_for(n) else _plant_stacked_serial
        g(state, cmd, active, gains_w, params, n_sub, fire_sub, segs, circs, foot, pose_fire, enc, clear_min, hit, lay)
        return
    f = _plant_parallel if parallel_for(n) else _plant_serial
    f(state, cmd, active, gains_w, params, n_sub, fire_sub, segs, circs, foot, pose_fire, enc, clear_min, hit)


@njit(cache=True, nogil=True)
def sonar_readings(true, normal, uniform, noise_rel, range_min, range_max, dropout):
    """Readings (N, F) from echo ranges ``true`` (N, F; inf: no echo) with standard normals and uniforms of that shape.

    A reading is ``true * (1 + noise_rel * normal)`` clipped to ``[range_min, range_max]``, ``range_max`` without an
    echo, and ``range_max`` when ``uniform < dropout`` (pass ``noise_rel = 0`` / ``dropout = 0`` to switch either
    off): :meth:`.sonar.SonarModel.readings` in one pass, the same operations in the same order.
    """
    out = np.empty(true.shape)
    for i in range(true.shape[0]):
        for f in range(true.shape[1]):
            t = true[i, f]
            r = range_max
            if math.isfinite(t):
                if noise_rel > 0.0:
                    t = t * (1.0 + noise_rel * normal[i, f])
                r = min(max(t, range_min), range_max)
            if dropout > 0.0 and uniform[i, f] < dropout:
                r = range_max
            out[i, f] = r
    return out


@njit(cache=True, nogil=True)
def ground_factors(radius_factor, wheel_noise, slip_prob, slip_max, normal, uniform, enabled):
    """True ground travel per nominal wheel travel (N, 2), left/right (:meth:`.odometry.Odometry.ground_factors`).

    ``normal[:, 0:2]`` are the wheels' standard normals, ``uniform[:, 0:2]`` their slip draws and ``uniform[:, 2:4]``
    the slipped fractions (of ``slip_max``); a factor is ``radius_factor * (1 + wheel_noise * normal)``, times
    ``1 - slip_max * u`` in a slipping period.
    """
    n = normal.shape[0]
    g = np.empty((n, 2))
    for i in range(n):
        for j in range(2):
            v = radius_factor[j]
            if enabled:
                v = v * (1.0 + wheel_noise * normal[i, j])
                if uniform[i, j] < slip_prob:
                    v = v * (1.0 - slip_max * uniform[i, 2 + j])
            g[i, j] = v
    return g


@njit(cache=True, nogil=True)
def encoder_counts(count, ticks, travel, tick, scale):
    """Advance the cumulative nominal travel ``count`` (N, 2, m) and encoder ``ticks`` (N, 2, int64) by ``travel``
    (N, 2, m) in place; returns the reported speeds ``(new ticks - old ticks) * scale`` (N, 2)."""
    out = np.empty(travel.shape)
    for i in range(travel.shape[0]):
        for j in range(travel.shape[1]):
            count[i, j] += travel[i, j]
            k = np.int64(math.floor(count[i, j] / tick))
            out[i, j] = (k - ticks[i, j]) * scale
            ticks[i, j] = k
    return out


@njit(cache=True, nogil=True, inline="always")
def _piece_dist(px, py, a, d, length, j):
    """Distance of ``(px, py)`` to piece ``j`` of a polyline, its signed cross distance and along coordinate (m).

    ``along`` is accumulated as ``numpy.einsum("ij,ij->i", ...)`` does (from zero), the rest as
    :meth:`.world.ReferenceTracker._dist` writes it."""
    wx = px - a[j, 0]
    wy = py - a[j, 1]
    acc = 0.0
    acc += wx * d[j, 0]
    acc += wy * d[j, 1]
    along = 0.0 + acc
    cross = d[j, 0] * wy - d[j, 1] * wx
    clamped = min(max(along, 0.0), length[j])
    return math.hypot(along - clamped, cross), cross, along


@njit(cache=True, nogil=True)
def track_reference(poses, a, d, length, heading, cum, idx, progress):
    """:meth:`.world.ReferenceTracker.update` in one pass: advance each robot's piece ``idx`` (N,) in place while the
    next piece is at least as near, write ``progress`` (N,) and return ``(x_tilde, phi)`` (N, 2).

    ``poses`` (N, >= 3); the polyline's pieces start at ``a`` (P, 2) with unit directions ``d`` (P, 2), lengths
    ``length`` (P,), headings ``heading`` (P,) and arc length ``cum`` (P + 1,) at their starts. ``phi`` is wrapped to
    ``(-pi, pi]`` with the floored remainder, as :func:`.world.wrap_angle`.
    """
    n = poses.shape[0]
    last = length.shape[0] - 1
    out = np.empty((n, 2))
    for i in range(n):
        px = poses[i, 0]
        py = poses[i, 1]
        j = idx[i]
        for _ in range(last):
            if j >= last:
                break
            d_cur, _, _ = _piece_dist(px, py, a, d, length, j)
            d_nxt, _, _ = _piece_dist(px, py, a, d, length, j + 1)
            if not d_nxt <= d_cur:
                break
            j += 1
        idx[i] = j
        _, cross, along = _piece_dist(px, py, a, d, length, j)
        progress[i] = cum[j] + along
        w = (poses[i, 2] - heading[j] + math.pi) % (2.0 * math.pi) - math.pi
        out[i, 0] = cross
        out[i, 1] = math.pi if w == -math.pi else w
    return out


@njit(cache=True, nogil=True)
def within(poses, x, y, radius, mask):
    """Which robots of ``mask`` (N,) have their position ``poses[:, :2]`` (N, >= 2) within ``radius`` of ``(x, y)``
    (m): ``hypot(px - x, py - y) <= radius``, as ``numpy.hypot`` computes it (N,) bool."""
    out = np.zeros(poses.shape[0], dtype=np.bool_)
    for i in range(poses.shape[0]):
        out[i] = mask[i] and math.hypot(poses[i, 0] - x, poses[i, 1] - y) <= radius
    return out
