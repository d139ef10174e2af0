"""Mirror and relabelling symmetries, the collocation error estimate and mesh refinement.

The mirror is checked against the geometry (reflected, relabelled satellite positions) and
against the other problem's own NLP; the error estimate against scipy's DOP853 and against
the order of Hermite-Simpson; refinement by an independent integration of the refined plan.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.state import state_from_boundary
from tether_formation.planning.accuracy import CollocationErrorEstimator, refine_fractions
from tether_formation.planning.collocated import CollocatedPlan
from tether_formation.planning.guess import linear_guess
from tether_formation.planning.maneuvers import build_problem
from tether_formation.planning.planner import distinct_optima, Planner, StartResult
from tether_formation.planning.problem import Boundary
from tether_formation.planning.settings import SearchSettings
from tether_formation.planning.symmetry import (
    mirror_problem, mirror_solution, mirror_states, mirror_tensions, orientation_period,
    search_orientations, wrap_start_orientation,
)
from tether_formation.planning.transcription import HermiteSimpson

# Unequal masses, so that relabelling satellites 1 and 3 is exercised.
MASSES = (90.0, 100.0, 115.0)


def _random_states(rng, count):
    x = np.empty((8, count))
    x[0] = rng.uniform(-math.pi, math.pi, count)
    x[1] = x[0] + rng.uniform(0.3, 2.8, count)  # theta_1 - theta_2 in (-2.8, -0.3)
    x[2:4] = rng.uniform(0.2, 1.5, (2, count))
    x[4:8] = rng.normal(0.0, 2.0, (4, count))
    return x


def test_mirror_is_the_reflection_about_the_horizontal_with_satellites_relabelled():
    """Positions of the mirrored state: x -> -x of the original, satellites 3, 2, 1."""
    rng = np.random.default_rng(3)
    model = FormationModel.from_masses(MASSES)
    twin = FormationModel.from_masses(MASSES[::-1])
    for x in _random_states(rng, 20).T:
        r, v = (np.asarray(a) for a in model.positions(x))
        r_m, v_m = (np.asarray(a) for a in twin.positions(mirror_states(x[:, None])[:, 0]))
        flip = np.array([-1.0, 1.0])
        np.testing.assert_allclose(r_m, (r * flip)[::-1], atol=1e-13)
        # Time reversal flips the velocities as well.
        np.testing.assert_allclose(v_m, -(v * flip)[::-1], atol=1e-13)


def test_mirror_reverses_the_dynamics():
    """d/dtau of the mirrored state is minus the mirrored derivative (to rounding)."""
    rng = np.random.default_rng(4)
    model = FormationModel.from_masses(MASSES)
    twin = FormationModel.from_masses(MASSES[::-1])
    x = _random_states(rng, 50)
    u = rng.uniform(0.0, 3.0, (3, 50))
    f = np.asarray(model.dynamics.map(50)(x, u))
    f_twin = np.asarray(twin.dynamics.map(50)(mirror_states(x), mirror_tensions(u)))
    # mirror_states also reverses the columns: compare column k with column 49 - k.
    np.testing.assert_allclose(f_twin, -mirror_states(f), atol=1e-12)


def test_mirror_of_a_deployment_is_the_retrieval():
    deploy = build_problem({'maneuver': 'deploy', 'spin_rate': 5.0, 'masses': MASSES})
    retrieve = build_problem({'maneuver': 'retrieve', 'spin_rate': 5.0, 'masses': MASSES[::-1]})
    assert mirror_problem(deploy) == retrieve
    assert mirror_problem(mirror_problem(deploy)) == deploy


@pytest.fixture(scope='module')
def nonuniform_deploy():
    """Solve a deployment of unequal masses on a non-uniform grid of 16 intervals."""
    problem = build_problem({'maneuver': 'deploy', 'spin_rate': 5.0, 'masses': MASSES})
    fractions = np.linspace(1.0, 2.0, 16)
    nlp = HermiteSimpson(problem, fractions=fractions)
    sol = nlp.solve(linear_guess(nlp, 0.7, 1.0))
    assert sol.converged
    return problem, fractions, sol


def test_mirrored_optimum_solves_the_mirror_problem(nonuniform_deploy):
    """Same cost, constraints met to the solver's tolerance, multipliers a warm start."""
    problem, fractions, sol = nonuniform_deploy
    twin = HermiteSimpson(mirror_problem(problem), fractions=fractions[::-1])
    mirrored = mirror_solution(sol)
    assert mirrored.layout.constraints == twin.layout.constraints
    assert twin.cost(mirrored.decision) == pytest.approx(sol.cost, rel=1e-12)
    assert twin.violation(mirrored.decision) < 1e-8
    polished = twin.solve(mirrored.decision, solver=twin.solver(warm=True),
                          lam_g0=mirrored.lam_g, lam_x0=mirrored.lam_x)
    assert polished.converged and polished.iterations <= 3
    assert polished.cost == pytest.approx(sol.cost, rel=1e-9)
    assert np.max(np.abs(polished.decision - mirrored.decision)) < 1e-6
    # Turned by whole turns to start in [0, 2 pi): the same plan.
    turned = wrap_start_orientation(mirrored)
    assert 0.0 <= turned.states[0, 0] < 2.0 * math.pi
    assert twin.cost(turned.decision) == pytest.approx(sol.cost, rel=1e-12)
    assert twin.violation(turned.decision) < 1e-8
    turns = (turned.states[:2] - mirrored.states[:2]) / (2.0 * math.pi)
    np.testing.assert_allclose(turns, np.round(turns[0, 0]), atol=1e-12)
    # Twice mirrored is the original.
    back = mirror_solution(mirrored)
    np.testing.assert_array_equal(back.decision, sol.decision)
    np.testing.assert_array_equal(back.lam_g, sol.lam_g)


