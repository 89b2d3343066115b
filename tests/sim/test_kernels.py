"""The simulator's compiled kernels (sim/_kernels.py) equal their plainest form bit for bit.

The kernels cull what cannot echo or collide (a disc per robot and period, bounding boxes, each transducer's wedge)
and reuse scratch buffers across robots; none of it may change a result bit. The references below cast every ray
against the whole map and measure every surface, as the kernels did before the culling (issue 12); they are
compared with ``tobytes()`` equality on random maps, serial and multi-threaded.
"""

import math

import numpy as np
import pytest
from corridornav.sim import SonarModel, SonarOptions
from corridornav.sim import _kernels as K
from corridornav.sim.geometry import _place_nb, _poly_circ_dist, _poly_seg_dist, map_vertices
from numba import njit


@njit(cache=True)
def _ray_hit_ref(ox, oy, dx, dy, tmax, segs, circs):
    """Nearest hit of one ray against every segment (raw ``x1, y1, x2, y2``) and circle: (t, nx, ny, kind)."""
    best, bnx, bny, kind = math.inf, 0.0, 0.0, -1
    for m in range(segs.shape[0]):
        x1, y1 = segs[m, 0], segs[m, 1]
        ex, ey = segs[m, 2] - x1, segs[m, 3] - y1
        den = dx * ey - dy * ex
        if abs(den) < 1e-12:
            continue
        wx, wy = x1 - ox, y1 - oy
        t = (wx * ey - wy * ex) / den
        if t <= 1e-9 or t >= best or t > tmax:
            continue
        s = (wx * dy - wy * dx) / den
        if s < 0.0 or s > 1.0:
            continue
        best = t
        L = math.sqrt(ex * ex + ey * ey)
        nx, ny = -ey / L, ex / L
        if nx * dx + ny * dy > 0.0:
            nx, ny = -nx, -ny
        bnx, bny, kind = nx, ny, 0
    for k in range(circs.shape[0]):
        cx, cy, r = circs[k, 0] - ox, circs[k, 1] - oy, circs[k, 2]
        b = cx * dx + cy * dy
        disc = b * b - (cx * cx + cy * cy - r * r)
        if disc < 0.0:
            continue
        sq = math.sqrt(disc)
        t = b - sq
        if t <= 1e-9:
            t = b + sq
            if t <= 1e-9:
                continue
        if t >= best or t > tmax:
            continue
        best = t
        nx, ny = (ox + t * dx - circs[k, 0]) / r, (oy + t * dy - circs[k, 1]) / r
        if nx * dx + ny * dy > 0.0:
            nx, ny = -nx, -ny
        bnx, bny, kind = nx, ny, 1
    return best, bnx, bny, kind


@njit(cache=True)
def _bounce_ref(ox, oy, axx, axy, range_max, segs, circs, cos_valid):
    t1, nx, ny, kind = _ray_hit_ref(ox, oy, axx, axy, range_max, segs, circs)
    if kind < 0:
        return math.inf
    dot = axx * nx + axy * ny
    rx, ry = axx - 2.0 * dot * nx, axy - 2.0 * dot * ny
    t2, mx, my, kind2 = _ray_hit_ref(ox + t1 * axx + 1e-6 * rx, oy + t1 * axy + 1e-6 * ry, rx, ry, range_max - t1,
                                     segs, circs)
    if kind2 >= 0 and -(mx * rx + my * ry) >= cos_valid:
        return t1 + t2
    return math.inf


@njit(cache=True)
def _echo_ref(ox, oy, ax, offsets, segs, circs, verts, vang, vcnt, prm, multipath, u):
    """One transducer's echo in the physical model, every surface considered."""
    range_max, cos_ray, cos_valid, cos_cone, cos_cyl = prm[0], prm[1], prm[2], prm[3], prm[4]
    axx, axy = math.cos(ax), math.sin(ax)
    best = math.inf
    for j in range(offsets.shape[0]):
        dx, dy = math.cos(ax + offsets[j]), math.sin(ax + offsets[j])
        t, nx, ny, kind = _ray_hit_ref(ox, oy, dx, dy, range_max, segs, circs)
        if kind == 0 and t < best and -(nx * dx + ny * dy) >= cos_ray:
            best = t
    for k in range(circs.shape[0]):
        qx, qy = circs[k, 0] - ox, circs[k, 1] - oy
        dc = math.hypot(qx, qy)
        r = dc - circs[k, 2]
        if r <= 0.0 or r >= best or r > range_max or (qx * axx + qy * axy) < cos_cyl * dc:
            continue
        if _ray_hit_ref(ox, oy, qx / dc, qy / dc, range_max, segs, circs)[0] >= r - 1e-6 * max(1.0, r):
            best = r
    for j in range(verts.shape[0]):
        qx, qy = verts[j, 0] - ox, verts[j, 1] - oy
        r = math.hypot(qx, qy)
        if r < 1e-9 or r >= best or r > range_max or (qx * axx + qy * axy) < cos_cone * r:
            continue
        kind = K._vertex_kind(verts[j, 0], verts[j, 1], ox, oy, vang, vcnt, j)
        if kind == 0:
            continue
        if kind == 2:
            p = prm[7] if r <= prm[6] else prm[7] * max(0.0, (prm[5] - r) / (prm[5] - prm[6]))
            if not u < p:
                continue
        if _ray_hit_ref(ox, oy, qx / r, qy / r, range_max, segs, circs)[0] >= r - 1e-6 * max(1.0, r):
            best = r
    if best == math.inf and multipath:
        best = _bounce_ref(ox, oy, axx, axy, range_max, segs, circs, cos_valid)
    return best


