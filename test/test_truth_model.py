"""The truth model: actuation and sensing errors against closed forms and statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.scaling import Scaling
from tether_formation.dynamics.state import state_from_boundary
from tether_formation.world.truth_model import (
    ActuationErrors, dispersed_state, MeasurementNoise, TruthWorld,
)

SCALING = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
MODEL = FormationModel([1.0, 1.0, 1.0])
X0 = state_from_boundary([-115.0, 2.2, 1.9, 0.8, 0.9, 0.05, -0.02], 0.4)


def test_no_errors_is_the_model_bit_for_bit():
    integrator = HeldTensionIntegrator(MODEL)
    world = TruthWorld(HeldTensionIntegrator(MODEL))
    u = np.array([0.7, 0.9, 1.1])
    x_world, x_model = X0.copy(), X0.copy()
    for _ in range(20):
        x_world = world.step(x_world, u, 1e-3)
        x_model = integrator.step(x_model, u, 1e-3)
    assert np.array_equal(x_world, x_model)
    assert ActuationErrors().is_exact and MeasurementNoise().is_exact


def test_scale_and_bias_are_applied_and_tethers_never_push():
    errors = ActuationErrors(scale=(0.02, -0.01, 0.0), bias=(0.0, 0.05, -0.3))
    u = np.array([1.0, 2.0, 0.2])
    np.testing.assert_allclose(errors.applied(u, None), [1.02, 1.98 + 0.05, 0.0], rtol=1e-15)


def test_a_scale_error_changes_the_length_accelerations_by_the_tension_map():
    """Check against a second derivation: the accelerations are affine in u.

    With ddLambda = A u + b, 2 % more tension adds 0.02 A u; over a short step the
    lengths move by half that times dt^2.
    """
    errors = ActuationErrors(scale=(0.02, 0.02, 0.02))
    u = np.array([0.8, 1.0, 1.2])
    dt = 1e-3
    nominal = HeldTensionIntegrator(MODEL).step(X0, u, dt)
    scaled = TruthWorld(HeldTensionIntegrator(MODEL), errors).step(X0, u, dt)
    a_mat, _ = (np.asarray(v) for v in MODEL.tension_map(X0))
    extra_acceleration = 0.02 * a_mat @ u
    lam_nominal, _ = MODEL.length_state(nominal)
    lam_scaled, _ = MODEL.length_state(scaled)
    np.testing.assert_allclose(lam_scaled - lam_nominal, 0.5 * extra_acceleration * dt ** 2,
                               rtol=5e-3)


def test_tension_noise_has_the_stated_moments_and_is_reproduced_by_its_seed():
    errors = ActuationErrors(scale=(0.02, 0.02, 0.02), noise=0.01)
    command = np.array([1.0, 2.0, 0.5])
    draws = 40000
    rng = np.random.default_rng(7)
    samples = np.array([errors.applied(command, rng) for _ in range(draws)])
    mean, std = samples.mean(axis=0), samples.std(axis=0, ddof=1)
    expected_std = 0.01 * command
    # The mean within four standard errors; the deviation within 3 % (its standard error
    # is 1/sqrt(2 n), 0.35 %, here).
    assert np.all(np.abs(mean - 1.02 * command) < 4.0 * expected_std / math.sqrt(draws))
    np.testing.assert_allclose(std, expected_std, rtol=0.03)
    # Independent tethers: correlations within four standard errors of zero.
    correlation = np.corrcoef(samples.T)
    assert np.all(np.abs(correlation[np.triu_indices(3, 1)]) < 4.0 / math.sqrt(draws))
    replay = np.random.default_rng(7)
    assert np.array_equal([errors.applied(command, replay) for _ in range(5)], samples[:5])
    other = np.random.default_rng(8)
    assert not np.array_equal([errors.applied(command, other) for _ in range(5)], samples[:5])


def test_noise_without_a_generator_is_refused():
    with pytest.raises(ValueError, match='random generator'):
        ActuationErrors(noise=0.01).applied(np.ones(3), None)
    with pytest.raises(ValueError, match='random generator'):
        MeasurementNoise(angle_rad=1e-3).measure(X0, SCALING, None)


@pytest.mark.parametrize('kwargs, reason', [
    ({'scale': (0.0, 0.0)}, 'scale: expected 3 finite values'),
    ({'bias': (0.0, float('nan'), 0.0)}, 'bias: expected 3 finite values'),
    ({'noise': -0.01}, 'noise: expected a finite fraction'),
    ({'noise': float('inf')}, 'noise: expected a finite fraction'),
])
def test_bad_actuation_errors_are_refused_naming_the_field(kwargs, reason):
    with pytest.raises(ValueError, match=reason):
        ActuationErrors(**kwargs)


def test_measurement_noise_converts_si_to_the_model_and_has_those_moments():
    noise = MeasurementNoise(angle_rad=1e-3, rate_rad_s=1e-5, length_m=2.0,
                             length_rate_m_s=1e-3)
    omega = SCALING.rate
    expected = np.array([1e-3, 1e-3, 2.0 / 1e4, 2.0 / 1e4, 1e-5 / omega, 1e-5 / omega,
                         1e-3 / (1e4 * omega), 1e-3 / (1e4 * omega)])
    np.testing.assert_allclose(noise.sigmas(SCALING), expected, rtol=1e-12)
    rng = np.random.default_rng(3)
    draws = 20000
    errors = np.array([noise.measure(X0, SCALING, rng) - X0 for _ in range(draws)])
    np.testing.assert_allclose(errors.std(axis=0, ddof=1), expected, rtol=0.04)
    assert np.all(np.abs(errors.mean(axis=0)) < 4.0 * expected / math.sqrt(draws))
    with pytest.raises(ValueError, match='length_m: expected a finite deviation'):
        MeasurementNoise(length_m=-1.0)


def test_dispersed_start_has_the_stated_spread():
    sigmas = np.array([1e-2, 1e-2, 1e-3, 1e-3, 1e-2, 1e-2, 0.0, 0.0])
    rng = np.random.default_rng(11)
    draws = np.array([dispersed_state(X0, sigmas, rng) for _ in range(20000)])
    np.testing.assert_allclose(draws.std(axis=0, ddof=1)[:6], sigmas[:6], rtol=0.04)
    assert np.array_equal(draws[:, 6:], np.tile(X0[6:], (20000, 1)))
    with pytest.raises(ValueError, match='expected 8 finite deviations'):
        dispersed_state(X0, sigmas[:7], rng)
