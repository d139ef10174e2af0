"""The tension lag and the simulator's world, against closed forms and an independent ODE."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.scaling import Scaling
from tether_formation.dynamics.state import state_from_boundary
from tether_formation.world.simulated_world import (
    ACTUATION_STREAM, INITIAL_STREAM, MEASUREMENT_STREAM, SimulatedWorld, truth_rng, TruthSettings,
)
from tether_formation.world.tension_lag import (
    held_tension_stepper, lag_constants, LaggedTensionIntegrator,
)
from tether_formation.world.truth_model import MeasurementNoise

SCALING = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
MODEL = FormationModel([1.0, 1.0, 1.0])
X0 = state_from_boundary([-115.0, 2.2, 1.9, 0.8, 0.9, 0.05, -0.02], 0.4)
# w at 500 km from Kepler (not from Scaling), and L: the independent unit conversions.
W = math.sqrt(398600.4418e9 / 6878.137e3 ** 3)
L = 10000.0


def test_the_applied_tension_is_the_closed_form_step_response():
    """From slack, a(t) = c (1 - exp(-t / tau)) and its period mean, to 1e-11."""
    tau, dt = 0.05, 0.01
    lag = LaggedTensionIntegrator(MODEL, tau)
    lag.reset([0.0, 0.0, 0.0])
    command = np.array([0.7, 0.9, 1.1])
    x = X0.copy()
    worst_tension = worst_mean = 0.0
    for k in range(1, 21):
        x = lag.step(x, command, dt)
        t = k * dt
        expected = command * (1.0 - math.exp(-t / tau))
        # Mean over [t - dt, t] of the closed form.
        mean = command * (1.0 - tau / dt * (math.exp(-(t - dt) / tau) - math.exp(-t / tau)))
        worst_tension = max(worst_tension, np.max(np.abs(lag.tension - expected)))
        worst_mean = max(worst_mean, np.max(np.abs(lag.mean_tension - mean)))
    assert worst_tension < 1e-11 and worst_mean < 1e-11
    assert np.all(lag.tension >= 0.0)


def test_a_lagged_flight_is_the_model_under_the_closed_form_tension():
    """An independent integration: SciPy's DOP853 of the model with u(t) in closed form.

    Three tethers, three time constants (one without lag), a command that steps down
    each period from a start at rest at the first one.
    """
    tau = np.array([0.02, 0.0, 0.08])
    dt = 0.03
    commands = [np.array([0.8, 1.0, 1.2]), np.array([0.4, 1.3, 0.9]),
                np.array([1.1, 0.6, 1.5])]
    lag = LaggedTensionIntegrator(MODEL, tau, rel_tol=1e-12, abs_tol=1e-14)
    x = X0.copy()
    for c in commands:
        x = lag.step(x, c, dt)
    # The same flight with the tension as a known function of time.
    start = commands[0].copy()
    x_ref = X0.copy()
    for c in commands:
        a0 = start.copy()

        def rhs(t, y, a0=a0, c=c):
            decay = np.exp(-t / np.where(tau > 0.0, tau, 1.0))
            u = np.where(tau > 0.0, c + (a0 - c) * decay, c)
            return MODEL.xdot(y, u)

        x_ref = solve_ivp(rhs, (0.0, dt), x_ref, method='DOP853', rtol=1e-13,
                          atol=1e-15).y[:, -1]
        start = np.where(tau > 0.0, c + (a0 - c) * np.exp(-dt / np.where(tau > 0, tau, 1.0)),
                         c)
    np.testing.assert_allclose(x, x_ref, rtol=0.0, atol=1e-11)
    # The lag matters at this scale: held tensions end elsewhere by far more.
    held, integrator = X0.copy(), HeldTensionIntegrator(MODEL)
    for c in commands:
        held = integrator.step(held, c, dt)
    assert np.max(np.abs(held - x_ref)) > 1e-6
    np.testing.assert_allclose(lag.tension, start, atol=1e-11)


def test_the_lag_slows_the_length_acceleration_by_the_closed_form():
    """Lambda'' = A a(t) + b: the length acceleration after a step follows the lag.

    From rest at c0, a step to c1: half a time constant later the length acceleration
    (model's tension map at the lagged state) is A (c1 + (c0 - c1) e^-0.5) + b.
    """
    tau = 0.2
    c0, c1 = np.array([1.0, 1.0, 1.0]), np.array([1.6, 0.7, 1.2])
    lag = LaggedTensionIntegrator(MODEL, tau, rel_tol=1e-12, abs_tol=1e-14)
    lag.reset(c0)
    x = lag.step(X0, c1, 0.5 * tau)
    a_mat, b_vec = (np.asarray(v) for v in MODEL.tension_map(x))
    expected_tension = c1 + (c0 - c1) * math.exp(-0.5)
    np.testing.assert_allclose(lag.tension, expected_tension, atol=1e-12)
    acc = np.asarray(MODEL.length_accelerations(x, lag.tension)).ravel()
    np.testing.assert_allclose(acc, a_mat @ expected_tension + b_vec.ravel(), atol=1e-10)


def test_no_lag_is_the_plain_integrator_and_the_first_command_starts_at_rest():
    assert type(held_tension_stepper(MODEL, 0.0)) is HeldTensionIntegrator
    assert type(held_tension_stepper(MODEL, [0.0, 1e-3, 0.0])) is LaggedTensionIntegrator
    # At rest at the first command, a constant command is a held one (to the tolerance).
    lag = LaggedTensionIntegrator(MODEL, [0.1, 0.2, 0.3])
    u = np.array([0.7, 0.9, 1.1])
    held = HeldTensionIntegrator(MODEL)
    x_lag, x_held = X0.copy(), X0.copy()
    for _ in range(5):
        x_lag = lag.step(x_lag, u, 0.01)
        x_held = held.step(x_held, u, 0.01)
    np.testing.assert_allclose(x_lag, x_held, atol=1e-12)
    np.testing.assert_allclose(lag.mean_tension, u, atol=1e-13)


@pytest.mark.parametrize('tau, reason', [
    ([1.0, 2.0], 'expected one or 3'), (-1.0, 'expected one or 3'),
    ([0.0, math.nan, 0.0], 'finite'),
])
def test_bad_lag_constants_are_refused(tau, reason):
    with pytest.raises(ValueError, match=reason):
        lag_constants(tau)


def test_the_world_converts_its_si_settings_and_draws_from_its_seed():
    settings = TruthSettings(
        tension_scale=(0.02, -0.01, 0.0), tension_bias_n=(0.05, 0.0, -0.02),
        noise=MeasurementNoise(1e-3, 2e-5, 0.5, 0.01),
        initial_sigma=MeasurementNoise(math.radians(0.5), math.radians(1e-3), 20.0, 0.05),
        seed=7)
    world = SimulatedWorld(settings, MODEL, SCALING)
    # The start: the draw of the initial stream with the deviations in model units.
    sigma0 = np.array([math.radians(0.5)] * 2 + [20.0 / L] * 2
                      + [math.radians(1e-3) / W] * 2 + [0.05 / (W * L)] * 2)
    expected = X0 + sigma0 * truth_rng(7, INITIAL_STREAM).standard_normal(8)
    np.testing.assert_allclose(world.start(X0), expected, rtol=1e-9, atol=0.0)
    # The applied tensions: scale and bias (N over m w^2 L).
    tension_unit = 300.0 * W ** 2 * L
    world.step_observed(X0, np.array([1.0, 1.0, 1.0]), 1e-3)
    np.testing.assert_allclose(
        world.applied, [1.02 + 0.05 / tension_unit, 0.99, max(0.0, 1.0 - 0.02 / tension_unit)],
        rtol=1e-9)
    # The measurement: the draw of the measurement stream.
    sigma = np.array([1e-3] * 2 + [0.5 / L] * 2 + [2e-5 / W] * 2 + [0.01 / (W * L)] * 2)
    expected = X0 + sigma * truth_rng(7, MEASUREMENT_STREAM).standard_normal(8)
    np.testing.assert_allclose(world.measure(X0), expected, rtol=1e-9, atol=0.0)
    assert ACTUATION_STREAM not in (INITIAL_STREAM, MEASUREMENT_STREAM)


def test_the_worlds_noise_has_its_moments_and_repeats_with_its_seed():
    noise = MeasurementNoise(1e-3, 2e-5, 0.5, 0.01)
    settings = TruthSettings(noise=noise, tension_noise=0.02, seed=11)
    draws = 20000
    worlds = [SimulatedWorld(settings, MODEL, SCALING) for _ in range(2)]
    samples = np.array([[w.measure(X0) for w in worlds] for _ in range(draws)])
    assert np.array_equal(samples[:, 0], samples[:, 1])  # same seed, same draws
    errors = samples[:, 0] - X0
    sigma = noise.sigmas(SCALING)
    # Standard errors: sigma / sqrt(n) for the mean, sigma / sqrt(2 n) for the deviation.
    assert np.all(np.abs(errors.mean(axis=0)) < 5.0 * sigma / math.sqrt(draws))
    assert np.all(np.abs(errors.std(axis=0) / sigma - 1.0) < 5.0 / math.sqrt(2 * draws))
    other = SimulatedWorld(TruthSettings(noise=noise, seed=12), MODEL, SCALING)
    assert not np.array_equal(other.measure(X0), samples[0, 0])
    # Turning the tension noise on does not change the measurement draws.
    quiet = SimulatedWorld(TruthSettings(noise=noise, seed=11), MODEL, SCALING)
    assert np.array_equal(quiet.measure(X0), samples[0, 0])


def test_bad_truth_settings_are_refused_naming_the_field():
    with pytest.raises(ValueError, match='scale'):
        TruthSettings(tension_scale=(0.0, math.nan, 0.0))
    with pytest.raises(ValueError, match='noise'):
        TruthSettings(tension_noise=-0.1)
    with pytest.raises(ValueError, match='seed'):
        TruthSettings(seed=-1)
    with pytest.raises(ValueError, match='tension lag'):
        TruthSettings(tension_lag_s=(1.0, -2.0, 0.0))
    assert TruthSettings().is_model and not TruthSettings(tension_lag_s=1.0).is_model
