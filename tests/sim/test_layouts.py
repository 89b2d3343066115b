"""Several obstacle layouts of one map in one batch (``simulate_batch(..., layouts=, layout_of=)``).

The key property: every robot of a batch spread over layouts gets, bit for bit, the run it has in a batch of its
own layout alone (sonar of both models with the warm-up ring, plant collisions, clearances, collision events, the
stop logic), whatever the other layouts and the padding of the stacked geometry. The layouts are built here with
``dataclasses.replace`` (``tests/sim`` must not import ``verification``).
"""

from dataclasses import replace

import numpy as np
import pytest
from corridornav.analysis import ConfigError
from corridornav.design import TrueStateController
from corridornav.sim import SimOptions, load_scenario, simulate_batch
from corridornav.sim.geometry import footprint_clearances, map_vertices, stack_layouts
from corridornav.sim.sonar import SonarModel, SonarOptions

ARRAYS = ("pose", "state", "estimate", "u", "omega", "saturated", "odometry", "ranges", "fresh", "clearance")


def _layouts():
    """Three layouts of ``cluttered``: as built in, every obstacle moved by a few cm to dm, and one with the box
    and the first bin removed and two other bins added (fewer segments, more circles: both kinds of padding)."""
    sc = load_scenario("cluttered")
    moved = sc.circles.copy()
    moved[:, :2] += np.array([[0.12, -0.08], [-0.2, 0.1], [0.05, 0.05], [0.3, -0.1], [-0.1, 0.0]])
    polys = tuple(p + np.array([0.15, -0.05]) for p in sc.polygons[:1]) + sc.polygons[1:]
    a = replace(sc, name="cluttered~moved", circles=moved, polygons=polys)
    fewer = np.vstack([sc.circles[1:], [[2.0, -0.15, 0.18], [4.0, 0.5, 0.15]]])
    b = replace(sc, name="cluttered~fewer", circles=fewer, polygons=sc.polygons[1:])
    return sc, (sc, a, b)


def _batch(layout_of, n_per=4, seed0=20):
    """Starts and seeds: the k-th robot of every layout has the same start and seed (the runs differ by layout)."""
    rng = np.random.default_rng(7)
    base = np.column_stack([rng.uniform(0.5, 0.8, n_per), rng.uniform(-0.45, 0.45, n_per), rng.uniform(-0.35, 0.35, n_per)])
    k = np.zeros(len(layout_of), dtype=int)
    seen: dict[int, int] = {}
    for i, j in enumerate(layout_of):
        k[i] = seen.get(int(j), 0)
        seen[int(j)] = k[i] + 1
    return base[k % n_per], [seed0 + int(v) % n_per for v in k]


def _assert_same_run(mixed, i, alone, j):
    for f in ARRAYS:
        assert np.array_equal(getattr(mixed, f)[i], getattr(alone, f)[j], equal_nan=True), f
    assert mixed.length[i] == alone.length[j]
    assert mixed.status[i] == alone.status[j]
    assert mixed.events[i] == alone.events[j]
    assert mixed.metrics[i] == alone.metrics[j]


@pytest.mark.parametrize("model", ["physical", "legacy"])
@pytest.mark.parametrize("controller", [None, TrueStateController], ids=["deployed", "true-state"])
def test_each_robot_runs_as_in_a_batch_of_its_own_layout(pioneer, paper, model, controller):
    sc, layouts = _layouts()
    layout_of = np.array([0, 1, 2, 2, 1, 0, 1, 2, 0, 0, 2, 1])
    starts, seeds = _batch(layout_of)
    opts = SimOptions(sonar=SonarOptions(model=model))
    assert opts.sonar.physical == (model == "physical")
    kw = {"controller": controller, "options": opts, "duration": 7.0}
    mixed = simulate_batch(sc, pioneer, paper, seeds=seeds, start_poses=starts, layouts=layouts, layout_of=layout_of,
                           **kw)
    for j, layout in enumerate(layouts):
        idx = np.flatnonzero(layout_of == j)
        alone = simulate_batch(layout, pioneer, paper, seeds=[seeds[i] for i in idx], start_poses=starts[idx], **kw)
        for jj, i in enumerate(idx):
            _assert_same_run(mixed, i, alone, jj)
            assert mixed.robot_meta[i]["layout"] == layout.name
            assert mixed[i].meta["scenario"] == layout.to_dict()  # a robot's run records its own map
    # the layouts matter: the same start and seed read different ranges in each layout
    first = [int(np.flatnonzero(layout_of == j)[0]) for j in range(3)]
    assert all(np.array_equal(starts[first[0]], starts[i]) and seeds[first[0]] == seeds[i] for i in first)
    for a in range(3):
        for b in range(a + 1, 3):
            assert not np.array_equal(mixed.ranges[first[a]], mixed.ranges[first[b]], equal_nan=True)
    if controller is TrueStateController:  # no avoidance: robots hit obstacles, each of its own layout
        hits = {(int(layout_of[i]), e.surface) for i in range(len(layout_of)) for e in mixed.events[i]
                if e.kind == "collision"}
        assert {j for j, _ in hits} == {0, 1, 2}, hits
        assert len({s for _, s in hits}) >= 2, hits  # the labels come from different layouts' surface lists
        stopped = [s != "duration" for s in mixed.status]
        assert any(stopped) and not all(stopped)  # the subset paths (some robots stopped) ran


