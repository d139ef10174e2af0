"""The validation flight in compiled blocks is the stepwise flight, bit for bit.

Both paths of ``tracking.fly`` fly the same plans here: with and without the libration
feedback, closed and open formations, a world with other masses, a law in an estimated
world flown in another, past the plan's end, through saturated tensions, with a tracker
that has flown before, and through a control period too long for a single integration
step.
"""

from __future__ import annotations

import math

import numpy as np
from plan_cache import cached_plan
import pytest
from tether_formation.control.control_law import SingularGeometryError, TensionLaw
from tether_formation.control.fused_flight import can_fuse
from tether_formation.control.tracking import fly, PlanTracker
from tether_formation.dynamics.integrator import HeldTensionIntegrator, WorldIntegrator
from tether_formation.dynamics.model import FormationModel, mass_fractions
from tether_formation.planning.maneuvers import build_problem
from tether_formation.planning.planner import flight_law
from tether_formation.planning.settings import SearchSettings

SETTINGS = SearchSettings(starts=3, mirror=False)


@pytest.fixture(scope='module')
def plans():
    out = {name: cached_plan(build_problem({'maneuver': 'deploy', 'n_intervals': 40,
                                            'closed': closed}), SETTINGS)
           for name, closed in (('deploy', True), ('deploy_open', False))}
    assert all(p.ok for p in out.values()), {n: p.message for n, p in out.items()}
    return out


def _both(plan, mode, law=None, world_masses=None, times=None, x0=None, period=None,
          before=None, world=None):
    """Fly a plan stepwise and fused from identical trackers; both outcomes."""
    sampled = plan.sampled
    law = law or flight_law(plan.problem, SETTINGS)
    period = period or SETTINGS.control_period
    world = world or HeldTensionIntegrator(FormationModel.from_masses(world_masses
                                                                      or plan.problem.masses))
    times = sampled.times if times is None else times
    x0 = sampled.states[:, 0] if x0 is None else x0
    out = []
    for fused in (False, True):
        tracker = PlanTracker(law, mode, SETTINGS.lqr_weights)
        tracker.set_plan(0.0, sampled.profile, sampled.reference, SETTINGS.control_period)
        if before is not None:  # a flight before this one leaves an integral behind
            fly(tracker, world, x0, before, period, fused=fused)
        steps = world.steps_taken
        states = fly(tracker, world, x0, times, period, fused=fused)
        out.append((states, tracker.integral.copy(), tracker._pending, tracker._last_tau,
                    tracker.saturated_steps, world.steps_taken - steps))
    return out


def _assert_same(stepwise, fused):
    np.testing.assert_array_equal(fused[0], stepwise[0])
    np.testing.assert_array_equal(fused[1], stepwise[1])
    if stepwise[2] is None:
        assert fused[2] is None
    else:
        np.testing.assert_array_equal(fused[2], stepwise[2])
    assert fused[3:] == stepwise[3:]


@pytest.mark.parametrize('name', ['deploy', 'deploy_open'])
@pytest.mark.parametrize('mode', ['lqr', 'none'])
def test_the_fused_flight_of_a_plan_is_the_stepwise_one(plans, name, mode):
    plan = plans[name]
    _assert_same(*_both(plan, mode))
    # In a world of other masses (the integral then has work to do), and on past the
    # plan's end into station keeping.
    times = np.arange(int(plan.sampled.times[-1] / SETTINGS.control_period) + 400) \
        * SETTINGS.control_period
    stepwise, fused = _both(plan, mode, world_masses=(106.0, 100.0, 94.0), times=times)
    _assert_same(stepwise, fused)
    if mode == 'lqr':
        assert np.max(np.abs(stepwise[1])) > 1e-4  # the integral moved


