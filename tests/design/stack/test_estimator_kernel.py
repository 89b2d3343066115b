"""The compiled period of the estimator (design/stack/_estimator_kernels.py) equals its numpy reference.

``EstimatorSettings(backend="reference")`` runs the numpy implementation (the oracle), ``"compiled"`` (the default)
the numba kernel. Two checks, each able to fail:

- random scenes: both estimators step on the same observations (corridor and wall modes, every estimator kind, gate
  on and off, each branch policy, two rings) and every field of every ``Estimate`` and every piece of internal state
  agree to 1e-12 each period; the scenes are built so that the gate rejects and relocalises, sides open, foreign
  surfaces appear and the corner, junction and side switches fire (asserted, so a generator that stopped reaching a
  branch would fail);
- whole closed-loop runs of the built-in scenarios with the deployed ``Controller``: every ``Command.info`` field of
  every period (estimates, covariances, masks, avoidance, commands) and every recorded trace agree to 1e-12 (on this
  machine they agree bit for bit; a divergence from last-bit differences would grow and show here).
"""

import math
from dataclasses import fields

import numpy as np
import pytest
from corridornav.design import Observation, load_robot
from corridornav.design.stack.controller import Controller
from corridornav.design.stack.estimator import Estimate, Estimator, EstimatorSettings
from corridornav.design.stack.fuzzy import FuzzyCovariance
from corridornav.design.stack.sonar_state import SonarState
from corridornav.sim import simulate
from hypothesis import given, settings
from hypothesis import strategies as st

from corridornav import load_gains

TOL = {"rtol": 1e-12, "atol": 1e-12}
STATE = ("_age", "_interval", "_held", "_held_P", "_rejects", "_locked", "_await_new_wall", "_turn", "_width", "_wide",
         "_follow", "_lost", "_ended_k", "_gone_k", "_broke_k")


def _same(a, b, what):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, what
    if a.dtype.kind == "f":
        np.testing.assert_allclose(a, b, err_msg=what, **TOL)
    else:
        np.testing.assert_array_equal(a, b, err_msg=what)


def _same_estimate(a: Estimate, b: Estimate, k: int) -> None:
    for f in fields(Estimate):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if isinstance(va, SonarState):
            for g in fields(SonarState):
                ga, gb = getattr(va, g.name), getattr(vb, g.name)
                if isinstance(ga, dict):
                    for side in ga:
                        _same(ga[side], gb[side], f"period {k}: sonar.side_valid[{side}]")
                elif ga is not None or gb is not None:
                    _same(ga, gb, f"period {k}: sonar.{g.name}")
        else:
            _same(va, vb, f"period {k}: {f.name}")


def _same_state(a: Estimator, b: Estimator, k: int) -> None:
    for name in STATE:
        _same(getattr(a, name), getattr(b, name), f"period {k}: {name}")
    for side in ("left", "right"):
        _same(a._open[side], b._open[side], f"period {k}: _open[{side}]")
    for name in ("y", "Y", "y_pred", "Y_pred"):
        _same(getattr(a.filter, name), getattr(b.filter, name), f"period {k}: filter.{name}")


def _scene(ring, rng, state, width, feat, d_front):
    """Readings of N robots in corridors of ``width`` (N,) at ``state`` (N, 2) = (y, phi), with gross faults.

    ``feat`` (N, 3) bool: the left side open, the right side open, a wall ahead at ``d_front`` (N,) m, square to the
    path (a door, a branch, a corner, a junction's far wall).
    """
    n = state.shape[0]
    r = np.full((n, ring.n), ring.range_max)
    sx, sy, beta = ring.poses[:, 0], np.abs(ring.poses[:, 1]), ring.poses[:, 2]
    y, phi = state[:, :1], state[:, 1:]
    side = np.abs(np.abs(np.angle(np.exp(1j * beta))) - math.pi / 2) < math.radians(30)
    left, right = side & (beta > 0), side & (beta < 0)
    r = np.where(left & ~feat[:, :1], width[:, None] / 2 - y - sx * np.sin(phi) - sy * np.cos(phi), r)
    r = np.where(right & ~feat[:, 1:2], width[:, None] / 2 + y + sx * np.sin(phi) - sy * np.cos(phi), r)
    front = np.abs(np.angle(np.exp(1j * beta))) <= math.radians(20)
    r = np.where(front & feat[:, 2:], (d_front[:, None] - sx) / np.cos(beta), r)
    # readings lost, echoes of something else, never-read transducers
    r = np.where(rng.random(r.shape) < 0.04, rng.uniform(0.0, 3.0, r.shape), r)
    r = np.where(rng.random(r.shape) < 0.03, ring.range_max, r)
    r = np.where(rng.random(r.shape) < 0.02, np.nan, r)
    return np.clip(r, 0.0, ring.range_max)


