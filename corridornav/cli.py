"""The ``corridornav`` command line. No logic of its own: it parses, calls the layers, prints.

Exit status: 0 success (every claim holds / no collision), 1 a claim fails (or a run collides,
a design is infeasible), 2 bad input.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import NoReturn

from . import _cli_campaign, _cli_design, _cli_export, _cli_replay, _cli_sim, _cli_tune
from ._cli_common import EXIT_FAIL, EXIT_INPUT, EXIT_OK, claim_progress, count, print_claims, probability, verdict_line
from ._cli_common import envelope as _envelope
from ._cli_common import positive as _positive
from ._version import __version__

__all__ = ["EXIT_FAIL", "EXIT_INPUT", "EXIT_OK", "build_parser", "main", "print_claims"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # argparse exits 2 on usage errors, as we want
        self.print_usage(sys.stderr)
        self.exit(EXIT_INPUT, f"corridornav: error: {message}\n")


def _cmd_verify(args: argparse.Namespace) -> int:
    from corridornav.analysis import load_gains
    from corridornav.analysis.jsonio import write_json
    from corridornav.design import load_robot
    from corridornav.verification import verify
    from corridornav.verification.outdir import check_output_file

    for flag, path in (("--json", args.json), ("--html", args.html), ("--md", args.md)):
        check_output_file(path, f"verify {flag}", suffixes={"--json": (".json",), "--html": (".html", ".htm"),
                                                               "--md": (".md",)}[flag])
    gains = load_gains(args.gains)
    robot = load_robot(args.robot)
    if gains.robot and gains.robot != robot.name:
        sys.stderr.write(f"corridornav: warning: gain set {gains.name!r} was designed for robot {gains.robot!r}, "
                         f"verifying on {robot.name!r}\n")
    spec = None
    if args.campaign:
        from corridornav.verification.campaign import campaign_spec_for_corridor

        spec = campaign_spec_for_corridor(robot, args.corridor_width, args.envelope, runs=args.campaign, seed=args.seed)
    report = verify(gains, robot, corridor_width=args.corridor_width, envelope=args.envelope, seed=args.seed,
                    campaign=spec, safety_target=args.safety_target,
                    progress=claim_progress(sys.stderr))
    if sys.stderr.isatty():
        sys.stderr.write("\r\033[K")
    print(f"corridornav verify: gains {gains.name!r} on robot {robot.name!r}, corridor {args.corridor_width:g} m "
          f"({report.meta['seconds']:.2f} s)\n")
    print_claims(report.claims)
    if args.json:
        write_json(args.json, report.to_dict())
        print(f"\nwrote {args.json}")
    if args.html or args.md:
        from corridornav.verification.report import build_document, write_report

        doc = build_document(report)
        for path in write_report(doc, html_path=args.html, md_path=args.md):
            print(f"wrote {path}")
    print(f"\n{verdict_line(report.claims)}")
    return EXIT_OK if report.all_hold else EXIT_FAIL


def _cmd_show(args: argparse.Namespace) -> int:
    from corridornav.analysis import gains_to_toml, load_gains
    from corridornav.analysis._io import resolve_source

    if args.kind == "gains":
        print(gains_to_toml(load_gains(args.name)), end="")
    else:
        from corridornav.design import load_robot

        load_robot(args.name)  # validates
        text, _ = resolve_source(args.name, "corridornav.design", "data/robots", "robot")
        print(text, end="")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``corridornav`` (subcommands register here)."""
    p = _Parser(prog="corridornav", description="Formal analysis, gain design and simulation for sonar-based corridor "
                "navigation and wall following (unicycle robots).")
    p.add_argument("--version", action="version", version=f"corridornav {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    v = sub.add_parser("verify", help="check every claim (proofs, bounds, certified region) for a gain set on a robot")
    v.add_argument("--robot", default="pioneer-2dx", help="built-in robot name or TOML path (default: pioneer-2dx)")
    v.add_argument("--gains", default="paper", help="built-in gain set name or TOML path (default: paper)")
    v.add_argument("--corridor-width", type=_positive("--corridor-width"), default=1.40,
                   help="corridor width in m (default 1.40)")
    v.add_argument("--envelope", type=_envelope, default=None, metavar="X_M,PHI_DEG",
                   help="initial-error envelope the certified region must cover, e.g. 0.3,5")
    v.add_argument("--seed", type=count("verify --seed"), default=0, help="seed of the random cross-checks (>= 0)")
    v.add_argument("--campaign", type=count("verify --campaign", 0, 5000), default=0, metavar="N",
                   help="also run a simulation campaign of N runs and check deployed_safety (>= 299 to show 1 %%)")
    v.add_argument("--safety-target", type=probability("verify --safety-target"), default=0.01, metavar="P",
                   help="largest per-run collision probability deployed_safety accepts (default 0.01)")
    v.add_argument("--json", metavar="PATH", help="write the claims as JSON")
    v.add_argument("--html", metavar="PATH", help="write the verification report as one self-contained HTML file")
    v.add_argument("--md", metavar="PATH", help="write the verification report as Markdown (figures beside it)")
    v.set_defaults(func=_cmd_verify)

    s = sub.add_parser("show", help="print a built-in gain set or robot as the TOML that --gains / --robot accept")
    s.add_argument("kind", choices=("gains", "robot"))
    s.add_argument("name")
    s.set_defaults(func=_cmd_show)
    for module in (_cli_sim, _cli_tune, _cli_design, _cli_export, _cli_replay, _cli_campaign):
        module.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``corridornav`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_INPUT
    try:
        return int(args.func(args))
    except (ValueError, TypeError, OSError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        sys.stderr.write(f"corridornav: error: {msg}\n")
        return EXIT_INPUT
    except KeyboardInterrupt:
        sys.stderr.write("corridornav: interrupted\n")
        return 130
