"""Decentralized information filter (eqs. 22-28) and its extended form (section 6), batched over N robots.

Notation (paper): information matrix ``Y = P^-1`` (eq. 22), information vector ``y = Y x`` (eq. 23);
prediction ``Y(k|k-1) = [Phi Y^-1(k-1|k-1) Phi^T + Q]^-1``, ``y(k|k-1) = L(k|k-1) y(k-1|k-1)``
with ``L = Y(k|k-1) Phi Y^-1(k-1|k-1)`` (eqs. 24, 26); estimation ``y = y(k|k-1) + i``,
``Y = Y(k|k-1) + I`` (eq. 25); local filters ``y_i = y(k|k-1) + i_i``, ``Y_i = Y(k|k-1) + I_i``
(eq. 27) and the global filter ``y = sum_i y_i - (n-1) y(k|k-1)``, same for ``Y`` (eq. 28).

How the paper's equations are read here (see ``docs/references.md`` and ``docs/controller.md``)
---------------------------------------------------------------------------------
1. Eq. (26) writes ``I = H^T H``. The information contributed by an observation
   ``z = H x + v``, ``v ~ N(0, R)``, is ``I = H^T R^-1 H`` (and ``i = H^T R^-1 z``); that is what is
   implemented (:func:`observation_information`). With ``H = I`` it is ``R^-1``.
2. Eq. (27) adds each local contribution to the *previous* estimate ``y(k-1)`` with ``Phi = I``
   and ``Q = 0`` (section 5). Then ``Y`` only grows, the covariance shrinks to zero and the filter
   stops listening to the sonar. The statistically consistent version used here propagates the
   previous estimate through the odometric model of eqs. (19)-(20) first: this *is* the paper's
   "updated odometry" block, in information form (eq. 24 with ``Phi`` the Jacobian of eq. 20 and
   ``Q`` the odometric error over the period, :func:`~corridornav.design.stack.odometry.odometry_noise`).
   The local filters of eq. (27) then start from that prediction, and the global filter of
   eq. (28) sums their contributions. With the odometry as the prediction, each *measurement*
   source is one local filter (the sonar here); the odometric local filter's contribution is the
   prediction itself.
3. Section 6 adds "an extended information filter". Because the odometric model of eq. (20) is
   nonlinear in ``phi``, the prediction above is the extended information filter of the paper's
   ref. [12]: ``x(k|k-1) = f(x(k-1))``, ``Y(k|k-1) = [F Y^-1 F^T + Q]^-1`` with ``F`` the Jacobian,
   and nonlinear observations enter through ``i = H^T R^-1 (z - h(x(k|k-1)) + H x(k|k-1))``.
   :func:`predict_information` and :func:`observation_information` take these optional
   linearisation arguments; with ``f`` linear they reduce exactly to eqs. (24)-(26).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "DecentralizedInformationFilter",
    "fuse_local_filters",
    "info_from_state",
    "inv2",
    "observation_information",
    "predict_information",
    "state_from_info",
]


def _kernels() -> Any:
    """The compiled kernels (imported on first use: numba loads only when a filter runs)."""
    from . import _kernels as k

    return k


def inv2(A: np.ndarray) -> np.ndarray:
    """Inverse of a batch of 2x2 matrices, shape (N, 2, 2) (closed form, no LAPACK call)."""
    a, b, c, d = A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1]
    det = a * d - b * c
    out = np.empty_like(A)
    out[:, 0, 0] = d / det
    out[:, 0, 1] = -b / det
    out[:, 1, 0] = -c / det
    out[:, 1, 1] = a / det
    return out


def _inv(A: np.ndarray) -> np.ndarray:
    return inv2(A) if A.shape[-1] == 2 else np.linalg.inv(A)


def _mv(A: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("nij,nj->ni", A, v)


def info_from_state(x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(y, Y) = (P^-1 x, P^-1)``, eqs. (22)-(23). Shapes (N, n) and (N, n, n)."""
    Y = _inv(np.asarray(P, dtype=float))
    return _mv(Y, np.asarray(x, dtype=float)), Y


