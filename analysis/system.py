"""The closed loop as a python-control system."""

from __future__ import annotations

from typing import Any

import control
import numpy as np

from . import law
from .backend import NUMPY

__all__ = ["closed_loop_nlsys"]


def closed_loop_nlsys(gains: Any, name: str = "corridor_loop") -> control.NonlinearIOSystem:
    """The closed loop of eq. (4) as a :class:`control.NonlinearIOSystem`.

    States ``x_tilde, phi``; input ``omega_p`` (an additive turn rate, e.g. the avoidance term of
    eq. 11; zero for the plain law); outputs ``x_tilde, phi, u, omega``.

    Examples
    --------
    >>> import numpy as np, control
    >>> from corridornav.analysis import closed_loop_nlsys, load_gains
    >>> sys = closed_loop_nlsys(load_gains("paper"))
    >>> r = control.input_output_response(sys, np.linspace(0, 60, 601), 0.0, X0=[0.45, 0.0])
    >>> bool(abs(r.states[0, -1]) < 0.05)
    True
    """

    def updfcn(_t: float, z: np.ndarray, w: np.ndarray, _params: Any) -> np.ndarray:
        wp = float(np.asarray(w).reshape(-1)[0]) if np.size(w) else 0.0
        xd, pd = law.closed_loop_rhs(z[0], z[1], gains, NUMPY, omega_p=wp)
        return np.array([xd, pd], dtype=float)

    def outfcn(_t: float, z: np.ndarray, w: np.ndarray, _params: Any) -> np.ndarray:
        u, om = law.law(z[0], z[1], gains, NUMPY)
        wp = float(np.asarray(w).reshape(-1)[0]) if np.size(w) else 0.0
        return np.array([z[0], z[1], u, om + wp], dtype=float)

    return control.nlsys(updfcn, outfcn, states=["x_tilde", "phi"], inputs=["omega_p"],
                         outputs=["x_tilde", "phi", "u", "omega"], name=name)
