
import math

import numpy as np
import pytest
from corridornav.analysis.bounds import avoidance_sup
from corridornav.design.stack.avoidance import POLICIES, Avoidance, AvoidanceSettings, force_magnitude, impedance_step
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import cont2discrete
from synthetic_corridor import Corridor, sonar_ranges


def test_force_profile(paper):
    g = paper
    assert force_magnitude(np.array([g.d_min]), g)[0] == pytest.approx(g.a)
    assert force_magnitude(np.array([g.d_max]), g)[0] == pytest.approx(0.0, abs=1e-15)
    assert force_magnitude(np.array([0.05, 1.5, np.inf, np.nan]), g).tolist() == [g.a, 0.0, 0.0, 0.0]
    d = np.linspace(g.d_min, g.d_max, 50)
    f = force_magnitude(d, g)
    np.testing.assert_allclose(f, g.a - g.b * (d - g.d_min) ** 2)
    assert np.all(np.diff(f) < 0)


def test_impedance_is_exact_zoh(paper):
    g = paper
    dt = 0.1
    Ad, Bd, *_ = cont2discrete((np.array([[-g.K / g.B]]), np.array([[1 / g.B]]), np.eye(1), np.zeros((1, 1))), dt, method="zoh")
    x = np.array([0.2])
    np.testing.assert_allclose(impedance_step(x, np.array([0.4]), g, dt), Ad[0, 0] * 0.2 + Bd[0, 0] * 0.4, rtol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=200), st.floats(0.01, 1.0))
def test_x_a_bounded_by_a_over_K(fractions, dt):
    """|x_a| <= a/K at every sample from rest: the bound omega_bound_with_avoidance uses (psi_max = a/K)."""
    from corridornav.analysis import load_gains

    for g in (load_gains("paper"), load_gains("paper").replace(B=0.05, K=3.0, a=0.9)):
        x = np.zeros(1)
        wp_max = avoidance_sup(g).upper
        for fr in fractions:
            x = impedance_step(x, np.array([fr * g.a]), g, dt)
            assert 0.0 <= x[0] <= g.psi_max * (1 + 1e-12)
            from corridornav.analysis.law import avoidance_turn_rate

            assert abs(avoidance_turn_rate(x[0], g)) <= wp_max


def _ranges_in_corridor(pioneer, y, phi, world=None, seed=0):
    pose = np.stack([np.zeros(len(y)), np.asarray(y, float), np.asarray(phi, float)], axis=1)
    return sonar_ranges(pose, pioneer.sonar, world or Corridor(), np.random.default_rng(seed))


def _axis_ray_ranges(ring, y, phi, width=1.40):
    """Ray cast along every beam axis to the walls y = +-width/2 (no specular cut-off: worst case)."""
    sx, sy, sb = ring.poses.T
    py = y[:, None] + sx * np.sin(phi[:, None]) + sy * np.cos(phi[:, None])
    s = np.sin(phi[:, None] + sb)
    with np.errstate(divide="ignore"):
        t = np.where(s > 0, (width / 2 - py) / s, np.where(s < 0, (-width / 2 - py) / s, np.inf))
    return np.minimum(np.where(t > 0, t, np.inf), ring.range_max)


def test_corridor_walls_are_not_obstacles(paper, pioneer):
    """Walls are within d_max of the side and diagonal sonars, yet count as obstacles only when in the path.

    With the worst-case axis ray model (no specular loss), an echo counts only if the wall crosses
    the forward lane ``|y| <= lane`` within range: never for a robot parallel to the walls with
    its lane clear of them, at any lateral position.
    """
    lane = pioneer.footprint_radius + 0.10
    y = np.repeat(np.linspace(-0.45, 0.45, 19), 41)
    phi = np.tile(np.radians(np.linspace(-40, 40, 41)), 19)
    r = _axis_ray_ranges(pioneer.sonar, y, phi)
    assert np.any((r < paper.d_max) & ~np.isin(np.arange(16), [0, 7, 8, 15])), "walls must be within d_max of diagonal sonars"
    av = Avoidance(paper, pioneer.sonar, lane=lane)
    av.reset(len(y))
    out = av.step(r, y, 0.1)
    ob = out["obstacle"]
    parallel_clear = (np.abs(phi) < 1e-12) & (0.70 - np.abs(y) > lane)
    assert parallel_clear.sum() > 5 and not ob[parallel_clear].any()
    # independent geometry: a wall point (on the nearer side in the heading direction) with robot-frame
    # x in (0, x_reach] and |y| <= lane exists, x_reach = farthest echo point of a forward sonar
    x_reach = pioneer.sonar.poses[:, 0].max() + paper.d_max
    D = np.where(phi > 0, 0.70 - y, 0.70 + y)  # distance to the wall the robot heads to
    D_other = np.where(phi > 0, 0.70 + y, 0.70 - y)
    s_, c_ = np.abs(np.sin(phi)), np.cos(phi)
    with np.errstate(divide="ignore"):
        x_need = np.where(s_ > 0, (D - lane * c_) / np.maximum(s_, 1e-300), np.inf)  # lane edge meets the wall there
    possible = (x_need <= x_reach) | (lane >= D) | (lane >= D_other)
    assert np.all(possible[ob]), "an echo counted as obstacle although the lane does not meet a wall within reach"
    assert np.mean(ob[np.abs(phi) <= np.radians(10)]) < np.mean(ob[np.abs(phi) > np.radians(25)])


