import json
import math

import numpy as np
import pytest
from corridornav.design import Observation
from corridornav.design.stack.controller import Controller
from corridornav.design.stack.estimator import Estimator, EstimatorSettings
from corridornav.design.stack.interface import Mode

SIDE = {"left": (0, 15), "right": (7, 8)}


def _corridor(pioneer, y, width=1.4, n=1, left=True, right=True, front=None):
    """Readings of a robot at lateral offset y (heading along the corridor): side pairs, optional wall ahead (m from centre)."""
    ring = pioneer.sonar
    r = np.full((n, ring.n), ring.range_max)
    sy = np.abs(ring.poses[:, 1])
    if left:
        for i in SIDE["left"]:
            r[:, i] = width / 2 - y - sy[i]
    if right:
        for i in SIDE["right"]:
            r[:, i] = width / 2 + y - sy[i]
    if front is not None:
        for i in (3, 4):  # +-10 deg
            r[:, i] = (front - ring.poses[i, 0]) / math.cos(ring.poses[i, 2])
    return r


def _obs(r, k):
    return Observation(t=0.1 * k, ranges=r, fresh=np.ones(r.shape, bool), wheel_speeds=np.zeros((r.shape[0], 2)))


def test_estimate_is_a_frozen_record(pioneer):
    est = Estimator(pioneer)
    est.reset(2)
    e = est.step(_obs(_corridor(pioneer, 0.1, n=2), 0))
    assert e.x.shape == (2, 2) and e.P.shape == (2, 2, 2) and e.used.shape == (2, 2)
    np.testing.assert_allclose(e.x[:, 0], 0.1, atol=1e-3)  # x_tilde > 0 to the left of the centre line
    with pytest.raises(AttributeError):
        e.x = None


def test_fuzzy_product_from_the_valid_side_only(pioneer):
    """One wall lost (a door): the product is d_valid^2, not the range_max placeholder of the lost side (R1 ~ 1000)."""
    est = Estimator(pioneer)
    est.reset(1)
    e = est.step(_obs(_corridor(pioneer, 0.0, right=False), 0))
    assert e.sonar.side_valid["left"][0] and not e.sonar.side_valid["right"][0]
    prod = est._fuzzy_product(e.sonar)
    assert prod[0] == pytest.approx(e.sonar.d_left[0] ** 2)
    assert e.r1[0] < 5.0  # "small" product, small |diff|: the heading of the valid side is trusted
    # the old placeholder would have given the largest factor
    r1_old, _ = est.fuzzy(e.sonar.d_left * e.sonar.d_right, e.sonar.diff)
    assert r1_old[0] >= 30.0 > 6 * e.r1[0]


@pytest.mark.parametrize("limit,relocalises", [(30, True), (None, False)])
def test_x_tilde_relocalises_after_persistent_rejections(pioneer, limit, relocalises):
    """A confident estimate 0.35 m off (drift): the gate rejects the sonar's x_tilde, then accepts it after `limit` updates."""
    est = Estimator(pioneer, settings=EstimatorSettings(gate_reset_x=limit))
    est.reset(1, initial_state=np.array([[-0.1, 0.0]]))
    for k in range(30):
        est.step(_obs(_corridor(pioneer, -0.1, width=1.6), k))
    assert est.x[0, 0] == pytest.approx(-0.1, abs=0.005)
    e = None
    for k in range(30, 80):
        e = est.step(_obs(_corridor(pioneer, -0.45, width=1.6), k))
    assert e.sonar.z[0, 0] == pytest.approx(-0.45, abs=1e-9)
    if relocalises:
        assert est.x[0, 0] == pytest.approx(-0.45, abs=0.01)
    else:
        assert est.x[0, 0] == pytest.approx(-0.1, abs=0.02)


def test_box_beside_the_robot_does_not_move_x_tilde(pioneer):
    """The corridor seen 0.6 m narrower (a box beside the robot): that pair is dropped, the heading comes from the other."""
    est = Estimator(pioneer)
    est.reset(1)
    for k in range(20):
        est.step(_obs(_corridor(pioneer, 0.0, width=2.4), k))
    r = _corridor(pioneer, 0.0, width=2.4)
    r[0, list(SIDE["left"])] -= 0.6
    e = est.step(_obs(r, 20))
    assert not e.sonar.side_valid["left"][0] and e.sonar.side_valid["right"][0]
    # x_tilde from the right wall and the tracked width alone (the box's side would have put it at +0.3 m)
    assert e.sonar.valid[0].tolist() == [True, True] and e.used[0].tolist() == [True, True]
    assert e.sonar.x_tilde[0] == pytest.approx(0.0, abs=1e-6)
    assert est.x[0, 0] == pytest.approx(0.0, abs=0.005)


