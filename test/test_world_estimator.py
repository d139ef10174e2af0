"""The world estimator against independent references.

- The filter on a linear system with a known parameter is the batch Gaussian posterior of
  all its measurements at once (a second derivation of the same estimate).
- Eq. 22 in the estimated world, when the estimate is the truth, makes the true world's
  length accelerations vanish at the commanded lengths (the true model's own tension map).
- The gains designed in an estimated world are those of a model with its masses: the
  correction acts in applied tensions, so a scale and a bias do not change them.
- In a flight of the deployment against masses [105, 100, 95] kg, or a 2 % tension scale,
  with the world's 1 % tension noise, the estimate meets its targets in a tenth of an
  orbit (the world's own values are the reference), and measurement noise does not make
  it diverge.
- Behind a link that loses states and delivers half the commands a period late, the
  estimate given the world's echo of the command it held meets the same targets, while the
  one that takes the last command sent as held misses them.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
from plan_cache import cached_plan
import pytest
from tether_formation.control.control_law import TensionLaw
from tether_formation.control.gain_schedule import compute_gain_schedule
from tether_formation.control.tracking import PlanTracker
from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.scaling import Scaling
from tether_formation.estimation.kalman import AugmentedStateFilter, FilterNoise, LinearisedMap
from tether_formation.estimation.world_estimator import (
    EstimatorSettings, masses_from_labelled, WorldEstimator,
)
from tether_formation.planning.maneuvers import build_problem
from tether_formation.planning.planner import flight_law
from tether_formation.planning.settings import SearchSettings
from tether_formation.world.truth_model import ActuationErrors, MeasurementNoise, TruthWorld

SETTINGS = SearchSettings(starts=3, mirror=False)
PROBLEM = build_problem({'maneuver': 'deploy', 'n_intervals': 40, 'closed': True})
SCALING = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
# The noise levels the estimator is shown to withstand: a star tracker's 0.01 deg, a
# gyro's 1e-4 deg/s, lengths to 0.1 m and their rates to 1 mm/s.
SENSOR = MeasurementNoise(angle_rad=math.radians(0.01), rate_rad_s=math.radians(1e-4),
                          length_m=0.1, length_rate_m_s=1e-3)


def _linear_map() -> LinearisedMap:
    x, u = ca.SX.sym('x', 1), ca.SX.sym('u', 1)
    p, h = ca.SX.sym('p', 1), ca.SX.sym('h')
    return LinearisedMap(ca.Function('ramp', [x, u, p, h], [x + h * p * u]))


def test_filter_on_a_linear_system_is_the_batch_posterior():
    """x_k = x_(k-1) + h theta u_(k-1) + w_k, y_k = x_k + v_k: recursive equals batch."""
    rng = np.random.default_rng(7)
    h, r, q, steps = 0.1, 0.05, 0.02, 40
    theta_true, theta0, sigma0 = 1.3, 0.5, 2.0
    u = rng.uniform(-1.0, 2.0, steps)
    x = [0.2]
    for k in range(steps):
        x.append(x[-1] + h * theta_true * u[k] + math.sqrt(q * h) * rng.standard_normal())
    y = np.array(x) + r * rng.standard_normal(steps + 1)

    filt = AugmentedStateFilter(_linear_map(), FilterNoise(
        measurement=[r], input_fraction=0.0, input_floor=0.0, state_rate=[math.sqrt(q)],
        parameter_rate=[0.0]))
    filt.start(y[:1], np.array([theta0]), [sigma0])
    for k in range(steps):
        filt.predict(u[k:k + 1], h)
        filt.update(y[k + 1:k + 2])

    # Batch: unknowns [x0, theta, w_1..w_N] with their prior; y_k = M xi + v_k.
    n = steps + 2
    mean = np.zeros(n)
    mean[0], mean[1] = y[0], theta0
    cov = np.diag([r * r, sigma0 ** 2] + [q * h] * steps)
    m = np.zeros((steps, n))
    for k in range(1, steps + 1):
        m[k - 1, 0] = 1.0
        m[k - 1, 1] = h * u[:k].sum()
        m[k - 1, 2:2 + k] = 1.0
    s = m @ cov @ m.T + r * r * np.eye(steps)
    gain = cov @ m.T @ np.linalg.inv(s)
    post_mean = mean + gain @ (y[1:] - m @ mean)
    post_cov = cov - gain @ m @ cov
    assert filt.parameters[0] == pytest.approx(post_mean[1], rel=1e-9)
    assert filt.parameter_covariance[0, 0] == pytest.approx(post_cov[1, 1], rel=1e-7)


def test_the_compiled_cycle_is_the_numpy_prediction_and_update():
    """One generated call per period against the filter's NumPy arithmetic, on the model.

    The world estimator's own map (the formation over one period, with fractions, gains
    and biases), an angle innovation across the wrap, 20 periods of a spinning state.
    """
    model = FormationModel.from_masses([100.0, 100.0, 100.0])
    estimator = WorldEstimator(model)
    numpy_filter = AugmentedStateFilter(estimator.filter._step, estimator.filter.noise,
                                        wrapped=(0, 1))
    compiled = AugmentedStateFilter(estimator.filter._step, estimator.filter.noise,
                                    wrapped=(0, 1))
    rng = np.random.default_rng(3)
    x = np.array([math.pi - 1e-4, 1.0, 0.6, 0.7, 2.0, 2.0, 0.01, -0.02])
    for filt in (numpy_filter, compiled):
        filt.start(x, estimator._prior, np.full(estimator._prior.size, 0.01))
    u = np.array([0.3, 0.2, 0.25])
    for k in range(20):
        y = x + 1e-4 * rng.standard_normal(8)
        y[0] = y[0] + 2.0 * math.pi * (k % 2)  # whole turns the innovation must drop
        numpy_filter.predict(u, 1e-3)
        expected = numpy_filter.update(y)
        got = compiled.cycle(u, 1e-3, y)
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-12)
        x = x + 1e-3 * np.concatenate([x[4:8], np.zeros(4)])
    np.testing.assert_allclose(compiled.mean, numpy_filter.mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(compiled.covariance, numpy_filter.covariance, rtol=1e-7,
                               atol=1e-18)


def test_the_law_in_the_true_world_makes_its_length_accelerations_vanish():
    nominal = FormationModel.from_masses([100.0, 100.0, 100.0])
    true = FormationModel.from_masses([105.0, 100.0, 95.0])
    gain, bias = np.array([1.02, 0.97, 1.05]), np.array([0.01, -0.02, 0.005])
    law = TensionLaw(nominal, 100.0, 10.0)
    law.set_world(np.concatenate([true.mu, gain, bias]))
    # Spinning rigidly (every length rate zero), at the commanded lengths: u = u0.
    x = np.array([0.4, -1.7, 0.6, 0.7, 2.0, 2.0, 0.0, 0.0])
    lam, dlam = true.length_state(x)
    assert np.max(np.abs(dlam)) < 1e-15
    out = law.evaluate(x, lam)
    applied = gain * out.tensions + bias
    acc = np.asarray(true.length_accelerations(x, applied)).ravel()
    assert np.max(np.abs(acc)) < 1e-12 * np.max(np.abs(applied))
    # The model's own law would not: the masses and the scales differ.
    plain = TensionLaw(nominal, 100.0, 10.0).evaluate(x, lam).tensions
    assert np.max(np.abs(true.length_accelerations(x, gain * plain + bias))) > 1e-3


@pytest.fixture(scope='module')
def plan():
    result = cached_plan(PROBLEM, SETTINGS)
    assert result.ok, result.message
    return result


def test_gains_in_an_estimated_world_are_those_of_its_masses(plan):
    ref = plan.sampled.reference
    nominal = flight_law(plan.problem, SETTINGS)
    true = FormationModel.from_masses([105.0, 100.0, 95.0])
    world = np.concatenate([true.mu, [1.02, 0.97, 1.05], [0.01, -0.02, 0.005]])
    estimated = compute_gain_schedule(nominal, ref.times, ref.states, ref.tensions,
                                      SETTINGS.lqr_weights, SETTINGS.control_period, world)
    own = TensionLaw(true, nominal.k1, nominal.k2)
    direct = compute_gain_schedule(own, ref.times, ref.states, ref.tensions,
                                   SETTINGS.lqr_weights, SETTINGS.control_period)
    scale = np.max(np.abs(direct.gains))
    assert np.max(np.abs(estimated.gains - direct.gains)) < 1e-8 * scale
    assert np.max(np.abs(estimated.hold_gains - direct.hold_gains)) < 1e-8 * scale
    nominal_gains = compute_gain_schedule(nominal, ref.times, ref.states, ref.tensions,
                                          SETTINGS.lqr_weights, SETTINGS.control_period)
    assert np.max(np.abs(nominal_gains.gains - direct.gains)) > 1e-4 * scale


def _fly(plan, masses, scale, sensor: MeasurementNoise, seed: int, orbits: float):
    """Fly the plan with the estimator in a world of its own; returns the estimator."""
    world = TruthWorld(HeldTensionIntegrator(FormationModel.from_masses(masses)),
                       ActuationErrors(scale=scale, noise=0.01), np.random.default_rng(seed))
    law = flight_law(plan.problem, SETTINGS)
    estimator = WorldEstimator(law.model, EstimatorSettings(
        measurement_sigmas=tuple(sensor.sigmas(SCALING))))
    tracker = PlanTracker(law, 'lqr', SETTINGS.lqr_weights, estimator=estimator)
    period = SETTINGS.control_period
    tracker.set_plan(0.0, plan.sampled.profile, plan.sampled.reference, period)
    rng = np.random.default_rng(seed + 1)
    x = plan.sampled.states[:, 0].copy()
    for k in range(int(round(orbits * 2.0 * math.pi / period))):
        y = sensor.measure(x, SCALING, rng)
        x = world.step(x, tracker.command(k * period, y).tensions, period)
    return estimator


def test_masses_within_half_a_kilogram_in_a_tenth_of_an_orbit(plan):
    masses = np.array([105.0, 100.0, 95.0])
    labelled = _fly(plan, masses, [0.0] * 3, MeasurementNoise(), 1, 0.1).estimate().labelled(
        SCALING)
    estimated = masses_from_labelled(list(labelled), list(labelled.values()))
    assert np.max(np.abs(estimated - masses)) < 0.5, estimated


def test_a_two_percent_tension_scale_within_three_tenths_of_a_percent(plan):
    est = _fly(plan, [100.0] * 3, [0.02] * 3, MeasurementNoise(), 2, 0.1).estimate()
    assert np.max(np.abs(est.gain - 1.02)) < 0.003, est.gain


def test_measurement_noise_does_not_make_it_diverge(plan):
    """With the sensor's noise the estimate converges, and its errors fit its deviations."""
    masses = np.array([105.0, 100.0, 95.0])
    scale = np.array([0.02, -0.01, 0.015])
    est = _fly(plan, masses, scale, SENSOR, 3, 0.5).estimate()
    mass_error = est.mu * SCALING.total_mass - masses
    assert np.max(np.abs(mass_error)) < 0.5, mass_error
    assert np.all(np.abs(mass_error) < 4.0 * est.mu_std * SCALING.total_mass + 1e-3)
    assert np.max(np.abs(est.gain - 1.0 - scale)) < 0.003, est.gain
    assert np.all(np.abs(est.gain - 1.0 - scale) < 4.0 * est.gain_std)


