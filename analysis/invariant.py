"""The certified invariant set: the largest paved set inside the constraints that the loop never leaves.

:func:`~corridornav.analysis.region.certify_region` certifies one sublevel set {V <= c} of the
paper's V (eq. 5), cut by the first constraint it touches. A level set of a fixed V cannot follow
the box-shaped constraint set, so most of the region of attraction inside the constraints is left
unproved. This module computes a second certificate (claim ``certified_invariant_set``), the
discrete analogue of a viability kernel computed with interval methods (Saint-Pierre 1994;
Jaulin, Kieffer, Didrit and Walter, *Applied Interval Analysis*, Springer 2001, ch. 7):

1. **Pave** the constraint box ``|x_tilde| <= X``, ``|phi| <= Phi`` into ``n_x x n_phi`` cells. A cell
   is admissible when, in arb ball arithmetic (outward rounding), every state of it keeps the wall
   clearance (``|x_tilde| + e(phi) <= H`` with ``e`` the lateral extent of the footprint, a circle
   or a polygon), sonar validity ``|phi| <= validity angle`` and forward motion ``u > 0`` (eq. 9).
2. **Enclose one step** of the loop from every cell:

   - *sampled* loop: the exact zero-order-hold map ``F`` (:func:`~corridornav.analysis.law.sampled_step`)
     over one control period ``dt``, enclosed by the natural interval extension intersected with the
     mean-value form ``F(c) + J_F(B) (B - c)``; the states *between* samples (the held arc,
     evaluated with the time as a ball ``[0, dt]``) must keep the constraints;
   - *continuous* loop (eq. 4): a validated Taylor step of length ``h``. A Picard a-priori enclosure
     ``E`` with ``B + [0, h] f(E)`` inside the interior of ``E`` contains the whole trajectory tube
     over ``[0, h]`` and must keep the constraints; the end point lies in
     ``B + h f(B) + h^2/2 (J_f f)(E)`` (also in its mean-value form), where ``J_f`` encloses the
     Clarke generalised Jacobian (the law is Lipschitz; ``|.|`` has slopes in ``[-1, 1]`` at 0).
3. **Remove**, until nothing changes, every cell whose enclosed image meets a cell outside the set.
   What is left, ``S``, satisfies ``step(S) ⊂ S`` with every tube inside the constraints: each
   trajectory from ``S`` keeps the constraints for all time, and (continuous loop)
   ``S~ = union over t in [0, h] of the flow of S`` is a forward invariant set inside the constraints.
4. **Prove convergence** by finite-step reachability: ``R_0`` are the cells of ``S`` inside a
   certified level set ``{V <= c_T}``; ``R_{k+1}`` adds the cells whose image lies in ``R_k``. A cell of
   ``R_k`` reaches ``{V <= c_T}`` in at most ``k`` steps (staying in ``S``), and from there converges
   by the existing claims (sampled loop: ``sampled_data_decrease``, whose start level
   ``c - (m-1) rho`` is the target). For the continuous loop convergence also follows from LaSalle
   directly: the trajectories stay in the compact union of the tubes, where ``u > 0`` and
   ``V' = -k_phi phi^2 <= 0`` (claim ``lyapunov_decrease``), and the only invariant subset of
   ``{phi = 0}`` there is the origin; so every cell of ``S`` is certified and ``R`` is extra evidence.
   For the sampled loop the certified cells are ``S ∩ R``; cells of ``S`` outside ``R`` are reported
   as invariant without a convergence proof.

The symmetry ``F(-s) = -F(s)`` of the law (``u`` even, ``omega`` odd) halves the work: images are
enclosed for the cells with ``x_tilde >= 0`` and mirrored.

Nothing sampled enters the verdict: a cell is certified only by arb enclosures; the dense
numerical cross-check (images of random states of certified cells land in the set) can only make
the claim fail.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import flint
import numpy as np

from . import law
from .backend import ARB, NUMPY
from .claims import Claim
from .interval import ball, lower, upper
from .limits import Limits
from .region import certify_region, wall_distance
from .sampled import JET, Jet

__all__ = [
    "STATUS",
    "InvariantSet",
    "certified_invariant_set",
    "check_certified_invariant_set",
    "envelope_in_sampled_set",
    "invariant_envelope",
    "polygon_lateral_extent",
    "sample_invariant_set",
]

#: Proof status of a cell (the codes of :attr:`InvariantSet.status`).
STATUS = {
    0: "outside the constraints (some state of the cell violates wall clearance, sonar validity or u > 0)",
    1: "escapes: the step's tube or image enclosure leaves the constraints",
    2: "removed: the image enclosure meets a removed cell",
    3: "invariant, convergence not proved (the image chain does not reach the target level set)",
    4: "certified: in the invariant set, and its trajectories converge (continuous: LaSalle inside u > 0; sampled: "
       "they reach the target level set in finite steps)",
}
OUTSIDE, ESCAPES, REMOVED, UNPROVED, CERTIFIED = range(5)

LOOPS = ("continuous", "sampled")


def polygon_lateral_extent(vertices: Any) -> Callable[[Any], float]:
    """Lateral extent ``e(phi) = max_v |v_x sin(phi) + v_y cos(phi)|`` of a polygon footprint.

    Parameters
    ----------
    vertices : array_like, shape (K, 2), m
        Footprint vertices in the robot frame (``x`` forward, ``y`` to the left). For a rectangle of
        half-width ``w``, front ``f`` and rear ``r``: ``[(f, w), (f, -w), (-r, -w), (-r, w)]``.

    Returns
    -------
    callable
        ``e(P)`` for an arb ball ``P`` of headings (rad): a rigorous upper bound (float, m) of the
        extent over the ball. A state keeps the wall clearance when ``|x_tilde| + e(phi) <= H``.

    Raises
    ------
    ValueError
        If ``vertices`` is not a finite array of shape (K, 2) with K >= 3.

    Examples
    --------
    >>> e = polygon_lateral_extent([(0.25, 0.2), (0.25, -0.2), (-0.2, -0.2), (-0.2, 0.2)])
    >>> round(e(flint.arb(0.0)), 6)
    0.2
    """
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3 or not np.all(np.isfinite(v)):
        raise ValueError(f"polygon_lateral_extent.vertices: expected finite vertices of shape (K >= 3, 2) in m, "
                         f"got shape {v.shape}")
    pts = [(flint.arb(float(a)), flint.arb(float(b))) for a, b in v]

    def extent(P: Any) -> float:
        P = P if isinstance(P, flint.arb) else flint.arb(float(P))
        s, c = P.sin(), P.cos()
        return max(upper(abs(a * s + b * c)) for a, b in pts)

    return extent


@dataclass(frozen=True)
class _Constraints:
    """The constraint set: ``|x| + e(phi) <= H``, ``|phi| <= Phi``, ``u > 0`` (see :func:`_inside`)."""

    half_width: float
    extent: Callable[[Any], float] | None
    phi_max: float
    x_max: float


def _inside(x0: float, x1: float, p0: float, p1: float, gains: Any, con: _Constraints) -> bool:
    """Every state of the box ``[x0, x1] x [p0, p1]`` satisfies the constraints (rigorous).

    The bounds are compared as floats (exact); only ``u`` and the footprint extent need arb.
    """
    if not (max(abs(p0), abs(p1)) <= con.phi_max):
        return False
    P = ball(p0, p1)
    ext = 0.0 if con.extent is None else con.extent(P)
    if not (max(abs(x0), abs(x1)) + ext <= con.half_width):
        return False
    return lower(law.linear_speed(ball(x0, x1), P, gains, ARB.get(), clip=False)) > 0


@dataclass(frozen=True)
class InvariantSet:
    """A paved invariant set of the corridor loop, with the proof status of every cell.

    Cells are ``[x_edges[i], x_edges[i+1]] x [phi_edges[j], phi_edges[j+1]]``; arrays are indexed
    ``[j, i]`` (rows: heading, columns: lateral error), as ``numpy.meshgrid`` does.

    Attributes
    ----------
    loop : str
        ``"continuous"`` (eq. 4) or ``"sampled"`` (zero-order hold at ``step``).
    step : float, s
        The step of the enclosure (``h`` of the validated Taylor step, or the control period).
    steps_per_map : int
        Steps composed into the map whose fixed point is computed (period ``steps_per_map * step``):
        a longer map contracts more than the one-cell snapping of a paving grows, which is what
        stops the removal sweeps from eroding the whole set.
    x_edges : ndarray, shape (n_x + 1,), m
    phi_edges : ndarray, shape (n_phi + 1,), rad
    status : ndarray, shape (n_phi, n_x), int8
        Codes of :data:`STATUS`.
    reach_steps : ndarray, shape (n_phi, n_x), int
        Steps within which a cell's trajectories reach the target level set; ``-1`` if not proved.
    target_level : float
        ``c_T`` of the target ``{V <= c_T}``.
    constraint_area : float, m rad
        Area of the cells inside the constraints.
    box_area : float, m rad
        Area of the constraint box ``[-X, X] x [-Phi, Phi]``.
    iterations : int
        Removal sweeps until the fixed point.
    meta : dict
        Gains, limits, method, timings.
    """

    loop: str
    step: float
    steps_per_map: int
    x_edges: np.ndarray
    phi_edges: np.ndarray
    status: np.ndarray
    reach_steps: np.ndarray
    target_level: float
    constraint_area: float
    box_area: float
    iterations: int
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def certified(self) -> np.ndarray:
        """Mask of certified cells, shape (n_phi, n_x)."""
        return self.status == CERTIFIED

    @property
    def area(self) -> float:
        """Area of the certified cells (m rad)."""
        dx, dp = np.diff(self.x_edges), np.diff(self.phi_edges)
        return float(np.sum(np.outer(dp, dx)[self.certified]))

    @property
    def share_of_constraints(self) -> float:
        """Certified area over the area of the cells inside the constraints."""
        return self.area / self.constraint_area if self.constraint_area > 0 else 0.0

    @property
    def share_of_box(self) -> float:
        """Certified area over the area of the constraint box."""
        return self.area / self.box_area

    def counts(self) -> dict[str, int]:
        """Number of cells per status name."""
        names = ("outside", "escapes", "removed", "unproved", "certified")
        return {n: int(np.sum(self.status == k)) for k, n in enumerate(names)}

    def contains(self, x_tilde: Any, phi: Any) -> np.ndarray:
        """Whether states lie in a certified (closed) cell (vectorised).

        Parameters
        ----------
        x_tilde : array_like, m
        phi : array_like, rad

        Returns
        -------
        ndarray of bool, broadcast shape of the inputs
        """
        x, p = np.broadcast_arrays(np.asarray(x_tilde, float), np.asarray(phi, float))
        xe, pe, cert = self.x_edges, self.phi_edges, self.certified
        n_p, n_x = cert.shape
        in_dom = (x >= xe[0]) & (x <= xe[-1]) & (p >= pe[0]) & (p <= pe[-1])
        out = np.zeros(x.shape, dtype=bool)
        # a point on a cell edge belongs to both closed neighbours: test the cell on each side
        for i in (np.searchsorted(xe, x, side="right") - 1, np.searchsorted(xe, x, side="left") - 1):
            for j in (np.searchsorted(pe, p, side="right") - 1, np.searchsorted(pe, p, side="left") - 1):
                ok = in_dom & (i >= 0) & (i < n_x) & (j >= 0) & (j < n_p)
                out |= ok & cert[np.clip(j, 0, n_p - 1), np.clip(i, 0, n_x - 1)]
        return out

    def boxes(self, status: int | None = CERTIFIED) -> np.ndarray:
        """Cells with a given status (all cells for ``None``), shape (n, 4): ``x0, x1, phi0, phi1``."""
        jj, ii = np.nonzero(self.status == status) if status is not None else np.indices(self.status.shape).reshape(2, -1)
        return np.stack([self.x_edges[ii], self.x_edges[ii + 1], self.phi_edges[jj], self.phi_edges[jj + 1]], axis=1)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: edges, the status grid (rows: heading) and the legend."""
        return {"loop": self.loop, "step": self.step, "x_edges": self.x_edges.tolist(), "phi_edges": self.phi_edges.tolist(),
                "status": self.status.tolist(), "reach_steps": self.reach_steps.tolist(),
                "legend": {str(k): v for k, v in STATUS.items()}, "target_level": self.target_level,
                "counts": self.counts(), "area": self.area, "share_of_constraints": self.share_of_constraints,
                "share_of_box": self.share_of_box, "iterations": self.iterations}


