"""The named constraints of gain design, evaluated numerically on a gain set.

Each constraint has a stable name a failure can cite (:data:`CONSTRAINT_NAMES`):

- ``turn_rate``: ``k1 + k2 u_d + max|omega_p| <= omega_max`` (eq. 8 plus the avoidance allowance of eq. 11;
  rigorous: each factor of eq. 8 is bounded symbolically, decided in exact arithmetic);
- ``wheel_speed``: ``u_d + (k1 + k2 u_d + max|omega_p|) track/2 <= wheel_speed_max`` (a sufficient, rigorous
  bound of ``u + |omega| track/2``; the re-check encloses the tight supremum by interval branch and bound);
- ``forward_motion``: ``k x_op <= (1 - m) u_d`` so ``u > 0`` on the operating set ``|x_tilde| <= x_op``;
- ``sonar_validity``: ``sqrt(2 V(x0)) <= validity_angle`` for every initial state of the envelope (V of eq. 5
  is non-increasing, so ``|phi(t)| <= sqrt(2 V(x0))`` for all time);
- ``wall_contact``: ``V(x0) <= G(clearance)``: the certified sublevel set through the envelope stays off the walls;
- ``sampled_data``: the linearised loop sampled at the robot's ``dt`` (zero-order hold) has spectral radius
  ``rho <= 1 - m``;
- ``no_chatter``: ``|omega(n+1) - omega(n)| <= alpha_max dt`` between control periods, over a dense grid of the
  invariant set ``{V <= V(x0)}`` (sampled evidence; the robot cannot follow faster command changes);
- ``turn_authority``: ``turn_authority <= k1 phi_v/(a1 + phi_v)``: at the sonar validity angle ``phi_v`` the
  heading term of eq. (7) commands at least the task's turn rate, so the deployed robot can turn out of the
  headings that avoidance manoeuvres, doors and corners leave it with (``k_phi(phi) phi`` is increasing in
  ``|phi|``, so this is the smallest rate over ``phi_v <= |phi|``);
- ``caution``: ``caution u_d <= k x_op``: eq. (9) slows the robot by at least that fraction of ``u_d`` at the
  wall clearance;
- ``noise_gain``: ``max(k1/a1 / cap_h, k2 u_d/a2 / cap_l) <= 1``: the slopes of eq. (7) at the origin (the gains
  from an estimate error to ``omega``) stay below the task's caps (off when both caps are 0).

With the task's ``turn_rate_bound = "tight"``, ``turn_rate`` and ``wheel_speed`` use the law's actual
``sup |omega|`` over every state (interval branch and bound) instead of eq. (8)'s ``k1 + k2 u_d``.

The design point is described by :class:`DesignSpec` (robot + task resolved to numbers).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np
from corridornav.analysis import law
from corridornav.analysis.backend import NUMPY
from corridornav.analysis.gains import GainSet, load_gains

from ..robot import RobotProfile
from ..task import Margins, Task

__all__ = [
    "A1_RANGE",
    "A2_RANGE",
    "CONSTRAINT_NAMES",
    "GRID_GAP",
    "ConstraintValue",
    "DesignSpec",
    "TurnRateGrid",
    "avoidance_constants",
    "chatter_sup",
    "evaluate_constraints",
    "heading_authority",
    "noise_gain_value",
    "omega_sup_tight",
    "resolve_spec",
    "sampled_trace_det",
    "settling_time",
    "simulate_sampled",
    "spectral_radius",
    "turn_rate_grid",
]

#: rad/s kept free below the budget on the state grid of the tight turn-rate bound, for the gaps between grid
#: points (the rigorous re-check decides; the tuner multiplies it by 4 and re-solves when the re-check refutes).
GRID_GAP = 0.004

#: Range of the saturation constants ``a1`` (rad) and ``a2`` (m) of eq. (7) in the nonlinear (CasADi) design; the
#: convex slices' log grids (``tuner.A1_GRID``, ``A2_GRID``) span ``a1`` in the same range and ``a2`` up to 10 m.
#: Without an upper bound Ipopt drives ``a2`` to whatever bound it has (it used to return ``a2 = 100``): the
#: settling objective prefers the lateral term ``k2 x/(a2 + |x|)`` linear. The upper end is the paper's
#: ``a2 = 2`` m, where the term still saturates inside the corridor (``x_op/(a2 + x_op) = 0.17`` at the 0.41 m
#: wall clearance); above it the design settles no faster (pioneer-2dx, caution 0.2: 20.6 s at ``a2 = 10`` against
#: 20.8 s at ``a2 = 2``) but its sampled invariant set can no longer be certified (the interval enclosure of ``V``
#: cancels ``|x| - a2 log(1 + |x|/a2)``; claim ``certified_invariant_set``). See docs/tuning.md.
A1_RANGE = (0.05, 5.0)
A2_RANGE = (0.05, 2.0)

CONSTRAINT_NAMES = ("turn_rate", "wheel_speed", "forward_motion", "sonar_validity", "wall_contact", "sampled_data",
                    "no_chatter", "turn_authority", "caution", "noise_gain", "corner", "swerve")


@dataclass(frozen=True)
class ConstraintValue:
    """One named constraint ``value <= limit`` evaluated on a gain set.

    Attributes
    ----------
    name : str
        One of :data:`CONSTRAINT_NAMES`.
    value, limit : float
        The constrained quantity and its limit, in ``unit``.
    margin : float
        ``limit - value`` (positive: inside the limit).
    required : float
        The margin the task requires.
    unit : str
    method : str
        How ``value`` was obtained (keys of :data:`corridornav.analysis.METHODS`).
    detail : str
    """

    name: str
    value: float
    limit: float
    margin: float
    required: float
    unit: str
    method: str
    detail: str = ""

    @property
    def holds(self) -> bool:
        """Whether the required margin is met (1e-9 relative slack for round-off)."""
        return bool(self.margin >= self.required - 1e-9 * max(1.0, abs(self.limit)))

    @property
    def active(self) -> bool:
        """Whether the constraint binds: less than 5 % of its limit (or 1e-3 absolute) beyond the required margin."""
        return bool(self.margin - self.required <= max(0.05 * abs(self.limit), 1e-3))

    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-ready form."""
        return {"value": float(self.value), "limit": float(self.limit), "margin": float(self.margin),
                "required_margin": float(self.required), "unit": self.unit, "holds": self.holds, "active": self.active,
                "method": self.method}


