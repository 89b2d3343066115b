"""The campaign: common random numbers, the start envelope, randomised layouts, hazard-timed faults, bad input."""

import math
from dataclasses import replace

import numpy as np
import pytest
from corridornav.analysis._io import ConfigError
from corridornav.design import load_task
from corridornav.sim import load_scenario
from corridornav.verification.campaign import (
    CampaignSpec,
    ObstacleBounds,
    _draw_map,
    _surface_distance,
    campaign_spec_for,
    run_campaign,
    run_campaigns,
    vary_obstacles,
)

from corridornav import load_gains, load_robot

ROBOT = load_robot("pioneer-2dx")
# small and short: two maps, one randomised layout each, 12 s of driving
SMALL = CampaignSpec(maps=("paper-corridor", "cluttered"), runs=8, seed=3, variants=2, duration=12.0, fault_share=0.5)


@pytest.fixture(scope="module")
def two_gain_sets():
    paper = load_gains("paper")
    return paper, paper.replace(name="stiffer", k2=paper.k2 * 1.5)


@pytest.fixture(scope="module")
def crn(two_gain_sets):
    a, b = two_gain_sets
    together = run_campaigns([a, b], ROBOT, SMALL)
    alone_b = run_campaign(b, ROBOT, SMALL)
    return together, alone_b


@pytest.mark.slow
def test_common_random_numbers(crn):
    (ra, rb), _ = crn
    assert ra.gains != rb.gains
    for x, y in zip(ra.runs, rb.runs, strict=True):
        assert (x.index, x.map, x.layout, x.seed, x.x0, x.phi0, x.fault, x.fault_timed) == \
               (y.index, y.map, y.layout, y.seed, y.x0, y.phi0, y.fault, y.fault_timed)
    for (sa, ba, rows_a, ia), (sb, bb, rows_b, ib) in zip(ra.traces, rb.traces, strict=True):
        assert sa is sb and np.array_equal(ia, ib)  # the same obstacle layout
        # identical start poses and identical noise draws: the warm-up sonar ring at t = 0 is read from the
        # same pose with the same random numbers, so it is bit-identical for the two gain sets
        assert np.array_equal(ba.pose[rows_a, 0], bb.pose[rows_b, 0])
        assert np.array_equal(ba.ranges[rows_a, 0], bb.ranges[rows_b, 0])
    # and the gains did make a difference later on
    assert any(not np.allclose(ba.omega[ra_rows, 1:5], ba.omega[rb_rows, 1:5])
               for (_, ba, ra_rows, _), (_, _, rb_rows, _) in zip(ra.traces, rb.traces, strict=True))


@pytest.mark.slow
def test_batching_gain_sets_changes_nothing(crn):
    (_, rb), alone = crn
    assert [r.to_dict() for r in rb.runs] == [r.to_dict() for r in alone.runs]


def test_different_seed_different_draws():
    a = _draw_map("cluttered", 1, 20, 0, SMALL, ROBOT)
    b = _draw_map("cluttered", 1, 20, 0, CampaignSpec(maps=SMALL.maps, runs=8, seed=4, variants=2), ROBOT)
    assert not np.array_equal(a.seeds, b.seeds) and not np.allclose(a.x0, b.x0)


def test_starts_cover_the_envelope_diamond():
    spec = CampaignSpec(maps=("cluttered",), runs=4000, seed=0, envelope=(0.4, math.radians(12)))
    d = _draw_map("cluttered", 0, 4000, 0, spec, ROBOT)
    u, v = d.x0 / 0.4, d.phi0 / math.radians(12)
    assert np.all(np.abs(u) + np.abs(v) <= 1 + 1e-12)
    assert u.max() > 0.9 and u.min() < -0.9 and v.max() > 0.9 and v.min() < -0.9  # the extreme states are reached
    assert np.mean(np.abs(d.phi0) > math.radians(6)) > 0.15  # heading errors are common, not an edge case


