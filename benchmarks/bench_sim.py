"""Speed of the simulator against peers measured in the same run.

    python benchmarks/bench_sim.py [--quick]

Prints:
0. the targets of issue 12 in one run: the estimated-state stack (the deployed ``Controller``) at N = 1,000 in
   paper-corridor-clear in robot-steps/s beside the machine's limit as estimated here (measured scalar flop rate /
   flops counted per robot-step) and their ratio; us per period at N = 1; ``corridornav simulate --scenario
   paper-corridor`` after the JIT; the batch against a naive per-robot Python loop of single runs; IR-SIM's
   single-robot step where ``ir-sim`` is installed (an optional peer, skipped with a message otherwise);
1. full stack (16 sonars x 5 rays, firing schedule, specular limit, multipath, noise, odometry,
   plant with sub-steps and collision checks, TrueStateController): 1,000 robots in paper-corridor
   (and paper-corridor-clear), robot-steps per second and where the time goes;
2. a single paper-corridor run;
3. ideal-kinematics batch (the ROA sampler): 10,000 initial conditions over 67 s with
   :func:`corridornav.sim.simulate_ideal` against a python-control ``input_output_response`` loop
   on :func:`corridornav.analysis.closed_loop_nlsys` (default tolerances), time per trajectory and
   the max error of both against a tight ``solve_ivp`` reference;
4. the sonar ray cast: our kernel against a brute-force numpy broadcast and a plain Python loop;
5. peak memory of the 1,000-robot batch (in a fresh process);
6. the CLI from a fresh shell.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import math
import os
import pstats
import subprocess
import sys
import time

import numpy as np


def _t(fn, repeat=1):
    best = math.inf
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def bench_ideal(quick: bool) -> None:
    import control
    from corridornav.analysis import closed_loop_nlsys, closed_loop_rhs, load_gains
    from corridornav.sim import simulate_ideal
    from scipy.integrate import solve_ivp

    g = load_gains("paper")
    n = 2000 if quick else 10_000
    n_pc = 10 if quick else 40
    rng = np.random.default_rng(0)
    x0 = np.column_stack([rng.uniform(-0.6, 0.6, n), rng.uniform(-0.6, 0.6, n)])
    T = np.linspace(0.0, 67.0, 671)
    simulate_ideal(g, x0[:10], T)
    t_ours, res = _t(lambda: simulate_ideal(g, x0, T), repeat=2)
    sys_ = closed_loop_nlsys(g)

    def pc_loop():
        return [control.input_output_response(sys_, T, 0.0, X0=x0[i]).states for i in range(n_pc)]

    t_pc, pc = _t(pc_loop)

    def ref(z0):
        s = solve_ivp(lambda t, z: np.array(closed_loop_rhs(z[0], z[1], g)), (0, 67), z0, t_eval=T, rtol=1e-11, atol=1e-13)
        return s.y

    err_ours = err_pc = 0.0
    for i in range(n_pc):
        r = ref(x0[i])
        err_ours = max(err_ours, float(np.max(np.abs(res.states[i].T - r))))
        err_pc = max(err_pc, float(np.max(np.abs(pc[i] - r))))
    per_ours = t_ours / n
    per_pc = t_pc / n_pc
    print("3. ideal-kinematics batch (eq. 4, paper gains, 67 s, output every 0.1 s)")
    print(f"   simulate_ideal (numpy RK4, step 0.25 s): {n} trajectories in {t_ours:.3f} s = {per_ours * 1e6:.1f} us/trajectory, "
          f"max error {err_ours:.1e}")
    print(f"   python-control input_output_response loop (defaults): {per_pc * 1e3:.2f} ms/trajectory "
          f"({n_pc} runs), max error {err_pc:.1e}")
    print(f"   -> {per_pc / per_ours:.0f}x faster per trajectory (goal >= 100x), "
          f"error {err_pc / max(err_ours, 1e-300):.0f}x smaller")


def _prof_breakdown(fn) -> list[tuple[str, float]]:
    pr = cProfile.Profile()
    pr.enable()
    fn()
    pr.disable()
    st = pstats.Stats(pr, stream=io.StringIO())
    groups = {
        "sonar ray cast (numba)": ("sonar_ranges_parallel", "sonar_ranges_serial"),
        "plant + collisions (numba)": ("_plant_parallel", "_plant_serial"),
        "controller (TrueStateController.step)": ("step",),
        "random numbers": ("draw_chunk",),
        "reference tracking": ("update",),
        "sonar noise/dropout": ("readings",),
    }
    wall = max(v[3] for v in st.stats.values())
    out = []
    for label, names in groups.items():
        s = sum(v[3] for k, v in st.stats.items() if k[2] in names and (label != "reference tracking" or "world" in k[0])
                and (label != "controller (TrueStateController.step)" or "interface" in k[0]))
        out.append((label, s / wall))
    return out


def bench_full(quick: bool) -> None:
    from corridornav.analysis import load_gains
    from corridornav.design import TrueStateController, load_robot
    from corridornav.sim import simulate, simulate_batch

    T = TrueStateController  # simulate()'s default is the deployed Controller; this section measures the bare law
    g = load_gains("paper")
    r = load_robot("pioneer-2dx")
    N = 200 if quick else 1000
    rng = np.random.default_rng(1)
    starts = np.column_stack([np.full(N, 0.6), rng.uniform(-0.3, 0.3, N), rng.uniform(-0.1, 0.1, N)])
    simulate_batch("paper-corridor", r, g, n=80, duration=1.0, controller=T)  # JIT / cache load
    print(f"1. full stack, {N} robots (16 sonars x 5 rays, Pioneer firing, specular, multipath, noise, dropouts, odometry,"
          f" 10 plant sub-steps, collision checks, TrueStateController)")
    for name, dur in (("paper-corridor", None), ("paper-corridor-clear", 40.0 if quick else None)):
        t, b = _t(lambda name=name, dur=dur: simulate_batch(name, r, g, seeds=list(range(N)), start_poses=starts, duration=dur,
                                                                          controller=T), repeat=2)
        steps = int(np.sum(b.length))
        print(f"   {name} (best of 2): {steps} robot-steps in {t:.2f} s = {steps / t:,.0f} robot-steps/s (goal >= 200,000); "
              f"{b.summary()}")
    brk = _prof_breakdown(lambda: simulate_batch("paper-corridor-clear", r, g, seeds=list(range(N)), start_poses=starts,
                                                 duration=20.0, controller=T))
    print("   where the time goes (paper-corridor-clear, 20 s, cProfile): " +
          ", ".join(f"{k} {100 * v:.0f} %" for k, v in brk) + ", rest: numpy glue and recording")
    print("2. single run (the default controller: the deployed Controller, estimator + avoidance)")
    simulate("paper-corridor-clear", r, g, duration=1.0)
    for name in ("paper-corridor", "paper-corridor-clear"):
        t, res = _t(lambda name=name: simulate(name, r, g, seed=0), repeat=3)
        print(f"   {name}: {t:.3f} s for {res.t[-1]:.1f} s simulated ({res.status}) (goal < 0.2 s)")


def _flop_rate() -> float:
    """Scalar float64 flops/s this machine sustains in compiled code on all numba threads (multiply-add chains)."""
    from numba import njit, prange

    @njit(parallel=True, cache=False)
    def chains(n, m):  # pragma: no cover - compiled
        out = np.empty(n)
        for i in prange(n):
            a0, a1, a2, a3 = 1.0 + i * 1e-9, 1.1, 1.2, 1.3
            for _ in range(m):  # 4 independent chains x (1 mul + 1 add)
                a0 = a0 * 0.999999 + 1e-7
                a1 = a1 * 0.999999 + 1e-7
                a2 = a2 * 0.999999 + 1e-7
                a3 = a3 * 0.999999 + 1e-7
            out[i] = a0 + a1 + a2 + a3
        return out

    n, m = 64, 200_000
    chains(2, 10)
    t, _ = _t(lambda: chains(n, m), repeat=3)
    return n * m * 8 / t


def _flops_per_robot_step(robot, scenario, n_sub: int) -> tuple[float, str]:
    """Floating-point operations one robot-step needs, counted from the map and the firing schedule.

    Ray cast: fired transducers per period x rays x (segments within reach x 11 + circles x 15) plus vertices x 8;
    plant: sub-steps x 40 (unicycle, acceleration limits, encoders); controller: 600 (sonar states, Table 1,
    2x2 filter, gate, avoidance, law). A model, not a measurement: it is what the arithmetic costs without
    overheads.
    """
    from corridornav.sim.sonar import SonarModel, SonarOptions

    sm = SonarModel(robot.sonar, SonarOptions(), robot.dt, n_sub)
    fired = float(np.mean([len(sm.schedule(k)[0]) for k in range(64)]))
    x0, y0 = scenario.start[:2]
    segs = np.asarray(scenario.segments)
    reach = robot.sonar.range_max + 0.5
    d = np.hypot((segs[:, 0] + segs[:, 2]) / 2 - x0, (segs[:, 1] + segs[:, 3]) / 2 - y0)
    n_seg = int(np.sum(d <= reach + np.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1]) / 2))
    n_circ = len(scenario.circles)
    rays = int(SonarOptions().n_rays)
    cast = fired * (rays * (11 * n_seg + 15 * n_circ) + 8 * 2 * n_seg)
    total = cast + 40 * n_sub + 600
    return total, (f"{fired:.1f} transducers x {rays} rays x {n_seg} segments in reach + {n_circ} circles, "
                   f"{n_sub} plant sub-steps, controller")


def _naive_loop(scenario, robot, gains, seeds, starts, duration) -> tuple[float, int]:
    """Single runs one after the other (what a user without the batch would write): seconds, robot-steps."""
    from corridornav.sim import simulate

    t0 = time.perf_counter()
    steps = sum(len(simulate(scenario, robot, gains, seed=s, start_pose=p, duration=duration).t)
                for s, p in zip(seeds, starts, strict=True))
    return time.perf_counter() - t0, steps


def _cli_after_jit() -> tuple[float, int]:
    import contextlib

    from corridornav.cli import main

    argv = ["simulate", "--scenario", "paper-corridor"]
    best, rc = math.inf, 0
    for _ in range(3):  # the first call loads the JIT cache
        with contextlib.redirect_stdout(io.StringIO()):
            t0 = time.perf_counter()
            rc = main(argv)
            best = min(best, time.perf_counter() - t0) if _ else best
    return best, rc


def _irsim_step() -> str:
    try:
        import irsim  # noqa: F401
    except ImportError:
        return "IR-SIM: skipped (`pip install ir-sim` to compare; not installed here)"
    return ("IR-SIM: installed, but its single-robot step is not timed by this benchmark yet (no world file of the "
            "paper corridor for it)")


def bench_targets(quick: bool) -> None:
    from corridornav.analysis import load_gains
    from corridornav.design import load_robot
    from corridornav.sim import load_scenario, simulate, simulate_batch

    g, r = load_gains("paper"), load_robot("pioneer-2dx")
    sc = load_scenario("paper-corridor-clear")
    N = 200 if quick else 1000
    dur = 10.0 if quick else 20.0
    rng = np.random.default_rng(1)
    starts = np.column_stack([np.full(N, 0.6), rng.uniform(-0.3, 0.3, N), rng.uniform(-0.1, 0.1, N)])
    simulate_batch(sc, r, g, n=80, duration=1.0)  # JIT / cache load, the parallel kernels too
    t_b, b = _t(lambda: simulate_batch(sc, r, g, seeds=list(range(N)), start_poses=starts, duration=dur), repeat=2)
    steps = int(np.sum(b.length))
    rate = steps / t_b
    flops, how = _flops_per_robot_step(r, sc, 10)
    peak = _flop_rate()
    limit = peak / flops
    print("0. issue 12 targets (estimated-state stack: the deployed Controller, estimator + avoidance + law)")
    print(f"   N = {N}, paper-corridor-clear, {dur:g} s (best of 2): {rate:,.0f} robot-steps/s (goal >= 500,000)")
    print(f"   machine limit (estimate): {peak / 1e9:.1f} GFLOP/s scalar float64 on {os.cpu_count()} cores (measured) / "
          f"{flops:,.0f} flops per robot-step ({how}) = {limit:,.0f} robot-steps/s; "
          f"ratio {rate / limit:.0%} (goal >= 60 %)")
    simulate(sc, r, g, duration=1.0)
    t1, res = _t(lambda: simulate(sc, r, g, seed=0), repeat=3)
    print(f"   N = 1: {t1 / len(res.t) * 1e6:.0f} us per period ({len(res.t)} periods in {t1:.3f} s, best of 3; "
          f"goal <= 60 us)")
    t_cli, rc = _cli_after_jit()
    print(f"   `corridornav simulate --scenario paper-corridor` in-process after the JIT: {t_cli:.3f} s (exit {rc}; "
          f"goal < 0.2 s)")
    m = 5 if quick else 20
    t_loop, steps_loop = _naive_loop(sc, r, g, list(range(m)), starts[:m], dur)
    per_loop, per_batch = t_loop / steps_loop, t_b / steps
    print(f"   naive per-robot Python loop of single runs ({m} robots): {1 / per_loop:,.0f} robot-steps/s -> "
          f"the batch is {per_loop / per_batch:.0f}x faster per robot-step")
    print(f"   {_irsim_step()}")


def bench_raycast(quick: bool) -> None:
    from corridornav.design import load_robot
    from corridornav.sim import load_scenario
    from corridornav.sim._kernels import sonar_ranges

    r = load_robot("pioneer-2dx")
    sc = load_scenario("paper-corridor")
    segs = np.ascontiguousarray(sc.segments)
    circs = np.ascontiguousarray(sc.circles)
    N = 1000
    rng = np.random.default_rng(2)
    poses = np.column_stack([rng.uniform(1, 19, N), rng.uniform(-0.3, 0.3, N), rng.uniform(-0.3, 0.3, N)])
    P = np.ascontiguousarray(np.repeat(poses[:, None, :], 16, axis=1))
    tp = np.ascontiguousarray(r.sonar.poses)
    offs = np.linspace(-r.sonar.beam_width / 2, r.sonar.beam_width / 2, 5)
    cv = math.cos(r.sonar.validity_angle)
    sonar_ranges(P, tp, offs, segs, circs, 5.0, cv, True)
    t_nb, _ = _t(lambda: sonar_ranges(P, tp, offs, segs, circs, 5.0, cv, True), repeat=5)
    seg_all = np.vstack([segs])

    def numpy_cast(poses):
        th = poses[:, 2:3]
        c, s = np.cos(th), np.sin(th)
        ox = poses[:, 0:1] + c * tp[:, 0] - s * tp[:, 1]
        oy = poses[:, 1:2] + s * tp[:, 0] + c * tp[:, 1]
        a = (th + tp[:, 2])[:, :, None] + offs  # (N, 16, 5)
        dx, dy = np.cos(a)[..., None], np.sin(a)[..., None]
        x1, y1 = seg_all[:, 0], seg_all[:, 1]
        ex, ey = seg_all[:, 2] - x1, seg_all[:, 3] - y1
        wx, wy = x1 - ox[..., None, None], y1 - oy[..., None, None]
        den = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (wx * ey - wy * ex) / den
            u = (wx * dy - wy * dx) / den
        t = np.where((t > 1e-9) & (u >= 0) & (u <= 1) & (t <= 5.0), t, np.inf)
        return t.min(axis=(-1, -2))

    n_np = 200 if quick else 1000
    t_np, _ = _t(lambda: numpy_cast(poses[:n_np]), repeat=3)

    def python_loop(poses):
        out = []
        for x, y, th in poses:
            for (px, py, ph) in tp:
                ox = x + math.cos(th) * px - math.sin(th) * py
                oy = y + math.sin(th) * px + math.cos(th) * py
                best = math.inf
                for o in offs:
                    dx, dy = math.cos(th + ph + o), math.sin(th + ph + o)
                    for x1, y1, x2, y2 in seg_all:
                        ex, ey = x2 - x1, y2 - y1
                        den = dx * ey - dy * ex
                        if abs(den) < 1e-12:
                            continue
                        wx, wy = x1 - ox, y1 - oy
                        t = (wx * ey - wy * ex) / den
                        u = (wx * dy - wy * dx) / den
                        if 1e-9 < t < best and 0 <= u <= 1 and t <= 5.0:
                            best = t
                out.append(best)
        return out

    n_py = 3
    t_py, _ = _t(lambda: python_loop(poses[:n_py]))
    per_nb = t_nb / N
    per_np = t_np / n_np
    per_py = t_py / n_py
    print(f"4. sonar ray cast, one robot-step = 16 transducers x 5 rays against {len(segs)} segments + {len(circs)} circles")
    print(f"   ours (numba, specular + multipath, 2 threads): {per_nb * 1e6:.2f} us/robot-step "
          f"({t_nb * 1e3:.1f} ms for {N} robots)")
    print(f"   brute-force numpy broadcast (segments only): {per_np * 1e6:.1f} us/robot-step "
          f"-> ours {per_np / per_nb:.0f}x faster")
    print(f"   plain Python loop (segments only): {per_py * 1e3:.2f} ms/robot-step -> ours {per_py / per_nb:.0f}x faster")
    print("   (with the Pioneer schedule only 4-6 of the 16 transducers fire per 0.1 s period, "
          "so a full-stack step casts ~1/3 of this)")


def bench_memory(quick: bool) -> None:
    N = 200 if quick else 1000
    code = (
        "import numpy as np\n"
        "def hwm():\n"
        "    for line in open('/proc/self/status'):\n"
        "        if line.startswith('VmHWM:'):\n"
        "            return int(line.split()[1])\n"
        "from corridornav.analysis import load_gains\nfrom corridornav.design import TrueStateController, load_robot\n"
        "from corridornav.sim import simulate_batch\n"
        "g = load_gains('paper'); r = load_robot('pioneer-2dx')\n"
        "base = hwm()\n"
        f"b = simulate_batch('paper-corridor-clear', r, g, n={N}, controller=TrueStateController)\n"
        "print(base, hwm(), int(np.sum(b.length)))\n"
    )
    # VmHWM (peak resident set of this process's memory map), not ru_maxrss, which Linux carries over exec
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    base, peak, steps = (int(v) for v in out)
    print(f"5. memory: {N}-robot paper-corridor-clear batch ({steps} robot-steps recorded): peak RSS {peak / 1024:.0f} MB "
          f"(interpreter + imports {base / 1024:.0f} MB) (goal < 2048 MB)")


def bench_cli() -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "corridornav", "simulate", "--scenario", "paper-corridor", "--robot", "pioneer-2dx",
               "--gains", "paper", "--plot", os.path.join(d, "run.png")]
        t0 = time.perf_counter()
        rc = subprocess.run(cmd, capture_output=True, text=True).returncode
        t = time.perf_counter() - t0
    print(f"6. fresh shell: `corridornav simulate --scenario paper-corridor ... --plot run.png` took {t:.2f} s "
          f"(exit {rc}; imports, numba cache load, run, matplotlib figure)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes (CI smoke run)")
    ap.add_argument("--targets", action="store_true", help="only section 0 (the targets of issue 12)")
    a = ap.parse_args()
    import corridornav.sim  # noqa: F401  (sets OpenMP's passive wait policy before numba starts its threads)
    import numba

    print(f"numba {numba.__version__}, {numba.get_num_threads()} threads, numpy {np.__version__}, "
          f"load average {', '.join(f'{v:.1f}' for v in os.getloadavg())} on {os.cpu_count()} cores "
          "(other jobs on the machine slow the multi-threaded parts)")
    # the full stack first: python-control / scipy leave BLAS worker threads that compete for the 2 cores
    bench_targets(a.quick)
    if a.targets:
        return
    bench_full(a.quick)
    bench_ideal(a.quick)
    bench_raycast(a.quick)
    bench_memory(a.quick)
    bench_cli()


if __name__ == "__main__":
    main()
