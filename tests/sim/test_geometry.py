"""sim/geometry.py against shapely (an independent implementation of the same distances)."""

import math

import numpy as np
import pytest
import shapely
from corridornav.sim.geometry import (
    footprint_clearances,
    footprint_surface_distances,
    place_footprint,
    point_in_polygon,
    point_segment_distance,
    segment_distances,
)
from shapely.geometry import LineString, Point, Polygon

RECT = np.array([[0.210, -0.2125], [0.210, 0.2125], [-0.301, 0.2125], [-0.301, -0.2125]])


def _shapely_clearance(pose, foot, segs, circs):
    poly = Polygon(place_footprint(pose, foot))
    best = math.inf
    for s in segs:
        best = min(best, poly.distance(LineString([(s[0], s[1]), (s[2], s[3])])))
    for c in circs:
        disk = Point(c[0], c[1]).buffer(c[2], quad_segs=1024)
        # distance to the disk, or minus the depth when overlapping (checked only for the sign below)
        best = min(best, poly.distance(disk) if not poly.intersects(disk) else -1.0)
    return best


@pytest.mark.parametrize("trial", range(3))
def test_footprint_clearance_matches_shapely(trial):
    rng = np.random.default_rng(40 + trial)
    segs = rng.uniform(-3, 3, (12, 4))
    circs = np.column_stack([rng.uniform(-3, 3, (4, 2)), rng.uniform(0.05, 0.4, 4)])
    foot = RECT if trial != 2 else np.array([[0.3, 0.0], [0.0, 0.2], [-0.2, 0.1], [-0.2, -0.15], [0.05, -0.2]])
    poses = np.column_stack([rng.uniform(-3, 3, (300, 2)), rng.uniform(-math.pi, math.pi, 300)])
    d = footprint_clearances(poses, foot, segs, circs)
    ref = np.array([_shapely_clearance(p, foot, segs, circs) for p in poses])
    free = ref > 0
    assert free.sum() > 50 and (~free).sum() > 20
    np.testing.assert_allclose(d[free], ref[free], atol=1e-6)  # circles: shapely's disk is a 4096-gon
    assert np.all(d[~free] <= 0.0)


def test_surface_distances_and_point_segment_against_shapely():
    rng = np.random.default_rng(7)
    segs = rng.uniform(-2, 2, (20, 4))
    circs = np.zeros((0, 3))
    pose = np.array([0.1, -0.2, 0.7])
    poly = Polygon(place_footprint(pose, RECT))
    ref = [poly.distance(LineString([(s[0], s[1]), (s[2], s[3])])) for s in segs]
    np.testing.assert_allclose(footprint_surface_distances(pose, RECT, segs, circs), ref, atol=1e-12)
    p = rng.uniform(-2, 2, 2)
    ref = [Point(p).distance(LineString([(s[0], s[1]), (s[2], s[3])])) for s in segs]
    np.testing.assert_allclose(segment_distances(p, segs), ref, atol=1e-12)
    np.testing.assert_allclose(point_segment_distance(np.array([1.0, 1.0]), np.array([0.0, 0.0]), np.array([0.0, 0.0])),
                               math.sqrt(2))


def test_segment_inside_footprint_and_circle_centre_inside():
    segs = np.array([[0.0, -0.05, 0.05, 0.05]])  # wholly inside the rectangle: crosses no edge
    assert footprint_clearances(np.zeros((1, 3)), RECT, segs, np.zeros((0, 3)))[0] == 0.0
    circs = np.array([[0.0, 0.0, 0.02]])
    assert footprint_clearances(np.zeros((1, 3)), RECT, np.zeros((0, 4)), circs)[0] < 0.0


def test_heading_matters():
    wall = np.array([[-5.0, 0.25, 5.0, 0.25]])
    none = np.zeros((0, 3))
    d0, d10 = footprint_clearances(np.array([[0, 0, 0.0], [0, 0, math.radians(10)]]), RECT, wall, none)
    assert d0 == pytest.approx(0.25 - 0.2125)
    # at +10 deg the front-left vertex (0.210, 0.2125) reaches highest
    assert d10 == pytest.approx(0.25 - (0.210 * math.sin(math.radians(10)) + 0.2125 * math.cos(math.radians(10))))


def test_point_in_polygon_against_shapely():
    rng = np.random.default_rng(2)
    poly = np.array([[0, 0], [2, 0], [2, 2], [1, 0.5], [0, 2]], dtype=float)
    sp = Polygon(poly)
    for x, y in rng.uniform(-0.5, 2.5, (300, 2)):
        assert point_in_polygon(x, y, poly) == sp.contains(Point(x, y))
    assert shapely.is_valid(sp)