def test_no_avoidance_in_an_empty_corridor(paper, pioneer):

    from corridornav.design.stack.controller import Controller
    from synthetic_corridor import run

    ctl = Controller(paper, pioneer)
    rng = np.random.default_rng(5)
    out = run(ctl, Corridor(), 20, 20.0, rng, x0=rng.uniform(-0.35, 0.35, 20), phi0=rng.uniform(-0.2, 0.2, 20), keep_info=True)
    assert not any(i["obstacle"].any() for i in out.info)
    assert all(np.all(i["psi"] == 0.0) for i in out.info)


def test_nothing_in_range_no_effect(paper, pioneer):
    av = Avoidance(paper, pioneer.sonar, lane=0.35)
    av.reset(3)
    r = np.full((3, 16), pioneer.sonar.range_max)
    r[1] = np.nan
    r[2, 3] = 1.2  # beyond d_max, dead ahead
    for _ in range(10):
        out = av.step(r, np.zeros(3), 0.1)
        assert np.all(out["psi"] == 0.0) and np.all(out["f_t"] == 0.0)


@pytest.mark.parametrize("oy,turn", [(0.15, -1), (-0.15, 1)])
def test_turns_away_from_obstacle(paper, pioneer, oy, turn):
    world = Corridor(obstacles=[(0.8, oy, 0.1)])
    av = Avoidance(paper, pioneer.sonar, lane=0.35)
    av.reset(1)
    for k in range(10):
        out = av.step(_ranges_in_corridor(pioneer, [0.0], [0.0], world, seed=k), np.zeros(1), 0.1)
    assert out["obstacle"][0]
    assert np.sign(out["psi"][0]) == turn and np.sign(out["omega_p"][0]) == turn
    assert 0 < abs(out["psi"][0]) <= paper.psi_max


def test_dead_ahead_goes_toward_centre_and_latches(paper, pioneer):
    av = Avoidance(paper, pioneer.sonar, lane=0.35)
    av.reset(2)
    r = np.full((2, 16), 5.0)
    r[:, [3, 4]] = 0.6  # symmetric echo dead ahead: f_r = 0
    out = av.step(r, np.array([0.2, -0.2]), 0.1)
    assert out["f_r"] == pytest.approx([0.0, 0.0], abs=1e-12)
    assert np.sign(out["psi"]).tolist() == [-1.0, 1.0]  # toward the centre line
    # small asymmetries (noise) do not flip the latched side
    r[:, 3] = 0.58
    out = av.step(r, np.array([0.2, -0.2]), 0.1)
    assert np.sign(out["psi"]).tolist() == [-1.0, 1.0]


def test_bad_parameters(paper, pioneer):
    with pytest.raises(ValueError, match=r"Avoidance.lane: expected a positive half-width in m, got -1"):
        Avoidance(paper, pioneer.sonar, lane=-1)


