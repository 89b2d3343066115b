"""Tests of the certified invariant set (claim ``certified_invariant_set``)."""

import math

import flint
import numpy as np
import pytest
from corridornav.analysis import Limits, law, load_gains
from corridornav.analysis.backend import NUMPY
from corridornav.analysis.interval import ball
from corridornav.analysis.invariant import (
    CERTIFIED,
    InvariantSet,
    _index_range,
    _sweep,
    certified_invariant_set,
    check_certified_invariant_set,
    invariant_envelope,
    polygon_lateral_extent,
    sample_invariant_set,
)
from corridornav.analysis.region import certify_region
from corridornav.design import load_robot
from scipy.integrate import solve_ivp


@pytest.fixture(scope="module")
def limits():
    return load_robot("pioneer-2dx").limits(1.40)


@pytest.fixture(scope="module")
def small(limits):
    """Coarse pavings of both loops (fast; the claim's default is 64 x 48)."""
    g = load_gains("paper")
    c = certify_region(g, limits).c
    return {"continuous": certified_invariant_set(g, limits, cells=(24, 16)),
            "sampled": certified_invariant_set(g, limits, loop="sampled", cells=(24, 16), target_level=c * 0.99)}


# ---- bad input --------------------------------------------------------------------------------


def test_bad_input(limits):
    g = load_gains("paper")
    with pytest.raises(ValueError, match=r"certified_invariant_set.loop: expected one of"):
        certified_invariant_set(g, limits, loop="discrete")
    with pytest.raises(ValueError, match=r"certified_invariant_set.cells: expected two even integers"):
        certified_invariant_set(g, limits, cells=(15, 16))
    with pytest.raises(ValueError, match=r"certified_invariant_set.step: expected a positive number in s, got -0.1"):
        certified_invariant_set(g, limits, step=-0.1)
    with pytest.raises(ValueError, match=r"certified_invariant_set.target_level: the sampled loop needs"):
        certified_invariant_set(g, limits, loop="sampled")
    with pytest.raises(ValueError, match=r"certified_invariant_set.target_level: expected a positive level of V, got -1"):
        certified_invariant_set(g, limits, target_level=-1.0)
    with pytest.raises(ValueError, match=r"certified_invariant_set.half_width: expected the corridor half-width"):
        certified_invariant_set(g, limits, footprint=[(0.2, 0.2), (0.2, -0.2), (-0.2, 0.0)])
    with pytest.raises(ValueError, match=r"certified_invariant_set.steps_per_map: expected a positive integer, got 0"):
        certified_invariant_set(g, limits, steps_per_map=0)
    with pytest.raises(ValueError, match=r"limits.clearance is infinite"):
        certified_invariant_set(g, Limits(omega_max=1.0))
    with pytest.raises(ValueError, match=r"polygon_lateral_extent.vertices: expected finite vertices"):
        polygon_lateral_extent([(0.0, 1.0), (1.0, 0.0)])


def test_sample_and_envelope_bad_input(small):
    s = small["continuous"]
    with pytest.raises(TypeError, match=r"sample_invariant_set.rng: expected a numpy.random.Generator"):
        sample_invariant_set(s, 10, 0)
    with pytest.raises(ValueError, match=r"sample_invariant_set.n: expected a positive integer, got 0"):
        sample_invariant_set(s, 0, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"invariant_envelope.phi0: expected a non-negative number in rad"):
        invariant_envelope(s, -0.1)


# ---- building blocks --------------------------------------------------------------------------


def test_polygon_extent_encloses_a_dense_sample(rng):
    verts = np.array([(0.25, 0.19), (0.25, -0.19), (-0.21, -0.19), (-0.21, 0.19)])
    e = polygon_lateral_extent(verts)
    for _ in range(50):
        a, b = np.sort(rng.uniform(-0.4, 0.4, 2))
        ph = np.linspace(a, b, 201)
        numeric = np.max(np.abs(verts[:, 0, None] * np.sin(ph) + verts[:, 1, None] * np.cos(ph)))
        bound = e(ball(float(a), float(b)))
        assert numeric <= bound <= numeric + 0.5 * (b - a) + 1e-9  # rigorous, and not absurdly loose
    # a rectangle at phi = 0 reaches exactly its half-width
    assert e(flint.arb(0.0)) == pytest.approx(0.19, abs=1e-12)


