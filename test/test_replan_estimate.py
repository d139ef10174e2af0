"""Replans with the estimated masses (core, no ROS).

A deployment flown in a world of 105, 100 and 95 kg with a plan of 100 kg each, the
world estimator on. Independent references: the world's own masses for the masses the
replans take, the problem's end conditions for the flights' ends, the NLP with the masses
as constants for the NLP with the masses as inputs, and a flight stepped here through the
replanning calls as they were before masses could be given for the flight without an
estimator.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from plan_cache import cached_plan
import pytest
from tether_formation.control.tracking import PlanTracker
from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.model import FormationModel, mass_fractions
from tether_formation.estimation.world_estimator import WorldEstimator
from tether_formation.planning.collocated import sample_plan
from tether_formation.planning.maneuvers import build_problem
from tether_formation.planning.planner import continuous_plan, flight_law
from tether_formation.planning.replanning import (
    fly_with_replanning, PlanInForce, Replanner, ReplanSchedule,
)
from tether_formation.planning.settings import SearchSettings
from tether_formation.planning.validation import validate

# The deployment of test_held_commands (the plan is shared): 0.1 L to L at 2 rev/orbit.
SETTINGS = SearchSettings(starts=3, mirror=False)
PROBLEM = build_problem({'maneuver': 'deploy', 'n_intervals': 40, 'closed': True})
WORLD_MASSES = (105.0, 100.0, 95.0)
# Five replans over the orbit, the last with 1.28 tau (0.2 orbit) to go.
SCHEDULE = ReplanSchedule(1.0, 0.5)
BLEND = 0.066


@pytest.fixture(scope='module')
def plan():
    result = cached_plan(PROBLEM, SETTINGS)
    assert result.ok, result.message
    return result


def _world() -> HeldTensionIntegrator:
    return HeldTensionIntegrator(FormationModel.from_masses(WORLD_MASSES))


def _tracker(plan, estimator: bool) -> PlanTracker:
    law = flight_law(plan.problem, SETTINGS)
    return PlanTracker(law, 'lqr', SETTINGS.lqr_weights,
                       estimator=WorldEstimator(law.model) if estimator else None)


@pytest.fixture(scope='module')
def flights(plan):
    """Fly with the estimator on, replanning with its masses and with the nominal ones."""
    out = {}
    for with_estimate in (True, False):
        replanner = Replanner(SETTINGS)
        flight = fly_with_replanning(plan, _tracker(plan, True), _world(), replanner,
                                     SCHEDULE, plan.solution.tau_f, blend=BLEND,
                                     replan_with_estimate=with_estimate)
        out[with_estimate] = (flight, replanner)
    return out


def test_the_nlp_of_any_masses_is_the_nlp_with_those_masses(plan):
    """Masses as NLP inputs: the replan of an NLP built with them as constants."""
    sol = plan.solution
    elapsed, x = float(sol.times[30]), sol.states[:, 30]
    masses = (104.0, 101.0, 95.0)
    given = Replanner(SETTINGS).replan(plan, elapsed, x, masses=masses)
    own = Replanner(SETTINGS).replan(
        dataclasses.replace(plan, problem=dataclasses.replace(plan.problem, masses=masses)),
        elapsed, x)
    assert given.ok and own.ok, (given.message, own.message)
    assert given.problem.masses == masses
    # Measured 2e-15: the same expressions, the masses folded in or not.
    np.testing.assert_allclose(given.solution.states, own.solution.states, atol=1e-10)
    np.testing.assert_allclose(given.solution.tensions, own.solution.tensions, atol=1e-10)
    assert given.validation.passed


@pytest.mark.parametrize('masses', [(104.0, 101.0, 95.0), (110.0, 104.0, 99.0)])
def test_a_replan_of_given_masses_validates_as_the_law_of_those_masses(plan, masses):
    """Validated in the world of its masses: as the law of a model of those masses.

    The replan of given masses flies the law of the paper's masses in the world of its
    own (numbers, not constants of the code), with the tension unit converted where
    the totals differ (313 kg against 300). The reference is the law and the integrator
    built for the masses themselves.
    """
    sol = plan.solution
    elapsed, x = float(sol.times[30]), sol.states[:, 30]
    given = Replanner(SETTINGS).replan(plan, elapsed, x, masses=masses)
    assert given.ok, given.message
    own_law = flight_law(given.problem, SETTINGS)
    sampled = sample_plan(continuous_plan(given.problem, given.solution), own_law,
                          SETTINGS.control_period)
    np.testing.assert_allclose(given.sampled.commanded, sampled.commanded, atol=1e-11)
    own = validate(PlanTracker(own_law, 'lqr', SETTINGS.lqr_weights), sampled,
                   SETTINGS.control_period, SETTINGS.validation_tolerance)
    np.testing.assert_allclose(given.validation.states, own.states, atol=1e-8)
    assert given.validation.max_state_error == pytest.approx(own.max_state_error, abs=1e-8)


def test_masses_that_cannot_be_planned_with_are_a_status(plan):
    sol = plan.solution
    elapsed, x = float(sol.times[30]), sol.states[:, 30]
    replanner = Replanner(SETTINGS)
    for masses in ((100.0, np.nan, 100.0), (100.0, -1.0, 100.0), (100.0, 100.0)):
        result = replanner.replan(plan, elapsed, x, masses=masses)
        assert result.status == 'invalid_problem'
        assert 'masses must be three finite values > 0' in result.message
    assert replanner.builds == 0


def test_the_replans_plan_with_the_estimated_masses(flights):
    """Within 0.5 kg of the world's at every replan (measured: within 5e-5 kg)."""
    flight, replanner = flights[True]
    assert [status for _, status in flight.replans] == ['converged'] * 5
    assert len(flight.plans) == 6
    for _, replan in flight.plans[1:]:
        np.testing.assert_allclose(replan.problem.masses, WORLD_MASSES, atol=0.5)
        assert replan.validation.passed
    assert replanner.builds == 1  # the NLP of any masses, once
    # The validation flew the replan in the world of its masses: flown again in their own
    # model, the same flight to rounding (measured 1e-10).
    replan = flight.plans[-1][1]
    law = flight_law(replan.problem, SETTINGS)
    np.testing.assert_allclose(law.model.mu, mass_fractions(replan.problem.masses),
                               rtol=1e-15)
    again = validate(PlanTracker(law, 'lqr', SETTINGS.lqr_weights), replan.sampled,
                     SETTINGS.control_period, SETTINGS.validation_tolerance)
    np.testing.assert_allclose(again.states, replan.validation.states, atol=1e-8)
    nominal, _ = flights[False]
    for _, replan in nominal.plans[1:]:
        assert replan.problem.masses == PROBLEM.masses