def test_map_vertices_merges_endpoints_within_tol_and_keeps_the_first():
    """Endpoints within ``tol`` are one vertex (the first met), however often they recur; farther ones are two."""
    from corridornav.sim.geometry import map_vertices

    e = 4e-7  # within tol = 1e-6
    segs = np.array([[0.0, 0.0, 1.0, 0.0], [1.0 + e, e, 1.0, 1.0], [1.0, 1.0, 0.0, 1.0], [0.0, 1.0, 0.0, 0.0],
                     [1.0 + e, e, 2.0, 0.0]])
    v, _, c = map_vertices(segs)
    corner = [j for j in range(len(v)) if abs(v[j, 0] - 1.0) < 1e-5 and abs(v[j, 1]) < 1e-5]
    assert len(corner) == 1 and tuple(v[corner[0]]) == (1.0, 0.0)  # the first endpoint met stands for the others
    assert c[corner[0]] == 3  # west, north and east leave it
    far = np.array([[0.0, 0.0, 1.0, 0.0], [1.0 + 3e-6, 0.0, 1.0, 1.0]])
    assert len(map_vertices(far)[0]) == 4  # 3e-6 apart: two vertices


def _soups(rng, n):
    """Random segment maps with shared endpoints, endpoints within 1e-6 of each other, T joints and split walls."""
    out = []
    for _ in range(n):
        pts = rng.uniform(-3, 3, size=(rng.integers(3, 9), 2)).round(rng.integers(1, 4))
        segs = []
        for _ in range(rng.integers(3, 14)):
            i, j = rng.choice(len(pts), 2, replace=False)
            a, b = pts[i].copy(), pts[j].copy()
            kind = rng.integers(4)
            if kind == 1:  # an endpoint nudged within (or just beyond) the merge tolerance
                a = a + rng.choice([0.4e-6, -0.9e-6, 3e-6], size=2)
            elif kind == 2 and segs:  # a T: ending on another segment's interior
                x1, y1, x2, y2 = segs[rng.integers(len(segs))]
                s = rng.choice([0.25, 0.5])
                a = np.array([x1 + s * (x2 - x1), y1 + s * (y2 - y1)])
            elif kind == 3:  # a wall split in two collinear pieces
                mid = (a + b) / 2
                segs.append((*a, *mid))
                a = mid
            segs.append((*a, *b))
        out.append(np.array(segs, dtype=float))
    return out


def test_compiled_map_vertices_equal_the_reference():
    """The compiled tables equal the numpy reference bit for bit: the built-in scenarios, a campaign's obstacle
    layouts, random segment soups (shared, nudged and T endpoints, split walls), and fewer directions kept."""
    from pathlib import Path

    from corridornav.design import load_robot, load_task
    from corridornav.sim import world
    from corridornav.sim.geometry import map_vertices, map_vertices_reference
    from corridornav.verification.campaign import campaign_chunks, campaign_spec_for

    from corridornav import load_gains

    robot = load_robot("pioneer-2dx")
    spec = campaign_spec_for(load_task("paper-corridor"), robot, runs=60, seed=3)
    maps = [sc.segments for ch in campaign_chunks([load_gains("paper")], robot, spec) for sc in ch.layouts]
    maps += [world.load_scenario(p.stem).segments
             for p in sorted((Path(world.__file__).parent / "data" / "scenarios").glob("*.toml"))]
    maps += _soups(np.random.default_rng(7), 300)
    maps.append(np.zeros((0, 4)))
    for segs in maps:
        for max_dirs in (8, 2):
            ref = map_vertices_reference(segs, max_dirs=max_dirs)
            got = map_vertices(segs, max_dirs=max_dirs)
            for r, g in zip(ref, got, strict=True):
                assert r.dtype == g.dtype and r.shape == g.shape and np.array_equal(r, g, equal_nan=True)


def test_compiled_surface_distance_equals_the_numpy_broadcast():
    """``points_surface_distance`` (the campaign's layout checks) equals the numpy broadcast bit for bit: points
    over every built-in scenario's box, inside obstacles and on their edges included; a map with no surface gives inf."""
    from pathlib import Path

    from corridornav.sim import world
    from corridornav.sim.geometry import points_surface_distance
    from corridornav.verification.campaign import _surface_distance, _surface_distance_reference, _Surfaces

    rng = np.random.default_rng(11)
    for p in sorted((Path(world.__file__).parent / "data" / "scenarios").glob("*.toml")):
        sc = world.load_scenario(p.stem)
        x0, y0, x1, y1 = sc.bounds
        pts = np.column_stack([rng.uniform(x0, x1, 2000), rng.uniform(y0, y1, 2000)])
        if len(sc.circles):
            pts = np.vstack([pts, sc.circles[:, :2], sc.circles[:, :2] + [[0.0, 1.0]] * sc.circles[:, 2:3]])
        for poly in sc.polygons:
            pts = np.vstack([pts, poly, np.mean(poly, axis=0, keepdims=True)])
        got, ref = _surface_distance(sc, pts), _surface_distance_reference(sc, pts)
        assert got.dtype == ref.dtype and np.array_equal(got, ref), p.stem
    empty = _Surfaces(segments=np.zeros((0, 4)), circles=np.zeros((0, 3)), polygons=())
    assert np.all(np.isinf(points_surface_distance(np.zeros((3, 2)), empty.segments, empty.circles)))
