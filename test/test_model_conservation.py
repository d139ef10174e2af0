"""Conservation laws of the model, integrated with SciPy's DOP853 (independent of ours).

- Lengths held by the exact u0 (applied continuously): the lengths stay fixed and the
  Jacobi-type integral H = sum mu_j (|r_j'|^2 / 2 - 3 x_j^2 / 2) is conserved.
- Lengths changing under arbitrary tensions: H changes by exactly the work done on the
  tethers, dH/dtau = -sum_k u_k Lambda_k' (integrated alongside as a quadrature).

Tolerance 1e-9: DOP853 at rtol 1e-12 over one orbit loses ~1e-11; anything physical
(a wrong sign or factor in the model) shows up at order one.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from tether_formation.control.control_law import TensionLaw
from tether_formation.dynamics.state import state_from_boundary


def _jacobi(model, x):
    return float(model.jacobi(x))


def test_u0_zeroes_every_length_acceleration(model):
    from conftest import random_states
    law = TensionLaw(model)
    for x in random_states(100, seed=21):
        u0 = law.equilibrium(x)
        ddlam = np.asarray(model.length_accelerations(x, u0)).ravel()
        np.testing.assert_allclose(ddlam, 0.0, atol=1e-11)
    open_law = TensionLaw(model, closed=False)
    for x in random_states(20, seed=22):
        u0 = open_law.equilibrium(x)
        assert u0[2] == 0.0
        ddlam = np.asarray(model.length_accelerations(x, u0)).ravel()
        np.testing.assert_allclose(ddlam[0:2], 0.0, atol=1e-11)


def test_jacobi_integral_conserved_with_lengths_held(model):
    law = TensionLaw(model)
    x0 = state_from_boundary([-100.0, 2.5, 2.5, 1.0, 0.8, 0.0, 0.0], 0.4)

    def rhs(_, x):
        return model.xdot(x, law.equilibrium(x))

    sol = solve_ivp(rhs, (0.0, 2.0 * math.pi), x0, method='DOP853', rtol=1e-12, atol=1e-12,
                    dense_output=False, t_eval=np.linspace(0.0, 2.0 * math.pi, 50))
    assert sol.success
    h0 = _jacobi(model, x0)
    lam0, _ = model.length_state(x0)
    for x in sol.y.T:
        assert abs(_jacobi(model, x) - h0) < 1e-9 * max(1.0, abs(h0))
        lam, dlam = model.length_state(x)
        np.testing.assert_allclose(lam, lam0, atol=1e-9)
        np.testing.assert_allclose(dlam, 0.0, atol=1e-9)
    # The state did move: the formation turned several times.
    assert abs(sol.y[0, -1] - x0[0]) > 5.0


def test_energy_changes_by_the_work_of_reeling(model):
    x0 = state_from_boundary([-120.0, 2.0, 2.0, 0.5, 0.6, 0.1, -0.05], 1.0)

    def tensions(t):
        return np.array([0.8 + 0.5 * math.sin(3.0 * t), 0.4 + 0.3 * math.cos(2.0 * t),
                         0.6 + 0.2 * math.sin(5.0 * t + 1.0)])

    def rhs(t, y):
        x = y[:8]
        u = tensions(t)
        _, dlam = model.length_state(x)
        return np.concatenate([model.xdot(x, u), [-float(u @ dlam)]])

    sol = solve_ivp(rhs, (0.0, 1.5), np.concatenate([x0, [0.0]]), method='DOP853',
                    rtol=1e-12, atol=1e-12, t_eval=np.linspace(0.0, 1.5, 30))
    assert sol.success
    h0 = _jacobi(model, x0)
    lam_end, _ = model.length_state(sol.y[:8, -1])
    lam_start, _ = model.length_state(x0)
    assert np.max(np.abs(lam_end - lam_start)) > 0.01, 'the lengths must actually change'
    for y in sol.y.T:
        work = y[8]
        assert abs(_jacobi(model, y[:8]) - h0 - work) < 1e-9
    assert abs(sol.y[8, -1]) > 1e-3, 'the work done must be significant'
