"""The nonlinear design (CasADi + Ipopt): multiple shooting of the sampled closed loop.

Decision variables: the law's constants ``(k1, k2, a1, a2, k, u_d)`` (``u_d`` fixed unless the task maximises
it) and the sampled states ``z_n = (x_tilde_n, phi_n)`` of one trajectory per worst initial state of the
envelope. The shooting constraints ``z_{n+1} = F(z_n)`` use
:func:`corridornav.analysis.law.sampled_step` over the CASADI backend, so the loop that is optimised is
the expression that is proved and simulated.

Every named constraint of :mod:`~corridornav.design.tuning.constraints` appears:

- ``turn_rate``, ``wheel_speed``, ``forward_motion``, ``sonar_validity``, ``wall_contact``: on the constants;
- ``turn_authority``: ``k1 phi_v - w_min (a1 + phi_v) >= 0``; ``caution``: a lower bound on ``k``;
- ``sampled_data``: the Jury test of the linearised sampled loop with radius ``r = 1 - margin``
  (``det <= r^2``, ``|tr| <= r + det/r``);
- ``no_chatter``: path constraint ``|omega_{n+1} - omega_n| <= (1 - m) alpha_max dt`` along every trajectory;
- path constraints ``|x_tilde_n| <= clearance`` and ``|phi_n| <= validity - margin`` (wall contact and sonar
  validity along the sampled trajectories themselves).

Objectives (``objective=``):

- ``"settling"``: the time-weighted error ``sum_n t_n e_n dt`` (ITSE) with the errors normalised by the
  settling band, which penalises late error and so shortens the 2 % settling time; the settling time itself
  is measured afterwards by simulation;
- ``"ise"``: ``sum_n e_n dt``;
- ``"decay"``: minimise the Jury radius ``r`` (the linearised sampled decay rate).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np
from corridornav.analysis import law
from corridornav.analysis.backend import CASADI

from .catalogue import CATALOGUE, CasadiForm
from .constraints import A1_RANGE, A2_RANGE, GRID_GAP, DesignSpec, turn_rate_grid

__all__ = ["OBJECTIVES", "NLPResult", "ShootingProblem", "solve_nlp"]

OBJECTIVES = ("settling", "ise", "decay")
_NAMES = ("k1", "k2", "a1", "a2", "k", "u_d")
#: The shooting problem asks for the settling band shrunk by this factor, so that the measured 2 % settling
#: time does not jump when the gains move by round-off or a few per cent.
BAND_FACTOR = 0.9


@dataclass(frozen=True)
class NLPResult:
    """Outcome of one Ipopt solve.

    Attributes
    ----------
    params : dict
        ``k1, k2, a1, a2, k, u_d`` at the solution.
    status : str
        Ipopt's return status (``"Solve_Succeeded"``, ...).
    success : bool
    seconds : float
        Wall time of the solve (build excluded).
    build_seconds : float
    iterations : int
    objective : float
    trajectories : ndarray, shape (S, 2, N + 1)
        The shooting states at the solution.
    """

    params: dict[str, float]
    status: str
    success: bool
    seconds: float
    build_seconds: float
    iterations: int
    objective: float
    trajectories: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 2, 0)))


class ShootingProblem:
    """The multiple-shooting NLP of one design, built once; :meth:`solve` may be called repeatedly with
    different settling bands (only variable bounds change, so the Ipopt instance is reused)."""

    def __init__(self, spec: DesignSpec, objective: str = "settling", horizon: float | None = None, max_iter: int = 80,
                 warm: dict[str, float] | None = None, max_cpu_time: float = 2.0, grid_gap: float = GRID_GAP) -> None:
        import casadi as ca

        if objective not in OBJECTIVES:
            raise ValueError(f"tune_nlp.objective: expected one of {', '.join(OBJECTIVES)}, got {objective!r}")
        t_build = time.perf_counter()
        self.spec, self.objective = spec, objective
        m = spec.margins
        eps = 1e-6  # keep Ipopt's constraint tolerance inside the required margins
        dt = spec.dt
        H = spec.task.horizon if horizon is None else horizon
        N = math.ceil(H / dt)
        # scenarios: every worst state with the nominal constants and, when the task asks for robustness d,
        # with (k1, k2, a1, a2) scaled by (1-d, 1+d, 1+d, 1-d): less damping and more stiffness, the direction
        # that enlarges the overshoot (which is what makes the 2 % settling time jump)
        d = spec.task.robustness
        mults = [(1.0, 1.0, 1.0, 1.0)] + ([(1 - d, 1 + d, 1 + d, 1 - d)] if d > 0 else [])
        self.scenarios = [(z0, f) for z0 in spec.worst_states for f in mults]
        S = len(self.scenarios)
        xb, pb = spec.band
        r_fix = 1.0 - m.spectral_radius - eps
        ud_lo, ud_hi = (spec.u_d, spec.u_d)  # u_d is fixed here (a maximised u_d is chosen by the tuner first)
        self.N, self.S, self.dt = N, S, dt
        Ps = ca.SX.sym("p", 6)
        nss = SimpleNamespace(**{n: Ps[i] for i, n in enumerate(_NAMES)})
        z = ca.SX.sym("z", 2)
        xn, pn = law.sampled_step(z[0], z[1], nss, dt, CASADI.get())
        F = ca.Function("F", [z, Ps], [ca.vertcat(xn, pn)])
        W = ca.Function("W", [z, Ps], [law.law(z[0], z[1], nss, CASADI.get())[1]])
        P = ca.MX.sym("p", 6)
        R = ca.MX.sym("r")
        ns = SimpleNamespace(**{n: P[i] for i, n in enumerate(_NAMES)})
        FN, WN = F.map(N), W.map(N + 1)

        Zs = [ca.MX.sym(f"Z{s}", 2, N + 1) for s in range(S)]
        w_list = [P, R] + [ca.vec(Z) for Z in Zs]
        g, lbg, ubg = [], [], []

        def add(expr: Any, lo: float, hi: float) -> None:
            g.append(expr)
            n = expr.numel()
            lbg.extend([lo] * n)
            ubg.extend([hi] * n)

        k1, k2, a1, a2, k, ud = (P[i] for i in range(6))
        om_g = None
        if spec.task.turn_rate_bound == "tight":
            # omega on the state grid (at the smallest k allowed: covers every larger k, see TurnRateGrid)
            # the states that are hull vertices for some (a1, a2) of a 15 x 15 log grid (see TurnRateGrid.prune)
            grid = turn_rate_grid(spec).prune(np.geomspace(0.01, 10.0, 15), np.geomspace(0.01, 20.0, 15))
            om_g = k1 * ca.DM(grid.phi) / (a1 + ca.DM(grid.phi)) + k2 * ca.DM(grid.c2) / (a2 + ca.DM(np.abs(grid.x)))
        # every named limit on the constants from its catalogue entry (no_chatter is stated along the trajectories
        # below, caution as the lower bound of k)
        form = CasadiForm(spec, k1, k2, a1, a2, k, ud, ns, R, om_g, eps, grid_gap)
        for e in CATALOGUE:
            for expr, lo, hi in (e.casadi(form) if e.casadi is not None else ()):
                add(expr, lo, hi)
        th = spec.validity_angle - m.sonar_validity - eps
        J = self._trajectories(Zs, P, FN, WN, add, eps, objective)
        J = R if objective == "decay" else J / (S * H * H if objective == "settling" else S * H)

        # where each trajectory starts in the decision vector (from the layout, not by hand)
        starts = np.cumsum([0] + [int(w.numel()) for w in w_list])
        self._z_start = starts[2:2 + S]
        self._n_const = int(starts[2])
        wvec = ca.vertcat(*w_list)
        gvec = ca.vertcat(*g)
        lbx, ubx, x0w = self._bounds_and_warm(warm, th, r_fix, (ud_lo, ud_hi))
        opts: dict[str, Any] = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": max_iter,
                "ipopt.tol": 1e-8, "ipopt.acceptable_tol": 1e-5,
                "ipopt.max_cpu_time": max_cpu_time * len(mults)}
        self._nlp, self._opts = {"x": wvec, "f": J, "g": gvec}, opts
        self._solvers: dict[tuple[int | None, float], Any] = {}
        self.solver = ca.nlpsol("tune", "ipopt", self._nlp, opts)
        self.lbx, self.ubx, self.lbg, self.ubg = np.array(lbx), np.array(ubx), lbg, ubg
        self.x_warm = np.array(x0w)
        self.band_bounds = (BAND_FACTOR * xb, BAND_FACTOR * pb)  # inside the band: robust to small gain changes
        self.build_seconds = time.perf_counter() - t_build

    def _trajectories(self, Zs: list[Any], P: Any, FN: Any, WN: Any, add: Callable[[Any, float, float], None],
                      eps: float, objective: str) -> Any:
        """The shooting constraints and ``no_chatter`` along every scenario's trajectory; returns the unnormalised
        objective (time-weighted or plain squared error normalised by the settling band)."""
        import casadi as ca

        spec, N, dt = self.spec, self.N, self.dt
        xb, pb = spec.band
        dwb = (1 - spec.margins.chatter) * spec.chatter_bound - eps
        J = 0
        tgrid = np.arange(N + 1) * dt
        for s, Z in enumerate(Zs):
            f = self.scenarios[s][1]
            Pf = ca.vertcat(P[0] * f[0], P[1] * f[1], P[2] * f[2], P[3] * f[3], P[4], P[5])
            add(ca.vec(Z[:, 1:] - FN(Z[:, :-1], ca.repmat(Pf, 1, N))), 0.0, 0.0)  # shooting
            om = WN(Z, ca.repmat(Pf, 1, N + 1))
            add(ca.vec(om[1:] - om[:-1]), -dwb, dwb)  # no_chatter along the trajectory
            e = (Z[0, :] / xb) ** 2 + (Z[1, :] / pb) ** 2
            if objective == "settling":
                J = J + ca.sum2(e * ca.DM(tgrid).T) * dt
            elif objective == "ise":
                J = J + ca.sum2(e) * dt
        return J

    def _bounds_and_warm(self, warm: dict[str, float] | None, th: float, r_fix: float,
                         ud_range: tuple[float, float]) -> tuple[list[float], list[float], list[float]]:
        """Variable bounds and the warm start: constants positive (``k`` at least the caution's), the Jury radius in
        ``(0, r_fix]``, states inside the walls and the sonar validity ``th``; the warm trajectories are the warm
        constants simulated (:func:`~corridornav.design.tuning.constraints.simulate_sampled`), clipped to the bounds."""
        from .constraints import simulate_sampled

        spec, N = self.spec, self.N
        big = 100.0
        k_lo = spec.task.caution * spec.u_d / spec.x_op * (1 + 1e-6) if spec.task.caution > 0 else 0.0  # caution
        # (a1, a2) inside constraints.A1_RANGE, A2_RANGE (unbounded, Ipopt drove a2 to 100: see A2_RANGE)
        lbx = [1e-3, 1e-3, A1_RANGE[0], A2_RANGE[0], k_lo, ud_range[0], 0.05]
        ubx = [big, big, A1_RANGE[1], A2_RANGE[1], big, ud_range[1], r_fix]
        warm = warm or {"k1": 0.1, "k2": 0.5, "a1": 0.5, "a2": 1.0, "k": 0.0}
        x0w = [warm["k1"], warm["k2"], warm["a1"], warm["a2"], max(warm.get("k", 0.0), k_lo), warm.get("u_d", spec.u_d),
               r_fix]
        for z0, f in self.scenarios:
            lbs = np.tile([-spec.clearance, -th], N + 1)
            ubs = np.tile([spec.clearance, th], N + 1)
            lbs[:2] = ubs[:2] = z0
            lbx += lbs.tolist()
            ubx += ubs.tolist()
            wg = SimpleNamespace(k1=x0w[0] * f[0], k2=x0w[1] * f[1], a1=x0w[2] * f[2], a2=x0w[3] * f[3], k=x0w[4],
                                 u_d=x0w[5])
            X, Ph, _ = simulate_sampled(wg, z0, spec.dt, N)
            Zw = np.vstack([X, Ph])
            Zw[0] = np.clip(Zw[0], -spec.clearance, spec.clearance)
            Zw[1] = np.clip(Zw[1], -th, th)
            x0w += Zw.T.reshape(-1).tolist()
        return lbx, ubx, x0w

    def solve(self, x_init: np.ndarray | None = None, settle_by: float | None = None,
              max_iter: int | None = None, cpu_factor: float = 1.0) -> tuple[NLPResult, np.ndarray]:
        """One Ipopt solve; ``settle_by`` (s) adds the band ``|x| <= xb, |phi| <= pb`` from that time on.

        Returns the result and the full primal vector (to warm-start the next solve).
        """
        lbx, ubx = self.lbx.copy(), self.ubx.copy()
        if settle_by is not None:
            n0 = max(1, math.ceil(settle_by / self.dt))
            xb, pb = self.band_bounds
            for s in range(self.S):
                idx = self._z_start[s] + 2 * np.arange(n0, self.N + 1)
                lbx[idx] = np.maximum(lbx[idx], -xb)
                ubx[idx] = np.minimum(ubx[idx], xb)
                lbx[idx + 1] = np.maximum(lbx[idx + 1], -pb)
                ubx[idx + 1] = np.minimum(ubx[idx + 1], pb)
        x0 = self.x_warm if x_init is None else np.clip(x_init, lbx, ubx)
        t0 = time.perf_counter()
        solver = self.solver if (max_iter is None and cpu_factor == 1.0) else self._limited(max_iter, cpu_factor)
        try:
            sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg)
        except RuntimeError as exc:  # a CasADi evaluation error is a failed solve, never a traceback for the user
            msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else "RuntimeError"
            return (NLPResult(params={n: float(x0[i]) for i, n in enumerate(_NAMES)}, status=f"casadi_error: {msg[:120]}",
                              success=False, seconds=time.perf_counter() - t0, build_seconds=self.build_seconds,
                              iterations=-1, objective=math.nan), np.asarray(x0, float))
        secs = time.perf_counter() - t0
        st = solver.stats()
        xs = np.asarray(sol["x"]).ravel()
        # Ipopt relaxes bounds by ~1e-8; clip the constants back (every constraint is re-checked afterwards)
        params = {n: float(min(max(xs[i], self.lbx[i]), self.ubx[i])) for i, n in enumerate(_NAMES)}
        trajs = xs[self._n_const:].reshape(self.S, self.N + 1, 2).transpose(0, 2, 1)
        res = NLPResult(params=params, status=str(st.get("return_status", "unknown")), success=bool(st.get("success", False)),
                        seconds=secs, build_seconds=self.build_seconds, iterations=int(st.get("iter_count", -1)),
                        objective=float(sol["f"]), trajectories=trajs)
        return res, xs

    def _limited(self, max_iter: int | None, cpu_factor: float) -> Any:
        """A solver with other iteration / CPU limits (built once per setting; an MX build takes ~0.1 s)."""
        import casadi as ca

        key = (max_iter, cpu_factor)
        if key not in self._solvers:
            opts = dict(self._opts)
            if max_iter is not None:
                opts["ipopt.max_iter"] = max_iter
            opts["ipopt.max_cpu_time"] = self._opts["ipopt.max_cpu_time"] * cpu_factor
            self._solvers[key] = ca.nlpsol("tune_limited", "ipopt", self._nlp, opts)
        return self._solvers[key]


def solve_nlp(spec: DesignSpec, warm: dict[str, float], objective: str = "settling", horizon: float | None = None,
              max_iter: int = 200) -> NLPResult:
    """One solve of the multiple-shooting design from the warm start ``warm`` (``k1, k2, a1, a2, k``, optional ``u_d``).

    Raises
    ------
    ValueError
        Unknown objective.
    """
    return ShootingProblem(spec, objective, horizon, max_iter, warm).solve()[0]
