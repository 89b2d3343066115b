"""The compiled period of the avoidance (design/stack/_avoidance_kernels.py) equals its numpy reference.

``AvoidanceSettings(backend="reference")`` runs the numpy implementation (the oracle), ``"compiled"`` (the default)
the numba stages. Three checks, each able to fail:

- random scenes: both avoidances step on the same readings, estimates, motions, imposed sides and wall bounds (both
  policies, every option of the free-space policy) and every output and every piece of internal state (``x_a``, the
  side, the memory, its ages and extents, the stuck timer, the commitment) agree each period; the scenes
  are checked to reach the branches (remembered points that push, refused flips, the governor, commitments, side
  flips, wall contacts), so a generator that stopped reaching one would fail;
- any readings (hypothesis): NaN, no echo, below range_min, short and long, both backends agree;
- whole closed-loop runs of the built-in scenarios with the deployed ``Controller`` (corridor and both wall modes,
  the physical and the legacy sonar model, the legacy avoidance policy): every ``Command.info`` field of every period
  and every recorded trace agree.

Agreement is asserted to the last bit (stricter than 1e-12; see ``_same``).
"""

import dataclasses
import math

import numpy as np
import pytest
from corridornav.design import Observation, load_robot
from corridornav.design.stack.avoidance import Avoidance, AvoidanceSettings
from corridornav.design.stack.controller import Controller
from corridornav.sim import simulate
from corridornav.sim.runner import SimOptions
from corridornav.sim.sonar import SonarOptions
from hypothesis import given, settings
from hypothesis import strategies as st

from corridornav import load_gains

STATE = ("x_a", "side", "_stuck", "_committed", "_mx", "_my", "_mem", "_age", "_mlo", "_mhi")
GAINS = load_gains("paper")
#: The random scenes' gains: K != 1 and a/K != 0.5 so that no division or product by a unit hides an order of operations.
SCENE_GAINS = GAINS.replace(K=1.25, a=0.6, B=0.4)


def _same(a, b, what):
    """Equal to the last bit (NaN equal to NaN): stricter than the 1e-12 asked, and what the kernels are built for
    (the reference's order of operations, numpy's values where an elementary function differs); a tolerance would
    let a stage that sums in another order, or takes numba's ``atan2``, pass."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype, what
    np.testing.assert_array_equal(a, b, err_msg=what)


def _pair(robot, gains=SCENE_GAINS, **kw):
    """A reference and a compiled avoidance with the Controller's geometry (lane, footprint)."""
    fp = np.asarray(robot.footprint)
    out = []
    for backend in ("reference", "compiled"):
        s = AvoidanceSettings(backend=backend, lane=robot.half_width + 0.10, **kw)
        out.append(Avoidance(gains, robot.sonar, settings=s, rear=float(-fp[:, 0].min()), front=float(fp[:, 0].max()),
                             half_width=float(robot.half_width)))
    assert [a.backend for a in out] == ["reference", "compiled"]
    return out


