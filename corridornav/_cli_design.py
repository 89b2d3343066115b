"""``corridornav design``: robot -> tuned, verified gain set and a report (the main job)."""

from __future__ import annotations

import argparse
import shlex
import sys
from typing import Any

from ._cli_common import EXIT_FAIL, EXIT_OK, count, probability

#: = ``corridornav.verification.design_job.DEFAULT_CAMPAIGN`` (tests/test_imports.py checks); importing that module
#: here would load the tuners (cvxpy, CasADi) for ``corridornav --help``.
DEFAULT_CAMPAIGN = 300
#: = ``corridornav.verification.design_job.MAX_CAMPAIGN``.
MAX_CAMPAIGN = 5000


def check_campaign_size(n: int, robot: Any) -> None:
    """``--campaign``: refuse before any work a campaign whose recordings would not fit in memory."""
    from corridornav.sim import load_scenario
    from corridornav.sim.runner import check_memory

    if n:
        check_memory(n, load_scenario("paper-corridor").duration, robot, "design --campaign")


def _cmd_design(args: argparse.Namespace) -> int:
    from corridornav.design import DesignInfeasibleError, load_robot, load_task
    from corridornav.verification.design_job import check_output_dir, run_design

    robot = load_robot(args.robot)
    task = load_task(args.task)
    check_output_dir(args.out, force=args.force)
    check_campaign_size(args.campaign, robot)
    cmd = " ".join(shlex.quote(a) for a in ["corridornav", *sys.argv[1:]]) if sys.argv[1:2] == ["design"] else None
    try:
        outcome = run_design(robot, task, args.out, campaign=args.campaign, seed=args.seed, objective=args.objective,
                             command=cmd, progress=not args.quiet, safety_target=args.safety_target,
                             force=args.force, workers=args.workers)
    except DesignInfeasibleError as exc:
        sys.stderr.write(f"corridornav design: infeasible: {exc}\nnothing was written to {args.out}\n")
        return EXIT_FAIL
    print_verdict(outcome, robot.name, task.name)
    print(f"\nwrote {len(outcome.files)} files to {args.out}: gains.toml, report.html, report.md, report.json, runs/")
    print(f"total {sum(outcome.timing.values()):.1f} s ({', '.join(f'{k} {v:.1f} s' for k, v in outcome.timing.items())})")
    v = outcome.verdict
    print(f"\n{v.headline}")
    return EXIT_OK if outcome.all_hold else EXIT_FAIL


def print_verdict(outcome: Any, robot: str, task: str, out: Any = None) -> None:
    """The terminal's "Verdict at a glance": deployed safety first, then the analytic claims, then settling."""
    from ._cli_common import print_claims

    out = out or sys.stdout
    g = outcome.tune.gains
    out.write(f"corridornav design: robot {robot!r}, task {task!r} -> gains {g.name!r} "
              f"(k1 = {g.k1:.4g}, k2 = {g.k2:.4g}, a1 = {g.a1:.4g}, a2 = {g.a2:.4g}, k = {g.k:.4g}, u_d = {g.u_d:.4g})\n\n")
    v = outcome.verdict
    out.write(f"Verdict at a glance: {v.verdict.upper()}\n")
    w = max(len(k) for k, _ in v.numbers)
    for k, x in v.numbers:
        out.write(f"  {k:<{w}}  {x}\n")
    for step in v.next_steps:
        out.write(f"  next: {step}\n")
    safety = [c for c in outcome.report.claims if c.id == "deployed_safety"]
    camp = outcome.report.campaign
    if camp is not None:
        out.write("\ncampaign per map (designed gains):\n")
        out.write(f"  {'map':<22} {'runs':>5} {'goal %':>7} {'coll. no fault':>15} {'coll. fault':>12} {'median clear. m':>16}\n")
        for f in camp.per_map.values():
            out.write(f"  {f.map:<22} {f.runs:>5} {100 * f.success_rate:>7.1f} {f.collisions_no_fault:>15} "
                      f"{f.collisions_fault:>12} {f.median_min_clearance:>16.3f}\n")
    _print_selection(outcome, out)
    out.write("\n")
    print_claims(safety + [c for c in outcome.report.claims if c.id != "deployed_safety"], out=out)