def test_replanning_with_the_estimate_ends_nearer_the_end_conditions(plan, flights):
    """Every end condition nearer; the spin rates and lengths ten times nearer or more.

    Measured at the end of the orbit, with the estimated masses against the nominal:
    spin rates 1.9e-4 against 6.0e-3 rev/orbit, lengths 1.4e-4 against 2.0e-3 L, length
    rates 1.3e-4 against 1.4e-2, the relative angle 0.007 against 0.024 deg.
    """
    end = plan.problem.end
    estimated = end.errors(flights[True][0].states[:, -1])
    nominal = end.errors(flights[False][0].states[:, -1])
    for name in estimated:
        assert estimated[name] < nominal[name], (name, estimated, nominal)
    for group in (('spin_rate_1', 'spin_rate_2'), ('length_1', 'length_2')):
        ours, theirs = (max(e[k] for k in group) for e in (estimated, nominal))
        assert ours < 0.1 * theirs, (group, estimated, nominal)
    assert max(estimated['length_1'], estimated['length_2']) < 5e-4, estimated
    assert max(estimated['spin_rate_1'], estimated['spin_rate_2']) < 1e-3, estimated


def test_a_replans_commanded_lengths_give_its_tensions_in_the_estimated_world(flights):
    """Eq. 22 inverted in the replan's model is what the controller's world law expects.

    The law of the nominal model, flown in a world of the replan's mass fractions with a
    tension scale and bias (applied = g command + b), commands at the replan's states and
    commanded lengths the tensions whose applied values are the replan's own. With the
    commanded lengths of the nominal model's inverse it would not.
    """
    replan = flights[True][0].plans[3][1]
    sampled = replan.sampled
    gain, bias = np.array([1.05, 0.97, 1.02]), np.array([2e-3, -1e-3, 5e-4])
    world_law = flight_law(PROBLEM, SETTINGS)
    world_law.set_world(np.concatenate([mass_fractions(replan.problem.masses), gain, bias]))
    nominal_inverse = flight_law(PROBLEM, SETTINGS).commanded_lengths
    worst = worst_nominal = 0.0
    for k in range(0, sampled.times.size, 97):
        x, u = sampled.states[:, k], sampled.tensions[:, k]
        applied = gain * world_law.evaluate(x, sampled.commanded[k]).unclipped + bias
        worst = max(worst, float(np.max(np.abs(applied - u))))
        lam_c = nominal_inverse(x, u)
        applied = gain * world_law.evaluate(x, lam_c).unclipped + bias
        worst_nominal = max(worst_nominal, float(np.max(np.abs(applied - u))))
    assert worst < 1e-10
    assert worst_nominal > 1e-3  # the mass error's share of u0


def _flight_as_before(plan, tracker: PlanTracker, world: HeldTensionIntegrator,
                      replanner: Replanner) -> tuple[np.ndarray, ...]:
    """Fly the replanned flight through the calls that take no masses."""
    step = SETTINGS.control_period
    tracker.reset()
    tracker.set_plan(0.0, plan.sampled.profile, plan.sampled.reference, step)
    force = PlanInForce(SCHEDULE, tolerance=1e-12)
    force.put(plan, 0.0)
    times = np.arange(int(np.ceil(plan.solution.tau_f / step - 1e-9)) + 1) * step
    states, commanded, tensions = (np.empty((n, times.size)) for n in (8, 3, 3))
    x = plan.sampled.states[:, 0].copy()
    for k, t in enumerate(times):
        if force.due(t):
            sampled = force.replan(replanner, x, float(t)).flown.sampled
            tracker.set_plan(float(t), sampled.profile, sampled.reference, step, BLEND)
        states[:, k] = x
        out = tracker.command(float(t), x)
        commanded[:, k], tensions[:, k] = out.commanded, out.tensions
        if k + 1 < times.size:
            x = world.step(x, out.tensions, step)
    return times, states, commanded, tensions


def test_without_an_estimator_the_flight_is_the_one_before_bit_for_bit(plan):
    replanner = Replanner(SETTINGS)
    flight = fly_with_replanning(plan, _tracker(plan, False), _world(), replanner,
                                 SCHEDULE, plan.solution.tau_f, blend=BLEND)
    before = _flight_as_before(plan, _tracker(plan, False), _world(), Replanner(SETTINGS))
    for mine, theirs in zip((flight.times, flight.states, flight.commanded, flight.tensions),
                            before):
        np.testing.assert_array_equal(mine, theirs)
    assert [p.problem.masses for _, p in flight.plans[1:]] == [PROBLEM.masses] * 5
    assert replanner.builds == 1  # the NLP of the problem's masses, as before
