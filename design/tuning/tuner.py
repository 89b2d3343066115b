"""Gain design for a robot and a task: :func:`tune_gains` orchestrates cvxpy, CasADi and the re-check.

1. a-priori checks in closed form (turn-rate budget left after the avoidance allowance, sonar validity of
   the envelope's heading, wheel speed at cruise) - a conflict raises :class:`DesignInfeasibleError`;
2. cvxpy: the convex slices over an ``(a1, a2)`` grid (best linearised decay per slice); no feasible slice
   means the linear requirements already conflict, diagnosed by an elastic program;
3. the slice optima are simulated (sampled nonlinear loop, numpy batch) from the envelope's worst states;
   the best one warm-starts
4. CasADi/Ipopt: multiple shooting of the sampled loop with every constraint; for ``objective="settling"``
   a bisection on the settling time (the band is a bound on the shooting states from that time on);
5. re-check: every named constraint numerically (:func:`~corridornav.design.tuning.constraints.evaluate_constraints`)
   and rigorously with :mod:`corridornav.analysis` (omega bound with avoidance, tight turn-rate sup, wheel
   speed sup, certified region covering the envelope, linearisation at dt). Anything failing raises.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from corridornav.analysis import (
    Claim,
    GainSet,
    check_certified_region,
    check_linearisation,
    check_omega_bound,
    check_omega_bound_with_avoidance,
    check_turn_rate_limit,
    check_wheel_speed_bound,
    load_gains,
)
from corridornav.analysis._io import atomic_write_text
from corridornav.analysis.gains import gains_to_toml
from corridornav.analysis.jsonio import to_jsonable

from ..errors import DesignInfeasibleError
from ..robot import RobotProfile
from ..task import Task
from .catalogue import CATALOGUE, entry
from .constraints import (
    A1_RANGE,
    A2_RANGE,
    GRID_GAP,
    ConstraintValue,
    DesignSpec,
    evaluate_constraints,
    resolve_spec,
    settling_time,
)
from .convex import ConvexSlices, SliceResult, elastic_diagnosis, sonar_level, turn_budget
from .rounding import round_gains
from .shooting import OBJECTIVES, NLPResult, ShootingProblem

__all__ = ["A1_GRID", "A2_GRID", "RECHECK_CLAIMS", "TuneResult", "load_gains_for", "tune_gains", "write_gains"]

#: The analysis claims the re-check runs, and the constraint each one backs.
RECHECK_CLAIMS = {
    "omega_bound": "turn_rate",
    "omega_bound_with_avoidance": "turn_rate",
    "turn_rate_limit": "turn_rate",
    "wheel_speed_bound": "wheel_speed",
    "certified_region": "wall_contact",
    "linearisation": "sampled_data",
}


def _not_required(task: Task) -> tuple[str, ...]:
    """Re-check claims the design does not promise: eq. (8), with and without avoidance, under
    ``turn_rate_bound = "tight"`` (the interval-rigorous ``turn_rate_limit`` and ``wheel_speed_bound`` decide)."""
    return ("omega_bound", "omega_bound_with_avoidance") if task.turn_rate_bound == "tight" else ()


A1_GRID = np.geomspace(*A1_RANGE, 7)
A2_GRID = np.geomspace(A2_RANGE[0], 10.0, 7)


@dataclass(frozen=True)
class TuneResult:
    """A tuned gain set and everything that produced and checked it.

    Attributes
    ----------
    gains : GainSet
        The design, with ``provenance`` filled (see :func:`write_gains`).
    spec : DesignSpec
    constraints : dict of ConstraintValue
        Every named constraint on the final gains.
    claims : tuple of Claim
        The rigorous re-check by :mod:`corridornav.analysis`.
    settling : dict
        ``{"tuned": [s per worst state], "warm_start": ..., "paper": ...}`` (s, sampled nonlinear loop).
    slices : list of SliceResult
        The convex slices (the trade-off map over ``(a1, a2)``).
    nlp : list of NLPResult
        Every Ipopt solve (bisection steps for the settling objective).
    timing : dict
        Seconds spent in ``cvxpy``, ``casadi`` (build + solves), ``recheck``, ``total``.
    source : str
        ``"casadi"`` or ``"cvxpy-slice"`` (when Ipopt failed and the convex optimum passed every check).
    """

    gains: GainSet
    spec: DesignSpec
    constraints: dict[str, ConstraintValue]
    claims: tuple[Claim, ...]
    settling: dict[str, Any]
    slices: list[SliceResult] = field(repr=False)
    nlp: list[NLPResult] = field(repr=False)
    timing: dict[str, float] = field(default_factory=dict)
    source: str = "casadi"
    objective: str = "settling"

    @property
    def active(self) -> tuple[str, ...]:
        """Names of the binding constraints."""
        return tuple(n for n, c in self.constraints.items() if c.active)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return to_jsonable({
            "gains": self.gains.to_dict(), "robot": self.spec.robot.name, "task": self.spec.task.to_dict(),
            "objective": self.objective, "source": self.source,
            "constraints": {n: c.to_dict() for n, c in self.constraints.items()}, "active": list(self.active),
            "claims": [c.to_dict() for c in self.claims], "settling": self.settling, "timing": self.timing,
            "nlp": [{"status": r.status, "seconds": r.seconds, "iterations": r.iterations} for r in self.nlp],
            "slices": [{"a1": s.a1, "a2": s.a2, "status": s.status, "k1": s.k1, "k2": s.k2, "decay": s.decay,
                        "binding": list(s.binding)} for s in self.slices],
        })


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("corridornav")
    except metadata.PackageNotFoundError:  # pragma: no cover
        return "unknown"


def _a_priori(spec: DesignSpec) -> None:
    """Closed-form conflicts that no gain can fix."""
    m = spec.margins
    bud = turn_budget(spec)
    if bud["turn_rate"] <= 0:
        raise DesignInfeasibleError(
            f"omega_max = {spec.omega_max:.4g} rad/s leaves no turn rate for the law after the avoidance allowance "
            f"({spec.omega_p_max:.4g} rad/s) and the margin ({m.turn_rate:.4g} rad/s).",
            ("turn_rate", "avoidance_allowance"),
            (f"lower the task's avoidance_allowance below {spec.omega_max - m.turn_rate:.4g} rad/s",
             f"raise omega_max above {spec.omega_p_max + m.turn_rate:.4g} rad/s"),
            {"omega_max": spec.omega_max, "omega_p_max": spec.omega_p_max, "turn_rate_margin": m.turn_rate})
    if bud["wheel_speed"] <= 0:
        raise DesignInfeasibleError(
            f"u_d = {spec.u_d:.4g} m/s plus the avoidance turn rate already uses the wheel-speed limit "
            f"{spec.wheel_speed_max:.4g} m/s (track {spec.track_width:.4g} m).",
            ("wheel_speed", "u_d"),
            (f"lower u_d below {spec.wheel_speed_max - m.wheel_speed - spec.omega_p_max * spec.track_width / 2:.4g} m/s",
             "lower the avoidance_allowance"),
            {"u_d": spec.u_d, "wheel_speed_max": spec.wheel_speed_max})
    if sonar_level(spec) <= 0:
        raise DesignInfeasibleError(
            f"the envelope's heading |phi| <= {math.degrees(spec.phi0):.3g} deg already spends the sonar validity angle "
            f"{math.degrees(spec.validity_angle):.3g} deg (margin {math.degrees(m.sonar_validity):.3g} deg): V(x0) >= phi0^2/2.",
            ("sonar_validity", "envelope"),
            (f"lower envelope_phi_deg below {math.degrees(spec.validity_angle - m.sonar_validity):.3g} deg",),
            {"phi0": spec.phi0, "validity_angle": spec.validity_angle})
    if spec.task.caution > 1 - m.forward_motion:
        raise DesignInfeasibleError(
            f"the task's caution ({spec.task.caution:.3g}: slow down by that fraction of u_d at the wall clearance) "
            f"leaves less forward speed than the forward-motion margin ({m.forward_motion:.3g} of u_d) requires.",
            ("caution", "forward_motion"),
            (f"lower caution below {1 - m.forward_motion:.3g}", "or lower the forward_motion margin"),
            {"caution": spec.task.caution, "forward_motion_margin": m.forward_motion})
    w_auth = spec.authority_rate
    if w_auth > 0 and w_auth >= bud["turn_rate"]:
        # k1 phi_v/(a1 + phi_v) < k1 <= the turn budget: no (k1, a1) can give the authority
        raise DesignInfeasibleError(
            f"the turn authority {w_auth:.4g} rad/s required at the sonar validity angle needs k1 > {w_auth:.4g} rad/s, "
            f"but omega_max = {spec.omega_max:.4g} rad/s leaves only {bud['turn_rate']:.4g} rad/s for k1 + u_d k2 after the "
            f"avoidance allowance ({spec.omega_p_max:.4g} rad/s) and the margin.",
            ("turn_authority", "turn_rate", "avoidance_allowance"),
            (f"lower the task's turn_authority below {bud['turn_rate']:.4g} rad/s",
             f"lower the avoidance_allowance by {w_auth - bud['turn_rate']:.3g} rad/s or more"),
            {"turn_authority": w_auth, "turn_budget": bud["turn_rate"]})
    if spec.phi0 > 0 and spec.x0 >= spec.clearance:
        raise DesignInfeasibleError(
            f"the envelope starts at the wall (x0 = {spec.x0:.3g} m = clearance) with a heading up to "
            f"{math.degrees(spec.phi0):.3g} deg: no certified level set through it stays off the wall.",
            ("wall_contact", "envelope"),
            ("lower envelope_x below the wall clearance", "or set envelope_phi_deg = 0"), {"x0": spec.x0, "phi0": spec.phi0})


def _diagnose_slices(spec: DesignSpec, slices: list[SliceResult]) -> DesignInfeasibleError:
    """Elastic diagnosis over the grid: the slice needing the least relaxation names the conflict."""
    scale = {e.name: e.scale(spec) for e in CATALOGUE if e.scale is not None}
    scored = []
    for s in slices:
        d = elastic_diagnosis(spec, s.a1, s.a2)
        if d.get("status") == "optimal":
            scored.append((sum(float(v) / scale[k] for k, v in d.items() if k in scale), d, (s.a1, s.a2)))
    best: dict[str, Any] | None = None
    best_slice = (math.nan, math.nan)
    bind: list[str] = []
    if scored:
        best_cost = min(c for c, _, _ in scored)
        # slices that need the same relaxation (to round-off: the slack often does not depend on a2) are one answer:
        # the conflict is the union of what binds in them, not whichever the solver's round-off picked
        ties = [(d, sl) for c, d, sl in scored if c <= best_cost * (1 + 1e-6) + 1e-12]
        best, best_slice = ties[0]
        for d, _sl in ties:
            bind += [k for k in d.get("binding", []) if k not in bind]
    slack = [k for k in (best or {}) if k in scale]
    bind = [k for k in bind if k not in slack]
    conflicts = tuple(slack + bind) or ("turn_rate", "sonar_validity", "sampled_data")
    relax = []
    for c in conflicts:  # how far each limit alone would have to move (elastic program with that slack only)
        d = elastic_diagnosis(spec, *best_slice, only=c) if best else {}
        hint = entry(c).relax  # every limit with a slack (all conflicts) has a relax hint
        if d.get("status") == "optimal" and hint is not None:
            relax.append(hint(spec, d.get(c, 0.0)))
    if not relax and best:
        # no single limit can absorb the conflict alone: relax the ones with a slack together
        together = [hint(spec, float(best[c])) for c in slack if (hint := entry(c).relax) is not None]
        if together:
            relax.append("together: " + "; ".join(together))
    # speed is what the user most often can give up: find the largest u_d that would work (bisection)
    ud_ok = _largest_feasible_ud(spec)
    if ud_ok is not None and ud_ok < spec.u_d:
        relax.insert(0, f"lower u_d below {ud_ok:.3g} m/s")
    parts = {e.name: e.why(spec) for e in CATALOGUE if e.why is not None}
    summary = (f"No (k1, k2) in any of the {len(slices)} convex slices over (a1, a2) meets the limits together: "
               + "; ".join(parts[c] for c in conflicts if c in parts) + ".")
    return DesignInfeasibleError(summary, conflicts, tuple(relax),
                                 {"elastic_slacks": best or {}, "slice": best_slice, "u_d_feasible_below": ud_ok})


def _largest_feasible_ud(spec: DesignSpec) -> float | None:
    from dataclasses import replace

    def feasible(ud: float) -> bool:
        sp = replace(spec, u_d=ud)
        if min(turn_budget(sp).values()) <= 0:
            return False
        cs = ConvexSlices(sp)
        return any(cs.solve(a1, a2).ok for a1 in A1_GRID[::2] for a2 in A2_GRID[::2])

    lo, hi = 0.0, spec.u_d
    if feasible(hi):
        return hi
    if not feasible(hi * 1e-3 + 1e-9) and not feasible(hi / 2):
        return None
    lo = hi / 2 if feasible(hi / 2) else hi * 1e-3
    for _ in range(8):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if feasible(mid) else (lo, mid)
    return lo


def _a1_grid(spec: DesignSpec) -> np.ndarray:
    """:data:`A1_GRID` plus, when both the turn authority and the heading noise-gain cap are set, the smallest
    ``a1`` they allow together (``k1 <= c a1`` and ``k1 phi_v/(a1 + phi_v) >= w`` need ``a1 >= w phi_v/(c phi_v - w)``)
    and values above it: the two requirements leave a narrow band of ``a1`` that the log grid can miss."""
    w, c, pv = spec.authority_rate, spec.task.noise_gain_heading, spec.authority_phi
    if w > 0 and c > 0 and c * pv > w:
        a_min = w * pv / (c * pv - w)
        return np.unique(np.concatenate([A1_GRID, a_min * np.array([1.001, 1.15, 1.4, 1.8])]))
    return A1_GRID


def _gainset(params: dict[str, float], spec: DesignSpec, name: str) -> GainSet:
    return GainSet(k1=params["k1"], k2=params["k2"], a1=params["a1"], a2=params["a2"], k=max(params.get("k", 0.0), 0.0),
                   u_d=params.get("u_d", spec.u_d), **dict[str, Any](spec.avoidance), name=name, robot=spec.robot.name,
                   description=f"tuned by corridornav for {spec.robot.name} in task {spec.task.name!r}")


def _settle_all(g: Any, spec: DesignSpec, horizon: float) -> list[float]:
    return [float(settling_time(g, z0, spec.dt, spec.band, horizon)) for z0 in spec.worst_states]


@dataclass(frozen=True)
class _Refuted:
    """The rigorous turn-rate sup of a tight design exceeds what its state grid promised (re-solve with a larger
    grid-gap margin)."""

    reason: str


@dataclass(frozen=True)
class _GainBatch:
    """A batch of law constants (each field an ndarray of shape (B,) or a float), for the sampled loop."""

    k1: Any
    k2: Any
    a1: Any
    a2: Any
    k: Any
    u_d: Any

    def scaled(self, f: tuple[float, float, float, float]) -> _GainBatch:
        """``(k1, k2, a1, a2)`` multiplied by ``f`` (the robustness scenario)."""
        return _GainBatch(self.k1 * f[0], self.k2 * f[1], self.a1 * f[2], self.a2 * f[3], self.k, self.u_d)


#: How often the tight design is re-solved with a 4x larger grid-gap margin after the rigorous re-check refutes it.
GRID_RETRIES = 3


def tune_gains(robot: RobotProfile, task: Task | None = None, objective: str = "settling", *, name: str | None = None,
               recheck: bool = True, seed: int = 0) -> TuneResult:
    """Design the law's constants for ``robot`` in ``task``.

    Parameters
    ----------
    robot : RobotProfile
    task : Task, optional
        Default: the paper's corridor (``load_task("paper-corridor")``).
    objective : {"settling", "ise", "decay"}
        What the CasADi design minimises (see :mod:`corridornav.design.tuning.shooting`).
    name : str, optional
        Name of the gain set (default ``"tuned-<robot>"``).
    recheck : bool
        Run the rigorous re-check with :mod:`corridornav.analysis` (default; only benchmarks switch it off).
    seed : int
        Seed of the sampled cross-checks of the re-check.

    Returns
    -------
    TuneResult

    Raises
    ------
    DesignInfeasibleError
        The robot's limits and the task conflict (the message names the constraints and what would relax them),
        or the re-check refuted the design.
    ValueError
        Bad input (unknown objective, inconsistent task).

    Examples
    --------
    The default task on the Pioneer 2-DX (about 20 s): every constraint and every re-checked claim holds. The
    default trades ideal-loop speed for deployed behaviour and settles slower than the paper's gains (64.8 s
    against 56.2 s; docs/tuning.md, "Limitations").

    >>> from corridornav.design import load_robot
    >>> r = tune_gains(load_robot("pioneer-2dx"))
    >>> r.gains.name, all(c.holds for c in r.constraints.values()), all(c.holds for c in r.claims)
    ('tuned-pioneer-2dx', True, True)
    """
    from ..task import load_task

    if objective not in OBJECTIVES:
        raise ValueError(f"tune_gains.objective: expected one of {', '.join(OBJECTIVES)}, got {objective!r}")
    task = load_task("paper-corridor") if task is None else task
    gap = GRID_GAP
    last = None
    for attempt in range(GRID_RETRIES + 1):
        out = _tune_once(robot, task, objective, name, recheck, seed, gap, attempt)
        if isinstance(out, TuneResult):
            return out
        last, gap = out.reason, gap * 4
    raise DesignInfeasibleError(
        f"turn_rate_bound = 'tight': the rigorous sup of |omega| exceeded the state grid's promise {GRID_RETRIES + 1} times "
        f"(grid-gap margin up to {gap / 4:.3g} rad/s): {last}", ("turn_rate",),
        ("use turn_rate_bound = 'eq8'", "raise the turn_rate margin"), {})


def _speed_spec(robot: RobotProfile, task: Task, spec: DesignSpec) -> tuple[DesignSpec, dict[str, Any]]:
    """With ``u_d = "max"``: the largest u_d for which some convex slice meets the linear limits (bisection), then
    2 % below it. Returns the spec to design and the note for the provenance."""
    if not task.maximise_speed:
        return spec, {}
    u_lim = _largest_feasible_ud(spec)
    if u_lim is None:
        low = resolve_spec(robot, task, u_d=0.05 * spec.u_d)
        _a_priori(low)
        raise _diagnose_slices(low, ConvexSlices(low).grid(A1_GRID, A2_GRID))
    u_use = u_lim if u_lim >= spec.u_d else 0.98 * u_lim
    return (resolve_spec(robot, task, u_d=u_use),
            {"maximised": True, "u_d_upper": spec.u_d, "u_d_largest_feasible": u_lim, "u_d_used": u_use})


def _warm_start(spec: DesignSpec, ok: list[SliceResult], objective: str) -> tuple[SliceResult, dict[str, float], float]:
    """The slice optimum that settles fastest in the sampled nonlinear loop (with the robustness scenario), or the
    best-decay one for ``objective = "decay"``. Returns the slice, its constants and its settling time (s)."""
    k_lo = spec.task.caution * spec.u_d / spec.x_op  # the smallest k the caution requirement allows (k slows settling)
    batch = _GainBatch(np.array([s.k1 for s in ok]), np.array([s.k2 for s in ok]), np.array([s.a1 for s in ok]),
                       np.array([s.a2 for s in ok]), np.full(len(ok), k_lo), spec.u_d)
    d = spec.task.robustness  # the same perturbed scenarios as the shooting problem
    mults = [(1.0, 1.0, 1.0, 1.0)] + ([(1 - d, 1 + d, 1 + d, 1 - d)] if d > 0 else [])
    ts = np.max([settling_time(batch.scaled(f), z0, spec.dt, spec.band, 3 * spec.task.horizon)
                 for z0 in spec.worst_states for f in mults], axis=0)
    i = max(range(len(ok)), key=lambda j: ok[j].decay) if objective == "decay" else int(np.argmin(ts))
    w = ok[i]
    warm = {"k1": w.k1, "k2": w.k2, "a1": w.a1, "a2": w.a2, "k": k_lo, "u_d": spec.u_d}
    return w, warm, float(ts[i]) if objective == "decay" else float(np.min(ts))


def _settling_search(prob: ShootingProblem, spec: DesignSpec, warm_settle: float) -> tuple[list[NLPResult], dict | None]:
    """Settling time by a descending search: the band is a bound on the shooting states from time T on, so each
    step only changes variable bounds. Start just below the warm start, shrink while feasible, then bisect once
    between the last feasible and the first infeasible T. Returns every solve and the best constants (or None)."""
    runs: list[NLPResult] = []
    best_params, best_x = None, None
    hi = min(warm_settle, spec.task.horizon - 5 * spec.dt)
    lo, T = 0.0, 0.95 * hi
    for _ in range(6):
        # the first T (just below the warm start) is expected feasible: give it a longer CPU budget
        r, x_new = prob.solve(best_x, settle_by=T, cpu_factor=1.0 if best_params is not None else 2.0)
        runs.append(r)
        if r.success:
            best_params, best_x, hi = r.params, x_new, T
            if lo > 0:
                break
            T = 0.9 * T
        else:
            if best_params is None or lo > 0:  # nothing feasible yet, or the one bisection step failed
                break
            lo, T = T, (T + hi) / 2
            if hi - lo <= 0.5:
                break
    return runs, best_params


def _choose(candidates: list[tuple[str, GainSet]], spec: DesignSpec, objective: str, grid_gap: float, attempt: int,
            runs: list[NLPResult]) -> tuple[str, GainSet, dict[str, ConstraintValue]] | _Refuted:
    """The passing candidate (the one that settles first for the settling objective), or a refutation of the tight
    grid's promise (re-solve with a larger gap). Raises when nothing passes for another reason."""
    failures: dict[str, list[str]] = {}
    passing = []
    for src, g in candidates:
        cons = evaluate_constraints(g, spec)
        bad = [n for n, c in cons.items() if not c.holds]
        if bad:
            failures[src] = bad
        else:
            passing.append((src, g, cons))
    tight = spec.task.turn_rate_bound == "tight"
    if tight and attempt < GRID_RETRIES and set(failures.get("casadi", ["x"])) <= {"turn_rate", "wheel_speed"}:
        # the rigorous sup refutes what the grid promised the CasADi design: re-solve with a larger grid gap
        # rather than fall back to the (slower) convex slice
        return _Refuted(f"the CasADi design fails {failures['casadi']} at grid-gap margin {grid_gap:.3g} rad/s")
    if passing:
        if objective == "settling" and len(passing) > 1:
            # Ipopt is local and the settling search may stop early: keep whichever passing design settles first
            return min(passing, key=lambda c: max(_settle_all(c[1], spec, 3 * spec.task.horizon)))
        return passing[0]
    bad_all = sorted({b for v in failures.values() for b in v})
    if tight and set(bad_all) <= {"turn_rate", "wheel_speed"}:
        return _Refuted(f"candidates {sorted(failures)} fail {bad_all} at grid-gap margin {grid_gap:.3g} rad/s")
    raise DesignInfeasibleError(
        "Neither the CasADi design (Ipopt: " + ", ".join(r.status for r in runs) + ") nor the best convex slice "
        "satisfies every constraint when re-checked.", tuple(bad_all),
        ("relax the margins of the failing constraints in the task",),
        {"failures": failures, "gains": {src: {k: float(getattr(g, k)) for k in ("k1", "k2", "a1", "a2", "k")}
                                         for src, g in candidates}})


