"""One catalogue entry per named constraint: its numeric check, cvxpy form, CasADi form, slack, unit, relax hint.

As :mod:`corridornav.analysis.backend` yields the law for each backend, each :class:`Entry` yields its
constraint for each consumer, so the four places that need it read it from one source:

- ``check(g, spec) -> ConstraintValue``: the numeric evaluation on a gain set
  (:func:`~corridornav.design.tuning.constraints.evaluate_constraints`);
- ``cvxpy(form, slack) -> list``: the constraints over the linear gains ``(a, b) = (k1/a1, k2/a2)`` of a convex
  slice (:class:`~corridornav.design.tuning.convex.ConvexSlices` with ``slack = 0``, and the elastic program of
  :func:`~corridornav.design.tuning.convex.elastic_diagnosis` with a non-negative slack variable in the
  constraint's unit);
- ``casadi(form) -> list of (expr, lo, hi)``: the constraints over ``(k1, k2, a1, a2, k, u_d)`` of the shooting
  problem (:class:`~corridornav.design.tuning.shooting.ShootingProblem`);
- ``scale(spec)``: the normalisation of the slack in the elastic objective; ``relax(spec, slack)``: one sentence
  saying how to relax the limit by ``slack``; ``why(spec)``: what the limit needs, for the diagnosis.

Constraints that live on trajectories (``no_chatter``), on a variable bound (``caution``) or on the simulated
encounter (``swerve``, ``corner``) have a numeric check and no solver form here; the shooting problem states
``no_chatter`` along its trajectories and the lower bound on ``k`` itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from corridornav.analysis import law
from corridornav.analysis.backend import NUMPY

from .constraints import (
    ConstraintValue,
    DesignSpec,
    chatter_sup,
    heading_authority,
    noise_gain_value,
    omega_sup_tight,
    sampled_trace_det,
    simulate_sampled,
    spectral_radius,
)

__all__ = ["CATALOGUE", "CasadiForm", "Entry", "SliceForm", "entry", "turn_budget"]


def turn_budget(spec: DesignSpec) -> dict[str, float]:
    """Upper bounds on the law's turn rate (rad/s) from the turn-rate and the wheel-speed limits, after the
    avoidance term and the margins (``k1 + k2 u_d`` under eq. 8, ``sup |omega|`` under the tight bound)."""
    m = spec.margins
    w_turn = spec.omega_max - m.turn_rate - spec.omega_p_max
    w_wheel = (spec.wheel_speed_max - m.wheel_speed - spec.u_d) / (spec.track_width / 2) - spec.omega_p_max
    return {"turn_rate": w_turn, "wheel_speed": w_wheel}


def sonar_level(spec: DesignSpec) -> float:
    """``c_s = (validity - margin)^2/2 - phi0^2/2``: what the envelope may spend on the x-term of V."""
    th = spec.validity_angle - spec.margins.sonar_validity
    return (th * th - spec.phi0**2) / 2 if th > 0 else -spec.phi0**2 / 2 - 1.0


@dataclass
class SliceForm:
    """What a convex slice's constraints are written over (cvxpy variables and Parameters or floats).

    Attributes
    ----------
    spec : DesignSpec
    a, b : cvxpy.Variable
        The linear gains ``k1/a1`` (1/s) and ``k2/a2``.
    omega : cvxpy expression
        The law's turn-rate bound, affine in ``(a, b)``: ``a1 a + u_d a2 b`` (eq. 8) or the rows of the state grid
        (tight bound, one entry per hull vertex).
    g1, h, auth : cvxpy.Parameter or float
        ``a2 G1(a2)`` at the envelope (``k2 G1 = b a2 G1``), ``a2 (G1(clearance) - G1(x0))`` and
        ``a1 phi/(a1 + phi)`` at the authority heading.
    gap : float, rad/s
        Grid-gap margin of the tight bound (0 under eq. 8).
    """

    spec: DesignSpec
    a: Any
    b: Any
    omega: Any
    g1: Any
    h: Any
    auth: Any
    gap: float = 0.0

    def trace_det(self) -> tuple[Any, Any]:
        """Trace and determinant of the sampled linearisation, affine in ``(a, b)``."""
        u, dt = self.spec.u_d, self.spec.dt
        return 2 - self.a * dt - self.b * u**2 * dt**2 / 2, 1 - self.a * dt + self.b * u**2 * dt**2 / 2


@dataclass
class CasadiForm:
    """What the shooting problem's constraints on the constants are written over.

    Attributes
    ----------
    spec : DesignSpec
    k1, k2, a1, a2, k, u_d : casadi.MX
    ns : object
        The constants as attributes (for :mod:`corridornav.analysis.law` over the CASADI backend).
    radius : casadi.MX
        The Jury radius variable of the sampled-data constraint.
    omega_grid : casadi.MX or None
        ``omega`` on the pruned state grid (tight bound).
    eps : float
        Kept inside the limits against Ipopt's constraint tolerance.
    gap : float, rad/s
    """

    spec: DesignSpec
    k1: Any
    k2: Any
    a1: Any
    a2: Any
    k: Any
    u_d: Any
    ns: Any
    radius: Any
    omega_grid: Any = None
    eps: float = 1e-6
    gap: float = 0.0


@dataclass(frozen=True)
class Entry:
    """One named constraint (see the module docstring for what each field yields)."""

    name: str
    unit: str
    check: Callable[[Any, DesignSpec], ConstraintValue]
    cvxpy: Callable[[SliceForm, Any], list[Any]] | None = None
    casadi: Callable[[CasadiForm], list[tuple[Any, float, float]]] | None = None
    scale: Callable[[DesignSpec], float] | None = None
    relax: Callable[[DesignSpec, float], str] | None = None
    why: Callable[[DesignSpec], str] | None = None


_INF = math.inf


# --- turn rate and wheel speed ----------------------------------------------------------------------------------
def _law_rate(g: Any, spec: DesignSpec) -> tuple[float, str, str]:
    if spec.task.turn_rate_bound == "tight":
        return omega_sup_tight(g), "interval-rigorous", "sup|omega|"
    return g.k1 + g.k2 * g.u_d, "exact-arithmetic", "k1 + k2 u_d"


def _check_turn_rate(g: Any, spec: DesignSpec) -> ConstraintValue:
    law_rate, method, _what = _law_rate(g, spec)
    tot = law_rate + spec.omega_p_max
    if method == "interval-rigorous":
        detail = (f"sup|omega| over every state + max|omega_p| = {law_rate:.4g} + {spec.omega_p_max:.4g} = {tot:.4g} rad/s "
                  f"(interval branch and bound; eq. (8)'s k1 + k2 u_d = {g.k1 + g.k2 * g.u_d:.4g} rad/s is not required "
                  "with turn_rate_bound = 'tight')")
    else:
        detail = (f"k1 + k2 u_d + max|omega_p| = {g.k1:.4g} + {g.k2:.4g}*{g.u_d:.4g} + {spec.omega_p_max:.4g} = "
                  f"{tot:.4g} rad/s")
    return ConstraintValue("turn_rate", tot, spec.omega_max, spec.omega_max - tot, spec.margins.turn_rate, "rad/s", method,
                           detail)


def _check_wheel_speed(g: Any, spec: DesignSpec) -> ConstraintValue:
    law_rate, method, what = _law_rate(g, spec)
    ws = g.u_d + (law_rate + spec.omega_p_max) * spec.track_width / 2
    return ConstraintValue("wheel_speed", ws, spec.wheel_speed_max, spec.wheel_speed_max - ws, spec.margins.wheel_speed,
                           "m/s", method, f"u_d + ({what} + max|omega_p|) track/2 = {ws:.4g} m/s (sufficient bound of "
                           "u + |omega| track/2)")


def _cvx_turn(key: str) -> Callable[[SliceForm, Any], list[Any]]:
    def form(f: SliceForm, s: Any) -> list[Any]:
        return [f.omega <= turn_budget(f.spec)[key] - f.gap + s]
    return form


def _cas_turn(f: CasadiForm) -> list[tuple[Any, float, float]]:
    sp, m = f.spec, f.spec.margins
    if f.omega_grid is not None:
        w = sp.omega_max - m.turn_rate - sp.omega_p_max - f.gap - f.eps
        return [(f.omega_grid, -w, w)]
    return [(f.k1 + f.k2 * f.u_d + sp.omega_p_max, -_INF, sp.omega_max - m.turn_rate - f.eps)]


def _cas_wheel(f: CasadiForm) -> list[tuple[Any, float, float]]:
    sp, m = f.spec, f.spec.margins
    if f.omega_grid is not None:  # u_d may be a variable: keep it in the expression
        w = (sp.wheel_speed_max - m.wheel_speed - f.u_d) / (sp.track_width / 2) - sp.omega_p_max - f.gap - f.eps
        return [(f.omega_grid - w, -_INF, 0.0), (-f.omega_grid - w, -_INF, 0.0)]
    return [(f.u_d + (f.k1 + f.k2 * f.u_d + sp.omega_p_max) * sp.track_width / 2, -_INF,
             sp.wheel_speed_max - m.wheel_speed - f.eps)]


def _why_turn(sp: DesignSpec) -> str:
    bud = turn_budget(sp)["turn_rate"]
    lhs = "sup |omega|" if sp.task.turn_rate_bound == "tight" else f"k1 + {sp.u_d:g} k2"
    return (f"the turn-rate limit needs {lhs} <= {bud:.4g} rad/s (omega_max = {sp.omega_max:.4g} rad/s at u_d = "
            f"{sp.u_d:g} m/s, after the avoidance allowance and the margin)")


# --- the others ---------------------------------------------------------------------------------------------------
def _check_forward(g: Any, spec: DesignSpec) -> ConstraintValue:
    fm = g.k * spec.x_op
    return ConstraintValue("forward_motion", fm, g.u_d, g.u_d - fm, spec.margins.forward_motion * g.u_d, "m/s",
                           "exact-arithmetic", f"k x_op = {g.k:.4g}*{spec.x_op:.4g} = {fm:.4g} m/s against u_d = {g.u_d:.4g} m/s")


def _check_sonar(g: Any, spec: DesignSpec) -> ConstraintValue:
    if spec.task.sonar_bound == "trajectory":
        ph = trajectory_heading_peak(g, spec)
        return ConstraintValue("sonar_validity", ph, spec.validity_angle, spec.validity_angle - ph, spec.margins.sonar_validity,
                               "rad", "sampled", f"largest |phi| along the sampled loop from {_GRID} x 3 envelope states: "
                               f"{math.degrees(ph):.3f} deg against {math.degrees(spec.validity_angle):.3f} deg")
    ph = math.sqrt(2 * float(law.lyapunov(spec.x0, spec.phi0, g, NUMPY)))
    return ConstraintValue("sonar_validity", ph, spec.validity_angle, spec.validity_angle - ph, spec.margins.sonar_validity,
                           "rad", "numeric", f"sqrt(2 V(x0, phi0)) = {math.degrees(ph):.3f} deg against "
                           f"{math.degrees(spec.validity_angle):.3f} deg")


#: Envelope states per heading row of the ``trajectory`` sonar bound (``x_tilde`` from 0 to ``x0``).
_GRID = 17


def trajectory_heading_peak(g: Any, spec: DesignSpec, duration: float = 60.0) -> float:
    """Largest ``|phi|`` (rad) along the sampled loop (eq. 2 under zero-order hold at ``spec.dt``, exact
    integration: :func:`corridornav.analysis.law.sampled_step`) over ``duration`` seconds from the envelope states
    ``x_tilde`` in ``linspace(0, x0, 17)``, ``phi`` in ``(-phi0, 0, phi0)`` (both signs of ``x_tilde`` by the loop's
    odd symmetry). A sampled bound: the paved invariant set certifies it where its cells reach."""
    z0 = (np.repeat(np.linspace(0.0, spec.x0, _GRID), 3), np.tile(np.array([-spec.phi0, 0.0, spec.phi0]), _GRID))
    _x, phi, _w = simulate_sampled(g, z0, spec.dt, math.ceil(duration / spec.dt))
    return float(np.max(np.abs(phi)))


def _cvx_sonar(f: Any, s: float) -> list[Any]:
    if f.spec.task.sonar_bound == "trajectory":  # a path bound: the shooting stage imposes it
        return []
    return [f.g1 * f.b <= sonar_level(f.spec) + s]


def _check_wall(g: Any, spec: DesignSpec) -> ConstraintValue:
    v_env = float(law.lyapunov(spec.x0, spec.phi0, g, NUMPY))
    g_clear = float(law.lyapunov_integral(spec.clearance, g, NUMPY))
    tight = spec.phi0 == 0 and spec.x0 >= spec.clearance
    return ConstraintValue("wall_contact", v_env, g_clear, g_clear - v_env, 0.0, "1 (level of V)", "numeric",
                           f"V(x0, phi0) = {v_env:.5g} against G(clearance) = {g_clear:.5g}"
                           + (" (tight by the task: the envelope starts at the wall with phi = 0)" if tight else ""))


def _check_sampled(g: Any, spec: DesignSpec) -> ConstraintValue:
    rho = float(spectral_radius(*sampled_trace_det(g.k1, g.k2, g.a1, g.a2, g.u_d, spec.dt)))
    return ConstraintValue("sampled_data", rho, 1.0, 1.0 - rho, spec.margins.spectral_radius, "1", "numeric",
                           f"spectral radius of the linearised loop sampled at dt = {spec.dt:g} s: {rho:.6f}")


def _check_chatter(g: Any, spec: DesignSpec) -> ConstraintValue:
    dw, worst = chatter_sup(g, spec)
    cb = spec.chatter_bound
    return ConstraintValue("no_chatter", dw, cb, cb - dw, spec.margins.chatter * cb, "rad/s", "sampled",
                           f"max |omega(n+1) - omega(n)| = {dw:.4g} rad/s over a 161x161 grid of {{V <= V(x0)}} (worst at "
                           f"x = {worst[0]:.3g} m, phi = {worst[1]:.3g} rad) against alpha_max dt = {cb:.4g} rad/s")


def _check_authority(g: Any, spec: DesignSpec) -> ConstraintValue:
    req = spec.authority_rate
    auth = float(heading_authority(g.k1, g.a1, spec.authority_phi))
    origin = "the corner bound" if spec.task.corner_bound else "the sonar validity angle"
    return ConstraintValue("turn_authority", req, auth, auth - req, 0.0, "rad/s", "exact-arithmetic",
                           f"k1 phi/(a1 + phi) = {auth:.4g} rad/s at phi = {math.degrees(spec.authority_phi):.3g} deg "
                           f"({origin}) against the required {req:.4g} rad/s")


def _check_caution(g: Any, spec: DesignSpec) -> ConstraintValue:
    fm, creq = g.k * spec.x_op, spec.task.caution * g.u_d
    return ConstraintValue("caution", creq, fm, fm - creq, 0.0, "m/s", "exact-arithmetic",
                           f"k x_op = {fm:.4g} m/s slow-down at the wall clearance against the required caution u_d = "
                           f"{creq:.4g} m/s")


def _check_corner(g: Any, spec: DesignSpec) -> ConstraintValue:
    from .deployment import corner_value

    return corner_value(g, spec)


def _check_swerve(g: Any, spec: DesignSpec) -> ConstraintValue:
    from .deployment import swerve_value

    return swerve_value(g, spec)


def _cas_forward(f: CasadiForm) -> list[tuple[Any, float, float]]:
    return [(f.k * f.spec.x_op - (1 - f.spec.margins.forward_motion) * f.u_d, -_INF, -f.eps)]


def _cas_sonar(f: CasadiForm) -> list[tuple[Any, float, float]]:
    from corridornav.analysis.backend import CASADI

    if f.spec.task.sonar_bound == "trajectory":  # the shooting's path constraints |phi_n| <= validity - margin
        return []
    th = f.spec.validity_angle - f.spec.margins.sonar_validity - f.eps
    return [(law.lyapunov(f.spec.x0, f.spec.phi0, f.ns, CASADI.get()), -_INF, th * th / 2)]


def _cas_wall(f: CasadiForm) -> list[tuple[Any, float, float]]:
    from corridornav.analysis.backend import CASADI

    sp = f.spec
    if sp.phi0 == 0 and sp.x0 >= sp.clearance:  # V(x0) = G(clearance) identically
        return []
    xp = CASADI.get()
    return [(law.lyapunov(sp.x0, sp.phi0, f.ns, xp) - law.lyapunov_integral(sp.clearance, f.ns, xp), -_INF, 0.0)]


def _cas_authority(f: CasadiForm) -> list[tuple[Any, float, float]]:
    pv, w = f.spec.authority_phi, f.spec.authority_rate
    return [(w * (f.a1 + pv) - f.k1 * pv, -_INF, -f.eps)] if w > 0 else []


def _cas_noise(f: CasadiForm) -> list[tuple[Any, float, float]]:
    t = f.spec.task
    out = []
    if t.noise_gain_heading > 0:
        out.append((f.k1 - t.noise_gain_heading * f.a1, -_INF, -f.eps))
    if t.noise_gain_lateral > 0:
        out.append((f.k2 * f.u_d - t.noise_gain_lateral * f.a2, -_INF, -f.eps))
    return out


def _cas_sampled(f: CasadiForm) -> list[tuple[Any, float, float]]:
    dt, R = f.spec.dt, f.radius
    tr, det = sampled_trace_det(f.k1, f.k2, f.a1, f.a2, f.u_d, dt)
    return [(det - R * R, -_INF, 0.0), (tr - R - det / R, -_INF, 0.0), (-tr - R - det / R, -_INF, 0.0)]


def _cvx_sampled(f: SliceForm, s: Any) -> list[Any]:
    r = 1.0 - f.spec.margins.spectral_radius
    tr, det = f.trace_det()
    return [det <= r * r + s, tr <= r + det / r + s, -tr <= r + det / r + s]


def _cvx_noise(f: SliceForm, s: Any) -> list[Any]:
    t = f.spec.task
    return [f.a <= (t.noise_gain_heading or 1e6) * (1 + s), f.spec.u_d * f.b <= (t.noise_gain_lateral or 1e6) * (1 + s)]


def _relax_sonar(sp: DesignSpec, s: float) -> str:
    ang = math.degrees(math.sqrt(2 * (sonar_level(sp) + s) + sp.phi0**2) + sp.margins.sonar_validity)
    return (f"raise the sonar validity angle to {ang:.3g} deg (now {math.degrees(sp.validity_angle):.3g}) or shrink the "
            f"envelope (x0 = {sp.x0:.3g} m)")


def _relax_authority(sp: DesignSpec, s: float) -> str:
    if sp.task.corner_bound:
        return f"widen the narrowest corner (corner_width) or lower u_d: the corner needs {s:.3g} rad/s less"
    return f"lower the task's turn_authority by {s:.3g} rad/s (to {max(sp.authority_rate - s, 0.0):.4g})"


#: Every named constraint, in the order of :data:`~corridornav.design.tuning.constraints.CONSTRAINT_NAMES`.
CATALOGUE: tuple[Entry, ...] = (
    Entry("turn_rate", "rad/s", _check_turn_rate, _cvx_turn("turn_rate"), _cas_turn, lambda sp: max(sp.omega_max, 1e-6),
          lambda sp, s: (f"raise omega_max by {s:.3g} rad/s (to {sp.omega_max + s:.4g}) or lower avoidance_allowance by "
                         f"{s:.3g} rad/s"), _why_turn),
    Entry("wheel_speed", "m/s", _check_wheel_speed, _cvx_turn("wheel_speed"), _cas_wheel, lambda sp: max(sp.omega_max, 1e-6),
          lambda sp, s: f"raise wheel_speed_max by {s * sp.track_width / 2:.3g} m/s or lower u_d",
          lambda sp: ("the wheel-speed limit needs " + ("sup |omega|" if sp.task.turn_rate_bound == "tight" else
                                                        f"k1 + {sp.u_d:g} k2")
                      + f" <= {turn_budget(sp)['wheel_speed']:.4g} rad/s")),
    Entry("forward_motion", "m/s", _check_forward, None, _cas_forward),
    Entry("sonar_validity", "rad", _check_sonar, _cvx_sonar, _cas_sonar,
          lambda sp: max(sp.validity_angle**2 / 2, 1e-9), _relax_sonar,
          lambda sp: (f"the sonar validity ({math.degrees(sp.validity_angle):.3g} deg) caps the lateral gain k2 for an "
                      f"initial error of {sp.x0:.3g} m")),
    Entry("wall_contact", "1 (level of V)", _check_wall, lambda f, s: [f.h * f.b >= f.spec.phi0**2 / 2], _cas_wall),
    Entry("sampled_data", "1", _check_sampled, _cvx_sampled, _cas_sampled, lambda sp: 0.01,
          lambda sp, s: (f"lower the spectral-radius margin ({sp.margins.spectral_radius:.3g}) or the control period "
                         f"dt = {sp.dt:g} s"),
          lambda sp: (f"the sampled-data margin needs a decay of at least "
                      f"{-math.log(1 - sp.margins.spectral_radius) / sp.dt:.3g} 1/s at dt = {sp.dt:g} s")),
    Entry("no_chatter", "rad/s", _check_chatter),
    Entry("turn_authority", "rad/s", _check_authority, lambda f, s: [f.auth * f.a >= f.spec.authority_rate - s],
          _cas_authority, lambda sp: max(sp.omega_max, 1e-6), _relax_authority,
          lambda sp: (f"the {'corner bound' if sp.task.corner_bound else 'turn authority'} needs k1 phi/(a1 + phi) >= "
                      f"{sp.authority_rate:.4g} rad/s at phi = {math.degrees(sp.authority_phi):.3g} deg")),
    Entry("caution", "m/s", _check_caution),
    Entry("noise_gain", "1 (fraction of the cap)", noise_gain_value, _cvx_noise, _cas_noise, lambda sp: 1.0,
          lambda sp, s: f"raise the task's noise-gain caps by {100 * s:.3g} %",
          lambda sp: (f"the noise-gain caps need k1/a1 <= {sp.task.noise_gain_heading:.4g} 1/s and k2 u_d/a2 <= "
                      f"{sp.task.noise_gain_lateral:.4g} 1/(m s) (0: no cap)")),
    Entry("corner", "1/m", _check_corner),
    Entry("swerve", "m", _check_swerve),
)

_BY_NAME = {e.name: e for e in CATALOGUE}


def entry(name: str) -> Entry:
    """The catalogue entry of constraint ``name``.

    Raises
    ------
    ValueError
        Unknown name (the message lists the known ones).
    """
    try:
        return _BY_NAME[name]
    except KeyError:
        raise ValueError(f"constraint: expected one of {', '.join(_BY_NAME)}, got {name!r}") from None