def test_starts_clipped_to_the_map():
    spec = CampaignSpec(maps=("paper-wall-following",), runs=200, seed=0, envelope=(0.45, 0.2))
    d = _draw_map("paper-wall-following", 0, 200, 0, spec, ROBOT)
    # wall on the right at d_wall = 0.5 m: x_tilde >= -(0.5 - reach - 0.01), the footprint's lateral reach at
    # headings within the sonar validity angle (the ARIA rectangle, not its circumscribed circle)
    reach = ROBOT.reach(ROBOT.sonar.validity_angle)
    assert reach < ROBOT.footprint_radius
    assert d.x0.min() >= -(0.5 - reach - 0.01) - 1e-12


def test_hazard_timed_faults_are_timed_and_overlap():
    spec = CampaignSpec(maps=("cluttered",), runs=200, seed=0, fault_share=1.0, hazard_timed_share=1.0)
    d = _draw_map("cluttered", 0, 200, 0, spec, ROBOT)
    assert all(f is not None for f in d.faults) and d.timed.all()
    # nominal arrival 1 m before an obstacle at 0.3 m/s: the first bin (x = 2.5 m, start x = 0.5 m) is at ~3.3 s
    starts = np.array([f[0] for f in d.faults])
    assert starts.min() < 5.0 and np.all(starts < 60)


def test_layouts_move_obstacles_within_bounds():
    base = load_scenario("cluttered")
    rng = np.random.default_rng(0)
    b = ObstacleBounds()
    for k in range(5):
        v = vary_obstacles(base, rng, b, ROBOT.half_width, label=k + 1)
        assert v.name == f"cluttered~{k + 1}"
        moved = np.hypot(*(v.circles[:, :2] - base.circles[:, :2]).T)
        assert np.all(moved <= math.hypot(b.along, b.across) + 1e-9) and np.any(moved > 0)
        ratio = v.circles[:, 2] / base.circles[:, 2]
        assert np.all((ratio >= b.scale[0] - 1e-12) & (ratio <= b.scale[1] + 1e-12))
        keep = min(b.start_keepout, _surface_distance(base, base.start[None, :2])[0])
        assert _surface_distance(v, base.start[None, :2])[0] >= keep


def test_spec_from_task_has_a_heading_range():
    spec = campaign_spec_for(load_task("paper-corridor"), ROBOT, runs=300, seed=1)
    assert spec.runs == 300 and spec.seed == 1
    assert spec.envelope[1] == pytest.approx(ROBOT.sonar.validity_angle - math.radians(5))
    assert spec.envelope[0] == pytest.approx(ROBOT.clearance(1.40))  # the task's wall clearance (polygon footprint)
    assert sum(spec.runs_per_map().values()) == 300 and len(spec.maps) == 5


@pytest.mark.slow
def test_result_figures(crn):
    (ra, _), _ = crn
    assert ra.n_runs == 8 and set(ra.per_map) == {"paper-corridor", "cluttered"}
    assert sum(f.runs for f in ra.per_map.values()) == 8
    assert ra.n_collisions == ra.collisions_fault + ra.collisions_no_fault
    assert 0 <= ra.upper_bound() <= 1 and all(r.failed for r in ra.failures)
    assert ra.trace(ra.runs[0].index).t[0] == 0.0


@pytest.mark.parametrize(("kw", "match"), [
    ({"runs": 0}, r"CampaignSpec.runs: expected a positive integer"),
    ({"maps": ()}, r"CampaignSpec.maps: expected a non-empty list"),
    ({"fault_share": 1.5}, r"CampaignSpec.fault_share: expected a fraction in \[0, 1\]"),
    ({"envelope": (0.3, 2.0)}, r"CampaignSpec.envelope\[1\]: expected a heading below pi/2"),
    ({"envelope": (-0.1, 0.1)}, r"CampaignSpec.envelope\[0\]: expected a non-negative number in m"),
    ({"nominal_speed": 0}, r"CampaignSpec.nominal_speed: expected a positive number in m/s"),
    ({"seed": -1}, r"CampaignSpec.seed: expected a non-negative integer"),
])
def test_spec_bad_input(kw, match):
    with pytest.raises(ConfigError, match=match):
        CampaignSpec(**kw)