# --------------------------------------------------------------------------- synthetic scans
def _scan(ring, walls=(), circles=(), y0=0.0):
    """Axis ray cast (robot at (0, y0), heading 0) to segments ``(x1, y1, x2, y2)`` and circles ``(cx, cy, r)``."""
    px, py, b = ring.poses[:, 0], ring.poses[:, 1] + y0, ring.poses[:, 2]
    dx, dy = np.cos(b), np.sin(b)
    best = np.full(ring.n, ring.range_max)
    for x1, y1, x2, y2 in walls:
        ex, ey = x2 - x1, y2 - y1
        den = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((x1 - px) * ey - (y1 - py) * ex) / den
            s = ((x1 - px) * dy - (y1 - py) * dx) / den
        hit = (np.abs(den) > 1e-12) & (t > 0) & (s >= 0) & (s <= 1)
        best = np.where(hit, np.minimum(best, t), best)
    for cx, cy, r in circles:
        fx, fy = px - cx, py - cy
        bb = fx * dx + fy * dy
        disc = bb**2 - (fx**2 + fy**2 - r**2)
        t = -bb - np.sqrt(np.maximum(disc, 0.0))
        best = np.where((disc >= 0) & (t > 0), np.minimum(best, t), best)
    return best[None, :]


def _hall(width):
    h = width / 2
    return [(-1.0, h, 6.0, h), (-1.0, -h, 6.0, -h)]


def _side_after(av, r, x_tilde=0.0, steps=5, **kw):
    out = None
    for _ in range(steps):
        out = av.step(r, np.array([x_tilde]), 0.1, **kw)
    return out


def _both(paper, pioneer):
    return {p: Avoidance(paper, pioneer.sonar, lane=0.35, settings=AvoidanceSettings(policy=p)) for p in POLICIES}


@pytest.mark.parametrize("oy,turn", [(0.15, -1.0), (-0.15, 1.0), (0.30, -1.0), (-0.30, 1.0)])
def test_free_space_turns_away_from_offset_obstacle(paper, pioneer, oy, turn):
    """Offset left / right, and at the lane's edge (0.30 m off the axis, 0.15 m inside the 0.35 m lane)."""
    r = _scan(pioneer.sonar, _hall(2.4), [(0.9, oy, 0.15)])
    outs = {}
    for pol, av in _both(paper, pioneer).items():
        av.reset(1)
        outs[pol] = out = _side_after(av, r)
        assert out["obstacle"][0], pol
        assert np.sign(out["psi"][0]) == turn, pol
    # the gap on the far side is the wider one
    out = outs["free-space"]
    assert (out["gap_left"][0] - out["gap_right"][0]) * turn > 0


def test_free_space_dead_ahead_toward_centre(paper, pioneer):
    """Dead ahead in a symmetric hall: equal gaps, the tie goes toward the centre line (left at x_tilde = 0)."""
    r = _scan(pioneer.sonar, _hall(2.4), [(0.9, 0.0, 0.2)])
    av = Avoidance(paper, pioneer.sonar, lane=0.35)
    for x_tilde, turn in ((0.0, 1.0), (0.2, -1.0), (-0.2, 1.0)):
        av.reset(1)
        out = _side_after(av, r, x_tilde=x_tilde)
        assert abs(out["gap_left"][0] - out["gap_right"][0]) < 0.10
        assert np.sign(out["psi"][0]) == turn


def test_free_space_takes_the_wide_gap(paper, pioneer):
    """Two obstacles: a narrow gap on the right (between A and B), a wide one on the left; legacy goes right."""
    r = _scan(pioneer.sonar, _hall(3.0), [(0.9, 0.06, 0.15), (1.1, -0.75, 0.2)])
    sides = {}
    for pol, av in _both(paper, pioneer).items():
        av.reset(1)
        out = _side_after(av, r)
        sides[pol] = np.sign(out["psi"][0])
        if pol == "free-space":
            assert out["gap_left"][0] > out["gap_right"][0] + 0.3
    assert sides["free-space"] == 1.0  # left: the wide gap
    assert sides["legacy"] == -1.0  # sign(f_r) of the nearest echo: into the narrow gap


