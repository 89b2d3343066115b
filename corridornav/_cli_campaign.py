"""``corridornav campaign``: a simulation campaign for one gain set and its ``deployed_safety`` claim.

Runs in this process by default, or over a Dask cluster with ``--scheduler tcp://HOST:PORT`` (the extra
``corridornav[distributed]``); see docs/campaign.md. Exit status: 0 the claim holds, 1 it does not, 2 bad input,
130 interrupted (the partial result is still printed and written, marked partial).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ._cli_common import EXIT_FAIL, EXIT_OK, count, positive, probability, scheduler_address

__all__ = ["EXIT_INTERRUPTED", "MAX_RUNS", "register"]

#: Exit status of a campaign stopped by Ctrl-C (128 + SIGINT, as a shell reports it).
EXIT_INTERRUPTED = 130
#: Largest ``--runs``: the records stay in memory (about 1 kB a run), the traces do not.
MAX_RUNS = 1_000_000
#: Failed runs whose full traces ``--out`` writes (simulated again in this process, bit-identical).
FAILURE_TRACES = 5


def _maps(text: str) -> tuple[str, ...]:
    """``--maps m1,m2``: names or TOML paths, each loaded now so that an unknown one is refused before any work."""
    from corridornav.analysis._io import ConfigError
    from corridornav.sim import builtin_scenarios, load_scenario

    names = tuple(m.strip() for m in text.split(","))
    if not names or not all(names):
        raise argparse.ArgumentTypeError(f"--maps: expected comma-separated scenario names, got {text!r}")
    for m in names:
        try:
            load_scenario(m)
        except (ConfigError, OSError):
            raise argparse.ArgumentTypeError(f"--maps: unknown map {m!r}; expected built-in scenarios "
                                             f"({', '.join(builtin_scenarios())}) or TOML paths") from None
    return names


def _progress(stream: Any) -> Callable[[str], None]:
    """Progress on ``stream``: one rewritten line on a terminal, a line per chunk otherwise."""
    t0 = time.perf_counter()
    tty = hasattr(stream, "isatty") and stream.isatty()

    def show(text: str) -> None:
        line = f"campaign: {text}, {time.perf_counter() - t0:.1f} s"
        stream.write(f"\r\033[K{line}" if tty else f"{line}\n")
        stream.flush()

    return show


def _executor(args: argparse.Namespace) -> Any:
    if args.scheduler is None:
        from corridornav.verification.executor import InProcessExecutor

        return InProcessExecutor(args.threads)
    from corridornav.verification.executor import DaskExecutor

    return DaskExecutor(args.scheduler, timeout=args.connect_timeout, where="campaign --scheduler")


def _print_figures(res: Any, claim: Any, out: Any) -> None:
    out.write(f"  {'map':<22} {'runs':>6} {'goal %':>7} {'coll. no fault':>15} {'coll. fault':>12} "
              f"{'median clear. m':>16}\n")
    for f in res.per_map.values():
        goal = f"{100 * f.success_rate:7.1f}" if f.runs else f"{'-':>7}"
        out.write(f"  {f.map:<22} {f.runs:>6} {goal} {f.collisions_no_fault:>15} {f.collisions_fault:>12} "
                  f"{f.median_min_clearance:>16.3f}\n")
    ev = claim.evidence
    verdict = "holds" if claim.holds else "FAILS"
    out.write(f"\ndeployed_safety: N = {ev['runs']}, c = {ev['failures']} failures ({ev['collisions']} collisions), "
              f"{100 * ev['confidence']:g} % upper bound {ev['upper_bound']:.4g} (one-sided Clopper-Pearson), "
              f"target {ev['target']:g}: {verdict} (method {claim.method})\n  {claim.detail}\n")


def _write(out_dir: str, force: bool, res: Any, claim: Any, summary: dict[str, Any]) -> list[Path]:
    """``claim.json``, ``failures.json`` and the first failed runs' traces, written atomically under the manifest."""
    from corridornav.analysis.jsonio import write_json
    from corridornav.verification.outdir import claim_output_dir

    with claim_output_dir(out_dir, "campaign --out", force=force) as od:
        files = [write_json(od.path / "claim.json", summary),
                 write_json(od.path / "failures.json", [r.to_dict() for r in res.failures])]
        for r in res.failures[:FAILURE_TRACES]:
            stem = od.path / "failures" / f"run-{r.index:06d}"
            stem.parent.mkdir(exist_ok=True)
            res.trace(r.index).save(stem)
            files += [stem.with_suffix(".npz"), stem.with_suffix(".json")]
        od.commit(files)
    return files


