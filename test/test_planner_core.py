"""The planner core.

Calibration against the paper, boundary conditions, validation, an open-loop
re-integration of the optimal tensions, and failures as statuses.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tether_formation.control.control_law import SingularGeometryError, TensionLaw
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.state import boundary_from_state
from tether_formation.planning.maneuvers import build_problem
from tether_formation.planning.planner import (
    commanded_length_violation, Planner, PlanStatus, with_validation,
)
from tether_formation.planning.problem import Boundary, ManeuverProblem
from tether_formation.planning.settings import SearchSettings


@pytest.fixture(scope='module')
def planner():
    p = Planner(SearchSettings(starts=4))
    yield p
    p.close()


@pytest.fixture(scope='module')
def spin_up(planner):
    return planner.plan(build_problem({'maneuver': 'spin_up', 'n_intervals': 100}))


@pytest.fixture(scope='module')
def deploy(planner):
    return planner.plan(build_problem({'maneuver': 'deploy', 'n_intervals': 80}))


def _boundary_errors(result):
    sol, prob = result.solution, result.problem
    errors = []
    for column, bnd in ((0, prob.start), (-1, prob.end)):
        got = boundary_from_state(sol.states[:, column])
        for want, value in zip(bnd.vector(), got):
            if want is not None:
                errors.append(abs(value - want))
        if bnd.lambda_3 is not None:
            lam, _ = FormationModel.from_masses(prob.masses).length_state(sol.states[:, column])
            errors.append(abs(lam[2] - bnd.lambda_3))
    return errors


def test_spin_up_matches_the_published_optimum(spin_up):
    """The paper's calibration: tau_f = 1.503 (within 0.5 %), with bang-bang tensions."""
    assert spin_up.ok, spin_up.message
    assert spin_up.solution.tau_f == pytest.approx(1.503, rel=5e-3)
    u = spin_up.solution.tensions
    at_bounds = np.mean((np.abs(u - 0.01) < 1e-3) | (np.abs(u - 2.0) < 1e-3))
    assert at_bounds > 0.9, 'minimum-time tensions should sit on their bounds'
    # 4 orientations x 3 final-time guesses, for the problem and for its mirror image.
    assert spin_up.starts_tried == 4 * 3 * 2 and spin_up.starts_converged >= 1
    assert sum(o['starts'] for o in spin_up.optima) == spin_up.starts_converged


@pytest.mark.parametrize('name', ['spin_up', 'deploy'])
def test_boundary_conditions_met(name, request):
    result = request.getfixturevalue(name)
    assert max(_boundary_errors(result)) < 1e-6


@pytest.mark.parametrize('name, bound', [('spin_up', 0.02), ('deploy', 0.005)])
def test_validation_error_small(name, bound, request):
    result = request.getfixturevalue(name)
    assert result.validation.passed
    assert result.validation.max_state_error < bound


@pytest.mark.parametrize('name', ['spin_up', 'deploy'])
def test_optimal_tensions_reproduce_the_collocated_states(name, request):
    """Check the transcription independently by re-integrating the optimal tensions.

    Integrate the model with SciPy under the optimal tensions (linear between nodes) and
    compare with the collocated states. Open loop the errors grow with time, so the
    tolerance is looser than the defects.
    """
    result = request.getfixturevalue(name)
    sol = result.solution
    model = FormationModel.from_masses(result.problem.masses)
    t_nodes, u_nodes = sol.times[0::2], sol.tensions[:, 0::2]

    def rhs(t, x):
        u = np.array([np.interp(t, t_nodes, row) for row in u_nodes])
        return model.xdot(x, u)

    out = solve_ivp(rhs, (0.0, sol.tau_f), sol.states[:, 0], method='DOP853', rtol=1e-10,
                    atol=1e-10, t_eval=sol.times, max_step=sol.tau_f / 400)
    assert out.success
    assert np.max(np.abs(out.y - sol.states)) < 0.02


def test_commanded_lengths_invert_the_law(spin_up):
    """Eq. 22 fed the sampled commanded lengths returns the planned tensions."""
    model = FormationModel.from_masses(spin_up.problem.masses)
    law = TensionLaw(model, 100.0, 10.0, 0.0, np.inf)
    plan = spin_up.sampled
    for k in range(0, plan.times.size, 37):
        np.testing.assert_allclose(law.evaluate(plan.states[:, k], plan.commanded[k]).unclipped,
                                   plan.tensions[:, k], atol=1e-9)