@dataclass(frozen=True)
class DesignSpec:
    """A robot and a task resolved to the numbers the tuners need (SI units, radians).

    Attributes
    ----------
    robot, task : RobotProfile, Task
    u_d : float, m/s
        The cruise speed (the task's, or the one being tried when it is maximised).
    x0, phi0 : float
        Initial-error envelope ``|x_tilde| <= x0``, ``|phi| <= phi0``.
    clearance, x_op : float, m
        Wall clearance and operating half-width (the same: the robot lives in the corridor).
    omega_max, wheel_speed_max, track_width, validity_angle, dt, alpha_max : float
        The robot's limits.
    avoidance : dict
        Avoidance constants of the tuned set (eq. 11-15), scaled to the task's allowance.
    omega_p_max : float, rad/s
        Rigorous ``max|omega_p|`` of those constants.
    margins : Margins
    worst_states : tuple of (float, float)
        The envelope's worst initial states (corners, reduced by the symmetry ``(x, phi) -> (-x, -phi)``).
    authority_phi, authority_rate : float, rad and rad/s
        The heading-authority requirement ``k1 phi/(a1 + phi) >= rate`` at ``phi`` (constraint ``turn_authority``):
        the task's ``turn_authority`` at the sonar validity angle, or with ``corner_bound`` the corner bound
        (``phi = pi/4``, ``rate = u_d cos(pi/4)/R``, :mod:`~corridornav.design.tuning.deployment`).
    """

    robot: RobotProfile
    task: Task
    u_d: float
    x0: float
    phi0: float
    clearance: float
    x_op: float
    omega_max: float
    wheel_speed_max: float
    track_width: float
    validity_angle: float
    dt: float
    alpha_max: float
    avoidance: dict[str, float]
    omega_p_max: float
    margins: Margins
    worst_states: tuple[tuple[float, float], ...] = field(default=())
    authority_phi: float = 0.0
    authority_rate: float = 0.0

    @property
    def chatter_bound(self) -> float:
        """``alpha_max dt`` (rad/s): the largest command change the robot can follow in one period."""
        return self.alpha_max * self.dt

    @property
    def band(self) -> tuple[float, float]:
        """Settling band ``(|x_tilde|, |phi|)``: ``settle_tol`` of the envelope's x and (``settle_on = "state"``)
        of the validity angle; with ``settle_on = "x_tilde"`` the phi band is pi (no condition)."""
        return self.band_for(self.task.settle_on)

    def band_for(self, settle_on: str) -> tuple[float, float]:
        """The settling band for ``settle_on`` in ``{"x_tilde", "state"}``."""
        tol = self.task.settle_tol
        xb = tol * (self.x0 if self.x0 > 0 else self.clearance)
        return xb, (tol * self.validity_angle if settle_on == "state" else math.pi)

    def limits(self):
        """The analysis :class:`~corridornav.analysis.limits.Limits` of this design."""
        return self.task.limits(self.robot)


