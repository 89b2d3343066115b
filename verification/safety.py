"""The statistical safety claim ``deployed_safety``: what a collision-free campaign proves, and what it cannot.

A campaign of ``N`` independent runs with ``c`` failures (collisions or divergences) bounds the
per-run failure probability ``p`` of the deployed stack *on the campaign's distribution of maps,
starts, faults and noise*: the one-sided Clopper-Pearson upper bound ``p_u`` at confidence
``1 - alpha`` is the ``1 - alpha`` quantile of ``Beta(c + 1, N - c)`` (``p_u = 1`` when ``c = N``),
the largest ``p`` for which seeing at most ``c`` failures still has probability ``alpha``:

    P[Binomial(N, p_u) <= c] = alpha.

For ``c = 0`` this is ``1 - alpha**(1/N)``: a target of 1 % at 95 % needs ``N >= 299`` runs
without failure (the "rule of three" gives ``3/N`` as the approximation).

References
----------
Clopper, C. J. and Pearson, E. S., "The use of confidence or fiducial limits illustrated in the case
of the binomial", Biometrika 26(4), 404-413 (1934).
Hanley, J. A. and Lippman-Hand, A., "If nothing goes wrong, is everything all right?", JAMA 249(13),
1743-1745 (1983) (the rule of three).
"""

from __future__ import annotations

import math
from typing import Any

from corridornav.analysis import Claim
from corridornav.analysis._io import ConfigError

__all__ = ["SAFETY_CLAIM_ID", "clopper_pearson_upper", "deployed_safety_claim", "runs_needed", "undecided_safety_claim"]

SAFETY_CLAIM_ID = "deployed_safety"