def test_obstacle_remembered_until_passed(paper, pioneer):
    """Seen, then lost by every sonar: the remembered echo keeps psi up; released once it is behind the rear."""
    av = Avoidance(paper, pioneer.sonar, lane=0.35)
    av.reset(1)
    r = _scan(pioneer.sonar, [], [(0.8, 0.1, 0.15)])
    u, w = np.array([0.3]), np.array([0.0])
    for _ in range(4):
        out = av.step(r, np.zeros(1), 0.1, motion=(u, w))
    side = np.sign(out["psi"][0])
    assert side == -1.0
    blind = np.full((1, 16), pioneer.sonar.range_max)
    remembered = []
    for _ in range(80):  # 2.4 m at 0.3 m/s: the point at x ~ 0.6 m passes the rear (0.25 + 0.10 m) after ~32 steps
        out = av.step(blind, np.zeros(1), 0.1, motion=(u, w))
        remembered.append(bool(out["remembered"][0]))
        if remembered[-1]:
            assert np.sign(out["psi"][0]) == side and out["x_a"][0] > 0
    k = remembered.index(False)
    assert 25 <= k <= 40 and not any(remembered[k:])
    assert av.side[0] == 0.0  # released
    # legacy: nothing remembered, the episode decays as soon as the echo is lost
    leg = Avoidance(paper, pioneer.sonar, lane=0.35, settings=AvoidanceSettings(policy="legacy"))
    leg.reset(1)
    for _ in range(4):
        leg.step(r, np.zeros(1), 0.1)
    out = leg.step(blind, np.zeros(1), 0.1)
    assert out["f_t"][0] == 0.0 and not out["remembered"][0]


@pytest.mark.parametrize("mode,away", [("wall-right", 1.0), ("wall-left", -1.0)])
def test_front_wall_in_wall_mode_turns_away_from_the_followed_wall(paper, pioneer, mode, away):
    """A wall across the path while following a wall at 0.5 m: every step turns away from the followed wall."""
    from corridornav.design import Observation
    from corridornav.design.stack.controller import Controller

    y_wall = -0.5 if mode == "wall-right" else 0.5
    walls = [(-2.0, y_wall, 0.95, y_wall), (0.95, -3.0, 0.95, 3.0)]
    ctl = Controller(paper, pioneer, mode=mode, d_wall=0.5, corner_switch=False)
    ctl.reset(1)
    rng = np.random.default_rng(3)
    base = _scan(pioneer.sonar, walls)
    for k in range(20):
        # reading noise makes f_r flip sign from step to step (the wall is square to the path)
        r = base + np.where(base < pioneer.sonar.range_max, rng.normal(0.0, 0.01, base.shape), 0.0)
        cmd = ctl.step(Observation(t=0.1 * k, ranges=r, fresh=np.ones((1, 16), bool), wheel_speeds=np.zeros((1, 2))))
        assert cmd.info["obstacle"][0]
        assert np.sign(cmd.info["psi"][0]) == away


def test_avoidance_settings_bad_input():
    with pytest.raises(ValueError, match=r"AvoidanceSettings.policy: expected one of free-space, legacy, got 'magic'"):
        AvoidanceSettings(policy="magic")
    with pytest.raises(ValueError, match=r"AvoidanceSettings.gap_hysteresis: expected a non-negative number in m, got -0.1"):
        AvoidanceSettings(gap_hysteresis=-0.1)
    with pytest.raises(ValueError, match=r"AvoidanceSettings.slow_range: expected None or a distance in m above "
                                         r"stop_range \(0.05\), got 0.01"):
        AvoidanceSettings(slow_range=0.01)


def test_neighbours_reading_one_range_see_one_target_between_them(paper, pioneer):
    """The +-10 deg transducers read the same range: the echo goes on the bisector, its extent is their overlap."""
    ring = pioneer.sonar
    av = Avoidance(paper, ring, lane=0.35)
    r = np.full((1, ring.n), ring.range_max)
    front = [i for i in range(ring.n) if abs(ring.poses[i, 2]) < np.radians(11)]
    assert len(front) == 2
    r[0, front] = 1.2
    _, ey, _, lo, hi = av._echo_points(r)
    for i in front:
        assert ey[0, i] == pytest.approx(ring.poses[i, 1], abs=1e-12)  # bearing 0: on the line of its own offset
        assert hi[0, i] - lo[0, i] < 2 * 1.2 * np.sin(ring.validity_angle) - 1e-3  # narrower than one cone
    # alone (its neighbours read nothing), on its axis, and the target is not where a neighbour's cone would
    # have seen it: between the -10 deg cone's edge (-10 + 17 deg) and the +30 deg cone's (30 - 17 deg)
    r[0, front[1]] = ring.range_max
    _, ey, _, lo, hi = av._echo_points(r)
    i = front[0]
    assert ey[0, i] == pytest.approx(ring.poses[i, 1] + 1.2 * np.sin(ring.poses[i, 2]), abs=1e-12)
    v = ring.validity_angle
    up = int(np.argmin(np.abs(ring.poses[:, 2] - np.radians(30))))
    assert lo[0, i] == pytest.approx(ring.poses[i, 1] + 1.2 * np.sin(ring.poses[front[1], 2] + v), abs=1e-12)
    assert hi[0, i] == pytest.approx(ring.poses[i, 1] + 1.2 * np.sin(ring.poses[up, 2] - v), abs=1e-12)
    # the +30 deg neighbour sees the same range too: one target between +10 and +30 deg
    r[0, up] = 1.25
    _, ey, _, lo, hi = av._echo_points(r)
    assert ey[0, i] == pytest.approx(ring.poses[i, 1] + 1.2 * np.sin(np.radians(20)), abs=1e-9)
    # different ranges: two targets, each on its own axis
    r[0, front] = [1.2, 1.6]
    _, ey, *_ = av._echo_points(r)
    assert ey[0, front[1]] == pytest.approx(ring.poses[front[1], 1] + 1.6 * np.sin(ring.poses[front[1], 2]), abs=1e-12)


