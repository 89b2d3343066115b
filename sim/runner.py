"""The closed loop: controller at the robot's period with zero-order hold, plant, sonar, odometry.

:func:`simulate` runs one robot, :func:`simulate_batch` runs ``N`` robots at once (vectorised over N,
each robot with its own random stream, so robot ``i`` of a batch equals a single run with its seed).

Per control period ``k`` (``t = k dt``):

1. the true error state ``(x_tilde, phi)`` is measured against the scenario's reference;
2. the controller receives an :class:`~corridornav.design.stack.interface.Observation` (held sonar
   readings, which ones are fresh, the encoders' wheel speeds, the true state) and returns a
   :class:`~corridornav.design.stack.interface.Command`;
3. the plant integrates the unicycle (eq. 1) over ``n_sub`` sub-steps with the firmware's
   acceleration limits and the wheel-speed limit, with the true wheel radii and track; collisions
   of the footprint are detected at every sub-step when a surface is within reach (the robot
   stops at its last free pose);
4. the transducers scheduled in the period fire at the pose of their sub-step; the encoders count.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from corridornav.analysis._io import ConfigError, check_number
from corridornav.analysis.gains import GainSet
from corridornav.design.robot import RobotProfile
from corridornav.design.stack.controller import Controller
from corridornav.design.stack.interface import BatchController, Command, Observation, TrueStateController

from . import _kernels
from .geometry import PAD_BEYOND, footprint_clearances, footprint_surface_distances, stack_layouts
from .odometry import Odometry
from .result import BatchResult, Event, RunMetrics, SimResult, compute_metrics_batch
from .sonar import SonarModel, SonarOptions
from .world import ReferenceTracker, Scenario, load_scenario

__all__ = ["ControllerFactory", "SimOptions", "SonarFault", "check_memory", "deployed_controller", "memory_estimate",
           "simulate", "simulate_batch", "true_state_controller"]

#: Memory a run may use for its recordings unless ``CORRIDORNAV_MEMORY_LIMIT_GB`` says otherwise, bytes.
DEFAULT_MEMORY_LIMIT = 2 * 1024**3


def memory_estimate(n_robots: int, n_rows: int, n_sonars: int) -> int:
    """Bytes :func:`simulate_batch` allocates for the recordings of ``n_robots`` over ``n_rows`` periods.

    Per robot and row: pose (3), true and estimated state (2 + 2), commands (2), wheel speeds (2), held
    ranges (``n_sonars``) and clearance (1) as float64, the saturation and freshness flags as bool; doubled
    for the result arrays and metrics built from them.
    """
    per_row = 8 * (12 + n_sonars) + 1 + n_sonars
    return 2 * int(n_robots) * int(n_rows) * per_row


def memory_limit() -> int:
    """The recording budget, bytes: ``CORRIDORNAV_MEMORY_LIMIT_GB`` (GiB) or :data:`DEFAULT_MEMORY_LIMIT`."""
    text = os.environ.get("CORRIDORNAV_MEMORY_LIMIT_GB", "")
    try:
        v = float(text) if text else 0.0
    except ValueError:
        v = 0.0
    return int(v * 1024**3) if v > 0 and math.isfinite(v) else DEFAULT_MEMORY_LIMIT


def check_memory(n_robots: int, duration: float, robot: RobotProfile, where: str = "simulate") -> None:
    """Refuse, before allocating, a run whose recordings would exceed :func:`memory_limit`.

    Raises
    ------
    ConfigError
        Naming ``duration`` and the batch size, the estimate and the limit.
    """
    rows = math.ceil(duration / robot.dt - 1e-9) + 1 if math.isfinite(duration) else 2**62
    need, limit = memory_estimate(n_robots, rows, robot.sonar.n), memory_limit()
    if need > limit:
        most = max(0, limit // max(1, memory_estimate(1, rows, robot.sonar.n)))
        raise ConfigError(f"{where}: expected a run that fits in {limit / 1024**3:.3g} GiB of recordings, got "
                          f"{n_robots} robot(s) over duration {duration:g} s ({need / 1024**3:.3g} GiB; at most "
                          f"{most} robot(s) of this duration fit); shorten the duration, run fewer robots per batch "
                          f"or raise CORRIDORNAV_MEMORY_LIMIT_GB")


#: ``factory(gains, robot, scenario) -> BatchController``
ControllerFactory = Callable[[GainSet, RobotProfile, Scenario], BatchController]


@dataclass(frozen=True)
class SimOptions:
    """How realistic a run is.

    Parameters
    ----------
    sonar : SonarOptions
        Sonar effects (see :mod:`corridornav.sim.sonar`).
    odometry_errors : bool
        Wheel-radius and track errors, wheel noise, slip and encoder quantisation (see :mod:`.odometry`).
    accel_limits : bool
        The firmware's acceleration limits ``accel_max``, ``alpha_max``. Off: speeds jump to the command.
    n_sub : int
        Plant sub-steps per control period.
    warmup : bool
        Start with a full ring of readings taken at the start pose (the sonar ran before the
        controller started). Off: readings are NaN until each transducer first fires.
    stop_at_goal : bool
        End a robot's run when it reaches the scenario's goal.
    """

    sonar: SonarOptions = field(default_factory=SonarOptions)
    odometry_errors: bool = True
    accel_limits: bool = True
    n_sub: int = 10
    warmup: bool = True
    stop_at_goal: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.sonar, SonarOptions):
            raise ConfigError(f"SimOptions.sonar: expected a SonarOptions, got {type(self.sonar).__name__}")
        if isinstance(self.n_sub, bool) or not isinstance(self.n_sub, (int, np.integer)) or self.n_sub < 1:
            raise ConfigError(f"SimOptions.n_sub: expected a positive integer, got {self.n_sub!r}")

    @classmethod
    def ideal_sensors(cls, **kw: Any) -> SimOptions:
        """Ideal sonar (axis range, every period, no noise/specular/loss) and perfect odometry."""
        return cls(sonar=SonarOptions.ideal(), odometry_errors=False, **kw)

    @classmethod
    def ideal_kinematics(cls, **kw: Any) -> SimOptions:
        """Ideal sensors and a plant without acceleration limits: the sampled law of eq. (4) with ZOH."""
        return cls(sonar=SonarOptions.ideal(), odometry_errors=False, accel_limits=False, **kw)


@dataclass(frozen=True)
class SonarFault:
    """A sensor fault: the listed transducers read ``range_max`` (no echo) from ``start`` to ``stop``.

    Parameters
    ----------
    transducers : tuple of int
    start, stop : float, s
    """

    transducers: tuple[int, ...]
    start: float = 0.0
    stop: float = math.inf

    def __post_init__(self) -> None:
        object.__setattr__(self, "transducers", tuple(int(i) for i in self.transducers))
        if not isinstance(self.start, (int, float)) or not math.isfinite(self.start) or self.start < 0:
            raise ConfigError(f"SonarFault.start: expected a non-negative number in s, got {self.start!r}")
        if not isinstance(self.stop, (int, float)) or math.isnan(self.stop) or self.stop <= self.start:
            raise ConfigError(f"SonarFault.stop: expected a time in s after start = {self.start}, got {self.stop!r}")


class _Grouped:
    """Dispatch subsets of a batch to several controllers (one per gain set)."""

    def __init__(self, groups: list[tuple[np.ndarray, BatchController]]) -> None:
        self.groups = groups

    def reset(self, n: int, initial_state: np.ndarray | None = None) -> None:
        for idx, c in self.groups:
            c.reset(len(idx), None if initial_state is None else initial_state[idx])

    def step(self, obs: Observation) -> Command:
        n = obs.ranges.shape[0]
        u = np.zeros(n)
        w = np.zeros(n)
        sat = np.zeros(n, dtype=bool)
        est = np.full((n, 2), np.nan)
        for idx, c in self.groups:
            sub = Observation(t=obs.t, ranges=obs.ranges[idx], fresh=obs.fresh[idx], wheel_speeds=obs.wheel_speeds[idx],
                              true_state=None if obs.true_state is None else obs.true_state[idx])
            cmd = c.step(sub)
            u[idx] = cmd.u
            w[idx] = cmd.omega
            sat[idx] = cmd.saturated
            se = cmd.info.get("state_estimate") if cmd.info else None
            if se is not None:
                est[idx] = se
        return Command(u=u, omega=w, saturated=sat, info={"state_estimate": est})


def deployed_controller(gains: GainSet, robot: RobotProfile, scenario: Scenario) -> Controller:
    """The deployed :class:`~corridornav.design.stack.controller.Controller` (sonar/odometry estimator, obstacle
    avoidance, law) in the scenario's mode: what :func:`simulate` runs by default, as the CLI does."""
    return Controller(gains, robot, mode=scenario.mode, d_wall=scenario.d_wall if scenario.mode != "corridor" else None,
                      branch=scenario.branch)


