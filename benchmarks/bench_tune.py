"""The tuner against scipy COBYLA and a random search on the full design problem, judged by the same campaign.

Run: ``python benchmarks/bench_tune.py [--runs 300] [--budget 120] [--seconds S] [--seed 0] [--maps a,b,...]``

The full problem (pioneer-2dx, the paper's corridor, ``corner_bound = true``, ``turn_rate_bound = "tight"``):
variables ``k1, k2, a1, a2, k`` of the law and the avoidance's ``k_psi`` (with ``gamma = k_psi/10``, the paper's
shape) and ``d_max``; every named constraint of ``design/tuning/constraints.py`` (with ``corner`` and ``swerve``,
the turn rate by the interval-rigorous tight sup of the law plus the avoidance's rigorous max); objective the
settling time from the envelope's worst state (sampled nonlinear loop). Then every method's design is verified
(every analytic claim, :func:`corridornav.verification.verify.verify`) and runs the same campaign
(:func:`corridornav.verification.campaign.campaign_spec_for` of the task through
``verification/selection.py: SpecCampaign``, one seed: common random numbers, the deployed stack) and, for the
tuner, ``select_design`` picks among its candidates exactly as ``corridornav design`` does.

- ``tuner``: ``corridornav design``'s candidates (``verification/design_job.py: design_candidates``: convex slices +
  CasADi at the smallest caution, ``k`` raised for the others, the line search toward the trajectory sonar bound,
  the corner bound at the campaign maps' narrowest corner, the paper's avoidance constants or the budget filled)
  then ``select_design`` (campaigns stopped once a candidate cannot qualify, verification once one qualifies);
- ``COBYLA``: scipy.optimize.minimize(method="COBYLA") on the settling time with every constraint's margin as an
  inequality, ``--budget`` evaluations per start, first from the paper's gains, then restarted from seeded
  log-uniform points of the box until it has had the tuner's design time (wall clock, measured in the same run;
  ``--seconds`` to set it); the best feasible result;
- ``random``: log-uniform samples of the box (seeded ``numpy.random.Generator``) for the same time, the feasible
  one that settles fastest.

The peers get the same wall time as the tuner, so "in less time" is the time to a design that holds every
constraint: a peer that finds none in that time has not matched the tuner.

Prints, per method: settling time (and the paper's over it), whether every constraint and every required analytic
claim holds, campaign failures / runs, the one-sided 95 % Clopper-Pearson bound, success against the paper's on
the same draws, and the seconds taken (design, campaign), with the tuner's design time over each peer's.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace

import numpy as np
from corridornav.analysis import load_gains
from corridornav.analysis.bounds import avoidance_sup
from corridornav.design import load_robot
from corridornav.design.errors import DesignInfeasibleError
from corridornav.design.task import load_task
from corridornav.design.tuning.constraints import evaluate_constraints, resolve_spec, settling_time
from corridornav.verification.campaign import campaign_spec_for
from corridornav.verification.design_job import design_candidates, reported_candidate
from corridornav.verification.selection import SpecCampaign, select_design
from corridornav.verification.verify import verify

NAMES = ("k1", "k2", "a1", "a2", "k", "k_psi", "d_max")
LO = np.array([0.01, 0.01, 0.01, 0.01, 0.0, 0.2, 0.5])
HI = np.array([2.0, 50.0, 10.0, 100.0, 0.3, 2.0, 2.0])


class FullProblem:
    """The full design problem on a vector ``v`` of :data:`NAMES` (see the module docstring)."""

    def __init__(self, robot, task):
        self.spec = resolve_spec(robot, task)
        self.paper = load_gains("paper")
        self.evaluations = 0

    def gains(self, v):
        v = np.clip(np.asarray(v, float), LO, HI)
        d = dict(zip(NAMES, v.tolist(), strict=True))
        return self.paper.replace(k1=d["k1"], k2=d["k2"], a1=d["a1"], a2=d["a2"], k=d["k"], k_psi=d["k_psi"],
                                  gamma=d["k_psi"] / 10, d_max=d["d_max"], name="peer")

    def constraints(self, g):
        self.evaluations += 1
        return evaluate_constraints(g, replace(self.spec, omega_p_max=avoidance_sup(g).upper))

    def settling(self, g):
        sp = self.spec
        return float(max(settling_time(g, z0, sp.dt, sp.band, 3 * sp.task.horizon) for z0 in sp.worst_states))


def _feasible(prob, g):
    return all(c.holds for c in prob.constraints(g).values())


def cobyla(prob, budget, seconds, seed):
    """Multi-start COBYLA for ``seconds`` of wall time (the tuner's design time, measured in the same run).

    The first start is the paper's gains; each later one a log-uniform point of the box (seeded). Each run gets
    ``budget`` evaluations. Returns the best feasible result (gains, settling, True, seconds when it was found,
    starts) or the last result when none was feasible (``False``).
    """
    from scipy.optimize import minimize

    rng = np.random.default_rng(seed)
    start = np.array([prob.paper.k1, prob.paper.k2, prob.paper.a1, prob.paper.a2, prob.paper.k, prob.paper.k_psi, 1.0])
    cache = {}

    def margins(v):
        key = tuple(np.round(v, 12))
        if key not in cache:
            g = prob.gains(v)
            cons = prob.constraints(g)
            cache[key] = np.array([(c.margin - c.required) / max(abs(c.limit), 1e-3) for c in cons.values()])
        return cache[key]

    def obj(v):
        t = prob.settling(prob.gains(v))
        return t if math.isfinite(t) else 1e3

    t0, starts = time.perf_counter(), 0
    best = (None, math.inf, False, math.nan)
    last = None
    while starts == 0 or time.perf_counter() - t0 < seconds:
        r = minimize(obj, start, method="COBYLA",
                     constraints=[{"type": "ineq", "fun": margins},
                                  {"type": "ineq", "fun": lambda v: np.concatenate([v - LO, HI - v])}],
                     options={"maxiter": budget, "rhobeg": 0.05})
        starts += 1
        g = prob.gains(r.x)
        ts, ok = prob.settling(g), bool(np.all(margins(r.x) >= -1e-9))
        last = (g, ts, False, time.perf_counter() - t0)
        if ok and ts < best[1]:
            best = (g, ts, True, time.perf_counter() - t0)
        start = np.exp(rng.uniform(np.log(np.maximum(LO, 1e-3)), np.log(HI)))
    return (*(best if best[2] else last), starts)


def random_search(prob, seconds, seed):
    """Log-uniform samples of the box for ``seconds`` of wall time; the feasible one that settles fastest.

    Returns (gains or None, settling, feasible, seconds when the best was found, samples).
    """
    rng = np.random.default_rng(seed)
    lo, hi = np.maximum(LO, 1e-3), HI
    best, best_t, t_best, n = None, math.inf, math.nan, 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        n += 1
        v = np.exp(rng.uniform(np.log(lo), np.log(hi)))
        g = prob.gains(v)
        t = prob.settling(g)
        if t >= best_t:
            continue  # cannot improve: skip the (costlier) constraint evaluation
        if _feasible(prob, g):
            best, best_t, t_best = g, t, time.perf_counter() - t0
    return best, best_t, best is not None, t_best, n


def analytic_failures(g, robot, task):
    """The required analytic claims ``g`` fails (what ``corridornav design`` checks before a campaign)."""
    x0, phi0 = task.envelope(robot)
    rep = verify(g, robot, corridor_width=task.corridor_width, envelope=(x0, phi0))
    return [c.id for c in rep.claims if c.required and not c.holds]


def campaign_row(name, g, settle, feasible, secs, ev, seed, paper, robot, task):
    """One method's line; returns its design seconds and settling time."""
    bad = analytic_failures(g, robot, task)
    t0 = time.perf_counter()
    o = ev(g, seed)
    tc = time.perf_counter() - t0
    ok = o.upper_bound() <= task.safety_target and o.success_rate >= paper["success"] and feasible and not bad
    print(f"{name:8s} settling {settle:6.1f} s (paper/this {paper['settling'] / settle:4.2f}x)  constraints "
          f"{'hold' if feasible else 'FAIL'}  analytic claims {'hold' if not bad else 'FAIL ' + ','.join(bad)}  "
          f"failures {o.n_collisions:3d}/{o.n_runs}  bound {100 * o.upper_bound():5.2f} %  success "
          f"{100 * o.success_rate:5.1f} % (paper {100 * paper['success']:.1f} %)  qualifies {ok}  design {secs:6.1f} s  "
          f"campaign {tc:5.1f} s", flush=True)
    return secs, settle


def _tuner(robot, task, paper_gains, ev, seed):
    t0 = time.perf_counter()
    cands = design_candidates(robot, task, seed=seed)
    t_tune = time.perf_counter() - t0

    seen = {}

    def screen(g):  # verified once per candidate (select_design and the fallback below both ask)
        if id(g) not in seen:
            seen[id(g)] = tuple(analytic_failures(g, robot, task))
        return seen[id(g)]

    try:
        sel = select_design(cands, paper_gains, ev, seed=seed, target=task.safety_target, screen=screen)
        print(f"tuner: select_design chose {sel.chosen.name} after {len(sel.verdicts)} candidate(s)")
        chosen = next(c for c in cands if c.name == sel.chosen.name)
    except Exception as exc:  # the diagnosis is the result
        print(f"tuner: no candidate qualifies: {exc}")
        # as corridornav design: the verified candidate with the lowest bound of its campaign as run, else the fastest
        chosen = reported_candidate(cands, exc, screen) if isinstance(exc, DesignInfeasibleError) else cands[0]
    print(f"tuner: tune_candidates {t_tune:.1f} s, then verification and campaigns of the candidates "
          f"{time.perf_counter() - t0 - t_tune:.1f} s")
    return chosen, t_tune  # the design time, like the peers' (their verification and campaign are timed apart)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=300)
    ap.add_argument("--budget", type=int, default=120, help="COBYLA evaluations per start")
    ap.add_argument("--seconds", type=float, default=None,
                    help="wall time of each peer (default: the tuner's design time in this run)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--maps", default=None, help="comma-separated campaign maps (default: the task's campaign maps)")
    args = ap.parse_args()
    robot = load_robot("pioneer-2dx")
    task = load_task("paper-corridor").replace(turn_authority=0.0, corner_bound=True, turn_rate_bound="tight")
    kw = {} if args.maps is None else {"maps": tuple(args.maps.split(","))}
    ev = SpecCampaign(robot, campaign_spec_for(task, robot, runs=args.runs, seed=args.seed, **kw))
    paper_gains = load_gains("paper")
    ref = ev(paper_gains, args.seed)
    prob = FullProblem(robot, task)
    paper = {"settling": prob.settling(paper_gains), "success": ref.success_rate}
    print(f"paper    settling {paper['settling']:6.1f} s  failures {ref.n_collisions:3d}/{ref.n_runs}  bound "
          f"{100 * ref.upper_bound():5.2f} %  success {100 * ref.success_rate:5.1f} %", flush=True)

    chosen, t_design = _tuner(robot, task, paper_gains, ev, args.seed)
    rows = {"tuner": campaign_row("tuner", chosen.gains, chosen.settling, chosen.holds, t_design, ev, args.seed, paper,
                                  robot, task)}
    # the peers get the tuner's design time (wall clock, this run): time to a design, not evaluations, is compared
    seconds = max(t_design, 1.0) if args.seconds is None else args.seconds
    print(f"peers: {seconds:.1f} s of wall time each (the tuner's design time)", flush=True)
    g, ts, feas, t_found, starts = cobyla(prob, args.budget, seconds, args.seed)
    print(f"COBYLA   {starts} start(s), {prob.evaluations} constraint evaluations; "
          + (f"best feasible design found after {t_found:.1f} s" if feas else "no feasible design"), flush=True)
    rows["COBYLA"] = campaign_row("COBYLA", g, ts, feas, t_found if feas else math.inf, ev, args.seed, paper, robot,
                                  task)

    prob = FullProblem(robot, task)
    g, ts, feas, t_found, n = random_search(prob, seconds, args.seed)
    if g is None:
        print(f"random   no feasible sample in {n} samples ({seconds:.1f} s)")
        rows["random"] = (math.inf, math.inf)
    else:
        print(f"random   {n} samples; best feasible found after {t_found:.1f} s")
        rows["random"] = campaign_row("random", g, ts, feas, t_found, ev, args.seed, paper, robot, task)
    for name, (secs, settle) in rows.items():
        if name == "tuner":
            continue
        if not math.isfinite(secs):
            print(f"tuner against {name}: {name} found no design that holds every constraint in the tuner's "
                  f"{seconds:.1f} s; the tuner's design ({rows['tuner'][1]:.1f} s settling) took {rows['tuner'][0]:.1f} s")
        else:
            print(f"tuner against {name}: settling {settle / rows['tuner'][1]:.2f}x faster, time to a design "
                  f"{rows['tuner'][0] / secs:.2f}x of its")


if __name__ == "__main__":
    main()
