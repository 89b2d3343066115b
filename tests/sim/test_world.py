import math

import numpy as np
import pytest
from corridornav.analysis import ConfigError
from corridornav.sim import ReferenceTracker, builtin_scenarios, load_scenario, scenario_from_dict


def _base(**kw):
    d = {"name": "t", "duration": 10.0, "start": {"x": 0.5, "y": 0.0}, "reference": [[0, 0], [10, 0]],
         "walls": [[0, -0.7, 10, -0.7], [0, 0.7, 10, 0.7]]}
    d.update(kw)
    return d


def test_builtins_load_and_fit_the_pioneer(pioneer):
    names = builtin_scenarios()
    assert {"paper-corridor", "paper-wall-following"} <= set(names) and len(names) >= 6
    for n in names:
        s = load_scenario(n)
        s.check_robot(pioneer.footprint)
        assert s.description and s.duration > 0
        # round trip through the TOML structure
        s2 = scenario_from_dict(s.to_dict())
        np.testing.assert_allclose(s2.segments, s.segments)
        np.testing.assert_allclose(s2.start, s.start)


def test_paper_corridor_geometry():
    s = load_scenario("paper-corridor")
    assert s.width == 1.4 and s.mode == "corridor"
    x0, _, x1, _ = s.bounds
    assert x1 - x0 == pytest.approx(20.0)
    # the narrowing to 1.20 m: a vertical scan at x = 10 meets walls at y = -0.7 and y = 0.5
    w = s.walls
    horiz = w[np.isclose(w[:, 1], w[:, 3]) & (np.minimum(w[:, 0], w[:, 2]) <= 10) & (np.maximum(w[:, 0], w[:, 2]) >= 10)]
    assert sorted(np.round(horiz[:, 1], 3)) == [-0.7, 0.5]
    assert len(s.circles) + len(s.polygons) >= 3


@pytest.mark.parametrize(
    "change, match",
    [
        ({"walls": [[1, 1, 1, 1]]}, r"scenario.walls\[0\]: expected a segment of positive length"),
        ({"wall_chains": [[[0, 0], [0, 0], [1, 1]]]}, r"wall_chains\[0\]: expected distinct consecutive points"),
        ({"duration": -1.0}, r"scenario.duration: expected a positive number"),
        ({"duration": float("nan")}, r"scenario.duration: expected a positive number"),
        ({"mode": "zigzag"}, r"scenario.mode: expected one of corridor, wall-left, wall-right"),
        ({"colour": "red"}, r"scenario.colour: unknown key"),
        ({"obstacle": [{"shape": "circle", "x": 1, "y": 0, "radius": -0.1}]}, r"obstacle\[0\].radius: expected a positive"),
        ({"obstacle": [{"shape": "star"}]}, r"obstacle\[0\].shape: expected 'circle' or 'polygon'"),
        ({"reference": [[0, 0]]}, r"scenario.reference: expected a list of at least 2"),
        ({"d_wall": 0.0}, r"scenario.d_wall: expected a positive number"),
    ],
)
def test_bad_scenarios_name_the_field(change, match):
    with pytest.raises(ConfigError, match=match):
        scenario_from_dict(_base(**change))


def test_start_inside_wall_and_robot_too_wide(pioneer):
    s = scenario_from_dict(_base(start={"x": 0.5, "y": 0.6}))
    with pytest.raises(ConfigError, match=r"Scenario.start: expected the robot's footprint \(4-vertex polygon\) clear"):
        s.check_robot(pioneer.footprint)
    with pytest.raises(ConfigError, match=r"Scenario.start: expected the robot's footprint \(radius 0.25 m\) clear"):
        s.check_robot(0.25)
    s = scenario_from_dict(_base(width=0.42, walls=[[0, -0.21, 10, -0.21], [0, 0.21, 10, 0.21]], start={"x": 0.5, "y": 0}))
    with pytest.raises(ConfigError, match=r"Scenario.width: expected a corridor wider than the robot \(0.425 m across\)"):
        s.check_robot(pioneer.footprint)
    s = scenario_from_dict(_base(obstacle=[{"shape": "polygon", "points": [[-1, -2], [3, -2], [3, 2], [-1, 2]]}]))
    with pytest.raises(ConfigError, match=r"inside polygon\[0\]"):
        s.check_robot(0.1)