def test_obstacle_bounds_bad_input():
    with pytest.raises(ConfigError, match=r"ObstacleBounds\.scale: expected"):
        ObstacleBounds(scale=(1.2, 0.8))


def test_run_campaign_bad_input():
    with pytest.raises(ConfigError, match=r"run_campaign\.spec: expected a CampaignSpec"):
        run_campaign(load_gains("paper"), ROBOT, {"runs": 3})
    with pytest.raises(ConfigError, match=r"run_campaign\.gains: expected a GainSet"):
        run_campaign("paper", ROBOT, SMALL)


@pytest.mark.slow
def test_verify_with_a_campaign_adds_the_claim():
    from corridornav import verify

    spec = CampaignSpec(maps=("paper-wall-following",), runs=2, variants=1, duration=4.0)
    rep = verify(load_gains("paper"), ROBOT, campaign=spec)
    c = rep.claim("deployed_safety")
    assert c.method == "statistical" and c.evidence["runs"] == 2 and not c.holds  # 2 runs cannot show 1 %
    assert rep.campaign is not None and rep.campaign.n_runs == 2 and not rep.all_hold
    with pytest.raises(TypeError, match=r"verify\.campaign: expected a CampaignSpec, got int"):
        verify(load_gains("paper"), ROBOT, campaign=300)


def test_narrowest_corner_of_the_campaign_maps():
    from corridornav.verification.campaign import CampaignSpec, narrowest_corner

    task = load_task("paper-corridor")
    # the default maps: wall following at d_wall = 0.5 m is a 1.0 m corner, narrower than the corridors' corners
    wall = load_scenario("paper-wall-following")
    assert narrowest_corner(campaign_spec_for(task, ROBOT, runs=1)) == pytest.approx(2 * wall.d_wall)
    assert narrowest_corner(CampaignSpec(runs=1, maps=("l-turn",))) == pytest.approx(load_scenario("l-turn").width)
    assert narrowest_corner(CampaignSpec(runs=1, maps=("paper-corridor",))) is None  # a straight corridor has none


def _layout_runs(spec: CampaignSpec) -> dict[str, int]:
    from corridornav.verification.campaign import campaign_chunks

    per: dict[str, int] = {}
    for c in campaign_chunks([load_gains("paper")], ROBOT, spec):
        for li, sc in enumerate(c.layouts):
            per[sc.name] = per.get(sc.name, 0) + int(np.count_nonzero(c.layout_of == li))
    return per


def test_layouts_per_map_follow_variants_and_obstacle_free_maps_have_one():
    from corridornav.verification.campaign import campaign_chunks

    spec = CampaignSpec(maps=("cluttered", "l-turn"), runs=24, seed=2, variants=4, duration=5.0)
    # the runs of a map with obstacles are dealt to its layouts in turn: 12 runs, 3 per layout; l-turn has one
    assert _layout_runs(spec) == {"cluttered": 3, "cluttered~1": 3, "cluttered~2": 3, "cluttered~3": 3, "l-turn": 12}
    chunks = campaign_chunks([load_gains("paper")], ROBOT, spec)
    assert [c.map for c in chunks] == ["cluttered", "l-turn"]  # a map's layouts share its chunk (one batch)
    # by default every run of a map with obstacles has a layout of its own: runs independent over the map family
    assert CampaignSpec().variants is None
    fresh = _layout_runs(CampaignSpec(maps=("cluttered", "l-turn"), runs=24, seed=2, duration=5.0))
    assert fresh == {"cluttered": 1, **{f"cluttered~{k}": 1 for k in range(1, 12)}, "l-turn": 12}
    layouts = {sc.name: sc for c in campaign_chunks([load_gains("paper")], ROBOT, replace(spec, variants=None))
               for sc in c.layouts}
    centres = {tuple(np.round(sc.circles[:, :2].ravel(), 9)) for n, sc in layouts.items() if n.startswith("cluttered")}
    assert len(centres) == 12  # twelve different layouts, not one drawn twelve times


