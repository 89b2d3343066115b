"""Array namespaces: the same law code yields numpy arrays, sympy and CasADi expressions, arb intervals.

The control law is written once (see :mod:`corridornav.analysis.law`) against the small set of
elementary operations below. Each :class:`Backend` supplies them for one kind of number:

- ``NUMPY``  - float64 arrays of any (broadcast-compatible) shape, the simulator's batch;
- ``SYMPY``  - exact symbolic expressions, the proofs;
- ``CASADI`` - ``SX``/``MX`` expressions, the nonlinear tuner;
- ``ARB``    - ``flint.arb`` balls with outward rounding, the rigorous interval certificates.

``sinc(phi) = sin(phi)/phi`` is exact at ``phi = 0`` in every backend.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["ARB", "CASADI", "NUMPY", "SYMPY", "Backend", "backend_of"]


@dataclass(frozen=True)
class Backend:
    """The elementary operations of one number system.

    Attributes
    ----------
    name : str
        ``"numpy"``, ``"sympy"``, ``"casadi"`` or ``"arb"``.
    sin, cos, abs, log1p, sqrt, asin, sinc : callable
        Elementwise functions. ``sinc(x) = sin(x)/x`` with ``sinc(0) = 1``.
    maximum : callable
        ``maximum(a, b)`` elementwise (used for the clip ``u >= 0``).
    pi : object
        The constant pi in this number system.
    """

    name: str
    sin: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    abs: Callable[[Any], Any]
    log1p: Callable[[Any], Any]
    sqrt: Callable[[Any], Any]
    asin: Callable[[Any], Any]
    sinc: Callable[[Any], Any]
    maximum: Callable[[Any, Any], Any]
    pi: Any


def _np_sinc(x: Any) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    small = np.abs(x) < 1e-4
    safe = np.where(small, 1.0, x)
    # Taylor series to x^4 is exact to double precision for |x| < 1e-4.
    x2 = x * x
    return np.where(small, 1.0 - x2 / 6.0 + x2 * x2 / 120.0, np.sin(safe) / safe)


NUMPY = Backend(
    name="numpy",
    sin=np.sin,
    cos=np.cos,
    abs=np.abs,
    log1p=np.log1p,
    sqrt=np.sqrt,
    asin=np.arcsin,
    sinc=_np_sinc,
    maximum=np.maximum,
    pi=np.pi,
)


def _make_sympy() -> Backend:
    import sympy as sp

    return Backend(
        name="sympy",
        sin=sp.sin,
        cos=sp.cos,
        abs=sp.Abs,
        log1p=lambda x: sp.log(1 + x),
        sqrt=sp.sqrt,
        asin=sp.asin,
        sinc=sp.sinc,  # sympy's sinc is sin(x)/x with sinc(0) = 1
        maximum=sp.Max,
        pi=sp.pi,
    )


def _make_casadi() -> Backend:
    import casadi as ca

    def sinc(x: Any) -> Any:
        x2 = x * x
        # Branch-free at the evaluation point; both branches are smooth so derivatives are exact.
        return ca.if_else(
            ca.fabs(x) < 1e-4, 1 - x2 / 6 + x2 * x2 / 120, ca.sin(x) / (x + (ca.fabs(x) < 1e-4))
        )

    return Backend(
        name="casadi",
        sin=ca.sin,
        cos=ca.cos,
        abs=ca.fabs,
        log1p=lambda x: ca.log(1 + x),
        sqrt=ca.sqrt,
        asin=ca.asin,
        sinc=sinc,
        maximum=ca.fmax,
        pi=ca.pi,
    )


def _make_arb() -> Backend:
    import flint

    def lift(x: Any) -> Any:
        return x if isinstance(x, flint.arb) else flint.arb(x)

    def maximum(a: Any, b: Any) -> Any:
        return lift(a).max(lift(b))

    return Backend(
        name="arb",
        sin=lambda x: lift(x).sin(),
        cos=lambda x: lift(x).cos(),
        abs=lambda x: abs(lift(x)),
        log1p=lambda x: lift(x).log1p(),
        sqrt=lambda x: lift(x).sqrt(),
        asin=lambda x: lift(x).asin(),
        sinc=lambda x: lift(x).sinc(),
        maximum=maximum,
        pi=flint.arb.pi(),
    )


class _Lazy:
    """Build a backend on first use so importing the law does not import sympy/casadi/flint."""

    def __init__(self, factory: Callable[[], Backend]) -> None:
        self._factory = factory
        self._value: Backend | None = None

    def get(self) -> Backend:
        if self._value is None:
            self._value = self._factory()
        return self._value

    def __getattr__(self, item: str) -> Any:
        return getattr(self.get(), item)


SYMPY: Any = _Lazy(_make_sympy)
CASADI: Any = _Lazy(_make_casadi)
ARB: Any = _Lazy(_make_arb)


def backend_of(*values: Any) -> Backend:
    """Pick the backend from the type of the arguments (first non-plain-number wins).

    Examples
    --------
    >>> backend_of(0.1, 0.2).name
    'numpy'
    """
    for v in values:
        mod = type(v).__module__.split(".")[0]
        if mod == "sympy":
            return SYMPY.get()
        if mod == "casadi":
            return CASADI.get()
        if mod == "flint":
            return ARB.get()
    return NUMPY
