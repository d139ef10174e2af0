"""The point-by-point derivatives of the collocation NLP against CasADi's own.

Every NLP form the planner and the replanner build (free and fixed final time, the
acceleration cost, the open formation, a refined grid, the replanning form with its final
time a parameter, and with its masses parameters too, a boundary on the third length) is
differentiated twice: by :mod:`tether_formation.planning.lifted_derivatives` and
by CasADi's automatic differentiation of the whole graph. The two must agree to rounding
at a random point with random multipliers; a form outside the lifted one must be refused.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from tether_formation.planning.guess import linear_guess
from tether_formation.planning.lifted_derivatives import (
    LiftedDerivatives, LiftedFormError, PointGroup,
)
from tether_formation.planning.maneuvers import build_problem
from tether_formation.planning.transcription import HermiteSimpson

CASES = {
    'spin_up': ({'maneuver': 'spin_up', 'n_intervals': 12}, {}),
    'deploy': ({'maneuver': 'deploy', 'n_intervals': 12}, {}),
    'despin_reshape': ({'maneuver': 'despin_reshape', 'n_intervals': 10}, {}),
    'open_retrieve': ({'maneuver': 'retrieve', 'n_intervals': 10, 'closed': False,
                       'masses': [100.0, 150.0, 80.0]}, {}),
    'refined_grid': ({'maneuver': 'spin_up', 'n_intervals': 9},
                     {'fractions': [1.0, 2.0, 0.5, 0.5, 3.0, 1.0, 1.0, 0.25, 0.75]}),
    'replanning': ({'maneuver': 'deploy', 'n_intervals': 10}, {'from_state': True}),
    'replanning_masses': ({'maneuver': 'deploy', 'n_intervals': 10},
                          {'from_state': True, 'masses_input': True}),
    'free_time_masses': ({'maneuver': 'spin_up', 'n_intervals': 10, 'closed': False},
                         {'from_state': True, 'masses_input': True}),
    'sx_graph': ({'maneuver': 'deploy', 'n_intervals': 8}, {'mapped': False}),
}


def _point(nlp: HermiteSimpson, seed: int) -> tuple[np.ndarray, list, np.ndarray]:
    """Return a decision vector near a guess, the NLP parameter and random multipliers."""
    rng = np.random.default_rng(seed)
    w = linear_guess(nlp, 0.4, 1.5) if not nlp.from_state else np.ones(nlp.layout.size)
    w = w + 0.05 * rng.standard_normal(w.size)
    param = nlp._param(7.0 if nlp.from_state else None,
                       (104.0, 101.0, 95.0) if nlp.masses_input else None)
    return w, param, rng.standard_normal(nlp.lbg.size)


@pytest.mark.parametrize('case', sorted(CASES))
def test_lifted_derivatives_equal_casadis(case):
    config, options = CASES[case]
    options = {'mapped': True, **options}
    nlp = HermiteSimpson(build_problem(config), **options)
    lifted = nlp.lifted_derivatives()
    auto = ca.nlpsol('auto', 'ipopt', nlp._nlp, {'ipopt.print_level': 0, 'ipopt.sb': 'yes',
                                                 'print_time': False})
    w, param, lam = _point(nlp, 7)
    sigma = 0.37
    f_a, grad_a = auto.get_function('nlp_grad_f')(w, param)
    f_l, grad_l = lifted.gradient_function()(w, param)
    g_a, jac_a = auto.get_function('nlp_jac_g')(w, param)
    g_l, jac_l = lifted.jacobian_function()(w, param)
    hess_a = auto.get_function('nlp_hess_l')(w, param, sigma, lam)
    hess_l = lifted.hessian_function()(w, param, sigma, lam)

    def close(a, b, what):
        a, b = np.asarray(ca.densify(a)), np.asarray(ca.densify(b))
        assert a.shape == b.shape, what
        assert np.max(np.abs(a - b), initial=0.0) <= 1e-11 * (1.0 + np.max(np.abs(a))), what

    close(f_a, f_l, 'cost')
    close(grad_a, grad_l, 'cost gradient')
    close(g_a, g_l, 'constraints')
    close(jac_a, jac_l, 'constraint Jacobian')
    close(hess_a, hess_l, 'Lagrangian Hessian')
    assert hess_l.sparsity().is_triu()


def test_both_derivatives_reach_the_same_optimum():
    problem = build_problem({'maneuver': 'spin_up', 'n_intervals': 16})
    sols = []
    for derivatives in ('automatic', 'lifted'):
        nlp = HermiteSimpson(problem, mapped=True, derivatives=derivatives)
        sols.append(nlp.solve(linear_guess(nlp, 0.3, 1.5)))
    assert all(s.converged for s in sols)
    assert sols[1].cost == pytest.approx(sols[0].cost, rel=1e-9)
    assert np.max(np.abs(sols[1].states - sols[0].states)) < 1e-6


def test_a_constraint_outside_the_lifted_form_is_refused():
    # g = v * s is bilinear in a variable and the time scale, which the form excludes.
    v, s, phi = ca.SX.sym('v', 2), ca.SX.sym('s'), ca.SX.sym('phi', 2)
    lifted = ca.Function('lifted', [v, s, phi], [ca.vertcat(v[0] * s, phi[1] - v[1]), s])
    z = ca.SX.sym('z', 2)
    group = PointGroup(ca.Function('phi', [z], [z ** 2]), np.array([[0], [1]]))
    with pytest.raises(LiftedFormError, match='not affine'):
        LiftedDerivatives(lifted, [group], 3, 'decision')
    good = ca.Function('lifted', [v, s, phi], [ca.vertcat(v[0] + s * phi[0], phi[1] - v[1]),
                                               s])
    LiftedDerivatives(good, [group], 3, 'decision')


def test_an_unknown_derivative_kind_is_refused():
    with pytest.raises(ValueError, match='derivatives'):
        HermiteSimpson(build_problem({'maneuver': 'spin_up', 'n_intervals': 4}),
                       derivatives='finite')


def test_without_a_compiler_the_same_derivatives(monkeypatch):
    problem = build_problem({'maneuver': 'deploy', 'n_intervals': 6})
    values = []
    for no_compile in ('0', '1'):
        monkeypatch.setenv('TF_NO_COMPILE', no_compile)
        nlp = HermiteSimpson(problem, mapped=True)
        lifted = nlp.lifted_derivatives()
        kinds = {part.hess.class_name() for part in lifted._parts}
        w, param, lam = _point(nlp, 3)
        values.append((kinds, np.asarray(ca.densify(
            lifted.hessian_function()(w, param, 1.0, lam)))))
    assert values[1][0] == {'SXFunction'}  # the virtual machine's
    assert np.max(np.abs(values[0][1] - values[1][1])) <= 1e-12 * np.max(np.abs(values[1][1]))
