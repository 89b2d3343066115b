"""Per-step cost of the controller stack (estimator + law + avoidance + saturation).

Measures, in the same run:

- one robot: ``Controller.step`` for N = 1, against the bare law (``TrueStateController``);
- a batch of N robots (default 1000): one vectorised ``Controller.step`` against the naive peer, a
  Python loop over N single-robot controllers doing the same work.

- each compiled kernel of the stack (``design/stack/_kernels.py``) against the numpy reference it replaced, at
  N = 1 and N = 1000 (the call overhead the kernels remove, and their cost on a batch);
- ``Estimator.step`` compiled (one numba kernel per period, ``design/stack/_estimator_kernels.py``) against its numpy
  reference (``EstimatorSettings(backend="reference")``) on the same observations, at N = 1 and N = 1000;
- ``Avoidance.step`` compiled (numba stages, ``design/stack/_avoidance_kernels.py``) against its numpy reference
  (``AvoidanceSettings(backend="reference")``): its time per period and its share of ``Controller.step``, at N = 1
  and N = 1000.

Prints microseconds per robot-step and the ratios. Usage::

    python benchmarks/bench_controller.py [--n 1000] [--steps 200] [--kernels]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from corridornav.analysis import load_gains
from corridornav.design import Observation, TrueStateController, load_robot
from corridornav.design.stack.controller import Controller


def _observations(n: int, steps: int, rng: np.random.Generator, n_sonar: int) -> list[Observation]:
    obs = []
    for k in range(steps):
        r = rng.uniform(0.3, 5.0, (n, n_sonar))
        r[:, [0, 15]] = 0.56 + 0.01 * rng.standard_normal((n, 2))
        r[:, [7, 8]] = 0.56 + 0.01 * rng.standard_normal((n, 2))
        r[:, 3] = np.where(rng.random(n) < 0.2, 0.6, 5.0)  # sometimes an obstacle ahead
        fresh = rng.random((n, n_sonar)) < 0.3
        wheels = 0.3 + 0.01 * rng.standard_normal((n, 2))
        obs.append(Observation(t=0.1 * k, ranges=r, fresh=fresh, wheel_speeds=wheels, true_state=np.zeros((n, 2))))
    return obs


def _slice(o: Observation, j: int) -> Observation:
    return Observation(t=o.t, ranges=o.ranges[j:j + 1], fresh=o.fresh[j:j + 1], wheel_speeds=o.wheel_speeds[j:j + 1],
                       true_state=o.true_state[j:j + 1])


def _time(fn, repeat: int = 3) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _per_call(fn, reps: int) -> float:
    """Best of 5 of the mean time of ``reps`` calls, s."""
    fn()
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        best = min(best, (time.perf_counter() - t0) / reps)
    return best


def _kernel_pairs(n: int, rng: np.random.Generator, robot, gains) -> dict:
    """``{name: (kernel call, numpy reference call)}`` on random inputs of N robots."""
    from corridornav.analysis.law import commands
    from corridornav.design.stack import information_filter as inf
    from corridornav.design.stack import odometry as od
    from corridornav.design.stack.controller import Controller
    from corridornav.design.stack.fuzzy import FuzzyCovariance

    fz = FuzzyCovariance()
    ctl = Controller(gains, robot)
    A = rng.standard_normal((n, 2, 2))
    S = A @ A.transpose(0, 2, 1) + 0.1 * np.eye(2)
    y, Y = inf.info_from_state(rng.standard_normal((n, 2)), S)
    F, Q = np.eye(2) + 0.1 * rng.standard_normal((n, 2, 2)), 0.01 * S
    x2, z, m = rng.standard_normal((n, 2)), rng.standard_normal((n, 2)), rng.random((n, 2)) < 0.7
    phi, u, w = rng.uniform(-1, 1, n), rng.uniform(0, 0.5, n), rng.uniform(-1, 1, n)
    x, d = x2[:, 0].copy(), 0.05 * phi
    wheels = rng.uniform(0, 0.5, (n, 2))
    return {
        "predict_information (eq. 24)": (lambda: inf.predict_information(y, Y, F, Q, x2),
                                         lambda: inf._predict_information_reference(y, Y, F, Q, x2)),
        "observation_information (eq. 26)": (lambda: inf.observation_information(z, S, mask=m),
                                             lambda: inf._observation_information_reference(z, S, mask=m)),
        "state_from_info": (lambda: inf.state_from_info(y, Y), lambda: inf._state_from_info_reference(y, Y)),
        "fuzzy Table 1": (lambda: fz(u, d), lambda: fz.reference(u, d)),
        "odometry_step (eq. 20)": (lambda: od.odometry_step(x, phi, u, w, 0.1),
                                   lambda: od.odometry_step_reference(x, phi, u, w, 0.1)),
        "odometry_jacobian": (lambda: od.odometry_jacobian(phi, u, w, 0.1),
                              lambda: od.odometry_jacobian_reference(phi, u, w, 0.1)),
        "odometry_noise": (lambda: od.odometry_noise(phi, wheels, 0.1, robot),
                           lambda: od.odometry_noise_reference(phi, wheels, 0.1, robot)),
        "law (eqs. 3, 7, 9)": (lambda: ctl._law(x2), lambda: commands(x2[:, 0], x2[:, 1], gains)),
    }


def bench_kernels(robot, gains) -> None:
    """Each compiled kernel against its numpy reference (the oracle the tests compare it with)."""
    rng = np.random.default_rng(3)
    print("compiled kernel vs numpy reference (us per call, best of 5):")
    for n in (1, 1000):
        reps = 2000 if n == 1 else 200
        print(f"  N = {n}:")
        for name, (kern, ref) in _kernel_pairs(n, rng, robot, gains).items():
            tk, tr = _per_call(kern, reps), _per_call(ref, reps)
            print(f"    {name:34s} kernel {tk * 1e6:8.2f}  numpy {tr * 1e6:8.2f}  -> {tr / tk:5.1f}x")


def bench_estimator(robot, steps: int) -> None:
    """``Estimator.step`` compiled against its numpy reference, us per period (best of 3 runs of ``steps`` periods)."""
    from corridornav.design.stack.estimator import Estimator, EstimatorSettings

    rng = np.random.default_rng(4)
    print("Estimator.step, compiled vs numpy reference (us per period, best of 3):")
    for n in (1, 1000):
        obs = _observations(n, steps if n == 1 else max(10, steps // 4), rng, robot.sonar.n)
        per = {}
        for backend in ("compiled", "reference"):
            est = Estimator(robot, settings=EstimatorSettings(backend=backend))

            def run(est=est, obs=obs, n=n):
                est.reset(n)
                for o in obs:
                    est.step(o)

            run()  # JIT / cache load
            per[backend] = _time(run) / len(obs)
        print(f"  N = {n:4d}: compiled {per['compiled'] * 1e6:9.1f}  numpy {per['reference'] * 1e6:9.1f}  -> "
              f"{per['reference'] / per['compiled']:5.1f}x")


def bench_avoidance(gains, robot, steps: int) -> None:
    """``Controller.step`` with the avoidance compiled and with its numpy reference: the avoidance's time and share."""
    from corridornav.design.stack.avoidance import AvoidanceSettings

    rng = np.random.default_rng(5)
    print("Avoidance.step in Controller.step, compiled vs numpy reference (us per period, best of 3):")
    for n in (1, 1000):
        obs = _observations(n, steps if n == 1 else max(10, steps // 4), rng, robot.sonar.n)
        per = {}
        for backend in ("compiled", "reference"):
            ctl = Controller(gains, robot, avoidance=AvoidanceSettings(backend=backend))
            spent = [0.0]
            inner = ctl.avoid.step

            def timed(*a, inner=inner, spent=spent, **kw):
                t0 = time.perf_counter()
                out = inner(*a, **kw)
                spent[0] += time.perf_counter() - t0
                return out

            ctl.avoid.step = timed  # type: ignore[method-assign]

            def run(ctl=ctl, obs=obs, n=n, spent=spent):
                spent[0] = 0.0
                ctl.reset(n)
                for o in obs:
                    ctl.step(o)
                return spent[0]

            run()  # JIT / cache load
            best = (np.inf, 0.0)
            for _ in range(3):
                t0 = time.perf_counter()
                av = run()
                best = min(best, (time.perf_counter() - t0, av))
            per[backend] = (best[0] / len(obs), best[1] / len(obs))
        (tc, ac), (tr, ar) = per["compiled"], per["reference"]
        print(f"  N = {n:4d}: Controller.step {tc * 1e6:9.1f} (avoidance {ac * 1e6:7.1f}, {ac / tc:4.0%})  with the numpy "
              f"avoidance {tr * 1e6:9.1f} (avoidance {ar * 1e6:7.1f}, {ar / tr:4.0%})  -> avoidance {ar / ac:5.1f}x")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="robots in the batch")
    ap.add_argument("--steps", type=int, default=200, help="steps per timing")
    ap.add_argument("--loop-robots", type=int, default=100, help="robots timed in the naive loop (scaled to --n)")
    ap.add_argument("--kernels", action="store_true",
                    help="only the kernels, the estimator's and the avoidance's periods against numpy")
    args = ap.parse_args(argv)
    gains, robot = load_gains("paper"), load_robot("pioneer-2dx")
    bench_kernels(robot, gains)
    bench_estimator(robot, args.steps)
    bench_avoidance(gains, robot, args.steps)
    if args.kernels:
        return
    rng = np.random.default_rng(0)

    # --- single robot
    obs1 = _observations(1, args.steps, rng, robot.sonar.n)

    def run(ctl, obs):
        ctl.reset(obs[0].ranges.shape[0])
        for o in obs:
            ctl.step(o)

    t_ctl1 = _time(lambda: run(Controller(gains, robot), obs1)) / args.steps
    t_law1 = _time(lambda: run(TrueStateController(gains, robot), obs1)) / args.steps
    print(f"single robot: Controller.step {t_ctl1 * 1e6:8.1f} us/step; bare law (TrueStateController) {t_law1 * 1e6:6.1f} "
          f"us/step; "
          f"ratio {t_ctl1 / t_law1:.1f}x; control period {robot.dt * 1e3:.0f} ms -> {t_ctl1 / robot.dt:.2%} of a period")

    # --- batch
    steps_b = max(10, args.steps // 4)
    obsN = _observations(args.n, steps_b, rng, robot.sonar.n)
    t_batch = _time(lambda: run(Controller(gains, robot), obsN)) / steps_b
    m = min(args.loop_robots, args.n)
    singles = [Controller(gains, robot) for _ in range(m)]
    sliced = [[_slice(o, j) for o in obsN] for j in range(m)]

    def loop():
        for c in singles:
            c.reset(1)
        for k in range(steps_b):
            for j, c in enumerate(singles):
                c.step(sliced[j][k])

    t_loop = _time(loop, repeat=1) / steps_b * (args.n / m)
    print(f"batch N={args.n}: vectorised {t_batch * 1e3:8.2f} ms/step ({t_batch / args.n * 1e6:.2f} us/robot-step); "
          f"naive Python loop peer {t_loop * 1e3:8.1f} ms/step ({t_loop / args.n * 1e6:.1f} us/robot-step, timed on {m} robots); "
          f"speed-up {t_loop / t_batch:.0f}x")


if __name__ == "__main__":
    main()