def true_state_controller(gains: GainSet, robot: RobotProfile, scenario: Scenario) -> TrueStateController:
    """The law of eqs. (3), (7), (9) fed the true state, without avoidance (``controller=TrueStateController``)."""
    return TrueStateController(gains, robot)


def _factory_of(controller: Any) -> Callable[..., Any]:
    """The factory for ``controller``: None or the class ``Controller`` -> deployed; ``TrueStateController`` -> true."""
    if controller is None or controller is Controller:
        return deployed_controller
    if controller is TrueStateController:
        return true_state_controller
    if callable(controller):
        return controller
    raise ConfigError(f"simulate.controller: expected None (the deployed Controller), Controller, TrueStateController, "
                      f"a BatchController or a factory (gains, robot, scenario) -> BatchController, got "
                      f"{type(controller).__name__}")


def _make_controller(controller: Any, gains_list: list[GainSet], robot: RobotProfile, scenario: Scenario) -> tuple[Any, str]:
    n = len(gains_list)
    if controller is not None and isinstance(controller, BatchController) and not isinstance(controller, type):
        if len({id(g) for g in gains_list}) > 1 and len(set(gains_list)) > 1:
            raise ConfigError("simulate_batch.controller: expected a factory (gains, robot, scenario) -> controller "
                              "when the robots have different gain sets, got a controller instance")
        return controller, type(controller).__name__
    factory = _factory_of(controller)
    uniq: list[GainSet] = []
    for g in gains_list:
        if g not in uniq:
            uniq.append(g)
    groups = []
    for g in uniq:
        idx = np.array([i for i in range(n) if gains_list[i] == g], dtype=np.int64)
        c = factory(g, robot, scenario)
        if not isinstance(c, BatchController):
            raise ConfigError(f"simulate.controller: the factory returned {type(c).__name__}, which has no reset/step")
        groups.append((idx, c))
    name = type(groups[0][1]).__name__  # one name per controller everywhere: its class
    if len(groups) == 1:
        return groups[0][1], name
    return _Grouped(groups), name


def _as_list(value: Any, n: int, kind: type, where: str) -> list[Any]:
    if isinstance(value, kind):
        return [value] * n
    if isinstance(value, Sequence) and not isinstance(value, str):
        vals = list(value)
        if len(vals) != n:
            raise ConfigError(f"{where}: expected one {kind.__name__} or a list of {n}, got a list of {len(vals)}")
        for i, v in enumerate(vals):
            if not isinstance(v, kind):
                raise ConfigError(f"{where}[{i}]: expected a {kind.__name__}, got {type(v).__name__}")
        return vals
    raise ConfigError(f"{where}: expected a {kind.__name__} or a list of them, got {type(value).__name__}")


#: ``np.count_nonzero``: the per-period tests of small bool arrays (``arr.any()`` costs three times as much there).
_count = np.count_nonzero

#: Control periods of random numbers drawn from each robot's stream at once (a speed trade-off only:
#: the numbers a robot receives do not depend on it being a multiple of anything).
_RNG_CHUNK = 64


class BatchCancelled(Exception):
    """A batch stopped before its end because its thread's cancel event was set (:func:`worker_thread`)."""


_THREAD = threading.local()


@contextlib.contextmanager
def worker_thread(cancel: threading.Event) -> Iterator[None]:
    """Run batches in this thread beside others: single-threaded kernels, and ``cancel`` stops them.

    For an executor that runs several batches at once on threads of one process
    (:class:`corridornav.verification.executor.InProcessExecutor`): the kernels are compiled ``nogil``, so one thread's
    kernels run while another's numpy glue holds the interpreter, and numba's own thread pool stays out of it
    (:func:`corridornav.sim._kernels.serial_kernels`). A batch checks ``cancel`` once a period and raises
    :class:`BatchCancelled` once it is set. Neither changes a result: each robot's run is computed by the same
    per-robot code, whatever the thread (``tests/verification/test_executor.py``).
    """
    before = getattr(_THREAD, "cancel", None)
    _THREAD.cancel = cancel
    try:
        with _kernels.serial_kernels():
            yield
    finally:
        _THREAD.cancel = before


#: Control periods scanned to find the most transducers the firing schedule fires in one period
#: (the ARCOS schedules of the built-in robots repeat within a few periods).
_SCHEDULE_SCAN = 64


@dataclass(frozen=True)
class _Inputs:
    """The validated arguments of :func:`simulate_batch`, one entry per robot where it varies."""

    scenario: Scenario
    robot: RobotProfile
    options: SimOptions
    seeds: tuple[int, ...]
    gains: list[GainSet]
    starts: np.ndarray  # (N, 3)
    duration: float
    faults: list[list[SonarFault]]
    layouts: tuple[Scenario, ...]
    layout_of: np.ndarray  # (N,) int64, index into layouts
    explicit_layouts: bool  # layouts were passed (robot_meta names each robot's layout)

    @property
    def n(self) -> int:
        return len(self.seeds)