def _wrapped_difference(a, b):
    d = np.array(a - b)
    d[:2] = (d[:2] + math.pi) % (2.0 * math.pi) - math.pi
    return d


@pytest.fixture(scope='module')
def planner():
    p = Planner(SearchSettings(starts=2, coarse_intervals=20, accuracy=1e-4,
                               max_intervals=200))
    yield p
    p.close()


@pytest.mark.parametrize('spin', [2.0, 5.0, 8.0])
def test_deployment_and_retrieval_get_the_same_optimum(planner, spin):
    """Every spin rate of the sweep, over one orbit: equal costs, mirrored plans.

    (Two orbits are left to the sweep: the same code path at twice the grid.)
    """
    plans = {m: planner.plan(build_problem({'maneuver': m, 'spin_rate': spin,
                                            'n_intervals': 40}))
             for m in ('deploy', 'retrieve')}
    d, r = plans['deploy'], plans['retrieve']
    assert d.solution.converged and r.solution.converged, (d.message, r.message)
    assert r.solution.cost == pytest.approx(d.solution.cost, rel=1e-6)
    mirrored = mirror_solution(d.solution)
    assert mirrored.states.shape == r.solution.states.shape
    np.testing.assert_allclose(mirrored.times, r.solution.times, atol=1e-9)
    assert np.max(np.abs(_wrapped_difference(mirrored.states, r.solution.states))) < 1e-5
    assert np.max(np.abs(mirrored.tensions - r.solution.tensions)) < 1e-4 * max(
        1.0, np.max(np.abs(r.solution.tensions)))
    # Each direction searched both families: the same optima, reached by the same starts
    # with the families swapped (a direction's own starts are the other's mirrored ones).
    assert [o['cost'] for o in d.optima] == pytest.approx([o['cost'] for o in r.optima],
                                                          rel=1e-9)
    swap = {'orientation': 'mirror', 'mirror': 'orientation'}
    assert [{swap[k]: v for k, v in o['families'].items()} for o in d.optima] == [
        o['families'] for o in r.optima]


def _forward_defects_scipy(model, plan):
    """Per interval: the next node against DOP853 from the node, tensions linear."""
    t, x, u = plan.node_times, plan.node_states, plan.node_tensions
    out = np.empty(t.size - 1)
    for k in range(t.size - 1):
        t0, t1 = t[k], t[k + 1]

        def rhs(tau, y, k=k, t0=t0, t1=t1):
            s = (tau - t0) / (t1 - t0)
            return model.xdot(y, u[:, k] + s * (u[:, k + 1] - u[:, k]))

        sol = solve_ivp(rhs, (t0, t1), x[:, k], method='DOP853', rtol=1e-12, atol=1e-13)
        out[k] = np.max(np.abs(sol.y[:, -1] - x[:, k + 1]))
    return out


def _solved_plan(problem, n, previous=None):
    nlp = HermiteSimpson(problem, n, mapped=True)
    guess = (linear_guess(nlp, 0.5, 1.5) if previous is None
             else nlp.resample(previous.layout, previous.decision)[0])
    sol = nlp.solve(guess)
    assert sol.converged
    return sol, CollocatedPlan.from_interleaved(nlp.model, sol.times, sol.states, sol.tensions)