def _settling_record(g: GainSet, spec: DesignSpec, warm_settle: float, seed: int) -> dict[str, Any]:
    """Settling times of the design (and under random +-1 % perturbations: the 2 % settling time is discontinuous
    where an overshoot touches the band), the warm start and the paper's gains (s)."""
    horizon = spec.task.horizon
    prng = np.random.default_rng(seed)
    f = 1 + prng.uniform(-0.01, 0.01, (4, 32))
    pert = _GainBatch(g.k1 * f[0], g.k2 * f[1], g.a1 * f[2], g.a2 * f[3], g.k + 0 * f[0], g.u_d)
    pert_ts = np.max([settling_time(pert, z0, spec.dt, spec.band, 3 * horizon) for z0 in spec.worst_states], axis=0)
    other = "state" if spec.task.settle_on == "x_tilde" else "x_tilde"
    return {"tuned": _settle_all(g, spec, 3 * horizon), "warm_start": warm_settle, "settle_on": spec.task.settle_on,
            f"tuned_settle_on_{other}": [float(settling_time(g, z0, spec.dt, spec.band_for(other), 3 * horizon))
                                         for z0 in spec.worst_states],
            "tuned_perturbed_1pct": {"max": float(np.max(pert_ts)), "median": float(np.median(pert_ts)), "samples": 32},
            "paper": _settle_all(load_gains("paper").replace(u_d=spec.u_d), spec, 300.0),
            "worst_states": [list(z) for z in spec.worst_states], "band": list(spec.band), "dt": spec.dt}