def test_speed_governor_slows_to_a_stop_before_an_obstacle_ahead(paper, pioneer):
    """Full speed with the lane clear, slower as an obstacle ahead nears, zero at stop_range; off with slow_range=None."""
    ring = pioneer.sonar
    front = [i for i in range(ring.n) if abs(ring.poses[i, 2]) < np.radians(11)]
    speeds = {}
    for d in (3.0, 0.9, 0.6, 0.45, 0.17):
        av = Avoidance(paper, ring, lane=0.35, front=0.21, half_width=0.2125)
        av.reset(1)
        r = np.full((1, ring.n), ring.range_max)
        r[0, front] = d
        speeds[d] = float(av.step(r, np.zeros(1), 0.1)["speed"][0])
    assert speeds[3.0] == 1.0 and speeds[0.9] == 1.0
    assert 1.0 > speeds[0.6] > speeds[0.45] > 0.0
    assert speeds[0.17] == 0.0  # echo 0.17 m from a transducer 0.17 m ahead of the centre: within stop_range of the
    # circle through the front corners (0.30 m)
    off = Avoidance(paper, ring, lane=0.35, settings=AvoidanceSettings(slow_range=None))
    off.reset(1)
    r = np.full((1, ring.n), ring.range_max)
    r[0, front] = 0.3
    assert float(off.step(r, np.zeros(1), 0.1)["speed"][0]) == 1.0


def test_stuck_before_a_face_commits_to_the_corridors_room(paper, pioneer):
    """Held by the governor before a face for stuck_time: the side goes once toward the centre line and stays."""
    ring = pioneer.sonar
    front = [i for i in range(ring.n) if abs(ring.poses[i, 2]) < np.radians(11)]
    left_diag = int(np.argmin(np.abs(ring.poses[:, 2] - np.radians(50))))
    av = Avoidance(paper, ring, lane=0.35, front=0.21, half_width=0.2125)
    av.reset(1)
    r = np.full((1, ring.n), ring.range_max)
    r[0, front] = 0.17  # a face within stop_range: the governor holds the robot
    x_tilde = np.array([-0.4])  # right of the centre line: the room is on the left
    sides = []
    for k in range(30):
        rk = r.copy()
        if k % 2:  # a surface on the left comes and goes (a pillar beside a turning robot)
            rk[0, left_diag] = 0.35
        out = av.step(rk, x_tilde, 0.1, bounds=np.array([[1.6, 0.8]]))
        assert out["speed"][0] == 0.0
        sides.append(float(np.sign(out["psi"][0])))
    t_commit = int(np.ceil(AvoidanceSettings().stuck_time / 0.1))
    assert all(s == 1.0 for s in sides[t_commit:])


# --------------------------------------------------------------------------- issue 10, fast gains
def test_swing_hits_only_points_the_rear_or_front_sweeps_into():
    """On-the-spot turns: the rear overhang sweeps left when turning right, the front corner right."""
    from corridornav.design.stack.avoidance import swing_hits

    #          behind-left   ahead-left   behind-left, far   inside the margin box (being passed)
    px = np.array([[-0.25, 0.15, -0.25, -0.20]])
    py = np.array([[0.32, 0.32, 0.90, 0.24]])
    kw = {"front": 0.21, "rear": 0.301, "half_width": 0.2125, "margin": 0.05}
    for j, (left, right) in enumerate([(False, True), (True, False), (False, False), (False, False)]):
        surf = np.zeros((1, 4), dtype=bool)
        surf[0, j] = True
        hl, hr = swing_hits(px, py, surf, np.array([0.8]), **kw)
        assert (bool(hl[0]), bool(hr[0])) == (left, right), j
    # no turn, no sweep
    hl, hr = swing_hits(px, py, np.ones((1, 4), dtype=bool), np.array([0.0]), **kw)
    assert not hl[0] and not hr[0]


