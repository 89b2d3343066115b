"""The Clopper-Pearson bound and the deployed_safety claim, cross-checked against a direct binomial sum
(solved by root finding) and scipy's binomial cdf."""

import math

import numpy as np
import pytest
from corridornav.analysis._io import ConfigError
from corridornav.verification.safety import clopper_pearson_upper, deployed_safety_claim, runs_needed
from scipy.optimize import brentq
from scipy.stats import binom


def _direct(c, n, conf):
    """Upper bound by solving P[Binomial(n, p) <= c] = 1 - conf for p with a direct binomial sum."""
    if c >= n:
        return 1.0

    def f(p):
        return sum(math.comb(n, k) * p**k * (1 - p) ** (n - k) for k in range(c + 1)) - (1 - conf)

    return brentq(f, 1e-15, 1 - 1e-15, xtol=1e-14)


def test_rule_of_299():
    assert clopper_pearson_upper(0, 299) <= 0.01
    assert clopper_pearson_upper(0, 298) > 0.01
    assert runs_needed(0.01) == 299
    assert math.isclose(clopper_pearson_upper(0, 299), 1 - 0.05 ** (1 / 299), rel_tol=1e-12)


@pytest.mark.parametrize(("c", "n"), [(0, 1), (0, 50), (1, 300), (3, 300), (17, 40), (39, 40), (5, 1000)])
def test_matches_direct_binomial_sum(c, n):
    assert clopper_pearson_upper(c, n) == pytest.approx(_direct(c, n, 0.95), rel=1e-9)
    # the defining property, evaluated with scipy's binomial cdf
    assert binom.cdf(c, n, clopper_pearson_upper(c, n)) == pytest.approx(0.05, abs=1e-9)


def test_all_failures_and_no_runs():
    assert clopper_pearson_upper(5, 5) == 1.0
    assert clopper_pearson_upper(0, 0) == 1.0


@pytest.mark.parametrize(("args", "match"), [((-1, 10), "failures: expected a non-negative integer"),
                                             ((11, 10), "failures: expected at most runs = 10"),
                                             ((0, 10, 1.0), r"confidence: expected a probability in \(0, 1\)"),
                                             ((0, 2.5), "runs: expected a non-negative integer")])
def test_bad_input(args, match):
    with pytest.raises(ConfigError, match=match):
        clopper_pearson_upper(*args)


class _Fake:
    """A campaign result with the attributes deployed_safety_claim reads."""

    def __init__(self, n, c):
        from corridornav.verification.campaign import CampaignSpec, RunRecord

        self.spec = CampaignSpec(runs=n)
        rec = [RunRecord(map="paper-corridor", layout="paper-corridor", index=i, seed=i, x0=0.0, phi0=0.0, fault=None,
                         fault_timed=False, fault_overlapped=False, status="collision" if i < c else "goal",
                         min_clearance=0.0 if i < c else 0.1, t_end=10.0, position=(1.0, 0.0),
                         phase="obstacle pass" if i < c else "") for i in range(n)]
        self.runs = tuple(rec)
        self.n_runs, self.n_failures, self.n_collisions = n, c, c
        self.failures = tuple(r for r in rec if r.failed)
        self.success_rate = (n - c) / n
        self.collisions_no_fault, self.collisions_fault = c, 0


def test_claim_holds_only_with_enough_runs():
    ok = deployed_safety_claim(_Fake(300, 0), 0.01)
    assert ok.holds and ok.method == "statistical" and ok.margin == pytest.approx(0.01 - clopper_pearson_upper(0, 300))
    assert ok.evidence["runs"] == 300 and ok.evidence["failures"] == 0 and len(ok.evidence["seeds"]) == 300
    few = deployed_safety_claim(_Fake(298, 0), 0.01)
    assert not few.holds and "run at least 299" in few.detail
    bad = deployed_safety_claim(_Fake(400, 2), 0.01)
    assert not bad.holds and bad.evidence["failed_runs"][0]["phase"] == "obstacle pass"
    assert bad.evidence["upper_bound"] == pytest.approx(clopper_pearson_upper(2, 400))
    assert np.isfinite(bad.margin) and bad.margin < 0


def test_the_claim_says_what_its_runs_are_independent_draws_of():
    """A fresh layout per run (the default): a bound on the map family; L fixed layouts: a bound on those layouts."""
    from dataclasses import replace

    fresh = _Fake(300, 0)
    assert fresh.spec.variants is None
    text = deployed_safety_claim(fresh, 0.01).assumptions[0]
    assert "a layout of its own" in text and "fresh layout of the maps' family" in text
    fixed = _Fake(300, 0)
    fixed.spec = replace(fixed.spec, variants=10)
    text = deployed_safety_claim(fixed, 0.01).assumptions[0]
    assert "10 per map with obstacles" in text and "not on a fresh one" in text
    assert deployed_safety_claim(fixed, 0.01).evidence["variants_per_map"] == 10


def test_a_gain_set_chosen_among_several_on_the_same_draws_says_so():
    """screened = k > 1: the claim names the selection and the Bonferroni family-wise confidence 1 - 0.05 k; the
    verdict is still the bound against the target; k = 1 (a gain set fixed in advance) adds nothing."""
    alone = deployed_safety_claim(_Fake(300, 0), 0.01)
    assert len(alone.assumptions) == 2 and "screened_candidates" not in alone.evidence
    four = deployed_safety_claim(_Fake(300, 0), 0.01, screened=4)
    assert four.holds == alone.holds and four.margin == alone.margin
    assert four.evidence["screened_candidates"] == 4
    assert four.evidence["family_confidence_bonferroni"] == pytest.approx(0.80)
    assert "chosen among 4 gain sets run on the same draws" in four.assumptions[-1]
    assert ">= 80 %" in four.assumptions[-1] and "--seed" in four.assumptions[-1]
    many = deployed_safety_claim(_Fake(300, 0), 0.01, screened=30)
    assert many.evidence["family_confidence_bonferroni"] == 0.0
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match=r"deployed_safety_claim.screened: expected a whole number >= 1"):
            deployed_safety_claim(_Fake(300, 0), 0.01, screened=bad)


def test_screened_counts_the_candidates_whose_campaign_ran():
    """``design``'s count: the candidates that ran the draws (a qualified selection or the diagnosis of none), the
    chosen one at least."""
    from types import SimpleNamespace

    from corridornav.verification.design_job import _screened
    from corridornav.verification.selection import CandidateVerdict, Selection

    def v(name, runs):
        return CandidateVerdict(name=name, settling=1.0, runs=runs, collisions=0, bound=0.0, success_rate=1.0,
                                qualifies=runs > 0)

    chosen = SimpleNamespace(name="c")
    sel = Selection(gains=None, chosen=v("c", 300), paper=v("paper", 300),
                    verdicts=(v("a", 20), v("b", 260), v("c", 300), v("d", 0)), seed=0, target=0.01)
    assert _screened(sel, chosen) == 3
    diag = {"qualified": False, "diagnosis": {"candidates": [v("a", 20).to_dict(), v("b", 0).to_dict()]}}
    assert _screened(diag, SimpleNamespace(name="b")) == 2
    assert _screened(None, chosen) == 1