def test_a_large_mixed_batch_uses_the_parallel_kernels(pioneer, paper):
    from corridornav.sim._kernels import PARALLEL_MIN

    sc, layouts = _layouts()
    n = PARALLEL_MIN + 4
    layout_of = np.random.default_rng(3).integers(0, 3, n)
    starts, seeds = _batch(layout_of, n_per=n)
    mixed = simulate_batch(sc, pioneer, paper, seeds=seeds, start_poses=starts, layouts=layouts, layout_of=layout_of,
                           controller=TrueStateController, duration=4.0)
    assert "collision" in mixed.status
    for j, layout in enumerate(layouts):
        idx = np.flatnonzero(layout_of == j)
        alone = simulate_batch(layout, pioneer, paper, seeds=[seeds[i] for i in idx], start_poses=starts[idx],
                               controller=TrueStateController, duration=4.0)
        for jj, i in enumerate(idx):
            _assert_same_run(mixed, i, alone, jj)


def test_one_layout_and_no_layouts_are_the_same_run(pioneer, paper):
    sc, _ = _layouts()
    starts, seeds = _batch(np.zeros(3, dtype=int), n_per=3)
    kw = {"seeds": seeds, "start_poses": starts, "controller": TrueStateController, "duration": 3.0}
    plain = simulate_batch(sc, pioneer, paper, **kw)
    one = simulate_batch(sc, pioneer, paper, layouts=[sc], **kw)
    for i in range(3):
        _assert_same_run(plain, i, one, i)
        assert "layout" not in plain.robot_meta[i] and one.robot_meta[i]["layout"] == "cluttered"


def test_stacked_geometry_is_inert_padding(pioneer):
    """The padded tables give each layout what its own tables give: clearances and vertices."""
    _, layouts = _layouts()
    segs, circs = stack_layouts([s.segments for s in layouts], [s.circles for s in layouts], 1e9)
    assert segs.shape == (3, max(len(s.segments) for s in layouts), 4)
    assert circs.shape == (3, max(len(s.circles) for s in layouts), 3)
    assert len({len(s.segments) for s in layouts}) > 1 and len({len(s.circles) for s in layouts}) > 1
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(0.3, 15.7, 40), rng.uniform(-0.9, 0.9, 40), rng.uniform(-3, 3, 40)])
    lay = rng.integers(0, 3, 40)
    got = footprint_clearances(poses, pioneer.footprint, segs, circs, lay)
    for j, s in enumerate(layouts):
        own = footprint_clearances(poses[lay == j], pioneer.footprint, s.segments, s.circles)
        assert got[lay == j].tobytes() == own.tobytes()
    sm = SonarModel(pioneer.sonar, SonarOptions(), 0.1, 10)
    verts, vang, vcnt = sm.vertices(segs)
    for j, s in enumerate(layouts):
        v, a, c = map_vertices(s.segments)
        assert np.array_equal(verts[j, :len(v)], v) and np.array_equal(vang[j, :len(v)], a, equal_nan=True)
        assert np.array_equal(vcnt[j, :len(v)], c) and not vcnt[j, len(v):].any()
        assert np.all(np.abs(verts[j, len(v):]) > 1e9)  # the padding vertices lie out of every robot's reach
    with pytest.raises(ValueError, match=r"footprint_clearances\.lay: expected 40 layout indices in 0\.\.2, got shape "
                                         r"\(40,\), values 1\.\.3"):
        footprint_clearances(poses, pioneer.footprint, segs, circs, np.where(lay == 0, 3, lay))
    with pytest.raises(ConfigError, match=r"SonarModel\.true_ranges: expected segs \(M, 4\) and circs \(K, 3\) "
                                          r"without lay, or stacked"):
        sm.true_ranges(np.zeros((1, 1, 3)), np.array([0]), segs, circs)


