"""Candidates for simulation in the loop: a Pareto set of designs, settling time against deployment margins.

:func:`tune_candidates` designs the law (:func:`~corridornav.design.tuning.tuner.tune_gains`, convex slices then
CasADi shooting) under the derived deployment constraints (``corner_bound``: the corner bound in place of the
calibrated ``turn_authority``; ``turn_rate_bound = "tight"``) for a few values of the task's ``caution`` (the
smallest ``k`` of eq. 9: the one requirement that is still a choice, see docs/tuning.md; by default the law is
designed once, at the smallest caution, and :func:`raise_caution` raises its ``k`` for the others), then designs
the avoidance constants of eqs. (11)-(15) into the turn-rate budget the law leaves:

- the law's tight ``sup |omega|`` is enclosed rigorously; the avoidance gets the rest,
  ``omega_max - margin - sup |omega|`` (the tight ``sup |omega + omega_p|`` is exactly the sum of the two,
  :func:`corridornav.analysis.bounds.turn_rate_sup`), by scaling ``(k_psi, gamma)`` of the paper's shape
  (``omega_p`` is linear in them, so its maximum scales exactly);
- ``d_max`` (the range at which the repulsion starts, eq. 12) is a design variable over a few values up to the
  sonar's range; ``d_min`` is the sonar's shortest range (``range_min``, at least 0.15 m: the Polaroid 6500's);
- every candidate is re-checked: every named constraint (with ``swerve`` and ``corner``), and the
  interval-rigorous claims ``turn_rate_limit`` and ``wheel_speed_bound`` (with avoidance) on the final,
  rounded constants.

With ``line_search`` (what ``corridornav design`` uses) the laws of :func:`toward` are added: from the smallest
caution's law toward the design whose sonar validity is bounded along the trajectories (``Task.sonar_bound =
"trajectory"``) rather than by the Lyapunov level set, each re-checked in full.

The candidates not dominated in (settling time, swerve margin: path to spare in the nominal encounter) are returned, fastest
first (``pareto=False``: all of them, what ``corridornav design`` uses);
:func:`corridornav.verification.selection.select_design` then decides among them with the campaign.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from corridornav.analysis import Claim, GainSet, check_turn_rate_limit, check_wheel_speed_bound, load_gains
from corridornav.analysis.bounds import TurnRateSup, avoidance_sup, turn_rate_sup

from ..errors import DesignInfeasibleError
from ..robot import RobotProfile
from ..task import Task
from .constraints import ConstraintValue, DesignSpec, evaluate_constraints
from .deployment import swerve_encounter
from .rounding import round_gains
from .tuner import TuneResult, _not_required, _recheck, _settling_record, tune_gains

__all__ = ["Candidate", "fit_avoidance", "pareto_front", "raise_caution", "tune_candidates"]


@dataclass(frozen=True)
class Candidate:
    """One re-checked design proposed for the campaign.

    Attributes
    ----------
    name : str
    gains : GainSet
        Law and avoidance constants (rounded, re-verified).
    settling : float, s
        Settling time from the envelope's worst state (sampled nonlinear loop, the tuner's definition).
    constraints : dict of ConstraintValue
        Every named constraint on ``gains``.
    claims : tuple of Claim
        The rigorous re-check (the tuner's, plus ``turn_rate_limit`` and ``wheel_speed_bound`` with the final
        avoidance constants).
    turn_rate : TurnRateSup
        Tight ``sup |omega + omega_p|``.
    settings : dict
        What produced it (``caution``, ``d_max``, ``avoidance_scale``).
    tune : TuneResult or None
        The law's design (settling, slices, spec) the candidate was built from; its ``gains`` are the law's
        before the avoidance constants were fitted (use :attr:`gains`).
    """

    name: str
    gains: GainSet
    settling: float
    constraints: Mapping[str, ConstraintValue]
    claims: tuple[Claim, ...]
    turn_rate: TurnRateSup
    settings: Mapping[str, float] = field(default_factory=dict)
    tune: TuneResult | None = field(default=None, repr=False, compare=False)

    @property
    def holds(self) -> bool:
        """Every constraint and every required claim holds."""
        return all(c.holds for c in self.constraints.values()) and all(c.holds for c in self.claims)

    @property
    def margin(self) -> float:
        """Swerve margin (m): path to spare in the nominal encounter, how far ahead of the obstacle edge the
        footprint is already ``swerve_margin`` clear of it (what the avoidance constants buy; the turn-rate and
        corner constraints are filled to their required margins by design, so they do not order the candidates)."""
        return float(self.settings.get("swerve_spare", math.nan))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {"name": self.name, "settling_s": self.settling, "margin": self.margin, "settings": dict(self.settings),
                "gains": self.gains.to_dict(), "turn_rate_sup": self.turn_rate.upper,
                "constraints": {n: c.to_dict() for n, c in self.constraints.items()},
                "claims": {c.id: bool(c.holds) for c in self.claims}}


def fit_avoidance(g: GainSet, spec: DesignSpec, d_max: float, fill: bool = True) -> GainSet:
    """``g`` with the avoidance constants designed into the turn-rate budget its law leaves (see the module).

    ``fill``: scale the paper's ``(k_psi, gamma)`` to the whole budget (True), or keep the paper's constants where
    they fit and scale them down only where they do not (False).

    Raises
    ------
    DesignInfeasibleError
        The law leaves no turn rate for avoidance, or ``d_max`` is outside ``(d_min, range_max]``.
    """
    sonar = spec.robot.sonar
    d_min = max(0.15, float(sonar.range_min))
    if not d_min < d_max <= sonar.range_max:
        raise DesignInfeasibleError(
            f"d_max = {d_max:.3g} m is outside the sonar's usable ranges ({d_min:.3g}, {sonar.range_max:.3g}] m",
            ("swerve",), (f"choose d_max in ({d_min:.3g}, {sonar.range_max:.3g}] m",), {"d_max": d_max})
    law_sup = turn_rate_sup(g.replace(k_psi=0.0, gamma=0.0)).law_upper
    budget = spec.omega_max - spec.margins.turn_rate - law_sup
    wheel = (spec.wheel_speed_max - spec.margins.wheel_speed - spec.u_d) / (spec.track_width / 2) - law_sup
    budget = min(budget, wheel)
    if budget <= 0:
        raise DesignInfeasibleError(
            f"the law's tight sup |omega| = {law_sup:.4g} rad/s leaves no turn rate for avoidance below omega_max = "
            f"{spec.omega_max:.4g} rad/s", ("turn_rate",), ("a law with less heading gain k1",), {"law_sup": law_sup})
    paper = load_gains("paper")
    shape = paper.replace(d_min=d_min, d_max=d_max)
    wp = avoidance_sup(shape).upper
    s = budget / wp * (1 - 2e-3)  # a little room for the rounding of k_psi and gamma (re-verified anyway)
    s = s if fill else min(s, 1.0)
    return g.replace(k_psi=paper.k_psi * s, gamma=paper.gamma * s, B=paper.B, K=paper.K, a=paper.a, d_min=d_min,
                     d_max=d_max)


def _candidate(res: TuneResult, d_max: float, name: str, caution: float, fill: bool = True) -> Candidate | None:
    """The tuned law with avoidance designed for ``d_max`` (``fill``: see :func:`fit_avoidance`), re-checked; None if
    something fails."""
    g = fit_avoidance(res.gains, res.spec, d_max, fill)
    wp = avoidance_sup(g).upper
    spec = replace(res.spec, omega_p_max=wp, avoidance={k: float(getattr(g, k)) for k in
                                                        ("k_psi", "gamma", "B", "K", "a", "d_min", "d_max")})

    def evaluate(gg: GainSet) -> dict[str, ConstraintValue]:
        return evaluate_constraints(gg, replace(spec, omega_p_max=avoidance_sup(gg).upper))

    g, cons, _digits = round_gains(g.replace(name=name), evaluate)
    lim = spec.limits()
    claims = tuple(c for c in res.claims if c.id not in ("turn_rate_limit", "wheel_speed_bound", "omega_bound_with_avoidance",
                                                         "omega_bound"))
    claims += (check_turn_rate_limit(g, lim), check_wheel_speed_bound(g, lim, with_avoidance=True))
    enc = swerve_encounter(g, spec.robot.footprint_radius, spec.dt, margin=spec.task.swerve_margin)
    cand = Candidate(name=name, gains=g, settling=float(max(res.settling["tuned"])), constraints=dict(cons), claims=claims,
                     turn_rate=turn_rate_sup(g),
                     settings={"caution": caution, "d_max": d_max, "avoidance_scale": g.k_psi, "swerve_spare": enc.spare,
                               "fill": float(fill)},
                     tune=res)
    return cand if cand.holds else None


def raise_caution(res: TuneResult, caution: float, seed: int = 0) -> TuneResult | None:
    """The law of ``res`` with eq. (9)'s ``k`` raised to the smallest value a larger ``caution`` allows.

    ``k = caution u_d / x_op`` (rounded up), ``(k1, k2, a1, a2)`` unchanged: every named constraint is evaluated
    again under the task with that caution and the rigorous re-check of the tuner runs on the new constants
    (``k`` enters the tight turn-rate sup, the certified region and forward motion); the settling times are
    simulated again. The nonlinear design at the larger caution is local (Ipopt from a convex slice) and can land
    far from this point: pioneer-2dx, paper corridor, caution 0.4 tuned directly settles in 35.2 s, the caution-0.2
    law with ``k`` raised to caution 0.4 in 28.1 s, with every constraint holding (docs/tuning.md).

    Parameters
    ----------
    res : TuneResult
        A design at a smaller caution.
    caution : float
        The larger caution (fraction of ``u_d`` slowed at the wall clearance).
    seed : int
        Seed of the re-check's random cross-checks and of the settling perturbations.

    Returns
    -------
    TuneResult or None
        None when a named constraint or a required claim fails with the larger ``k``.
    """
    spec = replace(res.spec, task=res.spec.task.replace(caution=float(caution)))
    k_min = float(caution) * spec.u_d / spec.x_op
    g = res.gains.replace(k=max(float(res.gains.k), k_min * (1 + 1e-6)))
    g, cons, _digits = round_gains(g, lambda gg: evaluate_constraints(gg, spec))
    if not all(c.holds for c in cons.values()):
        return None
    try:
        claims = _recheck(g, spec, seed)
    except DesignInfeasibleError:
        return None
    settle = _settling_record(g, spec, float(res.settling.get("warm_start", math.nan)), seed)
    prov = dict(res.gains.provenance)
    prov.update({
        "task": spec.task.to_dict(),
        "caution_raised_from": {"caution": res.spec.task.caution, "k": float(res.gains.k)},
        "active_constraints": [n for n, c in cons.items() if c.active],
        "constraints": {n: c.to_dict() for n, c in cons.items()},
        "settling_s": {**dict(prov.get("settling_s", {})), "tuned_worst": max(settle["tuned"]),
                       "tuned_perturbed_1pct_max": settle["tuned_perturbed_1pct"]["max"]},
        "recheck": {c.id: {"holds": bool(c.holds), "method": c.method, "required": c.id not in _not_required(spec.task),
                           "margin": float(c.margin) if c.margin is not None and math.isfinite(c.margin) else str(c.margin)}
                    for c in claims},
    })
    return replace(res, gains=g.replace(provenance=prov), spec=spec, constraints=dict(cons), claims=claims,
                   settling=settle)


#: Steps ``lambda`` of the line search from the level-set design toward the trajectory design (see :func:`toward`).
LINE_STEPS = (0.05, 0.1, 0.2, 0.3)


def toward(res: TuneResult, robot: RobotProfile, steps: Sequence[float] = LINE_STEPS, seed: int = 0) -> list[TuneResult]:
    """Laws between ``res`` (designed under the level-set sonar bound) and the design the tuner finds when the sonar
    validity is bounded along the trajectories instead (task ``sonar_bound = "trajectory"``).

    The level set caps ``k2`` far below what the sensor needs (docs/tuning.md, "Sonar validity along the
    trajectories"); without it the shooting design overshoots the constraints that have no solver form (``swerve``,
    the rigorous turn-rate sup). So the constants are moved on the segment ``g(lambda) = g0 + lambda (g* - g0)``
    (``k1, k2, a1, a2``; ``k`` of ``res``) for each ``lambda`` of ``steps`` in order, every named constraint is
    evaluated under the trajectory bound and the rigorous re-check of the tuner is run; the search stops at the
    first point that fails. Where the trajectory-bound design passes its own checks it is added as ``lambda = 1``.
    Returns the laws that pass (possibly none), each a full :class:`TuneResult`.
    """
    task = res.spec.task.replace(sonar_bound="trajectory")
    feasible: TuneResult | None = None
    try:
        feasible = tune_gains(robot, task, objective=res.objective, name=res.gains.name)
        target = {k: float(getattr(feasible.gains, k)) for k in ("k1", "k2", "a1", "a2")}
    except DesignInfeasibleError as exc:  # the usual case: the shooting design fails swerve / the rigorous sup
        got = exc.diagnosis.get("gains", {}).get("casadi")
        if got is None:
            return []
        target = {k: float(got[k]) for k in ("k1", "k2", "a1", "a2")}
    spec = replace(res.spec, task=task)
    g0 = res.gains
    out: list[TuneResult] = []
    for lam in steps:
        g = g0.replace(**{k: float(getattr(g0, k)) + lam * (v - float(getattr(g0, k))) for k, v in target.items()})
        g, cons, _digits = round_gains(g, lambda gg: evaluate_constraints(gg, spec))
        if not all(c.holds for c in cons.values()):
            break
        try:
            claims = _recheck(g, spec, seed)
        except DesignInfeasibleError:
            break
        settle = _settling_record(g, spec, float(res.settling.get("warm_start", math.nan)), seed)
        prov = dict(res.gains.provenance)
        prov.update({"task": task.to_dict(), "line_search": {"lambda": lam, "from": {k: float(getattr(g0, k)) for k in target},
                                                            "toward": target},
                     "active_constraints": [n for n, c in cons.items() if c.active],
                     "constraints": {n: c.to_dict() for n, c in cons.items()},
                     "settling_s": {**dict(prov.get("settling_s", {})), "tuned_worst": max(settle["tuned"])}})
        out.append(replace(res, gains=g.replace(provenance=prov), spec=spec, constraints=dict(cons), claims=claims,
                           settling=settle))
    if feasible is not None:  # the trajectory-bound design itself passed its checks: the end of the line
        prov = {**dict(feasible.gains.provenance), "line_search": {"lambda": 1.0, "toward": target}}
        out.append(replace(feasible, gains=feasible.gains.replace(provenance=prov)))
    return out


def pareto_front(cands: Sequence[Candidate]) -> list[Candidate]:
    """The candidates no other one beats in both settling time (lower) and margin (higher), fastest first."""
    front = [c for c in cands
             if not any((o.settling <= c.settling and o.margin >= c.margin) and (o.settling < c.settling or o.margin > c.margin)
                        for o in cands)]
    return sorted(front, key=lambda c: c.settling)


def _laws(robot: RobotProfile, base: Task, cautions: Sequence[float], ladder: bool, objective: str,
          say: Callable[[str], None], line_search: bool = False) -> tuple[list[tuple[float, str, TuneResult]],
                                                                           DesignInfeasibleError | None]:
    """The law designs ``(caution, label, result)``: one per caution, tuned at each caution, or (``ladder``) tuned at
    the smallest and :func:`raise_caution` for the others (falling back to tuning where raising ``k`` breaks a
    constraint); with ``line_search`` also the laws of :func:`toward` from the smallest caution's design (label
    ``-l<lambda>``), their ``k`` raised likewise."""
    out: list[tuple[float, str, TuneResult]] = []
    last: DesignInfeasibleError | None = None
    first: TuneResult | None = None
    line: list[TuneResult] = []
    for c in sorted(float(x) for x in cautions):
        res = raise_caution(first, c) if ladder and first is not None else None
        if res is None:
            say(f"design: caution {c:g}")
            try:
                res = tune_gains(robot, base.replace(caution=c), objective=objective, name=f"tuned-{robot.name}")
            except DesignInfeasibleError as exc:
                last = exc
                continue
        else:
            say(f"design: caution {c:g} (k raised on the caution-{first.spec.task.caution:g} law)" if first else "")
        if first is None and line_search:
            say(f"design: caution {c:g}, toward the trajectory sonar bound")
            line = toward(res, robot)
        first = first or res
        out.append((c, "", res))
        for lr in line:
            lam = lr.gains.provenance["line_search"]["lambda"]
            lc = lr if lr.spec.task.caution == c else raise_caution(lr, c)
            if lc is not None:
                out.append((c, f"-l{lam:g}", lc))
    return out, last


def tune_candidates(robot: RobotProfile, task: Task | None = None, *, cautions: Sequence[float] = (0.4, 0.2),
                    d_maxes: Sequence[float] = (1.0,), pareto: bool = True, objective: str = "settling",
                    ladder: bool = True, progress: Callable[[str], None] | None = None,
                    line_search: bool = False) -> list[Candidate]:
    """Propose re-checked candidates for the campaign (see the module docstring).

    Parameters
    ----------
    robot : RobotProfile
    task : Task, optional
        Default ``paper-corridor``; it is designed with ``corner_bound = True``, ``turn_authority = 0`` and
        ``turn_rate_bound = "tight"``.
    cautions : sequence of float
        Values of the task's ``caution`` (eq. 9's smallest ``k`` as a fraction of ``u_d`` at the wall clearance).
    d_maxes : sequence of float, m
        Ranges at which the avoidance's repulsion starts (eq. 12).
    pareto : bool
        Return only the Pareto front (default) or every candidate that passed.
    objective : str
        What the law's design minimises (:func:`corridornav.design.tuning.tuner.tune_gains`).
    ladder : bool
        Design the law once, at the smallest caution, and raise its ``k`` for the larger ones
        (:func:`raise_caution`; a caution where that breaks a constraint is tuned directly). False: tune every
        caution directly.
    progress : callable, optional
        Called with a line of text per design.
    line_search : bool
        Add the laws of :func:`toward` (between the level-set design and the trajectory-bound design of the
        smallest caution; default False). ``corridornav design`` adds them: the campaign decides among them.

    Returns
    -------
    list of Candidate
        Fastest-settling first.

    Raises
    ------
    DesignInfeasibleError
        No candidate passes its checks (the last design's diagnosis).
    """
    from ..task import load_task

    base = (load_task("paper-corridor") if task is None else task).replace(
        turn_authority=0.0, corner_bound=True, turn_rate_bound="tight")
    say = progress or (lambda _s: None)
    laws, last = _laws(robot, base, cautions, ladder, objective, say, line_search)
    out: list[Candidate] = []
    for c, label, res in laws:
        for d in d_maxes:
            if d > robot.sonar.range_max:
                continue
            # the paper's avoidance constants first (same settling: the tie goes to them); the laws of the line search
            # with them only (filling the budget lost robots in every campaign measured, docs/tuning.md)
            for fill in (False,) if label else (False, True):
                try:
                    cand = _candidate(res, float(d), f"tuned-{robot.name}-c{c:g}-d{d:g}{label}" + ("-fill" if fill else ""),
                                      float(c), fill)
                except DesignInfeasibleError as exc:
                    last = exc
                    continue
                if cand is not None and not any(o.gains == cand.gains.replace(name=o.gains.name) for o in out):
                    out.append(cand)
    if not out:
        if last is not None:
            raise last
        raise DesignInfeasibleError("no candidate passed its re-check", ("turn_rate",), (), {})
    return pareto_front(out) if pareto else sorted(out, key=lambda c: c.settling)
