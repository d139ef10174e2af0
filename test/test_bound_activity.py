"""Weakly active bounds, on a problem whose optimum is known in closed form.

min sum (x_i - c_i)^2 over 0 <= x_i <= 10 has x_i = clip(c_i, 0, 10) and the lower-bound
multiplier max(-2 c_i, 0): with c_i < 0 the bound is strongly active, with c_i = 0 it is
weakly active (the unconstrained optimum touches it: gap and multiplier both vanish), with
0 < c_i < 10 it is inactive. IPOPT solves it, and the classification must say which is
which; IPOPT's iterations also show why the planning bench counts these bounds.
"""

from __future__ import annotations

from bench.bound_activity import weakly_active
import casadi as ca
import numpy as np
import pytest


def _solve(c: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    x = ca.SX.sym('x', c.size)
    solver = ca.nlpsol('toy', 'ipopt', {'x': x, 'f': ca.sumsqr(x - c)},
                       {'ipopt.print_level': 0, 'print_time': False, 'ipopt.sb': 'yes',
                        'ipopt.tol': 1e-10})
    out = solver(x0=np.full(c.size, 5.0), lbx=0.0, ubx=10.0)
    return (np.asarray(out['x']).ravel(), np.asarray(out['lam_x']).ravel(),
            int(solver.stats()['iter_count']))


def test_touching_bounds_are_weak_and_the_others_are_not():
    c = np.array([-1.0, -2.0, 0.0, 0.0, 3.0, 5.0, -0.5])
    x, lam, _ = _solve(c)
    # IPOPT found the closed-form optimum and multipliers; at the touching bounds only to
    # about sqrt(mu) (gap and multiplier both near 1e-5 when it stops).
    np.testing.assert_allclose(x, np.clip(c, 0.0, 10.0), atol=1e-4)
    np.testing.assert_allclose(-lam, np.maximum(-2.0 * c, 0.0), atol=1e-4)
    weak = weakly_active(x, lam, np.zeros(c.size), np.full(c.size, 10.0))
    assert weak.tolist() == [False, False, True, True, False, False, False]


def test_a_weak_bound_costs_an_interior_point_method_iterations():
    # The same sizes of problem, one with a touching bound: linear convergence on it.
    _, _, strict = _solve(np.array([-1.0, 3.0]))
    _, _, touching = _solve(np.array([0.0, 3.0]))
    assert touching > strict + 2


def test_fixed_unbounded_and_far_variables_are_never_counted():
    x = np.array([0.0, 1e-3, 2.0, 1e-3, 0.0])
    lam = np.array([-1.0, 0.0, 0.0, 0.0, -1.0])
    lower = np.array([0.0, 0.0, 0.0, 1e-3, -np.inf])
    upper = np.array([5.0, 5.0, 5.0, 1e-3, np.inf])
    # Index 1: near its bound, zero multiplier: weak. 3: fixed. 4: unbounded.
    assert weakly_active(x, lam, lower, upper).tolist() == [False, True, False, False,
                                                            False]
    # Nothing on a bound: no reference multiplier, nothing counted.
    assert not weakly_active(x[1:3], lam[1:3], lower[1:3], upper[1:3]).any()


def test_mismatched_shapes_are_refused():
    with pytest.raises(ValueError, match='same shape'):
        weakly_active(np.zeros(3), np.zeros(2), np.zeros(3), np.ones(3))