def _fly_behind_a_late_link(plan, masses, scale, echo: bool, seed: int, orbits: float):
    """Fly with a tenth of the states lost and half the commands arriving a step late.

    A late command is held from the step after the one it answers; a lost state is not
    answered, so the world holds on. With ``echo`` the tracker is told what was held.
    """
    world = TruthWorld(HeldTensionIntegrator(FormationModel.from_masses(masses)),
                       ActuationErrors(scale=scale, noise=0.01), np.random.default_rng(seed))
    law = flight_law(plan.problem, SETTINGS)
    estimator = WorldEstimator(law.model)
    tracker = PlanTracker(law, 'lqr', SETTINGS.lqr_weights, estimator=estimator)
    period = SETTINGS.control_period
    tracker.set_plan(0.0, plan.sampled.profile, plan.sampled.reference, period)
    link = np.random.default_rng(seed + 1)
    x = plan.sampled.states[:, 0].copy()
    held = late = None
    for k in range(int(round(orbits * 2.0 * math.pi / period))):
        lost, slow = link.random(2) < (0.1, 0.5)
        if k == 0 or not lost:
            command = tracker.command(k * period, x).tensions
            if held is None or not slow:
                held = command
            else:
                late = command
        x = world.step(x, held, period)
        if echo:
            tracker.held((k + 1) * period, held)
        if late is not None:
            held, late = late, None
    return estimator