def test_sweep_keeps_the_start_bound_exact_for_a_signed_rate():
    lo, hi = _sweep(0.1, 0.2, ball(-0.3, -0.1), 0.1)
    assert hi == 0.2 and lo <= 0.1 - 0.03
    lo, hi = _sweep(0.1, 0.2, ball(0.1, 0.3), 0.1)
    assert lo == 0.1 and hi >= 0.2 + 0.03


def test_index_range_covers_the_interval():
    e = np.linspace(-1, 1, 9)
    assert _index_range(e, -0.25, 0.25) == (3, 4)  # edges: the two closed cells meeting there
    assert _index_range(e, -0.2, 0.2) == (3, 4)
    assert _index_range(e, 0.01, 0.02) == (4, 4)


def test_contains_closed_cells(small):
    s = small["continuous"]
    b = s.boxes(CERTIFIED)
    mid = np.c_[(b[:, 0] + b[:, 1]) / 2, (b[:, 2] + b[:, 3]) / 2]
    assert s.contains(mid[:, 0], mid[:, 1]).all()
    assert s.contains(b[:, 0], b[:, 2]).all()  # corners of certified cells belong to the set
    assert not s.contains(10.0, 0.0) and not s.contains(0.0, 2.0)


# ---- the certificate --------------------------------------------------------------------------


def test_sets_are_symmetric_and_inside_the_constraints(small, limits):
    for s in small.values():
        assert np.array_equal(s.status, s.status[::-1, ::-1])  # F(-s) = -F(s)
        b = s.boxes(CERTIFIED)
        assert np.all(np.abs(b[:, :2]) <= limits.clearance) and np.all(np.abs(b[:, 2:]) <= limits.validity_angle)
        assert 0 < s.share_of_constraints <= 1 and s.counts()["certified"] > 0


def test_sampled_images_land_in_the_set(small, limits, rng):
    """Independent of the enclosures: exact numpy steps of random states of the certified cells."""
    s = small["sampled"]
    g = load_gains("paper")
    z = sample_invariant_set(s, 3000, rng)
    x, p = z[:, 0], z[:, 1]
    for _ in range(s.steps_per_map):
        x, p = law.sampled_step(x, p, g, limits.dt, NUMPY)
    invariant = InvariantSet(**{**s.__dict__, "status": np.where(s.status >= 3, CERTIFIED, 0).astype(np.int8)})
    assert invariant.contains(x, p).all()


def test_continuous_images_land_in_the_set_scipy(small, rng):
    """Independent integrator: scipy's solve_ivp over one map period (m h = 2 s)."""
    s = small["continuous"]
    g = load_gains("paper")
    z = sample_invariant_set(s, 200, rng)
    n = len(z)

    def rhs(_t, y):
        dx, dp = law.closed_loop_rhs(y[:n], y[n:], g, NUMPY)
        return np.concatenate([dx, dp])

    sol = solve_ivp(rhs, (0.0, s.steps_per_map * s.step), np.concatenate([z[:, 0], z[:, 1]]), rtol=1e-10, atol=1e-12)
    invariant = InvariantSet(**{**s.__dict__, "status": np.where(s.status >= 3, CERTIFIED, 0).astype(np.int8)})
    assert invariant.contains(sol.y[:n, -1], sol.y[n:, -1]).all()


def test_envelope_and_samples(small):
    s = small["continuous"]
    x0 = invariant_envelope(s, 0.0)
    assert x0 > 0 and s.contains(np.linspace(-x0, x0, 101), 0.0).all()
    z = sample_invariant_set(s, 500, np.random.default_rng(1))
    assert z.shape == (500, 2) and s.contains(z[:, 0], z[:, 1]).all()


