"""What a run produces: :class:`SimResult` (one robot) and :class:`BatchResult` (N robots), saved as npz + JSON.

The summary of a run is a frozen :class:`RunMetrics`, what happened in it a list of frozen :class:`Event`. Both
also answer ``m["collision"]`` / ``m.get("collision")`` (read-only) so that code written against the former
dicts keeps working; new code uses the attributes.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from corridornav.analysis._io import ConfigError, atomic_write_bytes
from corridornav.analysis.jsonio import float_from_json, to_jsonable, write_json

__all__ = ["EVENT_KINDS", "SETTLE_BAND", "BatchResult", "Event", "RunMetrics", "SimResult", "Traces", "compute_metrics",
           "compute_metrics_batch"]

#: Settling band ``(|x_tilde| m, |phi| rad)`` of the ``settle_time`` metric.
SETTLE_BAND = (0.05, math.radians(5.0))



def _paths(path: str | Path) -> tuple[Path, Path]:
    p = Path(path)
    stem = p.with_suffix("") if p.suffix in (".npz", ".json") else p
    return stem.with_suffix(".npz"), stem.with_suffix(".json")


class _ReadOnlyMapping:
    """``x["name"]`` and ``x.get("name", default)`` over a frozen dataclass's fields (the former dict interface)."""

    def __getitem__(self, name: str) -> Any:
        if name not in self.__dataclass_fields__:  # type: ignore[attr-defined]
            raise KeyError(name)
        return getattr(self, name)

    def get(self, name: str, default: Any = None) -> Any:
        return getattr(self, name) if name in self.__dataclass_fields__ else default  # type: ignore[attr-defined]


@dataclass(frozen=True)
class RunMetrics(_ReadOnlyMapping):
    """Summary of one run (:func:`compute_metrics`).

    Attributes
    ----------
    collision : bool
        The footprint touched a surface.
    min_clearance : float, m
        Smallest footprint clearance (``inf`` for an empty run).
    max_abs_omega : float, rad/s
    max_wheel_speed : float, m/s
        ``max(|u| + |omega| b/2)``.
    rms_lateral_error, max_abs_lateral_error : float, m
        Of the true ``x_tilde``.
    max_abs_heading_error : float, rad
    distance : float, m
        Path length of the true pose.
    settle_time : float or None, s
        Time after which the state stays in :data:`SETTLE_BAND` (None: not settled at the end).
    goal_reached : bool
    time_to_goal : float or None, s
    duration : float, s
    no_echo_fraction : float
        Fraction of fresh readings that were ``range_max`` (no echo).
    """

    collision: bool
    min_clearance: float
    max_abs_omega: float
    max_wheel_speed: float
    rms_lateral_error: float
    max_abs_lateral_error: float
    max_abs_heading_error: float
    distance: float
    settle_time: float | None
    goal_reached: bool
    time_to_goal: float | None
    duration: float
    no_echo_fraction: float

    def to_dict(self) -> dict[str, Any]:
        return {f: getattr(self, f) for f in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunMetrics:
        """Read :meth:`to_dict`'s output (non-finite floats as written by :mod:`corridornav.analysis.jsonio`)."""
        missing = set(cls.__dataclass_fields__) - set(data)
        if missing:
            raise ConfigError(f"RunMetrics: expected the fields {sorted(cls.__dataclass_fields__)}, missing {sorted(missing)}")
        return cls(**{f: float_from_json(data[f]) for f in cls.__dataclass_fields__})


#: What an :class:`Event` can record.
EVENT_KINDS = ("collision", "diverged", "goal", "sonar-invalid")


@dataclass(frozen=True)
class Event(_ReadOnlyMapping):
    """Something that happened in a run.

    Attributes
    ----------
    t : float, s
    kind : str
        One of :data:`EVENT_KINDS`.
    detail : str
        One human-readable sentence.
    surface : str or None
        ``collision``: the surface touched.
    pose : tuple of float or None
        ``collision``: the pose ``(x m, y m, theta rad)`` at the contact.
    side : str or None
        ``sonar-invalid``: the side pair that read no echo.
    until : float or None, s
        ``sonar-invalid``: end of the interval.
    """

    t: float
    kind: str
    detail: str
    surface: str | None = None
    pose: tuple[float, ...] | None = None
    side: str | None = None
    until: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in EVENT_KINDS:
            raise ValueError(f"Event.kind: expected one of {', '.join(EVENT_KINDS)}, got {self.kind!r}")
        if self.pose is not None:
            object.__setattr__(self, "pose", tuple(float(v) for v in self.pose))

    def to_dict(self) -> dict[str, Any]:
        """``{"t", "kind", "detail"}`` and the fields that are set (the JSON form of runs/*.json)."""
        d = {f: getattr(self, f) for f in self.__dataclass_fields__}
        return {k: (list(v) if k == "pose" else v) for k, v in d.items() if v is not None}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Event:
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"Event: unknown keys {sorted(unknown)}; expected some of {sorted(cls.__dataclass_fields__)}")
        return cls(**data)