def avoidance_constants(allowance: float) -> tuple[dict[str, float], float]:
    """The paper's avoidance constants (``gains/paper.toml``), with ``k_psi`` and ``gamma`` scaled so that
    ``max|omega_p| <= allowance`` (rad/s). Returns ``(constants, rigorous max|omega_p|)``.

    ``omega_p = k_psi psi + gamma sin psi cos psi`` is linear in ``(k_psi, gamma)``, so scaling both by
    ``s`` scales its maximum by ``s``; the maximum is enclosed in arb (:func:`~corridornav.analysis.bounds.avoidance_sup`).
    """
    from corridornav.analysis.bounds import avoidance_sup

    p = load_gains("paper")
    base = {k: float(getattr(p, k)) for k in ("k_psi", "gamma", "B", "K", "a", "d_min", "d_max")}
    wp = avoidance_sup(p).upper
    if allowance <= 0:
        base.update(k_psi=0.0, gamma=0.0, a=0.0)
        return base, 0.0
    s = 1.0 if allowance >= wp else allowance / wp * (1 - 1e-9)  # the paper's constants exactly when they fit
    base.update(k_psi=base["k_psi"] * s, gamma=base["gamma"] * s)
    g = p.replace(k_psi=base["k_psi"], gamma=base["gamma"])
    return base, float(avoidance_sup(g).upper)


def resolve_spec(robot: RobotProfile, task: Task, u_d: float | None = None) -> DesignSpec:
    """Resolve ``robot`` and ``task`` to a :class:`DesignSpec` (``u_d`` overrides the task's)."""
    if not isinstance(robot, RobotProfile):
        raise TypeError(f"robot: expected a RobotProfile, got {type(robot).__name__}")
    if not isinstance(task, Task):
        raise TypeError(f"task: expected a Task, got {type(task).__name__}")
    ud = u_d if u_d is not None else task.u_d
    if ud is None:
        ud = task.u_d_max if task.u_d_max is not None else robot.wheel_speed_max
    x0, phi0 = task.envelope(robot)
    clear = task.clearance(robot)
    avoid, wp = avoidance_constants(task.avoidance_allowance)
    worst = [(x0, phi0)]
    if phi0 > 0:
        worst += [(x0, -phi0)] if x0 > 0 else []
    if x0 == 0 and phi0 == 0:
        raise ValueError("Task envelope: expected a non-empty initial-error envelope (envelope_x or envelope_phi_deg > 0), "
                         "got 0 and 0")
    if task.corner_bound:
        from .deployment import corner_radius

        # the corner bound in the turn-authority form: kappa(pi/4) >= 1/R <=> k1 phi/(a1 + phi) >= u_d cos(phi)/R
        phi_a = math.pi / 4
        w_a = float(ud) * math.cos(phi_a) / corner_radius(task.corner_width_for(robot), robot.footprint_radius)
    else:
        phi_a, w_a = robot.sonar.validity_angle, task.turn_authority
    return DesignSpec(robot=robot, task=task, u_d=float(ud), x0=x0, phi0=phi0, clearance=clear, x_op=clear,
                      omega_max=robot.omega_max, wheel_speed_max=robot.wheel_speed_max, track_width=robot.track_width,
                      validity_angle=robot.sonar.validity_angle, dt=robot.dt, alpha_max=robot.alpha_max,
                      avoidance=avoid, omega_p_max=wp, margins=task.margins, worst_states=tuple(worst),
                      authority_phi=phi_a, authority_rate=w_a)