def _blocked_left_scan(ring, pillar):
    """Latched left, the left gap too narrow (a wall 0.5 m to the left), the right one wide: the blocked rule flips."""
    circles = [(0.8, 0.05, 0.15)] + ([(-0.157, 0.42, 0.09)] if pillar else [])
    return _scan(ring, [(-1.0, 0.5, 6.0, 0.5), (-1.0, -1.5, 6.0, -1.5)], circles)


@pytest.mark.parametrize("pillar,margin,flips", [(False, 0.05, True), (True, 0.05, False), (True, None, True)])
def test_no_flip_that_swings_the_rear_into_a_surface_beside_the_body(paper, pioneer, pillar, margin, flips):
    """Turning right from a left swerve swings the rear overhang left: refused while a pillar is there."""
    st = AvoidanceSettings(swing_margin=margin)
    av = Avoidance(paper, pioneer.sonar, lane=0.3125, settings=st, rear=0.301, front=0.21, half_width=0.2125)
    av.reset(1)
    av.side[:] = 1.0
    av.x_a[:] = 0.4  # well into a left swerve: the side is no longer re-decided, only the blocked rule flips it
    out = av.step(_blocked_left_scan(pioneer.sonar, pillar), np.zeros(1), 0.1)
    assert out["gap_left"][0] < 2 * 0.3125 <= out["gap_right"][0]
    assert (np.sign(out["psi"][0]) < 0) == flips
    assert bool(out["swing_refused"][0]) == (pillar and margin is not None)


@pytest.mark.parametrize("keep,turn", [(True, 1.0), (False, -1.0)])
def test_obstacle_beside_the_axis_is_passed_on_the_robots_side(paper, pioneer, keep, turn):
    """A bin wholly right of the axis, 0.3 m ahead: the wider gap beyond it is out of reach, the near side is kept."""
    st = AvoidanceSettings(keep_near=keep)
    av = Avoidance(paper, pioneer.sonar, lane=0.3125, settings=st, rear=0.301, front=0.21, half_width=0.2125)
    av.reset(1)
    # hall: left wall 0.9 m, right wall 1.9 m away; the bin's near surface at (0.30, -0.25)
    r = _scan(pioneer.sonar, [(-1.0, 0.9, 6.0, 0.9), (-1.0, -1.9, 6.0, -1.9)], [(0.45, -0.45, 0.2)])
    out = _side_after(av, r, steps=1)
    assert out["obstacle"][0]
    assert out["gap_right"][0] > out["gap_left"][0] + 0.1 and out["gap_left"][0] >= 2 * 0.3125 + 0.1
    assert np.sign(out["psi"][0]) == turn
    # far enough ahead to cross in front of it: the wider gap again
    av.reset(1)
    r_far = _scan(pioneer.sonar, [(-1.0, 0.9, 6.0, 0.9), (-1.0, -1.9, 6.0, -1.9)], [(2.1, -0.45, 0.2)])
    assert np.sign(_side_after(av, r_far, steps=1)["psi"][0]) in (-1.0, 0.0)