def test_tensions_within_bounds_everywhere(spin_up, deploy):
    for result in (spin_up, deploy):
        lo, hi = result.problem.tension_bounds
        u = result.solution.tensions
        assert u.min() >= lo - 1e-9 and u.max() <= hi + 1e-9


def test_retrieval_solves(planner):
    result = planner.plan(build_problem({'maneuver': 'retrieve', 'n_intervals': 60}))
    assert result.ok, result.message
    assert max(_boundary_errors(result)) < 1e-6
    assert result.summary()['lengths']['min'][0] <= 0.1 + 1e-9


def test_a_plan_with_a_commanded_length_below_zero_is_not_flyable(deploy):
    """A controller refuses non-positive commanded lengths: such a plan fails validation."""
    sampled = deploy.sampled
    assert commanded_length_violation(sampled, closed=True) is None
    dipped = sampled.commanded.copy()
    dipped[17, 2] = -1e-4
    bad = dataclasses.replace(sampled, commanded=dipped)
    assert commanded_length_violation(bad, closed=True).startswith(
        'commanded length of tether 3 is -0.0001 L at')
    # An open formation has no commanded tether-3 length: only tethers 1 and 2 count.
    assert commanded_length_violation(bad, closed=False) is None


def test_malformed_problem_is_a_status(planner):
    bad = ManeuverProblem(
        'contradictory', start=Boundary.from_vector([-120.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0]),
        end=Boundary.from_vector([-100.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0], lambda_3=1.2))
    result = planner.plan(bad)
    assert result.status is PlanStatus.INVALID_PROBLEM
    # plan.json holds the status as the plain string it always was.
    assert type(result.summary()['status']) is str
    assert result.summary()['status'] == 'invalid_problem'
    assert 'both fixed' in result.message
    impossible = dataclasses.replace(bad, end=Boundary.from_vector(
        [None, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0], lambda_3=2.5))
    assert 'cannot close a triangle' in planner.plan(impossible).message
    timed = dataclasses.replace(
        bad, end=Boundary.from_vector([-120.0] + [1.0] * 4 + [0.0] * 2), final_time=1.0)
    assert 'min_time needs a free final time' in planner.plan(timed).message


def test_infeasible_request_is_a_status_not_a_crash(planner):
    """Triple the spin in 0.8 % of an orbit, with the same shape at both ends.

    The tensions are internal forces: they move the satellites but cannot change the
    formation's angular momentum. With the shape (and so the inertia) the same at both
    ends, tripling the spin rate (1 to 3 rev/orbit relative to the rotating orbital frame)
    doubles the angular momentum, and the only external torque, the gravity gradient, is
    of order one: in tau_f = 0.05 it changes the momentum by a few percent at most.
    """
    problem = build_problem({
        'maneuver': 'reconfigure', 'n_intervals': 20, 'final_time': 0.05,
        'start': [-120.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0],
        'end': [-120.0, 3.0, 3.0, 1.0, 1.0, 0.0, 0.0], 'tension_bounds': [0.01, 2.0]})
    assert problem.problems() == []  # well posed: only the physics rules it out
    result = planner.plan(problem)
    assert result.status == 'infeasible'
    # IPOPT detected the infeasibility from every start.
    assert result.message == 'no start converged (infeasible)'
    # A fixed final time: 4 orientations, for the problem and for its mirror image.
    assert result.starts_tried == 4 * 2 and result.starts_converged == 0
    assert result.solution is None and result.profile is None
    assert result.summary()['status'] == 'infeasible'


def test_a_result_is_a_value_that_validation_copies(planner, deploy):
    with pytest.raises(dataclasses.FrozenInstanceError):
        deploy.status = PlanStatus.FAILED
    with pytest.raises(ValueError):
        dataclasses.replace(deploy, status='validated')
    bare = dataclasses.replace(deploy, sampled=None, validation=None, validation_eq22=None)
    again = with_validation(bare, planner.settings, lambda _msg: None)
    assert bare.sampled is None and bare.validation is None and bare.ok
    # The same flights as the planner's own validation, to the bit.
    assert again.status is PlanStatus.CONVERGED
    np.testing.assert_array_equal(again.sampled.commanded, deploy.sampled.commanded)
    assert again.validation.max_state_error == deploy.validation.max_state_error
    assert again.validation_eq22.max_state_error == deploy.validation_eq22.max_state_error