def _scene(ring, rng, n, obstacle, walls, pillar):
    """Readings of N robots: walls beside them, an obstacle ahead, clutter.

    ``obstacle`` (N, 2): its (distance, lateral), m, seen by the transducers whose axis passes within 0.2 m of it
    (some lose it, as a specular target does); ``walls`` (N, 2): the walls' lateral distances left and right, m;
    ``pillar`` (N,): the robots whose obstacle is a pillar beside the axis seen by one diagonal pair (the keep-near
    rule's case: ``walls`` then leave more room on the pillar's far side). Surfaces beside the body come and go.
    """
    sx, sy, beta = ring.poses.T
    r = np.full((n, ring.n), ring.range_max)
    side = np.abs(np.abs(beta) - math.pi / 2) < math.radians(30)
    wall = np.where(beta > 0, walls[:, :1], walls[:, 1:]) - np.abs(sy)
    r = np.where(side[None, :], wall + rng.normal(0.0, 0.02, (n, ring.n)), r)
    ox, oy = obstacle[:, :1], obstacle[:, 1:]
    along = (ox - sx) * np.cos(beta) + (oy - sy) * np.sin(beta)
    off = np.abs(-(ox - sx) * np.sin(beta) + (oy - sy) * np.cos(beta))
    hit = (along > 0) & (off < 0.2) & (rng.random(r.shape) < 0.8) & ~pillar[:, None]
    r = np.where(hit, np.minimum(r, along - 0.1 + rng.normal(0.0, 0.01, r.shape)), r)
    # the pillar: transducer 5 (-30 deg) or 2 (+30 deg), with its inner neighbour at a similar range half the time
    j = np.where(oy[:, 0] < 0, 5, 2)
    rows = np.flatnonzero(pillar)
    r[rows, j[rows]] = ox[rows, 0]
    pair = rows[rng.random(rows.size) < 0.5]
    r[pair, np.where(j[pair] == 5, 4, 3)] = ox[pair, 0] + rng.uniform(-0.1, 0.1, pair.size)
    beside = rng.random((n, ring.n)) < 0.05
    r = np.where(beside, rng.uniform(0.1, 0.8, r.shape), r)
    r = np.where(rng.random(r.shape) < 0.03, rng.uniform(0.0, 3.0, r.shape), r)
    r = np.where(rng.random(r.shape) < 0.02, np.nan, r)
    return np.clip(r, 0.0, ring.range_max)


def _obstacles(rng, n):
    """New obstacles ahead: (distance, lateral) (N, 2), m, the walls (N, 2), m, and which are pillars (N,)."""
    pillar = rng.random(n) < 0.3
    lateral = np.where(pillar, rng.choice([-1.0, 1.0], n) * 0.3, rng.uniform(-0.4, 0.4, n))
    near, far = rng.uniform(0.4, 1.0, n), rng.uniform(0.8, 2.0, n)
    walls = np.where(pillar[:, None], np.where(lateral[:, None] < 0, np.column_stack([near, far]),
                                               np.column_stack([far, near])), rng.uniform(0.3, 0.9, (n, 2)))
    distance = np.where(pillar, rng.uniform(0.2, 1.0, n), rng.uniform(0.3, 2.5, n))
    return np.column_stack([distance, lateral]), walls, pillar


# settings, the branches the scenes must reach, and a reference without one rule (``plain``: where its gaps or its
# side differ from the tested one's, that rule acted)
CASES = {
    "free-space": ({}, ("remembered", "refused", "slowed", "committed", "flipped", "pushed", "plain"),
                   {"keep_near": False}),
    "free-space-contact": ({"contact_depth": 0.2}, ("remembered", "plain"), {"contact_depth": None}),
    "free-space-no-options": ({"swing_margin": None, "slow_range": None, "keep_near": False, "memory_time": 0.5},
                              ("remembered", "flipped", "plain"), {"memory_time": 10.0}),
    "legacy": ({"policy": "legacy"}, ("flipped", "plain"), {"policy": "legacy", "tie": 0.5}),
}


def _step_both(avs, rng, k, n, world, ring, variant):
    obstacle, walls, pillar = world
    r = _scene(ring, rng, n, obstacle, walls, pillar)
    x = rng.uniform(-0.3, 0.3, n)
    x[rng.random(n) < 0.1] = 0.0
    motion = (rng.uniform(0.0, 0.4, n), np.where(rng.random(n) < 0.1, 0.0, rng.uniform(-1.0, 1.0, n)))
    force = np.where(rng.random(n) < 0.1, rng.choice([-1.0, 1.0], n), 0.0)
    kw = {"prefer": None, "motion": motion, "force": force, "heading": x,
          "bounds": np.where(rng.random((n, 1)) < 0.8, walls + rng.normal(0.0, 0.02, (n, 2)), rng.uniform(0.2, 1.0, (n, 2)))}
    if variant == 1:  # the wall modes' call: a tie-break side, no bounds
        kw.update(prefer=np.sign(force), bounds=None, heading=None)
    elif variant == 2:  # a bare call: no motion, a scalar preference
        kw = {"prefer": 1.0}
    outs = [av.step(r, x, 0.1, **kw) for av in avs]
    for key in outs[0]:
        _same(outs[0][key], outs[1][key], f"period {k}: {key}")
    for name in STATE:
        _same(getattr(avs[0], name), getattr(avs[1], name), f"period {k}: {name}")
    return outs[0], r, x, kw