# ----------------------------------------------------------------------------------------------
# One-step enclosures (arb)
# ----------------------------------------------------------------------------------------------


def _hull(a: Any, b: Any) -> tuple[float, float]:
    """Intersection of two enclosures of the same quantity, as floats ``(lo, hi)``."""
    return max(lower(a), lower(b)), min(upper(a), upper(b))


def _sweep(lo: float, hi: float, rate: Any, h: float) -> tuple[float, float]:
    """Bounds of ``s + t r`` over ``s in [lo, hi]``, ``t in [0, h]``, ``r`` in the ball ``rate`` (rigorous).

    Written with ``min(0, .)`` / ``max(0, .)`` so that a rate of known sign leaves the starting bound
    exact (a ball product ``[0, h] r`` would reach slightly past 0 and lose the boundary cells).
    """
    H = flint.arb(h)
    lo_r, hi_r = lower(rate), upper(rate)
    return lower(flint.arb(lo) + H * min(0.0, lo_r)), upper(flint.arb(hi) + H * max(0.0, hi_r))


def _inflate(lo: float, hi: float, factor: float, floor: float) -> tuple[float, float]:
    r = (hi - lo) * factor + floor
    return lo - r, hi + r


def _sampled_image(x0: float, x1: float, p0: float, p1: float, gains: Any, dt: float, m: int,
                   con: _Constraints) -> tuple[float, float, float, float] | None:
    """Enclosure of ``F^m(B)``, or ``None`` if a held arc may leave the constraints (see :func:`_sampled_chain`)."""
    return _sampled_chain(x0, x1, p0, p1, gains, dt, m, 1, con)[0]


