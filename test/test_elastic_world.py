"""The simulator's elastic world against the rigid model and Hill's solution.

- As the axial stiffness EA grows (the winch loop kept a fixed number of axial periods,
  which go as 1 / sqrt(EA); the tethers massless), the elastic world flown with the same
  commands converges to the rigid world at first order in 1 / EA: the tension error of a
  critically damped PI loop after a command step has no net impulse, so what is left of
  it in the motion goes as t_T^2, and the stretch itself as 1 / EA.
- A formation lifted out of the plane as a whole, its tethers parallel to it, moves out
  of the plane as a free mass does, z = z0 cos(tau) (Hill's solution).
- At the start the world shows the sensor the state it was started from.
- The settings refuse what the world cannot be, naming it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.scaling import Scaling
from tether_formation.dynamics.state import state_from_boundary
from tether_formation.world.elastic_world import ElasticSettings, ElasticStepper
from tether_formation.world.simulated_world import TruthSettings

MODEL = FormationModel([1.0, 1.0, 1.0])
SCALING = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
MASSES = [100.0, 100.0, 100.0]
X0 = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.0)
DT = float(SCALING.to_tau(1.0))


def _stiff(factor: float, **kwargs) -> ElasticSettings:
    """Massless tethers of EA = 1e4 N times ``factor``, the winch scaled with the line."""
    t_t = 5.0 / math.sqrt(factor)
    return ElasticSettings(
        stiffness_n=(1e4 * factor,) * 3, tether_mass_kg=(0.0,) * 3, tension_time_s=t_t,
        integral_time_s=4.0 * t_t, speed_time_s=0.05 * t_t, damping_s=0.1 / math.sqrt(factor),
        max_rate_m_s=1e3, max_acceleration_m_s2=1e3, **kwargs)


def test_the_elastic_world_converges_to_the_rigid_one_at_first_order_in_one_over_ea():
    rigid = HeldTensionIntegrator(MODEL)
    states, commands = [X0.copy()], []
    for k in range(200):  # open loop: equilibrium tensions with a slow 5 % wave
        u = np.asarray(MODEL.equilibrium_tensions(states[-1])[0]).ravel() * (
            1.0 + 0.05 * math.sin(2.0 * math.pi * k / 100.0))
        commands.append(u)
        states.append(rigid.step(states[-1], u, DT))
    deviations = []
    for factor in (4.0, 16.0, 64.0):
        world = ElasticStepper(_stiff(factor), MODEL, MASSES, SCALING)
        x, worst = X0.copy(), 0.0
        for k, u in enumerate(commands):
            x = world.step(x, u, DT)
            worst = max(worst, float(np.max(np.abs(x - states[k + 1]))))
        deviations.append(worst)
    ratios = np.array(deviations[:-1]) / np.array(deviations[1:])
    # First order: a factor of 4 in EA divides the deviation by 4 (measured 3.8, 4.1).
    assert np.all((ratios > 3.4) & (ratios < 4.8)), (deviations, ratios)
    assert deviations[-1] < 1e-4


def test_a_formation_lifted_as_a_whole_moves_out_of_the_plane_as_hill_says():
    z0 = 10.0  # m, every satellite: the tethers stay parallel to the plane
    world = ElasticStepper(ElasticSettings(out_of_plane_m=(z0,) * 3), MODEL, MASSES, SCALING)
    x = X0.copy()
    for k in range(1, 301):
        u = np.asarray(MODEL.equilibrium_tensions(x)[0]).ravel()
        x = world.step(x, u, DT)
        r, _ = world.satellites()
        expected = z0 * math.cos(k * DT)
        np.testing.assert_allclose(SCALING.to_metres(r[:, 2]), expected, rtol=1e-8,
                                   atol=1e-9)
    assert world.extremes()['out_of_plane_max_m'] == pytest.approx(z0, rel=1e-6)


def test_the_sensor_sees_the_start_state_and_the_lines_pull_as_the_model_holds():
    world = ElasticStepper(ElasticSettings(), MODEL, MASSES, SCALING)
    world.start(X0)
    x, lengths, rates = world.planar_view()
    np.testing.assert_allclose(x, X0, rtol=1e-12, atol=1e-12)
    lam, dlam = MODEL.length_state(X0)
    np.testing.assert_allclose(lengths, lam, rtol=1e-12)
    np.testing.assert_allclose(rates, dlam, atol=1e-12)
    # Stretched to the model's equilibrium tensions: EA eps = T, off the plane too (where
    # the distances are longer than the model's lengths).
    u0 = np.asarray(MODEL.equilibrium_tensions(X0)[0]).ravel()
    np.testing.assert_allclose(world.stretch() * 1e5 / SCALING.tension_unit_n, u0,
                               rtol=1e-9)
    tilted = ElasticStepper(ElasticSettings(out_of_plane_m=(20.0, 0.0, -20.0)), MODEL,
                            MASSES, SCALING)
    tilted.start(X0)
    np.testing.assert_allclose(tilted.stretch() * 1e5 / SCALING.tension_unit_n, u0,
                               rtol=1e-9)
    assert np.all(tilted.planar_view()[1] > lengths)


@pytest.mark.parametrize('kwargs, reason', [
    ({'stiffness_n': (1e5, 0.0, 1e5)}, 'elastic stiffness_n'),
    ({'elements': 0}, 'elastic elements'),
    ({'elements': 3, 'tether_mass_kg': (7.0, 0.0, 7.0)}, 'several elements'),
    ({'tension_time_s': 0.0}, 'winch tension_time'),
    ({'out_of_plane_m': (1.0, 2.0)}, 'elastic out_of_plane_m'),
])
def test_bad_elastic_settings_are_refused_by_name(kwargs, reason):
    with pytest.raises(ValueError, match=reason):
        ElasticSettings(**kwargs)


def test_the_elastic_world_has_its_own_lag():
    with pytest.raises(ValueError, match='truth.tension_lag_s'):
        TruthSettings(tension_lag_s=(5.0, 5.0, 5.0), elastic=ElasticSettings())