def test_wall_contact_closes_the_gap_beside_a_cabinet_against_the_wall():
    """free_gaps' contact test (an option, off by default): a corner echo at the face's depth at the wall bound."""
    from corridornav.design.stack.avoidance import free_gaps

    # a face seen square 0.85 m ahead (two points), the right wall bound 0.9 m away, an echo at (0.77, -0.90)
    ex = np.array([[0.856, 0.859, 0.77, 0.07]])
    ey = np.array([[-0.149, -0.035, -0.90, 0.37]])
    echo = np.ones((1, 4), dtype=bool)
    ob = np.array([[True, True, False, False]])
    lo = np.array([[-0.185, -0.127, -1.05, 0.36]])
    hi = np.array([[-0.112, 0.057, -0.86, 0.37]])
    cap = np.array([[1.5, 0.9]])
    gl, gr = free_gaps(ex, ey, echo, ob, 0.301, 0.5, cap, (lo, hi))
    assert gr[0] == pytest.approx(-0.185 + 0.90) and gl[0] == pytest.approx(0.37 - 0.057)
    gl_c, gr_c = free_gaps(ex, ey, echo, ob, 0.301, 0.5, cap, (lo, hi), contact=(0.2, 0.15))
    assert gr_c[0] == 0.0 and gl_c[0] == pytest.approx(gl[0])
    # a plane wall could have returned that echo (not a witness): no contact
    wit = np.array([[True, True, False, True]])
    assert free_gaps(ex, ey, echo, ob, 0.301, 0.5, cap, (lo, hi), contact=(0.2, 0.15), witness=wit)[1][0] == gr[0]
    # an echo at the wall but far behind the face's depth is no contact either
    ex2 = ex.copy()
    ex2[0, 2] = 0.2
    assert free_gaps(ex2, ey, echo, ob, 0.301, 0.5, cap, (lo, hi), contact=(0.2, 0.15))[1][0] > 0.5


@pytest.mark.parametrize("on", [True, False])
def test_target_speed_drives_a_robot_turned_across_the_corridor(paper, pioneer, on):
    """Option target_speed (on by default): while psi != 0, u follows the rotated target, not eq. (9)'s cos(phi)."""
    from types import SimpleNamespace

    from corridornav.design.stack.controller import Controller

    ctl = Controller(paper, pioneer, avoidance=AvoidanceSettings(target_speed=on))
    ctl.reset(2)
    x = np.array([[-0.2, np.radians(100.0)], [-0.2, np.radians(100.0)]])
    u_law = np.zeros(2)  # eq. (9): cos(phi) < 0 at 100 deg
    av = {"psi": np.array([0.3, 0.0]), "speed": np.ones(2)}
    u = ctl._speed(u_law, x, av, SimpleNamespace(turn=np.zeros(2)))
    expect = (paper.u_d - paper.k * 0.2) * np.cos(0.3) if on else 0.0
    assert u[0] == pytest.approx(expect) and u[1] == 0.0  # psi = 0: the law's speed, always


def test_new_avoidance_settings_bad_input():
    with pytest.raises(ValueError, match=r"AvoidanceSettings.swing_margin: expected None or a non-negative number in m, "
                                         r"got -0.1"):
        AvoidanceSettings(swing_margin=-0.1)
    with pytest.raises(ValueError, match=r"AvoidanceSettings.contact_depth: expected None or a non-negative number in m, "
                                         r"got nan"):
        AvoidanceSettings(contact_depth=float("nan"))
    with pytest.raises(TypeError, match=r"AvoidanceSettings.keep_near: expected a bool, got 1"):
        AvoidanceSettings(keep_near=1)


def test_a_surface_behind_the_footprint_at_the_obstacle_does_not_narrow_its_gap():
    """gap_window: a pillar beside the body (0.17 m ahead, 0.5 m left) and a cabinet face 0.98 m ahead. With the
    footprint's 0.511 m length, the pillar is behind the rear once the front reaches the face: the left gap runs to
    the wall bound (1.6 m); from the rear on (the legacy window) the pillar closes it to 0.33 m."""
    from corridornav.design.stack.avoidance import free_gaps

    ex = np.array([[0.98, 0.98, 0.17]])
    ey = np.array([[-0.05, 0.05, 0.48]])
    echo = np.ones((1, 3), dtype=bool)
    ob = np.array([[True, True, False]])
    hi = ey + 0.10
    cap = np.array([[1.6, 0.8]])
    gl_rear, gr_rear = free_gaps(ex, ey, echo, ob, 0.301, 0.5, cap, (ey - 0.10, hi))
    gl, gr = free_gaps(ex, ey, echo, ob, 0.301, 0.5, cap, (ey - 0.10, hi), behind=0.511)
    assert gl_rear[0] == pytest.approx(0.48 - 0.15) and gl[0] == pytest.approx(1.6 - 0.15)
    assert gr[0] == gr_rear[0] == pytest.approx(-0.15 + 0.8)
    # a surface within the footprint's length of the face still bounds the gap
    ex[0, 2] = 0.98 - 0.45
    assert free_gaps(ex, ey, echo, ob, 0.301, 0.5, cap, (ey - 0.10, hi), behind=0.511)[0][0] == pytest.approx(0.33)