def test_polygon_footprint_shrinks_the_set(limits):
    g = load_gains("paper")
    half = 0.70
    rect = [(0.25, 0.19), (0.25, -0.19), (-0.21, -0.19), (-0.21, 0.19)]
    s = certified_invariant_set(g, limits, cells=(16, 12), footprint=rect, half_width=half)
    ext = polygon_lateral_extent(rect)
    for x0, x1, p0, p1 in s.boxes(CERTIFIED):
        assert max(abs(x0), abs(x1)) + ext(ball(p0, p1)) <= half
    assert s.meta["footprint"] == [list(v) for v in rect]


def test_claim_small(limits):
    c = check_certified_invariant_set(load_gains("paper"), limits, cells=(24, 16))
    assert c.holds, c.detail
    assert c.id == "certified_invariant_set" and c.method == "interval-rigorous + sampled"
    ev = c.to_dict()["evidence"]
    for loop in ("continuous", "sampled"):
        assert len(ev[loop]["status"]) == 16 and len(ev[loop]["status"][0]) == 24  # every cell's proof status
        assert ev[loop]["cross_check"]["consistent"]


def test_claim_without_sampled_proof_fails(limits):
    from corridornav.analysis.claims import Claim

    bad = Claim(id="sampled_data_decrease", statement="", holds=False, margin=None, method="interval-rigorous", detail="")
    c = check_certified_invariant_set(load_gains("paper"), limits, cells=(16, 12), sampled_claim=bad)
    assert not c.holds and "sampled set is not certified" in c.detail


# ---- Done when: the grid of the report, the default design and the paper's gains ---------------


@pytest.fixture(scope="module")
def designs(limits):
    from corridornav.design import tune_gains

    return {"paper": load_gains("paper"), "tuned": tune_gains(load_robot("pioneer-2dx")).gains}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper", "tuned"])
def test_covers_the_simulated_region_and_is_sound_there(designs, limits, name):
    from corridornav.verification.campaign import empirical_roa
    from corridornav.verification.invariant_plot import invariant_coverage

    g = designs[name]
    claim = check_certified_invariant_set(g, limits)
    assert claim.holds, claim.detail
    roa = empirical_roa(g, limits)  # the report's 41 x 41 phase-plane grid
    for loop in ("continuous", "sampled"):
        ev = claim.evidence[loop]
        inv = InvariantSet(loop=loop, step=ev["step"], steps_per_map=10 if loop == "continuous" else 20,
                           x_edges=np.array(ev["x_edges"]), phi_edges=np.array(ev["phi_edges"]),
                           status=np.array(ev["status"], np.int8), reach_steps=np.array(ev["reach_steps"]),
                           target_level=ev["target_level"], constraint_area=1.0, box_area=1.0, iterations=0)
        cov = invariant_coverage(inv, roa)
        assert cov["share"] >= 0.95, (name, loop, cov["share"])
        assert cov["failures"] == [], (name, loop, cov["failures"][:5])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper", "tuned"])