def _random_map(rng, m, k):
    """``m`` random segments (a few sharing endpoints: corners and edges) and ``k`` circles over a 24 m square."""
    a = rng.uniform(-12, 12, (m, 2))
    ang = rng.uniform(-np.pi, np.pi, m)
    ln = rng.uniform(0.3, 4.0, m)
    segs = np.column_stack([a, a + ln[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])])
    segs[: m // 5, 2:] = segs[m // 5: 2 * (m // 5), :2]
    return segs, np.column_stack([rng.uniform(-10, 10, (k, 2)), rng.uniform(0.1, 0.6, k)])


@pytest.mark.parametrize("model", ["physical", "legacy"])
def test_stacked_kernels_equal_the_one_map_kernels(pioneer, model):
    """Serial and multi-threaded sonar kernels and the plant on three maps of different sizes at once give each
    robot what the one-map kernels give it on its own map, bit for bit."""
    from corridornav.sim import _kernels as K

    rng = np.random.default_rng(11)
    maps = [_random_map(rng, m, k) for m, k in ((30, 4), (18, 7), (25, 0))]
    segs, circs = stack_layouts([m[0] for m in maps], [m[1] for m in maps], 1e9)
    n, F = 150, 4
    lay = rng.integers(0, 3, n)
    base = np.column_stack([rng.uniform(-10, 10, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    poses = np.ascontiguousarray(base[:, None, :] + rng.normal(0.0, 0.05, (n, F, 3)))
    u = rng.random((n, F))
    sm = SonarModel(pioneer.sonar, SonarOptions(model=model), 0.1, 10)
    tr = np.ascontiguousarray(pioneer.sonar.poses[[0, 3, 7, 12]])
    prm = sm._prm
    if model == "physical":
        stacked = sm.vertices(segs)
        runs = [K._sonar_phys_stacked_serial(poses, tr, sm.offsets, segs, circs, *stacked, prm, True, u, lay),
                K._sonar_phys_stacked_parallel(poses, tr, sm.offsets, segs, circs, *stacked, prm, True, u, lay)]
    else:
        runs = [K.sonar_ranges_stacked_serial(poses, tr, sm.offsets, segs, circs, prm[0], sm.cos_valid, True, lay),
                K.sonar_ranges_stacked_parallel(poses, tr, sm.offsets, segs, circs, prm[0], sm.cos_valid, True, lay)]
    echoes = 0
    for j, (s_j, c_j) in enumerate(maps):
        idx = lay == j
        if model == "physical":
            own = K._sonar_phys_serial(np.ascontiguousarray(poses[idx]), tr, sm.offsets, s_j, c_j, *map_vertices(s_j),
                                       prm, True, np.ascontiguousarray(u[idx]))
        else:
            own = K.sonar_ranges_serial(np.ascontiguousarray(poses[idx]), tr, sm.offsets, s_j, c_j, prm[0],
                                        sm.cos_valid, True)
        echoes += int(np.isfinite(own).sum())
        for out in runs:
            assert out[idx].tobytes() == own.tobytes()
    assert echoes > 50  # echoes as well as silences are compared
    # the plant: one period of the robots driving at the maps' surfaces (collisions and clearances per layout)
    foot = np.ascontiguousarray(pioneer.footprint, dtype=float)
    params = np.array([0.01, 1.0, 2.0, 1.5, pioneer.track_width / 2, pioneer.track_width, pioneer.footprint_radius,
                       1e-3])

    def plant(idx, segs_, circs_, lay_):
        m = int(idx.sum())
        st = np.zeros((m, 5))
        st[:, :3] = base[idx]
        cmd = np.tile([1.2, 0.3], (m, 1))
        out = [np.ones(m, dtype=bool), np.zeros((m, 2, 3)), np.zeros((m, 2)), np.zeros(m), np.zeros(m, dtype=bool)]
        K.plant_period(st, cmd, out[0], np.ones((m, 2)), params, 10, np.array([0, 5]), segs_, circs_, foot, out[1],
                       out[2], out[3], out[4], n_active=m, lay=lay_)
        return [st, *out]

    whole = plant(np.ones(n, dtype=bool), segs, circs, lay)
    hits = 0
    for j, (s_j, c_j) in enumerate(maps):
        idx = lay == j
        own = plant(idx, s_j, c_j, None)
        hits += int(own[5].sum())
        for a, b in zip(whole, own, strict=True):
            assert a[idx].tobytes() == b.tobytes()
    assert hits > 0 and np.isfinite(whole[4]).sum() > 0


def _call(pioneer, paper, **kw):
    sc, layouts = _layouts()
    base = {"seeds": [0, 1, 2], "controller": TrueStateController, "duration": 0.5, "layouts": layouts,
            "layout_of": [0, 1, 2]}
    base.update(kw)
    return simulate_batch(sc, pioneer, paper, **base)


@pytest.mark.parametrize(("kw", "match"), [
    ({"layouts": load_scenario("cluttered")}, r"simulate_batch\.layouts: expected a sequence of Scenario"),
    ({"layouts": "cluttered"}, r"simulate_batch\.layouts: expected a sequence of Scenario .*got str"),
    ({"layouts": [], "layout_of": None}, r"simulate_batch\.layouts: expected at least one Scenario, got an empty"),
    ({"layouts": [load_scenario("cluttered"), "x"], "layout_of": [0, 1, 0]},
     r"simulate_batch\.layouts\[1\]: expected a Scenario, got str"),
    ({"layout_of": None}, r"simulate_batch\.layout_of: expected the layout index of each of the 3 robot\(s\) "
                           r"\(layouts has 3 entries\), got None"),
    ({"layout_of": [0, 1]}, r"simulate_batch: inconsistent batch sizes from n / seeds / start_poses / gains / "
                             r"layout_of: \[3, 2\]"),
    ({"layout_of": [[0, 1, 2]]}, r"simulate_batch\.layout_of: expected shape \(3,\), got \(1, 3\)"),
    ({"layout_of": [0.0, 1.0, 2.0]}, r"simulate_batch\.layout_of: expected integer indices into layouts, got dtype "
                                      r"float64"),
    ({"layout_of": [True, False, True]}, r"simulate_batch\.layout_of: expected integer indices .*got dtype bool"),
    ({"layout_of": [0, 3, 1]}, r"simulate_batch\.layout_of\[1\]: expected an index in 0\.\.2 \(layouts has 3 "
                                r"entries\), got 3"),
    ({"layout_of": [0, 1, -1]}, r"simulate_batch\.layout_of\[2\]: expected an index in 0\.\.2 .*got -1"),
])
def test_bad_layouts_are_refused_naming_the_field(pioneer, paper, kw, match):
    with pytest.raises(ConfigError, match=match):
        _call(pioneer, paper, **kw)


@pytest.mark.parametrize(("field", "value", "match"), [
    ("mode", "wall-left", r"layouts\[2\]\.mode: expected the scenario's mode 'corridor', got 'wall-left'"),
    ("reference", np.array([[0.3, 0.1], [15.7, 0.1]]), r"layouts\[2\]\.reference: expected the scenario's reference, "
                                                       r"got a different one"),
    ("goal", np.array([15.0, 0.0]), r"layouts\[2\]\.goal: expected the scenario's goal, got a different one"),
    ("goal", None, r"layouts\[2\]\.goal: expected the scenario's goal, got a different one"),
    ("goal_radius", 0.5, r"layouts\[2\]\.goal_radius: expected the scenario's goal_radius 0\.8, got 0\.5"),
    ("width", 2.2, r"layouts\[2\]\.width: expected the scenario's width 2\.4, got 2\.2"),
    ("walls", np.array([[0, -1.2, 0, 1.2], [0, 1.2, 16, 1.2], [16, 1.2, 16, -1.2]]),
     r"layouts\[2\]\.walls: expected the scenario's walls, got a different one"),
    ("d_wall", 0.7, r"layouts\[2\]\.d_wall: expected the scenario's d_wall 0\.5, got 0\.7"),
    ("branch", "left", r"layouts\[2\]\.branch: expected the scenario's branch 'straight', got 'left'"),
])
def test_a_layout_of_another_task_or_map_is_refused(pioneer, paper, field, value, match):
    _, layouts = _layouts()
    bad = (*layouts[:2], replace(layouts[2], **{field: value}))
    with pytest.raises(ConfigError, match=match + r" \(a layout differs from 'cluttered' only in its circles and "
                                                  r"polygons\)"):
        _call(pioneer, paper, layouts=bad)


def test_a_start_inside_an_obstacle_of_its_own_layout_is_refused(pioneer, paper):
    starts = np.array([[0.6, 0.0, 0.0], [2.5, 0.25, 0.0], [0.6, 0.0, 0.0]])  # robot 1: on layout 0's first bin
    with pytest.raises(ConfigError, match=r"simulate_batch\.layouts\[0\] \('cluttered'\): start_poses\[1\]: "
                                          r"expected the robot's footprint .* clear of walls and obstacles"):
        _call(pioneer, paper, start_poses=starts, layout_of=[1, 0, 2])
    # the same pose is free in the layout without that bin: accepted there
    b = _call(pioneer, paper, start_poses=starts, layout_of=[1, 2, 2])
    assert [m["layout"] for m in b.robot_meta] == ["cluttered~moved", "cluttered~fewer", "cluttered~fewer"]
