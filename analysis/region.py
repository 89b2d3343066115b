"""The certified region of attraction: the largest sublevel set {V <= c} inside the constraints.

Because ``V = phi^2/2 + G(x)`` is separable with ``G`` even and increasing in ``|x|``, the smallest
value of V on the boundary of each constraint is available in closed form:

- ``|x| <= X`` (wall clearance of a round robot) and ``u > 0`` (``|x| < u_d/k``): ``min V = G(X)``;
- ``|phi| <= Phi`` (sonar validity, ``pi/2`` for ``u > 0``): ``min V = Phi^2/2``.

A polygonal footprint (``Limits.footprint``) reaches ``h(phi) = max_v |x_v sin(phi) + y_v cos(phi)|``
across the corridor at heading ``phi`` (a vertex ``(x_v, y_v)`` of the robot frame lies at
``x_tilde + x_v sin(phi) + y_v cos(phi)`` from the desired line), so the wall constraint is
``|x| + h(phi) <= D`` with ``D = clearance + max_{|phi| <= validity} h(phi)`` the distance from the
desired line to the wall (``Limits.clearance`` is the clearance for every heading the sonar allows).
Its smallest V is the one-dimensional ``min_phi phi^2/2 + G(max(0, D - h(phi)))``, found on a dense
grid refined by a bounded scalar search; near ``phi = 0`` a rectangle's ``h`` is the half-width,
smaller than the circumscribed radius, so the level is larger than the circumscribed circle's, and
never below ``min(G(clearance), validity^2 / 2)`` (``D - h(phi) >= clearance`` for ``|phi| <= validity``). That minimum is a
numerical one: the interval re-check below (with ``h`` evaluated in arb) is what makes it rigorous.

So ``c* = min`` over the constraints. The set {V <= c*} is positively invariant because V' <= 0
(claim ``lyapunov_decrease``), and inside it the LaSalle argument applies (``c* < c_L``), so it is a
certified region of attraction in which the robot never touches a wall and never leaves sonar
validity. The containment is re-checked in arb interval arithmetic and by dense sampling.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import flint
import numpy as np
from scipy.optimize import brentq, minimize_scalar

from . import law
from .backend import ARB, NUMPY
from .claims import Claim
from .interval import ball, lower, upper
from .limits import Limits

__all__ = ["Region", "certify_region", "check_certified_region", "wall_distance", "x_extent"]


@dataclass(frozen=True)
class Region:
    """A certified sublevel set {V <= c}.

    Attributes
    ----------
    c : float
        The level.
    x_extent : float, m
        Largest ``|x_tilde|`` in the set (at ``phi = 0``).
    phi_extent : float, rad
        Largest ``|phi|`` in the set (at ``x_tilde = 0``).
    binding : str
        The constraint that fixes ``c``.
    levels : dict
        The level each constraint alone would allow.
    """

    c: float
    x_extent: float
    phi_extent: float
    binding: str
    levels: dict[str, float]

    def contains(self, x_tilde: Any, phi: Any, gains: Any) -> np.ndarray:
        """Whether states lie in the set (vectorised)."""
        return np.asarray(law.lyapunov(np.asarray(x_tilde, float), np.asarray(phi, float), gains, NUMPY) <= self.c)


def x_extent(gains: Any, c: float) -> float:
    """``|x|`` where ``G(x) = c`` (inverse of the integral term of V); ``inf`` for ``c = inf``."""
    if not math.isfinite(c):
        return math.inf
    if c <= 0:
        return 0.0
    def f(s: float) -> float:
        return float(law.lyapunov_integral(s, gains, NUMPY)) - c

    hi = 1.0
    while f(hi) < 0:
        hi *= 2
    return float(brentq(f, 0.0, hi, xtol=1e-14, rtol=1e-14))


def certify_region(gains: Any, limits: Limits) -> Region:
    """Largest {V <= c} inside ``u > 0``, ``|phi| < pi/2``, ``|phi| <= validity_angle``, ``|x| <= clearance``.

    Examples
    --------
    >>> from corridornav.analysis import Limits, load_gains
    >>> r = certify_region(load_gains("paper"), Limits(omega_max=1.05, validity_angle=math.radians(17)))
    >>> round(r.c, 5), round(r.x_extent, 4), r.binding
    (0.04402, 0.5065, 'sonar_validity')
    """
    def G(s: float) -> float:
        return float(law.lyapunov_integral(s, gains, NUMPY))

    levels = {
        "forward_motion": G(gains.u_d / gains.k) if gains.k > 0 else math.inf,
        "heading_below_90deg": (math.pi / 2) ** 2 / 2,
        "sonar_validity": limits.validity_angle**2 / 2,
        "wall_clearance": _wall_level(gains, limits),
    }
    binding = min(levels, key=levels.__getitem__)
    c = levels[binding]
    if binding in ("forward_motion", "heading_below_90deg"):
        c = math.nextafter(c, 0.0) * (1 - 1e-12)  # these constraints are strict inequalities
    elif binding == "wall_clearance" and limits.footprint is not None and not _wall_level_at_zero(gains, limits, c):
        c *= 1 - 1e-9  # a numerical minimum (off phi = 0): keep a margin for the interval re-check to prove
    return Region(c=c, x_extent=x_extent(gains, c), phi_extent=math.sqrt(2 * c), binding=binding, levels=levels)


def wall_distance(limits: Limits) -> float:
    """``D``: distance from the desired line to the wall (m), ``clearance + max h`` (``clearance`` for a circle)."""
    return float(limits.clearance) + limits.reach()


def _wall_level_at_zero(gains: Any, limits: Limits, level: float) -> bool:
    """Whether the wall level is attained at ``phi = 0``, where it is the closed form ``G(D - h(0))`` and not a
    numerical minimum (a footprint whose lateral reach is largest at ``phi = 0``, such as a round body)."""
    fp = np.array(limits.footprint)
    h0 = float(np.max(np.abs(fp[:, 1])))
    return float(law.lyapunov_integral(max(0.0, wall_distance(limits) - h0), gains, NUMPY)) <= level


def _wall_level(gains: Any, limits: Limits) -> float:
    """Smallest V on the boundary of the wall constraint ``|x| + h(phi) <= D``."""
    if not math.isfinite(limits.clearance):
        return math.inf
    def G(s: float) -> float:
        return float(law.lyapunov_integral(s, gains, NUMPY))

    if limits.footprint is None:
        return G(limits.clearance)
    D = wall_distance(limits)
    fp = np.array(limits.footprint)

    def v_edge(phi: float) -> float:
        h = float(np.max(np.abs(fp[:, 0] * math.sin(phi) + fp[:, 1] * math.cos(phi))))
        return phi * phi / 2 + G(max(0.0, D - h))

    grid = np.linspace(-math.pi / 2, math.pi / 2, 4001)
    vals = np.array([v_edge(p) for p in grid])
    best = float(vals.min())
    step = grid[1] - grid[0]
    for j in np.argsort(vals)[:6]:  # refine the few lowest grid points (h is piecewise smooth)
        res = minimize_scalar(v_edge, bounds=(grid[j] - step, grid[j] + step), method="bounded",
                              options={"xatol": 1e-13})
        best = min(best, float(res.fun))
    return min(best, v_edge(0.0))


def _h_arb(P: Any, footprint: tuple[tuple[float, float], ...] | None) -> Any:
    """``h(P)`` over an arb ball ``P`` (an enclosure of the footprint's reach; 0 without a footprint)."""
    if footprint is None:
        return flint.arb(0)
    s, c = P.sin(), P.cos()
    out = None
    for x, y in footprint:
        v = abs(flint.arb(x) * s + flint.arb(y) * c)
        out = v if out is None else out.max(v)
    return out


def _interval_containment(gains: Any, limits: Limits, region: Region, depth: int = 8) -> dict[str, Any]:
    """Interval re-check of the containment, independent of the closed forms.

    Recursively splits a box around the set; a box is *proved* if it lies entirely outside
    {V <= c} or entirely inside every constraint (arb, outward rounding). Boxes still undecided at
    full depth touch the boundary where the set is tangent to the binding constraint; for each,
    the centre is checked and the largest possible constraint violation (its width) is reported.
    A centre inside the set that violates a constraint is a counterexample.
    """
    A = ARB.get()
    xb = region.x_extent * 1.02 + 1e-9
    pb = region.phi_extent * 1.02 + 1e-9
    stats: dict[str, Any] = {"proved": 0, "undecided": 0, "failed": 0, "undecided_width": 0.0, "counterexample": None}
    D = wall_distance(limits)

    def point_ok(xm: float, pm: float) -> bool:
        return bool(abs(xm) + limits.lateral_extent(pm) <= D and abs(pm) <= limits.validity_angle
                    and abs(pm) < math.pi / 2 and float(law.linear_speed(xm, pm, gains, NUMPY, clip=False)) > 0)

    def visit(x0: float, x1: float, p0: float, p1: float, d: int) -> None:
        X, P = ball(x0, x1), ball(p0, p1)
        if lower(law.lyapunov(X, P, gains, A)) > region.c or (
            upper(abs(X) + _h_arb(P, limits.footprint)) <= D and upper(abs(P)) <= limits.validity_angle
            and upper(abs(P)) < math.pi / 2 and lower(law.linear_speed(X, P, gains, A, clip=False)) > 0
        ):
            stats["proved"] += 1
            return
        xm, pm = (x0 + x1) / 2, (p0 + p1) / 2
        if d == 0:
            if float(law.lyapunov(xm, pm, gains, NUMPY)) <= region.c and not point_ok(xm, pm):
                stats["failed"] += 1
                stats["counterexample"] = {"x_tilde": xm, "phi": pm}
            else:
                stats["undecided"] += 1
                stats["undecided_width"] = max(stats["undecided_width"], x1 - x0, p1 - p0)
            return
        for a, b in ((x0, xm), (xm, x1)):
            for q, r in ((p0, pm), (pm, p1)):
                visit(a, b, q, r, d - 1)

    visit(-xb, xb, -pb, pb, depth)
    return stats


def check_certified_region(gains: Any, limits: Limits, envelope: tuple[float, float] | None = None, seed: int = 0) -> Claim:
    """Claim ``certified_region``; ``envelope = (x0, phi0)`` additionally requires the box of initial
    states ``|x| <= x0, |phi| <= phi0`` to lie inside the certified set."""
    t0 = time.perf_counter()
    reg = certify_region(gains, limits)
    iv = _interval_containment(gains, limits, reg)
    ok_iv = iv["failed"] == 0
    rng = np.random.default_rng(seed)
    xs = rng.uniform(-reg.x_extent * 1.2, reg.x_extent * 1.2, 40000)
    ps = rng.uniform(-reg.phi_extent * 1.2, reg.phi_extent * 1.2, 40000)
    inside = reg.contains(xs, ps, gains)
    u = law.linear_speed(xs[inside], ps[inside], gains, NUMPY, clip=False)
    vdot = law.lyapunov_rate(xs[inside], ps[inside], gains, NUMPY)
    reach = np.array([limits.lateral_extent(p) for p in ps[inside]]) if limits.footprint is not None else 0.0
    ok_sample = bool(np.all(np.abs(xs[inside]) + reach <= wall_distance(limits))
                     and np.all(np.abs(ps[inside]) <= limits.validity_angle)
                     and np.all(u > 0) and np.all(vdot <= 1e-15))
    env_ok, env_v = True, None
    if envelope is not None:
        env_v = float(law.lyapunov(envelope[0], envelope[1], gains, NUMPY))  # max of V on the box (V grows in |x|, |phi|)
        # up to floating-point rounding: a clearance such as 1.40/2 - 0.25 is 0.44999999999999996 m,
        # so an envelope "at the wall" (0.45 m) would otherwise fail by 1e-17
        env_ok = env_v <= reg.c * (1 + 1e-12)
    by_paving = None
    if envelope is not None and not env_ok:
        # the level set of the fixed V cannot follow the constraints (for strong lateral gains it stops far short of
        # the wall clearance at phi = 0); the paved invariant set of the sampled loop, the loop the robot runs, may
        # still certify the envelope (analysis/invariant.py, docs/invariant.md)
        from .invariant import envelope_in_sampled_set

        by_paving = envelope_in_sampled_set(gains, limits, envelope, seed=seed)
        env_ok = bool(by_paving["holds"])
    holds = bool(reg.c > 0 and ok_iv and ok_sample and env_ok)
    levels_txt = ", ".join(f"{k} {v:.5g}" for k, v in reg.levels.items())
    detail = (
        f"c = {reg.c:.5g}, bound by {reg.binding} (levels each constraint allows: {levels_txt}). The set reaches "
        f"|x_tilde| <= {reg.x_extent:.4g} m at phi = 0 and |phi| <= {math.degrees(reg.phi_extent):.3g} deg at x_tilde = 0; since "
        f"V' <= 0 it is positively invariant and, with c below c_L, a region of attraction in which the robot keeps "
        f"{limits.clearance:.3g} m of wall clearance and |phi| <= {math.degrees(limits.validity_angle):.3g} deg "
        f"of sonar validity. "
        f"Containment re-checked in interval arithmetic ({iv['proved']} boxes proved, {iv['failed']} failed, {iv['undecided']} "
        f"undecided boxes of width <= {iv['undecided_width']:.2g} where the set touches the binding constraint, decided by the "
        f"closed form) and on {int(inside.sum())} sampled states."
    )
    cex = None if iv["counterexample"] is None else {"kind": "state", **iv["counterexample"]}
    if envelope is not None:
        detail += (f" Initial-error envelope |x| <= {envelope[0]:.3g} m, |phi| <= {math.degrees(envelope[1]):.3g} deg: "
                   f"max V = {env_v:.5g} " + ("inside." if by_paving is None else "outside the level set"))
        if by_paving is not None:
            detail += ("; certified instead by the paved invariant set of the sampled loop (interval-rigorous: every "
                       "trajectory from it keeps wall clearance, sonar validity and u > 0 for all time and converges; "
                       f"its cells reach {by_paving['x_certified_by_cells']:.4g} m at phi = 0)." if env_ok else
                       f"; NOT certified by the paved invariant set of the sampled loop either "
                       f"({by_paving.get('note') or 'piece ' + str(by_paving['failed_piece'])}).")
        if not env_ok:
            cex = {"kind": "state", "x_tilde": envelope[0], "phi": envelope[1], "V": env_v, "c": reg.c}
    return Claim(
        id="certified_region",
        statement="{V <= c} lies inside u > 0, |phi| < pi/2, |phi| <= validity angle and |x_tilde| <= wall clearance, "
        "so it is a certified region of attraction",
        holds=holds,
        margin=reg.c,
        method="symbolic + interval-rigorous + sampled" + (" (envelope: paved invariant set, sampled loop)"
                                                           if by_paving is not None and env_ok else ""),
        detail=detail,
        assumptions=("continuous-time loop with the true state (sampling: see sampled_data_decrease)",
                     f"wall clearance {limits.clearance:.4g} m = corridor half-width - the footprint's reach"
                     + ("; the footprint polygon's reach h(phi) = max_v |x_v sin(phi) + y_v cos(phi)| taken at every "
                        "heading" if limits.footprint is not None else " (a round footprint)")),
        evidence={"c": reg.c, "x_extent": reg.x_extent, "phi_extent": reg.phi_extent, "binding": reg.binding,
                  "levels": reg.levels, "interval": iv, "envelope_V": env_v,
                  **({"envelope_by_paving": by_paving} if by_paving is not None else {})},
        counterexample=cex,
        seconds=time.perf_counter() - t0,
    )