def _cmd_campaign(args: argparse.Namespace) -> int:
    from corridornav.analysis import load_gains
    from corridornav.analysis.jsonio import dumps_json
    from corridornav.analysis.ranges import check_gain_ranges
    from corridornav.design import load_robot, load_task
    from corridornav.sim import load_scenario
    from corridornav.sim.runner import check_memory
    from corridornav.verification.campaign import DEFAULT_CHUNK, CampaignInterrupted, campaign_spec_for, run_campaigns
    from corridornav.verification.outdir import check_output_dir_path
    from corridornav.verification.safety import deployed_safety_claim

    if args.out is not None:
        check_output_dir_path(args.out, "campaign --out", force=args.force)
    robot, gains, task = load_robot(args.robot), load_gains(args.gains), load_task(args.task)
    check_gain_ranges(gains)
    maps: dict[str, Any] = {"maps": args.maps} if args.maps else {}
    if args.variants is not None:
        maps["variants"] = args.variants
    spec = campaign_spec_for(task, robot, runs=args.runs, seed=args.seed, duration=args.duration, **maps)
    chunk = args.chunk or DEFAULT_CHUNK
    longest = spec.duration or max(load_scenario(m).duration for m in spec.maps)
    in_process = args.scheduler is None
    executor = _executor(args)
    # in-process, each thread holds one chunk's recordings at a time
    check_memory(chunk * (executor.threads if in_process else 1), longest, robot, "campaign --chunk")
    target = args.safety_target if args.safety_target is not None else task.safety_target
    where = (f"in-process ({executor.threads} thread{'s' if executor.threads > 1 else ''})" if in_process
             else f"Dask scheduler {executor.address} ({executor.workers()} workers)")
    sys.stderr.write(f"corridornav campaign: gains {gains.name!r} on robot {robot.name!r}, {spec.runs} runs over "
                     f"{', '.join(spec.maps)} (seed {spec.seed}), {where}, chunks of at most {chunk} robots\n")
    interrupted = False
    try:
        res = run_campaigns([gains], robot, spec, progress=_progress(sys.stderr), executor=executor, chunk=chunk,
                            keep_traces=False)[0]
    except CampaignInterrupted as stop:
        res, interrupted = stop.results[0], True
    finally:
        if not in_process:
            executor.close()
    if sys.stderr.isatty():
        sys.stderr.write("\n")
    claim = deployed_safety_claim(res, target, rerun="corridornav campaign --runs {n}")
    summary = {"claim": claim.to_dict(), "campaign": res.to_dict(), "executor": where, "chunk": chunk,
               "partial": res.partial}
    if args.json:
        sys.stdout.write(dumps_json(summary))
    else:
        head = f"PARTIAL (interrupted after {res.n_runs} of {spec.runs} runs): " if res.partial else ""
        print(f"{head}campaign of gains {gains.name!r} on robot {robot.name!r}, seed {spec.seed}")
        _print_figures(res, claim, sys.stdout)
    if args.out is not None:
        files = _write(args.out, args.force, res, claim, summary)
        sys.stderr.write(f"wrote {len(files)} files to {args.out}" + (" (partial result)\n" if res.partial else "\n"))
    if interrupted:
        sys.stderr.write(f"corridornav campaign: interrupted; the result above is partial ({res.n_runs} of "
                         f"{spec.runs} runs)\n")
        return EXIT_INTERRUPTED
    return EXIT_OK if claim.holds else EXIT_FAIL


def register(sub: Any) -> None:
    """Add the ``campaign`` subcommand."""
    c = sub.add_parser("campaign", help="a simulation campaign of one gain set and its deployed_safety claim "
                       "(in-process or on a Dask cluster)")
    c.add_argument("--robot", default="pioneer-2dx", help="built-in robot name or TOML path (default: pioneer-2dx)")
    c.add_argument("--gains", default="paper", help="built-in gain set name or TOML path (default: paper)")
    c.add_argument("--task", default="paper-corridor", help="task whose envelope, cruise speed and safety target the "
                   "campaign uses (default: paper-corridor)")
    c.add_argument("--runs", type=count("campaign --runs", 1, MAX_RUNS), default=300, metavar="N",
                   help="runs in total, split evenly over the maps (default 300; >= 299 to show 1 %%)")
    c.add_argument("--maps", type=_maps, default=None, metavar="M1,M2",
                   help="comma-separated scenarios (default: paper-corridor, cluttered, l-turn, t-junction, "
                        "paper-wall-following)")
    c.add_argument("--seed", type=count("campaign --seed"), default=0, help="root seed of every draw (default 0)")
    c.add_argument("--variants", type=count("campaign --variants", 1), default=None, metavar="L",
                   help="obstacle layouts per map with obstacles, drawn once per seed; the runs are dealt to them "
                        "in turn (default: a fresh layout for every run)")
    c.add_argument("--duration", type=positive("campaign --duration"), default=None, metavar="S",
                   help="override every map's duration, s (default: each map's)")
    c.add_argument("--scheduler", type=scheduler_address, default=None, metavar="tcp://HOST:PORT",
                   help="run the chunks on this Dask scheduler's workers (needs corridornav[distributed])")
    c.add_argument("--threads", type=count("campaign --threads", 1), default=None, metavar="T",
                   help="in-process: chunks run on T threads at once (default: this process's CPUs, at most 4)")
    c.add_argument("--connect-timeout", type=positive("campaign --connect-timeout"), default=10.0, metavar="S",
                   help="how long to wait for the scheduler, s (default 10)")
    c.add_argument("--chunk", type=count("campaign --chunk", 1), default=None, metavar="K",
                   help="robots per chunk (default 512, DEFAULT_CHUNK: a few seconds of work each on 2 cores)")
    c.add_argument("--safety-target", type=probability("campaign --safety-target"), default=None, metavar="P",
                   help="largest per-run failure probability deployed_safety accepts (default: the task's, 0.01)")
    c.add_argument("--out", default=None, metavar="DIR", help="write claim.json, failures.json and the first failed "
                   "runs' traces here")
    c.add_argument("--force", action="store_true", help="write into --out even if corridornav did not write it")
    c.add_argument("--json", action="store_true", help="print the claim and the campaign as JSON instead of the table")
    c.set_defaults(func=_cmd_campaign)