def _check_counts(failures: Any, runs: Any, confidence: Any) -> tuple[int, int, float]:
    for name, v in (("runs", runs), ("failures", failures)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ConfigError(f"clopper_pearson_upper.{name}: expected a non-negative integer, got {v!r}")
    if failures > runs:
        raise ConfigError(f"clopper_pearson_upper.failures: expected at most runs = {runs}, got {failures}")
    if isinstance(confidence, bool) or not isinstance(confidence, (int, float)) or not 0.0 < confidence < 1.0:
        raise ConfigError(f"clopper_pearson_upper.confidence: expected a probability in (0, 1), got {confidence!r}")
    return int(failures), int(runs), float(confidence)


def clopper_pearson_upper(failures: int, runs: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson upper confidence bound on a binomial probability.

    Parameters
    ----------
    failures : int
        Observed failures ``c``.
    runs : int
        Independent trials ``N`` (``N = 0`` gives the vacuous bound 1).
    confidence : float
        ``1 - alpha``.

    Returns
    -------
    float
        ``p_u`` with ``P[Binomial(N, p_u) <= c] = 1 - confidence``; 1 when ``c = N``.

    Raises
    ------
    ConfigError
        Negative or inconsistent counts, a confidence outside (0, 1).

    Examples
    --------
    >>> round(clopper_pearson_upper(0, 299), 6)
    0.009969
    >>> clopper_pearson_upper(0, 298) > 0.01
    True
    """
    c, n, conf = _check_counts(failures, runs, confidence)
    if c >= n:
        return 1.0
    from scipy.stats import beta

    return float(beta.ppf(conf, c + 1, n - c))


def runs_needed(target: float, confidence: float = 0.95) -> int:
    """Smallest ``N`` whose failure-free campaign gives an upper bound ``<= target``: ``ceil(ln(alpha)/ln(1 - target))``.

    Examples
    --------
    >>> runs_needed(0.01)
    299
    """
    if isinstance(target, bool) or not isinstance(target, (int, float)) or not 0.0 < target < 1.0:
        raise ConfigError(f"runs_needed.target: expected a probability in (0, 1), got {target!r}")
    n = math.ceil(math.log(1.0 - confidence) / math.log(1.0 - target))
    while clopper_pearson_upper(0, n, confidence) > target:  # guard the float edge of ceil
        n += 1
    return n


_STATEMENT = ("the deployed stack's per-run failure probability on the campaign's maps and obstacle layouts is at most "
              "the task's target (one-sided Clopper-Pearson bound)")


def deployed_safety_claim(campaign: Any, target: float, confidence: float = 0.95, max_listed: int = 20,
                          rerun: str = "corridornav design --campaign {n}", screened: int = 1) -> Claim:
    """The claim ``deployed_safety`` (method ``statistical``) from a campaign result.

    Parameters
    ----------
    campaign : CampaignResult
        :func:`corridornav.verification.campaign.run_campaign`'s result.
    target : float
        Largest acceptable per-run failure probability (the task's ``safety_target``).
    confidence : float
        Of the one-sided bound.
    max_listed : int
        Failed runs listed in the claim's evidence (all are counted).
    rerun : str
        The command suggested when the runs are too few (``{n}``: the runs needed).
    screened : int
        How many gain sets (this one included) were run on these same draws to choose this one (``corridornav
        design`` tries its candidates fastest first and keeps the first that qualifies). The bound's confidence is
        that of a gain set fixed before the draws; with ``screened = k > 1`` the claim says so, and its evidence gives
        the Bonferroni family-wise confidence ``1 - k (1 - confidence)`` that the chosen set's bound holds. The verdict
        is still the bound against the target (the selection rule of the design, docs/campaign.md, "Choosing on the
        same draws").

    Returns
    -------
    Claim
        Holds when the bound is ``<= target``; margin ``target - bound``; evidence N, c, the bound,
        the maps, the seeds and the failed runs (map, layout, seed, time, position, phase).
    """
    if not (isinstance(screened, int) and not isinstance(screened, bool) and screened >= 1):
        raise ValueError(f"deployed_safety_claim.screened: expected a whole number >= 1, got {screened!r}")
    n, c = campaign.n_runs, campaign.n_failures
    bound = clopper_pearson_upper(c, n, confidence)
    need = runs_needed(target, confidence)
    holds = bound <= target
    fails = campaign.failures
    spec = campaign.spec
    layouts = sorted({r.layout for r in campaign.runs})
    runs_on = f"{n} runs on {len(layouts)} obstacle layouts"
    if holds:
        detail = (f"{c} failures in {runs_on}: the {100 * confidence:g} % upper bound {bound:.4g} <= target {target:g}.")
    elif c == 0:
        detail = (f"no failure in {runs_on}, but {n} runs cannot show {target:g} at {100 * confidence:g} %: the bound is "
                  f"{bound:.4g}; run at least {need} ({rerun.format(n=need)}).")
    else:
        where = "; ".join(f"{r.map} seed {r.seed} at t = {r.t_end:.1f} s, ({r.position[0]:.2f}, {r.position[1]:.2f}) m, "
                          f"{r.phase}" for r in fails[:3])
        detail = (f"{c} failures in {runs_on}: the {100 * confidence:g} % upper bound {bound:.4g} > target {target:g}. "
                  f"First: {where}.")
    evidence = {
        "runs": n, "failures": c, "collisions": campaign.n_collisions, "upper_bound": bound, "confidence": confidence,
        "target": target, "runs_needed_without_failure": need, "maps": list(spec.maps), "seed": spec.seed,
        "seeds": [r.seed for r in campaign.runs], "success_rate": campaign.success_rate,
        "collisions_no_fault": campaign.collisions_no_fault, "collisions_fault": campaign.collisions_fault,
        "failed_runs": [r.to_dict() for r in fails[:max_listed]], "failed_runs_listed": min(len(fails), max_listed),
        "method_detail": "scipy.stats.beta.ppf(confidence, c + 1, N - c)",
        "partial": bool(getattr(campaign, "partial", False)), "runs_planned": spec.runs,
        "layouts": layouts, "variants_per_map": spec.variants,
    }
    assumptions = [_independence(spec), "the simulator's sonar, odometry and plant models"]
    if screened > 1:
        family = max(0.0, 1.0 - screened * (1.0 - confidence))
        evidence["screened_candidates"] = screened
        evidence["family_confidence_bonferroni"] = family
        assumptions.append(
            f"these gains were chosen among {screened} gain sets run on the same draws (design keeps the fastest that "
            f"qualifies): the {100 * confidence:g} % is that of a gain set fixed in advance; that the chosen set's "
            f"bound holds has family-wise confidence >= {100 * family:g} % (Bonferroni). Confirm on fresh draws: "
            f"corridornav campaign --gains gains.toml --runs {n} --seed <another seed>")
    if evidence["partial"]:
        detail = f"partial campaign (interrupted: {n} of {spec.runs} planned runs ran; N is what ran). " + detail
    return Claim(id=SAFETY_CLAIM_ID, statement=_STATEMENT, holds=holds, margin=target - bound, method="statistical",
                 detail=detail, assumptions=tuple(assumptions), evidence=evidence)


def _independence(spec: Any) -> str:
    """What the runs are independent draws of: the map family (a fresh layout per run) or the drawn layouts."""
    if spec.variants is None:
        return ("runs are independent draws of the campaign's distribution (maps, obstacle layouts, starts, faults, "
                "noise): every run of a map with obstacles has a layout of its own (CampaignSpec.variants = None), so the "
                "bound is on a fresh layout of the maps' family (CampaignSpec.obstacles)")
    return ("runs are independent draws of the campaign's distribution (maps, starts, faults, noise) given its obstacle "
            f"layouts ({spec.variants} per map with obstacles, CampaignSpec.variants, drawn once per seed): the bound is "
            "on those layouts, not on a fresh one")


def undecided_safety_claim(target: float, confidence: float = 0.95) -> Claim:
    """``deployed_safety`` when no campaign was run: not established (it does not hold)."""
    need = runs_needed(target, confidence)
    return Claim(id=SAFETY_CLAIM_ID, statement=_STATEMENT, holds=False, margin=None, method="statistical",
                 detail=f"no campaign was run; at least {need} failure-free runs are needed to show {target:g}.",
                 evidence={"runs": 0, "failures": 0, "target": target, "runs_needed_without_failure": need,
                           "undecided": True})
