"""The controller a user runs on the robot every period: estimator + law + avoidance + saturation.

One :class:`Controller` serves ``N`` robots at once (``N = 1`` on a real robot, thousands in the
simulator's batch) and implements :class:`~corridornav.design.stack.interface.BatchController`.
Each period (:meth:`Controller.step`):

1-3. the :class:`~corridornav.design.stack.estimator.Estimator` turns readings and wheel speeds
   into the estimate of ``(x_tilde, phi)`` (eqs. 16-28, Table 1), switching the followed wall or
   corridor at corners and junctions;
4. the law (eqs. 3, 7, 9) runs on the estimate (or on the true state, ``state_source="true"``);
   the impedance avoidance (eqs. 11-15, :mod:`.avoidance`) adds ``omega_p`` and scales ``u`` by
   ``cos(psi)``;
5. the robot's limits are applied last (:func:`~corridornav.design.stack.interface.saturate`).

Everything the controller computed is in ``Command.info`` (see :meth:`Controller.step`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from corridornav.analysis.gains import GainSet
from corridornav.analysis.law import commands

from ..robot import RobotProfile
from ._kernels import avoidance_inputs, command_glue, info_arrays, law_commands, nees_2x2
from .avoidance import Avoidance, AvoidanceSettings
from .estimator import ESTIMATORS, Estimate, Estimator, EstimatorSettings, _period_kernels, settings_from_kwargs
from .fuzzy import FuzzyCovariance
from .interface import Command, Mode, Observation, saturate

__all__ = ["ESTIMATORS", "STATE_SOURCES", "Controller"]

STATE_SOURCES = ("estimate", "true")


class Controller:
    """Corridor / wall-following controller: :class:`Estimator` + law + avoidance + saturation.

    Parameters
    ----------
    gains : GainSet
        The law's and the avoidance's constants.
    robot : RobotProfile
        Limits, geometry, sonar ring, odometry error model, control period.
    mode : Mode or {"corridor", "wall-left", "wall-right"}
        Centre the corridor, or follow the wall on that side at ``d_wall``.
    d_wall : float, m
        Desired wall distance (wall modes), measured from the robot's centre.
    estimator : EstimatorSettings or {"fuzzy", "fixed", "sonar", "odometry"}
        The estimator's settings, or only its kind (the last three are ablations).
    state_source : {"estimate", "true"}
        Feed the law with the estimate, or with ``Observation.true_state`` (the estimator still
        runs, for diagnostics).
    avoidance : bool or AvoidanceSettings
        Add the impedance obstacle avoidance (True: default settings; ``AvoidanceSettings(policy=
        "legacy")`` for the first build's selection).
    fuzzy : FuzzyCovariance, optional
        Rule base; default :meth:`FuzzyCovariance.for_ring` of the robot's side pairs.
    branch : {"right", "left"}, optional
        Corridor mode: the branch taken at a T-junction (overrides ``EstimatorSettings.branch``).
    record : bool
        Keep every period's ``Command.info`` (plus ``t``) in :attr:`history` (for plots such as
        the paper's Figs. 9 and 11; memory grows with N and the run's length).
    **estimator_kwargs
        Fields of :class:`EstimatorSettings` by name (``initial_std``, ``gate``, ``gate_reset``,
        ``corner_switch``, ...), the first build's keywords; with ``lane`` and ``sector`` of
        :class:`AvoidanceSettings`. ``backend`` (``"compiled"`` or ``"reference"``) sets the estimator's, the
        avoidance's and the glue's between them (:attr:`backend`): ``"reference"`` runs the whole period in numpy,
        the oracle of the compiled one.

    Examples
    --------
    >>> from corridornav.analysis import load_gains
    >>> from corridornav.design import load_robot, Observation
    >>> robot = load_robot("pioneer-2dx")
    >>> ctl = Controller(load_gains("paper"), robot)
    >>> ctl.reset(1)
    >>> r = np.full((1, 16), 5.0); r[0, [0, 15, 7, 8]] = 0.564
    >>> cmd = ctl.step(Observation(t=0.0, ranges=r, fresh=np.ones((1, 16), bool), wheel_speeds=np.zeros((1, 2))))
    >>> round(float(cmd.u[0]), 3), round(float(cmd.omega[0]), 3)
    (0.3, 0.0)
    """

    def __init__(self, gains: GainSet, robot: RobotProfile, mode: Mode | str = "corridor", d_wall: float | None = None, *,
                 estimator: EstimatorSettings | str = "fuzzy", state_source: str = "estimate",
                 avoidance: bool | AvoidanceSettings = True, fuzzy: FuzzyCovariance | None = None,
                 branch: str | None = None, record: bool = False, **estimator_kwargs: Any) -> None:
        if not isinstance(gains, GainSet):
            raise TypeError(f"Controller.gains: expected a GainSet, got {type(gains).__name__}")
        if not isinstance(robot, RobotProfile):
            raise TypeError(f"Controller.robot: expected a RobotProfile, got {type(robot).__name__}")
        self.mode = Mode.parse(mode, "Controller.mode")
        if state_source not in STATE_SOURCES:
            raise ValueError(f"Controller.state_source: expected one of {', '.join(STATE_SOURCES)}, got {state_source!r}")
        av_kw: dict[str, Any] = {k: estimator_kwargs.pop(k) for k in ("lane", "sector") if k in estimator_kwargs}
        if "backend" in estimator_kwargs:  # the whole period's, the avoidance's too
            av_kw["backend"] = estimator_kwargs["backend"]
        if isinstance(estimator, EstimatorSettings):
            if estimator_kwargs:
                raise TypeError(f"Controller: unexpected keyword {sorted(estimator_kwargs)[0]!r} with an EstimatorSettings")
            est_settings = estimator
        else:
            est_settings = settings_from_kwargs({"estimator": estimator, **estimator_kwargs})
        if branch is not None:
            est_settings = settings_from_kwargs({**est_settings.__dict__, "branch": branch})
        if self.mode is not Mode.CORRIDOR and (d_wall is None or not _is_positive(d_wall)):
            raise ValueError(f"Controller.d_wall: expected a positive number in m, got {d_wall!r}")
        self.estimator_obj = Estimator(robot, self.mode, d_wall, est_settings, fuzzy)
        #: How the glue between the estimator, the law and the avoidance runs (``"compiled"``: the numba twins of
        #: :meth:`_avoidance`'s inputs, :meth:`_speed` and :func:`.saturate`; ``"reference"``: numpy), as the
        #: estimator's settings say.
        self.backend = est_settings.backend
        self.gains, self.robot, self.d_wall = gains, robot, d_wall
        self.estimator = est_settings.kind
        self.state_source = state_source
        self.use_avoidance = avoidance is not False
        av_settings = avoidance if isinstance(avoidance, AvoidanceSettings) else AvoidanceSettings()
        if av_kw:
            av_settings = AvoidanceSettings(**{**av_settings.__dict__, **av_kw})
        if av_settings.lane is None:
            av_settings = AvoidanceSettings(**{**av_settings.__dict__, "lane": robot.half_width + av_settings.lane_margin})
        rear = float(-np.min(np.asarray(robot.footprint)[:, 0]))  # centre to the footprint's rear edge, m
        front = float(np.max(np.asarray(robot.footprint)[:, 0]))  # centre to the footprint's front edge, m
        self.avoid = Avoidance(gains, robot.sonar, settings=av_settings, rear=rear, front=front,
                               half_width=float(robot.half_width))
        self.record = bool(record)
        self.history: list[dict[str, Any]] = []
        self.n = 0
        #: The compiled period in three calls (:mod:`._period_kernels`): the compiled backend (the estimator's and the
        #: avoidance's) with the avoidance on and a filter behind the estimate (not the held "sonar" estimate). Else,
        #: or for input it does not take, the kernels one by one (:meth:`_step_fused` returns None).
        self._fused = (self.backend == "compiled" and self.avoid.backend == "compiled" and self.use_avoidance
                       and self.estimator != "sonar")

    # ------------------------------------------------------------------ state
    @property
    def settings(self) -> EstimatorSettings:
        """The estimator's settings."""
        return self.estimator_obj.settings

    @property
    def geometry(self) -> Any:
        """The side pairs the mode uses (:func:`~corridornav.design.stack.sonar_state.side_geometry`)."""
        return self.estimator_obj.geometry

    @property
    def filter(self) -> Any:
        """The estimator's information filter."""
        return self.estimator_obj.filter

    def reset(self, n: int, initial_state: np.ndarray | None = None) -> None:
        """Start ``n`` robots; ``initial_state`` (n, 2) is the prior guess of ``(x_tilde, phi)`` (default 0)."""
        self.estimator_obj.reset(n, initial_state)
        self.n = int(n)
        self.avoid.reset(self.n)
        self.history = []

    @property
    def state_estimate(self) -> np.ndarray:
        """Current estimate of ``(x_tilde, phi)``, shape (N, 2)."""
        return self.estimator_obj.x

    @property
    def covariance(self) -> np.ndarray:
        """Current covariance of the estimate, shape (N, 2, 2)."""
        return self.estimator_obj.P

    # ------------------------------------------------------------------ step
    def step(self, obs: Observation) -> Command:
        """One control period for the ``N`` robots.

        Returns
        -------
        Command
            ``u``, ``omega`` after saturation, ``saturated``, and ``info`` with:
            ``state_estimate`` (N, 2), ``covariance`` (N, 2, 2), ``state_used`` (N, 2) (what the
            law saw), ``sonar_state`` (N, 2), ``sonar_valid`` (N, 2), ``sonar_used`` (N,),
            ``gate_rejected`` (N,), ``relocalised`` (N,), ``corner_switch`` (N,), ``turn`` (N,),
            ``follow`` (N,) the followed wall's side (+1 left, -1 right, 0 corridor), ``wall_lost`` (N,),
            ``odometry_state`` (N, 2) (eq. 20 from the last estimate), ``d_left``, ``d_right``,
            ``diff`` (N,), ``r1``, ``r2`` (N,) fuzzy covariance factors, ``weight_sonar`` (N,) the
            sonar's share ``tr(I_sonar)/tr(Y)`` of the fused information, ``psi``, ``omega_p``,
            ``x_a``, ``f_t``, ``f_r``, ``speed`` (the governor's factor on ``u``), ``obstacle``,
            ``remembered``, ``gap_left``, ``gap_right``, ``swing_refused`` (N,), ``u_command``, ``omega_command`` (before
            saturation), ``nees`` (N,) when ``Observation.true_state`` is given.

        Raises
        ------
        ValueError
            Readings of the wrong shape or negative, NaN wheel speeds, time not increasing,
            missing true state for ``state_source="true"``.
        """
        if self.state_source == "true" and self.n and obs.true_state is None:
            raise ValueError("Observation.true_state: expected an array of shape (N, 2) for state_source='true', got None")
        if self._fused:
            cmd = self._step_fused(obs)
            if cmd is not None:
                return cmd
        t_prev = self.estimator_obj._t
        est = self.estimator_obj.step(obs)
        dt = self.robot.dt if t_prev is None else float(obs.t) - t_prev
        x_use = np.asarray(obs.true_state, dtype=float).copy() if self.state_source == "true" else est.x
        u, w = self._law(x_use)
        compiled = self.backend == "compiled" and x_use.dtype == np.float64 and x_use.shape == (self.n, 2)
        av = self._avoidance(np.asarray(obs.ranges, dtype=float).reshape(self.n, -1), x_use, est, obs, dt, compiled)
        if compiled:
            u_c, w_c, u_s, w_s, sat = self._commands_compiled(u, w, x_use, av, est)
        else:
            u_c = self._speed(u, x_use, av, est)
            w_c = w + av["omega_p"]
            u_s, w_s, sat = saturate(u_c, w_c, self.robot)  # the robot's limits, last
        info = self._info(est, x_use, av, u_c, w_c, obs, compiled)
        if self.record:
            self.history.append({"t": float(obs.t), "u": u_s.copy(), "omega": w_s.copy(), "saturated": sat.copy(), **info})
        return Command(u=u_s, omega=w_s, saturated=sat, info=info)

    def _step_fused(self, obs: Observation) -> Command | None:
        """:meth:`step` in three compiled calls (:mod:`._period_kernels`): the same kernels on the same arrays in the
        same order, so the same numbers; None for input the common case does not cover (:meth:`step` then runs the
        kernels one by one, and names what is wrong)."""
        ts = obs.true_state
        has_true = ts is not None
        true_x = _EMPTY2
        if has_true:
            true_x = np.asarray(ts, dtype=float)
            if true_x.shape != (self.n, 2):
                return None
            if not (true_x.flags.c_contiguous and true_x.flags.writeable):  # one compiled signature for every caller
                true_x = true_x.copy()
        est_obj, av, g, robot = self.estimator_obj, self.avoid, self.gains, self.robot
        if av._scratch[2].shape[1] != self.n:
            return None
        inputs = est_obj.fused_inputs(obs)
        if inputs is None:
            return None
        r, fresh, wheels, dt, tab = inputs
        k = _period_kernels()
        ic, c, idx, front_idx, front_x, front_cos, c1, c2 = est_obj._kernel_args
        f = est_obj.filter
        corridor = self.mode is Mode.CORRIDOR
        av_c, av_ic, av_tab, nbi, nbb = av._kernel_args
        sm, bm, sn, bn, pf, pb, push_x, push_y = av._scratch
        (fo, bo, P, y, Y, y_pred, Y_pred, x_use, u, w, rows, bounds, av_fo, av_bo, n_push) = k.period_middle(
            r, fresh, wheels, dt, tab, f.y, f.Y, est_obj._age, est_obj._interval, est_obj._held, est_obj._held_P,
            est_obj._rejects, est_obj._locked, est_obj._await_new_wall, est_obj._turn, est_obj._width, est_obj._wide,
            est_obj._follow, est_obj._lost, est_obj._gone_k, est_obj._broke_k, est_obj._ended_k, est_obj._open["left"],
            est_obj._open["right"], ic, c, idx, front_idx, front_x, front_cos, c1, c2, *est_obj._kernel_ends, true_x,
            self.state_source == "true", g.k1, g.k2, g.a1, g.a2, g.k, g.u_d, corridor, robot.track_width, av_c, av_ic,
            av_tab, nbi, nbb, sm, bm, sn, bn, av.x_a, av.side, av._mx, av._my, av._mem, av._age, av._mlo, av._mhi, push_x,
            push_y)
        est = est_obj._compiled_estimate(fo, bo, P, y, Y, y_pred, Y_pred)
        # the bearings of the remembered points that push: numpy's arctan2, as the reference (Avoidance._step_compiled)
        push_b = np.arctan2(push_y[:n_push], push_x[:n_push]) if n_push else _EMPTY
        st = av.settings
        contact = st.contact_depth is not None and corridor
        witness = av._witness(rows[3]) if contact else _NO_WITNESS
        target = st.target_speed and st.policy == "free-space" and corridor
        out, sat, z, masks, nees = k.period_end(
            dt, math.exp(-g.K * dt / g.B), av_c, av_ic, av_tab, sm, bm, sn, bn, av.x_a, av.side, av._stuck,
            av._committed, av._mx, av._my, av._mem, av._mlo, av._mhi, push_b, av_fo, av_bo, pf, pb,
            bounds if corridor else _EMPTY2, corridor, witness, contact, rows, u, w, x_use, est_obj._turn, target,
            g.u_d, g.k, robot.omega_max, robot.track_width / 2, robot.wheel_speed_max, fo, bo, true_x, has_true,
            f.Y)
        avd = {"psi": av_fo[0], "omega_p": av_fo[1], "x_a": av_fo[2], "f_t": av_fo[3], "f_r": av_fo[4],
               "obstacle": av_bo[0], "remembered": av_bo[1], "gap_left": av_fo[5], "gap_right": av_fo[6],
               "speed": av_fo[7], "swing_refused": av_bo[2]}
        s = est.sonar
        info: dict[str, Any] = {
            "state_estimate": est.x, "covariance": est.P, "state_used": x_use, "sonar_state": z, "sonar_valid": s.valid,
            "sonar_used": masks[0], "gate_rejected": masks[1], "relocalised": masks[2], "corner_switch": est.switched,
            "turn": est.turn, "follow": est.follow, "wall_lost": est.wall_lost, "odometry_state": est.x_odo,
            "d_left": s.d_left, "d_right": s.d_right, "diff": s.diff, "r1": est.r1, "r2": est.r2,
            "weight_sonar": est.weight_sonar, "u_command": out[0], "omega_command": out[1], **avd,
        }
        if has_true:
            info["nees"] = nees
        u_s, w_s = out[2], out[3]
        if self.record:
            self.history.append({"t": float(obs.t), "u": u_s.copy(), "omega": w_s.copy(), "saturated": sat.copy(), **info})
        return Command(u=u_s, omega=w_s, saturated=sat, info=info)

    def _law(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eqs. (3), (7), (9) on ``x`` (N, 2): the compiled twin of :func:`~corridornav.analysis.law.commands`."""
        g = self.gains
        if x.dtype != np.float64 or x.ndim != 2 or x.shape[1] != 2:
            return commands(x[:, 0], x[:, 1], g)
        return law_commands(np.ascontiguousarray(x[:, 0]), np.ascontiguousarray(x[:, 1]), g.k1, g.k2, g.a1, g.a2, g.k,
                            g.u_d)

    def _speed(self, u: np.ndarray, x: np.ndarray, av: dict[str, np.ndarray], est: Estimate) -> np.ndarray:
        """Eq. (15)'s ``u cos(psi)`` and the governor's factor (docs/controller.md), shape (N,), m/s.

        While the avoidance holds ``psi != 0`` and ``AvoidanceSettings.target_speed`` is on, ``u`` is the
        speed along the rotated target, ``max(u_d - k |x_tilde|, 0) cos(psi)``, not eq. (9)'s speed along
        the corridor, ``max(u_d - k |x_tilde|, 0) max(cos(phi), 0) cos(psi)``: a robot turned away from the
        corridor's direction by an obstacle (``|phi| >= 90 deg`` in a pocket) would otherwise get
        ``u = 0`` and only turn on the spot. ``u >= 0`` either way (the Lyapunov argument's condition).
        """
        psi = av["psi"]
        if self.avoid.settings.target_speed and self.avoid.settings.policy == "free-space":
            g = self.gains
            along = np.maximum(g.u_d - g.k * np.abs(x[:, 0]), 0.0)
            # only about an obstacle in corridor mode: a turn the avoidance makes at a corner or junction, or in
            # a wall mode, is the law's to slow down (measured: docs/controller.md)
            obstacle_turn = (psi != 0.0) & (est.turn == 0) & (self.mode is Mode.CORRIDOR)
            u = np.where(obstacle_turn, along, u)
        return u * np.cos(psi) * av["speed"]

    def _commands_compiled(self, u: np.ndarray, w: np.ndarray, x: np.ndarray, av: dict[str, np.ndarray],
                           est: Estimate) -> tuple[np.ndarray, ...]:
        """:meth:`_speed`, ``w + omega_p`` and :func:`.saturate` in one numba pass (:func:`._kernels.command_glue`)."""
        g, robot, st = self.gains, self.robot, self.avoid.settings
        target = st.target_speed and st.policy == "free-space" and self.mode is Mode.CORRIDOR
        out, sat = command_glue(np.ascontiguousarray(u, dtype=float), np.ascontiguousarray(w, dtype=float), av["psi"],
                                av["omega_p"], av["speed"], np.ascontiguousarray(x[:, 0]), np.asarray(est.turn, dtype=float),
                                target, g.u_d, g.k, robot.omega_max, robot.track_width / 2, robot.wheel_speed_max)
        return out[0], out[1], out[2], out[3], sat

    def _avoidance(self, r: np.ndarray, x_use: np.ndarray, est: Estimate, obs: Observation, dt: float,
                   compiled: bool = False) -> dict[str, np.ndarray]:
        """Eqs. (11)-(15): away from a followed wall (toward its side once it ended), toward the branch after a junction."""
        n = self.n
        if not self.use_avoidance:
            z0 = np.zeros(n)
            return {"psi": z0, "omega_p": z0, "x_a": z0, "f_t": z0, "f_r": z0, "speed": np.ones(n), "obstacle": np.zeros(n, bool),
                    "remembered": np.zeros(n, bool), "gap_left": z0, "gap_right": z0, "swing_refused": np.zeros(n, bool)}
        wheels = obs.wheel_speeds
        if compiled and type(wheels) is np.ndarray and wheels.dtype == np.float64 and wheels.shape == (n, 2):
            corridor = self.mode is Mode.CORRIDOR
            rows, bounds_c = avoidance_inputs(
                wheels, x_use, np.asarray(est.turn, dtype=float), np.asarray(est.wall_lost, dtype=bool),
                np.asarray(est.follow, dtype=float), corridor, self.estimator_obj._width, self.robot.track_width)
            u_m, w_m, x0, x1, force_c = rows[0], rows[1], rows[2], rows[3], rows[4]
            if corridor:
                return self.avoid.step(r, x0, dt, None, motion=(u_m, w_m), force=force_c, bounds=bounds_c, heading=x1)
            return self.avoid.step(r, x0, dt, force_c, motion=(u_m, w_m), force=force_c)
        from .odometry import body_velocity

        u_m, w_m = body_velocity(np.asarray(obs.wheel_speeds, dtype=float).reshape(n, 2), self.robot.track_width)
        bounds = None
        if self.mode is Mode.CORRIDOR:
            prefer = None
            force = est.turn
            # the walls where the estimate puts them bound the gaps (no echo is not free space)
            half = self.estimator_obj.width / 2
            bounds = np.stack([half - x_use[:, 0], half + x_use[:, 0]], axis=1)
        else:
            # away from the followed wall; once it has ended, toward its side (round its end)
            force = np.where(est.turn != 0, est.turn, np.where(est.wall_lost, est.follow, -est.follow))
            prefer = force
        heading = x_use[:, 1] if self.mode is Mode.CORRIDOR else None
        return self.avoid.step(r, x_use[:, 0], dt, prefer, motion=(u_m, w_m), force=force, bounds=bounds, heading=heading)

    def _info(self, est: Estimate, x_use: np.ndarray, av: dict[str, np.ndarray], u_c: np.ndarray, w_c: np.ndarray,
              obs: Observation, compiled: bool = False) -> dict[str, Any]:
        s = est.sonar
        if compiled and all(type(m) is np.ndarray and m.dtype == np.bool_ and m.shape == (self.n, 2)
                            for m in (est.used, est.rejected, est.relocalised)):
            z, masks = info_arrays(np.asarray(s.x_tilde, dtype=float), np.asarray(s.phi, dtype=float), est.used,
                                   est.rejected, est.relocalised)
            used, rejected, reloc = masks[0], masks[1], masks[2]
        else:
            z, used, rejected, reloc = s.z, est.used.any(axis=1), est.rejected.any(axis=1), est.relocalised.any(axis=1)
        info: dict[str, Any] = {
            "state_estimate": est.x, "covariance": est.P, "state_used": x_use, "sonar_state": z, "sonar_valid": s.valid,
            "sonar_used": used, "gate_rejected": rejected,
            "relocalised": reloc, "corner_switch": est.switched, "turn": est.turn,
            "follow": est.follow, "wall_lost": est.wall_lost,
            "odometry_state": est.x_odo, "d_left": s.d_left, "d_right": s.d_right, "diff": s.diff, "r1": est.r1, "r2": est.r2,
            "weight_sonar": est.weight_sonar, "u_command": u_c, "omega_command": w_c, **av,
        }
        if obs.true_state is not None:
            ts = np.asarray(obs.true_state, dtype=float)
            # the filter's information matrix is P^-1 (eq. 22); the held "sonar" estimate has no filter behind it
            Y = self.filter.Y if self.estimator != "sonar" else np.linalg.inv(est.P)
            if compiled and ts.shape == (self.n, 2) and Y.dtype == np.float64 and Y.shape == (self.n, 2, 2):
                info["nees"] = nees_2x2(ts, est.x, Y)
            else:  # the kernel's closed form, operation by operation
                e0, e1 = ts[:, 0] - est.x[:, 0], ts[:, 1] - est.x[:, 1]
                info["nees"] = e0 * (Y[:, 0, 0] * e0 + Y[:, 0, 1] * e1) + e1 * (Y[:, 1, 0] * e0 + Y[:, 1, 1] * e1)
        return info


_EMPTY = np.zeros(0)
_EMPTY2 = np.zeros((0, 2))
_NO_WITNESS = np.zeros((0, 0), dtype=bool)
def _is_positive(v: Any) -> bool:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return False
    return math.isfinite(f) and f > 0
