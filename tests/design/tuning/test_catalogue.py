"""The constraint catalogue: every named constraint has one entry, and its numeric, cvxpy and CasADi forms agree."""

from __future__ import annotations

from types import SimpleNamespace

import casadi as ca
import cvxpy as cp
import numpy as np
import pytest
from corridornav.analysis import load_gains
from corridornav.design import load_robot
from corridornav.design.task import load_task
from corridornav.design.tuning.catalogue import CATALOGUE, CasadiForm, SliceForm, entry
from corridornav.design.tuning.constraints import CONSTRAINT_NAMES, evaluate_constraints, resolve_spec
from corridornav.design.tuning.convex import _g1

ROBOT = load_robot("pioneer-2dx")
SPEC = resolve_spec(ROBOT, load_task("paper-corridor").replace(noise_gain_heading=0.6, noise_gain_lateral=0.2))
SOLVER_FORMS = ("turn_rate", "wheel_speed", "sonar_validity", "sampled_data", "turn_authority", "noise_gain")


def test_one_entry_per_named_constraint():
    assert tuple(e.name for e in CATALOGUE) == CONSTRAINT_NAMES
    with pytest.raises(ValueError, match=r"constraint: expected one of turn_rate, .*, got 'nope'"):
        entry("nope")
    for n in SOLVER_FORMS:
        e = entry(n)
        assert e.cvxpy and e.casadi and e.scale and e.relax and e.why, n


def _random_gains(rng, n):
    base = load_gains("paper")
    for _ in range(n):
        yield base.replace(k1=float(rng.uniform(0.02, 1.2)), k2=float(rng.uniform(0.02, 1.5)),
                           a1=float(rng.uniform(0.05, 4.0)), a2=float(rng.uniform(0.05, 6.0)))


def _cvx_holds(e, g):
    a, b = cp.Variable(), cp.Variable()
    a.value, b.value = g.k1 / g.a1, g.k2 / g.a2
    pa = SPEC.authority_phi
    form = SliceForm(SPEC, a, b, g.a1 * a + SPEC.u_d * g.a2 * b, g.a2 * _g1(g.a2, SPEC.x0),
                     g.a2 * max(_g1(g.a2, SPEC.clearance) - _g1(g.a2, SPEC.x0), 0.0), g.a1 * pa / (g.a1 + pa))
    return all(bool(np.all(c.value())) if hasattr(c, "value") else True for c in e.cvxpy(form, 0.0))


def _cas_holds(e, g):
    P = ca.MX.sym("p", 6)
    R = ca.MX.sym("r")
    ns = SimpleNamespace(k1=P[0], k2=P[1], a1=P[2], a2=P[3], k=P[4], u_d=P[5])
    form = CasadiForm(SPEC, P[0], P[1], P[2], P[3], P[4], P[5], ns, R, None, 0.0, 0.0)
    r = 1.0 - SPEC.margins.spectral_radius
    ok = True
    for expr, lo, hi in e.casadi(form):
        v = np.asarray(ca.Function("f", [P, R], [expr])([g.k1, g.k2, g.a1, g.a2, g.k, g.u_d], r)).ravel()
        ok &= bool(np.all((v >= lo - 1e-12) & (v <= hi + 1e-12)))
    return ok


@pytest.mark.parametrize("name", ["turn_rate", "wheel_speed", "sonar_validity", "turn_authority", "noise_gain",
                                  "sampled_data"])
def test_numeric_cvxpy_and_casadi_forms_agree(name):
    rng = np.random.default_rng(3)
    e = entry(name)
    seen = set()
    for g in _random_gains(rng, 60):
        c = e.check(g, SPEC)
        # the solver forms state the limit with its required margin
        num = c.margin >= c.required - 1e-9
        # the Jury test is the spectral-radius bound itself (compared away from its boundary)
        if name == "sampled_data" and abs(c.margin - c.required) < 1e-6:
            continue
        assert _cvx_holds(e, g) == num, (name, g)
        assert _cas_holds(e, g) == num, (name, g)
        seen.add(num)
    assert seen == {True, False}  # the sample covers both sides of the limit


def test_evaluate_constraints_reads_the_catalogue():
    g = load_gains("paper")
    out = evaluate_constraints(g, SPEC)
    for name, c in out.items():
        ref = entry(name).check(g, SPEC)
        assert (c.value, c.limit, c.unit) == (ref.value, ref.limit, ref.unit) and c.unit == entry(name).unit


def test_trajectory_sonar_bound_is_the_simulated_peak_and_below_the_level_set():
    import math

    from corridornav.analysis import law
    from corridornav.analysis._io import ConfigError
    from corridornav.analysis.backend import NUMPY

    robot = load_robot("pioneer-2dx")
    g = load_gains("paper")
    base = load_task("paper-corridor")
    level = evaluate_constraints(g, resolve_spec(robot, base))["sonar_validity"]
    spec = resolve_spec(robot, base.replace(sonar_bound="trajectory"))
    traj = evaluate_constraints(g, spec)["sonar_validity"]
    # the worst envelope state, simulated here on its own: the grid's peak is at least its peak
    x, p, peak = spec.x0, spec.phi0, abs(spec.phi0)
    for _ in range(600):
        x, p = law.sampled_step(x, p, g, spec.dt, NUMPY)
        peak = max(peak, abs(float(p)))
    assert traj.value >= peak - 1e-12 and traj.method == "sampled"
    assert traj.value < level.value  # 3.3 deg against the level set's 13.9 deg for the paper's gains
    assert math.degrees(level.value) == pytest.approx(13.9, abs=0.1)
    # the trajectory form has no convex or CasADi constraint: the shooting's path bounds carry it
    sonar = entry("sonar_validity")
    assert sonar.cvxpy(SimpleNamespace(spec=spec), 0.0) == []
    with pytest.raises(ConfigError, match=r"Task\.sonar_bound: expected 'level-set' or 'trajectory', got 'both'"):
        base.replace(sonar_bound="both")
