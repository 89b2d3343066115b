"""Several obstacle layouts of one map in one batch against one batch per layout (docs/simulator.md).

    python benchmarks/bench_layouts.py [--map cluttered] [--layouts 30] [--per-layout 10] [--duration 30] [--quick]

The campaign's randomised layouts (:func:`corridornav.verification.campaign.vary_obstacles`, default bounds)
of one map, ``--per-layout`` robots in each (the deployed ``Controller``, default options, seeds 0..N-1,
robot ``i`` in layout ``i mod L``). Prints the wall time of one batch carrying every layout
(``simulate_batch(..., layouts=, layout_of=)``) and of one batch per layout, their ratio, and checks that every
robot's run is bit for bit the same both ways (pose, state, ranges, clearance, status, events): a speed-up
that changed a result would be no speed-up.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from corridornav.design import load_robot
from corridornav.sim import load_scenario, simulate_batch
from corridornav.sim._kernels import PARALLEL_MIN
from corridornav.verification.campaign import ObstacleBounds, vary_obstacles

from corridornav import load_gains

FIELDS = ("pose", "state", "ranges", "clearance")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", default="cluttered")
    ap.add_argument("--layouts", type=int, default=30)
    ap.add_argument("--per-layout", type=int, default=10)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--quick", action="store_true", help="6 layouts x 4 robots over 10 s")
    a = ap.parse_args()
    L, per, dur = (6, 4, 10.0) if a.quick else (a.layouts, a.per_layout, a.duration)
    robot, gains = load_robot("pioneer-2dx"), load_gains("paper")
    base = load_scenario(a.map)
    rng = np.random.default_rng(0)
    layouts = [base] + [vary_obstacles(base, rng, ObstacleBounds(), robot.half_width, label=v) for v in range(1, L)]
    n = L * per
    layout_of = np.arange(n) % L
    seeds = list(range(n))
    for m in (2, PARALLEL_MIN):  # JIT / cache load of the serial and the multi-threaded kernels, both ways
        simulate_batch(base, robot, gains, n=m, duration=0.5, layouts=layouts[:2], layout_of=np.arange(m) % 2)
        simulate_batch(base, robot, gains, n=m, duration=0.5)
    t0 = time.perf_counter()
    mixed = simulate_batch(base, robot, gains, seeds=seeds, duration=dur, layouts=layouts, layout_of=layout_of)
    t_mixed = time.perf_counter() - t0
    t0 = time.perf_counter()
    alone = [simulate_batch(lay, robot, gains, seeds=[s for s in seeds if s % L == j], duration=dur)
             for j, lay in enumerate(layouts)]
    t_alone = time.perf_counter() - t0
    same = True
    for i in range(n):
        b, k = alone[i % L], i // L
        same &= all(np.array_equal(getattr(mixed, f)[i], getattr(b, f)[k], equal_nan=True) for f in FIELDS)
        same &= mixed.status[i] == b.status[k] and mixed.events[i] == b.events[k]
    steps = int(np.sum(mixed.length))
    print(f"{a.map}: {L} layouts x {per} robots, {dur:g} s, deployed Controller ({steps} robot-steps; "
          f"{sum(s == 'collision' for s in mixed.status)} collisions)")
    print(f"  one batch of all layouts: {t_mixed:.2f} s ({steps / t_mixed:,.0f} robot-steps/s)")
    print(f"  one batch per layout:     {t_alone:.2f} s ({steps / t_alone:,.0f} robot-steps/s)")
    print(f"  -> {t_alone / t_mixed:.1f}x faster; every robot's run the same both ways, bit for bit: {same}")
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