@njit(cache=True)
def _legacy_ref(ox, oy, ax, offsets, segs, circs, range_max, cos_valid, multipath):
    axx, axy = math.cos(ax), math.sin(ax)
    best = math.inf
    for j in range(offsets.shape[0]):
        t, nx, ny, kind = _ray_hit_ref(ox, oy, math.cos(ax + offsets[j]), math.sin(ax + offsets[j]), range_max, segs,
                                       circs)
        if kind >= 0 and t < best and -(nx * axx + ny * axy) >= cos_valid:
            best = t
    if best == math.inf and multipath:
        best = _bounce_ref(ox, oy, axx, axy, range_max, segs, circs, cos_valid)
    return best


@njit(cache=True)
def _ranges_ref(poses, tr, offsets, segs, circs, verts, vang, vcnt, prm, multipath, u_edge, physical):
    out = np.empty((poses.shape[0], tr.shape[0]))
    for i in range(poses.shape[0]):
        for f in range(tr.shape[0]):
            c, s = math.cos(poses[i, f, 2]), math.sin(poses[i, f, 2])
            ox = poses[i, f, 0] + c * tr[f, 0] - s * tr[f, 1]
            oy = poses[i, f, 1] + s * tr[f, 0] + c * tr[f, 1]
            ax = poses[i, f, 2] + tr[f, 2]
            if physical:
                out[i, f] = _echo_ref(ox, oy, ax, offsets, segs, circs, verts, vang, vcnt, prm, multipath, u_edge[i, f])
            else:
                out[i, f] = _legacy_ref(ox, oy, ax, offsets, segs, circs, prm[0], prm[2], multipath)
    return out


@njit(cache=True)
def _clearance_ref(x, y, th, foot, segs, circs):
    """Footprint clearance from every surface's exact distance (no pruning)."""
    P = np.empty((foot.shape[0], 2))
    _place_nb(x, y, th, foot, P)
    best = math.inf
    for m in range(segs.shape[0]):
        best = min(best, _poly_seg_dist(P, segs[m, 0], segs[m, 1], segs[m, 2], segs[m, 3]))
    for k in range(circs.shape[0]):
        best = min(best, _poly_circ_dist(P, circs[k, 0], circs[k, 1], circs[k, 2]))
    return best