def _print_selection(outcome: Any, out: Any) -> None:
    """Which candidates the tuner proposed, and what the campaign made of them."""
    sel = outcome.selection
    if not outcome.candidates:
        return
    verdicts = {}
    if isinstance(sel, dict):
        verdicts = {v["name"]: v for v in sel.get("diagnosis", {}).get("candidates", [])} if isinstance(
            sel.get("diagnosis"), dict) else {v["name"]: v for v in sel.get("candidates", [])}
    elif sel is not None:
        verdicts = {v.name: v.to_dict() for v in sel.verdicts}
    out.write("\ncandidates (fastest-settling first; each runs the campaign on the same draws as the paper's gains, "
              "stopped once it cannot qualify; the first that qualifies is verified):\n")
    for c in outcome.candidates:
        v = verdicts.get(c.name)
        if v is None:
            tail = "  (not reached: a faster candidate qualified)" if sel is not None else ""
        elif not v["runs"]:
            tail = f"  - {'; '.join(v['reasons'])}"
        else:
            tail = (f"  bound {100 * v['collision_bound_95']:.3g} %, success {100 * v['success_rate']:.1f} %"
                    + ("" if v["qualifies"] else f"  - {'; '.join(v['reasons'])}"))
        mark = "*" if c.gains is outcome.tune.gains or c.gains == outcome.tune.gains else " "
        out.write(f"  {mark} {c.name:<28} settles in {c.settling:6.1f} s{tail}\n")
        if v is not None and v.get("failures"):
            from corridornav.verification.selection import where_failed

            out.write(f"      failed at: {where_failed(v['failures'], most=3)}\n")
    if isinstance(sel, dict) and not sel.get("qualified", True):
        out.write("  no candidate qualifies: the one with the lowest collision bound is reported (deployed_safety fails)\n")


def register(sub: Any) -> None:
    """Add the ``design`` subcommand."""
    d = sub.add_parser("design", help="the main job: tune gains for a robot, verify every claim, simulate, write a report")
    d.add_argument("--robot", default="pioneer-2dx", help="built-in robot name or TOML path (default: pioneer-2dx)")
    d.add_argument("--task", default="paper-corridor", help="built-in task name or TOML path (default: paper-corridor)")
    d.add_argument("--out", default="corridornav-design", help="output directory (default: ./corridornav-design); "
                   "refused if it exists and was not written by corridornav, or if its files were edited since")
    d.add_argument("--force", action="store_true", help="write into --out even if corridornav did not write it or its "
                   "files were edited (files corridornav did not write are kept)")
    d.add_argument("--campaign", type=count("design --campaign", 0, MAX_CAMPAIGN), default=DEFAULT_CAMPAIGN,
                   help=f"runs of the simulation campaign behind the deployed_safety claim (default {DEFAULT_CAMPAIGN}; "
                        "0: none, the claim is then undecided and the exit status 1)")
    d.add_argument("--safety-target", type=probability("design --safety-target"), default=None, metavar="P",
                   help="largest per-run collision probability deployed_safety accepts (default: the task's, 0.01)")
    d.add_argument("--seed", type=count("design --seed"), default=0, help="seed of the campaign and of the cross-checks")
    d.add_argument("--objective", choices=("settling", "ise", "decay"), default="settling", help="what the tuner minimises")
    d.add_argument("--workers", type=count("design --workers", 1), default=None, metavar="N",
                   help="worker processes for the campaigns (default: the CPUs, at most 4, for 100 runs or more; "
                        "the records are the same with any number)")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.set_defaults(func=_cmd_design)
