import control
import numpy as np
from corridornav.analysis import closed_loop_nlsys, closed_loop_rhs
from corridornav.analysis.backend import NUMPY
from scipy.integrate import solve_ivp


def test_nlsys_matches_own_integration(paper):
    sys = closed_loop_nlsys(paper)
    assert isinstance(sys, control.NonlinearIOSystem)
    t = np.linspace(0, 67, 671)
    r = control.input_output_response(sys, t, 0.0, X0=[0.45, 0.1], solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12})
    sol = solve_ivp(lambda _t, z: list(closed_loop_rhs(z[0], z[1], paper, NUMPY)), (0, 67), [0.45, 0.1],
                    t_eval=t, rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(r.states - sol.y)) < 1e-7
    assert r.outputs.shape == (4, t.size)
    assert abs(r.states[0, -1]) < 0.05


def test_nlsys_input_is_additive_turn_rate(paper):
    sys = closed_loop_nlsys(paper)
    dx = sys._rhs(0.0, np.array([0.0, 0.0]), np.array([0.1]))
    assert np.allclose(dx, [0.0, 0.1])
