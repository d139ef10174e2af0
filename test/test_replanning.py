"""Replanning from the measured state (core, no ROS).

Independent checks: the principle of optimality (a replan from the plan's own state is
the plan's tail: its cost is the tail's cost by Simpson quadrature of the original, its
minimum time the time that remained), the end conditions met from perturbed states, the
remainder against the plan's own samples, the continuity of the command through a switch,
and the end conditions of a flight in a world whose masses differ from the model's.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from plan_cache import cached_plan
import pytest

from tether_formation.control.control_law import TensionLaw
from tether_formation.control.tracking import PlanTracker
from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.model import FormationModel
from tether_formation.planning.maneuvers import build_problem
from tether_formation.planning.planner import continuous_plan
from tether_formation.planning.replanning import (
    fly_with_replanning, remainder, Replanner, ReplanSchedule,
)
from tether_formation.planning.settings import SearchSettings

# One second at 500 km, in tau: the suite's control period.
PERIOD = 1.1068e-3
MISMATCH = (105.0, 100.0, 95.0)
SETTINGS = SearchSettings(control_period=PERIOD)  # the six starts of the nodes


def _plan(config: dict):
    result = cached_plan(build_problem(config), SETTINGS)
    assert result.ok, result.message
    return result


@pytest.fixture(scope='module')
def deploy5():
    """Deployment at 5 rev/orbit in one orbit on the flights' 100 intervals."""
    return _plan({'maneuver': 'deploy', 'spin_rate': 5.0})


def _perturbed(result, node: int) -> tuple[float, np.ndarray]:
    sol = result.solution
    x = sol.states[:, 2 * node].copy()
    x[4] += 0.03   # spin rate of tether 1, rev/orbit
    x[2] -= 0.004  # length 1, L
    x[6] += 0.01   # its rate
    return float(sol.times[2 * node]), x


