"""Fuzzy covariances of the sonar and odometric data, Table 1 of the paper.

Two antecedents: the product ``d_left * d_right`` (m^2; large at open doors and corridor
branches) and ``|diff|`` (m, eq. 17; large for large heading errors, where the sonars lose the
walls). Each has equally spaced symmetric triangular membership functions over a range
``[lo, hi]``: two sets (S, L) for the product, four (VS, S, L, VL) for ``|diff|``; inputs outside
the range are clamped to it, so the outer sets are shoulders and the degrees sum to one.
The eight rules of Table 1 have singleton consequents for R1 (sonar) and R2 (odometry),
defuzzified by the fuzzy mean (centre average, ref. [1] of the paper):
``R = sum_r w_r c_r / sum_r w_r`` with ``w_r`` the rule's firing strength (``min`` of the two
degrees, or their product).

Table 1 (rows ``|diff|``, columns ``d_left * d_right``)::

              S                   L
    VS   R1 = VS, R2 = VL    R1 = L,  R2 = S
    S    R1 = VS, R2 = VL    R1 = VL, R2 = VS
    L    R1 = L,  R2 = S     R1 = VL, R2 = VS
    VL   R1 = VL, R2 = VS    R1 = VL, R2 = VS

The paper gives neither the ranges nor the singleton values. Defaults (documented in
:class:`FuzzyCovariance`) treat R1 and R2 as dimensionless *scale factors* on the model
covariances (the sonar's range noise, the odometry's process noise), so ``VS = 1`` means "as good as
the sensor model says" and the filter stays consistent where the sensors are trustworthy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["TABLE1", "FuzzyCovariance", "triangular_memberships"]

#: Table 1: ``(diff set, product set) -> (R1 set, R2 set)``.
TABLE1: dict[tuple[str, str], tuple[str, str]] = {
    ("VS", "S"): ("VS", "VL"), ("VS", "L"): ("L", "S"),
    ("S", "S"): ("VS", "VL"), ("S", "L"): ("VL", "VS"),
    ("L", "S"): ("L", "S"), ("L", "L"): ("VL", "VS"),
    ("VL", "S"): ("VL", "VS"), ("VL", "L"): ("VL", "VS"),
}
DIFF_SETS = ("VS", "S", "L", "VL")
PRODUCT_SETS = ("S", "L")
OUTPUT_SETS = ("VS", "S", "L", "VL")


def triangular_memberships(x: np.ndarray, lo: float, hi: float, n_sets: int) -> np.ndarray:
    """Degrees of ``n_sets`` equally spaced symmetric triangles on ``[lo, hi]``, shape (N, n_sets).

    Centres ``lo + j (hi - lo)/(n_sets - 1)``, half-width the spacing; ``x`` is clamped to
    ``[lo, hi]``, so each row sums to one.
    """
    x = np.clip(np.asarray(x, dtype=float), lo, hi)
    h = (hi - lo) / (n_sets - 1)
    centres = lo + h * np.arange(n_sets)
    return np.maximum(0.0, 1.0 - np.abs(x[:, None] - centres[None, :]) / h)


def _pair(v: Any, name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(t) for t in v)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"FuzzyCovariance.{name}: expected a pair (lo, hi), got {v!r}") from exc
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise ValueError(f"FuzzyCovariance.{name}: expected finite 0 <= lo < hi, got {v!r}")
    return lo, hi


def _singletons(v: object, name: str) -> dict[str, float]:
    if not isinstance(v, dict) or set(v) != set(OUTPUT_SETS):
        raise ValueError(f"FuzzyCovariance.{name}: expected a dict with keys {', '.join(OUTPUT_SETS)}, got {v!r}")
    out = {k: float(v[k]) for k in OUTPUT_SETS}
    if not all(math.isfinite(x) and x > 0 for x in out.values()):
        raise ValueError(f"FuzzyCovariance.{name}: expected positive finite values, got {v!r}")
    return out


@dataclass(frozen=True)
class FuzzyCovariance:
    """The fuzzy rule base of Table 1, vectorised over a batch.

    Parameters
    ----------
    product_range : (float, float), m^2
        Centres of the product's S and L sets. Default ``(0.49, 1.0)``: S up to the product
        ``(0.70 m)^2`` of a robot centred in the paper's 1.40 m corridor (every position in that
        corridor gives a smaller product), L from ``1.0 m^2``, e.g. one wall 1.4 m away (an open
        door or a branch on one side).
    diff_range : (float, float), m
        Range of ``|diff|`` spanning the sets VS..VL. Default ``(0, 0.066)``: ``d sin(17 deg)``
        for the Pioneer's pair spacing ``d = 0.226 m`` and the 17-degree limit of its sonars
        (section 5), so VL is "the walls are about to be lost". Use :meth:`for_ring` to derive it
        for another ring.
    r1, r2 : dict of float
        Singleton values of the consequents for the sonar (R1) and odometry (R2), as scale
        factors on the model covariances. Defaults ``r1 = {VS: 1, S: 4, L: 30, VL: 1000}``
        (sonar down-weighted up to a thousandfold, i.e. ignored, where the table distrusts it),
        ``r2 = {VS: 1, S: 2, L: 5, VL: 10}`` (odometric process noise inflated tenfold where the
        sonar is good, so the filter follows the walls).
    tnorm : {"min", "product"}
        Conjunction of the two antecedents.
    """

    product_range: tuple[float, float] = (0.49, 1.0)
    diff_range: tuple[float, float] = (0.0, 0.226 * math.sin(math.radians(17.0)))
    r1: dict[str, float] = field(hash=False, default_factory=lambda: {"VS": 1.0, "S": 4.0, "L": 30.0, "VL": 1000.0})
    r2: dict[str, float] = field(hash=False, default_factory=lambda: {"VS": 1.0, "S": 2.0, "L": 5.0, "VL": 10.0})
    tnorm: str = "min"
    _c1: np.ndarray = field(init=False, repr=False, compare=False, hash=False)  # consequent table of R1, (4, 2)
    _c2: np.ndarray = field(init=False, repr=False, compare=False, hash=False)  # consequent table of R2, (4, 2)

    def __post_init__(self) -> None:
        object.__setattr__(self, "product_range", _pair(self.product_range, "product_range"))
        object.__setattr__(self, "diff_range", _pair(self.diff_range, "diff_range"))
        object.__setattr__(self, "r1", _singletons(self.r1, "r1"))
        object.__setattr__(self, "r2", _singletons(self.r2, "r2"))
        if self.tnorm not in ("min", "product"):
            raise ValueError(f"FuzzyCovariance.tnorm: expected 'min' or 'product', got {self.tnorm!r}")
        # rule table as arrays: strengths (N, 4, 2) . consequent values (4, 2)
        c1 = np.array([[self.r1[TABLE1[(dset, pset)][0]] for pset in PRODUCT_SETS] for dset in DIFF_SETS])
        c2 = np.array([[self.r2[TABLE1[(dset, pset)][1]] for pset in PRODUCT_SETS] for dset in DIFF_SETS])
        object.__setattr__(self, "_c1", c1)
        object.__setattr__(self, "_c2", c2)

    @classmethod
    def for_ring(cls, spacing: float, validity_angle: float, **kw: object) -> FuzzyCovariance:
        """Defaults with ``diff_range = (0, spacing sin(validity_angle))`` for a ring's side pairs."""
        return cls(diff_range=(0.0, float(spacing) * math.sin(float(validity_angle))), **kw)  # type: ignore[arg-type]

    @property
    def consequents(self) -> tuple[np.ndarray, np.ndarray]:
        """Table 1's singletons ``(R1, R2)`` as arrays, each shape (4, 2) (rows ``|diff|`` sets, columns product sets)."""
        return self._c1.copy(), self._c2.copy()

    def strengths(self, product: np.ndarray, diff: np.ndarray) -> np.ndarray:
        """Firing strengths of the eight rules, shape (N, 4, 2) (rows ``|diff|`` sets, columns product sets)."""
        md = triangular_memberships(np.abs(np.asarray(diff, dtype=float)), *self.diff_range, 4)
        mp = triangular_memberships(np.asarray(product, dtype=float), *self.product_range, 2)
        if self.tnorm == "min":
            return np.minimum(md[:, :, None], mp[:, None, :])
        return md[:, :, None] * mp[:, None, :]

    def __call__(self, product: np.ndarray, diff: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Covariance factors ``(R1, R2)`` for a batch, each shape (N,).

        Parameters
        ----------
        product : ndarray, shape (N,), m^2
            ``d_left * d_right``.
        diff : ndarray, shape (N,), m
            Eq. (17); its absolute value is used (the rules are symmetric in the heading).

        Examples
        --------
        >>> fz = FuzzyCovariance()
        >>> r1, r2 = fz(np.array([0.45, 4.0]), np.array([0.0, 0.0]))
        >>> r1.tolist(), r2.tolist()
        ([1.0, 30.0], [10.0, 2.0])
        """
        p = np.asarray(product, dtype=float)
        d = np.asarray(diff, dtype=float)
        if p.ndim != 1 or d.shape != p.shape:
            return self.reference(p, d)
        from ._kernels import fuzzy_factors

        return fuzzy_factors(np.ascontiguousarray(p), np.ascontiguousarray(d), *self.product_range, *self.diff_range,
                             self._c1, self._c2, self.tnorm == "min")

    def reference(self, product: np.ndarray, diff: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The numpy form of :meth:`__call__` (the compiled kernel's oracle; any broadcastable shapes)."""
        p = np.nan_to_num(np.asarray(product, dtype=float), nan=np.inf)
        d = np.nan_to_num(np.asarray(diff, dtype=float), nan=np.inf)
        w = self.strengths(p, d)
        total = w.sum(axis=(1, 2))  # > 0: the degrees of each input sum to one
        r1 = (w * self._c1).sum(axis=(1, 2)) / total
        r2 = (w * self._c2).sum(axis=(1, 2)) / total
        return r1, r2