def compute_metrics(t: np.ndarray, pose: np.ndarray, state: np.ndarray, u: np.ndarray, omega: np.ndarray,
                    clearance: np.ndarray, track_width: float, collided: bool, goal_time: float | None,
                    ranges: np.ndarray, fresh: np.ndarray, range_max: float) -> RunMetrics:
    """Summary metrics of one run (rows ``(T,)`` of the arrays of :class:`SimResult`)."""
    x, ph = state[:, 0], state[:, 1]
    inside = (np.abs(x) <= SETTLE_BAND[0]) & (np.abs(ph) <= SETTLE_BAND[1])
    settle = None
    if inside.size and inside[-1]:
        out = np.flatnonzero(~inside)
        settle = float(t[out[-1] + 1]) if out.size else float(t[0])
    wheel = np.abs(u) + np.abs(omega) * track_width / 2
    nf = int(fresh.sum())
    return RunMetrics(
        collision=bool(collided),
        min_clearance=float(np.min(clearance)) if clearance.size else math.inf,
        max_abs_omega=float(np.max(np.abs(omega))) if omega.size else 0.0,
        max_wheel_speed=float(np.max(wheel)) if wheel.size else 0.0,
        rms_lateral_error=float(np.sqrt(np.mean(x * x))) if x.size else 0.0,
        max_abs_lateral_error=float(np.max(np.abs(x))) if x.size else 0.0,
        max_abs_heading_error=float(np.max(np.abs(ph))) if ph.size else 0.0,
        distance=float(np.sum(np.hypot(*np.diff(pose[:, :2], axis=0).T))) if len(pose) > 1 else 0.0,
        settle_time=settle,
        goal_reached=goal_time is not None,
        time_to_goal=goal_time,
        duration=float(t[-1]) if t.size else 0.0,
        no_echo_fraction=float((fresh & (ranges >= range_max)).sum() / nf) if nf else 0.0,
    )