def test_x_tilde_from_one_wall_past_an_opening(pioneer):
    """The left wall opens (a branch) while the estimate is 0.1 m off: the right wall and the width pull it back."""
    finals = {}
    for one_sided in (True, False):
        est = Estimator(pioneer, settings=EstimatorSettings(one_sided_x=one_sided))
        est.reset(1)
        for k in range(20):
            est.step(_obs(_corridor(pioneer, 0.0, width=1.4), k))
        est.filter.y = est.filter.y + est.filter.Y @ np.array([0.1, 0.0])  # a 0.1 m bias, as after a narrowing
        assert est.x[0, 0] == pytest.approx(0.1, abs=1e-3)
        for k in range(20, 60):
            e = est.step(_obs(_corridor(pioneer, 0.0, width=1.4, left=False), k))
        assert not e.sonar.side_valid["left"][0]
        assert e.sonar.valid[0, 0] == one_sided and e.used[0, 0] == one_sided
        finals[one_sided] = est.x[0, 0]
    assert finals[False] == pytest.approx(0.1, abs=1e-3)  # dead reckoning keeps the bias
    assert finals[True] < 0.09  # the one-sided fixes move it toward the truth (a confident prior: slowly)


def test_lone_pair_nearer_than_the_wall_is_not_the_wall(pioneer):
    """One pair valid and 0.5 m nearer than the wall the estimate expects (a bin beside a swerving robot): not used."""
    est = Estimator(pioneer)
    est.reset(1)
    for k in range(20):
        est.step(_obs(_corridor(pioneer, 0.0, width=2.4), k))
    r = _corridor(pioneer, 0.0, width=2.4, right=False)
    r[0, list(SIDE["left"])] -= 0.5
    r[0, SIDE["left"][0]] += 0.02  # the bin's face is not parallel: a heading of ~ -6 deg
    e = est.step(_obs(r, 20))
    assert not e.used[0].any()
    assert est.x[0, 1] == pytest.approx(0.0, abs=0.005)
    # the same pair at the wall's distance is used
    r = _corridor(pioneer, 0.0, width=2.4, right=False)
    e = est.step(_obs(r, 21))
    assert e.used[0, 1]


def _junction_scene(pioneer, k, left, right, rear_delay=2):
    """The walls of the open sides end front to rear: the front transducer of a pair loses its wall at k = 20, the
    rear one ``rear_delay`` periods later (0.23 m between them on a Pioneer, 0.8 s at 0.3 m/s); a wall ahead at 1.1 m."""
    r = _corridor(pioneer, 0.0, front=1.1)
    for side, keep in (("left", left), ("right", right)):
        if not keep:
            front_t, rear_t = SIDE[side]
            r[0, front_t] = pioneer.sonar.range_max
            if k >= 20 + rear_delay:
                r[0, rear_t] = pioneer.sonar.range_max
    return r


@pytest.mark.parametrize("left,right,branch,turn", [(False, True, "right", 1.0), (True, False, "left", -1.0),
                                                    (False, False, "right", -1.0), (False, False, "left", 1.0)])
def test_junction_switch(pioneer, left, right, branch, turn):
    """Corridor mode: a wall ahead with a side open switches to the branch (L-turn: the open side; T: `branch`)."""
    est = Estimator(pioneer, settings=EstimatorSettings(branch=branch))
    est.reset(1)
    for k in range(20):
        e = est.step(_obs(_corridor(pioneer, 0.0), k))
        assert not e.switched[0]
    for k in range(20, 30):
        e = est.step(_obs(_junction_scene(pioneer, k, left, right), k))
        if e.switched[0]:
            break
    assert e.switched[0] and e.turn[0] == turn
    assert e.x[0, 1] == pytest.approx(-turn * math.pi / 2, abs=0.05)
    assert e.x[0, 0] == pytest.approx(turn * (1.1 - 0.7), abs=0.02)  # x_tilde = turn (d_front - W/2)