def test_error_estimate_agrees_with_an_independent_integration():
    problem = build_problem({'maneuver': 'deploy', 'spin_rate': 5.0, 'masses': MASSES})
    model = FormationModel.from_masses(MASSES)
    _, plan = _solved_plan(problem, 24)
    error = CollocationErrorEstimator(model).estimate(plan)
    reference = _forward_defects_scipy(model, plan)
    np.testing.assert_allclose(error.forward, reference, rtol=1e-6, atol=1e-11)
    assert np.all(error.per_interval >= error.forward)
    assert error.max == pytest.approx(error.per_interval.max())


def test_error_estimate_converges_at_the_hermite_simpson_order():
    """Halving h: the largest interval defect falls ~2^5 (local), their sum ~2^4 (global).

    Deployment at 2 rev/orbit, a smooth optimum, on 40, 80 and 160 intervals (each solved
    from the previous grid, from 10 intervals on, so that all are the same local optimum).
    """
    problem = build_problem({'maneuver': 'deploy', 'spin_rate': 2.0})
    estimator = CollocationErrorEstimator(FormationModel.from_masses(problem.masses))
    errors, sol = [], None
    for n in (10, 20, 40, 80, 160):
        sol, plan = _solved_plan(problem, n, sol)
        if n >= 40:
            errors.append(estimator.estimate(plan).per_interval)
    local = [math.log2(a.max() / b.max()) for a, b in zip(errors, errors[1:])]
    total = [math.log2(a.sum() / b.sum()) for a, b in zip(errors, errors[1:])]
    assert all(3.5 < p < 5.5 for p in local), local
    assert all(3.3 < p < 4.7 for p in total), total
    assert local[-1] > 4.5 and abs(total[-1] - 4.0) < 0.3, (local, total)


def test_refine_fractions_splits_where_the_error_is():
    nodes = np.linspace(0.0, 2.0, 5)  # four intervals of 0.25 of the horizon
    errors = np.array([1e-7, 2e-5, 1e-3, 5e-7])
    frac = refine_fractions(nodes, errors, 1e-6, 100)
    # 20x -> ceil(20^0.25) = 3 pieces; 1000x -> 6, capped at 4.
    np.testing.assert_allclose(frac, [0.25] + [0.25 / 3] * 3 + [0.0625] * 4 + [0.25])
    assert refine_fractions(nodes, errors / 1e4, 1e-6, 100) is None
    # At the limit the worst interval is split first, as far as the limit allows.
    np.testing.assert_allclose(refine_fractions(nodes, errors, 1e-6, 6),
                               [0.25, 0.25, 0.25 / 3, 0.25 / 3, 0.25 / 3, 0.25])
    assert refine_fractions(nodes, errors, 1e-6, 4) is None


def test_refined_plan_meets_its_accuracy_when_checked_independently():
    """From 16 intervals to an accuracy of 1e-6; scipy's DOP853 confirms every interval."""
    accuracy = 1e-6
    problem = build_problem({'maneuver': 'deploy', 'spin_rate': 2.0, 'n_intervals': 16})
    problem = problem.__class__(**{**problem.__dict__, 'start': Boundary.from_vector(
        problem.start.vector(), theta_1_deg=30.0)})
    planner = Planner(SearchSettings(starts=1, accuracy=accuracy, workers=1))
    try:
        result = planner.plan(problem)
    finally:
        planner.close()
    assert result.ok, result.message
    rounds = result.refinements
    assert rounds[0]['n_intervals'] == 16 and rounds[0]['max_error'] > 100 * accuracy
    assert len(rounds) >= 2 and rounds[-1]['max_error'] <= accuracy
    assert [r['n_intervals'] for r in rounds] == sorted(r['n_intervals'] for r in rounds)
    sol = result.solution
    assert sol.layout.fractions is not None and sol.layout.n == rounds[-1]['n_intervals']
    model = FormationModel.from_masses(problem.masses)
    plan = CollocatedPlan.from_interleaved(model, sol.times, sol.states, sol.tensions)
    assert np.max(_forward_defects_scipy(model, plan)) <= accuracy
    # The grid is finer where the error was: not uniform, and the costs settle.
    h = np.diff(plan.node_times)
    assert h.max() / h.min() > 1.9
    assert rounds[-1]['cost'] == pytest.approx(rounds[-2]['cost'], rel=1e-3)
    summary = result.summary()
    assert summary['collocation_error']['met'] and summary['collocation_error']['max'] <= accuracy
    assert summary['grid']['n_intervals'] == sol.layout.n == summary['n_intervals']
    assert len(summary['grid']['node_times']) == sol.layout.n + 1
    assert len(summary['collocation_error']['per_interval']) == sol.layout.n