def _features(rng, feat, d_front):
    """Openings and walls ahead that last a few periods (the junction switch needs an opening held a firing cycle)."""
    on = np.where(feat, rng.random(feat.shape) > 0.1, rng.random(feat.shape) < 0.04)
    started = on[:, 2] & ~feat[:, 2]
    d_front = np.where(started, rng.uniform(0.4, 1.4, feat.shape[0]), np.maximum(d_front - 0.03, 0.25))
    return on, d_front


def _drive(rng, state, n, limit):
    """Random walk of the true state with occasional jumps (drift, a new wall): the gate's rejections; |phi| <= limit."""
    state = state + rng.normal(0.0, [0.005, 0.01], (n, 2))
    jump = rng.random((n, 1)) < 0.02
    state = np.where(jump, state + rng.uniform(-0.3, 0.3, (n, 2)), state)
    return np.clip(state, [-0.45, -limit], [0.45, limit])


CASES = {
    "corridor": ("pioneer-2dx", "corridor", None, {}, ("rejected", "relocalised", "switched", "one_sided")),
    "corridor-left-product-paper": ("pioneer-2dx", "corridor", None, {"branch": "left", "scheme": "paper"},
                                    ("rejected", "switched")),
    "corridor-fixed-no-gate": ("pioneer-2dx", "corridor", None, {"kind": "fixed", "gate": None}, ("switched",)),
    "corridor-sonar": ("pioneer-2dx", "corridor", None, {"kind": "sonar"}, ()),
    "corridor-odometry-straight": ("pioneer-2dx", "corridor", None,
                                   {"kind": "odometry", "branch": "straight", "one_sided_x": False}, ()),
    "wall-left": ("pioneer-2dx", "wall-left", 0.5, {}, ("rejected", "relocalised", "switched", "follow_flip")),
    "wall-right-one-side": ("pioneer-2dx", "wall-right", 0.6, {"side_switch": False, "gate_reset": None},
                            ("rejected", "switched")),
    "wall-left-sonar": ("pioneer-2dx", "wall-left", 0.5, {"kind": "sonar"}, ()),
    # turning right away from the followed wall, which the pair loses past 45 deg: the fallback switch
    "wall-left-turning": ("pioneer-2dx", "wall-left", 0.5, {}, ("switched",)),
    "front8-corridor": ("front8-generic", "corridor", None, {}, ("rejected", "switched")),
    "front8-wall-right": ("front8-generic", "wall-right", 0.5, {}, ("switched", "follow_flip")),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_period_equals_reference_on_random_scenes(case):
    robot_name, mode, d_wall, kw, expect = CASES[case]
    robot = load_robot(robot_name)
    fuzzy_kw = {"tnorm": "product"} if "product" in case else {}
    ests = []
    for backend in ("reference", "compiled"):
        st = EstimatorSettings(backend=backend, **kw)
        fz = FuzzyCovariance(**fuzzy_kw) if fuzzy_kw else None
        ests.append(Estimator(robot, mode, d_wall, st, fz))
    ref, comp = ests
    assert (ref.backend, comp.backend) == ("reference", "compiled")
    rng = np.random.default_rng(sum(map(ord, case)))
    n, steps = 48, 90
    width = rng.choice([1.4, 1.6, 2.0], n)
    state = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.2, 0.2, n)])
    x0 = state[:, :2] + rng.normal(0.0, 0.05, (n, 2))
    for est in ests:
        est.reset(n, x0)
    feat, d_front = np.zeros((n, 3), bool), np.ones(n)
    seen = {"rejected": 0, "relocalised": 0, "switched": 0, "one_sided": 0, "follow_flip": 0}
    follow = ref._follow.copy()
    for k in range(steps):
        wheels = rng.uniform(0.0, 0.4, (n, 2))
        if case.endswith("turning"):  # the heading follows a steady right turn past the pair's limit
            wheels[:, 1] = wheels[:, 0] - 0.1
            state[:, 1] -= 0.1 / robot.track_width * 0.1
        state = _drive(rng, state, n, limit=2.0 if case.endswith("turning") else 0.6)
        feat, d_front = _features(rng, feat, d_front)
        r = _scene(robot.sonar, rng, state, width, feat, d_front)
        obs = Observation(t=0.1 * k, ranges=r, fresh=rng.random(r.shape) < 0.6, wheel_speeds=wheels)
        a, b = ref.step(obs), comp.step(obs)
        _same_estimate(a, b, k)
        _same_state(ref, comp, k)
        _same(ref.x, comp.x, f"period {k}: Estimator.x")
        _same(ref.P, comp.P, f"period {k}: Estimator.P")
        seen["rejected"] += int(a.rejected.sum())
        seen["relocalised"] += int(a.relocalised.sum())
        seen["switched"] += int(a.switched.sum())
        seen["one_sided"] += int((a.sonar.valid[:, 0] & (a.sonar.side_valid["left"] ^ a.sonar.side_valid["right"])).sum())
        seen["follow_flip"] += int((a.follow != follow).sum())  # the side switch or a convex corner
        follow = a.follow
    for event in expect:  # the scenes reach the branches this case is about
        assert seen[event] > 0, f"{case}: no {event} in {steps} periods of {n} robots ({seen})"