def test_the_echo_of_the_held_command_keeps_the_estimate_behind_a_late_link(plan):
    masses = np.array([105.0, 100.0, 95.0])
    scale = np.array([0.02, -0.01, 0.015])
    errors = {}
    for echo in (True, False):
        est = _fly_behind_a_late_link(plan, masses, scale, echo, 4, 0.1)
        errors[echo] = (np.max(np.abs(est.estimate().mu * SCALING.total_mass - masses)),
                        np.max(np.abs(est.estimate().gain - 1.0 - scale)))
        assert est.unechoed_periods == 0 if echo else not est.echoed
    assert errors[True][0] < 0.5 and errors[True][1] < 0.003, errors
    assert errors[False][0] > 0.5 or errors[False][1] > 0.003, errors


def test_a_period_without_its_echo_falls_back_to_the_command_sent():
    """Pieces between echoes are flown on them; the uncovered rest on the last command."""
    model = FormationModel.from_masses([100.0, 100.0, 100.0])
    x = np.array([0.0, -2.0, 0.5, 0.5, 2.0, 2.0, 0.0, 0.0])
    sent, echoed = np.array([0.5, 0.5, 0.5]), np.array([0.4, 0.6, 0.5])
    est, reference = WorldEstimator(model), WorldEstimator(model)
    for e in (est, reference):
        e.observe(0.0, x)
        e.sent(sent)
    est.held(1e-3, echoed)
    est.observe(3e-3, x)  # the state at 1e-3 and 2e-3 lost, the echo of 2e-3 too
    f = reference.filter
    f.predict(echoed, 1e-3)
    f.cycle(sent, 2e-3, x)
    np.testing.assert_allclose(est.filter.mean, f.mean, rtol=1e-12, atol=1e-15)
    assert est.unechoed_periods == 1
    est.held(2e-3, echoed)  # an echo older than the state taken changes nothing
    assert not est._echoes


def test_a_resent_state_adds_nothing():
    model = FormationModel.from_masses([100.0, 100.0, 100.0])
    est = WorldEstimator(model)
    x = np.array([0.0, -2.0, 0.5, 0.5, 2.0, 2.0, 0.0, 0.0])
    est.observe(0.0, x)
    est.sent(np.array([0.5, 0.5, 0.5]))
    est.observe(1e-3, x)
    once = est.filter.mean.copy(), est.filter.covariance.copy()
    est.observe(1e-3, x)
    assert np.array_equal(est.filter.mean, once[0])
    assert np.array_equal(est.filter.covariance, once[1])
    assert est.estimate().updates == 1


@pytest.mark.parametrize('labels, values, reason', [
    (['mass_1_kg', 'mass_2_kg'], [1.0, 2.0], 'without mass_3_kg'),
    (['mass_1_kg', 'mass_2_kg', 'mass_3_kg'], [1.0, math.nan, 2.0], 'finite'),
    (['mass_1_kg', 'mass_2_kg', 'mass_3_kg'], [1.0, -1.0, 2.0], '> 0'),
])
def test_a_bad_labelled_estimate_is_refused(labels, values, reason):
    with pytest.raises(ValueError, match=reason):
        masses_from_labelled(labels, values)
