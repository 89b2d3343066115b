"""Sampled-data Lyapunov certificate (claim ``sampled_data_decrease``).

The controller runs at the robot's period ``dt`` with zero-order hold; one period is the exact map
``F = law.sampled_step`` (closed-form integration of eq. 2 with ``u`` and ``omega`` held). This module
decides, rigorously, whether ``V`` (eq. 5) decreases along ``F`` on the certified region
``D = {V <= c}`` (:func:`~corridornav.analysis.region.certify_region`) outside a small sublevel set
``{V <= eps}`` around the origin.

Legend: ``s = (x_tilde, phi)``; ``F^m`` is ``m`` periods; ``dV_m(s) = V(F^m(s)) - V(s)``;
``h(x) = k_x(x) x = dG/dx`` with ``G`` the integral term of V.

What is true, and why one step is not enough
--------------------------------------------
On the x-axis (``phi = 0, x != 0``) the continuous ``V' = -k_phi phi^2`` vanishes, and the hold adds
a positive higher-order term: expanding ``F`` in ``dt`` with ``w = -h(x) u`` (the held turn rate),

    dV_1(x, 0) = dt^4 w^2 (w^2/24 + h'(x) u^2/8) + O(dt^5) > 0,

so the one-step decrease is false for every ``dt > 0``. The module confirms such a state in arb
(its lower bound is > 0). Over two periods the heading error created in the first period is
penalised by ``-k_phi phi^2 dt`` in the second, which dominates; the certificate therefore looks for
the smallest ``m`` with ``dV_m < 0`` on ``{eps <= V <= c}`` and, separately, bounds the rise of V
within one period, ``dV_1 <= rho`` on ``D``. Together (finite-step Lyapunov theory):
every sampled trajectory that starts in ``{V <= c - (m-1) rho}`` stays in ``D`` (so keeps the
wall clearance and sonar validity of the certified region) and enters, in finite time, and then
never leaves, ``{V <= eps + (2m-1) rho}``.

How it is proved
----------------
Branch and bound over boxes of ``x >= 0`` (``F(-s) = -F(s)`` and ``V`` is even, so ``dV_m`` is even
and the half plane suffices). On each box ``B`` with centre ``c`` a second-order Taylor form is
enclosed in arb ball arithmetic (outward rounding): ``f(c)`` and ``grad f(c)`` at the point and the
Hessian over the box, all from forward-mode jets run through the same law code (:class:`Jet`).
The quadratic term in ``phi`` is maximised exactly (it is concave along the thin valley
``dV_m ~ -a (phi + kappa x)^2 - b x^2`` that makes naive and first-order forms undecidable). Where
an ``abs`` argument straddles 0 (the map crosses ``x = 0``) ``V`` is not twice differentiable
and a first-order mean-value (slope) form with the Clarke derivative ``[-1, 1]`` of ``abs`` is used.
A box is *proved* when its upper bound is below the target; a box centre whose arb value violates
the target is a rigorous counterexample; a box still undecided at the size / count limit makes
the claim fail. Nothing is sampled into the "holds".
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import flint
import numpy as np

from . import law
from .backend import ARB, NUMPY, Backend
from .claims import Claim
from .interval import ball, lower, upper
from .limits import Limits
from .linear import max_stable_dt, sampled_matrix
from .region import certify_region, x_extent

__all__ = [
    "Jet",
    "JET",
    "CertResult",
    "delta_v",
    "certify_below",
    "one_step_counterexample",
    "check_sampled_data_decrease",
]


class NonSmooth(Exception):
    """Raised by a second-order :class:`Jet` where the function is not twice differentiable on the box."""


# ----------------------------------------------------------------------------------------------
# Forward-mode jets over arb: value, gradient and (optionally) Hessian in two variables.
# ----------------------------------------------------------------------------------------------

_ZERO = flint.arb(0)
_ONE = flint.arb(1)


def _a(v: Any) -> flint.arb:
    return v if isinstance(v, flint.arb) else flint.arb(v)


class Jet:
    """Value, gradient and Hessian (in ``(x_tilde, phi)``) of an expression, as arb balls.

    Evaluated on a box, the gradient and Hessian enclose every derivative value over the box (by
    the chain rule in interval arithmetic), which is what the mean-value and Taylor forms need.
    ``h`` is ``None`` for a first-order jet. ``h = (h_xx, h_xp, h_pp)``.
    """

    __slots__ = ("v", "g", "h")

    def __init__(self, v: flint.arb, g: tuple[flint.arb, flint.arb], h: tuple[flint.arb, flint.arb, flint.arb] | None) -> None:
        self.v, self.g, self.h = v, g, h

    @staticmethod
    def variable(value: flint.arb, index: int, order: int) -> "Jet":
        g = (_ONE, _ZERO) if index == 0 else (_ZERO, _ONE)
        return Jet(value, g, (_ZERO, _ZERO, _ZERO) if order == 2 else None)

    # arithmetic ---------------------------------------------------------------------------
    def _lift(self, o: Any) -> "Jet":
        if isinstance(o, Jet):
            return o
        return Jet(_a(o), (_ZERO, _ZERO), None if self.h is None else (_ZERO, _ZERO, _ZERO))

    def __add__(self, o: Any) -> "Jet":
        if not isinstance(o, Jet):
            return Jet(self.v + _a(o), self.g, self.h)
        h = None if self.h is None else (self.h[0] + o.h[0], self.h[1] + o.h[1], self.h[2] + o.h[2])
        return Jet(self.v + o.v, (self.g[0] + o.g[0], self.g[1] + o.g[1]), h)

    __radd__ = __add__

    def __neg__(self) -> "Jet":
        h = None if self.h is None else (-self.h[0], -self.h[1], -self.h[2])
        return Jet(-self.v, (-self.g[0], -self.g[1]), h)

    def __sub__(self, o: Any) -> "Jet":
        return self + (-self._lift(o))

    def __rsub__(self, o: Any) -> "Jet":
        return (-self) + o

    def __mul__(self, o: Any) -> "Jet":
        if not isinstance(o, Jet):
            c = _a(o)
            h = None if self.h is None else (self.h[0] * c, self.h[1] * c, self.h[2] * c)
            return Jet(self.v * c, (self.g[0] * c, self.g[1] * c), h)
        a, b = self, o
        g = (a.v * b.g[0] + b.v * a.g[0], a.v * b.g[1] + b.v * a.g[1])
        h = None
        if a.h is not None:
            h = (
                a.v * b.h[0] + b.v * a.h[0] + 2 * a.g[0] * b.g[0],
                a.v * b.h[1] + b.v * a.h[1] + a.g[0] * b.g[1] + a.g[1] * b.g[0],
                a.v * b.h[2] + b.v * a.h[2] + 2 * a.g[1] * b.g[1],
            )
        return Jet(a.v * b.v, g, h)

    __rmul__ = __mul__

    def _unary(self, f0: flint.arb, f1: flint.arb, f2: flint.arb | None) -> "Jet":
        g0, g1 = self.g
        g = (f1 * g0, f1 * g1)
        h = None
        if self.h is not None:
            h = (f1 * self.h[0] + f2 * g0 * g0, f1 * self.h[1] + f2 * g0 * g1, f1 * self.h[2] + f2 * g1 * g1)
        return Jet(f0, g, h)

    def reciprocal(self) -> "Jet":
        r = 1 / self.v
        r2 = r * r
        return self._unary(r, -r2, None if self.h is None else 2 * r2 * r)

    def __truediv__(self, o: Any) -> "Jet":
        if not isinstance(o, Jet):
            return self * (1 / _a(o))
        return self * o.reciprocal()

    def __rtruediv__(self, o: Any) -> "Jet":
        return self.reciprocal() * _a(o)

    # elementary functions -------------------------------------------------------------------
    def sin(self) -> "Jet":
        s, c = self.v.sin(), self.v.cos()
        return self._unary(s, c, -s)

    def cos(self) -> "Jet":
        s, c = self.v.sin(), self.v.cos()
        return self._unary(c, -s, -c)

    def log1p(self) -> "Jet":
        r = 1 / (1 + self.v)
        return self._unary(self.v.log1p(), r, -r * r)

    def sinc(self) -> "Jet":
        t = self.v
        m = float(abs(t).upper())
        if m <= 1.0:
            # Alternating series with decreasing terms for |t| <= 1: the first omitted term bounds the rest.
            t2 = t * t
            d1 = -t / 3 + t * t2 / 30 + flint.arb(0, m**5 / 840)
            d2 = flint.arb(-1) / 3 + t2 / 10 + flint.arb(0, m**4 / 168)
        else:
            if lower(t) <= 0 <= upper(t):
                # sinc'(t) = -int_0^1 s sin(st) ds, sinc''(t) = -int_0^1 s^2 cos(st) ds
                d1, d2 = flint.arb(0, m / 3), flint.arb(0, 1.0 / 3)
            else:
                sc = t.sinc()
                d1 = (t.cos() - sc) / t
                d2 = -sc - 2 * d1 / t
        return self._unary(t.sinc(), d1, d2 if self.h is not None else None)

    def abs(self, tape: "_Tape | None" = None) -> "Jet":
        d = tape.sign(self) if tape is not None else (1 if lower(self.v) >= 0 else -1 if upper(self.v) <= 0 else 0)
        if d == 1:
            return self
        if d == -1:
            return -self
        # Clarke derivative of |.| on an interval containing 0: every slope lies in [-1, 1].
        if self.h is not None:
            raise NonSmooth("abs of an interval straddling 0 in a second-order jet without a tape")
        return self._unary(abs(self.v), flint.arb(0, 1), None)

    def maximum(self, o: Any, tape: "_Tape | None" = None) -> "Jet":
        o = self._lift(o)
        d = tape.larger(self.v, o.v) if tape is not None else (
            0 if lower(self.v) > upper(o.v) else 1 if lower(o.v) > upper(self.v) else -1)
        if d == 0:
            return self
        if d == 1:
            return o
        return (self + o + (self - o).abs()) * 0.5


class _Tape:
    """Branch decisions of ``abs`` and ``max`` along one evaluation of a piecewise-smooth function.

    On a box where an ``abs`` argument straddles 0, ``f`` equals, at every point, one of the smooth
    functions obtained by fixing the sign of that argument (the point's own sign). Enumerating the
    choices (``forced``) and bounding each smooth branch over the whole box bounds ``f``. ``replay``
    re-runs the same branch at the box centre (the Taylor form needs the branch's own value and
    gradient there).
    """

    def __init__(self, forced: list[int] | None = None, replay: list[int] | None = None,
                 known: tuple[tuple["Jet", int], ...] = ()) -> None:
        self.forced = forced or []
        self.replay = replay
        self.decisions: list[int] = []
        self.open = 0  # number of straddling events met
        # sign already chosen for an expression (keyed by the object, kept alive here so ids stay
        # unique): the same expression gets the same sign, so only consistent branches are enumerated.
        self._signs: dict[int, tuple["Jet", int]] = {id(j): (j, d) for j, d in known}

    def _choose(self, definite: int | None) -> int:
        i = len(self.decisions)
        if self.replay is not None:
            d = self.replay[i]
        elif definite is not None:
            d = definite
        else:
            k = self.open
            self.open += 1
            d = self.forced[k] if k < len(self.forced) else None  # type: ignore[assignment]
            d = self._first if d is None else d
        self.decisions.append(d)
        return d

    _first = 1

    def sign(self, j: "Jet") -> int:
        if self.replay is not None:
            return self._choose(None)
        if id(j) in self._signs:
            d = self._signs[id(j)][1]
            self.decisions.append(d)
            return d
        v = j.v
        d = self._choose(1 if lower(v) >= 0 else -1 if upper(v) <= 0 else None)
        self._signs[id(j)] = (j, d)
        return d

    def larger(self, a: flint.arb, b: flint.arb) -> int:
        if self.replay is not None:
            return self._choose(None)
        d = 0 if lower(a) > upper(b) else 1 if lower(b) > upper(a) else None
        if d is None:
            i = self.open
            self.open += 1
            d = {1: 0, -1: 1}[self.forced[i]] if i < len(self.forced) else 0
        self.decisions.append(d)
        return d


def _lift_jet(x: Any) -> Any:
    return x if isinstance(x, Jet) else _a(x)


def jet_backend(tape: _Tape | None = None) -> Backend:
    """Backend of :class:`Jet` values (only the operations the law and V use), with optional branch tape."""

    def jabs(x: Any) -> Any:
        return x.abs(tape) if isinstance(x, Jet) else abs(_a(x))

    def jmax(a: Any, b: Any) -> Any:
        if isinstance(a, Jet):
            return a.maximum(b, tape)
        if isinstance(b, Jet):
            return b._lift(a).maximum(b, tape)
        return _a(a).max(_a(b))

    return Backend(
        name="jet",
        sin=lambda x: x.sin() if isinstance(x, Jet) else _a(x).sin(),
        cos=lambda x: x.cos() if isinstance(x, Jet) else _a(x).cos(),
        abs=jabs,
        log1p=lambda x: x.log1p() if isinstance(x, Jet) else _a(x).log1p(),
        sqrt=lambda x: _not_needed("sqrt"),
        asin=lambda x: _not_needed("asin"),
        sinc=lambda x: x.sinc() if isinstance(x, Jet) else _a(x).sinc(),
        maximum=jmax,
        pi=flint.arb.pi(),
    )


JET = jet_backend()
"""Backend of first-order :class:`Jet` values with Clarke derivatives at kinks."""


def _not_needed(name: str) -> Any:  # pragma: no cover - the law and V never call these
    raise NotImplementedError(f"JET backend: {name} is not implemented")


# ----------------------------------------------------------------------------------------------
# The function being certified
# ----------------------------------------------------------------------------------------------


def delta_v(x_tilde: Any, phi: Any, gains: Any, dt: float, m: int, xp: Backend) -> Any:
    """``V(F^m(s)) - V(s)`` with ``F`` = :func:`~corridornav.analysis.law.sampled_step`, in any backend."""
    x, p = x_tilde, phi
    for _ in range(m):
        x, p = law.sampled_step(x, p, gains, dt, xp)
    return law.lyapunov(x, p, gains, xp) - law.lyapunov(x_tilde, phi, gains, xp)


def _v_range(x0: float, x1: float, p0: float, p1: float, gains: Any) -> tuple[float, float]:
    """Rigorous bounds of V over a box (V is increasing in |x| and |phi|)."""
    A = ARB.get()
    xn = 0.0 if x0 <= 0 <= x1 else min(abs(x0), abs(x1))
    pn = 0.0 if p0 <= 0 <= p1 else min(abs(p0), abs(p1))
    lo = lower(law.lyapunov(flint.arb(xn), flint.arb(pn), gains, A))
    hi = upper(law.lyapunov(flint.arb(max(abs(x0), abs(x1))), flint.arb(max(abs(p0), abs(p1))), gains, A))
    return lo, hi


@dataclass(frozen=True)
class CertResult:
    """Outcome of :func:`certify_below`.

    Attributes
    ----------
    holds : bool
        Every box of the domain was proved (``f < target``).
    max_upper : float
        Largest rigorous upper bound of ``f`` over the proved boxes (``< target`` when ``holds``).
    boxes : int
        Boxes evaluated.
    proved, skipped : int
        Boxes proved by the Taylor/mean-value form; boxes outside the domain (``V > c`` or ``V < eps``).
    counterexample : dict or None
        A state with ``f >= target`` confirmed in arb (its lower bound), if one was found.
    undecided : dict or None
        The first box left undecided at the size or count limit, if any.
    """

    holds: bool
    max_upper: float
    boxes: int
    proved: int
    skipped: int
    counterexample: dict[str, Any] | None = None
    undecided: dict[str, Any] | None = None
    first_order_boxes: int = 0


_MAX_BRANCHES = 8


def _taylor_upper(f: Callable[[Any, Any, Backend], Any], x0: float, x1: float, p0: float, p1: float) -> tuple[float, float, float, int]:
    """Rigorous upper bound of ``f`` over the box, and the x/phi parts of its excess (for splitting).

    Second-order Taylor form per smooth branch (see :class:`_Tape`), maximised exactly along
    ``phi`` where the Hessian is negative there; first-order slope form when there are more than
    ``_MAX_BRANCHES`` branches. Returns ``(bound, cost_x, cost_p, order)``.
    """
    xc, pc = (x0 + x1) / 2, (p0 + p1) / 2
    # the centre is an exact float; the half-widths are rounded up so that centre +- half-width covers the box
    dx = flint.arb(upper((flint.arb(x1) - xc).max(flint.arb(xc) - x0)))
    dp = flint.arb(upper((flint.arb(p1) - pc).max(flint.arb(pc) - p0)))
    X, P = ball(x0, x1), ball(p0, p1)
    pending: list[list[int]] = [[]]
    branches = []
    while pending:
        forced = pending.pop()
        jx, jp = Jet.variable(X, 0, 2), Jet.variable(P, 1, 2)
        # the box's own sign of x and phi (the ball of [0, a] reaches slightly below 0)
        known = tuple((j, 1 if lo >= 0 else -1) for j, lo, hi in ((jx, x0, x1), (jp, p0, p1)) if lo >= 0 or hi <= 0)
        tape = _Tape(forced, known=known)
        jb = f(jx, jp, jet_backend(tape))
        for k in range(len(forced), tape.open):
            pending.append(forced + [1] * (k - len(forced)) + [-1])
        branches.append((jb, tape.decisions))
        if len(branches) + len(pending) > _MAX_BRANCHES:
            break
    if len(branches) + len(pending) > _MAX_BRANCHES or pending:
        jb = f(Jet.variable(X, 0, 1), Jet.variable(P, 1, 1), JET)
        jc = f(Jet.variable(flint.arb(xc), 0, 1), Jet.variable(flint.arb(pc), 1, 1), JET)
        cx, cp = abs(jb.g[0]) * dx, abs(jb.g[1]) * dp
        return upper(jc.v + cx + cp), upper(cx), upper(cp), 1
    ub, cost_x, cost_p = -math.inf, 0.0, 0.0
    half = flint.arb(0.5)
    for jb, decisions in branches:
        jc = f(Jet.variable(flint.arb(xc), 0, 1), Jet.variable(flint.arb(pc), 1, 1), jet_backend(_Tape(replay=decisions)))
        gx, gp = jc.g
        hxx, hxp, hpp = jb.h
        sx = abs(gx) * dx + half * (hxx.upper().max(_ZERO)) * dx * dx
        beta = abs(gp) + abs(hxp) * dx
        hpp_hi = hpp.upper()
        if hpp_hi < 0:
            amin = -hpp_hi / 2
            sp = (beta * beta / (4 * amin)).min(beta * dp)
        else:
            sp = beta * dp + half * hpp_hi * dp * dp
        ub = max(ub, upper(jc.v + sx + sp))
        cost_x = max(cost_x, upper(abs(gx) * dx + abs(hxx) * dx * dx + abs(hxp) * dx * dp))
        cost_p = max(cost_p, upper(abs(gp) * dp + abs(hpp) * dp * dp + abs(hxp) * dx * dp))
    return ub, cost_x, cost_p, 2


def certify_below(
    f: Callable[[Any, Any, Backend], Any],
    gains: Any,
    c: float,
    eps: float,
    target: float,
    x_max: float,
    phi_max: float,
    *,
    max_boxes: int = 20000,
    min_width: float = 1e-7,
) -> CertResult:
    """Prove ``f(x, phi) < target`` on ``{x >= 0, eps <= V <= c}`` by branch and bound, or refute it.

    ``f(x, phi, xp)`` must be even (``f(-s) = f(s)``) for the result to extend to the whole set, and
    built from the law code so it runs in the :data:`JET` and :data:`ARB` backends.

    Parameters
    ----------
    f : callable
        ``f(x_tilde, phi, xp)``.
    gains : GainSet
    c, eps : float
        Levels of V: the domain is ``eps <= V <= c`` (``eps = 0``: the whole sublevel set).
    target : float
        The bound to prove.
    x_max, phi_max : float
        A box ``[0, x_max] x [-phi_max, phi_max]`` containing ``{V <= c}`` with ``x >= 0``.
    max_boxes : int
        Evaluation budget; exhausting it leaves boxes undecided, and the result does not hold.
    min_width : float
        Boxes narrower than this in both directions are not split further (undecided).

    Returns
    -------
    CertResult
    """
    A = ARB.get()
    stack = [(0.0, float(x_max), -float(phi_max), float(phi_max))]
    n = proved = skipped = first = 0
    worst = -math.inf
    while stack:
        x0, x1, p0, p1 = stack.pop()
        vlo, vhi = _v_range(x0, x1, p0, p1, gains)
        if vlo > c or vhi < eps:
            skipped += 1
            continue
        n += 1
        ub, cost_x, cost_p, order = _taylor_upper(f, x0, x1, p0, p1)
        first += order == 1
        if ub < target:
            proved += 1
            worst = max(worst, ub)
            continue
        xc, pc = (x0 + x1) / 2, (p0 + p1) / 2
        vca = law.lyapunov(flint.arb(xc), flint.arb(pc), gains, A)
        vc = float(vca.mid())
        if lower(vca) >= eps and upper(vca) <= c:
            val = f(flint.arb(xc), flint.arb(pc), A)
            if lower(val) >= target:
                cex = {"kind": "state", "x_tilde": xc, "phi": pc, "V": vc, "value_lower": lower(val),
                       "value_upper": upper(val), "target": target}
                return CertResult(False, max(worst, ub), n, proved, skipped, counterexample=cex, first_order_boxes=first)
        if n >= max_boxes or (x1 - x0 < min_width and p1 - p0 < min_width):
            und = {"x_tilde": [x0, x1], "phi": [p0, p1], "upper": ub, "target": target,
                   "reason": "budget exhausted" if n >= max_boxes else "minimum box size reached"}
            return CertResult(False, max(worst, ub), n, proved, skipped, undecided=und, first_order_boxes=first)
        if cost_x >= cost_p and x1 - x0 >= min_width:
            xm = (x0 + x1) / 2
            stack += [(x0, xm, p0, p1), (xm, x1, p0, p1)]
        else:
            pm = (p0 + p1) / 2
            stack += [(x0, x1, p0, pm), (x0, x1, pm, p1)]
    return CertResult(True, worst, n, proved, skipped, first_order_boxes=first)
