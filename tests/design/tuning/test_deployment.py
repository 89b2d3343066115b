"""Derived deployment constraints (swerve and corner bounds), the rounding of written gains, fit of avoidance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from corridornav.analysis import load_gains
from corridornav.analysis._io import ConfigError
from corridornav.design import load_robot
from corridornav.design.task import load_task, task_from_dict
from corridornav.design.tuning.constraints import resolve_spec
from corridornav.design.tuning.deployment import (
    check_corner_bound,
    check_swerve_bound,
    corner_curvature,
    corner_radius,
    swerve_encounter,
)
from corridornav.design.tuning.rounding import round_gains, round_sig
from shapely.geometry import Point

ROBOT = load_robot("pioneer-2dx")


@pytest.mark.parametrize("width,r", [(1.40, 0.25), (1.20, 0.25), (1.0, 0.18)])
def test_corner_radius_is_the_largest_arc_that_clears_the_inner_corner(width, r):
    # independent check with shapely: sample the arc tangent to both centre lines, distance to the inner corner
    corner = Point(width / 2, width / 2)

    def gap(R):
        t = np.linspace(math.pi, 1.5 * math.pi, 2001)  # the quarter arc centred at (R, R) between the tangent points
        return min(corner.distance(Point(R + R * math.cos(a), R + R * math.sin(a))) for a in t) - r

    R = corner_radius(width, r)
    assert gap(R) == pytest.approx(0.0, abs=1e-6)
    assert gap(1.01 * R) < 0 < gap(0.99 * R)


def test_corner_curvature_increases_with_heading_error():
    rng = np.random.default_rng(5)
    for _ in range(20):
        g = load_gains("paper").replace(k1=float(rng.uniform(0.05, 1.0)), a1=float(rng.uniform(0.05, 3.0)))
        kap = [corner_curvature(g, p) for p in np.linspace(0.05, math.pi / 2 - 0.05, 40)]
        assert np.all(np.diff(kap) > 0)


def test_swerve_bound_separates_weak_and_paper_avoidance():
    paper = load_gains("paper")
    assert check_swerve_bound(paper, ROBOT).holds
    # k_psi = 0.4 collided in all 16 seeded runs when the paper's constants were chosen (analysis/data/gains/paper.toml)
    weak = check_swerve_bound(paper.replace(k_psi=0.4), ROBOT)
    assert not weak.holds and weak.margin < 0 and weak.method == "numeric"
    # without a force the robot drives straight through the edge: the centre passes over it
    none = swerve_encounter(paper.replace(a=0.0), ROBOT.footprint_radius, ROBOT.dt)
    assert np.allclose(none.y, 0.0) and none.clearance == pytest.approx(-ROBOT.footprint_radius, abs=0.02)


def test_corner_bound_rejects_a_saturated_heading_term():
    paper = load_gains("paper")
    assert check_corner_bound(paper, ROBOT, 1.40).holds
    fast = paper.replace(k1=0.068, a1=0.1394, k2=2.197, a2=5.067, k=0.0)  # the ideal-loop design (17.5 s)
    c = check_corner_bound(fast, ROBOT, 1.40)
    assert not c.holds and "1/m" in c.detail


def test_corner_bound_in_the_spec_is_the_turn_authority_form():
    task = load_task("paper-corridor").replace(turn_authority=0.0, corner_bound=True)
    sp = resolve_spec(ROBOT, task)
    assert sp.authority_phi == pytest.approx(math.pi / 4)
    g = load_gains("paper")
    # k1 phi/(a1 + phi) >= u_d cos(phi)/R  <=>  curvature(pi/4) >= 1/R
    lhs = g.k1 * sp.authority_phi / (g.a1 + sp.authority_phi) - sp.authority_rate
    rhs = corner_curvature(g, math.pi / 4) - 1 / corner_radius(1.40, ROBOT.footprint_radius)
    assert np.sign(lhs) == np.sign(rhs) and lhs == pytest.approx(rhs * g.u_d * math.cos(math.pi / 4))


@pytest.mark.parametrize("data,match", [
    ({"corner_bound": "yes"}, r"task.corner_bound: expected true or false, got 'yes'"),
    ({"swerve_margin": -0.1}, r"task.swerve_margin: expected a non-negative number in m"),
    ({"corner_width": 0}, r"task.corner_width: expected a positive number in m"),
])
def test_task_deployment_keys_bad_input(data, match):
    with pytest.raises(ConfigError, match=match):
        task_from_dict({"corridor_width": 1.4, **data})


def test_round_sig_directions():
    assert round_sig(0.49999999999999994, 4, 1) == 0.5
    assert round_sig(0.999999999, 4, -1) == 0.9999
    assert round_sig(-1.23456, 3, -1) == -1.24
    assert round_sig(0.3000000000000004, 4, 1) == 0.3001 and round_sig(0.30000000000000004, 4, 0) == 0.3
    with pytest.raises(ValueError, match=r"round_sig.digits: expected a positive integer, got 0"):
        round_sig(1.0, 0)


class _C:
    def __init__(self, holds):
        self.holds = holds


def test_round_gains_keeps_digits_where_a_check_needs_them():
    g = load_gains("paper").replace(k1=0.123456789, a1=2.000000001, k_psi=0.999999999)

    def evaluate(gg):  # k1 must stay above 0.1234567 (as a binding constraint would demand)
        return {"pin": _C(gg.k1 >= 0.1234567), "free": _C(True)}

    r, cons, digits = round_gains(g, evaluate)
    assert r.k_psi == 0.9999 and r.a1 == 2.001 and cons["pin"].holds
    assert r.k1 == 0.1234567 and digits == 7  # rounded down (safe for the turn rate) only as far as the check allows
    assert repr(r.k1) == "0.1234567"


@pytest.mark.slow
def test_tune_candidates_fill_the_turn_budget_and_pass_their_checks():
    from corridornav.analysis import check_turn_rate_limit
    from corridornav.design.tuning.candidates import tune_candidates

    every = tune_candidates(ROBOT, cautions=(0.2,), d_maxes=(1.0, 1.5), pareto=False)
    cands = [c for c in every if c.settings["fill"]]
    assert sorted(c.settings["d_max"] for c in cands) == [1.0, 1.5]
    for c in every:  # the paper's avoidance constants where they fit, scaled down only where they do not
        if not c.settings["fill"]:
            assert c.gains.k_psi <= 1.0 and c.gains.gamma <= 0.1 and c.holds
    paper_settle = 56.2
    for c in cands:
        assert c.holds and {"corner", "swerve", "turn_rate"} <= set(c.constraints)
        lim = ROBOT.limits(1.40)
        tr = check_turn_rate_limit(c.gains, lim)
        assert tr.holds and tr.margin < 0.03  # the avoidance fills the budget the law leaves (margin 0.02 + rounding)
        assert c.turn_rate.upper <= ROBOT.omega_max - 0.02 + 1e-9
        assert c.settling < paper_settle / 2
        for key in ("k1", "k2", "a1", "a2", "k", "k_psi", "gamma"):
            assert len(repr(float(getattr(c.gains, key))).replace("0.", "").lstrip("0")) <= 9  # no float noise


@pytest.mark.slow
def test_caution_ladder_raises_k_on_one_law_and_rechecks():
    from corridornav.design.tuning.candidates import raise_caution, tune_candidates
    from corridornav.design.tuning.constraints import A2_RANGE

    lo, hi = [c for c in tune_candidates(ROBOT, cautions=(0.4, 0.2), d_maxes=(1.0,), pareto=False)  # fastest first
              if c.settings["fill"]]
    assert (lo.settings["caution"], hi.settings["caution"]) == (0.2, 0.4)
    for key in ("k1", "k2", "a1", "a2"):  # one law, only k of eq. (9) raised
        assert getattr(lo.gains, key) == getattr(hi.gains, key)
    spec = hi.tune.spec
    k_min = 0.4 * spec.u_d / spec.x_op
    assert k_min <= hi.gains.k <= k_min * (1 + 1e-3) and hi.gains.k > lo.gains.k
    assert hi.constraints["caution"].holds and hi.constraints["caution"].margin < 1e-3
    assert lo.holds and hi.holds and hi.settling > lo.settling  # a slower robot off the centre line settles later
    assert lo.gains.a2 <= A2_RANGE[1] + 1e-12  # the shooting design stays in the range it searches
    assert hi.gains.provenance["caution_raised_from"]["caution"] == 0.2
    assert hi.tune.spec.task.caution == 0.4 and hi.tune.settling["tuned"] == [hi.settling]
    # forward motion (k x_op <= (1 - m) u_d) refuses a caution of 0.99: no candidate, not a silent clip
    assert raise_caution(lo.tune, 0.99) is None


def test_fit_avoidance_keeps_the_paper_constants_where_they_fit():
    from corridornav.design.tuning.candidates import fit_avoidance
    from corridornav.design.tuning.constraints import resolve_spec

    spec = resolve_spec(ROBOT, load_task("paper-corridor").replace(turn_rate_bound="tight"))
    law = load_gains("paper").replace(k1=0.3, a1=2.0)  # a small heading term: budget to spare
    kept, filled = fit_avoidance(law, spec, 1.0, fill=False), fit_avoidance(law, spec, 1.0, fill=True)
    assert (kept.k_psi, kept.gamma) == (1.0, 0.1)
    assert filled.k_psi > 1.0 and math.isclose(filled.gamma / filled.k_psi, 0.1)
    greedy = load_gains("paper").replace(k1=1.0, a1=1.0)  # leaves less than the paper's 0.542 rad/s
    assert fit_avoidance(greedy, spec, 1.0, fill=False).k_psi < 1.0


@pytest.mark.slow
def test_line_search_toward_the_trajectory_bound_is_faster_checked_and_stops_at_a_failure():
    from corridornav.design import tune_gains
    from corridornav.design.tuning.candidates import LINE_STEPS, toward
    from corridornav.design.tuning.constraints import evaluate_constraints

    base = load_task("paper-corridor").replace(turn_authority=0.0, corner_bound=True, turn_rate_bound="tight",
                                               corner_width=1.0, caution=0.2)
    res = tune_gains(ROBOT, base)
    line = toward(res, ROBOT)
    lams = [r.gains.provenance["line_search"]["lambda"] for r in line]
    assert lams == list(LINE_STEPS[:len(lams)]) and 1 <= len(lams) < len(LINE_STEPS)
    settle = [max(r.settling["tuned"]) for r in line]
    assert all(b < a for a, b in zip([max(res.settling["tuned"]), *settle[:-1]], settle, strict=True))  # faster
    assert settle[-1] < 53.2 / 2  # twice as fast as the paper's gains in the ideal loop
    for r in line:
        assert r.spec.task.sonar_bound == "trajectory" and all(c.holds for c in r.constraints.values())
        assert r.constraints["sonar_validity"].method == "sampled"
        region = next(c for c in r.claims if c.id == "certified_region")
        assert region.holds and "paved invariant set" in region.method  # the level set alone no longer covers it
    # the next step fails a named constraint (the search stopped there, it did not skip it)
    nxt = LINE_STEPS[len(lams)]
    star = line[-1].gains.provenance["line_search"]["toward"]
    g0 = res.gains
    g = g0.replace(**{k: float(getattr(g0, k)) + nxt * (v - float(getattr(g0, k))) for k, v in star.items()})
    assert not all(c.holds for c in evaluate_constraints(g, line[-1].spec).values())