def test_reference_sign_convention():
    # line along +x: a robot above it (y > 0) is to the LEFT -> x_tilde > 0 (law.py convention)
    tr = ReferenceTracker(np.array([[0.0, 0.0], [10.0, 0.0]]), 3)
    e = tr.update(np.array([[2.0, 0.3, 0.1], [2.0, -0.2, -0.1], [5.0, 0.0, math.pi + 0.2]]))
    np.testing.assert_allclose(e[:, 0], [0.3, -0.2, 0.0], atol=1e-12)
    np.testing.assert_allclose(e[:, 1], [0.1, -0.1, -math.pi + 0.2], atol=1e-12)
    assert np.all(e[:, 1] > -math.pi) and np.all(e[:, 1] <= math.pi)


def test_reference_follows_pieces_forward_only():
    # a U-shaped reference: east, north, west. A robot on the return leg must be measured against it.
    ref = np.array([[0, 0], [4, 0], [4, 2], [0, 2]], dtype=float)
    tr = ReferenceTracker(ref, 1)
    path = [[1, 0, 0], [3.9, 0.1, 0.5], [4.0, 1.0, math.pi / 2], [3.9, 1.95, 2.5], [1.0, 2.1, math.pi]]
    out = [tr.update(np.array([p]))[0] for p in path]
    # on the last leg (direction -x) y = 2.1 lies to the RIGHT of the line -> x_tilde = -0.1
    assert out[-1][0] == pytest.approx(-0.1) and out[-1][1] == pytest.approx(0.0, abs=1e-12)
    assert tr.idx[0] == 2


def test_check_robot_uses_the_polygon_with_heading(pioneer):
    # walls 0.23 m either side: the 0.425 m wide Pioneer fits heading along the corridor (a 0.25 m circle
    # would not), and touches at a 10 deg heading (reach 0.301 sin 10deg + 0.2125 cos 10deg = 0.262 m)
    s = scenario_from_dict(_base(walls=[[-5, -0.23, 10, -0.23], [-5, 0.23, 10, 0.23]], start={"x": 0.5, "y": 0}))
    s.check_robot(pioneer.footprint)
    with pytest.raises(ConfigError, match=r"radius 0.25 m\) clear of walls and obstacles, got a clearance of \+0.000 m"):
        s.check_robot(0.25)
    with pytest.raises(ConfigError, match=r"start_poses\[1\]: expected the robot's footprint \(4-vertex polygon\) clear"):
        s.check_robot(pioneer.footprint, np.array([[0.5, 0.0, 0.0], [0.5, 0.0, math.radians(10)]]))
    # a box behind the robot, inside the rear overhang (0.301 m) but outside a 0.25 m circle
    s = scenario_from_dict(_base(obstacle=[{"shape": "polygon", "points": [[0.2, -0.05], [0.23, -0.05], [0.23, 0.05],
                                                                            [0.2, 0.05]]}]))
    s.check_robot(0.25)
    with pytest.raises(ConfigError, match=r"4-vertex polygon\) clear of walls and obstacles, got a clearance of \+0.000 m"):
        s.check_robot(pioneer.footprint)


@pytest.mark.parametrize("name", ["paper-corridor", "l-turn", "t-junction", "paper-wall-following", "wall-left-gaps"])
def test_compiled_tracker_equals_the_numpy_reference_bit_for_bit(name):
    """ReferenceTracker.update (one compiled pass) against update_reference (numpy) along random walks of 50 robots,
    with headings on and around the wrap at +-pi."""
    sc = load_scenario(name)
    rng = np.random.default_rng(len(name))
    n = 50
    fast, ref = ReferenceTracker(sc.reference, n), ReferenceTracker(sc.reference, n)
    pts = sc.reference[rng.integers(0, len(sc.reference), n)] + rng.normal(0.0, 0.5, (n, 2))
    for k in range(200):
        pts = pts + rng.normal(0.1, 0.2, (n, 2))
        th = rng.uniform(-4.0, 4.0, n)
        th[:5] = np.pi * rng.choice([-3.0, -1.0, 1.0, 3.0], 5)
        poses = np.column_stack([pts, th])
        a, b = fast.update(poses), ref.update_reference(poses)
        assert a.tobytes() == b.tobytes(), k
        assert fast.idx.tobytes() == ref.idx.tobytes() and fast.progress.tobytes() == ref.progress.tobytes()
    assert fast.idx.max() > 0 or len(sc.reference) == 2
    with pytest.raises(ConfigError, match=r"ReferenceTracker.update.poses: expected shape \(50, 3\)"):
        fast.update(poses[:, :2])
