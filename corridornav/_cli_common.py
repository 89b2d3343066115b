"""What every ``corridornav`` subcommand module shares: exit codes, argument converters, the claims table.

It imports nothing of the CLI, so :mod:`corridornav.cli` and the subcommand modules (``_cli_sim``,
``_cli_tune``, ``_cli_design``) import it and not each other.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["EXIT_FAIL", "EXIT_INPUT", "EXIT_OK", "claim_progress", "count", "envelope", "fmt_margin", "positive",
           "print_claims", "probability", "scheduler_address", "verdict_line"]

#: Exit status: success (every claim holds / no collision), a claim fails (a run collides, a design is
#: infeasible), bad input.
EXIT_OK, EXIT_FAIL, EXIT_INPUT = 0, 1, 2


def envelope(text: str) -> tuple[float, float]:
    """``--envelope X_M,PHI_DEG`` as ``(x_tilde m, phi rad)``.

    Examples
    --------
    >>> x, phi = envelope("0.45,10")
    >>> x, round(phi, 6)
    (0.45, 0.174533)
    """
    try:
        x, p = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--envelope: expected 'X_M,PHI_DEG' such as '0.45,10', got {text!r}") from None
    if not (x >= 0 and p >= 0 and math.isfinite(x) and math.isfinite(p)):
        raise argparse.ArgumentTypeError(f"--envelope: expected non-negative numbers, got {text!r}")
    return x, math.radians(p)


def positive(name: str) -> Callable[[str], float]:
    """An argparse converter to a positive finite float; errors name the option ``name``."""
    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a positive number, got {text!r}") from None
        if not (v > 0 and math.isfinite(v)):
            raise argparse.ArgumentTypeError(f"{name}: expected a positive number, got {text!r}")
        return v

    return conv


def fmt_margin(m: Any) -> str:
    """A claim's margin for a table: ``-`` for none, signed 4 significant digits.

    Examples
    --------
    >>> fmt_margin(None), fmt_margin(0.0071976), fmt_margin(float("-inf"))
    ('-', '+0.007198', '-inf')
    """
    if m is None:
        return "-"
    if isinstance(m, float) and not math.isfinite(m):
        return str(m)
    return f"{m:+.4g}"


def count(name: str, minimum: int = 0, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse converter to an integer in ``[minimum, maximum]``; errors name the option ``name``."""
    top = f" and at most {maximum}" if maximum is not None else ""

    def conv(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or v < minimum or (maximum is not None and v > maximum):
            raise argparse.ArgumentTypeError(f"{name}: expected an integer of at least {minimum}{top}, got {text!r}")
        return v

    return conv


def probability(name: str) -> Callable[[str], float]:
    """An argparse converter to a probability in ``(0, 1)``; errors name the option ``name``."""
    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not 0 < v < 1:
            raise argparse.ArgumentTypeError(f"{name}: expected a probability in (0, 1), got {text!r}")
        return v

    return conv


def scheduler_address(text: str) -> str:
    """``--scheduler tcp://HOST:PORT``, checked for its form (reaching it is the executor's job).

    Examples
    --------
    >>> scheduler_address("tcp://127.0.0.1:8786")
    'tcp://127.0.0.1:8786'
    """
    import re

    m = re.match(r"^(tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(\d{1,5})$", text)
    if m is None or not 0 < int(m.group(3)) < 65536:
        raise argparse.ArgumentTypeError(f"--scheduler: expected a Dask scheduler address tcp://HOST:PORT (e.g. "
                                         f"tcp://127.0.0.1:8786), got {text!r}")
    return text


def print_claims(claims: Sequence[Any], out: Any = None) -> None:
    """A fixed-width table of claims (holds / FAILS / UNDECIDED), then the detail of each that does not hold."""
    from corridornav.analysis.jsonio import dumps_json

    out = sys.stdout if out is None else out
    w = max(len(c.id) for c in claims)
    out.write(f"{'claim':<{w}}  {'verdict':<9}  {'margin':>10}  method\n")
    out.write(f"{'-' * w}  {'-' * 9}  {'-' * 10}  {'-' * 40}\n")
    for c in claims:
        verdict = getattr(c, "verdict", "holds" if c.holds else "fails")
        shown = {"fails": "FAILS", "undecided": "UNDECIDED"}.get(verdict, verdict)
        if verdict == "fails" and not getattr(c, "required", True):
            shown = "fails*"
        out.write(f"{c.id:<{w}}  {shown:<9}  {fmt_margin(c.margin):>10}  {c.method}\n")
    if any(not c.holds and not getattr(c, "required", True) for c in claims):
        out.write("(* a sufficient condition that a stronger proof supersedes: reported, not required)\n")
    for c in (c for c in claims if not c.holds):
        shown = "UNDECIDED" if getattr(c, "undecided", False) else "FAILS" if getattr(c, "required", True) else "fails*"
        out.write(f"\n{shown} {c.id}: {c.statement}\n  {c.detail}\n")
        if c.counterexample:
            out.write(f"  counterexample: {dumps_json(c.counterexample, indent=None).rstrip()}\n")


def verdict_line(claims: Sequence[Any]) -> str:
    """The last line of ``verify`` and ``design``: all hold, some fail, or some undecided (none fail)."""
    required = [c for c in claims if getattr(c, "required", True)]
    if all(c.holds for c in required):
        return "all claims hold" if len(required) == len(claims) else "all required claims hold"
    if any(not c.holds and not getattr(c, "undecided", False) for c in required):
        return "some claims FAIL"
    return "some claims are UNDECIDED (a check ran out of its budget); none fails"


def claim_progress(stream: Any) -> Callable[[str], None] | None:
    """On a terminal, the claim being checked (verify takes seconds); nothing when the stream is a file or a pipe."""
    if not (hasattr(stream, "isatty") and stream.isatty()):
        return None

    def show(claim_id: str) -> None:
        stream.write(f"\r\033[Kchecking {claim_id} ...")
        stream.flush()

    return show