def compute_metrics_batch(t: np.ndarray, pose: np.ndarray, state: np.ndarray, u: np.ndarray, omega: np.ndarray,
                          clearance: np.ndarray, track_width: float, collided: np.ndarray,
                          goal_time: Sequence[float | None], ranges: np.ndarray | None, fresh: np.ndarray | None,
                          range_max: float, echo_counts: tuple[np.ndarray, np.ndarray] | None = None) -> list[RunMetrics]:
    """:func:`compute_metrics` of ``G`` runs of equal length ``L`` at once (the arrays with a leading axis G).

    Shapes: ``t`` (L,), ``pose`` (G, L, 3), ``state`` (G, L, 2), ``u``, ``omega``, ``clearance`` (G, L), ``ranges``,
    ``fresh`` (G, L, n_sonar), ``collided`` (G,), ``goal_time`` G entries. Every reduction runs along one run's own
    rows, so each run's metrics are bit for bit those of :func:`compute_metrics` on its rows (a test checks it).
    ``echo_counts``, optional: each run's number of fresh readings and of fresh readings without an echo, (G,) ints,
    counted by the caller (then ``ranges`` and ``fresh`` may be None).
    """
    G, L = np.shape(u)
    if L == 0:
        rg = ranges if ranges is not None else np.zeros((G, 0, 1))
        fr = fresh if fresh is not None else np.zeros((G, 0, 1), dtype=bool)
        return [compute_metrics(t, pose[g], state[g], u[g], omega[g], clearance[g], track_width, bool(collided[g]),
                                goal_time[g], rg[g], fr[g], range_max) for g in range(G)]
    x, ph = state[:, :, 0], state[:, :, 1]
    inside = (np.abs(x) <= SETTLE_BAND[0]) & (np.abs(ph) <= SETTLE_BAND[1])
    outside = ~inside
    any_out = outside.any(axis=1)
    last_out = L - 1 - np.argmax(outside[:, ::-1], axis=1)
    wheel = np.abs(u) + np.abs(omega) * track_width / 2
    if echo_counts is not None:  # counted by the caller (integers: the same however they are summed)
        nf, no_echo = echo_counts
    else:
        assert ranges is not None and fresh is not None, "compute_metrics_batch: ranges and fresh, or echo_counts"
        nf = fresh.sum(axis=1).sum(axis=1)
        no_echo = (fresh & (ranges >= range_max)).sum(axis=1).sum(axis=1)
    cols = {
        "min_clearance": np.min(clearance, axis=1), "max_abs_omega": np.max(np.abs(omega), axis=1),
        "max_wheel_speed": np.max(wheel, axis=1), "rms_lateral_error": np.sqrt(np.mean(x * x, axis=1)),
        "max_abs_lateral_error": np.max(np.abs(x), axis=1), "max_abs_heading_error": np.max(np.abs(ph), axis=1),
    }
    d = np.diff(pose[:, :, :2], axis=1)
    distance = np.sum(np.hypot(d[:, :, 0], d[:, :, 1]), axis=1) if L > 1 else np.zeros(G)
    out = []
    for g in range(G):
        settle = None
        if inside[g, -1]:
            settle = float(t[last_out[g] + 1]) if any_out[g] else float(t[0])
        out.append(RunMetrics(
            collision=bool(collided[g]), **{k: float(v[g]) for k, v in cols.items()}, distance=float(distance[g]),
            settle_time=settle, goal_reached=goal_time[g] is not None, time_to_goal=goal_time[g], duration=float(t[-1]),
            no_echo_fraction=float(no_echo[g] / nf[g]) if nf[g] else 0.0,
        ))
    return out


@dataclass(frozen=True)
class Traces:
    """The recorded traces of a run, written once for :class:`SimResult` and :class:`BatchResult`.

    Row ``k`` is the control period starting at ``t[k]``; in a :class:`BatchResult` every trace but ``t`` has a
    leading robot axis of size N.

    Attributes
    ----------
    t : ndarray, shape (T,), s
    pose : ndarray, shape (T, 3)
        True pose ``x, y (m), theta (rad)`` at ``t``.
    state : ndarray, shape (T, 2)
        True ``(x_tilde, phi)`` against the scenario's reference at ``t``.
    estimate : ndarray, shape (T, 2)
        The controller's estimate (its ``Command.info["state_estimate"]``; NaN if it gives none).
    u, omega : ndarray, shape (T,), m/s and rad/s
        Commands issued at ``t`` and held over the period (zero in the last row and once stopped).
    saturated : ndarray, shape (T,), bool
        Whether the controller's limits changed the command.
    odometry : ndarray, shape (T, 2), m/s
        Left/right wheel rim speeds the encoders reported over the period before ``t``.
    ranges : ndarray, shape (T, n_sonar), m
        Held sonar readings the controller saw at ``t`` (NaN: never read yet).
    fresh : ndarray, shape (T, n_sonar), bool
        Readings refreshed in the period before ``t``.
    clearance : ndarray, shape (T,), m
        Smallest footprint clearance (distance to the nearest surface minus the footprint radius)
        in the period starting at ``t``: exact at every plant sub-step when the robot is within
        one period's travel of a surface, else sampled at ``t``.
    """

    t: np.ndarray
    pose: np.ndarray
    state: np.ndarray
    estimate: np.ndarray
    u: np.ndarray
    omega: np.ndarray
    saturated: np.ndarray
    odometry: np.ndarray
    ranges: np.ndarray
    fresh: np.ndarray
    clearance: np.ndarray