def _tail_cost(result, node: int) -> float:
    """Simpson quadrature of the acceleration cost of the plan after one of its nodes."""
    sol, problem = result.solution, result.problem
    model = FormationModel.from_masses(problem.masses)
    count = sol.times.size
    rates = np.asarray(model.dynamics.map(count)(sol.states, sol.tensions))
    lacc = np.asarray(model.length_accelerations.map(count)(sol.states, sol.tensions))
    w1, w2 = problem.weights
    g = w1 * np.sum(rates[4:6] ** 2, axis=0) + w2 * np.sum(lacc ** 2, axis=0)
    h = sol.times[2] - sol.times[0]
    i = np.arange(node, (count - 1) // 2)
    return float(np.sum(h / 6.0 * (g[2 * i] + 4.0 * g[2 * i + 1] + g[2 * i + 2])))


def test_schedule_leaves_at_least_the_minimum_horizon():
    schedule = ReplanSchedule(period=0.3, min_horizon=0.5)
    assert schedule.next_replan(0.0, 6.0) == pytest.approx(0.3)
    assert schedule.next_replan(5.2, 6.0) == pytest.approx(5.5)  # 0.5 remains
    assert schedule.next_replan(5.3, 6.0) is None  # 0.4 would remain
    assert ReplanSchedule(period=0.0).next_replan(0.0, 6.0) is None


def test_replan_from_the_plans_own_state_is_its_tail(deploy5):
    """Principle of optimality: the same trajectory and the tail's cost, on a new grid."""
    sol = deploy5.solution
    node = 30
    elapsed, x = float(sol.times[2 * node]), sol.states[:, 2 * node]
    new = Replanner(SETTINGS).replan(deploy5, elapsed, x)
    assert new.ok, new.message
    assert new.solution.tau_f == pytest.approx(sol.tau_f - elapsed, rel=1e-12)
    np.testing.assert_allclose(new.solution.states[:, 0], x, atol=1e-12)
    # Two collocations of one optimum on different grids: measured 6.1e-5 apart in cost
    # and 5.1e-4 in the state.
    assert new.solution.cost == pytest.approx(_tail_cost(deploy5, node), rel=5e-4)
    tail = continuous_plan(deploy5.problem, deploy5.solution).evaluate(
        elapsed + new.solution.times)[0]
    assert np.max(np.abs(tail - new.solution.states)) < 2e-3


def test_one_nlp_warm_started_serves_every_replan(deploy5):
    """Perturbed starts at three times: one build, each exact at its start and its end."""
    replanner = Replanner(SETTINGS)
    for node in (10, 40, 70):
        elapsed, x = _perturbed(deploy5, node)
        new = replanner.replan(deploy5, elapsed, x)
        assert new.ok, new.message
        np.testing.assert_allclose(new.solution.states[:, 0], x, atol=1e-12)
        errors = new.problem.end.errors(new.solution.states[:, -1])
        assert max(errors.values()) < 1e-7, errors
        assert new.validation.passed and new.validation.feedback == 'lqr'
        # The same replan from the same primal guess without the plan's multipliers.
        nlp, _, cold = replanner.solvers(deploy5.problem)
        guess, _, _ = nlp.move((deploy5.solution.times, deploy5.solution.states,
                                deploy5.solution.tensions), window=(
                                    elapsed / deploy5.solution.tau_f, 1.0))
        primal = nlp.solve(guess, solver=cold, start_state=new.solution.states[:, 0],
                           final_time=deploy5.solution.tau_f - elapsed)
        assert primal.converged
        assert primal.cost == pytest.approx(new.solution.cost, rel=1e-7)
        assert new.solution.iterations < primal.iterations
    assert replanner.builds == 1


def test_replan_of_a_minimum_time_maneuver_needs_the_time_that_remained():
    spin_up = _plan({'maneuver': 'spin_up'})
    sol = spin_up.solution
    elapsed = float(sol.times[40])
    new = Replanner(SETTINGS).replan(spin_up, elapsed, sol.states[:, 40])
    assert new.ok, new.message
    assert new.problem.final_time is None
    # The paper's 1.5032 less the time flown, on a grid of the remainder.
    assert new.solution.tau_f == pytest.approx(sol.tau_f - elapsed, rel=1e-4)


def test_a_replan_that_cannot_be_solved_is_a_status(deploy5):
    elapsed, x = _perturbed(deploy5, 40)
    limited = Replanner(dataclasses.replace(SETTINGS, max_iter=1))
    assert limited.replan(deploy5, elapsed, x).status == 'iteration_limit'
    replanner = Replanner(SETTINGS)
    bad = x.copy()
    bad[3] = np.nan
    assert replanner.replan(deploy5, elapsed, bad).status == 'invalid_problem'
    assert replanner.replan(deploy5, deploy5.solution.tau_f, x).status == 'invalid_problem'
    assert replanner.replan(deploy5, elapsed, x[:7]).status == 'invalid_problem'


def test_the_remainder_is_the_plans_own_samples_from_then_on(deploy5):
    k = 1234
    kept = remainder(deploy5, k * PERIOD, SETTINGS).sampled
    full = deploy5.sampled
    count = kept.times.size - 1  # the last sample of each is its own plan's end
    np.testing.assert_allclose(kept.times[:count], full.times[:count], atol=1e-12)
    np.testing.assert_allclose(kept.states[:, :count], full.states[:, k:k + count],
                               atol=1e-12)
    np.testing.assert_allclose(kept.commanded[:count], full.commanded[k:k + count],
                               atol=1e-12)
    assert kept.times[-1] == pytest.approx(full.times[-1] - k * PERIOD, abs=1e-12)


def test_a_switch_of_plans_keeps_the_command_continuous(deploy5):
    model = FormationModel.from_masses(deploy5.problem.masses)
    law = TensionLaw(model, SETTINGS.k1, SETTINGS.k2, 0.0, np.inf)
    elapsed, x = _perturbed(deploy5, 40)
    new = Replanner(SETTINGS).replan(deploy5, elapsed, x)
    assert new.ok
    blend = 0.05
    for span in (0.0, blend):
        tracker = PlanTracker(law, 'lqr', SETTINGS.lqr_weights)
        tracker.set_plan(0.0, deploy5.sampled.profile, deploy5.sampled.reference, PERIOD)
        before, before_rates, _ = tracker.commanded(elapsed)
        before_ref = tracker.schedule.at(elapsed)[0]
        tracker.set_plan(elapsed, new.sampled.profile, new.sampled.reference, PERIOD,
                         blend=span)
        after, after_rates, _ = tracker.commanded(0.0)
        if span == 0.0:
            # The perturbation makes a real jump, which the transfer below removes.
            assert np.max(np.abs(after - before)) > 1e-3
            continue
        np.testing.assert_allclose(after, before, atol=1e-12)
        np.testing.assert_allclose(after_rates, before_rates, atol=1e-9)
        np.testing.assert_allclose(tracker.blend.reference(0.0, tracker.schedule.at(0.0)[0]),
                                   before_ref, atol=1e-12)
        # After the transfer the new plan alone.
        later = blend + 3 * PERIOD
        np.testing.assert_array_equal(tracker.commanded(later)[0],
                                      new.sampled.profile.sample(later)[0])


def test_mismatched_deployment_with_replanning_meets_its_end_conditions(deploy5):
    """Masses 105, 100, 95 kg in the world, 100 kg each in the plans and the law.

    Targets: spin rates within 1 % of 5 rev/orbit, lengths within 5e-3 L and the relative
    angle within 0.5 deg at the end of the plan. The LQR alone (measured: 8.3e-3 L)
    misses the length target, so it is the replanning that meets it.
    """
    model = FormationModel.from_masses(deploy5.problem.masses)
    world = HeldTensionIntegrator(FormationModel.from_masses(MISMATCH))
    tau_f = deploy5.solution.tau_f
    end = deploy5.problem.end
    errors = {}
    for period in (0.0, 0.315):
        tracker = PlanTracker(TensionLaw(model, SETTINGS.k1, SETTINGS.k2, 0.0, np.inf),
                              'lqr', SETTINGS.lqr_weights)
        flight = fly_with_replanning(deploy5, tracker, world, Replanner(SETTINGS),
                                     ReplanSchedule(period, 0.5), tau_f, blend=0.066)
        assert all(status == 'converged' for _, status in flight.replans)
        errors[period] = end.errors(flight.states[:, -1])
    replanned = errors[0.315]
    assert len(flight.replans) == 18
    assert max(replanned['spin_rate_1'], replanned['spin_rate_2']) < 0.01 * 5.0, replanned
    assert max(replanned['length_1'], replanned['length_2']) < 5e-3, replanned
    assert replanned['theta_rel_deg'] < 0.5, replanned
    assert max(errors[0.0]['length_1'], errors[0.0]['length_2']) > 5e-3, errors[0.0]
