"""The Hill-frame model against an independent Lagrangian derivation in (theta, Lambda).

The reference is built here from scratch: positions of the masses from the generalised
coordinates (doc/model.md), the Lagrangian of Hill's problem
``sum mu_j [|r_j'|^2 / 2 + (x_j y_j' - y_j x_j') + 3 x_j^2 / 2]``, generalised tether
forces ``Q = -sum_k u_k dLambda_k/dq`` with Lambda_3 from the law of cosines, and the
Euler-Lagrange equations solved for q''. Nothing of it is shared with the model, which is
derived from Newton's law in Cartesian coordinates. Both are exact, so they must agree to
rounding error (tolerance 1e-9 relative to the size of the accelerations).
"""

from __future__ import annotations

import casadi as ca
from conftest import random_states
import numpy as np
import pytest

from tether_formation.dynamics.model import mass_fractions


def lagrangian_accelerations(masses):
    """Build the CasADi function (q, dq, u) -> ddq from the Euler-Lagrange equations."""
    mu1, mu2, mu3 = mass_fractions(masses)
    q = ca.SX.sym('q', 4)
    dq = ca.SX.sym('dq', 4)
    u = ca.SX.sym('u', 3)
    th1, th2, l1, l2 = q[0], q[1], q[2], q[3]
    a1 = ca.vertcat(l1 * ca.cos(th1), l1 * ca.sin(th1))
    a2 = ca.vertcat(l2 * ca.cos(th2), l2 * ca.sin(th2))
    r = [-(mu2 + mu3) * a1 - mu3 * a2, mu1 * a1 - mu3 * a2, mu1 * a1 + (mu1 + mu2) * a2]
    v = [ca.jtimes(rj, q, dq) for rj in r]
    mus = (mu1, mu2, mu3)
    lag = 0
    for j in range(3):
        x, y = r[j][0], r[j][1]
        vx, vy = v[j][0], v[j][1]
        lag += mus[j] * (0.5 * (vx ** 2 + vy ** 2) + (x * vy - y * vx) + 1.5 * x ** 2)
    lam3 = ca.sqrt(l1 ** 2 + l2 ** 2 + 2 * l1 * l2 * ca.cos(th1 - th2))
    lengths = ca.vertcat(l1, l2, lam3)
    gen_force = -ca.mtimes(ca.jacobian(lengths, q).T, u)
    dl_ddq = ca.gradient(lag, dq)
    mass = ca.jacobian(dl_ddq, dq)
    rhs = ca.gradient(lag, q) + gen_force - ca.mtimes(ca.jacobian(dl_ddq, q), dq)
    ddq = ca.solve(mass, rhs)
    kinetic = sum(0.5 * mus[j] * ca.dot(v[j], v[j]) for j in range(3))
    return (ca.Function('el', [q, dq, u], [ddq]),
            ca.Function('mass', [q, dq], [ca.hessian(kinetic, dq)[0]]),
            ca.Function('lam3', [q, dq, u], [lam3, ca.jtimes(lam3, q, dq)]))


def test_matches_lagrangian_form(model, masses):
    el, _, _ = lagrangian_accelerations(masses)
    rng = np.random.default_rng(7)
    worst = 0.0
    for x in random_states(200, seed=3):
        u = rng.uniform(0.0, 3.0, 3)
        reference = np.asarray(el(x[0:4], x[4:8], u)).ravel()
        hill = model.xdot(x, u)[4:8]
        np.testing.assert_allclose(model.xdot(x, u)[0:4], x[4:8], rtol=0, atol=0)
        worst = max(worst, np.max(np.abs(hill - reference)) / (1.0 + np.max(np.abs(reference))))
    assert worst < 1e-9, f'largest relative disagreement {worst:.2e}'


def test_corrected_leading_factors(masses):
    """Diagonal mass-matrix terms of the length equations.

    The paper prints the Lambda_2 one with a misprint (doc/model.md).
    """
    mu1, mu2, mu3 = mass_fractions(masses)
    _, mass, _ = lagrangian_accelerations(masses)
    m = np.asarray(mass(random_states(1, seed=5)[0][0:4], np.zeros(4)))
    assert m[2, 2] == pytest.approx(mu1 * (mu2 + mu3), rel=1e-12)
    assert m[3, 3] == pytest.approx(mu3 * (mu1 + mu2), rel=1e-12)
    if not np.allclose([mu1, mu3], mu1):
        assert m[3, 3] != pytest.approx(mu1 * (mu2 + mu3), rel=1e-6)


def test_third_length_acceleration_from_law_of_cosines(model, masses):
    """Lambda_3'' of the model against differentiating the law of cosines twice."""
    q = ca.SX.sym('q', 4)
    dq = ca.SX.sym('dq', 4)
    ddq = ca.SX.sym('ddq', 4)
    lam3 = ca.sqrt(q[2] ** 2 + q[3] ** 2 + 2 * q[2] * q[3] * ca.cos(q[0] - q[1]))
    d1 = ca.jtimes(lam3, q, dq)
    d2 = ca.jtimes(d1, q, dq) + ca.jtimes(lam3, q, ddq)
    second = ca.Function('d2', [q, dq, ddq], [lam3, d1, d2])
    rng = np.random.default_rng(11)
    for x in random_states(100, seed=9):
        u = rng.uniform(0.0, 2.0, 3)
        acc = model.xdot(x, u)[4:8]
        ref_l, ref_d, ref_dd = (float(v) for v in second(x[0:4], x[4:8], acc))
        lam, dlam = model.length_state(x)
        ddlam = np.asarray(model.length_accelerations(x, u)).ravel()
        assert lam[2] == pytest.approx(ref_l, rel=1e-12)
        assert dlam[2] == pytest.approx(ref_d, rel=1e-10, abs=1e-12)
        assert ddlam[2] == pytest.approx(ref_dd, rel=1e-9, abs=1e-10)
        np.testing.assert_allclose(ddlam[0:2], acc[2:4], rtol=1e-12, atol=1e-12)


def test_centre_of_mass_stays_at_origin(model):
    for x in random_states(50, seed=13):
        r, v = (np.asarray(a) for a in model.positions(x))
        np.testing.assert_allclose(model.mu @ r, 0.0, atol=1e-14)
        np.testing.assert_allclose(model.mu @ v, 0.0, atol=1e-13)
        # The generalised coordinates are the relative positions of doc/model.md.
        np.testing.assert_allclose(r[1] - r[0], x[2] * np.array([np.cos(x[0]), np.sin(x[0])]),
                                   atol=1e-14)
        np.testing.assert_allclose(r[2] - r[1], x[3] * np.array([np.cos(x[1]), np.sin(x[1])]),
                                   atol=1e-14)