def test_a_validation_flight_that_breaks_down_is_recorded_as_failed(planner, deploy,
                                                                    monkeypatch):
    """A halted Eq. 22 flight leaves its reason in plan.json, and the plan stands."""
    import tether_formation.planning.planner as planner_module
    real = planner_module.validate

    def folding_without_feedback(tracker, *args, **kwargs):
        if tracker.feedback == 'none':
            raise SingularGeometryError('stand-in fold')
        return real(tracker, *args, **kwargs)

    monkeypatch.setattr(planner_module, 'validate', folding_without_feedback)
    bare = dataclasses.replace(deploy, sampled=None, validation=None, validation_eq22=None)
    again = with_validation(bare, planner.settings, lambda _msg: None)
    assert again.ok and again.validation_eq22 is None
    record = again.summary()
    assert record['validation_eq22'] == {'passed': False, 'breakdown': 'stand-in fold'}
    assert record['validation']['max_state_error'] == deploy.validation.max_state_error


def test_unknown_maneuver_names_the_key():
    with pytest.raises(ValueError, match='maneuver'):
        build_problem({'maneuver': 'somersault'})


def test_the_spin_floor_raises_the_lower_tension_bound_with_the_spin_squared():
    """A floor of f n^2 at n rev/orbit; below the published floor or off, that floor."""
    published = build_problem({'maneuver': 'deploy', 'spin_rate': 2.0})
    for spin in (2.0, 5.0, 8.0):
        plain = build_problem({'maneuver': 'deploy', 'spin_rate': spin})
        raised = build_problem({'maneuver': 'deploy', 'spin_rate': spin,
                                'tension_floor_spin_fraction': 4.7e-4})
        assert raised.tension_bounds == (max(plain.tension_bounds[0], 4.7e-4 * spin * spin),
                                         plain.tension_bounds[1])
        assert dataclasses.replace(raised, tension_bounds=plain.tension_bounds) == plain
    assert build_problem({'maneuver': 'deploy', 'spin_rate': 2.0,
                          'tension_floor_spin_fraction': 4.7e-4}) == published
    with pytest.raises(ValueError, match='tension_floor_spin_fraction'):
        build_problem({'maneuver': 'retrieve', 'spin_rate': 8.0,
                       'tension_floor_spin_fraction': 2.0})


def test_despin_reshape_reaches_lambda_3(planner):
    result = planner.plan(build_problem({'maneuver': 'despin_reshape', 'n_intervals': 60}))
    assert result.ok, result.message
    assert max(_boundary_errors(result)) < 1e-6
    assert math.isfinite(result.solution.tau_f)


def test_resampling_onto_the_same_grid_is_the_identity(deploy):
    """The multiplier layout survives a round trip (catches a mis-ordered block)."""
    from tether_formation.planning.transcription import HermiteSimpson
    sol = deploy.solution
    nlp = HermiteSimpson(deploy.problem, deploy.problem.n_intervals)
    w, lam_g, lam_x = nlp.resample(nlp, sol.decision, sol.lam_g, sol.lam_x)
    np.testing.assert_allclose(w, sol.decision, atol=1e-12)
    np.testing.assert_allclose(lam_g, sol.lam_g, atol=1e-12)
    np.testing.assert_allclose(lam_x, sol.lam_x, atol=1e-12)


def test_primal_dual_warm_start_lands_on_the_same_optimum(deploy):
    """Refining with moved multipliers and without them gives the same plan."""
    from tether_formation.planning.transcription import HermiteSimpson
    coarse = HermiteSimpson(deploy.problem, deploy.problem.n_intervals)
    sol = deploy.solution
    fine = HermiteSimpson(deploy.problem, 2 * deploy.problem.n_intervals, mapped=True)
    guess, lam_g, lam_x = fine.resample(coarse, sol.decision, sol.lam_g, sol.lam_x)
    warm = fine.solve(guess, solver=fine.solver(warm=True), lam_g0=lam_g, lam_x0=lam_x)
    cold = fine.solve(guess)
    assert warm.converged and cold.converged
    assert warm.cost == pytest.approx(cold.cost, rel=1e-7)
    assert warm.iterations <= cold.iterations