@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_avoidance_equals_reference_on_random_scenes(pioneer, case):
    kw, expect, plain_kw = CASES[case]
    avs = _pair(pioneer, **kw)
    rng = np.random.default_rng(sum(map(ord, case)))
    n, steps = 40, 120
    for av in avs:
        av.reset(n)
    obstacle, walls, pillar = _obstacles(rng, n)
    seen = dict.fromkeys(("remembered", "refused", "slowed", "committed", "flipped", "pushed", "plain"), 0)
    side = np.zeros(n)
    plain = _pair(pioneer, **{**kw, **plain_kw})[0]
    plain.reset(n)
    for k in range(steps):
        # obstacles approach and are passed, new ones appear
        obstacle[:, 0] -= 0.03
        new = (obstacle[:, 0] < -0.5) | (rng.random(n) < 0.01)
        o, w, p = _obstacles(rng, n)
        obstacle[new], walls[new], pillar[new] = o[new], w[new], p[new]
        out, r, x, call = _step_both(avs, rng, k, n, (obstacle, walls, pillar), pioneer.sonar,
                                     variant=k % 3 if case != "free-space-contact" else 0)
        other = plain.step(r, x, 0.1, **call)
        ref = avs[0]
        seen["remembered"] += int(out["remembered"].sum())
        seen["refused"] += int(out["swing_refused"].sum())
        seen["slowed"] += int((out["speed"] < 1.0).sum())
        seen["committed"] += int(ref._committed.sum())
        seen["flipped"] += int(((side != 0) & (ref.side == -side)).sum())
        seen["pushed"] += int((out["remembered"] & (out["f_t"] > 0) & ~out["obstacle"]).sum())
        seen["plain"] += int(((out["gap_left"] != other["gap_left"]) | (out["gap_right"] != other["gap_right"])
                              | (plain.side != ref.side)).sum())
        side = ref.side.copy()
    for event in expect:
        assert seen[event] > 0, f"{case}: no {event} in {steps} periods of {n} robots ({seen})"


_READING = st.one_of(st.floats(0.0, 6.0), st.just(float("nan")), st.just(5.0), st.just(0.3), st.just(0.6))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(_READING, min_size=16, max_size=16), min_size=1, max_size=5), st.floats(-0.5, 0.5),
       st.floats(0.0, 0.5), st.floats(-2.0, 2.0), st.sampled_from([-1.0, 0.0, 1.0]), st.sampled_from(["free-space", "legacy"]))
def test_any_readings_give_the_same_avoidance(rows, x_tilde, u, w, force, policy):
    """Whatever the readings, both backends give the same outputs and state."""
    robot = load_robot("pioneer-2dx")
    avs = _pair(robot, policy=policy)
    for av in avs:
        av.reset(1)
    for k, row in enumerate(rows):
        r = np.minimum(np.array([row]), robot.sonar.range_max)
        kw = {"motion": (np.array([u]), np.array([w])), "force": np.array([force]), "bounds": np.array([[0.7, 0.7]]),
              "heading": np.array([0.1])}
        a, b = (av.step(r, np.array([x_tilde]), 0.1, **kw) for av in avs)
        for key in a:
            _same(a[key], b[key], f"period {k}: {key}")
        for name in STATE:
            _same(getattr(avs[0], name), getattr(avs[1], name), f"period {k}: {name}")


def test_input_the_kernels_do_not_take_runs_the_reference(pioneer):
    """Lists, float32 readings and a batch of another size than the reset's run the numpy code (same results)."""
    avs = _pair(pioneer)
    for av in avs:
        av.reset(2)
    r = np.full((2, 16), 5.0)
    r[:, [3, 4]] = 0.6
    for k, rr in enumerate((r.tolist(), r.astype(np.float32), r)):
        a, b = (av.step(rr, [0.1, -0.1], 0.1, motion=([0.3, 0.3], [0.0, 0.1])) for av in avs)
        for key in a:
            _same(a[key], b[key], f"call {k}: {key}")
    with pytest.raises(ValueError, match="broadcast"):
        avs[1].step(r, np.zeros(2), 0.1, prefer=np.ones(3))