def state_from_info(y: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(x, P) = (Y^-1 y, Y^-1)``. Shapes (N, n) and (N, n, n)."""
    y = np.asarray(y, dtype=float)
    Y = np.asarray(Y, dtype=float)
    if y.ndim == 2 and y.shape[1] == 2 and Y.shape == (y.shape[0], 2, 2):
        return _kernels().state_from_info2(y, Y)
    return _state_from_info_reference(y, Y)


def _state_from_info_reference(y: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The numpy form of :func:`state_from_info`: the compiled kernel's oracle."""
    P = _inv(Y)
    return _mv(P, y), P


def observation_information(
    z: np.ndarray,
    R: np.ndarray,
    H: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    h_lin: np.ndarray | None = None,
    x_lin: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Information contribution of an observation, eq. (26) read as ``I = H^T R^-1 H``.

    Parameters
    ----------
    z : ndarray, shape (N, m)
        Observations.
    R : ndarray, shape (N, m, m)
        Their covariances.
    H : ndarray, shape (m, n) or (N, m, n), optional
        Observation matrix (identity if omitted, ``m = n``).
    mask : ndarray, shape (N, m), bool, optional
        Which components were observed; the others contribute nothing (their rows and columns
        of ``R^-1`` are dropped, which is the information of the observed sub-vector).
    h_lin, x_lin : ndarray, shape (N, m) and (N, n), optional
        Extended form: ``h(x_lin)`` and the linearisation point; then
        ``i = H^T R^-1 (z - h(x_lin) + H x_lin)``.

    Returns
    -------
    i : ndarray, shape (N, n)
    I : ndarray, shape (N, n, n)
    """
    if h_lin is not None and x_lin is None:
        raise ValueError("observation_information.x_lin: expected the linearisation point (N, n) with h_lin, got None")
    z = np.asarray(z, dtype=float)
    R = np.asarray(R, dtype=float)
    N, m = z.shape
    if H is None and h_lin is None and m == 2 and R.shape == (N, 2, 2):
        # the estimator's case (each robot's own 2x2 R, H = I): the compiled closed form
        full = np.ones((N, 2), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        return _kernels().observation_information2(np.ascontiguousarray(z), np.ascontiguousarray(R), full)
    return _observation_information_reference(z, R, H, mask, h_lin, x_lin)


def _observation_information_reference(
    z: np.ndarray,
    R: np.ndarray,
    H: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    h_lin: np.ndarray | None = None,
    x_lin: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The numpy form of :func:`observation_information` (any ``m``, ``H``): the compiled kernel's oracle."""
    z = np.asarray(z, dtype=float)
    R = np.asarray(R, dtype=float)
    N, m = z.shape
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        keep = mask[:, :, None] & mask[:, None, :]
        eye = np.broadcast_to(np.eye(m, dtype=bool), R.shape)
        Rm = np.where(keep, R, np.where(eye, 1.0, 0.0))
        Ri = np.where(keep, _inv(Rm), 0.0)
        z = np.where(mask, z, 0.0)
    else:
        Ri = _inv(R)
    if H is None:
        zz = z if h_lin is None else z - h_lin + x_lin
        return _mv(Ri, zz), Ri
    H = np.broadcast_to(np.asarray(H, dtype=float), (N, *np.shape(H)[-2:]))
    if h_lin is not None and x_lin is not None:
        z = z - h_lin + _mv(H, x_lin)
        if mask is not None:
            z = np.where(mask, z, 0.0)
    HtRi = np.einsum("nji,njk->nik", H, Ri)
    return _mv(HtRi, z), np.einsum("nij,njk->nik", HtRi, H)


def predict_information(
    y: np.ndarray, Y: np.ndarray, F: np.ndarray, Q: np.ndarray, x_pred: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Prediction of eq. (24): ``Y(k|k-1) = [F Y^-1 F^T + Q]^-1``, ``y(k|k-1) = L y`` (eq. 26's ``L``).

    With ``x_pred = f(x(k-1))`` given (extended form) ``y(k|k-1) = Y(k|k-1) x_pred``; for a linear
    ``f(x) = F x`` both forms agree.

    Shapes: ``y`` (N, n), ``Y``, ``F``, ``Q`` (N, n, n) (``F``, ``Q`` may be (n, n)).
    """
    N, n = y.shape
    F = np.asarray(F, dtype=float)
    Q = np.asarray(Q, dtype=float)
    if n == 2:  # closed-form 2x2 algebra, compiled
        F = F if F.shape == (N, 2, 2) else np.broadcast_to(F, (N, 2, 2))
        Q = Q if Q.shape == (N, 2, 2) else np.broadcast_to(Q, (N, 2, 2))
        yv = np.asarray(y, dtype=float)
        xp = yv if x_pred is None else np.asarray(x_pred, dtype=float).reshape(N, 2)  # not read without x_pred
        return _kernels().predict_information2(yv, np.asarray(Y, dtype=float), F, Q, xp, x_pred is not None)
    return _predict_information_reference(y, Y, F, Q, x_pred)


def _predict_information_reference(
    y: np.ndarray, Y: np.ndarray, F: np.ndarray, Q: np.ndarray, x_pred: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The numpy form of :func:`predict_information` (any ``n``): the compiled kernel's oracle."""
    N, n = y.shape
    F = np.broadcast_to(np.asarray(F, dtype=float), (N, n, n))
    Q = np.broadcast_to(np.asarray(Q, dtype=float), (N, n, n))
    Pprev = _inv(Y)
    P = np.einsum("nij,njk,nlk->nil", F, Pprev, F) + Q
    Yp = _inv(P)
    if x_pred is None:
        L = np.einsum("nij,njk,nkl->nil", Yp, F, Pprev)
        return _mv(L, y), Yp
    return _mv(Yp, np.asarray(x_pred, dtype=float)), Yp


def fuse_local_filters(
    y_pred: np.ndarray, Y_pred: np.ndarray, contributions: Sequence[tuple[np.ndarray, np.ndarray]]
) -> tuple[np.ndarray, np.ndarray]:
    """Local filters (eq. 27) and the global filter (eq. 28).

    Each local filter ``j`` forms ``y_j = y_pred + i_j``, ``Y_j = Y_pred + I_j``; the global filter
    returns ``sum_j y_j - (n-1) y_pred`` and ``sum_j Y_j - (n-1) Y_pred``.
    """
    n = len(contributions)
    if n == 0:
        return y_pred.copy(), Y_pred.copy()
    y_sum = sum(y_pred + i for i, _ in contributions)
    Y_sum = sum(Y_pred + info for _, info in contributions)
    return y_sum - (n - 1) * y_pred, Y_sum - (n - 1) * Y_pred


class DecentralizedInformationFilter:
    """Batched decentralized (extended) information filter.

    Parameters
    ----------
    dim : int
        State dimension (2 for ``(x_tilde, phi)``).

    Attributes
    ----------
    y : ndarray, shape (N, dim)
        Information vector (eq. 23).
    Y : ndarray, shape (N, dim, dim)
        Information matrix (eq. 22).
    y_pred, Y_pred : ndarray
        The last prediction (before the local filters).

    Examples
    --------
    >>> f = DecentralizedInformationFilter()
    >>> f.reset(1, np.zeros((1, 2)), np.eye(2)[None])
    >>> f.predict(np.eye(2), 0.1 * np.eye(2))
    >>> i, I = observation_information(np.array([[1.0, 0.0]]), np.eye(2)[None])
    >>> f.update([(i, I)])
    >>> f.x.round(4).tolist()
    [[0.5238, 0.0]]
    """

    def __init__(self, dim: int = 2) -> None:
        self.dim = int(dim)
        self._cache: tuple[np.ndarray, np.ndarray] | None = None
        self.y = np.zeros((0, self.dim))
        self.Y = np.zeros((0, self.dim, self.dim))
        self.y_pred = self.y
        self.Y_pred = self.Y

    # ``x`` and ``P`` are computed once per change of ``(y, Y)``: assigning either drops the cache (the estimator
    # replaces the arrays, never writes into them; callers get copies, so the cache cannot be changed from outside).
    @property
    def y(self) -> np.ndarray:
        """Information vector (eq. 23), shape (N, dim)."""
        return self._y

    @y.setter
    def y(self, value: np.ndarray) -> None:
        self._y = value
        self._cache = None

    @property
    def Y(self) -> np.ndarray:
        """Information matrix (eq. 22), shape (N, dim, dim)."""
        return self._Y

    @Y.setter
    def Y(self, value: np.ndarray) -> None:
        self._Y = value
        self._cache = None

    def reset(self, n: int, x0: np.ndarray, P0: np.ndarray) -> None:
        """Start ``n`` filters at ``x0`` (n, dim) with covariance ``P0`` (n, dim, dim)."""
        x0 = np.broadcast_to(np.asarray(x0, dtype=float), (n, self.dim))
        P0 = np.broadcast_to(np.asarray(P0, dtype=float), (n, self.dim, self.dim))
        self.y, self.Y = info_from_state(x0, P0)
        self.y_pred, self.Y_pred = self.y.copy(), self.Y.copy()

    @property
    def n(self) -> int:
        return int(self.y.shape[0])

    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        if self._cache is None:
            self._cache = state_from_info(self._y, self._Y)[::-1]
        return self._cache

    @property
    def P(self) -> np.ndarray:
        """Covariance ``Y^-1``, shape (N, dim, dim) (a copy)."""
        return self._state()[0].copy()

    @property
    def x(self) -> np.ndarray:
        """Estimate ``Y^-1 y``, shape (N, dim) (a copy)."""
        return self._state()[1].copy()

    def predict(self, F: np.ndarray, Q: np.ndarray, x_pred: np.ndarray | None = None) -> None:
        """Eq. (24) (extended form when ``x_pred = f(x)`` is given)."""
        self.y, self.Y = predict_information(self.y, self.Y, F, Q, x_pred)
        self.y_pred, self.Y_pred = self.y.copy(), self.Y.copy()

    def update(self, contributions: Sequence[tuple[np.ndarray, np.ndarray]]) -> None:
        """Eqs. (27)-(28) with the local contributions ``(i_j, I_j)`` of :func:`observation_information`."""
        self.y, self.Y = fuse_local_filters(self.y_pred, self.Y_pred, contributions)

    def nees(self, x_true: np.ndarray) -> np.ndarray:
        """Normalised estimation error squared ``e^T Y e`` with ``e = x_true - x``, shape (N,)."""
        e = np.asarray(x_true, dtype=float) - self._state()[1]
        return np.einsum("ni,nij,nj->n", e, self.Y, e)