def test_widest_gap_equals_the_full_scan():
    """_widest_gap (compiled) tests each line against the surfaces near it only: the same answer as every surface,
    scanned, and as its numpy reference."""
    from corridornav.verification.campaign import _widest_gap, _widest_gap_reference

    def full(sc, centre, normal, half_span, step=0.01):
        s = np.arange(-half_span, half_span + step, step)
        free = _surface_distance(sc, centre[None, :] + s[:, None] * normal[None, :]) > step
        best = run = 0
        for f in free:
            run = run + 1 if f else 0
            best = max(best, run)
        return best * step

    rng = np.random.default_rng(3)
    for name in ("cluttered", "paper-corridor"):
        sc = load_scenario(name)
        x0, y0, x1, y1 = sc.bounds
        for _ in range(60):
            c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
            a = rng.uniform(0.0, math.pi)
            n = np.array([math.cos(a), math.sin(a)])
            h = rng.uniform(0.3, 3.0)
            assert _widest_gap(sc, c, n, h) == _widest_gap_reference(sc, c, n, h) == full(sc, c, n, h)


def test_a_drawn_layouts_compiled_checks_equal_the_reference():
    """vary_obstacles' one compiled call (keep-out, then each obstacle's gap, stopping at the first that fails) gives
    the verdict of _surface_distance_reference and _widest_gap_reference on random candidate layouts, all three
    verdicts included."""
    from corridornav.sim.geometry import layout_passes_nb, polygon_table
    from corridornav.sim.world import _segments_of_chain
    from corridornav.verification.campaign import (
        _GAP_STEP,
        _normal,
        _obstacle_centres,
        _surface_distance_reference,
        _widest_gap_reference,
    )

    rng = np.random.default_rng(7)
    seen = set()
    for name in ("cluttered", "paper-corridor"):
        base = load_scenario(name)
        ref = np.asarray(base.reference, dtype=float)
        span = base.width * 1.5
        line = np.arange(-span, span + _GAP_STEP, _GAP_STEP)
        for _ in range(40):
            circles = base.circles.copy()
            circles[:, :2] += rng.uniform(-0.3, 0.3, circles[:, :2].shape)
            circles[:, 2] *= rng.uniform(0.5, 2.5, len(circles))
            polys = tuple(p + rng.uniform(-0.3, 0.3, 2) for p in base.polygons)
            cand = replace(base, circles=circles, polygons=polys)
            keepout, need = rng.uniform(0.2, 0.9), rng.uniform(0.3, 1.6)
            centres = _obstacle_centres(cand)
            verts, off = polygon_table(cand.polygons)
            got = layout_passes_nb(np.ascontiguousarray(base.start[None, :2]), keepout, cand.segments,
                                   np.ascontiguousarray(cand.circles), verts, off, np.array(centres),
                                   np.array([_normal(ref, c) for c in centres]), line, _GAP_STEP, need)
            if _surface_distance_reference(cand, base.start[None, :2])[0] < keepout:
                want = 0
            elif not all(_widest_gap_reference(cand, c, _normal(ref, c), span) >= need for c in centres):
                want = 1
            else:
                want = 2
            assert got == want
            seen.add(want)
            assert np.array_equal(cand.segments, np.vstack([base.walls] + [_segments_of_chain(p, closed=True)
                                                                            for p in cand.polygons]))
    assert seen == {0, 1, 2}