@pytest.mark.parametrize("backend", ["compiled", "reference"])
@pytest.mark.parametrize("heading,relocalises", [(1.5, False), (0.6, True)])
def test_no_relocalisation_beyond_the_pairs_heading_range(pioneer, backend, heading, relocalises):
    """Persistently rejected fixes relocalise the heading only where the pairs can measure it: a robot the odometry
    confidently puts at 86 deg to the corridor has its pairs on another surface (a cabinet's face gave phi ~ 0)."""
    est = Estimator(pioneer, settings=EstimatorSettings(backend=backend))
    est.reset(1)
    for k in range(30):
        est.step(_obs(_corridor(pioneer, 0.0), k))
    est.filter.y = np.einsum("nij,nj->ni", est.filter.Y, np.array([[0.0, heading]]))
    moved = False
    for k in range(30, 50):
        e = est.step(_obs(_corridor(pioneer, 0.0), k))
        moved |= bool(e.relocalised[0, 1])
    assert moved == relocalises
    assert (abs(est.x[0, 1]) < 0.1) == relocalises


@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_after_a_junction_a_lone_pair_does_not_reacquire(pioneer, backend):
    """After a junction switch the sonar is re-acquired on a two-sided fix only: a lone pair can still see the old
    corridor's wall or its end at a slant (a T-junction taken early with a sonar fault: the first, ungated fix set
    the heading 20 deg off and the robot drove into the far wall)."""
    est = Estimator(pioneer, settings=EstimatorSettings(branch="right", backend=backend))
    est.reset(1)
    for k in range(20):
        est.step(_obs(_corridor(pioneer, 0.0), k))
    for k in range(20, 30):
        e = est.step(_obs(_junction_scene(pioneer, k, False, False), k))
        if e.switched[0]:
            break
    assert e.switched[0]
    # the robot has turned into the branch: heading estimate near 0 (set directly; the wheels do not move here)
    est.filter.y = np.einsum("nij,nj->ni", est.filter.Y, np.array([[0.0, 0.05]]))
    lone = _corridor(pioneer, 0.1, left=False)
    e = est.step(_obs(lone, 31))
    assert not e.used[0].any() and est._await_new_wall[0]
    e = est.step(_obs(_corridor(pioneer, 0.1), 32))
    assert e.used[0].any() and not est._await_new_wall[0]


@pytest.mark.parametrize("backend", ["compiled", "reference"])
@pytest.mark.parametrize("outer", ["right", None])
def test_junction_with_both_pairs_blind(pioneer, outer, backend):
    """Both side pairs lose their walls in one firing (a side-sonar fault, no wall end seen) before a wall ahead: an
    L-turn whose outer wall a diagonal transducer sees running on ahead turns to the other side (before: the
    blind wall side was taken for the `branch`); with no wall running on (a T) the `branch` is taken."""
    est = Estimator(pioneer, settings=EstimatorSettings(branch="right", backend=backend))
    assert est.backend == backend
    est.reset(1)
    for k in range(20):
        est.step(_obs(_corridor(pioneer, 0.0), k))
    blind = _corridor(pioneer, 0.0, left=False, right=False, front=1.1)
    if outer == "right":
        for i in (5, 6):  # -30, -50 deg: the right wall 0.7 m to the right runs on to the wall ahead
            beta, y0 = pioneer.sonar.poses[i, 2], pioneer.sonar.poses[i, 1]
            blind[0, i] = (0.7 + y0) / -math.sin(beta)
    for k in range(20, 30):
        e = est.step(_obs(blind, k))
        if e.switched[0]:
            break
    assert e.switched[0] and e.turn[0] == (1.0 if outer == "right" else -1.0)


