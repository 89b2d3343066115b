"""Campaign throughput in-process against a 2-worker Dask ``LocalCluster``, and what 30,000 runs would take.

    python benchmarks/bench_campaign_scale.py [--runs 600] [--map paper-corridor] [--chunk 256] [--workers 2]
                                              [--target-runs 30000] [--no-cluster] [--worker-threads 1]
                                              [--threads T] [--no-sequential]

One gain set (the paper's) on one map, the campaign of :func:`corridornav.verification.campaign.campaign_spec_for`
(``paper-corridor`` task: start envelope, faults, the spec's obstacle layouts), traces not kept (what a large campaign
does; the records are enough for the claim). Both executors first run a small warm-up campaign (numba's JIT, or
loading its cache, in every process), then the measured one. The machine may be shared: the CPU seconds used
(this process's; the workers' summed) are printed beside the wall time, and runs per CPU-second compare the
executors' work independently of other load. Printed:

* wall time, runs/s and robot-steps/s (steps counted from each record's ``t_end``) of each executor, and their
  ratio;
* peak resident memory (``resource.getrusage(...).ru_maxrss``) of this process and of each worker;
* the records of the executors compared (they must be identical: a run depends on its seed only);
* the extrapolation to ``--target-runs`` at the measured rate, against the issue's target (30,000 runs in
  <= 2 min, < 2 GB); with ``--runs 30000`` the figure is measured, not extrapolated. The extrapolation is linear
  in the run count (the chunks are independent and of fixed size); the memory estimate adds the records (measured
  bytes per record) to the measured peak.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from typing import Any

from corridornav.design import load_robot, load_task
from corridornav.verification.campaign import DEFAULT_CHUNK, campaign_spec_for, run_campaigns
from corridornav.verification.executor import InProcessExecutor

from corridornav import load_gains

TARGET_SECONDS, TARGET_GB = 120.0, 2.0


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux reports kB


def _steps(res: Any, dt: float) -> int:
    return sum(round(r.t_end / dt) + 1 for r in res.runs)


def _timed(label: str, gains: Any, robot: Any, spec: Any, **kw: Any) -> tuple[Any, float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    res = run_campaigns([gains], robot, spec, keep_traces=False, **kw)[0]
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    steps = _steps(res, robot.dt)
    print(f"  {label:<26} {res.n_runs:>6} runs in {wall:7.2f} s (this process's CPU {cpu:.2f} s, load average "
          f"{os.getloadavg()[0]:.2f}): {res.n_runs / wall:8.1f} runs/s, {steps / wall / 1e3:8.1f} k robot-steps/s, "
          f"{res.n_failures} failures, success {100 * res.success_rate:.1f} %")
    return res, wall, cpu


def _record_bytes(res: Any) -> float:
    """Python heap bytes per record (``tracemalloc`` over a deep copy of a sample: what a campaign keeps per run)."""
    import copy
    import tracemalloc

    sample = res.runs[: min(200, len(res.runs))]
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    kept = copy.deepcopy(sample)
    used = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    del kept
    return used / max(1, len(sample))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=600)
    ap.add_argument("--map", default="paper-corridor")
    ap.add_argument("--chunk", type=int, default=DEFAULT_CHUNK, help=f"robots per chunk (default {DEFAULT_CHUNK}, "
                    "DEFAULT_CHUNK)")
    ap.add_argument("--threads", type=int, default=None, help="threads of the in-process executor (default: the CPUs, "
                    "at most 4)")
    ap.add_argument("--no-sequential", action="store_true", help="skip the in-process run one chunk after the other")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--target-runs", type=int, default=30_000)
    ap.add_argument("--no-cluster", action="store_true")
    ap.add_argument("--worker-threads", type=int, default=1, help="NUMBA_NUM_THREADS of each worker (default 1)")
    args = ap.parse_args(argv)

    robot, gains, task = load_robot("pioneer-2dx"), load_gains("paper"), load_task("paper-corridor")
    spec = campaign_spec_for(task, robot, runs=args.runs, seed=0, maps=(args.map,))
    warm = campaign_spec_for(task, robot, runs=6, seed=99, maps=(args.map,), duration=5.0)
    print(f"campaign: {args.runs} runs of the paper's gains on {args.map} ({spec.variants} layouts, faults), chunk "
          f"{args.chunk or 'default'}, traces not kept; python {sys.version.split()[0]}")

    t0 = time.perf_counter()
    run_campaigns([gains], robot, warm, keep_traces=False)
    print(f"  in-process warm-up (JIT / cache load): {time.perf_counter() - t0:.2f} s")
    base_mb = _peak_mb()
    threaded = InProcessExecutor(args.threads)
    local, t_local, cpu_local = _timed(f"in-process, {threaded.threads} threads", gains, robot, spec, chunk=args.chunk,
                                       executor=threaded)
    peak_local = _peak_mb()
    print(f"  peak RSS of this process: {peak_local:.0f} MB (before the measured run: {base_mb:.0f} MB)")
    rate_local = local.n_runs / t_local
    rates = {"in-process": rate_local}
    if not args.no_sequential:
        seq, t_seq, _ = _timed("in-process, one by one", gains, robot, spec, chunk=args.chunk,
                               executor=InProcessExecutor(1))
        rates["one by one"] = seq.n_runs / t_seq
        same = [r.to_dict() for r in seq.runs] == [r.to_dict() for r in local.runs]
        print(f"  records identical: {same}; threads / one by one: {rate_local / rates['one by one']:.2f}x runs/s")

    if not args.no_cluster:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            print("  Dask cluster: skipped (install corridornav[distributed])")
        else:
            # one numba thread per worker process: the workers already fill the cores (prange threads on top of
            # them would oversubscribe)
            with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=None,
                              host="127.0.0.1", env={"NUMBA_NUM_THREADS": str(args.worker_threads)}) as cluster, \
                    Client(cluster) as client:
                t0 = time.perf_counter()
                run_campaigns([gains], robot, warm, keep_traces=False, executor=client, chunk=2)
                print(f"  cluster start + warm-up of {args.workers} workers: {time.perf_counter() - t0:.2f} s")
                cpu0 = client.run(time.process_time)
                dask, t_dask, _ = _timed(f"LocalCluster {args.workers} workers", gains, robot, spec, chunk=args.chunk,
                                      executor=client)
                cpu1 = client.run(time.process_time)
                cpu = sum(cpu1[w] - cpu0[w] for w in cpu1)
                print(f"  workers' CPU: {cpu:.2f} s in total, {dask.n_runs / cpu:.1f} runs per CPU-second "
                      f"(in-process: {local.n_runs / cpu_local:.1f})")
                worker_mb = client.run(_peak_mb)
                print("  peak RSS per worker: " + ", ".join(f"{v:.0f} MB" for v in worker_mb.values()))
                same = [r.to_dict() for r in dask.runs] == [r.to_dict() for r in local.runs]
                print(f"  records identical to in-process: {same}")
                rates["dask"] = dask.n_runs / t_dask
                print(f"  ratio cluster / in-process: {rates['dask'] / rate_local:.2f}x runs/s")

    per_record = _record_bytes(local)
    print(f"\nextrapolation to {args.target_runs} runs (linear in the runs, measured rate; target <= "
          f"{TARGET_SECONDS:.0f} s, < {TARGET_GB:g} GB):")
    for name, rate in rates.items():
        secs = args.target_runs / rate
        mem_gb = (peak_local + args.target_runs * per_record / 1e6) / 1024.0
        print(f"  {name:<12} {secs:8.1f} s ({secs / TARGET_SECONDS:.2f}x the 2-min budget, "
              f"{'meets' if secs <= TARGET_SECONDS else 'misses'} it); memory ~{mem_gb:.2f} GB "
              f"({per_record:.0f} B per record), {'meets' if mem_gb < TARGET_GB else 'misses'} < {TARGET_GB:g} GB")
    if local.n_runs >= args.target_runs:
        print(f"  measured, not extrapolated: {local.n_runs} runs in-process in {t_local:.1f} s, peak RSS "
              f"{peak_local / 1024:.2f} GB")
    need = args.target_runs / TARGET_SECONDS
    print(f"  needed: {need:.0f} runs/s; " + ", ".join(f"{k} reaches {v:.1f} ({v / need:.2f}x)" for k, v in rates.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
