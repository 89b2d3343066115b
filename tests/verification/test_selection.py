"""Selection of the deployed design by simulation evidence (fake campaign evaluators; one real campaign, slow)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from corridornav.analysis import load_gains
from corridornav.design.errors import DesignInfeasibleError
from corridornav.verification.selection import (
    CampaignOutcome,
    Failure,
    Outcome,
    clopper_pearson_upper,
    runs_needed,
    select_design,
    where_failed,
)
from scipy.stats import binomtest


@pytest.mark.parametrize("c,n", [(0, 1), (0, 299), (0, 300), (1, 96), (3, 96), (18, 96), (46, 96), (95, 96), (5, 10)])
def test_clopper_pearson_matches_scipy_exact_interval(c, n):
    # one-sided 95 % upper bound = upper end of the two-sided exact 90 % interval (independent implementation)
    ref = binomtest(c, n).proportion_ci(confidence_level=0.90, method="exact").high
    assert clopper_pearson_upper(c, n) == pytest.approx(ref, rel=1e-9, abs=1e-12)


def test_clopper_pearson_zero_collisions_closed_form_and_runs_needed():
    rng = np.random.default_rng(11)
    for n in rng.integers(1, 2000, 20):
        assert clopper_pearson_upper(0, int(n)) == pytest.approx(1 - 0.05 ** (1 / int(n)), rel=1e-9)
    assert runs_needed(0.01) == 299
    assert clopper_pearson_upper(0, 299) <= 0.01 < clopper_pearson_upper(0, 298)
    assert clopper_pearson_upper(96, 96) == 1.0


class FakeCampaign:
    """Outcomes by gain-set name; records every call (gains name, seed) to check common random numbers."""

    def __init__(self, table):
        self.table, self.calls = table, []

    def __call__(self, gains, seed):
        self.calls.append((gains.name, seed))
        return self.table[gains.name]


def _cands(*specs):
    base = load_gains("paper")
    return [(name, base.replace(name=name, k1=0.5 + 0.01 * i), t) for i, (name, t) in enumerate(specs)]


def test_outcome_satisfies_protocol():
    assert isinstance(Outcome(300, 0, 1.0), CampaignOutcome)


def test_fastest_safe_candidate_is_chosen_on_common_draws():
    fake = FakeCampaign({
        "paper": Outcome(300, 2, 0.95),
        "fast": Outcome(300, 0, 0.99),
        "faster": Outcome(300, 0, 0.90),  # safe but less successful than the paper
        "slow": Outcome(300, 0, 1.0),
    })
    sel = select_design(_cands(("slow", 50.0), ("fast", 20.0), ("faster", 15.0)), load_gains("paper"), fake, seed=7)
    assert sel.chosen.name == "fast" and sel.gains.name == "fast"
    assert [v.name for v in sel.verdicts] == ["faster", "fast"]  # tried fastest first, stopped at the first that qualifies
    assert "success 90 % < the paper's 95 %" in sel.verdicts[0].reasons[0]
    assert {s for _, s in fake.calls} == {7}  # every gain set on the same draws
    assert fake.calls[0][0] == "paper"
    assert sel.chosen.bound == pytest.approx(clopper_pearson_upper(0, 300))


def test_candidate_that_collides_in_simulation_is_rejected_with_the_reason():
    # "analytic" passes every claim by construction (it is in the candidate list, i.e. re-checked), but collides
    fail = tuple(Failure("paper-corridor", i, "collision", "obstacle 1", "avoidance", 40.0) for i in range(4))
    fake = FakeCampaign({"paper": Outcome(300, 1, 0.9), "analytic": Outcome(300, 4, 0.99, failures=fail)})
    with pytest.raises(DesignInfeasibleError, match=r"analytic \(17.5 s\): collision bound 3.03 % > target 1 %") as ei:
        select_design(_cands(("analytic", 17.5)), load_gains("paper"), fake)
    err = ei.value
    assert err.conflicts == ("deployed_safety",)
    assert "4 x obstacle 1 (avoidance) in paper-corridor" in str(err)
    assert any("d_max" in r for r in err.relax)
    assert err.diagnosis["candidates"][0]["collisions"] == 4


def test_too_few_runs_cannot_prove_the_target():
    fake = FakeCampaign({"paper": Outcome(96, 0, 1.0), "a": Outcome(96, 0, 1.0)})
    with pytest.raises(DesignInfeasibleError, match=r"collision bound 3.07 % > target 1 %") as ei:
        select_design(_cands(("a", 10.0)), load_gains("paper"), fake)
    assert any("at least 299 campaign runs" in r for r in ei.value.relax)


def test_select_design_bad_input():
    with pytest.raises(ValueError, match=r"select_design.candidates: expected at least one candidate, got none"):
        select_design([], load_gains("paper"), FakeCampaign({}))
    with pytest.raises(ValueError, match=r"select_design.target: expected a probability in \(0, 1\), got 0"):
        select_design(_cands(("a", 1.0)), load_gains("paper"), FakeCampaign({}), target=0)


@pytest.mark.slow
def test_spec_campaign_adapter_counts_what_run_campaign_counts():
    from corridornav.design import load_robot
    from corridornav.verification.campaign import CampaignSpec, run_campaign
    from corridornav.verification.selection import SpecCampaign

    robot = load_robot("pioneer-2dx")
    g = load_gains("paper")
    spec = CampaignSpec(maps=("paper-corridor",), runs=6, seed=0, envelope=(0.3, 0.1))
    ev = SpecCampaign(robot, spec)
    out = ev(g, 3)
    ref = run_campaign(g, robot, replace(spec, seed=3))
    assert out.n_runs == 6 == ref.n_runs
    assert out.n_collisions == ref.n_failures
    assert out.success_rate == pytest.approx(ref.success_rate)
    assert len(out.failures) == len(ref.failures)
    assert out.upper_bound() == pytest.approx(clopper_pearson_upper(ref.n_failures, 6))
    assert ev(g, 3) is not None and len(ev._done) == 1  # the second call is served from the stored result


def test_candidate_failing_an_analytic_claim_is_dropped_after_its_campaign_qualifies():
    fake = FakeCampaign({"paper": Outcome(300, 2, 0.9), "fast": Outcome(300, 0, 0.99), "slow": Outcome(300, 0, 0.99),
                         "unsafe": Outcome(300, 5, 0.9)})
    screened = []

    def screen(g):
        screened.append(g.name)
        return ("certified_invariant_set fails (margin 0)",) if g.name == "fast" else ()

    sel = select_design(_cands(("unsafe", 5.0), ("fast", 10.0), ("slow", 30.0)), load_gains("paper"), fake, screen=screen)
    assert sel.chosen.name == "slow" and screened == ["fast", "slow"]  # "unsafe" failed its campaign: never screened
    assert [n for n, _ in fake.calls] == ["paper", "unsafe", "fast", "slow"]
    dropped = sel.verdicts[1]
    assert dropped.name == "fast" and dropped.runs == 300 and not dropped.qualifies
    assert dropped.reasons == ("qualified in the campaign but an analytic claim fails: certified_invariant_set fails "
                               "(margin 0)",)


def test_every_candidate_dropped_says_why_and_how_to_relax():
    fake = FakeCampaign({"paper": Outcome(300, 2, 0.9), "a": Outcome(300, 0, 0.95)})
    with pytest.raises(DesignInfeasibleError, match=r"a \(10 s\): qualified in the campaign but an analytic claim fails: "
                                                    r"corner_bound fails") as ei:
        select_design(_cands(("a", 10.0)), load_gains("paper"), fake, screen=lambda g: ("corner_bound fails",))
    assert any("analytic claim" in r for r in ei.value.relax)
    assert not any("campaign runs" in r for r in ei.value.relax)  # 300 runs are enough runs


def test_where_failed_reads_failures_and_their_json_form():
    f = Failure("l-turn (l-turn~1)", 3, "collision", "footprint touched wall[2] at (1.0, 2.0) m, heading 3 deg", "corner")
    g = replace(f, run=4, obstacle="footprint touched wall[2] at (1.5, 2.0) m, heading 9 deg")
    h = replace(f, run=5, obstacle="footprint touched polygon[0] at (4.0, 0.1) m, heading 0 deg", phase="obstacle pass")
    assert where_failed([f, g.to_dict(), h]) == ("2 x footprint touched wall[2] (corner) in l-turn (l-turn~1), "
                                                 "1 x footprint touched polygon[0] (obstacle pass) in l-turn (l-turn~1)")


def test_disqualified_stops_exactly_when_a_candidate_can_no_longer_qualify():
    from types import SimpleNamespace

    from corridornav.verification.selection import _disqualified

    def recs(failed=0, short=0, ok=0):
        return ([SimpleNamespace(failed=True, succeeded=False)] * failed
                + [SimpleNamespace(failed=False, succeeded=False)] * short
                + [SimpleNamespace(failed=False, succeeded=True)] * ok)

    # the paper's 300 runs, all at the goal: one failure (bound 1.57 % > 1 %) or one run short of the goal rules it out
    stop = _disqualified(Outcome(300, 0, 1.0), 0.01, 0.95)
    assert not stop(recs(ok=299)) and stop(recs(failed=1)) and stop(recs(short=1, ok=20))
    # 2 of the paper's runs short of the goal, a 10 % target (c_max = 25 at N = 300): two short runs are still fine
    stop = _disqualified(Outcome(300, 0, 298 / 300), 0.10, 0.95)
    assert not stop(recs(short=2, ok=100)) and stop(recs(short=3))
    c_max = max(c for c in range(300) if clopper_pearson_upper(c, 300) <= 0.10)
    assert not _disqualified(Outcome(300, 0, 0.5), 0.10, 0.95)(recs(failed=c_max))
    assert _disqualified(Outcome(300, 0, 0.5), 0.10, 0.95)(recs(failed=c_max + 1))
    # 100 runs cannot show 1 % (299 needed): no early decision, the campaign runs in full as evidence
    assert not _disqualified(Outcome(100, 0, 1.0), 0.01, 0.95)(recs(failed=5, short=5))


@pytest.mark.slow
def test_run_campaigns_stop_gives_a_partial_result_that_is_a_prefix():
    from corridornav.design import load_task
    from corridornav.verification.campaign import campaign_spec_for, run_campaigns

    from corridornav import load_robot

    robot = load_robot("pioneer-2dx")
    spec = campaign_spec_for(load_task("paper-corridor"), robot, runs=30, seed=4, maps=("paper-corridor", "l-turn"),
                             variants=3)  # 5 runs per layout: chunks of 5
    g = load_gains("paper")
    [full] = run_campaigns([g], robot, spec, chunk=5)
    [part] = run_campaigns([g], robot, spec, chunk=5, stop=lambda records: len(records) >= 10)
    assert part.partial and not full.partial and part.n_runs == 10
    by_index = {r.index: r for r in full.runs}
    assert all(by_index[r.index] == r for r in part.runs)  # the same draws, the same outcomes