def test_random_states_converge_in_the_fine_ideal_loop(designs, limits, name):
    """10^4 random states of the continuous set, RK4 at 0.05 s for 150 s: inside the constraints, converged."""
    from corridornav.sim import simulate_ideal

    g = designs[name]
    s = certified_invariant_set(g, limits, cells=(64, 48), step=0.2, steps_per_map=10)
    z = sample_invariant_set(s, 10_000, np.random.default_rng(2026))
    for chunk in np.array_split(z, 5):  # 2000 trajectories x 3001 samples at a time (~100 MB)
        r = simulate_ideal(g, chunk, 150.0, max_step=0.05)
        st = r.states
        assert not r.diverged.any()
        assert np.max(np.abs(st[:, :, 0])) <= limits.clearance
        assert np.max(np.abs(st[:, :, 1])) <= limits.validity_angle
        assert np.all(law.linear_speed(st[:, :, 0], st[:, :, 1], g, NUMPY, clip=False) > 0)
        assert np.max(np.abs(st[:, -1, :])) < 0.02


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper", "tuned"])
def test_random_states_converge_in_the_sampled_loop(designs, limits, name):
    """10^4 random states of the sampled set: exact zero-order-hold steps for 150 s, arcs checked at 4 points."""
    from corridornav.analysis.sampled import check_sampled_data_decrease

    g = designs[name]
    sc = check_sampled_data_decrease(g, limits)
    s = certified_invariant_set(g, limits, loop="sampled", cells=(64, 48), target_level=sc.evidence["invariant_start_level"])
    z = sample_invariant_set(s, 10_000, np.random.default_rng(7))
    x, p = z[:, 0], z[:, 1]
    worst_x = worst_p = 0.0
    for _ in range(1500):
        for f in (0.25, 0.5, 0.75):
            xa, pa = law.sampled_step(x, p, g, f * limits.dt, NUMPY)
            worst_x, worst_p = max(worst_x, np.max(np.abs(xa))), max(worst_p, np.max(np.abs(pa)))
        x, p = law.sampled_step(x, p, g, limits.dt, NUMPY)
        worst_x, worst_p = max(worst_x, np.max(np.abs(x))), max(worst_p, np.max(np.abs(p)))
    assert worst_x <= limits.clearance and worst_p <= limits.validity_angle
    assert np.max(np.hypot(x, p)) < 0.02
    assert math.isfinite(worst_x)


@pytest.mark.slow
def test_envelope_in_sampled_set_certifies_and_refuses():
    from dataclasses import replace

    from corridornav.analysis.invariant import envelope_in_sampled_set
    from corridornav.analysis.region import check_certified_region

    lim = load_robot("pioneer-2dx").limits(1.40)
    env = (lim.clearance, 0.0)
    strong = load_gains("paper").replace(k2=0.5679, a2=0.3512, k1=0.6029, a1=1.01, k=0.2936)  # a line-search law
    # its level set stops short of the envelope; the paving (Pioneer rectangle) covers it
    assert check_certified_region(strong, lim).evidence["x_extent"] < lim.clearance
    r = envelope_in_sampled_set(strong, lim, env)
    assert r["holds"] and r["x_certified_by_cells"] >= lim.clearance
    claim = check_certified_region(strong, lim, env)
    assert claim.holds and "paved invariant set" in claim.method and claim.evidence["envelope_by_paving"]["holds"]
    # what it must refuse: the shooting design that breaks the sonar validity along its trajectories ...
    wild = load_gains("paper").replace(k1=0.43, a1=0.39, k2=3.24, a2=0.88, k=0.1468)
    r = envelope_in_sampled_set(wild, lim, env)
    assert not r["holds"] and "no certified cell" in r["note"]
    assert not check_certified_region(wild, lim, env).holds
    # ... and a heading envelope at the wall clearance (the robot may face the wall there)
    r = envelope_in_sampled_set(load_gains("paper"), lim, (lim.clearance, 0.2))
    assert not r["holds"] and "short of" in r["note"]
    # a round footprint: the cells stop a cell short of the clearance and the tangent phi = 0 segment is proved
    # piece by piece; a segment reaching past the clearance is refused at its first held arc
    round_ = replace(lim, footprint=None)
    r = envelope_in_sampled_set(strong, round_, (round_.clearance, 0.0))
    assert r["holds"] and r["x_certified_by_cells"] < round_.clearance and r["pieces"] == 16
    r = envelope_in_sampled_set(strong, round_, (round_.clearance + 0.005, 0.0))
    assert not r["holds"] and r["failed_piece"] is not None and r["failed_piece"][1] > round_.clearance


def test_tangent_segment_first_period_turns_inward():
    # the lemma behind the phi = 0 segment at the wall clearance: from (x, 0), x > 0, omega < 0 and x(t) <= x
    g = load_gains("paper")
    for x in np.linspace(0.01, 0.45, 12):
        u, w = law.law(x, 0.0, g, NUMPY)
        assert u > 0 and w < 0
        for t in np.linspace(0.0, 0.1, 11):
            assert x + t * u * math.sin(w * t / 2) * np.sinc(w * t / 2 / math.pi) <= x