@pytest.mark.parametrize("backend", ["compiled", "reference"])
def test_wall_end_needs_the_rear_transducer_to_fire_again(pioneer, backend):
    """A pair's wall is seen to end only when the rear transducer, fired after the front one lost it, still sees it."""
    est = Estimator(pioneer, settings=EstimatorSettings(backend=backend))
    assert est.backend == backend
    est.reset(1)
    for k in range(10):
        est.step(_obs(_corridor(pioneer, 0.0), k))
    front_t, rear_t = SIDE["left"]
    r = _corridor(pioneer, 0.0)
    r[0, front_t] = pioneer.sonar.range_max
    fresh = np.zeros((1, pioneer.sonar.n), bool)
    fresh[0, front_t] = True
    est.step(Observation(t=1.0, ranges=r, fresh=fresh, wheel_speeds=np.zeros((1, 2))))
    assert not est._ended["left"][0]  # the rear reading is the held one
    blind = r.copy()
    blind[0, rear_t] = pioneer.sonar.range_max
    fresh = np.zeros((1, pioneer.sonar.n), bool)
    fresh[0, rear_t] = True
    est.step(Observation(t=1.1, ranges=blind, fresh=fresh, wheel_speeds=np.zeros((1, 2))))
    est.step(Observation(t=1.2, ranges=r, fresh=fresh, wheel_speeds=np.zeros((1, 2))))
    assert not est._ended["left"][0]  # the rear one lost it too (a blinded pair), then came back: no end
    est.step(Observation(t=1.3, ranges=_corridor(pioneer, 0.0), fresh=np.ones((1, 16), bool), wheel_speeds=np.zeros((1, 2))))
    fresh = np.zeros((1, pioneer.sonar.n), bool)
    fresh[0, front_t] = True
    est.step(Observation(t=1.4, ranges=r, fresh=fresh, wheel_speeds=np.zeros((1, 2))))
    fresh = np.zeros((1, pioneer.sonar.n), bool)
    fresh[0, rear_t] = True
    est.step(Observation(t=1.5, ranges=r, fresh=fresh, wheel_speeds=np.zeros((1, 2))))
    assert est._ended["left"][0]  # front lost, rear fired again and still sees the wall: an end


def test_no_junction_without_a_wall_ahead_or_when_a_side_is_merely_a_door(pioneer):
    est = Estimator(pioneer)
    est.reset(1)
    for k in range(20):
        est.step(_obs(_corridor(pioneer, 0.0), k))
    for k in range(20, 40):  # an open door on the left, nothing ahead
        e = est.step(_obs(_corridor(pioneer, 0.0, left=False), k))
        assert not e.switched[0]
    for k in range(40, 60):  # a box ahead, both walls present
        e = est.step(_obs(_corridor(pioneer, 0.0, front=0.9), k))
        assert not e.switched[0]


def test_mode_type_and_settings_errors(pioneer, paper):
    assert Mode.parse("wall-left").side == "left" and Mode.CORRIDOR.away == 0.0
    with pytest.raises(ValueError, match=r"Estimator.mode: expected one of corridor, wall-left, wall-right, got 'hall'"):
        Estimator(pioneer, "hall")
    with pytest.raises(ValueError, match=r"EstimatorSettings.kind: expected one of fuzzy, fixed, sonar, odometry, got 'kalman'"):
        EstimatorSettings(kind="kalman")
    with pytest.raises(ValueError, match=r"EstimatorSettings.junction_reach: expected a positive number in m, got -1"):
        EstimatorSettings(junction_reach=-1)
    with pytest.raises(ValueError, match=r"EstimatorSettings.branch: expected one of right, left, straight, got 'up'"):
        EstimatorSettings(branch="up")
    with pytest.raises(TypeError, match=r"Controller: unexpected keyword 'gatee'"):
        Controller(paper, pioneer, gatee=0.5)
    with pytest.raises(ValueError, match=r"Controller.gate: expected a probability in \(0, 1\) or None, got 2"):
        Controller(paper, pioneer, gate=2)
    ctl = Controller(paper, pioneer, mode=Mode.WALL_RIGHT, d_wall=0.5, corner_distance=0.8, branch="left")
    assert ctl.settings.corner_distance == 0.8 and ctl.settings.branch == "left" and ctl.mode is Mode.WALL_RIGHT


def test_simulate_json_carries_estimator_errors(tmp_path):
    from corridornav.cli import main

    out = tmp_path / "run.json"
    code = main(["simulate", "--scenario", "paper-corridor-clear", "--duration", "4", "--seed", "1", "--json", str(out)])
    assert code == 0
    est = json.loads(out.read_text())["estimator"]
    assert set(est) >= {"rms_x_tilde", "rms_phi", "anees", "nees_in_95", "periods", "method"}
    assert 0 <= est["rms_x_tilde"] < 0.1 and est["periods"] in (40, 41) and 0 < est["anees"] < 50


@pytest.mark.parametrize("p", [0.9, 0.99, 0.9999])
def test_gate_threshold_is_the_chi_square_quantile(pioneer, p):
    """The gate's threshold (no scipy on the robot) equals scipy's chi-square(1) quantile."""
    from scipy.stats import chi2

    est = Estimator(pioneer, settings=EstimatorSettings(gate=p))
    assert est._threshold == pytest.approx(float(chi2.ppf(p, 1)), rel=1e-12)
