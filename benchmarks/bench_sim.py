"""Speed of the simulator against peers measured in the same run.

    python benchmarks/bench_sim.py [--quick]

Prints:
0. the targets of issue 12 in one run: the estimated-state stack (the deployed ``Controller``) at N = 1,000 in
   paper-corridor-clear in robot-steps/s beside the machine's limit as estimated here (the flops and the libm
   calls counted per robot-step, each at the rate measured in the same run) and their ratio; us per period at
   N = 1, with the deployed controller and with a constant command (the simulator's own share);
   ``corridornav simulate --scenario paper-corridor`` after the JIT;
   the batch against a naive per-robot Python loop of single runs; IR-SIM's single-robot step where ``ir-sim`` is
   installed (``pip install -e '.[bench]'``; an optional peer, skipped with a message otherwise). What is compared:
   IR-SIM steps one differential-drive robot (unicycle kinematics, collision check against the map) with a 16-beam
   360 deg 2D lidar (ray cast against the same wall segments, as line strings) and no controller; corridornav's
   period adds 10 plant sub-steps with acceleration limits, a 16-sonar ring firing on the ARCOS schedule (5 rays
   per cone, specular, corners and edges, multipath), odometry and sonar noise, and the recording of every trace;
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


def _transcendental_rates() -> tuple[float, float]:
    """Calls/s of libm's ``sin``/``cos`` and of ``hypot``/``atan2`` this machine sustains in compiled code on all numba
    threads (the functions the kernels call most; a flop count leaves them out, and each costs tens of flops)."""
    from numba import njit, prange

    @njit(parallel=True, cache=False)
    def calls(n, m, polar):  # pragma: no cover - compiled
        out = np.empty(n)
        for i in prange(n):
            s, v = 0.0, 1.0 + i * 1e-6
            for j in range(m):
                a, b = v + j * 1e-4, v - j * 1e-4
                s += (math.hypot(v, a) + math.atan2(b, v)) if polar else (math.cos(a) + math.sin(b))
            out[i] = s
        return out

    n, m = 64, 20_000
    rates = []
    for polar in (False, True):
        calls(2, 10, polar)
        t, _ = _t(lambda polar=polar: calls(n, m, polar), repeat=3)
        rates.append(n * m * 2 / t)
    return rates[0], rates[1]


def _in_cone(robot, scenario, reach: float) -> tuple[int, float, int, float, float]:
    """At the start pose, over the 16 transducers: the segments within ``reach`` of the start and the mean number of them
    in a transducer's cone wedge (the edges the sonar kernel casts each ray against, ``sim/_kernels.py``
    ``_wedge_edges``); the vertices (segment ends) within reach and the mean numbers of them in the wedge and in the
    cone (``_vertices``: a distance each in the wedge, a bearing each in the cone)."""
    segs = np.asarray(scenario.segments)
    x0, y0, th0 = scenario.start
    near = [s for s in segs if np.hypot(*(np.clip([x0, y0], np.minimum(s[:2], s[2:]), np.maximum(s[:2], s[2:])) -
                                          [x0, y0])) <= reach]
    verts = {(float(v[0]), float(v[1])) for s in segs for v in (s[:2], s[2:]) if math.hypot(v[0] - x0, v[1] - y0) <= reach}
    a = robot.sonar.beam_width / 2
    counts, in_wedge, in_cone = [], [], []
    for px, py, pth in robot.sonar.poses:
        ox, oy = x0 + math.cos(th0) * px - math.sin(th0) * py, y0 + math.sin(th0) * px + math.cos(th0) * py
        ax = th0 + pth
        k = 0
        for s in near:
            p = np.array([[s[0] - ox, s[1] - oy], [s[2] - ox, s[3] - oy]])
            left = math.cos(ax + a) * p[:, 1] - math.sin(ax + a) * p[:, 0]
            right = math.cos(ax - a) * p[:, 1] - math.sin(ax - a) * p[:, 0]
            ahead = math.cos(ax) * p[:, 0] + math.sin(ax) * p[:, 1]
            k += not (np.all(left > 0) or np.all(right < 0) or np.all(ahead < 0))
        counts.append(k)
        off = [abs(math.remainder(math.atan2(vy - oy, vx - ox) - ax, 2 * math.pi)) for vx, vy in verts]
        in_wedge.append(sum(o <= a for o in off))
        in_cone.append(sum(o <= a and math.hypot(vx - ox, vy - oy) <= robot.sonar.range_max
                           for o, (vx, vy) in zip(off, verts, strict=True)))
    return len(near), float(np.mean(counts)), len(verts), float(np.mean(in_wedge)), float(np.mean(in_cone))


#: transcendental calls of the controller's period per robot, counted in design/stack/_*kernels.py: eq. (18)'s three
#: arcsines, the law's and the filter's sines and cosines of phi (5), odometry's (2), the avoidance's bearings and
#: rotations of its remembered points and gaps (about 10)
_CONTROLLER_TRIG = 20


def _cost_per_robot_step(robot, scenario, n_sub: int) -> tuple[float, float, float, str]:
    """The arithmetic one robot-step needs, counted from the map and the firing schedule: ``(flops, sin/cos calls,
    hypot/atan2 calls, how)``.

    Flops. Ray cast: the per-robot cull (4 per map segment, 12 per segment within reach), per fired transducer the
    wedge test (12 per segment within reach), its rays x (11 per edge in the cone's wedge + 15 per circle), and the
    vertices (8 x 2 per segment within reach); plant: sub-steps x 40 (unicycle, acceleration limits, encoders);
    controller: 600 (sonar states, Table 1, 2x2 filter, gate, avoidance, law).
    Transcendentals (``sim/_kernels.py``): per robot the cull's distances (2 per fired transducer, 1 per vertex within
    reach) and the cone's half-angle (3); per fired transducer its pose and axis (4 sin/cos), each ray's direction
    (2 sin/cos), a distance per vertex in the wedge and a bearing per vertex in the cone; the plant's 3 sin/cos per
    sub-step; the controller's :data:`_CONTROLLER_TRIG`.
    A model, not a measurement: what the kernels' algorithm costs without overheads (culling included, so a faster
    algorithm does not pass for a better use of the machine).
    """
    from corridornav.sim.sonar import SonarModel, SonarOptions

    sm = SonarModel(robot.sonar, SonarOptions(), robot.dt, n_sub)
    fired = float(np.mean([len(sm.schedule(k)[0]) for k in range(64)]))
    n_seg, n_wedge, n_vert, v_wedge, v_cone = _in_cone(robot, scenario, robot.sonar.range_max + 0.5)
    n_circ = len(scenario.circles)
    rays = int(SonarOptions().n_rays)
    cull = 4 * len(scenario.segments) + 12 * n_seg
    cast = cull + fired * (12 * n_seg + rays * (11 * n_wedge + 15 * n_circ) + 8 * 2 * n_seg)
    flops = cast + 40 * n_sub + 600
    trig = 3 + fired * (4 + 2 * rays) + 3 * n_sub + _CONTROLLER_TRIG
    polar = 2 * fired + n_vert + fired * (v_wedge + v_cone)
    return flops, trig, polar, (f"{fired:.1f} transducers x {rays} rays x {n_wedge:.1f} edges in the cone's wedge of "
                                f"{n_seg} segments in reach + {n_circ} circles, {v_cone:.1f} of {n_vert} vertices in "
                                f"the cone, {n_sub} plant sub-steps, controller")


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


def _irsim_world(scenario, robot, beams: int) -> str:
    """An IR-SIM world file (YAML) of ``scenario``: its wall segments as line strings, one differential-drive robot of
    the footprint's bounding box at the start pose with a 360 deg ``beams``-beam 2D lidar to the sonar's range."""
    x0, y0, x1, y1 = scenario.bounds
    foot = np.asarray(robot.footprint)
    length, width = float(np.ptp(foot[:, 0])), float(np.ptp(foot[:, 1]))
    sx, sy, sth = (float(v) for v in scenario.start)
    lines = ["world:", f"  height: {y1 - y0 + 2:.3f}", f"  width: {x1 - x0 + 2:.3f}", f"  step_time: {robot.dt}",
             f"  offset: [{x0 - 1:.3f}, {y0 - 1:.3f}]", "  collision_mode: 'stop'", "robot:",
             "  - kinematics: {name: 'diff'}", f"    shape: {{name: 'rectangle', length: {length:.3f}, width: {width:.3f}}}",
             f"    state: [{sx}, {sy}, {sth}]", f"    vel_max: [{robot.wheel_speed_max}, 3.0]", "    sensors:",
             "      - name: 'lidar2d'", f"        range_min: {robot.sonar.range_min}",
             f"        range_max: {robot.sonar.range_max}", f"        angle_range: {2 * math.pi!r}",
             f"        number: {beams}", "        noise: False", "obstacle:"]
    for s in np.asarray(scenario.segments).tolist():
        lines += [f"  - shape: {{name: 'linestring', vertices: [[{s[0]!r}, {s[1]!r}], [{s[2]!r}, {s[3]!r}]]}}",
                  "    state: [0, 0, 0]"]
    return "\n".join(lines) + "\n"


def _irsim_step(scenario, robot, beams: int = 16, steps: int = 200) -> tuple[float, str] | None:
    """IR-SIM's step of one robot in ``scenario`` (s, best of 3 runs of ``steps`` steps at 0.3 m/s straight ahead)
    and its version; None where ``ir-sim`` is not installed. Headless: no figure, no window."""
    import contextlib
    import tempfile

    os.environ.setdefault("MPLBACKEND", "Agg")  # this process only draws nothing; IR-SIM probes GUI backends on import
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            import irsim
    except ImportError:
        return None
    best = math.inf
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "corridor.yaml")
        with open(path, "w") as fh:
            fh.write(_irsim_world(scenario, robot, beams))
        for _ in range(3):
            env = irsim.make(path, headless=True, log_level="WARNING")
            action = np.array([[0.3], [0.0]])
            for _ in range(5):  # first steps build caches
                env.step(action)
            t0 = time.perf_counter()
            for _ in range(steps):
                env.step(action)
            best = min(best, (time.perf_counter() - t0) / steps)
            env.end(0)
    return best, irsim.__version__


class _ConstantCommand:
    """A controller that costs nothing: 0.3 m/s straight ahead (the simulator's own share of a period)."""

    def reset(self, n, initial_state=None):
        from corridornav.design.stack.interface import Command

        self._cmd = Command(u=np.full(n, 0.3), omega=np.zeros(n), saturated=np.zeros(n, dtype=bool), info={})

    def step(self, obs):
        return self._cmd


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
    flops, trig, polar, how = _cost_per_robot_step(r, sc, 10)
    peak = _flop_rate()
    trig_rate, polar_rate = _transcendental_rates()
    limit = 1.0 / (flops / peak + trig / trig_rate + polar / polar_rate)
    print("0. issue 12 targets (estimated-state stack: the deployed Controller, estimator + avoidance + law)")
    print(f"   N = {N}, paper-corridor-clear, {dur:g} s (best of 2): {rate:,.0f} robot-steps/s (goal >= 500,000)")
    print(f"   machine limit (estimate, all {os.cpu_count()} cores, rates measured now): {flops:,.0f} flops at "
          f"{peak / 1e9:.1f} GFLOP/s + {trig:.0f} sin/cos at {trig_rate / 1e6:,.0f}M/s + {polar:.0f} hypot/atan2 at "
          f"{polar_rate / 1e6:,.0f}M/s per robot-step ({how}) = {limit:,.0f} robot-steps/s; "
          f"ratio {rate / limit:.0%} (goal >= 60 %; the flops alone would allow {peak / flops:,.0f})")
    simulate(sc, r, g, duration=1.0)
    t1, res = _t(lambda: simulate(sc, r, g, seed=0), repeat=3)
    per1 = t1 / len(res.t)
    print(f"   N = 1: {per1 * 1e6:.0f} us per period ({len(res.t)} periods in {t1:.3f} s, best of 3; "
          f"goal <= 60 us)")
    const = lambda *_: _ConstantCommand()  # noqa: E731
    simulate(sc, r, g, controller=const, duration=1.0)
    t0c, res0 = _t(lambda: simulate(sc, r, g, seed=0, controller=const, duration=40.0), repeat=5)
    per0 = t0c / len(res0.t)
    print(f"   N = 1 with a constant command (the simulator alone: plant, sonar ring, odometry, noise, recording): "
          f"{per0 * 1e6:.0f} us per period ({len(res0.t)} periods, best of 5)")
    t_cli, rc = _cli_after_jit()
    print(f"   `corridornav simulate --scenario paper-corridor` in-process after the JIT: {t_cli:.3f} s (exit {rc}; "
          f"goal < 0.2 s)")
    m = 5 if quick else 20
    t_loop, steps_loop = _naive_loop(sc, r, g, list(range(m)), starts[:m], dur)
    per_loop, per_batch = t_loop / steps_loop, t_b / steps
    print(f"   naive per-robot Python loop of single runs ({m} robots): {1 / per_loop:,.0f} robot-steps/s -> "
          f"the batch is {per_loop / per_batch:.0f}x faster per robot-step")
    ir = _irsim_step(sc, r)
    if ir is None:
        print("   IR-SIM: skipped (not installed; `pip install -e '.[bench]'` or `pip install ir-sim` to compare)")
    else:
        t_ir, version = ir
        print(f"   IR-SIM {version}: {t_ir * 1e6:.0f} us per step (one diff-drive robot, a 16-beam 360 deg 2D lidar to "
              f"{r.sonar.range_max:g} m, the map's {len(sc.segments)} wall segments as line strings, step {r.dt:g} s, "
              f"collision mode stop, headless) -> corridornav's N = 1 period is {t_ir / per1:.1f}x faster with the "
              f"estimated-state controller (goal >= 10x), {t_ir / per0:.1f}x with a constant command")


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