def _sampled_chain(x0: float, x1: float, p0: float, p1: float, gains: Any, dt: float, m: int, repeats: int,
                   con: _Constraints) -> list[tuple[float, float, float, float] | None]:
    """Enclosures of ``F^(k m)(B)``, ``k = 1 .. repeats``, for the zero-order-hold map (``None`` from the
    first period whose held arc may leave the constraints on).

    Each intermediate ``F^k(B)`` is the intersection of the natural extension (the jets' values) and
    the mean-value form ``F^k(c) + J_{F^k}(B) (B - c)``, with ``J_{F^k}`` enclosed by forward-mode
    jets through ``k`` periods (interval chain rule); the held arc from it is evaluated with the time
    as a ball ``[0, dt]``.
    """
    A = ARB.get()
    X, P = ball(x0, x1), ball(p0, p1)
    xc, pc = (x0 + x1) / 2, (p0 + p1) / 2
    DX, DP = X - xc, P - pc
    jx, jp = Jet.variable(X, 0, 1), Jet.variable(P, 1, 1)
    cx, cp = flint.arb(xc), flint.arb(pc)
    bx, bp = X, P
    xl, xh, pl, ph = x0, x1, p0, p1  # exact float bounds of the current box (a ball's radius is rounded up)
    T = ball(0.0, dt)
    out: list[tuple[float, float, float, float] | None] = [None] * repeats
    for n in range(m * repeats):
        # the held arc: x(t) = x + t u sin(phi + w t/2) sinc(w t/2), phi(t) = phi + t w, t in [0, dt]
        u, w = law.law(bx, bp, gains, A)
        half = w * T / 2
        if not _inside(*_sweep(xl, xh, u * (bp + half).sin() * half.sinc(), dt), *_sweep(pl, ph, w, dt), gains, con):
            return out
        jx, jp = law.sampled_step(jx, jp, gains, dt, JET)
        cx, cp = law.sampled_step(cx, cp, gains, dt, A)
        xl, xh = _hull(jx.v, cx + jx.g[0] * DX + jx.g[1] * DP)
        pl, ph = _hull(jp.v, cp + jp.g[0] * DX + jp.g[1] * DP)
        bx, bp = ball(xl, xh), ball(pl, ph)
        if (n + 1) % m == 0:
            out[(n + 1) // m - 1] = (xl, xh, pl, ph)
    return out


def _picard(X: Any, P: Any, bounds: tuple[float, float, float, float], gains: Any,
            h: float) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """A-priori enclosure of the continuous trajectory tube over ``[0, h]`` from the box ``X x P``.

    Picard-Lindeloef: if ``B + [0, h] f(E)`` lies in the interior of ``E``, the solution from every
    state of ``B`` stays in ``E`` on ``[0, h]``, hence in ``B + [0, h] f(E)`` (returned, tighter).
    """
    A = ARB.get()
    x0, x1, p0, p1 = bounds
    fx, fp = law.closed_loop_rhs(X, P, gains, A)
    ex, ep = _sweep(x0, x1, fx, h), _sweep(p0, p1, fp, h)
    for k in range(6):
        # E = [ex0, ex1] x [ep0, ep1] exactly (the balls contain these closed intervals)
        (ex0, ex1), (ep0, ep1) = _inflate(*ex, 0.1 * 2**k, 1e-12), _inflate(*ep, 0.1 * 2**k, 1e-12)
        gx, gp = law.closed_loop_rhs(ball(ex0, ex1), ball(ep0, ep1), gains, A)
        nx, np_ = _sweep(x0, x1, gx, h), _sweep(p0, p1, gp, h)
        if ex0 < nx[0] and nx[1] < ex1 and ep0 < np_[0] and np_[1] < ep1:
            return nx, np_
        ex, ep = nx, np_
    return None


def _continuous_image(x0: float, x1: float, p0: float, p1: float, gains: Any, h: float, m: int,
                      con: _Constraints) -> tuple[float, float, float, float] | None:
    """Enclosure of the time-``m h`` flow of the box (``m`` validated steps, re-boxed after each), or ``None``."""
    box = (x0, x1, p0, p1)
    for _ in range(m):
        img = _continuous_step(*box, gains, h, con)
        if img is None:
            return None
        box = img
    return box


def _continuous_step(x0: float, x1: float, p0: float, p1: float, gains: Any, h: float,
                     con: _Constraints) -> tuple[float, float, float, float] | None:
    """Enclosure of the time-``h`` flow of the box, or ``None`` if the tube may leave the constraints."""
    A = ARB.get()
    X, P = ball(x0, x1), ball(p0, p1)
    tube = _picard(X, P, (x0, x1, p0, p1), gains, h)
    if tube is None or not _inside(*tube[0], *tube[1], gains, con):
        return None
    ex, ep = ball(*tube[0]), ball(*tube[1])
    # second derivative along the flow, (J_f f)(E), with J_f enclosing the Clarke Jacobian over E
    jx, jp = law.closed_loop_rhs(Jet.variable(ex, 0, 1), Jet.variable(ep, 1, 1), gains, JET)
    ax = jx.g[0] * jx.v + jx.g[1] * jp.v
    ap = jp.g[0] * jx.v + jp.g[1] * jp.v
    hh = flint.arb(h)
    r2 = hh * hh / 2
    fx, fp = law.closed_loop_rhs(X, P, gains, A)
    nx, np_ = X + hh * fx + r2 * ax, P + hh * fp + r2 * ap
    # mean-value form of g(s) = s + h f(s) on the box
    xc, pc = (x0 + x1) / 2, (p0 + p1) / 2
    cx, cp = law.closed_loop_rhs(flint.arb(xc), flint.arb(pc), gains, A)
    bx, bp = law.closed_loop_rhs(Jet.variable(X, 0, 1), Jet.variable(P, 1, 1), gains, JET)
    DX, DP = X - xc, P - pc
    mx = xc + hh * cx + (1 + hh * bx.g[0]) * DX + hh * bx.g[1] * DP + r2 * ax
    mp = pc + hh * cp + hh * bp.g[0] * DX + (1 + hh * bp.g[1]) * DP + r2 * ap
    return (*_hull(nx, mx), *_hull(np_, mp))


# ----------------------------------------------------------------------------------------------
# The paving and the fixed points
# ----------------------------------------------------------------------------------------------


def _edges(half: float, n: int) -> np.ndarray:
    """Cell edges of ``[-half, half]`` in ``n`` (even) cells, exactly antisymmetric."""
    pos = np.linspace(0.0, half, n // 2 + 1)
    return np.concatenate([-pos[:0:-1], pos])


def _index_range(edges: np.ndarray, lo: float, hi: float) -> tuple[int, int]:
    """Indices of the first and last closed cells whose union covers ``[lo, hi]``."""
    i0 = int(np.searchsorted(edges, lo, side="right")) - 1
    i1 = int(np.searchsorted(edges, hi, side="left")) - 1
    n = len(edges) - 1
    return min(max(i0, 0), n - 1), min(max(i1, 0), n - 1)


def _dead_in_rect(alive: np.ndarray, rect: np.ndarray) -> np.ndarray:
    """Number of non-alive cells in each cell's image rectangle ``rect[..., (i0, i1, j0, j1)]``."""
    dead = np.pad((~alive).astype(np.int64), ((1, 0), (1, 0))).cumsum(0).cumsum(1)
    i0, i1, j0, j1 = (rect[..., k] for k in range(4))
    return dead[j1 + 1, i1 + 1] - dead[j0, i1 + 1] - dead[j1 + 1, i0] + dead[j0, i0]


def _largest_invariant(alive: np.ndarray, rect: np.ndarray) -> tuple[np.ndarray, int]:
    """Remove cells whose image meets a removed cell until ``image(set) ⊂ set``; returns (set, sweeps)."""
    alive = alive.copy()
    sweeps = 0
    while True:
        sweeps += 1
        keep = alive & (_dead_in_rect(alive, rect) == 0)
        if np.array_equal(keep, alive):
            return alive, sweeps
        alive = keep


def _reach(alive: np.ndarray, target: np.ndarray, rects: Sequence[np.ndarray]) -> np.ndarray:
    """Graph steps within which each cell's image chain reaches ``target`` (``-1``: not proved).

    ``rects`` are alternative image rectangles of each cell (maps of different lengths); a cell is
    reached when one of its images lies in reached cells.
    """
    steps = np.where(target & alive, 0, -1)
    reached = target & alive
    k = 0
    while True:
        k += 1
        ok = np.zeros_like(alive)
        for r in rects:
            ok |= _dead_in_rect(reached, r) == 0
        new = alive & ~reached & ok
        if not new.any():
            return steps
        steps[new] = k
        reached = reached | new


def _longer_rects(gains: Any, con: _Constraints, dt: float, m: int, xe: np.ndarray, pe: np.ndarray,
                  cells: np.ndarray, repeats: int) -> list[np.ndarray]:
    """Image rectangles of ``F^(k m)``, ``k = 2 .. repeats``, for the marked cells (mirrored to ``x < 0``).

    Where the flow is slow (near the wall, where the trajectory turns back) one map of ``m`` periods
    moves a cell by less than its own size, so the cell's image meets itself and the reachability
    chain cannot close; a longer map of the same invariant set moves it further. Cells without a
    longer image get an unusable rectangle (the whole grid).
    """
    nx, npp = len(xe) - 1, len(pe) - 1
    full = np.array([0, nx - 1, 0, npp - 1])
    out = [np.broadcast_to(full, (npp, nx, 4)).copy() for _ in range(repeats - 1)]
    for j, i in zip(*np.nonzero(cells), strict=True):
        if i < nx // 2:
            continue
        imgs = _sampled_chain(float(xe[i]), float(xe[i + 1]), float(pe[j]), float(pe[j + 1]), gains, dt, m, repeats, con)
        for k, img in enumerate(imgs[1:]):
            if img is None or img[0] < xe[0] or img[1] > xe[-1] or img[2] < pe[0] or img[3] > pe[-1]:
                continue
            i0, i1 = _index_range(xe, img[0], img[1])
            j0, j1 = _index_range(pe, img[2], img[3])
            out[k][j, i] = (i0, i1, j0, j1)
            out[k][npp - 1 - j, nx - 1 - i] = (nx - 1 - i1, nx - 1 - i0, npp - 1 - j1, npp - 1 - j0)
    return out


def _validate(gains: Any, limits: Limits, loop: str, cells: Sequence[int], step: float | None,
              footprint: Any, half_width: float | None) -> tuple[int, int, float]:
    if loop not in LOOPS:
        raise ValueError(f"certified_invariant_set.loop: expected one of {LOOPS}, got {loop!r}")
    if (not isinstance(cells, (tuple, list)) or len(cells) != 2
            or not all(isinstance(c, (int, np.integer)) and not isinstance(c, bool) and c >= 4 and c % 2 == 0 for c in cells)):
        raise ValueError(f"certified_invariant_set.cells: expected two even integers >= 4 (n_x, n_phi), got {cells!r}")
    if step is None:
        step = limits.dt if loop == "sampled" else 0.1
    if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
        raise ValueError(f"certified_invariant_set.step: expected a positive number in s, got {step!r}"
                         + (" (the sampled loop needs limits.dt > 0)" if loop == "sampled" else ""))
    if footprint is not None and not (isinstance(half_width, (int, float)) and math.isfinite(half_width) and half_width > 0):
        raise ValueError(f"certified_invariant_set.half_width: expected the corridor half-width in m (a positive number) "
                         f"with a polygon footprint, got {half_width!r}")
    if not math.isfinite(limits.clearance) and footprint is None:
        raise ValueError("certified_invariant_set: limits.clearance is infinite; the paving needs a bounded x_tilde "
                         "(give the corridor width to RobotProfile.limits, or a footprint and half_width)")
    return int(cells[0]), int(cells[1]), float(step)


def _constraints(gains: Any, limits: Limits, footprint: Any, half_width: float | None) -> _Constraints:
    phi_max = min(float(limits.validity_angle), math.pi / 2)
    if footprint is None:
        H, ext = float(limits.clearance), None
    else:
        assert half_width is not None, "a footprint comes with the corridor half-width"
        H, ext = float(half_width), polygon_lateral_extent(footprint)
    x_max = H
    if ext is not None:
        # the domain only bounds the paving (cells outside the constraints are filtered rigorously)
        x_max = H - min(ext(flint.arb(float(p))) for p in np.linspace(-phi_max, phi_max, 33))
    if gains.k > 0:
        x_max = min(x_max, gains.u_d / gains.k)
    return _Constraints(half_width=H, extent=ext, phi_max=phi_max, x_max=x_max)


def certified_invariant_set(
    gains: Any,
    limits: Limits,
    *,
    loop: str = "continuous",
    cells: Sequence[int] = (96, 64),
    step: float | None = None,
    steps_per_map: int | None = None,
    target_level: float | None = None,
    footprint: Any = None,
    half_width: float | None = None,
) -> InvariantSet:
    """Pave the constraint box, remove what can leave it, and prove convergence from what is left.

    See the module docstring for the method. Symbols: ``x_tilde`` lateral error (m), ``phi`` heading
    error (rad), eq. (2)-(9) of Carelli & Freire.

    Parameters
    ----------
    gains : GainSet
    limits : Limits
        ``validity_angle`` (sonar validity), ``clearance`` (wall clearance of the circular footprint,
        used when ``footprint`` is None) and ``dt`` (control period of the sampled loop).
    loop : {"continuous", "sampled"}
        Which closed loop: eq. (4), or the zero-order hold at ``dt``.
    cells : (int, int)
        Number of cells ``(n_x, n_phi)`` of the paving (even numbers).
    step : float, s, optional
        Step of the enclosed map: the control period for the sampled loop (default ``limits.dt``),
        the Taylor step ``h`` for the continuous loop (default 0.1 s).
    target_level : float, optional
        Level ``c_T`` of the target ``{V <= c_T}`` from which convergence is already certified.
        Default: ``c`` of :func:`~corridornav.analysis.region.certify_region` for the continuous loop
        (V' <= 0 there); for the sampled loop pass ``invariant_start_level`` of the claim
        ``sampled_data_decrease`` (:func:`check_certified_invariant_set` does).
    footprint : array_like, shape (K, 2), m, optional
        Polygon footprint (robot frame); the wall constraint becomes ``|x_tilde| + e(phi) <= half_width``
        (:func:`polygon_lateral_extent`). Default: the circle behind ``limits.clearance``.
    half_width : float, m, optional
        Corridor half-width (distance from the desired line to each wall); required with ``footprint``.

    Returns
    -------
    InvariantSet

    Raises
    ------
    ValueError
        On a malformed ``loop``, ``cells``, ``step``, ``target_level`` or a footprint without ``half_width``.

    Examples
    --------
    >>> from corridornav.analysis import load_gains
    >>> from corridornav.design import load_robot
    >>> s = certified_invariant_set(load_gains("paper"), load_robot("pioneer-2dx").limits(1.40), cells=(24, 16))
    >>> s.counts()["certified"] > 0
    True
    """
    t0 = time.perf_counter()
    nx, npp, h = _validate(gains, limits, loop, cells, step, footprint, half_width)
    m = steps_per_map if steps_per_map is not None else max(1, round(2.0 / h))
    if not (isinstance(m, int) and not isinstance(m, bool) and m >= 1):
        raise ValueError(f"certified_invariant_set.steps_per_map: expected a positive integer, got {steps_per_map!r}")
    con = _constraints(gains, limits, footprint, half_width)
    if target_level is None:
        if loop == "sampled":
            raise ValueError("certified_invariant_set.target_level: the sampled loop needs the level from which "
                             "sampled_data_decrease certifies convergence (its evidence 'invariant_start_level')")
        target_level = certify_region(gains, limits).c
    if not (isinstance(target_level, (int, float)) and math.isfinite(target_level) and target_level > 0):
        raise ValueError(f"certified_invariant_set.target_level: expected a positive level of V, got {target_level!r}")
    xe, pe = _edges(con.x_max, nx), _edges(con.phi_max, npp)
    valid, rect, escapes, target = _pave(gains, con, loop, h, m, xe, pe, float(target_level))
    alive, sweeps = _largest_invariant(valid & ~escapes, rect)
    rects = [rect]
    steps = _reach(alive, target, rects)
    if loop == "sampled" and np.any(alive & (steps < 0)):
        rects += _longer_rects(gains, con, h, m, xe, pe, alive & (steps < 0), 6)
        steps = _reach(alive, target, rects)
    # continuous loop, LaSalle: trajectories stay in the compact union of the tubes, inside u > 0, where
    # V' = -k_phi phi^2 <= 0 (claim lyapunov_decrease); the only invariant subset of {phi = 0} there is
    # the origin, so every invariant cell converges (the reach steps are extra evidence). Sampled loop:
    # trajectories from a reached cell stay in the invariant set and enter the target in finite steps.
    final = alive if loop == "continuous" else alive & (steps >= 0)
    status = np.full((npp, nx), OUTSIDE, dtype=np.int8)
    status[valid & escapes] = ESCAPES
    status[valid & ~escapes & ~alive] = REMOVED
    status[alive & ~final] = UNPROVED
    status[final] = CERTIFIED
    steps = np.where(final, steps, -1)
    status.flags.writeable = False
    steps.flags.writeable = False
    dx, dp = np.diff(xe), np.diff(pe)
    meta = {"gains": gains.to_dict() if hasattr(gains, "to_dict") else {}, "cells": [nx, npp],
            "half_width": con.half_width, "footprint": None if footprint is None else np.asarray(footprint, float).tolist(),
            "phi_max": con.phi_max, "x_max": con.x_max,
            "method": "interval-rigorous (arb paving)", "seconds": time.perf_counter() - t0}
    return InvariantSet(loop=loop, step=h, steps_per_map=m, x_edges=xe, phi_edges=pe, status=status, reach_steps=steps,
                        target_level=float(target_level), constraint_area=float(np.sum(np.outer(dp, dx)[valid])),
                        box_area=float((xe[-1] - xe[0]) * (pe[-1] - pe[0])), iterations=sweeps, meta=meta)


def _pave(gains: Any, con: _Constraints, loop: str, h: float, m: int, xe: np.ndarray, pe: np.ndarray,
          c_target: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Admissible cells, image index rectangles ``(i0, i1, j0, j1)``, escaping cells and target cells.

    Enclosures are computed for ``x >= 0`` (columns ``n_x/2 ..``) and mirrored (``F(-s) = -F(s)``).
    """
    A = ARB.get()
    nx, npp = len(xe) - 1, len(pe) - 1
    valid = np.zeros((npp, nx), bool)
    escapes = np.zeros((npp, nx), bool)
    target = np.zeros((npp, nx), bool)
    rect = np.zeros((npp, nx, 4), np.int64)
    image = _sampled_image if loop == "sampled" else _continuous_image
    x_lo, x_hi, p_lo, p_hi = xe[0], xe[-1], pe[0], pe[-1]
    for j in range(npp):
        for i in range(nx // 2, nx):
            x0, x1, p0, p1 = float(xe[i]), float(xe[i + 1]), float(pe[j]), float(pe[j + 1])
            mj, mi = npp - 1 - j, nx - 1 - i
            X, P = ball(x0, x1), ball(p0, p1)
            if not _inside(x0, x1, p0, p1, gains, con):
                continue
            valid[j, i] = valid[mj, mi] = True
            target[j, i] = target[mj, mi] = upper(law.lyapunov(X, P, gains, A)) <= c_target
            img = image(x0, x1, p0, p1, gains, h, m, con)
            if img is None or img[0] < x_lo or img[1] > x_hi or img[2] < p_lo or img[3] > p_hi:
                escapes[j, i] = escapes[mj, mi] = True
                continue
            i0, i1 = _index_range(xe, img[0], img[1])
            j0, j1 = _index_range(pe, img[2], img[3])
            rect[j, i] = (i0, i1, j0, j1)
            rect[mj, mi] = (nx - 1 - i1, nx - 1 - i0, npp - 1 - j1, npp - 1 - j0)
    return valid, rect, escapes, target


# ----------------------------------------------------------------------------------------------
# Using the set: envelope, samples, the claim
# ----------------------------------------------------------------------------------------------


def invariant_envelope(inv: InvariantSet, phi0: float = 0.0) -> float:
    """Largest ``x0`` (m) such that the box ``|x_tilde| <= x0, |phi| <= phi0`` lies in the certified cells.

    What a design's initial-error envelope (campaign starts, the report's "certified") can use
    instead of the V level set when the claim ``certified_invariant_set`` holds.

    Parameters
    ----------
    inv : InvariantSet
    phi0 : float, rad
        Half-height of the envelope in heading.

    Returns
    -------
    float, m
        ``0.0`` if not even ``(0, +-phi0)`` is covered.

    Raises
    ------
    ValueError
        If ``phi0`` is negative or not finite.
    """
    if not (isinstance(phi0, (int, float)) and math.isfinite(phi0) and phi0 >= 0):
        raise ValueError(f"invariant_envelope.phi0: expected a non-negative number in rad, got {phi0!r}")
    pe, xe, cert = inv.phi_edges, inv.x_edges, inv.certified
    rows = (pe[1:] >= -phi0) & (pe[:-1] <= phi0)
    if phi0 > pe[-1] or not rows.any():
        return 0.0
    cols_ok = np.all(cert[rows], axis=0)
    mid = len(xe) // 2  # x_edges[mid] == 0
    best = 0.0
    for i in range(mid, len(xe) - 1):
        if not (cols_ok[i] and cols_ok[len(xe) - 2 - i]):
            break
        best = float(xe[i + 1])
    return best


def _lands(inv: InvariantSet, img: tuple[float, float, float, float] | None) -> bool:
    """Whether the box ``img`` lies in the certified cells of ``inv`` (and inside the paved box)."""
    if img is None or img[0] < inv.x_edges[0] or img[1] > inv.x_edges[-1] or img[2] < inv.phi_edges[0] \
            or img[3] > inv.phi_edges[-1]:
        return False
    i0, i1 = _index_range(inv.x_edges, img[0], img[1])
    j0, j1 = _index_range(inv.phi_edges, img[2], img[3])
    return bool(inv.certified[j0:j1 + 1, i0:i1 + 1].all())


def envelope_in_sampled_set(gains: Any, limits: Limits, envelope: tuple[float, float], *, cells: Sequence[int] = (64, 48),
                            pieces: int = 16, seed: int = 0) -> dict[str, Any]:
    """Whether every sampled-loop trajectory from the envelope ``|x_tilde| <= x0, |phi| <= phi0`` keeps the
    constraints for all time and converges, by the paved invariant set of the sampled loop.

    The part of the envelope inside the certified cells is certified by them (:func:`invariant_envelope`). An
    envelope that reaches the wall clearance at ``phi0 = 0`` (the tasks' default: ``x0`` = the clearance) ends a
    cell short of it, where the flow is tangent to the wall and no cell can be proved; the segment
    ``x_c <= x_tilde <= x0, phi = 0`` left over is proved piece by piece:

    1. the first held period from ``(x, 0)``, ``x > 0``: ``omega = -k_x(x) x u < 0`` (eq. 7 at ``phi = 0``, with
       ``u > 0``: both enclosed in arb), so ``phi(t) = omega t`` lies in ``[omega dt, 0]`` and ``x(t) = x + t u
       sin(omega t/2) sinc(omega t/2) <= x`` (``|omega dt/2| < pi``), and ``x(t) >= x - u dt``: the arc lies in the
       box ``[x - u dt, x] x [omega dt, 0]``, which must keep the constraints (wall clearance with the footprint's
       reach at those headings, sonar validity, ``u > 0``);
    2. the state after that period is enclosed in arb (the exact zero-order-hold map, ``law.sampled_step``) and
       mapped on with the paving's own enclosure (:func:`_sampled_chain`, every held arc checked) until an image lies
       in certified cells, within 3 maps of 20 periods.

    The mirror ``x_tilde < 0`` follows from the loop's odd symmetry. Returns ``{"holds", "x_certified_by_cells",
    "pieces", "failed_piece", "seconds"}``.
    """
    key = (tuple(float(getattr(gains, k)) for k in ("k1", "k2", "a1", "a2", "k", "u_d")), repr(limits),
           (float(envelope[0]), float(envelope[1])), tuple(cells), int(pieces), int(seed))
    if key not in _ENVELOPE_CACHE:  # the tuner's re-check and the design's verification ask for the same gains
        if len(_ENVELOPE_CACHE) >= 64:
            _ENVELOPE_CACHE.pop(next(iter(_ENVELOPE_CACHE)))
        _ENVELOPE_CACHE[key] = _envelope_in_sampled_set(gains, limits, (key[2][0], key[2][1]), cells, pieces, seed)
    return dict(_ENVELOPE_CACHE[key])


_ENVELOPE_CACHE: dict[Any, dict[str, Any]] = {}


def _envelope_in_sampled_set(gains: Any, limits: Limits, envelope: tuple[float, float], cells: Sequence[int],
                             pieces: int, seed: int) -> dict[str, Any]:
    """:func:`envelope_in_sampled_set`, uncached."""
    from .sampled import check_sampled_data_decrease

    t0 = time.perf_counter()
    x0, phi0 = float(envelope[0]), float(envelope[1])
    sc = check_sampled_data_decrease(gains, limits, seed=seed)
    level = sc.evidence.get("invariant_start_level")
    out: dict[str, Any] = {"holds": False, "x_certified_by_cells": 0.0, "pieces": 0, "failed_piece": None}
    if not (sc.holds and level is not None and level > 0 and limits.dt > 0):
        out["note"] = "sampled_data_decrease does not hold: no sampled invariant set"
        return {**out, "seconds": time.perf_counter() - t0}
    fp = limits.footprint
    half = wall_distance(limits) if fp is not None else None
    inv = certified_invariant_set(gains, limits, loop="sampled", cells=cells, target_level=float(level), footprint=fp,
                                  half_width=half)
    con = _constraints(gains, limits, fp, half)
    xc = invariant_envelope(inv, phi0)
    out["x_certified_by_cells"] = xc
    if x0 <= xc:
        return {**out, "holds": True, "seconds": time.perf_counter() - t0}
    if phi0 > 0 or xc <= 0:
        out["note"] = (f"no certified cell covers x_tilde = 0, |phi| <= {phi0:.4g} rad" if xc <= 0 else
                       f"the certified cells reach x_tilde = {xc:.4g} m at |phi| <= {phi0:.4g} rad, short of {x0:.4g} m")
        return {**out, "seconds": time.perf_counter() - t0}
    A = ARB.get()
    edges = np.linspace(xc, x0, pieces + 1)
    for a, b in itertools.pairwise(edges):
        X, P = ball(float(a), float(b)), ball(0.0, 0.0)
        u, w = law.law(X, P, gains, A)
        # the first held arc lies in x in [a - u dt, b], phi in [omega dt, 0]: that box must keep the constraints
        # (with a polygon footprint the reach grows with |phi|, so x(t) <= x alone is not enough)
        first_ok = (lower(u) > 0 and upper(w) < 0 and lower(w) * limits.dt >= -math.pi
                    and _inside(float(a) - upper(u) * limits.dt, float(b), lower(w) * limits.dt, 0.0, gains, con))
        x1, p1 = law.sampled_step(X, P, gains, limits.dt, A)
        img = (lower(x1), upper(x1), lower(p1), upper(p1))
        ok = first_ok and _inside(*img, gains, con) and (
            _lands(inv, img) or any(_lands(inv, im) for im in _sampled_chain(*img, gains, limits.dt, 20, 3, con)))
        out["pieces"] += 1
        if not ok:
            out["failed_piece"] = (float(a), float(b))
            return {**out, "seconds": time.perf_counter() - t0}
    return {**out, "holds": True, "seconds": time.perf_counter() - t0}


def sample_invariant_set(inv: InvariantSet, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` states drawn uniformly (by area) from the certified cells.

    Parameters
    ----------
    inv : InvariantSet
    n : int
    rng : numpy.random.Generator

    Returns
    -------
    ndarray, shape (n, 2)
        ``(x_tilde m, phi rad)``.

    Raises
    ------
    ValueError
        If the set is empty or ``n`` is not a positive integer.
    TypeError
        If ``rng`` is not a ``numpy.random.Generator``.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"sample_invariant_set.rng: expected a numpy.random.Generator, got {type(rng).__name__}")
    if not (isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 1):
        raise ValueError(f"sample_invariant_set.n: expected a positive integer, got {n!r}")
    b = inv.boxes(CERTIFIED)
    if len(b) == 0:
        raise ValueError("sample_invariant_set: the set has no certified cell")
    w = (b[:, 1] - b[:, 0]) * (b[:, 3] - b[:, 2])
    k = rng.choice(len(b), size=n, p=w / w.sum())
    u = rng.random((n, 2))
    return np.stack([b[k, 0] + u[:, 0] * (b[k, 1] - b[k, 0]), b[k, 2] + u[:, 1] * (b[k, 3] - b[k, 2])], axis=1)


def _cross_check(inv: InvariantSet, gains: Any, limits: Limits, rng: np.random.Generator, n: int = 4000) -> dict[str, Any]:
    """Numerical images of random states of certified cells must land in the invariant cells (evidence only).

    Sampled loop: ``F^m`` exactly (numpy), with 4 intermediate points of every held arc checked
    against the constraints. Continuous loop: RK4 with 0.02 s steps over the map period.
    """
    if inv.counts()["certified"] == 0:  # nothing to cross-check; the claim fails on the empty set, it does not raise
        return {"states": 0, "landed_in_set": 0, "constraints_kept": True, "consistent": True}
    s0 = sample_invariant_set(inv, n, rng)
    x, p = s0[:, 0], s0[:, 1]
    keep = inv.status >= UNPROVED
    held = InvariantSet(**{**inv.__dict__, "status": np.where(keep, CERTIFIED, OUTSIDE).astype(np.int8)})
    clear_ok = True
    hw = inv.meta["half_width"]
    if inv.loop == "sampled":
        for _ in range(inv.steps_per_map):
            for f in (0.25, 0.5, 0.75, 1.0):
                xa, pa = law.sampled_step(x, p, gains, f * inv.step, NUMPY)
                clear_ok &= bool(np.all(np.abs(pa) <= inv.meta["phi_max"]) and np.all(np.abs(xa) <= hw))
            x, p = law.sampled_step(x, p, gains, inv.step, NUMPY)
    else:
        hs = 0.02
        for _ in range(round(inv.steps_per_map * inv.step / hs)):
            k1 = law.closed_loop_rhs(x, p, gains, NUMPY)
            k2 = law.closed_loop_rhs(x + hs / 2 * k1[0], p + hs / 2 * k1[1], gains, NUMPY)
            k3 = law.closed_loop_rhs(x + hs / 2 * k2[0], p + hs / 2 * k2[1], gains, NUMPY)
            k4 = law.closed_loop_rhs(x + hs * k3[0], p + hs * k3[1], gains, NUMPY)
            x = x + hs / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            p = p + hs / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            clear_ok &= bool(np.all(np.abs(p) <= inv.meta["phi_max"]) and np.all(np.abs(x) <= hw))
    landed = held.contains(x, p)
    return {"states": n, "landed_in_set": int(landed.sum()), "constraints_kept": clear_ok,
            "consistent": bool(landed.all() and clear_ok)}


def check_certified_invariant_set(
    gains: Any,
    limits: Limits,
    *,
    cells: Sequence[int] = (64, 48),
    footprint: Any = None,
    half_width: float | None = None,
    sampled_claim: Claim | None = None,
    seed: int = 0,
) -> Claim:
    """Claim ``certified_invariant_set``: paved invariant sets of the continuous and the sampled loop.

    Parameters
    ----------
    gains : GainSet
    limits : Limits
    cells : (int, int)
        Paving ``(n_x, n_phi)`` of both loops.
    footprint, half_width
        Polygon footprint and corridor half-width (see :func:`certified_invariant_set`).
    sampled_claim : Claim, optional
        The claim ``sampled_data_decrease`` already checked for these gains (computed if omitted);
        its ``invariant_start_level`` is the sampled loop's target level.
    seed : int
        Seed of the numerical cross-check.

    Returns
    -------
    Claim
        ``holds`` when both sets have certified cells, the sampled set (``limits.dt > 0``) is
        certified from a holding ``sampled_data_decrease``, and the numerical cross-check agrees.
        ``evidence[loop]`` holds every cell with its proof status.
    """
    from .sampled import check_sampled_data_decrease

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    reg = certify_region(gains, limits)
    kw = {"cells": cells, "footprint": footprint, "half_width": half_width}
    sets = {"continuous": certified_invariant_set(gains, limits, loop="continuous", step=0.2, steps_per_map=10, **kw)}
    sampled_ok, sampled_note = True, "dt = 0: continuous-time controller, no sampled loop."
    if limits.dt > 0:
        sc = sampled_claim if sampled_claim is not None else check_sampled_data_decrease(gains, limits, seed=seed)
        level = sc.evidence.get("invariant_start_level")
        if sc.holds and level is not None and level > 0:
            sets["sampled"] = certified_invariant_set(gains, limits, loop="sampled", target_level=float(level), **kw)
            sampled_note = ""
        else:
            sampled_ok = False
            sampled_note = "sampled_data_decrease does not hold: no target level, the sampled set is not certified."
    checks = {k: _cross_check(v, gains, limits, rng) for k, v in sets.items()}
    cont = sets["continuous"]
    # the level set's cells (those inside {V <= c}) must be certified: the new set extends the old
    xs, ps = np.meshgrid((cont.x_edges[:-1] + cont.x_edges[1:]) / 2, (cont.phi_edges[:-1] + cont.phi_edges[1:]) / 2)
    in_level = reg.contains(xs, ps, gains)
    extends = float(np.mean(cont.certified[in_level])) if in_level.any() else 1.0
    nonempty = all(v.counts()["certified"] > 0 for v in sets.values())
    consistent = all(c["consistent"] for c in checks.values())
    holds = bool(nonempty and consistent and sampled_ok)
    return Claim(
        id="certified_invariant_set",
        statement="a paved set inside wall clearance, sonar validity and u > 0 that the continuous loop and, separately, "
        "the sampled loop never leave, from which every trajectory converges",
        holds=holds,
        margin=min(v.share_of_constraints for v in sets.values()),
        method="interval-rigorous + sampled",
        detail=_detail(sets, reg, checks, extends, sampled_note),
        assumptions=("true state; continuous loop: eq. (4); sampled loop: zero-order hold at the control period, "
                     "no delay or noise", "no turn-rate saturation (see omega_bound for |omega| on the certified level set)",
                     "convergence: continuous by LaSalle inside u > 0 (V' = -k_phi phi^2, lyapunov_decrease); sampled by "
                     "finite-step reach of {V <= c - (m-1) rho} (sampled_data_decrease)"),
        evidence={**{k: {**v.to_dict(), "seconds": v.meta["seconds"], "cross_check": checks[k]} for k, v in sets.items()},
                  "level_set_c": reg.c, "level_set_share_certified": extends},
        counterexample=None,
        seconds=time.perf_counter() - t0,
    )


def _detail(sets: dict[str, InvariantSet], reg: Any, checks: dict[str, Any], extends: float, note: str) -> str:
    parts = []
    for k, v in sets.items():
        c = v.counts()
        parts.append(
            f"{k} loop (map of {v.steps_per_map} x {v.step:g} s, {v.meta['cells'][0]} x {v.meta['cells'][1]} cells, "
            f"{v.iterations} removal sweeps): {c['certified']} cells certified, {c['escapes']} escape, {c['removed']} "
            f"removed, {c['unproved']} invariant without a convergence proof; certified area "
            f"{100 * v.share_of_constraints:.1f} % of the constraint set ({100 * v.share_of_box:.1f} % of the box); "
            + (f"convergence by LaSalle (u > 0, V' <= 0), and {int(np.sum(v.reach_steps >= 0))} of the cells also reach "
               f"{{V <= {v.target_level:.4g}}} by the image chain; " if k == "continuous" else
               f"every certified cell reaches {{V <= {v.target_level:.4g}}} in at most {int(v.reach_steps.max())} graph steps; ")
            + "numerical "
            f"cross-check {checks[k]['landed_in_set']}/{checks[k]['states']} images in the set"
            + ("." if checks[k]["consistent"] else " (INCONSISTENT)."))
    parts.append(f"{100 * extends:.1f} % of the continuous-loop cells whose centre lies in {{V <= c = {reg.c:.5g}}} are "
                 "certified (the rest touch the binding constraint, where the paving's staircase cuts the level set).")
    if note:
        parts.append(note)
    return " ".join(parts)