def test_backend_is_validated():
    with pytest.raises(ValueError, match=r"AvoidanceSettings\.backend: expected one of compiled, reference, got 'gpu'"):
        AvoidanceSettings(backend="gpu")
    assert AvoidanceSettings().backend == "compiled"


def _factory(made, **kw):
    def make(gains, robot, sc):
        ctl = Controller(gains, robot, mode=sc.mode, d_wall=sc.d_wall if sc.mode != "corridor" else None,
                         branch=sc.branch, record=True, **kw)
        made.append(ctl)
        return ctl
    return make


def _same_runs(scenario, seed, robot, options, kw_ref, kw_comp):
    """Run ``scenario`` with two controllers; every trace, every period's ``Command.info`` and the end state equal."""
    runs, made = {}, {}
    for name, kw in (("reference", kw_ref), ("compiled", kw_comp)):
        made[name] = []
        runs[name] = simulate(scenario, robot, GAINS, seed=seed, options=options, controller=_factory(made[name], **kw))
    a, b = runs["reference"], runs["compiled"]
    assert a.status == b.status
    for name in ("t", "pose", "state", "estimate", "u", "omega", "saturated", "odometry", "ranges", "fresh"):
        _same(getattr(a, name), getattr(b, name), name)
    [ca], [cb] = made["reference"], made["compiled"]
    assert len(ca.history) == len(cb.history) > 100
    for k, (ha, hb) in enumerate(zip(ca.history, cb.history, strict=True)):
        assert ha.keys() == hb.keys()
        for key in ha:
            _same(ha[key], hb[key], f"period {k}: info[{key!r}]")
    for name in STATE:
        _same(getattr(ca.avoid, name), getattr(cb.avoid, name), f"end: {name}")
    return ca, cb


RUNS = [("cluttered", 0, "free-space", "physical"), ("cluttered", 3, "free-space", "physical"),
        ("cluttered", 1, "legacy", "physical"), ("l-turn", 1, "free-space", "physical"),
        ("t-junction", 2, "free-space", "physical"), ("paper-wall-following", 0, "free-space", "physical"),
        ("paper-wall-following", 4, "legacy", "physical"), ("wall-left-gaps", 0, "free-space", "physical"),
        ("paper-wall-following", 1, "free-space", "legacy"), ("cluttered", 2, "free-space", "legacy")]


@pytest.mark.slow
@pytest.mark.parametrize("scenario,seed,policy,sonar", RUNS)
def test_compiled_avoidance_equals_reference_over_whole_runs(pioneer, scenario, seed, policy, sonar):
    """The avoidance alone on either backend in the deployed stack: every trace and ``Command.info`` field agree."""
    options = SimOptions(sonar=SonarOptions(model=sonar))
    ca, cb = _same_runs(scenario, seed, pioneer, options, {"avoidance": AvoidanceSettings(policy=policy, backend="reference")},
                        {"avoidance": AvoidanceSettings(policy=policy, backend="compiled")})
    assert ca.avoid.backend == "reference" and cb.avoid.backend == "compiled"
    assert ca.backend == cb.backend == "compiled"
    if scenario in ("cluttered", "l-turn", "t-junction", "paper-wall-following"):
        assert any(np.any(h["f_t"] > 0) for h in ca.history), f"{scenario}: the avoidance never pushed"


STACK_RUNS = [("cluttered", 0, {}), ("cluttered", 1, {"avoidance": AvoidanceSettings(target_speed=False)}),
              ("paper-wall-following", 2, {}), ("wall-left-gaps", 1, {}), ("t-junction", 0, {}),
              ("t-junction", 1, {"avoidance": AvoidanceSettings(target_speed=True)}),
              ("l-turn", 0, {"avoidance": AvoidanceSettings(target_speed=False)}),
              ("l-turn", 3, {"avoidance": False}), ("paper-corridor", 1, {"state_source": "true"})]