def _batch_size(n: int | None, seeds: Any, start_poses: Any, gains: Any, layout_of: Any = None) -> int:
    sizes = []
    if n is not None:
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ConfigError(f"simulate_batch.n: expected a positive integer, got {n!r}")
        sizes.append(int(n))
    if not isinstance(seeds, (int, np.integer)):
        sizes.append(len(seeds))
    if start_poses is not None:
        sizes.append(len(np.atleast_2d(start_poses)))
    if not isinstance(gains, GainSet):
        sizes.append(len(gains))
    if layout_of is not None and np.ndim(layout_of) == 1:
        sizes.append(len(layout_of))
    if len(set(sizes)) > 1:
        what = "n / seeds / start_poses / gains" + (" / layout_of" if layout_of is not None else "")
        raise ConfigError(f"simulate_batch: inconsistent batch sizes from {what}: {sizes}")
    return sizes[0] if sizes else 1


def _seed_tuple(seeds: int | Sequence[int], n: int) -> tuple[int, ...]:
    if isinstance(seeds, bool):
        raise ConfigError(f"simulate.seeds: expected a non-negative integer or a list of them, got {seeds!r}")
    if isinstance(seeds, (int, np.integer)):
        out = [int(seeds) + i for i in range(n)]
    else:
        out = []
        for i, s in enumerate(seeds):
            if isinstance(s, bool) or not isinstance(s, (int, np.integer)):
                raise ConfigError(f"simulate.seeds[{i}]: expected a non-negative integer, got {s!r}")
            out.append(int(s))
    bad = [s for s in out if s < 0]
    if bad:
        raise ConfigError(f"simulate.seed: expected a non-negative integer, got {bad[0]}")
    return tuple(out)


def _start_array(scenario: Scenario, robot: RobotProfile, start_poses: Any, n: int,
                 layouts: tuple[Scenario, ...] | None = None, layout_of: np.ndarray | None = None) -> np.ndarray:
    """The start poses (N, 3), each checked in its robot's layout (``layouts[layout_of[i]]``; default ``scenario``)."""
    footprint = robot.footprint
    assert footprint is not None, "RobotProfile.__post_init__ always sets the footprint polygon"
    if start_poses is None:
        starts: np.ndarray = np.repeat(scenario.start[None, :], n, axis=0)
    else:
        given = np.asarray(start_poses, dtype=float).reshape(-1, 3) if np.size(start_poses) % 3 == 0 else None
        if given is None or given.shape != (n, 3) or not np.all(np.isfinite(given)):
            raise ConfigError(f"simulate.start_poses: expected finite poses of shape ({n}, 3), got {np.shape(start_poses)}")
        starts = given
    if layouts is None or layout_of is None:
        scenario.check_robot(footprint, None if start_poses is None else starts)
        return starts
    for j, layout in enumerate(layouts):
        idx = np.flatnonzero(layout_of == j)
        if idx.size == 0:
            continue
        try:
            # the scenario's start in its own words when it is the default (a layout's start may differ: not used)
            layout.check_robot(footprint, None if start_poses is None and np.array_equal(layout.start, scenario.start)
                               else starts[idx])
        except ConfigError as exc:
            raise ConfigError(f"simulate_batch.layouts[{j}] ({layout.name!r}): {_renumber(str(exc), idx)}") from exc
    return starts


def _renumber(message: str, idx: np.ndarray) -> str:
    """A :meth:`Scenario.check_robot` message about ``start_poses[k]`` of a subset ``idx``, about the batch's robot."""
    head, sep, rest = message.partition("start_poses[")
    k, sep2, tail = rest.partition("]")
    if not sep or not sep2 or not k.isdigit():
        return message
    return f"{head}start_poses[{int(idx[int(k)])}]{tail}"


#: The fields of a layout that must equal the scenario's: the task, the reference and the walls are the
#: scenario's for every robot (the controller, the tracker and the goal test are built from ``scenario``).
_LAYOUT_FIELDS = ("walls", "mode", "d_wall", "branch", "reference", "goal", "goal_radius", "width")


def _same(a: Any, b: Any) -> bool:
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.shape(a) == np.shape(b) and np.array_equal(a, b))
    return bool(a == b)


def _check_layouts(scenario: Scenario, layouts: Any, layout_of: Any, n: int) -> tuple[tuple[Scenario, ...], np.ndarray]:
    """``layouts`` as a tuple of Scenario of ``scenario``'s map and task, ``layout_of`` as int64 (n,) in range."""
    if layouts is None:
        lays: tuple[Scenario, ...] = (scenario,)
    elif isinstance(layouts, (Scenario, str)) or not isinstance(layouts, Sequence):
        raise ConfigError(f"simulate_batch.layouts: expected a sequence of Scenario (obstacle layouts of the "
                          f"scenario's map), got {type(layouts).__name__}")
    else:
        lays = tuple(layouts)
        if not lays:
            raise ConfigError("simulate_batch.layouts: expected at least one Scenario, got an empty sequence")
    for j, layout in enumerate(lays):
        if not isinstance(layout, Scenario):
            raise ConfigError(f"simulate_batch.layouts[{j}]: expected a Scenario, got {type(layout).__name__}")
        for name in _LAYOUT_FIELDS:
            mine, theirs = getattr(layout, name), getattr(scenario, name)
            if not _same(mine, theirs):
                arrays = isinstance(mine, np.ndarray) or isinstance(theirs, np.ndarray)
                got = "a different one" if arrays else repr(mine)
                want = f"the scenario's {name}" + ("" if arrays else f" {theirs!r}")
                raise ConfigError(f"simulate_batch.layouts[{j}].{name}: expected {want}, got {got} (a layout "
                                  f"differs from {scenario.name!r} only in its circles and polygons)")
    if layout_of is None:
        if len(lays) > 1:
            raise ConfigError(f"simulate_batch.layout_of: expected the layout index of each of the {n} robot(s) "
                              f"(layouts has {len(lays)} entries), got None")
        return lays, np.zeros(n, dtype=np.int64)
    arr = np.asarray(layout_of)
    if arr.dtype.kind not in "iu":
        raise ConfigError(f"simulate_batch.layout_of: expected integer indices into layouts, got dtype {arr.dtype}")
    if arr.shape != (n,):
        raise ConfigError(f"simulate_batch.layout_of: expected shape ({n},), got {arr.shape}")
    bad = np.flatnonzero((arr < 0) | (arr >= len(lays)))
    if bad.size:
        raise ConfigError(f"simulate_batch.layout_of[{int(bad[0])}]: expected an index in 0..{len(lays) - 1} "
                          f"(layouts has {len(lays)} entries), got {int(arr[bad[0]])}")
    return lays, np.ascontiguousarray(arr, dtype=np.int64)