GAINS = load_gains("paper")


def _factory(backend, made):
    def make(gains, robot, sc):
        ctl = Controller(gains, robot, mode=sc.mode, d_wall=sc.d_wall if sc.mode != "corridor" else None,
                         branch=sc.branch, record=True, backend=backend)
        made.append(ctl)
        return ctl
    return make


@pytest.mark.parametrize("scenario,seed", [("cluttered", 0), ("cluttered", 3), ("l-turn", 1), ("t-junction", 2),
                                           ("paper-wall-following", 0), ("paper-wall-following", 4),
                                           ("paper-corridor", 5)])
def test_compiled_estimator_equals_reference_over_whole_runs(pioneer, scenario, seed):
    """Every period's ``Command.info`` and every recorded trace of a closed-loop run agree (the deployed stack)."""
    runs, made = {}, {}
    for backend in ("reference", "compiled"):
        made[backend] = []
        runs[backend] = simulate(scenario, pioneer, GAINS, seed=seed, controller=_factory(backend, made[backend]))
    a, b = runs["reference"], runs["compiled"]
    assert a.status == b.status
    for name in ("t", "pose", "state", "estimate", "u", "omega", "saturated", "odometry", "ranges", "fresh"):
        ta, tb = getattr(a, name), getattr(b, name)
        assert np.asarray(ta).shape == np.asarray(tb).shape, name
        np.testing.assert_allclose(ta, tb, err_msg=name, equal_nan=True, **TOL)
    [ca], [cb] = made["reference"], made["compiled"]
    assert ca.estimator_obj.backend == "reference" and cb.estimator_obj.backend == "compiled"
    assert len(ca.history) == len(cb.history) > 100
    for k, (ha, hb) in enumerate(zip(ca.history, cb.history, strict=True)):
        assert ha.keys() == hb.keys()
        for key in ha:
            _same(ha[key], hb[key], f"period {k}: info[{key!r}]")


def test_backend_is_validated_and_reported(pioneer):
    with pytest.raises(ValueError, match=r"EstimatorSettings\.backend: expected one of compiled, reference, got 'gpu'"):
        EstimatorSettings(backend="gpu")
    with pytest.raises(ValueError, match=r"Controller\.backend: expected one of compiled, reference, got 'gpu'"):
        Controller(GAINS, pioneer, backend="gpu")
    assert Estimator(pioneer).backend == "compiled"
    assert Estimator(pioneer, settings=EstimatorSettings(backend="reference")).backend == "reference"
    # a ring without one side pair per side has no closed form: the general fit runs, in numpy
    ring24 = load_robot("ring24-generic")
    est = Estimator(ring24)
    assert est.backend == "reference"
    est.reset(1)
    r = np.full((1, ring24.sonar.n), 5.0)
    e = est.step(Observation(t=0.0, ranges=r, fresh=np.ones_like(r, bool), wheel_speeds=np.zeros((1, 2))))
    assert np.all(np.isfinite(e.x))