#: The trace fields, in order (what ``save`` writes to the npz).
_ARRAYS = tuple(f.name for f in dataclasses.fields(Traces))


@dataclass(frozen=True)
class SimResult(Traces):
    """One robot's run: the traces of :class:`Traces` (shapes ``(T, ...)``) and what became of it.

    Attributes
    ----------
    t, pose, state, estimate, u, omega, saturated, odometry, ranges, fresh, clearance : ndarray
        The traces (see :class:`Traces`; ``pose`` (T, 3), ``state`` (T, 2), ``ranges`` (T, n_sonar), ...).
    status : str
        Why the run ended: ``"goal"``, ``"duration"``, ``"collision"`` or ``"diverged"``.
    metrics : RunMetrics
        ``collision, min_clearance, max_abs_omega, max_wheel_speed, rms_lateral_error, distance,
        settle_time`` (band :data:`SETTLE_BAND`), ``goal_reached, time_to_goal, ...``.
    events : list of Event
        Collisions, divergence, goal, sonar-invalid intervals, in time order.
    meta : dict
        What produced it: robot, gains, scenario, seed, options, controller, versions.
    """

    status: str
    metrics: RunMetrics
    events: list[Event] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def collided(self) -> bool:
        return self.status == "collision"

    def summary(self) -> str:
        """A few human-readable lines."""
        m = self.metrics
        lines = [f"run {self.meta.get('scenario', {}).get('name', '?')}: {self.status} at t = {self.t[-1]:.1f} s"]
        lines.append(f"  distance {m['distance']:.2f} m, RMS x_tilde {m['rms_lateral_error']:.3f} m, "
                     f"min clearance {m['min_clearance']:.3f} m, max |omega| {m['max_abs_omega']:.3f} rad/s, "
                     f"max wheel speed {m['max_wheel_speed']:.3f} m/s")
        st = m.get("settle_time")
        lines.append(f"  settle time {'-' if st is None else f'{st:.1f} s'}, goal "
                     f"{'reached at {:.1f} s'.format(m['time_to_goal']) if m['goal_reached'] else 'not reached'}, "
                     f"no-echo readings {100 * m['no_echo_fraction']:.0f} %")
        for e in self.events:
            if e.kind in ("collision", "diverged"):
                lines.append(f"  {e.kind} at t = {e.t:.2f} s: {e.detail}")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: status, metrics, events, meta (no arrays; see :mod:`corridornav.analysis.jsonio`)."""
        return to_jsonable({"status": self.status, "metrics": self.metrics.to_dict(),
                            "events": [e.to_dict() for e in self.events], "meta": self.meta})

    def save(self, path: str | Path) -> tuple[Path, Path]:
        """Write ``<stem>.npz`` (arrays) and ``<stem>.json`` (status, metrics, events, meta) atomically."""
        npz, js = _paths(path)
        buf = io.BytesIO()
        np.savez_compressed(buf, **{k: getattr(self, k) for k in _ARRAYS})
        atomic_write_bytes(npz, buf.getvalue())
        write_json(js, self.to_dict(), indent=1)
        return npz, js

    @classmethod
    def load(cls, path: str | Path) -> SimResult:
        """Read a run written by :meth:`save`."""
        npz, js = _paths(path)
        try:
            with np.load(npz, allow_pickle=False) as z:
                arrays = {k: z[k] for k in _ARRAYS}
            info = json.loads(js.read_text(encoding="utf-8"))
        except (OSError, KeyError, ValueError) as exc:
            raise ConfigError(f"SimResult.load: cannot read {npz} / {js}: {exc}") from exc
        try:
            return cls(**arrays, status=info["status"], events=[Event.from_dict(e) for e in info["events"]],
                       metrics=RunMetrics.from_dict(info["metrics"]), meta=info["meta"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"SimResult.load: {js} is not a run written by SimResult.save: {exc}") from exc


@dataclass(frozen=True)
class BatchResult(Traces):
    """``N`` runs on a common time grid; robot ``i`` is valid for its first ``length[i]`` rows.

    Attributes are those of :class:`SimResult` with a leading axis of size N (``t`` is shared),
    plus ``length`` (N,), ``status``, ``events``, ``metrics`` as lists of N. ``result[i]`` gives the
    :class:`SimResult` of robot ``i`` (identical to a single run with the same seed).
    """

    length: np.ndarray
    status: list[str]
    events: list[list[Event]]
    metrics: list[RunMetrics]
    meta: dict[str, Any]
    robot_meta: list[dict[str, Any]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.length)

    def __getitem__(self, i: int) -> SimResult:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"BatchResult: robot index {i} out of range for {n} robots")
        i %= n
        L = int(self.length[i])
        arrays = {k: getattr(self, k)[i, :L] for k in _ARRAYS if k != "t"}
        meta = dict(self.meta)
        if self.robot_meta:
            meta.update(self.robot_meta[i])
        return SimResult(t=self.t[:L], **arrays, status=self.status[i], events=self.events[i], metrics=self.metrics[i],
                         meta=meta)

    def metric(self, name: str) -> np.ndarray:
        """One metric for every robot, shape (N,) (None becomes NaN)."""
        if name not in RunMetrics.__dataclass_fields__:
            raise KeyError(f"BatchResult.metric: expected one of {', '.join(RunMetrics.__dataclass_fields__)}, got {name!r}")
        vals = [getattr(m, name) for m in self.metrics]
        return np.array([np.nan if v is None else float(v) for v in vals])

    def summary(self) -> str:
        n = len(self)
        col = sum(s == "collision" for s in self.status)
        goal = sum(s == "goal" for s in self.status)
        div = sum(s == "diverged" for s in self.status)
        rms = self.metric("rms_lateral_error")
        mc = self.metric("min_clearance")
        return (f"batch of {n}: {goal} reached the goal, {col} collided, {div} diverged; RMS x_tilde median "
                f"{np.median(rms):.3f} m (max {np.max(rms):.3f}), min clearance {np.min(mc):.3f} m")

    def to_dict(self) -> dict[str, Any]:
        return to_jsonable({"status": self.status, "metrics": [m.to_dict() for m in self.metrics],
                            "events": [[e.to_dict() for e in ev] for ev in self.events], "meta": self.meta,
                       "robot_meta": self.robot_meta})

    def save(self, path: str | Path) -> tuple[Path, Path]:
        """Write ``<stem>.npz`` and ``<stem>.json`` atomically."""
        npz, js = _paths(path)
        buf = io.BytesIO()
        np.savez_compressed(buf, length=self.length, **{k: getattr(self, k) for k in _ARRAYS})
        atomic_write_bytes(npz, buf.getvalue())
        write_json(js, self.to_dict(), indent=1)
        return npz, js

    @classmethod
    def load(cls, path: str | Path) -> BatchResult:
        npz, js = _paths(path)
        try:
            with np.load(npz, allow_pickle=False) as z:
                arrays = {k: z[k] for k in (*_ARRAYS, "length")}
            info = json.loads(js.read_text(encoding="utf-8"))
        except (OSError, KeyError, ValueError) as exc:
            raise ConfigError(f"BatchResult.load: cannot read {npz} / {js}: {exc}") from exc
        try:
            return cls(**arrays, status=info["status"], events=[[Event.from_dict(e) for e in ev] for ev in info["events"]],
                       metrics=[RunMetrics.from_dict(m) for m in info["metrics"]], meta=info["meta"],
                       robot_meta=info.get("robot_meta", []))
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"BatchResult.load: {js} is not a batch written by BatchResult.save: {exc}") from exc