def _fault_lists(faults: Any, n: int, n_sonar: int) -> list[list[SonarFault]]:
    if faults is None:
        out: list[list[SonarFault]] = [[] for _ in range(n)]
    elif all(isinstance(f, SonarFault) for f in faults):
        out = [list(faults)] * n
    else:
        if len(faults) != n:
            raise ConfigError(f"simulate.faults: expected a list of SonarFault or {n} such lists, got {len(faults)} lists")
        out = [list(f) for f in faults]
    for fl in out:
        for f in fl:
            if not isinstance(f, SonarFault):
                raise ConfigError(f"simulate.faults: expected SonarFault items, got {type(f).__name__}")
            bad = [i for i in f.transducers if not 0 <= i < n_sonar]
            if bad:
                raise ConfigError(f"SonarFault.transducers: expected indices in 0..{n_sonar - 1}, got {bad}")
    return out


def _validate(scenario: Scenario | str, robot: RobotProfile, gains: GainSet | Sequence[GainSet], n: int | None,
              seeds: int | Sequence[int], start_poses: Any, options: SimOptions | None, faults: Any,
              duration: float | None, layouts: Any = None, layout_of: Any = None) -> _Inputs:
    """Check every argument of :func:`simulate_batch` (naming the field) and expand it to one per robot."""
    scenario = load_scenario(scenario) if not isinstance(scenario, Scenario) else scenario
    if not isinstance(robot, RobotProfile):
        raise ConfigError(f"simulate.robot: expected a RobotProfile, got {type(robot).__name__}")
    options = options or SimOptions()
    if not isinstance(options, SimOptions):
        raise ConfigError(f"simulate.options: expected a SimOptions, got {type(options).__name__}")
    size = _batch_size(n, seeds, start_poses, gains, layout_of)
    seed_tuple = _seed_tuple(seeds, size)
    gains_list = _as_list(gains, size, GainSet, "simulate.gains")
    lays, lay = _check_layouts(scenario, layouts, layout_of, size)
    starts = _start_array(scenario, robot, start_poses, size, *((lays, lay) if layouts is not None else ()))
    t_end = scenario.duration if duration is None else check_number(duration, "simulate.duration", unit="s", positive=True)
    check_memory(size, float(t_end), robot, "simulate_batch")
    return _Inputs(scenario=scenario, robot=robot, options=options, seeds=seed_tuple, gains=gains_list, starts=starts,
                   duration=float(t_end), faults=_fault_lists(faults, size, robot.sonar.n), layouts=lays, layout_of=lay,
                   explicit_layouts=layouts is not None)


