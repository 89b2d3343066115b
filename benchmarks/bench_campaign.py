"""The campaign behind ``deployed_safety``: per-map figures for the paper's gains and the design's, same draws.

    python benchmarks/bench_campaign.py [--runs 300] [--seed 0] [--gains tuned.toml] [--quick]

``--gains`` is a gain-set TOML (``corridornav tune --robot pioneer-2dx --out /tmp/tuned.toml`` gives
today's design); without it the design is tuned here with :func:`corridornav.design.tune_gains` on the
``paper-corridor`` task. Both gain sets run the same :class:`CampaignSpec` (common random numbers) in
shared batches. Printed per map and in total: success (goal reached), collisions among robots without
an injected fault, collisions with a fault, faults that overlapped a hazard pass, median minimum
clearance (footprint), and the one-sided 95 % Clopper-Pearson bound of the ``deployed_safety`` claim;
then the same campaign with the legacy sonar model (``SonarOptions(model="legacy")``), with the legacy
avoidance selection (``AvoidanceSettings(policy="legacy")``), and with both; wall and CPU time and
robot-steps/s of each.
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

from corridornav.design import Controller, load_robot, load_task, tune_gains
from corridornav.design.stack.avoidance import AvoidanceSettings
from corridornav.sim import SimOptions
from corridornav.sim.sonar import SonarOptions
from corridornav.verification.campaign import CampaignResult, campaign_spec_for, run_campaigns
from corridornav.verification.safety import deployed_safety_claim

from corridornav import load_gains


def _table(results: list[CampaignResult]) -> None:
    head = f"  {'map':<22} {'gains':<20} {'runs':>5} {'success %':>9} {'coll. no fault':>14} {'coll. fault':>11} " \
           f"{'fault@hazard':>12} {'median clear. m':>15}"
    print(head)
    for m in results[0].spec.maps:
        for r in results:
            f = r.per_map[m]
            print(f"  {m:<22} {r.gains.name:<20} {f.runs:>5} {100 * f.success_rate:>9.1f} {f.collisions_no_fault:>14} "
                  f"{f.collisions_fault:>11} {f'{f.fault_overlaps}/{f.faulted}':>12} {f.median_min_clearance:>15.3f}")
    for r in results:
        over = sum(x.fault_overlapped for x in r.runs)
        faulted = sum(x.fault is not None for x in r.runs)
        print(f"  {'ALL':<22} {r.gains.name:<20} {r.n_runs:>5} {100 * r.success_rate:>9.1f} {r.collisions_no_fault:>14} "
              f"{r.collisions_fault:>11} {f'{over}/{faulted}':>12} {r.median_min_clearance:>15.3f}")
    for r in results:
        c = deployed_safety_claim(r, 0.01)
        print(f"  deployed_safety {r.gains.name}: N = {r.n_runs}, c = {r.n_failures}, 95 % upper bound "
              f"{r.upper_bound():.4g} -> {'holds' if c.holds else 'FAILS'} at 0.01")


def _legacy_sonar() -> SimOptions:
    """SimOptions with the legacy sonar model (the model before issue 10: no edge echoes, the axis' incidence)."""
    return SimOptions(sonar=SonarOptions(model="legacy"))


def _legacy_avoidance(gains: Any, robot: Any, scenario: Any) -> Controller:
    """The deployed stack with the first build's avoidance selection (``AvoidanceSettings(policy="legacy")``)."""
    return Controller(gains, robot, mode=scenario.mode, d_wall=scenario.d_wall if scenario.mode != "corridor" else None,
                      branch=scenario.branch, avoidance=AvoidanceSettings(policy="legacy"))


def _run(label: str, gains: list[Any], robot: Any, spec: Any, **kw: Any) -> list[CampaignResult]:
    t0, c0 = time.perf_counter(), time.process_time()
    res = run_campaigns(gains, robot, spec, **kw)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = sum(int(b.length[rows].sum()) for _, b, rows, _ in res[0].traces) * len(gains)
    print(f"\n{label}: {spec.runs} runs x {len(gains)} gain sets, wall {wall:.1f} s, CPU {cpu:.1f} s, "
          f"{steps / wall:,.0f} robot-steps/s (wall)")
    _table(res)
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gains", default=None, help="the design's gain set (TOML); default: tuned here")
    ap.add_argument("--quick", action="store_true", help="60 runs, for a smoke test")
    ap.add_argument("--current-only", action="store_true", help="only the current sonar model and avoidance")
    args = ap.parse_args()
    runs = 60 if args.quick else args.runs
    robot, task = load_robot("pioneer-2dx"), load_task("paper-corridor")
    tuned = load_gains(args.gains) if args.gains else tune_gains(robot, task).gains
    spec = campaign_spec_for(task, robot, runs=runs, seed=args.seed)
    layouts = "a fresh layout per run" if spec.variants is None else f"{spec.variants} layouts per map"
    print(f"campaign: {runs} runs over {', '.join(spec.maps)}; seed {spec.seed}; envelope |x_tilde| <= "
          f"{spec.envelope[0]:.3g} m, |phi| <= {math.degrees(spec.envelope[1]):.3g} deg (diamond); {layouts} "
          f"on maps with obstacles; {100 * spec.fault_share:g} % faulted, {100 * spec.hazard_timed_share:g} % of those "
          "hazard-timed")
    print(f"gains: paper; {tuned.name} (k1 = {tuned.k1:.4g}, k2 = {tuned.k2:.4g}, a1 = {tuned.a1:.4g}, "
          f"a2 = {tuned.a2:.4g}, k = {tuned.k:.4g})")
    pair = [load_gains("paper"), tuned]
    _run("current sonar model, current avoidance", pair, robot, spec)
    if args.current_only:
        return
    _run("legacy sonar model, current avoidance", pair, robot, spec, options=_legacy_sonar())
    _run("current sonar model, legacy avoidance", pair, robot, spec, controller=_legacy_avoidance)
    _run("legacy sonar model, legacy avoidance", pair, robot, spec, options=_legacy_sonar(), controller=_legacy_avoidance)

if __name__ == "__main__":
    main()