@pytest.mark.parametrize("bad,match", [
    ({"ranges": -1.0}, r"Observation\.ranges: expected ranges >= 0 m \(NaN for never read\), got -1\.0 at robot 1, "
                       r"transducer 3"),
    ({"ranges": np.inf}, r"Observation\.ranges: expected finite ranges \(range_max = 5\.0 m for no echo\), got inf at "
                         r"robot 1, transducer 3"),
    ({"wheels": np.nan}, r"Observation\.wheel_speeds: expected finite wheel speeds in m/s, got \[nan, 0\.3\] for robot 1"),
    ({"shape": (2, 15)}, r"Observation\.ranges: expected shape \(2, 16\)"),
    ({"fresh": (2, 15)}, r"Observation\.fresh: expected shape \(2, 16\) like ranges, got shape \(2, 15\)"),
])
def test_bad_observations_raise_the_same_errors_on_both_backends(pioneer, bad, match):
    """The compiled backend's one-pass check defers to the full checks, so a bad observation is named the same way."""
    r = np.full(bad.get("shape", (2, 16)), 1.0)
    wheels = np.full((2, 2), 0.3)
    if "ranges" in bad:
        r[1, 3] = bad["ranges"]
    if "wheels" in bad:
        wheels[1, 0] = bad["wheels"]
    fresh = np.ones(bad.get("fresh", r.shape), bool)
    for backend in ("compiled", "reference"):
        est = Estimator(pioneer, settings=EstimatorSettings(backend=backend))
        est.reset(2)
        with pytest.raises(ValueError, match=match):
            est.step(Observation(t=0.0, ranges=r, fresh=fresh, wheel_speeds=wheels))


def test_plain_lists_and_other_dtypes_run_the_full_checks(pioneer):
    """Input the one-pass check does not take (lists, float32, int fresh) is converted as the reference converts it."""
    r = np.full((1, 16), 5.0)
    r[0, [0, 15, 7, 8]] = 0.564
    obs = [Observation(t=0.0, ranges=r.tolist(), fresh=np.ones((1, 16), int), wheel_speeds=[[0.3, 0.3]]),
           Observation(t=0.1, ranges=r.astype(np.float32), fresh=np.ones((1, 16), bool),
                       wheel_speeds=np.full((1, 2), 0.3, np.float32))]
    ests = [Estimator(pioneer, settings=EstimatorSettings(backend=b)) for b in ("reference", "compiled")]
    for est in ests:
        est.reset(1)
    for k, o in enumerate(obs):
        _same_estimate(ests[0].step(o), ests[1].step(o), k)


_READING = st.one_of(st.floats(0.0, 6.0), st.just(float("nan")), st.just(5.0), st.just(0.564))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(_READING, min_size=16, max_size=16), min_size=1, max_size=4),
       st.lists(st.booleans(), min_size=16, max_size=16), st.floats(-0.6, 0.6), st.floats(-0.6, 0.6),
       st.sampled_from(["corridor", "wall-left", "wall-right"]))
def test_any_readings_give_the_same_finite_estimate(rows, fresh, v_l, v_r, mode):
    """Whatever the readings (NaN, no echo, below range_min, a consistent pair), both backends agree and stay finite."""
    robot = load_robot("pioneer-2dx")
    ests = [Estimator(robot, mode, None if mode == "corridor" else 0.5, EstimatorSettings(backend=b))
            for b in ("reference", "compiled")]
    for est in ests:
        est.reset(1)
    for k, row in enumerate(rows):
        r = np.minimum(np.array([row]), robot.sonar.range_max)
        obs = Observation(t=0.1 * k, ranges=r, fresh=np.array([fresh]), wheel_speeds=np.array([[v_l, v_r]]))
        a, b = ests[0].step(obs), ests[1].step(obs)
        _same_estimate(a, b, k)
        assert np.all(np.isfinite(b.x)) and np.all(np.isfinite(b.P))


@pytest.mark.parametrize("mode,d_wall", [("corridor", None), ("wall-right", 0.5)])
def test_controller_info_equal_on_random_scenes(mode, d_wall):
    """The deployed Controller on the random scenes: commands and every ``Command.info`` field (NEES included)."""
    robot = load_robot("pioneer-2dx")
    ctls = [Controller(GAINS, robot, mode, d_wall, backend=b) for b in ("reference", "compiled")]
    rng = np.random.default_rng(12)
    n = 32
    width = rng.choice([1.4, 1.6], n)
    state = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.2, 0.2, n)])
    for ctl in ctls:
        ctl.reset(n, state)
    feat, d_front = np.zeros((n, 3), bool), np.ones(n)
    for k in range(60):
        state = _drive(rng, state, n, limit=0.6)
        feat, d_front = _features(rng, feat, d_front)
        r = _scene(robot.sonar, rng, state, width, feat, d_front)
        obs = Observation(t=0.1 * k, ranges=r, fresh=rng.random(r.shape) < 0.6,
                          wheel_speeds=rng.uniform(0.0, 0.4, (n, 2)), true_state=state.copy())
        a, b = ctls[0].step(obs), ctls[1].step(obs)
        for name in ("u", "omega", "saturated"):
            _same(getattr(a, name), getattr(b, name), f"period {k}: Command.{name}")
        assert a.info.keys() == b.info.keys() and "nees" in a.info
        for key in a.info:
            _same(a.info[key], b.info[key], f"period {k}: info[{key!r}]")