class _Noise:
    """Each robot's own random stream, ``numpy.random.default_rng(seed)``, drawn in a fixed order.

    Per robot: the warm-up ring (``n_sonar`` normals, then ``n_sonar`` uniforms) if there is one, then
    blocks of :data:`_RNG_CHUNK` periods (normals, then uniforms), each period ``2 + f_max`` normals and
    ``4 + f_max`` uniforms: the two wheels' noise and slip (:mod:`.odometry`), then one normal and one
    uniform per transducer firing (at most ``f_max`` per period), and with the physical sonar model a second
    uniform per firing for edge detection (after the others, so the legacy model's streams are unchanged). A robot's numbers
    depend on its seed alone, never on the other robots of the batch, which is what makes robot ``i`` of a batch equal a
    single run with its seed and lets a campaign use common random numbers.
    """

    def __init__(self, seeds: Sequence[int], f_max: int, physical: bool = False) -> None:
        self.gens = [np.random.default_rng(s) for s in seeds]
        self.f_max, self.physical = f_max, physical
        self.n_norm, self.n_unif = 2 + f_max, 4 + f_max * (2 if physical else 1)
        self._row = _RNG_CHUNK
        self._nor = self._uni = np.zeros((len(self.gens), 0, 0))

    def ring(self, n_sonar: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """The warm-up ring's normals, uniforms and (physical model) edge uniforms, each shape (N, n_sonar); call
        before :meth:`period`."""
        if not self.gens:
            return np.zeros((0, n_sonar)), np.zeros((0, n_sonar)), None
        nor = np.stack([g.standard_normal(n_sonar) for g in self.gens])
        uni = np.stack([g.random(n_sonar) for g in self.gens])
        edge = np.stack([g.random(n_sonar) for g in self.gens]) if self.physical else None
        return nor, uni, edge

    def period(self) -> tuple[np.ndarray, np.ndarray]:
        """One period's normals (N, 2 + f_max) and uniforms (N, 4 + f_max)."""
        if self._row == _RNG_CHUNK:
            n = len(self.gens)
            self._nor = np.empty((n, _RNG_CHUNK, self.n_norm))
            self._uni = np.empty((n, _RNG_CHUNK, self.n_unif))
            for i, g in enumerate(self.gens):  # drawn in place: the same numbers as a new (chunk, k) array
                g.standard_normal(out=self._nor[i])
                g.random(out=self._uni[i])
            self._row = 0
        r = self._row
        self._row += 1
        return self._nor[:, r], self._uni[:, r]


class _Trace:
    """The recorded rows, time-major ``(K + 1, N, ...)`` so that recording a row is contiguous."""

    NAMES = ("pose", "state", "estimate", "u", "omega", "saturated", "odometry", "ranges", "fresh", "clearance")

    def __init__(self, rows: int, n: int, n_sonar: int) -> None:
        self.pose = np.zeros((rows, n, 3))
        self.state = np.zeros((rows, n, 2))
        self.estimate = np.full((rows, n, 2), np.nan)
        self.u = np.zeros((rows, n))
        self.omega = np.zeros((rows, n))
        self.saturated = np.zeros((rows, n), dtype=bool)
        self.odometry = np.zeros((rows, n, 2))
        self.ranges = np.zeros((rows, n, n_sonar))
        self.fresh = np.zeros((rows, n, n_sonar), dtype=bool)
        self.clearance = np.zeros((rows, n))

    def robot_major(self, rows: int, length: np.ndarray) -> dict[str, np.ndarray]:
        """The first ``rows`` rows as (N, rows, ...) arrays, each robot's last valid row held to the end."""
        out = {k: getattr(self, k)[:rows].swapaxes(0, 1) for k in self.NAMES}
        for L, idx in _by_length(length):
            if rows <= L:
                continue
            for k in ("pose", "state", "estimate", "odometry", "ranges", "clearance"):
                out[k][idx, L:] = out[k][idx, L - 1][:, None]
            out["fresh"][idx, L:] = False
        return out


def _by_length(length: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """The robots grouped by their number of valid rows: ``[(L, indices), ...]`` (a batch has few distinct L)."""
    lengths = np.asarray(length, dtype=np.int64)
    return [(int(L), np.flatnonzero(lengths == L)) for L in np.unique(lengths)]


def _plant_params(robot: RobotProfile, options: SimOptions, odo: Odometry) -> np.ndarray:
    """The plant kernel's parameters (see :func:`corridornav.sim._kernels.plant_period`)."""
    acc = robot.accel_max if options.accel_limits else math.inf
    alp = robot.alpha_max if options.accel_limits else math.inf
    h = robot.dt / options.n_sub
    guard = 1e-3  # m, beyond the kernel's own bound on the footprint's travel per period
    return np.array([h, acc, alp, robot.wheel_speed_max, robot.track_width / 2, odo.true_track, robot.footprint_radius,
                     guard])


def _read_only(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


def _stacked_geometry(inp: _Inputs) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The kernels' geometry: the segments (L, M_max, 4) and circles (L, K_max, 3) of the layouts and each robot's
    layout ``lay`` (N,) int64 (:func:`.geometry.stack_layouts`).

    One layout is the map's own arrays, (M, 4) and (K, 3), with ``lay`` None: the kernels' one-map
    specialisation, the code that ran before layouts existed, so a batch of one layout costs nothing more and
    gives the same bits (``tests/sim/test_layouts.py`` checks the stacked kernels against it robot by robot).
    """
    if len(inp.layouts) == 1:
        sc = inp.layouts[0]
        return np.ascontiguousarray(sc.segments), np.ascontiguousarray(sc.circles), None
    lay = inp.layout_of
    segments = [sc.segments for sc in inp.layouts]
    circles = [sc.circles for sc in inp.layouts]
    # the padding's place: beyond every coordinate of the layouts and of the start poses by PAD_BEYOND, farther
    # than any robot travels in a run (the recordings' memory limit bounds the duration), so no reach test lets it in
    extent = max([float(np.max(np.abs(a), initial=0.0)) for a in (*segments, *circles)] +
                 [float(np.max(np.abs(inp.starts[:, :2]), initial=0.0))])
    segs, circs = stack_layouts(segments, circles, extent + PAD_BEYOND)
    return segs, circs, lay


class _Loop:
    """The closed loop of one batch: the plant, sensors and bookkeeping state, advanced period by period."""

    def __init__(self, inp: _Inputs, ctrl: Any) -> None:
        robot, n = inp.robot, inp.n
        self.inp, self.ctrl, self.n = inp, ctrl, n
        self.dt = robot.dt
        self.K = math.ceil(inp.duration / self.dt - 1e-9)
        self.sonar = SonarModel(robot.sonar, inp.options.sonar, self.dt, int(inp.options.n_sub))
        self.odo = Odometry(robot, n, enabled=inp.options.odometry_errors)
        self.segs, self.circs, self.lay = _stacked_geometry(inp)
        #: the vertex tables of the physical sonar model, once per batch (the map does not change in a run)
        self.tables = self.sonar.vertices(self.segs) if inp.options.sonar.physical else None
        #: each layout's own surfaces and their labels (the collision event names the surface of the robot's layout)
        self.surfaces = [(np.ascontiguousarray(sc.segments), np.ascontiguousarray(sc.circles), sc.surface_labels())
                         for sc in inp.layouts]
        self.tracker = ReferenceTracker(inp.scenario.reference, n)
        self.noise = _Noise(inp.seeds, max(len(self.sonar.schedule(j)[0]) for j in range(_SCHEDULE_SCAN)),
                            physical=bool(inp.options.sonar.physical))
        self.foot = np.ascontiguousarray(robot.footprint, dtype=float)
        self.params = _plant_params(robot, inp.options, self.odo)
        self.trace = _Trace(self.K + 1, n, robot.sonar.n)
        self.plant = np.zeros((n, 5))
        self.plant[:, :3] = inp.starts
        self.moving = np.ones(n, dtype=bool)
        self.alive = np.ones(n, dtype=bool)
        self.length = np.zeros(n, dtype=np.int64)
        self.status = [""] * n
        self.events: list[list[Event]] = [[] for _ in range(n)]
        self.collided = np.zeros(n, dtype=bool)
        self.pending = np.zeros(n, dtype=bool)
        self.goal_time: list[float | None] = [None] * n
        self.held = np.full((n, robot.sonar.n), np.nan)
        self.fresh = np.zeros((n, robot.sonar.n), dtype=bool)
        self.enc_speed = np.zeros((n, 2))
        self.enc = np.zeros((n, 2))
        self.cmin = np.zeros(n)
        self.hit = np.zeros(n, dtype=bool)
        self.any_fault = any(inp.faults)
        # every fault of every robot as flat arrays: its robot, window and transducer mask (one vectorised test a firing)
        flat = [(i, f) for i, fl in enumerate(inp.faults) for f in fl]
        self._f_robot = np.array([i for i, _ in flat], dtype=np.int64)
        self._f_start = np.array([f.start for _, f in flat], dtype=float)
        self._f_stop = np.array([f.stop for _, f in flat], dtype=float)
        self._f_mask = np.zeros((len(flat), robot.sonar.n), dtype=bool)
        for j, (_, f) in enumerate(flat):
            self._f_mask[j, list(f.transducers)] = True

    def _faulted(self, readings: np.ndarray, trans: np.ndarray, t_fire: float) -> np.ndarray:
        """``readings`` (N, F) of the transducers ``trans`` fired at ``t_fire``: ``range_max`` where a fault is on."""
        if not self.any_fault:
            return readings
        on = np.flatnonzero((self._f_start <= t_fire) & (t_fire < self._f_stop))
        if on.size:  # a few faults at a time: each blanks its transducers of its robot
            rmax = self.inp.robot.sonar.range_max
            for j in on.tolist():
                readings[self._f_robot[j], self._f_mask[j, trans]] = rmax
        return readings

    def start(self) -> None:
        """The warm-up ring (if any) and the controller's reset at the start poses."""
        if self.inp.options.warmup:
            ns = self.inp.robot.sonar.n
            warm_n, warm_u, warm_e = self.noise.ring(ns)
            allt = np.arange(ns)
            pf = np.ascontiguousarray(np.repeat(self.plant[:, None, :3], ns, axis=1))
            true = self.sonar.true_ranges(pf, allt, self.segs, self.circs, warm_e, self.lay, self.tables)
            self.held = self._faulted(self.sonar.readings(true, warm_n, warm_u), allt, 0.0)
            self.fresh[:] = True
        self.ctrl.reset(self.n, self.tracker.update(self.plant[:, :3]).copy())

    def _finish(self, mask: np.ndarray, k: int, why: str) -> None:
        for i in np.flatnonzero(mask & self.alive):
            self.status[i] = why
            self.length[i] = k + 1
        self.alive[mask] = False
        self.moving[mask] = False

    def _command(self, tk: float, xs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, Any]:
        n = self.n
        # the held ring is written in place next period (a controller may keep what it was given): a copy; the
        # other arrays are new every period: read-only views (a controller cannot change what is recorded)
        obs = Observation(t=tk, ranges=self.held.copy(), fresh=_read_only(self.fresh),
                          wheel_speeds=_read_only(self.enc_speed), true_state=_read_only(xs))
        cmd = self.ctrl.step(obs)
        u = np.asarray(cmd.u, dtype=float).reshape(-1)
        w = np.asarray(cmd.omega, dtype=float).reshape(-1)
        if u.shape != (n,) or w.shape != (n,):
            raise ConfigError(f"controller.step: expected Command.u and Command.omega of shape ({n},), got "
                              f"{u.shape} and {w.shape}")
        sat = np.asarray(cmd.saturated, dtype=bool).reshape(-1) if cmd.saturated is not None else np.zeros(n, bool)
        se = cmd.info.get("state_estimate") if cmd.info else None
        return u, w, sat, se

    def _stops(self, k: int, tk: float, xs: np.ndarray, u: np.ndarray, w: np.ndarray) -> None:
        """End the runs that stop in row ``k``: a collision last period, a non-finite command, the goal, the end."""
        if _count(self.pending):
            self._finish(self.pending, k, "collision")
            self.pending[:] = False
        finite = np.isfinite(u) & np.isfinite(w)
        bad = None if _count(finite) == finite.size else self.alive & ~finite
        if bad is not None and _count(bad):
            for i in np.flatnonzero(bad):
                self.events[i].append(Event(t=tk, kind="diverged", detail=f"the controller returned a non-finite "
                                            f"command (u = {u[i]!r}, omega = {w[i]!r}) at x_tilde = {xs[i, 0]:.4g} m, "
                                            f"phi = {xs[i, 1]:.4g} rad"))
            self._finish(bad, k, "diverged")
        sc = self.inp.scenario
        if sc.goal is not None and self.inp.options.stop_at_goal:
            reached = _kernels.within(self.plant, float(sc.goal[0]), float(sc.goal[1]), float(sc.goal_radius), self.alive)
            if _count(reached):
                for i in np.flatnonzero(reached):
                    self.goal_time[i] = tk
                    self.events[i].append(Event(t=tk, kind="goal", detail=f"within {sc.goal_radius:g} m of the goal"))
                self._finish(reached, k, "goal")
        if k == self.K:
            self._finish(self.alive.copy(), k, "duration")

    def _record(self, k: int, xs: np.ndarray, u: np.ndarray, w: np.ndarray, sat: np.ndarray, se: Any) -> None:
        tr = self.trace
        tr.pose[k] = self.plant[:, :3]
        tr.state[k] = xs
        if se is not None:
            tr.estimate[k] = np.asarray(se, dtype=float).reshape(self.n, 2)
        tr.u[k] = u
        tr.omega[k] = w
        tr.saturated[k] = sat & self.moving
        tr.odometry[k] = self.enc_speed
        tr.ranges[k] = self.held
        tr.fresh[k] = self.fresh

    def _clearance(self, mask: np.ndarray | slice) -> np.ndarray:
        return footprint_clearances(self.plant[mask, :3], self.foot, self.segs, self.circs, self._lay(mask))

    def _lay(self, robots: np.ndarray | slice) -> np.ndarray | None:
        """The layouts of a subset of the robots (None: one map for all)."""
        return None if self.lay is None else np.ascontiguousarray(self.lay[robots])

    def _advance(self, k: int, tk: float, u: np.ndarray, w: np.ndarray) -> None:
        """Period ``k``: the plant's sub-steps, the transducers that fire in it, the encoders."""
        n = self.n
        trans, sub = self.sonar.schedule(k)
        F = len(trans)
        nd, ud = self.noise.period()
        gw = self.odo.ground_factors_from(nd, ud)
        cmdv = np.empty((n, 2))  # C-contiguous for the kernel
        cmdv[:, 0] = u
        cmdv[:, 1] = w
        pf = np.zeros((n, F, 3))
        n_active = int(np.count_nonzero(self.moving))
        _kernels.plant_period(self.plant, cmdv, self.moving, gw, self.params, int(self.inp.options.n_sub), sub, self.segs,
                              self.circs, self.foot, pf, self.enc, self.cmin, self.hit, n_active=n_active, lay=self.lay)
        self.trace.clearance[k] = self.cmin
        self.enc_speed = self.odo.report(self.enc, self.dt)
        self.fresh = np.zeros((n, self.inp.robot.sonar.n), dtype=bool)
        # the robots that moved in this period (a robot that collided in it included): all of them while none stopped
        all_live = n_active == n
        if F and n_active:
            self._fire(trans, tk, pf, nd, ud, None if all_live else np.flatnonzero(self.moving | self.hit))
        if not all_live:
            stopped = ~self.moving & ~self.hit & (self.length == k + 1)
            if _count(stopped):
                self.trace.clearance[k, stopped] = self._clearance(stopped)
        if _count(self.hit):
            for i in np.flatnonzero(self.hit):
                self.events[i].append(self._collision_event(int(i), tk + self.dt))
            self.collided |= self.hit
            self.pending |= self.hit

    def _fire(self, trans: np.ndarray, tk: float, pf: np.ndarray, nd: np.ndarray, ud: np.ndarray,
              live: np.ndarray | None) -> None:
        """The readings of the transducers ``trans`` fired at the poses ``pf`` (N, F, 3) of the robots ``live``
        (None: all), held and flagged fresh."""
        F = len(trans)
        f0 = 4 + self.noise.f_max
        if live is None:
            ue = ud[:, f0:f0 + F] if self.noise.physical else None
            true = self.sonar.true_ranges(pf, trans, self.segs, self.circs, ue, self.lay, self.tables)
            rd_all = self._faulted(self.sonar.readings(true, nd[:, 2:2 + F], ud[:, 4:4 + F]), trans, tk)
            self.held[:, trans] = rd_all
            self.fresh[:, trans] = True
            return
        ue = np.ascontiguousarray(ud[live, f0:f0 + F]) if self.noise.physical else None
        true = self.sonar.true_ranges(np.ascontiguousarray(pf[live]), trans, self.segs, self.circs, ue, self._lay(live),
                                      self.tables)
        rd_all = np.zeros((self.n, F))
        rd_all[live] = self.sonar.readings(true, nd[live, 2:2 + F], ud[live, 4:4 + F])
        rd_all = self._faulted(rd_all, trans, tk)
        self.held[np.ix_(live, trans)] = rd_all[live]
        self.fresh[np.ix_(live, trans)] = True

    def _collision_event(self, i: int, t: float) -> Event:
        p = self.plant[i, :3]
        segs, circs, labels = self.surfaces[int(self.inp.layout_of[i])]
        j = int(np.argmin(footprint_surface_distances(p, self.foot, segs, circs)))
        return Event(t=t, kind="collision", detail=f"footprint touched {labels[j]} at ({p[0]:.3f}, {p[1]:.3f}) m, "
                     f"heading {math.degrees(p[2]):.1f} deg", surface=labels[j], pose=tuple(p.tolist()))

    def run(self) -> int:
        """Advance until every robot has stopped (at the latest row ``K``); returns the number of rows used."""
        self.start()
        cancel = getattr(_THREAD, "cancel", None)
        k = 0
        while True:
            if cancel is not None and cancel.is_set():
                raise BatchCancelled(f"batch of {self.n} robots cancelled at t = {k * self.dt:g} s")
            tk = k * self.dt
            xs = self.tracker.update(self.plant[:, :3])
            u, w, sat, se = self._command(tk, xs)
            self._stops(k, tk, xs, u, w)
            if _count(self.moving) < self.n:
                u = np.where(self.moving, u, 0.0)
                w = np.where(self.moving, w, 0.0)
            self._record(k, xs, u, w, sat, se)
            if not _count(self.alive):
                self.trace.clearance[k] = self._clearance(slice(None))
                return k + 1
            self._advance(k, tk, u, w)
            k += 1


def _intervals(mask: np.ndarray, t: np.ndarray, dt: float) -> list[tuple[float, float]]:
    if not mask.any():
        return []
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1)
    return [(float(t[s]), float(t[e - 1] + dt)) for s, e in zip(starts, ends, strict=True)]


def _sonar_invalid_batch(ranges: np.ndarray, t: np.ndarray, length: np.ndarray, dt: float,
                         robot: RobotProfile) -> list[list[Event]]:
    """:func:`_sonar_invalid_events` of every robot (``ranges`` (N, T, n_sonar), robot ``i`` valid for ``length[i]``
    rows): the pairs' no-echo flags for the whole batch at once, the intervals only for the robots that have one."""
    rmax = robot.sonar.range_max
    pairs = robot.sonar.side_pairs()
    n, rows = ranges.shape[0], ranges.shape[1]
    out: list[list[Event]] = [[] for _ in range(n)]
    valid = np.arange(rows)[None, :] < np.asarray(length)[:, None]
    for side, (a, b) in pairs.items():
        lost = (ranges[:, :, a] >= rmax) & (ranges[:, :, b] >= rmax) & valid
        # every interval of every robot at once: the rises and falls of the flags padded with False at both ends
        # (robot by robot, then in time: the order of _intervals)
        edge = np.diff(np.pad(lost, ((0, 0), (1, 1))).astype(np.int8), axis=1)
        ri, starts = np.nonzero(edge == 1)
        _, ends = np.nonzero(edge == -1)
        for i, s0, e in zip(ri.tolist(), starts.tolist(), ends.tolist(), strict=True):
            t0, t1 = float(t[s0]), float(t[e - 1] + dt)
            out[i].append(Event(t=t0, kind="sonar-invalid", detail=f"no echo on the {side} pair S{a}/S{b} until "
                                f"t = {t1:.1f} s", side=side, until=t1))
    return out  # per robot by side, then by time: the order of _sonar_invalid_events


def _batch_metrics(arrays: dict[str, np.ndarray], t: np.ndarray, loop: _Loop, robot: RobotProfile) -> list[RunMetrics]:
    """:func:`~corridornav.sim.result.compute_metrics` of every robot, one call per group of equal length.

    The reductions run along each robot's own rows of a (robots, L) block, so every robot's metrics are bit for
    bit those of its single run (``tests/sim/test_runner.py`` checks it).
    """
    out: list[RunMetrics | None] = [None] * len(loop.length)
    # the echo counts over each robot's own rows, from the time-major recordings in one pass (integers: the same sums
    # as compute_metrics' over the robot's rows, without gathering its readings)
    rows_all = len(t)
    valid = np.arange(rows_all)[:, None] < loop.length[None, :]
    fresh = loop.trace.fresh[:rows_all] & valid[:, :, None]
    n_fresh = fresh.sum(axis=2).sum(axis=0)
    n_none = (fresh & (loop.trace.ranges[:rows_all] >= robot.sonar.range_max)).sum(axis=2).sum(axis=0)
    for L, idx in _by_length(loop.length):
        rows = {k: arrays[k][idx, :L] for k in ("pose", "state", "u", "omega", "clearance")}
        goal = [loop.goal_time[i] for i in idx]
        for j, m in enumerate(compute_metrics_batch(t[:L], rows["pose"], rows["state"], rows["u"], rows["omega"],
                                                    rows["clearance"], robot.track_width, loop.collided[idx], goal,
                                                    None, None, robot.sonar.range_max,
                                                    echo_counts=(n_fresh[idx], n_none[idx]))):
            out[int(idx[j])] = m
    return [m for m in out if m is not None]


def _sonar_invalid_events(ranges: np.ndarray, t: np.ndarray, dt: float, robot: RobotProfile) -> list[Event]:
    """An event per interval in which both sonars of a side pair read no echo (``ranges`` (L, n_sonar))."""
    out = []
    for side, (a, b) in robot.sonar.side_pairs().items():
        lost = (ranges[:, a] >= robot.sonar.range_max) & (ranges[:, b] >= robot.sonar.range_max)
        for t0, t1 in _intervals(lost, t, dt):
            out.append(Event(t=t0, kind="sonar-invalid", detail=f"no echo on the {side} pair S{a}/S{b} until "
                             f"t = {t1:.1f} s", side=side, until=t1))
    return out


@functools.cache
def _versions() -> dict[str, str]:
    """Versions of corridornav and of the numerical libraries that shaped a run."""
    import numba

    try:
        from importlib.metadata import version

        cn_version = version("corridornav")
    except Exception:  # running from a source tree without metadata
        cn_version = "unknown"
    return {"corridornav": cn_version, "numpy": np.__version__, "numba": numba.__version__}


def _build_result(inp: _Inputs, loop: _Loop, rows: int, ctrl_name: str) -> BatchResult:
    """The robot-major :class:`BatchResult` of a finished loop: arrays, events, metrics, provenance."""
    robot, dt = inp.robot, loop.dt
    t = np.arange(rows) * dt
    arrays = loop.trace.robot_major(rows, loop.length)
    metrics = _batch_metrics(arrays, t, loop, robot)
    for i, events in enumerate(_sonar_invalid_batch(arrays["ranges"], t, loop.length, dt, robot)):
        loop.events[i].extend(events)
        loop.events[i].sort(key=lambda e: e.t)
    meta = {
        "scenario": inp.scenario.to_dict(),
        "scenario_source": inp.scenario.source,
        "robot": robot.to_dict(),
        "gains": inp.gains[0].to_dict(),
        "controller": ctrl_name,
        "options": asdict(inp.options),
        "dt": dt,
        "versions": dict(_versions()),
    }
    robot_meta = [{"seed": inp.seeds[i], "start": inp.starts[i].tolist(), "gains": inp.gains[i].to_dict(),
                   "faults": [asdict(f) for f in inp.faults[i]]} for i in range(inp.n)]
    if inp.explicit_layouts:  # a robot's own map: what its run (``result[i]``) records as its scenario
        maps = [sc.to_dict() for sc in inp.layouts]
        for i, m in enumerate(robot_meta):
            m["layout"] = inp.layouts[int(inp.layout_of[i])].name
            m["scenario"] = maps[int(inp.layout_of[i])]
    return BatchResult(t=t, **arrays, length=loop.length, status=loop.status, events=loop.events, metrics=metrics,
                       meta=meta, robot_meta=robot_meta)


def simulate_batch(
    scenario: Scenario | str,
    robot: RobotProfile,
    gains: GainSet | Sequence[GainSet],
    *,
    n: int | None = None,
    seeds: int | Sequence[int] = 0,
    start_poses: np.ndarray | None = None,
    controller: BatchController | ControllerFactory | None = None,
    options: SimOptions | None = None,
    faults: Sequence[SonarFault] | Sequence[Sequence[SonarFault]] | None = None,
    duration: float | None = None,
    layouts: Sequence[Scenario] | None = None,
    layout_of: Sequence[int] | np.ndarray | None = None,
) -> BatchResult:
    """Run ``N`` robots in one scenario at once.

    Parameters
    ----------
    scenario : Scenario or str
        A scenario or a built-in name / TOML path.
    robot : RobotProfile
    gains : GainSet or list of N GainSet
        One gain set for all, or one per robot.
    n : int, optional
        Number of robots (default: from ``seeds``, ``start_poses`` or ``gains``, else 1).
    seeds : int or list of N int
        Seed of each robot's own random stream, ``numpy.random.default_rng(seeds[i])`` (an int ``s``
        gives ``s, s+1, ...``). Robot ``i``'s run depends on ``seeds[i]`` (and its start, gains and
        faults) only, not on ``N`` or on the other robots: robot ``i`` of a batch is bit for bit the
        run of :func:`simulate` with ``seed=seeds[i]``, so the same seeds give common random numbers
        across gain sets or controllers.
    start_poses : ndarray, shape (N, 3), optional
        Start poses (default: the scenario's).
    controller : BatchController, factory or None
        None or :class:`~corridornav.design.stack.controller.Controller`: the deployed stack (sonar/odometry
        estimator, obstacle avoidance, law; :func:`deployed_controller`), as ``corridornav simulate`` runs it.
        :class:`~corridornav.design.stack.interface.TrueStateController`: the law fed the true state, no
        avoidance. A factory ``(gains, robot, scenario) -> BatchController`` is called once per distinct gain
        set. The result's ``meta["controller"]`` is the controller's class name.
    options : SimOptions, optional
    faults : list of SonarFault, or a list of N such lists, optional
    duration : float, s, optional
        Overrides the scenario's duration.
    layouts : sequence of Scenario, optional
        Obstacle layouts of ``scenario``'s map (docs/simulator.md, "Several layouts in one batch"): each may differ
        from ``scenario`` only in its ``circles`` and ``polygons`` (and in its name, start, duration, description,
        not used: the tracker, goal, duration and default start are ``scenario``'s). Default None: ``scenario``.
    layout_of : array-like of int, shape (N,), optional
        The index into ``layouts`` of each robot's layout; required when ``layouts`` has more than one entry
        (default with one layout: all 0). Robot ``i`` runs in ``layouts[layout_of[i]]``: its sonar, collisions,
        clearances and collision event (labelled from that layout's ``surface_labels()``), bit for bit the run it
        has in a batch of that layout alone; ``result.robot_meta[i]["layout"]`` is that layout's name and
        ``["scenario"]`` its ``to_dict()`` (so ``result[i].meta`` records the robot's own map; only when ``layouts``
        is given).

    Returns
    -------
    BatchResult

    Raises
    ------
    ConfigError
        Bad input (naming the field): a start pose in a wall, a robot wider than the corridor, a layout whose
        walls / mode / d_wall / branch / reference / goal / goal_radius / width differ from the scenario's,
        ``layout_of`` missing (several layouts), of the wrong length or type, or an index out of range, ...

    Examples
    --------
    >>> from corridornav.analysis import load_gains
    >>> from corridornav.design import load_robot
    >>> b = simulate_batch("paper-corridor-clear", load_robot("pioneer-2dx"), load_gains("paper"), seeds=[3, 4],
    ...                    duration=2.0)
    >>> len(b), b.pose.shape[0], b.status
    (2, 2, ['duration', 'duration'])
    """
    inp = _validate(scenario, robot, gains, n, seeds, start_poses, options, faults, duration, layouts, layout_of)
    ctrl, ctrl_name = _make_controller(controller, inp.gains, inp.robot, inp.scenario)
    loop = _Loop(inp, ctrl)
    rows = loop.run()
    return _build_result(inp, loop, rows, ctrl_name)


def simulate(
    scenario: Scenario | str,
    robot: RobotProfile,
    gains: GainSet,
    *,
    seed: int = 0,
    start_pose: np.ndarray | None = None,
    controller: BatchController | ControllerFactory | None = None,
    options: SimOptions | None = None,
    faults: Sequence[SonarFault] | None = None,
    duration: float | None = None,
) -> SimResult:
    """Run one robot through a scenario (the batch of one; see :func:`simulate_batch`).

    ``controller`` defaults to the deployed :class:`~corridornav.design.stack.controller.Controller`
    (estimator + obstacle avoidance, as ``corridornav simulate``); pass ``controller=TrueStateController``
    for the law fed the true state.

    Examples
    --------
    >>> from corridornav.analysis import load_gains
    >>> from corridornav.design import load_robot
    >>> r = simulate("paper-corridor-clear", load_robot("pioneer-2dx"), load_gains("paper"), seed=1)
    >>> r.status, r.metrics.collision
    ('goal', False)
    """
    if not isinstance(gains, GainSet):
        raise ConfigError(f"simulate.gains: expected a GainSet, got {type(gains).__name__}")
    b = simulate_batch(scenario, robot, gains, n=1, seeds=[seed],
                       start_poses=None if start_pose is None else np.asarray(start_pose, dtype=float).reshape(1, -1),
                       controller=controller, options=options, faults=None if faults is None else [list(faults)],
                       duration=duration)
    return b[0]
