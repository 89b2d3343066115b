"""Choose the deployed design by simulation evidence: candidates and the paper's gains on identical draws.

The analytic stages (:func:`corridornav.design.tuning.tuner.tune_candidates`) propose candidates, each re-checked
rigorously; this module decides among them with the campaign (the deployed stack: estimator, law, avoidance, in
the campaign maps). Every candidate and the paper's gains run the campaign with the *same* seed, so the start
errors, the sensor noise and the faults are the same draws for all of them (common random numbers): a difference
in collisions or success is a difference of the gains, not of the luck of the draw.

The design returned is the fastest-settling candidate whose one-sided Clopper-Pearson upper bound on the
per-run collision probability (Clopper & Pearson, Biometrika 26 (1934) 404-413) is at most the task's
``safety_target`` (default 1 %) and whose success rate is at least the paper's on the same draws. Where none
qualifies, :class:`~corridornav.design.errors.DesignInfeasibleError` names, per candidate, where it failed
(map, obstacle, phase) and what would relax it.

The campaign itself is behind a small :class:`CampaignEvaluator` protocol, so selection is tested with a fake
evaluator and runs against the campaign of :mod:`corridornav.verification.campaign` through :class:`SpecCampaign`.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol, runtime_checkable

from corridornav.analysis import GainSet
from corridornav.design import RobotProfile
from corridornav.design.errors import DesignInfeasibleError

from .safety import clopper_pearson_upper, runs_needed

__all__ = [
    "DEFAULT_SAFETY_TARGET",
    "CampaignEvaluator",
    "CampaignOutcome",
    "CandidateVerdict",
    "Failure",
        "Outcome",
    "Selection",
    "SpecCampaign",
    "clopper_pearson_upper",
    "failure_of_run",
    "runs_needed",
    "select_design",
    "where_failed",
]

#: Per-run collision probability the deployed design must stay below, with 95 % confidence, when the task
#: does not say (a ``safety_target`` field of the task overrides it).
DEFAULT_SAFETY_TARGET = 0.01


@dataclass(frozen=True)
class Failure:
    """One failed campaign run: where and in which phase it failed.

    Attributes
    ----------
    map : str
        Scenario (map) name.
    run : int
        Index of the run in the campaign (the same index is the same draw for every gain set).
    kind : str
        ``"collision"`` or ``"diverged"`` or ``"stalled"`` (neither goal nor collision).
    obstacle : str
        What was touched (``"obstacle 2"``, ``"wall 3"``) or ``""``.
    phase : str
        ``"avoidance"`` (an obstacle), ``"wall"`` (a wall or corner), ``"sonar fault"`` (during an injected
        loss of the side sonars) or ``"other"``.
    t : float, s
        Time of the failure.
    """

    map: str
    run: int
    kind: str
    obstacle: str = ""
    phase: str = "other"
    t: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"map": self.map, "run": self.run, "kind": self.kind, "obstacle": self.obstacle, "phase": self.phase,
                "t": self.t}


@runtime_checkable
class CampaignOutcome(Protocol):
    """What selection needs of a campaign result (the ``campaign`` API's ``CampaignResult`` provides it).

    The fields are read-only properties, so plain attributes (:class:`Outcome`) and properties
    (a result seen through ``_Evaluated``) both provide them.
    """

    @property
    def n_runs(self) -> int: ...

    @property
    def n_collisions(self) -> int: ...

    @property
    def success_rate(self) -> float: ...

    @property
    def per_map(self) -> Mapping[str, Any]: ...

    @property
    def failures(self) -> Sequence[Any]: ...

    def upper_bound(self, confidence: float = 0.95) -> float:
        """One-sided upper confidence bound on the per-run collision probability."""
        ...


class CampaignEvaluator(Protocol):
    """Runs the campaign of one gain set; the same ``seed`` must give the same draws for every gain set."""

    def __call__(self, gains: GainSet, seed: int) -> CampaignOutcome:
        """The campaign of ``gains`` with the draws of ``seed``."""
        ...


@dataclass(frozen=True)
class Outcome:
    """A plain :class:`CampaignOutcome` (handy in tests and for evaluators other than :class:`SpecCampaign`).

    Attributes
    ----------
    n_runs, n_collisions : int
    success_rate : float
        Fraction of runs that reached the goal or the end of the scenario without collision or divergence.
    per_map : dict
        ``{map: {"runs": n, "collisions": c, "success": s}}``.
    failures : tuple of Failure
    """

    n_runs: int
    n_collisions: int
    success_rate: float
    per_map: Mapping[str, Any] = field(default_factory=dict)
    failures: tuple[Failure, ...] = ()

    def upper_bound(self, confidence: float = 0.95) -> float:
        """Clopper-Pearson upper bound on the per-run collision probability (:func:`clopper_pearson_upper`)."""
        return clopper_pearson_upper(self.n_collisions, self.n_runs, confidence)


@dataclass(frozen=True)
class CandidateVerdict:
    """How one candidate fared in the campaign.

    Attributes
    ----------
    name : str
    settling : float, s
        Settling time from the envelope's worst state (what the candidates are ranked by).
    runs, collisions : int
    bound : float
        One-sided 95 % Clopper-Pearson upper bound on the collision probability.
    success_rate : float
    qualifies : bool
    reasons : tuple of str
        Why it does not qualify (empty when it does).
    failures : tuple of Failure
    """

    name: str
    settling: float
    runs: int
    collisions: int
    bound: float
    success_rate: float
    qualifies: bool
    reasons: tuple[str, ...] = ()
    failures: tuple[Failure, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"name": self.name, "settling_s": self.settling, "runs": self.runs, "collisions": self.collisions,
                "collision_bound_95": self.bound, "success_rate": self.success_rate, "qualifies": self.qualifies,
                "reasons": list(self.reasons), "failures": [f.to_dict() for f in self.failures]}


@dataclass(frozen=True)
class Selection:
    """The design chosen by simulation evidence.

    Attributes
    ----------
    gains : GainSet
        The chosen candidate's gains.
    chosen : CandidateVerdict
    paper : CandidateVerdict
        The paper's gains on the same draws (the success rate to match).
    verdicts : tuple of CandidateVerdict
        Every candidate evaluated, in the order tried (fastest-settling first).
    seed : int
    target : float
        The collision-probability target.
    """

    gains: GainSet
    chosen: CandidateVerdict
    paper: CandidateVerdict
    verdicts: tuple[CandidateVerdict, ...]
    seed: int
    target: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {"chosen": self.chosen.to_dict(), "paper": self.paper.to_dict(),
                "verdicts": [v.to_dict() for v in self.verdicts], "seed": self.seed, "target": self.target,
                "gains": self.gains.to_dict()}


def _failures_of(outcome: Any) -> tuple[Failure, ...]:
    out = []
    for f in getattr(outcome, "failures", ()) or ():
        if isinstance(f, Failure):
            out.append(f)
        elif isinstance(f, Mapping):
            out.append(Failure(map=str(f.get("map", "")), run=int(f.get("run", -1)), kind=str(f.get("kind", "collision")),
                               obstacle=str(f.get("obstacle", "")), phase=str(f.get("phase", "other")),
                               t=float(f.get("t", math.nan))))
    return tuple(out)


def _disqualified(paper: CampaignOutcome, target: float, confidence: float) -> Callable[[Sequence[Any]], bool]:
    """``stop(records)``: true once a candidate's runs so far already rule it out on the paper's full campaign.

    A candidate qualifies with at most ``c_max`` failed runs (collisions or divergences; the largest count whose
    Clopper-Pearson bound over the paper's ``N`` runs is within ``target``) and at most as many runs short of the
    goal as the paper's gains (the same draws, so the same ``N``). Either count only grows with more runs and the
    bound only falls with ``N``, so a campaign stopped there could not have qualified: the partial verdict is the
    full one. When no count qualifies at ``N`` (too few runs for the target) nothing stops: the campaign is then
    evidence, not a decision.
    """
    n = int(paper.n_runs)
    c_max = -1
    while c_max + 1 <= n and clopper_pearson_upper(c_max + 1, n, confidence) <= target:
        c_max += 1
    short_max = n - round(paper.success_rate * n)
    if c_max < 0:  # no campaign of N runs can show the target: nothing to decide early, run it in full as evidence
        return lambda records: False

    def stop(records: Sequence[Any]) -> bool:
        failed = sum(1 for r in records if r.failed)
        short = sum(1 for r in records if not r.succeeded)
        return failed > c_max or short > short_max

    return stop


def _verdict(name: str, settling: float, outcome: CampaignOutcome, target: float, paper_success: float | None,
             confidence: float) -> CandidateVerdict:
    bound = float(outcome.upper_bound(confidence))
    reasons = []
    if getattr(getattr(outcome, "result", None), "partial", False):
        reasons.append(f"campaign stopped after {outcome.n_runs} runs, when it could no longer qualify")
    if bound > target:
        reasons.append(f"collision bound {100 * bound:.3g} % > target {100 * target:.3g} % "
                       f"({outcome.n_collisions} collisions in {outcome.n_runs} runs, one-sided {100 * confidence:g} % "
                       "Clopper-Pearson)")
    if paper_success is not None and outcome.success_rate < paper_success:
        reasons.append(f"success {100 * outcome.success_rate:.3g} % < the paper's {100 * paper_success:.3g} % "
                       "on the same draws")
    return CandidateVerdict(name, float(settling), int(outcome.n_runs), int(outcome.n_collisions), bound,
                            float(outcome.success_rate), not reasons, tuple(reasons), _failures_of(outcome))


def where_failed(failures: Sequence[Failure | Mapping[str, Any]], most: int = 4) -> str:
    """``"3 x obstacle 1 (avoidance) in paper-corridor, ..."``: the ``most`` most frequent places first.

    ``failures`` are :class:`Failure` objects or their :meth:`Failure.to_dict` form (as in a report's JSON).
    """
    fs = [f if isinstance(f, Failure) else Failure(map=str(f.get("map", "")), run=int(f.get("run", -1)),
                                                   kind=str(f.get("kind", "collision")), obstacle=str(f.get("obstacle", "")),
                                                   phase=str(f.get("phase", "other"))) for f in failures]
    # grouped by the surface touched, not by where on it ("footprint touched wall[18] at (x, y) m, heading ...")
    cnt = Counter((f.map, (f.obstacle or f.kind).split(" at (")[0], f.phase) for f in fs)
    return ", ".join(f"{n} x {what} ({phase}) in {m}" for (m, what, phase), n in cnt.most_common(most))


_where = where_failed


def _relax_hints(verdicts: Sequence[CandidateVerdict], target: float, confidence: float) -> tuple[str, ...]:
    hints = []
    n_min = runs_needed(target, confidence)
    if any(v.runs > 0 and v.collisions == 0 and v.runs < n_min for v in verdicts):
        hints.append(f"run at least {n_min} campaign runs (a collision-free campaign of fewer cannot show "
                     f"{100 * target:.3g} % at {100 * confidence:g} % confidence)")
    if any("an analytic claim fails" in r for v in verdicts for r in v.reasons):
        hints.append("the candidates that qualified in the campaign fail an analytic claim: see their reasons "
                     "(corridornav verify on their gains names the margin)")
    # the campaign's phases (RunRecord.phase) and the Failure vocabulary ("avoidance", "wall") both count
    phases = Counter(f.phase.split(" (")[0] for v in verdicts for f in v.failures)
    if phases.get("avoidance") or phases.get("obstacle pass"):
        hints.append("less lateral gain (k2/a2: slower settling, the centring pulls robots back into the obstacles they "
                     "pass; in every campaign measured the faster laws lost more robots there, docs/tuning.md), or "
                     "more room for the avoidance (d_max, the swerve bound)")
    if phases.get("wall") or phases.get("corner"):
        hints.append("more heading authority or a lower speed at corners (the corner bound, docs/tuning.md)")
    if any(f.phase.endswith("sonar fault") or f.phase.endswith("(sonar fault)") for v in verdicts for f in v.failures):
        hints.append("a slower u_d: the robot drifts for the length of the sonar fault")
    hints.append(f"raise the task's safety_target above {100 * target:.3g} %")
    return tuple(hints)


def select_design(candidates: Sequence[Any], paper: GainSet, evaluator: CampaignEvaluator, *,
                  seed: int = 0, target: float = DEFAULT_SAFETY_TARGET, confidence: float = 0.95,
                  progress: Callable[[str], None] | None = None,
                  screen: Callable[[GainSet], Sequence[str]] | None = None) -> Selection:
    """The fastest-settling candidate that is safe and at least as successful as the paper's gains.

    Parameters
    ----------
    candidates : sequence of (str, GainSet, float) or of Candidate
        ``(name, gains, settling time in s)``, or objects with ``name``, ``gains``, ``settling``
        (:class:`corridornav.design.tuning.candidates.Candidate`), each already re-checked rigorously.
    paper : GainSet
        The reference gains (their success rate on the same draws is the bar).
    evaluator : CampaignEvaluator
        Runs the campaign; called with the same ``seed`` for every gain set (common random numbers).
    seed : int
    target : float
        Largest acceptable per-run collision probability (the bound must be ``<=`` it).
    confidence : float
        Level of the one-sided Clopper-Pearson bound.
    progress : callable, optional
        Called with a line of text before each campaign.
    screen : callable, optional
        ``screen(gains) -> reasons``: the analytic claims a candidate fails (empty when every required one holds),
        e.g. the failing claims of :func:`corridornav.verification.verify.verify`. Called on a candidate once its
        campaign qualifies (before it is accepted); a candidate with reasons is dropped, the diagnosis says why, and
        the next one is tried.

    Returns
    -------
    Selection

    Raises
    ------
    DesignInfeasibleError
        No candidate qualifies: the message names, per candidate, the reasons and where its runs failed.
    ValueError
        No candidates, or a target outside (0, 1).
    """
    if not candidates:
        raise ValueError("select_design.candidates: expected at least one candidate, got none")
    if not 0 < target < 1:
        raise ValueError(f"select_design.target: expected a probability in (0, 1), got {target!r}")
    candidates = [(c.name, c.gains, c.settling) if hasattr(c, "gains") else tuple(c) for c in candidates]
    say = progress or (lambda _s: None)
    say("campaign: the paper's gains")
    ref = evaluator(paper, seed)
    paper_v = _verdict("paper", math.nan, ref, target, None, confidence)
    verdicts = []
    for name, gains, settling in sorted(candidates, key=lambda c: c[2]):
        say(f"campaign: candidate {name} (settles in {settling:.3g} s)")
        if getattr(evaluator, "early_stop", False):
            outcome = evaluator(gains, seed, stop=_disqualified(ref, target, confidence))  # type: ignore[call-arg]
        else:
            outcome = evaluator(gains, seed)
        v = _verdict(name, settling, outcome, target, paper_v.success_rate, confidence)
        # screened once its campaign qualifies (a campaign stopped at its first disqualifying run is cheaper than
        # the full verification of every candidate, and the tuner has re-checked the rigorous claims already)
        dropped = tuple(screen(gains)) if screen is not None and v.qualifies else ()
        if dropped:
            say(f"candidate {name}: qualified in the campaign, dropped ({'; '.join(dropped)})")
            v = replace(v, qualifies=False, reasons=tuple(f"qualified in the campaign but an analytic claim fails: {r}"
                                                          for r in dropped))
        verdicts.append(v)
        if v.qualifies:
            return Selection(gains, v, paper_v, tuple(verdicts), seed, target)
    lines = [f"{v.name} ({v.settling:.3g} s): " + "; ".join(v.reasons)
             + (f"; failed at {_where(v.failures)}" if v.failures else "") for v in verdicts]
    raise DesignInfeasibleError(
        f"None of the {len(verdicts)} candidates is safe in the deployed loop on the campaign's draws (seed {seed}): "
        + " | ".join(lines) + ".",
        ("deployed_safety",), _relax_hints(verdicts, target, confidence),
        {"candidates": [v.to_dict() for v in verdicts], "paper": paper_v.to_dict(), "target": target, "seed": seed})


def failure_of_run(run: Any) -> Failure:
    """A :class:`Failure` from a campaign :class:`~corridornav.verification.campaign.RunRecord`."""
    phase = "sonar fault" if run.fault is not None and run.fault_overlapped else str(run.phase)
    return Failure(map=f"{run.map} ({run.layout})", run=int(run.index), kind=str(run.status), obstacle=str(run.detail),
                   phase=phase, t=float(run.t_end))


@dataclass(frozen=True)
class _Evaluated:
    """A campaign result seen through :class:`CampaignOutcome` (failures as :class:`Failure`)."""

    result: Any

    @property
    def n_runs(self) -> int:
        return int(self.result.n_runs)

    @property
    def n_collisions(self) -> int:
        return int(self.result.n_failures)  # collisions and divergences: what deployed_safety counts

    @property
    def success_rate(self) -> float:
        return float(self.result.success_rate)

    @property
    def per_map(self) -> Mapping[str, Any]:
        return {k: v.to_dict() for k, v in self.result.per_map.items()}

    @property
    def failures(self) -> tuple[Failure, ...]:
        return tuple(failure_of_run(r) for r in self.result.failures)

    def upper_bound(self, confidence: float = 0.95) -> float:
        return float(self.result.upper_bound(confidence))


class SpecCampaign:
    """:class:`CampaignEvaluator` over :func:`corridornav.verification.campaign.run_campaigns`.

    Every gain set runs on the draws of ``spec`` with the seed it is called with (common random numbers).
    :meth:`prefetch` runs several gain sets in shared batches at once (faster than one by one); later calls with
    the same gain set and seed return the stored result.

    Parameters
    ----------
    robot : RobotProfile
    spec : CampaignSpec
    progress : callable, optional
        Called with a line of text before each batch.
    """

    def __init__(self, robot: RobotProfile, spec: Any, progress: Callable[[str], None] | None = None,
                 executor: Any = None) -> None:
        self.robot, self.spec, self.progress, self.executor = robot, spec, progress, executor
        self._done: dict[tuple[int, int], Any] = {}

    #: :func:`select_design` may pass ``stop`` (a candidate's campaign ends once it cannot qualify).
    early_stop = True
    #: Runs per chunk (times the gain sets run together): ``stop`` is decided chunk by chunk, so a candidate that
    #: has failed is dropped after a few runs of every map, not after whole maps (a map's layouts share its chunks).
    runs_per_chunk = 10

    def prefetch(self, gains: Sequence[GainSet], seed: int, stop: Callable[[Sequence[Any]], bool] | None = None) -> list[Any]:
        """Run the campaign of every gain set in ``gains`` on the draws of ``seed``; the raw CampaignResults.

        ``stop``: see :func:`corridornav.verification.campaign.run_campaigns` (the result may then be partial). A
        stored partial result is run again in full when asked for without ``stop``.
        """
        from dataclasses import replace

        from .campaign import run_campaigns

        def stored(g: GainSet) -> bool:
            hit = self._done.get((id(g), seed))
            return hit is not None and (stop is not None or not hit[1].partial)

        todo = [g for g in gains if not stored(g)]
        if todo:
            results = run_campaigns(todo, self.robot, replace(self.spec, seed=seed), progress=self.progress, stop=stop,
                                    executor=self.executor, chunk=self.runs_per_chunk * len(todo))
            for g, r in zip(todo, results, strict=True):
                self._done[(id(g), seed)] = (g, r)  # keep g alive so its id stays unique
        return [self._done[(id(g), seed)][1] for g in gains]

    def __call__(self, gains: GainSet, seed: int, stop: Callable[[Sequence[Any]], bool] | None = None) -> _Evaluated:
        return _Evaluated(self.prefetch([gains], seed, stop)[0])

    def has(self, gains: GainSet, seed: int) -> bool:
        """Whether the campaign of ``gains`` (this very object) on the draws of ``seed`` has been run."""
        return (id(gains), seed) in self._done
