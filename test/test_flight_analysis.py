"""Plan-versus-flown analysis: boundary errors against the model geometry, deviation."""

from __future__ import annotations

import numpy as np
import pytest
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.scaling import Scaling
from tether_formation.dynamics.state import state_from_boundary
from tether_formation.planning.problem import Boundary
from tether_formation.report.flight_data import Flight, Trajectory
from tether_formation.report.flight_report import analyse

SCALING = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)


def test_boundary_errors_against_the_model_geometry():
    model = FormationModel.from_masses((100.0, 120.0, 80.0))
    x = state_from_boundary([-100.0, 2.0, 2.1, 0.8, 1.1, 0.01, -0.02], theta_1=0.4)
    # Tether 3 measured on the model's own positions of the satellites.
    lam3 = float(np.asarray(model.lengths(x)[0]).ravel()[2])
    exact = Boundary.from_vector([-100.0, 2.0, 2.1, 0.8, 1.1, 0.01, -0.02])
    assert max(exact.errors(x).values()) < 1e-12
    shape = Boundary.from_vector([None, 2.0, None, 0.8, 1.1, None, None], lambda_3=lam3)
    assert set(shape.errors(x)) == {'spin_rate_1', 'length_1', 'length_2', 'lambda_3'}
    assert shape.errors(x)['lambda_3'] < 1e-12
    off = Boundary.from_vector([-99.0, 1.9, 2.1, 0.8, 1.0, 0.01, -0.02], lambda_3=None)
    errors = off.errors(x)
    assert errors['theta_rel_deg'] == pytest.approx(1.0, abs=1e-9)
    assert errors['spin_rate_1'] == pytest.approx(0.1, abs=1e-12)
    assert errors['length_2'] == pytest.approx(0.1, abs=1e-12)
    assert Boundary.from_dict(off.as_dict()) == off


def _trajectory(times, states):
    k = len(times)
    return Trajectory(np.asarray(times), states, np.ones((3, k)), np.ones((3, k)),
                      np.zeros((3, k)))


def test_deviation_and_boundary_error_of_a_synthetic_flight():
    # States linear in time, so that interpolating the plan is exact; the flight carries
    # a known offset in theta_2' and starts 3.0 tau late on its own clock.
    def states(t):
        t = np.asarray(t)
        return np.vstack([0.1 * t, 0.1 * t - 2.0, 1.0 + 0 * t, 1.0 + 0 * t, 2.0 + 0 * t,
                          2.0 + 0 * t, 0 * t, 0 * t])
    t_plan = np.linspace(0.0, 6.0, 61)
    t_flown = np.linspace(0.0, 8.0, 801)
    flown_states = states(t_flown)
    flown_states[5] += 1e-3
    flight = Flight(_trajectory(t_flown + 3.0, flown_states), _trajectory(t_plan, states(t_plan)),
                    3.0, 1)
    end = Boundary.from_vector([None, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0])
    result = analyse(flight, end, SCALING)
    dev = result['max_deviation_from_plan']
    assert dev['max'] == pytest.approx(1e-3, rel=1e-9)
    assert dev['worst'] == "theta_2'"
    assert max(dev['components'][:5]) < 1e-12
    be = result['boundary_error']
    assert be['at_plan_end']['spin_rate_2'] == pytest.approx(1e-3, rel=1e-9)
    assert be['plan_end_time_s'] == pytest.approx(SCALING.to_seconds(9.0))
    assert be['run_end_time_s'] == pytest.approx(SCALING.to_seconds(11.0))