def _scene(seed, n, F, spread):
    """A random map (30 segments, 4 circles, wide apart) and ``n`` robots with ``F`` firings near each other."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-12, 12, (30, 2))
    ang = rng.uniform(-np.pi, np.pi, 30)
    ln = rng.uniform(0.3, 4.0, 30)
    segs = np.column_stack([a, a + ln[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])])
    segs[:6, 2:] = segs[6:12, :2]  # shared endpoints: corners and edges for the vertex echoes
    circs = np.column_stack([rng.uniform(-10, 10, (4, 2)), rng.uniform(0.1, 0.6, 4)])
    base = np.column_stack([rng.uniform(-10, 10, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    poses = base[:, None, :] + rng.normal(0.0, spread, (n, F, 3))
    return segs, circs, np.ascontiguousarray(poses), rng.random((n, F))


@pytest.mark.parametrize(("seed", "model", "multipath", "n_rays"), [
    (0, "physical", True, 5), (1, "physical", False, 5), (2, "physical", True, 1), (3, "legacy", True, 5),
    (4, "legacy", False, 3), (5, "physical", True, 9)])
def test_sonar_kernels_equal_the_unculled_cast_bit_for_bit(pioneer, seed, model, multipath, n_rays):
    F = 6
    segs, circs, poses, u = _scene(seed, 150, F, 0.05)
    sm = SonarModel(pioneer.sonar, SonarOptions(model=model, multipath=multipath, n_rays=n_rays), 0.1, 10)
    tr = np.ascontiguousarray(pioneer.sonar.poses[np.arange(F) * 3 % 16])
    verts, vang, vcnt = map_vertices(segs)
    prm = sm._prm
    ref = _ranges_ref(poses, tr, sm.offsets, segs, circs, verts, vang, vcnt, prm, multipath, u, model == "physical")
    assert np.isfinite(ref).sum() > 100 and np.isinf(ref).sum() > 20  # both echoes and silences are exercised
    if model == "physical":
        args = (poses, tr, sm.offsets, segs, circs, verts, vang, vcnt, prm, multipath, u)
        runs = [K._sonar_phys_serial(*args), K._sonar_phys_parallel(*args), K.sonar_ranges_phys(*args)]
    else:
        args = (poses, tr, sm.offsets, segs, circs, prm[0], sm.cos_valid, multipath)
        runs = [K.sonar_ranges_serial(*args), K.sonar_ranges_parallel(*args), K.sonar_ranges(*args)]
    for out in runs:
        assert out.tobytes() == ref.tobytes()
    # a period whose firing poses are far apart (a disc larger than range_max + reach + 0.2)
    segs, circs, poses, u = _scene(seed + 50, 70, F, 0.4)
    verts, vang, vcnt = map_vertices(segs)
    ref = _ranges_ref(poses, tr, sm.offsets, segs, circs, verts, vang, vcnt, prm, multipath, u, model == "physical")
    if model == "physical":
        out = K._sonar_phys_parallel(poses, tr, sm.offsets, segs, circs, verts, vang, vcnt, prm, multipath, u)
    else:
        out = K.sonar_ranges_parallel(poses, tr, sm.offsets, segs, circs, prm[0], sm.cos_valid, multipath)
    assert out.tobytes() == ref.tobytes()


@pytest.mark.parametrize("seed", range(3))
def test_footprint_clearance_pruning_equals_every_distance(pioneer, seed):
    segs, circs, poses, _ = _scene(seed, 400, 1, 0.0)
    foot = np.ascontiguousarray(pioneer.footprint, dtype=float)
    work = np.empty((foot.shape[0], 2))
    got = np.array([K.footprint_clearance_nb(p[0], p[1], p[2], foot, pioneer.footprint_radius, segs, circs, work)
                    for p in poses[:, 0]])
    ref = np.array([_clearance_ref(p[0], p[1], p[2], foot, segs, circs) for p in poses[:, 0]])
    assert got.tobytes() == ref.tobytes()
    near = poses[:, 0].copy()  # poses a few cm from a wall, where the pruning decides between close segments
    t = np.linspace(0.1, 0.9, len(near))
    pts = segs[np.arange(len(near)) % 30, :2] * (1 - t[:, None]) + segs[np.arange(len(near)) % 30, 2:] * t[:, None]
    near[:, :2] = pts + np.random.default_rng(seed).normal(0.0, 0.3, (len(near), 2))
    got = np.array([K.footprint_clearance_nb(p[0], p[1], p[2], foot, pioneer.footprint_radius, segs, circs, work)
                    for p in near])
    ref = np.array([_clearance_ref(p[0], p[1], p[2], foot, segs, circs) for p in near])
    assert (got <= 0).sum() > 10 and (got > 0).sum() > 100
    # the pruned minimum is the minimum over every surface (min is exact: the same element wins)
    assert got.tobytes() == ref.tobytes()



@pytest.mark.parametrize("seed", range(3))
def test_plant_searches_every_surface_a_sub_step_can_be_nearest(pioneer, seed):
    """The plant's sub-steps search only the surfaces within ``d0 + 2 reach + radius`` of the period's start pose
    (``_near_surfaces``): every pose the footprint can reach in the period (no point of it moving more than ``reach``)
    has the same clearance against those as against every surface, bit for bit."""
    segs, circs, poses, _ = _scene(seed, 300, 1, 0.0)
    foot = np.ascontiguousarray(pioneer.footprint, dtype=float)
    rad = pioneer.footprint_radius
    work = np.empty((foot.shape[0], 2))
    sbuf, cbuf = np.empty((segs.shape[0], 4)), np.empty((circs.shape[0], 3))
    rng = np.random.default_rng(seed)
    culled = checked = 0
    for p in poses[:, 0]:
        d0 = K.footprint_clearance_nb(p[0], p[1], p[2], foot, rad, segs, circs, work)
        reach = rng.uniform(0.02, 0.15)
        if not d0 <= reach:  # the plant searches only when a surface is within reach
            continue
        near_s, near_c = K._near_surfaces(p[0], p[1], d0 + 2.0 * reach + rad, segs, circs, sbuf, cbuf)
        culled += near_s.shape[0] < segs.shape[0]
        for _ in range(10):  # a translation and a turn that move no point of the footprint more than reach
            a = rng.uniform(0.0, 1.0)
            dth = (1 - a) * reach / rad * rng.uniform(-1.0, 1.0)
            step = a * reach * rng.uniform(0.0, 1.0)
            ang = rng.uniform(-math.pi, math.pi)
            q = (p[0] + step * math.cos(ang), p[1] + step * math.sin(ang), p[2] + dth)
            full = K.footprint_clearance_nb(*q, foot, rad, segs, circs, work)
            part = K.footprint_clearance_nb(*q, foot, rad, near_s.copy(), near_c.copy(), work)
            assert full == part
            checked += 1
    assert checked > 200 and culled > 10
