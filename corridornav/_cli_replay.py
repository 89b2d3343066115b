"""``corridornav replay``: the deployed controller over a recorded log (CSV or ROS 1 / ROS 2 bag)."""

from __future__ import annotations

import argparse
import math
from typing import Any

__all__ = ["register"]

#: = ``corridornav.sim.logs.RANGE_TOPIC`` / ``CLOUD_TOPIC`` / ``ODOM_TOPIC`` (tests/test_imports.py checks): importing
#: ``corridornav.sim`` to build the parser would load the simulator and the controller stack (scipy.stats, numba) on
#: every ``corridornav --help``.
RANGE_TOPIC = "/sonar_{i}"
CLOUD_TOPIC = "/RosAria/sonar"
ODOM_TOPIC = "/RosAria/pose"


def _state(text: str) -> tuple[float, float]:
    try:
        x, p = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--initial-state: expected 'X_M,PHI_DEG' such as '0.1,5', got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(p)):
        raise argparse.ArgumentTypeError(f"--initial-state: expected finite numbers, got {text!r}")
    return x, math.radians(p)


def _cmd_replay(args: argparse.Namespace) -> int:
    from corridornav.analysis import load_gains
    from corridornav.analysis.jsonio import write_json
    from corridornav.design import load_robot
    from corridornav.sim.logs import read_log
    from corridornav.sim.replay import plot_replay, replay

    from ._cli_common import EXIT_OK

    robot = load_robot(args.robot)
    gains = load_gains(args.gains)
    log = read_log(args.log, robot, range_topic=args.range_topic, cloud_topic=args.cloud_topic, odom_topic=args.odom_topic,
                   period=args.period)
    res = replay(log, robot, gains, mode=args.mode, d_wall=args.d_wall, initial_state=args.initial_state)
    s = res.summary
    print(f"corridornav replay: {log.source}, robot {robot.name!r}, gains {gains.name!r}, mode {args.mode}")
    print(f"sonar: {log.sonar}; odometry: {log.odometry}")
    if s["sonar_only"]:
        print("no odometry in the log: the sonar-only estimator (the latest valid sonar state, held) fed the law")
    else:
        print("estimator: sonar + odometry information filter with the fuzzy covariances (eqs. 19-28)")
    d = s["duration"]
    print(f"{s['periods']} periods, {d:.2f} s; valid sonar (both states) {s['sonar_valid_time']:.2f} s "
          f"({100 * s['sonar_valid_time'] / d:.0f} %); in avoidance {s['avoidance_time']:.2f} s; obstacle in the lane "
          f"{s['obstacle_time']:.2f} s")
    print(f"max |omega| commanded {s['max_abs_omega_command']:.4f} rad/s against omega_max {s['omega_max']:.4f} rad/s: "
          f"within the limit in {100 * s['omega_within_limit']:.1f} % of the periods; saturated in "
          f"{100 * s['saturated_fraction']:.1f} %")
    if args.plot:
        plot_replay(res, args.plot)
        print(f"wrote {args.plot}")
    if args.json:
        write_json(args.json, res.to_dict(), indent=1)
        print(f"wrote {args.json}")
    return EXIT_OK


def register(sub: Any) -> None:
    """Add the ``replay`` subcommand."""
    from ._cli_common import positive as _positive

    r = sub.add_parser("replay", help="run the deployed controller over a recorded log (CSV or ROS bag); exit 2 on a bad log")
    r.add_argument("log", help="a CSV log (see docs/replay.md), a ROS 2 bag (directory, .db3, .mcap) or a ROS 1 .bag")
    r.add_argument("--robot", default="pioneer-2dx", help="built-in robot name or TOML path (default: pioneer-2dx)")
    r.add_argument("--gains", default="paper", help="built-in gain set name or TOML path (default: paper)")
    r.add_argument("--mode", choices=("corridor", "wall-left", "wall-right"), default="corridor", help="default: corridor")
    r.add_argument("--d-wall", type=_positive("--d-wall"), default=None, help="desired wall distance in m (wall modes)")
    r.add_argument("--initial-state", type=_state, default=None, metavar="X_M,PHI_DEG",
                   help="prior guess of (x_tilde, phi) (default 0,0)")
    r.add_argument("--range-topic", default=RANGE_TOPIC, help=f"sensor_msgs/Range topic per transducer, {{i}} the index "
                   f"(default {RANGE_TOPIC})")
    r.add_argument("--cloud-topic", default=CLOUD_TOPIC, help=f"PointCloud / PointCloud2 of the ring (default {CLOUD_TOPIC}, "
                   "as RosAria); used when present")
    r.add_argument("--odom-topic", default=ODOM_TOPIC, help=f"nav_msgs/Odometry topic (default {ODOM_TOPIC})")
    r.add_argument("--period", type=_positive("--period"), default=None, help="control period of a bag's replay in s "
                   "(default: the robot's dt)")
    r.add_argument("--plot", metavar="PNG", help="write the estimated states and commands (the paper's Figs. 9 / 11)")
    r.add_argument("--json", metavar="PATH", help="write the summary and every trace as JSON")
    r.set_defaults(func=_cmd_replay)