def _recheck(g: GainSet, spec: DesignSpec, seed: int) -> tuple[Claim, ...]:
    """The rigorous re-check with :mod:`corridornav.analysis`; raises if a required claim fails."""
    lim = spec.limits()
    claims = (check_omega_bound(g, lim), check_omega_bound_with_avoidance(g, lim), check_turn_rate_limit(g, lim),
              check_wheel_speed_bound(g, lim, with_avoidance=True), check_certified_region(g, lim, (spec.x0, spec.phi0), seed),
              check_linearisation(g, lim))
    # eq. (8) is not what a tight design promises (with avoidance it fails for the paper's gains too):
    # it stays in the record, the interval-rigorous turn_rate_limit decides instead
    failed = [c for c in claims if not c.holds and c.id not in _not_required(spec.task)]
    if failed:
        raise DesignInfeasibleError(
            "The tuned gains fail the rigorous re-check: " + "; ".join(f"{c.id}: {c.detail}" for c in failed),
            tuple(sorted({RECHECK_CLAIMS[c.id] for c in failed})), ("relax the corresponding margins",),
            {"claims": [c.to_dict() for c in failed]})
    return claims


def _tune_once(robot: RobotProfile, task: Task, objective: str, name: str | None, recheck: bool, seed: int,
               grid_gap: float, attempt: int) -> TuneResult | _Refuted:
    """One design with the tight bound's grid-gap margin ``grid_gap`` (see :func:`tune_gains`)."""
    t_all = time.perf_counter()
    spec, speed_note = _speed_spec(robot, task, resolve_spec(robot, task))
    _a_priori(spec)
    timing = {"cvxpy": 0.0, "casadi": 0.0, "recheck": 0.0, "simulation": 0.0}
    t0 = time.perf_counter()
    cs = ConvexSlices(spec, grid_gap=grid_gap)
    slices = cs.grid(_a1_grid(spec), A2_GRID)
    timing["cvxpy"] = time.perf_counter() - t0
    ok = [s for s in slices if s.ok]
    if not ok:
        raise _diagnose_slices(spec, slices)
    t0 = time.perf_counter()
    warm_slice, warm, warm_settle = _warm_start(spec, ok, objective)
    timing["simulation"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    # the settling search makes several short solves (an infeasible T is abandoned after 0.3 s of CPU);
    # the other objectives make one solve that may need a few hundred iterations
    budget: dict[str, Any] = {} if objective == "settling" else {"max_iter": 400, "max_cpu_time": 5.0}
    prob = ShootingProblem(spec, objective, warm=warm, grid_gap=grid_gap, **budget)
    runs, best_params = _settling_search(prob, spec, warm_settle) if objective == "settling" else ([], None)
    if best_params is None:
        res, _xs = prob.solve()
        runs.append(res)
        best_params = res.params if res.success else None
    timing["casadi"] = time.perf_counter() - t0
    gname = name or f"tuned-{robot.name}"
    candidates = ([("casadi", _gainset(best_params, spec, gname))] if best_params is not None else []) + \
        [("cvxpy-slice", _gainset(warm, spec, gname))]
    chosen = _choose(candidates, spec, objective, grid_gap, attempt, runs)
    if isinstance(chosen, _Refuted):
        return chosen
    src, g, _cons = chosen
    # written rounded to what the checks prove (re-verified here; the rigorous re-check below runs on it too)
    g, cons_r, digits = round_gains(g, lambda gg: evaluate_constraints(gg, spec))
    cons = dict(cons_r)
    t0 = time.perf_counter()
    settle = _settling_record(g, spec, warm_settle, seed)
    timing["simulation"] += time.perf_counter() - t0
    t0 = time.perf_counter()
    claims = _recheck(g, spec, seed) if recheck else ()
    timing["recheck"] = time.perf_counter() - t0
    timing["total"] = time.perf_counter() - t_all
    prov = _provenance(robot, task, objective, src, speed_note, cons, settle, spec, cs, slices, ok, warm_slice, runs,
                       prob, timing, grid_gap, attempt, digits, claims)
    return TuneResult(gains=g.replace(provenance=prov), spec=spec, constraints=cons, claims=claims, settling=settle,
                      slices=slices, nlp=runs, timing=timing, source=src, objective=objective)


def _provenance(robot: RobotProfile, task: Task, objective: str, src: str, speed_note: dict[str, Any],
                cons: dict[str, ConstraintValue], settle: dict[str, Any], spec: DesignSpec, cs: ConvexSlices,
                slices: list[SliceResult], ok: list[SliceResult], warm_slice: SliceResult, runs: list[NLPResult],
                prob: ShootingProblem, timing: dict[str, float], grid_gap: float, attempt: int, digits: int,
                claims: tuple[Claim, ...]) -> dict[str, Any]:
    """What produced and checked the design, for the gain set's ``[provenance]``."""
    return {
        "source": f"corridornav tune ({src})",
        "toolkit_version": _version(),
        "robot": robot.name,
        "task": task.to_dict(),
        "objective": objective,
        **({"speed": speed_note} if speed_note else {}),
        "active_constraints": [n for n, c in cons.items() if c.active],
        "constraints": {n: c.to_dict() for n, c in cons.items()},
        "settling_s": {"tuned_worst": max(settle["tuned"]), "paper_worst": max(settle["paper"]),
                       "tuned_perturbed_1pct_max": settle["tuned_perturbed_1pct"]["max"],
                       "band_x_m": spec.band[0], "band_phi_rad": spec.band[1]},
        "solvers": {
            "cvxpy": {"solver": cs.solver, "slices": len(slices), "optimal": len(ok), "seconds": round(timing["cvxpy"], 4),
                      "warm_start": {"a1": warm_slice.a1, "a2": warm_slice.a2, "status": warm_slice.status}},
            "casadi": {"solves": len(runs), "statuses": [r.status for r in runs], "seconds": round(timing["casadi"], 4),
                       "build_seconds": round(prob.build_seconds, 4), "iterations": [r.iterations for r in runs]},
        },
        "turn_rate_bound": task.turn_rate_bound,
        "rounded_significant_digits": digits,
        **({"grid_gap_rad_s": grid_gap, "grid_retries": attempt} if task.turn_rate_bound == "tight" else {}),
        "recheck": {c.id: {"holds": bool(c.holds), "method": c.method, "required": c.id not in _not_required(task),
                           "margin": (float(c.margin) if c.margin is not None and math.isfinite(c.margin) else str(c.margin))}
                    for c in claims},
    }


def _toml_safe(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _toml_safe(x) for k, x in v.items() if x is not None}
    if isinstance(v, (list, tuple)):
        return [_toml_safe(x) for x in v if x is not None]
    if isinstance(v, bool | int | str):
        return v
    if isinstance(v, float):
        return v if math.isfinite(v) else str(v)
    if hasattr(v, "item"):
        return _toml_safe(v.item())
    return str(v)


def write_gains(result: TuneResult | GainSet, path: str | os.PathLike[str]) -> str:
    """Write the gain set (with its provenance) as TOML that :func:`corridornav.analysis.load_gains` reads.

    Returns the text written (atomically).
    """
    g = result.gains if isinstance(result, TuneResult) else result
    g = g.replace(provenance=_toml_safe(dict(g.provenance)))
    text = ("# Written by corridornav tune. [provenance] records how these constants were designed and checked.\n"
            + gains_to_toml(g))
    atomic_write_text(path, text)
    return text


def load_gains_for(robot: RobotProfile | str, path: str | os.PathLike[str]) -> tuple[GainSet, str | None]:
    """Load a gain set and warn (``UserWarning``) when it was designed for another robot.

    Returns ``(gains, warning message or None)``.
    """
    g = load_gains(path)
    rname = robot if isinstance(robot, str) else robot.name
    msg = None
    if g.robot and g.robot != rname:
        msg = f"gain set {g.name!r} was designed for robot {g.robot!r}, not for {rname!r}: re-check or re-tune it"
        warnings.warn(msg, UserWarning, stacklevel=2)
    return g, msg