def test_distinct_optima_count_the_starts_that_reach_each():
    class _Sol:

        def __init__(self, cost):
            self.cost = cost

    costs = [(5.0, 'orientation'), (3.0, 'mirror'), (3.0 + 1e-7, 'orientation'),
             (5.0 * (1 + 5e-7), 'mirror'), (4.0, 'orientation')]
    starts = [StartResult(0.0, _Sol(c), f) for c, f in costs]
    optima = distinct_optima(starts, 1e-6)
    assert [(o['cost'], o['starts']) for o in optima] == [(3.0, 2), (4.0, 1), (5.0, 2)]
    assert optima[0]['families'] == {'mirror': 1, 'orientation': 1}


def test_relabelling_starts_the_same_spin_up_60_degrees_on():
    """Orientations 60 deg apart: the same triangle, and the same coarse optimum."""
    problem = build_problem({'maneuver': 'spin_up'})
    assert orientation_period(problem) == pytest.approx(math.pi / 3.0)
    model = FormationModel.from_masses(problem.masses)
    start = problem.start.vector()
    theta = 0.4
    points = [np.asarray(model.positions(state_from_boundary(start, theta + k * math.pi / 3))[0])
              for k in range(3)]
    # 120 deg on: the same three points, the satellites relabelled; 60 deg on: those
    # turned by half a turn, the symmetry of the Hill equations.

    def rows(p: np.ndarray) -> np.ndarray:  # the points in a fixed order
        return p[np.lexsort(np.round(p, 9).T[::-1])]

    for other, sign in ((points[2], 1.0), (points[1], -1.0)):
        np.testing.assert_allclose(rows(sign * other), rows(points[0]), atol=1e-12)
    nlp = HermiteSimpson(problem, 40)
    costs = [nlp.solve(linear_guess(nlp, theta + k * math.pi / 3, 1.5)).cost for k in range(3)]
    # Equal up to how differently the grid resolves the relabelled tethers (1e-6 seen);
    # the next distinct optimum of the spin-up is 1.6e-3 away.
    assert max(costs) - min(costs) < 1e-5 * min(costs), costs


@pytest.mark.parametrize('change', [
    {'masses': (100.0, 100.0, 110.0)}, {'closed': False}, {'cost': 'acceleration'},
    {'end': Boundary(-120.0, (3.0, 3.0), (1.0, 1.2), (0.0, 0.0))},
    {'end': Boundary(-120.0, (3.0, 3.0), (1.0, 1.0), (None, None))},
    {'start': Boundary(-110.0, (1.0, 1.0), (1.0, 1.0), (0.0, 0.0))},
], ids=['masses', 'open', 'acceleration cost', 'lengths', 'rates half free', 'shape'])
def test_no_relabelling_when_the_problem_tells_the_satellites_apart(change):
    problem = dataclasses.replace(build_problem({'maneuver': 'spin_up'}), **change)
    if change.get('cost') == 'acceleration':
        problem = dataclasses.replace(problem, final_time=2.0)
    assert orientation_period(problem) == math.pi
    assert len(search_orientations(problem, 6)) == 6


def test_search_orientations_keep_each_physical_start_once():
    spin_up = build_problem({'maneuver': 'spin_up'})
    deploy = build_problem({'maneuver': 'deploy'})
    np.testing.assert_allclose(search_orientations(spin_up, 6), np.radians([0.0, 30.0]))
    # Over half a turn, 4 starts are 45 deg apart: modulo 60 deg, four distinct ones.
    np.testing.assert_allclose(search_orientations(spin_up, 4),
                               np.radians([0.0, 15.0, 30.0, 45.0]))
    np.testing.assert_allclose(search_orientations(deploy, 6),
                               np.linspace(0.0, math.pi, 6, endpoint=False))


def test_a_problem_and_its_mirror_share_one_solver():
    """Their NLPs differ only in bounds; problems that differ otherwise do not share."""
    problem = build_problem({'maneuver': 'deploy'})
    twin = mirror_problem(problem)
    own, other = HermiteSimpson(problem, 16), HermiteSimpson(twin, 16)
    assert own.structure_key() == other.structure_key()
    for change in ({'masses': (100.0, 100.0, 110.0)}, {'weights': (1.0, 2.0)},
                   {'final_time': 7.0}, {'closed': False}):
        changed = HermiteSimpson(dataclasses.replace(problem, **change), 16)
        assert changed.structure_key() != own.structure_key(), change
    # The twin solved by the problem's solver is the twin solved by its own, bit for bit.
    guess = linear_guess(other, 0.3, twin.final_time)
    alone, shared = other.solve(guess), other.solve(guess, solver=own.solver())
    assert alone.converged and alone.cost == shared.cost
    assert np.array_equal(alone.states, shared.states)