@pytest.mark.slow
@pytest.mark.parametrize("scenario,seed,kw", STACK_RUNS)
def test_compiled_period_equals_reference_over_whole_runs(pioneer, scenario, seed, kw):
    """``Controller(backend=...)``: the whole period (estimator, avoidance and the glue between them: its inputs, eq.
    15's speed, the governor, the saturation) compiled against all-numpy, every trace and info field equal."""
    ca, cb = _same_runs(scenario, seed, pioneer, None, {**kw, "backend": "reference"}, {**kw, "backend": "compiled"})
    assert (ca.backend, ca.avoid.backend, ca.estimator_obj.backend) == ("reference",) * 3
    assert (cb.backend, cb.avoid.backend, cb.estimator_obj.backend) == ("compiled",) * 3
    if kw.get("avoidance", True) is not False and scenario in ("cluttered", "t-junction", "paper-wall-following"):
        assert any(np.any(h["psi"] != 0) for h in ca.history), f"{scenario}: the avoidance never turned"


@pytest.mark.parametrize("mode,d_wall,kw", [("corridor", None, {}), ("corridor", None, {"target_speed": False}),
                                            ("corridor", None, {"contact_depth": 0.3}),
                                            ("corridor", None, {"state_source": "true"}),
                                            ("wall-right", 0.5, {}), ("wall-left", 0.6, {"policy": "legacy"}),
                                            ("wall-left", 0.6, {"state_source": "true"})])
def test_controller_period_equal_on_random_scenes(pioneer, mode, d_wall, kw):
    """The deployed Controller on the random scenes, limits low enough to saturate: commands and every info field,
    the numpy reference against the compiled period in three calls (``_period_kernels``) and against the compiled
    kernels called one by one."""
    robot = dataclasses.replace(pioneer, omega_max=0.4, wheel_speed_max=0.35)
    ctl_kw = {k: v for k, v in kw.items() if k == "state_source"}
    av_kw = {k: v for k, v in kw.items() if k != "state_source"}
    ctls = [Controller(GAINS, robot, mode, d_wall, backend=b, avoidance=AvoidanceSettings(**av_kw), **ctl_kw)
            for b in ("reference", "compiled", "compiled")]
    assert not ctls[0]._fused and ctls[1]._fused
    ctls[2]._fused = False  # the kernels one by one
    rng = np.random.default_rng(sum(map(ord, mode)) + len(kw))
    n = 32
    world = list(_obstacles(rng, n))
    state = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n)])
    for ctl in ctls:
        ctl.reset(n, state)
    seen = {"saturated": 0, "psi": 0, "slowed": 0}
    for k in range(80):
        world[0][:, 0] -= 0.03
        new = world[0][:, 0] < -0.5
        fresh_world = _obstacles(rng, n)
        for w, f in zip(world, fresh_world, strict=True):
            w[new] = f[new]
        r = _scene(robot.sonar, rng, n, *world)
        state = np.clip(state + rng.normal(0.0, 0.02, (n, 2)), -0.5, 0.5)
        obs = Observation(t=0.1 * k, ranges=r, fresh=rng.random(r.shape) < 0.6,
                          wheel_speeds=rng.uniform(0.0, 0.4, (n, 2)), true_state=state.copy())
        a, b, c = (ctl.step(obs) for ctl in ctls)
        for other in (b, c):
            for name in ("u", "omega", "saturated"):
                _same(getattr(a, name), getattr(other, name), f"period {k}: Command.{name}")
            assert a.info.keys() == other.info.keys()
            for key in a.info:
                _same(a.info[key], other.info[key], f"period {k}: info[{key!r}]")
        seen["saturated"] += int(a.saturated.sum())
        seen["psi"] += int((a.info["psi"] != 0).sum())
        seen["slowed"] += int((a.info["speed"] < 1).sum())
    assert seen["saturated"] > 0 and seen["psi"] > 0, seen