def test_gap_window_settings_agree_between_backends(paper, pioneer):
    """The compiled stage and the numpy reference bound the gaps by the same window (either setting); a pillar
    beside the body narrows the left gap only in the legacy window."""
    scene = [(-1.0, 1.2, 6.0, 1.2), (-1.0, -0.8, 6.0, -0.8), (0.75, -0.8, 0.75, 0.0)]  # a face against the right wall
    r = _scan(pioneer.sonar, scene, [(0.05, 0.52, 0.2)])
    out = {}
    for window in ("footprint", "rear"):
        for backend in ("compiled", "reference"):
            av = Avoidance(paper, pioneer.sonar, lane=0.3125,
                           settings=AvoidanceSettings(gap_window=window, backend=backend), rear=0.301, front=0.21,
                           half_width=0.2125)
            av.reset(1)
            out[window, backend] = av.step(r, np.array([-0.35]), 0.1, bounds=np.array([[1.2, 0.8]]),
                                           heading=np.zeros(1))
        for key in ("gap_left", "gap_right", "psi", "x_a", "obstacle"):
            assert np.array_equal(out[window, "compiled"][key], out[window, "reference"][key]), (window, key)
    assert out["footprint", "reference"]["obstacle"][0]
    assert out["footprint", "reference"]["gap_left"][0] > 1.2 > 0.6 > out["rear", "reference"]["gap_left"][0]
    assert out["footprint", "reference"]["gap_right"][0] == out["rear", "reference"]["gap_right"][0]


def test_gap_window_is_validated():
    with pytest.raises(ValueError, match=r"AvoidanceSettings.gap_window: expected one of footprint, rear, got 'body'"):
        AvoidanceSettings(gap_window="body")


@pytest.mark.parametrize("reroute,flips", [(0.3, True), (None, False), (2.0, False)])
def test_a_latched_side_yields_to_a_much_wider_gap(paper, pioneer, reroute, flips):
    """reroute: well into a right swerve (the side no longer re-decided), an obstacle whose left gap is wider than
    its right one by more than ``reroute`` flips the side, although the right gap still fits the robot; without
    ``reroute`` (or with a larger one) the side is kept. Both backends agree."""
    r = _scan(pioneer.sonar, _hall(2.4), [(0.9, -0.3, 0.2)])
    out = {}
    for backend in ("compiled", "reference"):
        st = AvoidanceSettings(reroute=reroute, backend=backend)
        av = Avoidance(paper, pioneer.sonar, lane=0.3125, settings=st, rear=0.301, front=0.21, half_width=0.2125)
        av.reset(1)
        av.side[:] = -1.0
        av.x_a[:] = 0.4
        out[backend] = av.step(r, np.zeros(1), 0.1)
    for key in ("gap_left", "gap_right", "psi", "x_a", "swing_refused"):
        assert np.array_equal(out["compiled"][key], out["reference"][key]), key
    o = out["reference"]
    assert o["gap_right"][0] >= 2 * 0.3125 and o["gap_left"][0] > o["gap_right"][0] + 0.4
    assert o["gap_left"][0] < o["gap_right"][0] + 2.0
    assert (np.sign(o["psi"][0]) > 0) == flips


def test_reroute_keeps_the_side_for_a_gap_only_a_little_wider(paper, pioneer):
    """The obstacle 0.1 m nearer the axis: the left gap is wider by less than 0.3 m, the right swerve goes on."""
    r = _scan(pioneer.sonar, _hall(2.4), [(0.9, -0.2, 0.2)])
    av = Avoidance(paper, pioneer.sonar, lane=0.3125, settings=AvoidanceSettings(), rear=0.301, front=0.21,
                   half_width=0.2125)
    av.reset(1)
    av.side[:] = -1.0
    av.x_a[:] = 0.4
    o = av.step(r, np.zeros(1), 0.1)
    assert o["gap_right"][0] + 0.1 < o["gap_left"][0] < o["gap_right"][0] + 0.3
    assert np.sign(o["psi"][0]) < 0


def test_reroute_is_validated():
    for bad in (-0.1, math.nan, "0.3", True):
        with pytest.raises(ValueError, match=r"AvoidanceSettings.reroute: expected None or a non-negative number in m"):
            AvoidanceSettings(reroute=bad)