def test_solver_reports_iteration_progress():
    """The per-iteration progress callback reports while IPOPT runs and does not disturb it."""
    from tether_formation.planning.guess import linear_guess
    from tether_formation.planning.transcription import HermiteSimpson
    nlp = HermiteSimpson(build_problem({'maneuver': 'spin_up', 'n_intervals': 20}))
    reports = []
    sol = nlp.solve(linear_guess(nlp, 0.5, 1.5),
                    progress=lambda it, cost, infeasibility: reports.append((it, infeasibility)))
    assert sol.converged
    assert reports and reports[-1][0] <= sol.iterations + 5
    assert reports[-1][1] < reports[0][1] or reports[0][1] < 1e-8


@pytest.mark.parametrize('config', [{'maneuver': 'spin_up', 'n_intervals': 6},
                                    {'maneuver': 'deploy', 'n_intervals': 5}])
def test_nlp_layout_places_every_bound_where_the_problem_puts_it(config):
    """Unpacked bound vectors hold the problem's bounds in the right rows and columns."""
    from tether_formation.planning.transcription import HermiteSimpson
    problem = build_problem(config)
    nlp = HermiteSimpson(problem)
    layout = nlp.layout
    n = problem.n_intervals
    assert layout.size == nlp.lbx.size == 8 * (2 * n + 1) + 3 * (n + 1) + (
        problem.final_time is None)
    x, xm, u, tf = layout.unpack(nlp.lbx, problem.final_time)
    assert x.shape == (8, n + 1) and xm.shape == (8, n) and u.shape == (3, n + 1)
    assert np.all(x[2:4, 1:-1] == problem.min_length) and np.all(xm[2:4] == problem.min_length)
    np.testing.assert_array_equal(x[4:6, 0], problem.start.spin_rates)
    np.testing.assert_array_equal(x[2:4, -1], problem.end.lengths)
    assert np.all(u == problem.tension_bounds[0])
    assert tf == (problem.final_time_bounds[0] if problem.final_time is None
                  else problem.final_time)
    np.testing.assert_array_equal(layout.pack(x, xm, u, tf), nlp.lbx)
    # The relative-angle path constraint: one row at every node, then every midpoint.
    blocks = layout.split_constraints(nlp.ubg)
    shapes = [(where, b.shape) for where, _, b in blocks[2:4]]
    assert shapes == [('node', (1, n + 1)), ('interval', (1, n))]
    assert np.all(blocks[2][2] == math.radians(problem.theta_rel_bounds_deg[1]))
    assert sum(b.size for _, _, b in blocks) == nlp.ubg.size


def test_a_candidate_that_fails_validation_gives_way_to_the_next(planner, monkeypatch):
    """The validation is real; a stand-in fails the first (cheapest) candidate's."""
    import tether_formation.planning.planner as planner_module
    real = planner_module.with_validation
    calls = []

    def failing_first(result, settings, say, with_eq22=True, fail_all=False):
        validated = real(result, settings, say, with_eq22)
        calls.append(validated.solution.cost)
        if len(calls) == 1 or fail_all:
            return dataclasses.replace(validated, status=PlanStatus.VALIDATION_FAILED,
                                       message='stand-in failure')
        return validated

    problem = build_problem({'maneuver': 'deploy', 'n_intervals': 40})
    monkeypatch.setattr(planner_module, 'with_validation', failing_first)
    result = planner.plan(problem)
    refined = sorted((c for c in result.candidates if c['status'] == 'converged'),
                     key=lambda c: c['cost'])
    assert len(refined) >= 2, result.candidates
    assert result.ok, result.message
    assert refined[0]['validated'] is False
    assert refined[0]['validation_message'] == 'stand-in failure'
    assert refined[1]['validated'] is True
    # The plan is the second candidate, validated after its mesh refinement (which moves
    # the costs of the starting grid by about 1e-3 here).
    assert len(calls) == 2 and calls[0] < calls[1]
    assert result.solution.cost == calls[1]
    assert calls[1] == pytest.approx(refined[1]['cost'], rel=1e-2)
    assert result.sampled is not None and result.validation.passed
    # When every candidate fails, the cheapest stands, with its reason.
    calls.clear()
    monkeypatch.setattr(planner_module, 'with_validation',
                        lambda *a, **k: failing_first(*a, **k, fail_all=True))
    failed = planner.plan(problem)
    assert failed.status == 'validation_failed'
    assert failed.message.startswith('stand-in failure (and so did the other')
    assert failed.solution.cost == min(calls) == calls[0]
    assert len(calls) == len(refined)