@pytest.mark.parametrize('mode', ['lqr', 'none'])
def test_a_law_in_an_estimated_world_flies_fused_in_a_world_integrator(plans, mode):
    """Both worlds as inputs of the block: the law's estimate and the world flown in."""
    plan = plans['deploy']
    law = flight_law(plan.problem, SETTINGS)
    law.set_world(np.concatenate([mass_fractions((104.0, 101.0, 95.0)), [1.01, 0.99, 1.0],
                                  [1e-4, 0.0, -1e-4]]))
    world = WorldIntegrator(law.model, np.concatenate(
        [mass_fractions((105.0, 100.0, 95.0)), [1.02, 1.0, 0.99], [0.0, 2e-4, 0.0]]))
    tracker = PlanTracker(law, mode, SETTINGS.lqr_weights)
    tracker.set_plan(0.0, plan.sampled.profile, plan.sampled.reference,
                     SETTINGS.control_period)
    assert can_fuse(tracker, world) and not can_fuse(
        tracker, HeldTensionIntegrator(law.model))
    stepwise, fused = _both(plan, mode, law=law, world=world)
    _assert_same(stepwise, fused)
    assert stepwise[5] == len(plan.sampled.times) - 1  # every period in one step


def test_saturated_tensions_and_an_earlier_flight_carry_over(plans):
    plan = plans['deploy']
    peak = float(np.max(plan.solution.tensions))
    law = flight_law(plan.problem, SETTINGS)
    tight = TensionLaw(law.model, law.k1, law.k2, 0.0, 0.8 * peak, closed=law.closed)
    times = plan.sampled.times
    stepwise, fused = _both(plan, 'lqr', law=tight, world_masses=(104.0, 100.0, 96.0),
                            times=times[300:], x0=plan.sampled.states[:, 300],
                            before=times[:300])
    _assert_same(stepwise, fused)
    assert stepwise[4] > 10  # tensions did saturate
    assert stepwise[2] is not None or stepwise[4] > 0


def test_a_period_too_long_for_one_step_is_left_to_the_adaptive_integrator(plans):
    plan = plans['deploy']
    period = 4.0 * SETTINGS.control_period  # the error estimate rejects a few first tries
    times = np.arange(60) * period
    stepwise, fused = _both(plan, 'lqr', times=times, period=period)
    _assert_same(stepwise, fused)
    assert stepwise[5] > len(times) - 1  # more integration steps than periods


def test_a_degenerate_triangle_raises_on_both_paths(plans):
    plan = plans['deploy']
    x0 = plan.sampled.states[:, 0].copy()
    x0[1] = x0[0] - math.radians(1e-9)  # theta_1 - theta_2 ~ 0: the triangle is a line
    for fused in (False, True):
        tracker = PlanTracker(flight_law(plan.problem, SETTINGS), 'lqr', SETTINGS.lqr_weights)
        tracker.set_plan(0.0, plan.sampled.profile, plan.sampled.reference,
                         SETTINGS.control_period)
        world = HeldTensionIntegrator(FormationModel.from_masses(plan.problem.masses))
        with pytest.raises(SingularGeometryError, match='tension system singular'):
            fly(tracker, world, x0, plan.sampled.times, SETTINGS.control_period, fused=fused)


def test_a_flight_of_one_state_gives_no_command(plans):
    plan = plans['deploy']
    stepwise, fused = _both(plan, 'lqr', times=plan.sampled.times[:1])
    _assert_same(stepwise, fused)
    assert stepwise[0].shape == (8, 1) and stepwise[5] == 0


def test_vectorised_lookups_are_the_scalar_ones(plans):
    sampled = plans['deploy'].sampled
    tracker = PlanTracker(flight_law(plans['deploy'].problem, SETTINGS), 'lqr',
                          SETTINGS.lqr_weights)
    tracker.set_plan(0.0, sampled.profile, sampled.reference, SETTINGS.control_period)
    end = sampled.profile.duration
    taus = np.concatenate([[-1.0, 0.0, end, end + 0.3, 2.0 * end],
                           np.random.default_rng(1).uniform(0.0, end, 500),
                           sampled.profile.times[1:-1]])
    values, rates = sampled.profile.sample_many(taus)
    refs, gains = tracker.schedule.at_many(taus)
    scalar = [(*sampled.profile.sample(float(tau)), *tracker.schedule.at(float(tau), flat=True))
              for tau in taus]
    for many, one in zip((values, rates, refs, gains), zip(*scalar)):
        np.testing.assert_array_equal(many, np.array(one))