def sampled_trace_det(k1: Any, k2: Any, a1: Any, a2: Any, u_d: Any, dt: float) -> tuple[Any, Any]:
    """Trace and determinant of the linearised loop sampled with zero-order hold, in closed form.

    Linearised law ``omega = -(k1/a1) phi - (k2 u_d/a2) x``; plant ``x' = u_d phi, phi' = omega`` held over
    ``dt``: ``A_d = [[1 - u_d^2 dt^2 b/2, u_d dt - u_d dt^2 a/2], [-u_d dt b, 1 - dt a]]`` with ``a = k1/a1``,
    ``b = k2/a2``, so ``tr = 2 - a dt - b u_d^2 dt^2/2`` and ``det = 1 - a dt + b u_d^2 dt^2/2`` (both affine
    in the linear gains, which is what makes the sampled-data constraint linear in the convex slices).
    Works for floats, numpy arrays and CasADi expressions.
    """
    a = k1 / a1
    b = k2 / a2
    return 2 - a * dt - b * u_d**2 * dt**2 / 2, 1 - a * dt + b * u_d**2 * dt**2 / 2


def spectral_radius(tr: Any, det: Any) -> np.ndarray:
    """Spectral radius of 2x2 matrices from trace and determinant (vectorised)."""
    tr, det = np.asarray(tr, float), np.asarray(det, float)
    disc = tr**2 / 4 - det
    real = np.maximum(np.abs(tr / 2 + np.sqrt(np.maximum(disc, 0))), np.abs(tr / 2 - np.sqrt(np.maximum(disc, 0))))
    cplx = np.sqrt(np.maximum(det, 0))
    return np.where(disc >= 0, real, cplx)


def _ns(g: Any) -> Any:
    return g if hasattr(g, "k1") else SimpleNamespace(**g)


