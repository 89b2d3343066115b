"""The sonar ring model: beam cones sampled by rays, specular planes, edges and corners, firing order, noise.

Two echo models (``SonarOptions.model``; docs/simulator.md compares them):

``"physical"`` (default), after Kuc & Siegel, "Physically based simulation model for acoustic sensor
robot navigation", IEEE PAMI 9(6), 1987, and Leonard & Durrant-Whyte, *Directed Sonar Sensing for
Mobile Robot Navigation*, Kluwer 1992 (planes, corners and edges as the three target types). The
transducer reports the nearest of these echoes (a Polaroid ranger reports the first echo):

- **Planes**: the cone of ``beam_width`` is sampled by ``n_rays`` rays; a ray echoes from the wall
  it hits when *its own* incidence (angle between the ray and the wall's normal) is at most
  ``ray_tolerance = max(validity_angle - beam_width / 2, ray spacing / 2)`` (``validity_angle``
  with a single ray). A plane is so seen exactly while its normal lies within ``validity_angle``
  of the axis (the paper's 17 deg, section 5: half the 15 deg cone plus 9.5 deg), at the range
  along the echoing ray.
- **Cylinders**: the echo comes from the specular point (the circle's point nearest the
  transducer, range ``|o - c| - r``) when its direction lies within ``beam_width / 2 +
  ray_tolerance`` of the axis and nothing is in between.
- **Concave corners** (two surfaces meeting at less than 180 deg as seen from the transducer)
  retro-reflect: a corner inside the cone (within ``beam_width / 2`` of the axis) and in sight
  echoes at its distance, up to ``range_max``.
- **Convex edges** (box corners, wall ends, door jambs; more than 180 deg as seen) diffract a much
  weaker echo: an edge inside the cone and in sight is detected with probability
  ``edge_detect`` up to ``edge_full`` metres, falling linearly to 0 at ``edge_range`` (a fixed
  detection threshold against an echo amplitude that falls faster with range than a plane's). One
  uniform draw per firing (from the runner's per-robot stream) is the ping's threshold: an edge at
  range r is seen when the draw is below p(r).

``"legacy"`` (the model before issue 10, kept for comparison): the transducer reports the nearest
ray hit whose surface normal lies within ``validity_angle`` of the *transducer's axis*; vertices
give no echo of their own.

Common to both:

- **Specular limit**: ``specular = False`` makes every ray hit echo (the ideal sensor; the physical
  model then reduces to the nearest hit of the cone, as the legacy one). When no ray echoes the
  transducer reads ``range_max``, or, with ``multipath``, the length of the axis ray's single
  specular bounce path when the second surface sends it back (a longer, wrong reading).
- **Range limits**: hits beyond ``range_max`` give no echo; hits nearer than ``range_min`` read
  ``range_min`` (the ranger cannot measure closer).
- **Firing**: transducers fire in groups (by default the Pioneer's two banks, front ``S0..S7`` and
  rear ``S8..S15``, one of each together), one group every ``fire_period / n_groups`` seconds, so each
  transducer is read every ``fire_period`` (0.32 s on a Pioneer); a reading is held until refreshed.
  ``fire_period = 0`` fires every transducer at the start of every control period.
- **Noise**: a reading is multiplied by ``1 + noise_rel * N(0, 1)`` (Polaroid: about 1 % of reading).
- **Dropouts**: with probability ``dropout`` a reading is lost and reads ``range_max``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from corridornav.analysis._io import ConfigError, check_number
from corridornav.design.robot import SonarRing

from . import _kernels
from .geometry import PAD_BEYOND, map_vertices

__all__ = ["MODELS", "SonarModel", "SonarOptions", "default_fire_groups"]

#: The echo models of :class:`SonarOptions`.
MODELS = ("physical", "legacy")


def default_fire_groups(n: int) -> tuple[tuple[int, ...], ...]:
    """Firing groups of a ring of ``n`` transducers: two banks fired in parallel (Pioneer), or one by one (odd n)."""
    if n % 2 == 0 and n >= 2:
        half = n // 2
        return tuple((i, i + half) for i in range(half))
    return tuple((i,) for i in range(n))


@dataclass(frozen=True)
class SonarOptions:
    """Switches of the sonar model.

    Parameters
    ----------
    n_rays : int
        Rays sampling each beam cone (1: the axis only).
    specular : bool
        Apply the specular limit (validity angle). Off: every hit echoes.
    multipath : bool
        When the specular limit removes every echo, return the axis ray's bounce path (if any).
    noise : bool
        Range noise of ``noise_rel`` of the reading.
    dropout : bool
        Random lost readings with the ring's ``dropout`` probability.
    firing : bool
        Fire in groups at the ring's ``fire_period``; off: every transducer every control period.
    fire_groups : tuple of tuple of int, optional
        Transducers fired together, in firing order (default :func:`default_fire_groups`).
    model : str
        ``"physical"`` (planes per ray, cylinders' specular point, corners, edges) or ``"legacy"``
        (see the module docstring).
    edge_range : float, m
        Physical model: convex edges are never detected beyond this range (default 3.0 m; an
        approximate figure: the literature reports edges weaker than planes and seen at shorter range).
    edge_full : float, m
        Physical model: up to this range an edge in the cone is detected with ``edge_detect``.
    edge_detect : float
        Physical model: detection probability of an edge at short range (default 0.95).
    """

    n_rays: int = 5
    specular: bool = True
    multipath: bool = True
    noise: bool = True
    dropout: bool = True
    firing: bool = True
    fire_groups: tuple[tuple[int, ...], ...] | None = None
    model: str = "physical"
    edge_range: float = 3.0
    edge_full: float = 1.5
    edge_detect: float = 0.95

    def __post_init__(self) -> None:
        if isinstance(self.n_rays, bool) or not isinstance(self.n_rays, (int, np.integer)) or self.n_rays < 1:
            raise ConfigError(f"SonarOptions.n_rays: expected a positive integer, got {self.n_rays!r}")
        if self.model not in MODELS:
            raise ConfigError(f"SonarOptions.model: expected one of {', '.join(MODELS)}, got {self.model!r}")
        check_number(self.edge_range, "SonarOptions.edge_range", unit="m", positive=True)
        check_number(self.edge_full, "SonarOptions.edge_full", unit="m", nonnegative=True)
        if self.edge_full >= self.edge_range:
            raise ConfigError(f"SonarOptions.edge_full: expected less than edge_range = {self.edge_range} m, "
                              f"got {self.edge_full!r}")
        if isinstance(self.edge_detect, bool) or not isinstance(self.edge_detect, (int, float)) \
                or not 0.0 <= float(self.edge_detect) <= 1.0:
            raise ConfigError(f"SonarOptions.edge_detect: expected a probability in [0, 1], got {self.edge_detect!r}")

    @property
    def physical(self) -> bool:
        """Whether the physical echo model runs (``model == "physical"`` with the specular limit on)."""
        return self.model == "physical" and self.specular

    @classmethod
    def ideal(cls, n_rays: int = 1) -> SonarOptions:
        """Perfect sensors: the axis range to the nearest surface, every period, no noise, no loss."""
        return cls(n_rays=n_rays, specular=False, multipath=False, noise=False, dropout=False, firing=False)


class SonarModel:
    """A ring's readings in a map, for a batch of robots.

    Parameters
    ----------
    ring : SonarRing
    options : SonarOptions
    dt : float, s
        Control period (the firing schedule is laid over it).
    n_sub : int
        Plant sub-steps per period (a transducer fires at the pose of the sub-step it falls in).
    """

    def __init__(self, ring: SonarRing, options: SonarOptions, dt: float, n_sub: int) -> None:
        self.ring = ring
        self.options = options
        self.dt = float(dt)
        self.n_sub = int(n_sub)
        n = ring.n
        groups = options.fire_groups if options.fire_groups is not None else default_fire_groups(n)
        flat = [i for g in groups for i in g]
        if sorted(flat) != list(range(n)):
            raise ConfigError(f"SonarOptions.fire_groups: expected every transducer 0..{n - 1} exactly once, got {groups!r}")
        self.groups = tuple(tuple(int(i) for i in g) for g in groups)
        if options.n_rays == 1:
            self.offsets = np.zeros(1)
        else:
            self.offsets = np.linspace(-ring.beam_width / 2, ring.beam_width / 2, options.n_rays)
        self.cos_valid = math.cos(ring.validity_angle) if options.specular else -2.0
        spacing = ring.beam_width / (options.n_rays - 1) if options.n_rays > 1 else 0.0
        span = ring.beam_width / 2 if options.n_rays > 1 else 0.0  # half the angle the rays cover
        #: per-ray incidence tolerance of the physical model (rad): the validity angle less the rays' half
        #: span, so a plane echoes while its normal is within validity_angle of the axis (one ray: all of it)
        self.ray_tolerance = max(ring.validity_angle - span, spacing / 2)
        self._prm = np.array([float(ring.range_max), math.cos(self.ray_tolerance), self.cos_valid,
                              math.cos(ring.beam_width / 2), math.cos(span + self.ray_tolerance),
                              float(options.edge_range), float(options.edge_full), float(options.edge_detect)])
        self._features: tuple[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
        self._stacked: tuple[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None  # of stacked layouts
        self._tr: dict[bytes, np.ndarray] = {}
        self.slot = (ring.fire_period / len(self.groups)) if (options.firing and ring.fire_period > 0) else 0.0

    def schedule(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Transducers fired during control period ``k`` and the sub-step each fires at.

        Returns ``(transducers (F,), sub_steps (F,))``, new arrays (the schedule is computed once per period index
        and firing layout, :func:`_schedule`).
        """
        if self.slot == 0.0:
            return np.arange(self.ring.n), np.zeros(self.ring.n, dtype=np.int64)
        tr, sub = _schedule(self.groups, self.slot, self.dt, self.n_sub, int(k))
        return np.array(tr, dtype=np.int64), np.array(sub, dtype=np.int64)

    def vertices(self, segs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The map's vertices and their surface directions (:func:`.geometry.map_vertices`), cached per map.

        ``segs`` (M, 4) gives ``verts`` (V, 2), ``angles`` (V, D), ``count`` (V,). Stacked layouts ``segs``
        (L, M, 4) (:func:`.geometry.stack_layouts`) give each layout's tables stacked, (L, V_max, 2),
        (L, V_max, D), (L, V_max): a layout with fewer vertices is padded with vertices :data:`PAD_BEYOND` beyond
        ``segs``' largest coordinate, with no directions (``count`` 0, angles NaN): the kernels' reach test
        (:func:`._kernels._cull_vertices`) culls them before they are looked at.
        """
        segs = np.ascontiguousarray(segs, dtype=float)
        if segs.ndim == 2:
            key = segs.tobytes()
            if self._features is None or self._features[0] != key:
                v, a, c = _map_vertices(key, segs.shape[0])
                self._features = (key, (v.copy(), a.copy(), c.copy()))
            return self._features[1]
        key = segs.tobytes() + np.array(segs.shape).tobytes()  # the same bytes stack in other shapes
        if self._stacked is None or self._stacked[0] != key:
            tables = [_map_vertices(layout.tobytes(), layout.shape[0]) for layout in segs]
            self._stacked = (key, _stack_vertices(tables, float(np.max(np.abs(segs), initial=0.0)) + PAD_BEYOND))
        return self._stacked[1]

    def true_ranges(self, poses: np.ndarray, transducers: np.ndarray, segs: np.ndarray, circs: np.ndarray,
                    edge_uniform: np.ndarray | None = None, lay: np.ndarray | None = None,
                    tables: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """Echo range before noise, shape (N, F); ``inf`` for no echo.

        Parameters
        ----------
        poses : ndarray, shape (N, F, 3)
            The robot pose at each firing.
        transducers : ndarray, shape (F,)
        segs, circs : ndarray, shapes (M, 4), (K, 3), m
            The map; or stacked layouts (L, M, 4), (L, K, 3) (:func:`.geometry.stack_layouts`) with ``lay``.
        edge_uniform : ndarray, shape (N, F), optional
            Physical model: each ping's uniform draw for edge detection (an edge at range r is seen
            when the draw is below p(r)). None: every edge with p(r) > 0 is seen.
        lay : ndarray of int64, shape (N,), optional
            Stacked layouts: the layout of each robot (C-contiguous int64 with values in ``0..L-1``, as the
            runner builds it; the compiled kernels index with it unchecked).
        tables : (verts, angles, count), optional
            :meth:`vertices` of ``segs``, when the caller has them (the runner, once per batch); default: looked up.
        """
        if (lay is not None or getattr(segs, "ndim", 2) != 2) and \
                ((lay is None) != (np.ndim(segs) == 2) or np.ndim(circs) != 3):
            raise ConfigError(f"SonarModel.true_ranges: expected segs (M, 4) and circs (K, 3) without lay, or stacked "
                              f"(L, M, 4) and (L, K, 3) with lay, got shapes {np.shape(segs)}, {np.shape(circs)} and "
                              f"lay {'None' if lay is None else np.shape(lay)}")
        key = np.asarray(transducers).tobytes()
        tr = self._tr.get(key)
        if tr is None:
            tr = self._tr[key] = np.ascontiguousarray(self.ring.poses[transducers])
        if not self.options.physical:
            return _kernels.sonar_ranges(poses, tr, self.offsets, segs, circs, float(self.ring.range_max), self.cos_valid,
                                         bool(self.options.multipath), lay)
        verts, vang, vcnt = self.vertices(segs) if tables is None else tables
        u = np.zeros(poses.shape[:2]) if edge_uniform is None else np.ascontiguousarray(edge_uniform, dtype=float)
        if u.shape != poses.shape[:2]:
            raise ConfigError(f"SonarModel.true_ranges.edge_uniform: expected shape {poses.shape[:2]}, got {u.shape}")
        return _kernels.sonar_ranges_phys(poses, tr, self.offsets, segs, circs, verts, vang, vcnt, self._prm,
                                          bool(self.options.multipath), u, lay)

    def readings(self, true: np.ndarray, normal: np.ndarray, uniform: np.ndarray) -> np.ndarray:
        """Readings from echo ranges ``true`` (N, F) with standard normals and uniforms of the same shape.

        A reading is ``true * (1 + noise_rel * normal)`` clipped to ``[range_min, range_max]``, ``range_max`` for no
        echo or a dropout (``uniform < dropout``); one compiled pass (:func:`._kernels.sonar_readings`).
        """
        ring = self.ring
        noise = float(ring.noise_rel) if self.options.noise and ring.noise_rel > 0 else 0.0
        drop = float(ring.dropout) if self.options.dropout and ring.dropout > 0 else 0.0
        return _kernels.sonar_readings(true, normal, uniform, noise, float(ring.range_min), float(ring.range_max), drop)


@functools.lru_cache(maxsize=8192)
def _schedule(groups: tuple[tuple[int, ...], ...], slot: float, dt: float, n_sub: int,
              k: int) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """:meth:`SonarModel.schedule` of period ``k``: the groups firing every ``slot`` s laid over periods of ``dt`` s,
    each at the sub-step (of ``n_sub``) it falls in. A pure function of its arguments, so remembered."""
    t0 = k * dt
    t1 = t0 + dt
    j = math.ceil(t0 / slot - 1e-9)
    tr: list[int] = []
    sub: list[int] = []
    while j * slot < t1 - 1e-9:
        g = groups[j % len(groups)]
        s = min(int((j * slot - t0) / dt * n_sub + 1e-9), n_sub - 1)
        tr.extend(g)
        sub.extend([s] * len(g))
        j += 1
    return tuple(tr), tuple(sub)


@functools.lru_cache(maxsize=64)
def _map_vertices(key: bytes, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`.geometry.map_vertices` of the segments whose float64 bytes are ``key`` (``m`` rows), remembered across
    runs (a campaign's runs share a few maps); read-only, each :class:`SonarModel` keeps its own copy."""
    out = map_vertices(np.frombuffer(key, dtype=float).reshape(m, 4))
    for a in out:
        a.flags.writeable = False
    return out


def _stack_vertices(tables: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
                    far: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-layout vertex tables (:func:`.geometry.map_vertices`) stacked to (L, V_max, 2), (L, V_max, D), (L, V_max);
    the padding vertices sit at ``(far, far)``, out of every robot's reach, with no directions."""
    L = len(tables)
    vmax = max(len(t[0]) for t in tables)
    d = tables[0][1].shape[1]
    verts = np.full((L, vmax, 2), far)
    angles = np.full((L, vmax, d), np.nan)
    count = np.zeros((L, vmax), dtype=np.int64)
    for j, (v, a, c) in enumerate(tables):
        verts[j, :len(v)] = v
        angles[j, :len(v)] = a
        count[j, :len(v)] = c
    return verts, angles, count


def check_ring_options(ring: SonarRing, options: SonarOptions) -> None:
    """Validate options against a ring (used by the runner)."""
    check_number(ring.range_max, "SonarRing.range_max", unit="m", positive=True)
    if options.fire_groups is not None:
        SonarModel(ring, options, 0.1, 1)