def simulate_sampled(gains: Any, z0: tuple[Any, Any] | np.ndarray, dt: float,
                     steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The sampled closed loop (:func:`~corridornav.analysis.law.sampled_step`) from ``z0``.

    ``gains`` may hold arrays (a batch of gain sets, shape (B,)); ``z0`` = (x, phi), floats or arrays (a batch of
    starts), broadcasts against them.

    Returns
    -------
    x, phi, omega : ndarray, shape (steps + 1, ...) (m, rad, rad/s)
    """
    g = _ns(gains)
    x = np.asarray(z0[0], float) + 0 * np.asarray(g.k1, float)
    p = np.asarray(z0[1], float) + 0 * np.asarray(g.k1, float)
    X, P, W = [x], [p], []
    for _ in range(steps):
        W.append(law.law(x, p, g, NUMPY)[1])
        x, p = law.sampled_step(x, p, g, dt, NUMPY)
        X.append(x)
        P.append(p)
    W.append(law.law(x, p, g, NUMPY)[1])
    return np.array(X), np.array(P), np.array(W)


def settling_time(gains: Any, z0: tuple[float, float], dt: float, band: tuple[float, float], horizon: float) -> np.ndarray:
    """2 % (``band``) settling time of the sampled nonlinear loop from ``z0`` (s; ``inf`` if not settled by ``horizon``).

    The settling time is the first sample time after which ``|x_tilde| <= band[0]`` and ``|phi| <= band[1]``
    hold at every later sample of the horizon.
    """
    steps = math.ceil(horizon / dt)
    X, P, _ = simulate_sampled(gains, z0, dt, steps)
    out = (np.abs(X) > band[0]) | (np.abs(P) > band[1])
    last = np.where(out.any(axis=0), steps - np.argmax(out[::-1], axis=0) + 1, 0)  # one past the last sample outside
    ts = last * dt
    return np.where(out[-1], np.inf, ts)


def chatter_sup(gains: Any, spec: DesignSpec, n: int = 161) -> tuple[float, tuple[float, float]]:
    """Largest ``|omega(F(z)) - omega(z)|`` over a dense grid of ``{V <= V(x0, phi0)}`` (sampled, not rigorous).

    Returns the value (rad/s) and the worst state.
    """
    g = _ns(gains)
    v_env = float(law.lyapunov(spec.x0, spec.phi0, g, NUMPY))
    phi_ext = math.sqrt(2 * v_env)
    from corridornav.analysis.region import x_extent

    x_ext = x_extent(g, v_env)
    xs = np.linspace(-x_ext, x_ext, n)
    ps = np.linspace(-phi_ext, phi_ext, n)
    X, P = np.meshgrid(xs, ps)
    inside = np.asarray(law.lyapunov(X, P, g, NUMPY)) <= v_env * (1 + 1e-12)
    X, P = X[inside], P[inside]
    w0 = law.law(X, P, g, NUMPY)[1]
    x1, p1 = law.sampled_step(X, P, g, spec.dt, NUMPY)
    w1 = law.law(x1, p1, g, NUMPY)[1]
    d = np.abs(np.asarray(w1) - np.asarray(w0))
    i = int(np.argmax(d))
    return float(d[i]), (float(X[i]), float(P[i]))


def heading_authority(k1: Any, a1: Any, phi: float) -> Any:
    """Turn rate ``k1 |phi|/(a1 + |phi|)`` (rad/s) the heading term of eq. (7) commands at heading error ``phi``.

    Works for floats, numpy arrays and CasADi expressions; linear in ``k1`` for fixed ``a1`` (the convex slices).
    """
    return k1 * abs(phi) / (a1 + abs(phi))


@dataclass(frozen=True)
class TurnRateGrid:
    """A grid of states on which ``omega = -(k1 f1 + k2 f2)`` is linear in ``(k1, k2)`` (eq. 7 with eq. 9).

    ``f1 = phi/(a1 + |phi|)`` and ``f2 = c2/(a2 + |x|)`` with ``c2 = x u(x, phi) sinc(phi)``,
    ``u = max(u_d - k_min |x|, 0) max(cos phi, 0)`` (eq. 9 at the smallest ``k`` the task allows).

    ``|omega|`` at a state is non-increasing in ``k`` in the sense that matters: for ``k >= k_min`` it lies between
    the heading term alone (the grid's ``x = 0`` column) and its value at ``k_min``, so the grid at ``k_min``
    covers every ``k >= k_min``. ``omega(-x, -phi) = -omega(x, phi)``: only ``phi >= 0`` is gridded.

    Attributes
    ----------
    x, phi, c2 : ndarray, shape (n,)
        States (m, rad) and the ``(a1, a2)``-independent factor of ``f2`` (m^2/s).
    k_min : float, 1/s
    """

    x: np.ndarray
    phi: np.ndarray
    c2: np.ndarray
    k_min: float

    def features(self, a1: Any, a2: Any) -> tuple[Any, Any]:
        """``(f1, f2)`` on the grid for ``(a1, a2)`` (floats -> ndarray shape (n,); CasADi symbols work too)."""
        return self.phi / (a1 + self.phi), self.c2 / (a2 + np.abs(self.x))

    def prune(self, a1s: Any, a2s: Any) -> TurnRateGrid:
        """The states that are a vertex of the convex hull of ``{+-(a1 f1, a2 f2)}`` for some ``(a1, a2)`` of
        ``a1s x a2s``: for those ``(a1, a2)`` the constraint ``|k1 f1 + k2 f2| <= W`` on them is the constraint on
        the whole grid (``max_i |g_i . v|`` is the support function of that hull); in between it is an
        approximation that the grid-gap margin and the rigorous re-check cover."""
        from scipy.spatial import ConvexHull, QhullError

        n = self.x.size
        keep = np.zeros(n, bool)
        for a1 in np.atleast_1d(a1s):
            for a2 in np.atleast_1d(a2s):
                f1, f2 = self.features(float(a1), float(a2))
                G = np.column_stack([a1 * f1, a2 * f2])
                try:
                    v = ConvexHull(np.vstack([G, -G])).vertices
                except QhullError:  # degenerate hull (collinear rows): keep the extreme rows
                    v = np.array([np.argmax(np.abs(G[:, 0]) + np.abs(G[:, 1]))])
                keep[v % n] = True
        keep[np.argmax(self.phi)] = True
        return TurnRateGrid(x=self.x[keep], phi=self.phi[keep], c2=self.c2[keep], k_min=self.k_min)

    def sup(self, k1: float, k2: float, a1: float, a2: float) -> float:
        """``max |omega|`` over the grid (rad/s; sampled, a lower bound of the supremum)."""
        f1, f2 = self.features(a1, a2)
        return float(np.max(np.abs(k1 * f1 + k2 * f2)))


def turn_rate_grid(spec: DesignSpec, n_phi: int = 49, n_x: int = 49) -> TurnRateGrid:
    """The state grid of the tight turn-rate bound for ``spec`` (``|phi| <= pi``, ``|x| <= u_d/k_min``).

    ``k_min = caution u_d/x_op`` is the smallest ``k`` the task allows; with ``k_min = 0`` the x-range is
    ``|x| <= 1000 m`` (``|x|/(a2 + |x|)`` tends to 1; the grid-gap margin and the rigorous re-check cover the rest).
    The x-points are denser near ``x = 0`` (where ``|x|/(a2 + |x|)`` varies) and include ``x = 0``.
    """
    k_min = spec.task.caution * spec.u_d / spec.x_op if spec.task.caution > 0 else 0.0
    x_hi = spec.u_d / k_min if k_min > 0 else 1000.0
    t = np.linspace(-1.0, 1.0, n_x | 1)
    xs = x_hi * np.sign(t) * np.abs(t) ** 2
    ps = np.linspace(0.0, math.pi, n_phi)
    X, P = np.meshgrid(xs, ps)
    X, P = X.ravel(), P.ravel()
    u = np.maximum(spec.u_d - k_min * np.abs(X), 0.0) * np.maximum(np.cos(P), 0.0)
    c2 = X * u * np.sinc(P / math.pi)
    return TurnRateGrid(x=X, phi=P, c2=c2, k_min=float(k_min))


def omega_sup_tight(gains: Any) -> float:
    """Rigorous upper bound of ``sup |omega|`` over every state (rad/s; arb branch and bound,
    :func:`corridornav.analysis.bounds.omega_sup`)."""
    from corridornav.analysis.bounds import omega_sup

    return float(omega_sup(gains)[0])


def evaluate_constraints(gains: GainSet, spec: DesignSpec) -> dict[str, ConstraintValue]:
    """Every named constraint of :data:`CONSTRAINT_NAMES` on ``gains``: the numeric check of each catalogue entry
    (:data:`corridornav.design.tuning.catalogue.CATALOGUE`); the derived deployment constraints ``corner`` and
    ``swerve`` when the task asks for them (``corner_bound``)."""
    from .catalogue import CATALOGUE

    return {e.name: e.check(gains, spec) for e in CATALOGUE
            if spec.task.corner_bound or e.name not in ("corner", "swerve")}


def noise_gain_value(g: Any, spec: DesignSpec) -> ConstraintValue:
    """Constraint ``noise_gain`` on ``g``: ``max(k1/a1 / cap_h, k2 u_d/a2 / cap_l) <= 1`` (a cap of 0 is off)."""
    ch, cl = spec.task.noise_gain_heading, spec.task.noise_gain_lateral
    sh, sl = g.k1 / g.a1, g.k2 * g.u_d / g.a2
    val = max(sh / ch if ch > 0 else 0.0, sl / cl if cl > 0 else 0.0)
    caps = (f"caps {ch:.4g} 1/s and {cl:.4g} 1/(m s)" if ch > 0 and cl > 0 else
            f"cap {ch:.4g} 1/s on k1/a1" if ch > 0 else f"cap {cl:.4g} 1/(m s) on k2 u_d/a2" if cl > 0 else "no cap (off)")
    return ConstraintValue("noise_gain", val, 1.0, 1.0 - val, 0.0, "1 (fraction of the cap)", "exact-arithmetic",
                           f"slopes of eq. (7) at the origin: k1/a1 = {sh:.4g} 1/s, k2 u_d/a2 = {sl:.4g} 1/(m s); {caps}")
