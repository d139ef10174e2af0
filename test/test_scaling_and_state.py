"""Units and coordinate maps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.scaling import orbit_rate, Scaling
from tether_formation.dynamics.state import (
    boundary_from_state, joint_arrays, lambda_3, state_from_boundary, state_from_joint_arrays,
    theta_rel_for_lambda_3, wrap_angle,
)


def test_orbit_rate_at_500_km_matches_spec():
    w = orbit_rate(500.0)
    assert w == pytest.approx(1.1068e-3, rel=5e-5)
    assert 2 * math.pi / w / 60.0 == pytest.approx(94.6, abs=0.05)
    # One unit of nondimensional length rate is 1.107 m/s per km of L.
    assert Scaling.create([1.0, 1.0, 1.0], 500.0, 1000.0).length_rate_unit_m_s == \
        pytest.approx(1.107, abs=5e-4)


def test_orbit_rate_is_keplerian():
    # Independent: w^2 R^3 = mu for two altitudes.
    for alt in (300.0, 35786.0):
        r_m = (6378.137 + alt) * 1e3
        assert orbit_rate(alt) ** 2 * r_m ** 3 == pytest.approx(3.986004418e14, rel=1e-12)


def test_si_round_trips():
    s = Scaling.create([80.0, 100.0, 120.0], 650.0, 5000.0)
    values = np.array([0.0, 0.37, 1.0, 12.5])
    for fwd, back in ((s.to_seconds, s.to_tau), (s.to_metres, s.to_lambda),
                      (s.to_metres_per_second, s.to_lambda_rate),
                      (s.to_rad_per_second, s.to_theta_rate), (s.to_newtons, s.to_u)):
        np.testing.assert_allclose(back(fwd(values)), values, rtol=1e-15)
    assert s.tension_unit_n == pytest.approx(300.0 * s.rate ** 2 * 5000.0)
    assert s.to_seconds(2 * math.pi) == pytest.approx(s.orbit_period_s)


@pytest.mark.parametrize('bad, match', [
    ({'masses_kg': (1.0, -1.0, 1.0)}, 'masses_kg'),
    ({'masses_kg': (1.0, 1.0)}, 'masses_kg'),
    ({'reference_length_m': 0.0}, 'reference_length_m'),
    ({'reference_length_m': float('nan')}, 'reference_length_m'),
    ({'altitude_km': -7000.0}, 'altitude_km'),
])
def test_scaling_rejects_bad_values(bad, match):
    args = {'masses_kg': (1.0, 1.0, 1.0), 'altitude_km': 500.0, 'reference_length_m': 1.0}
    args.update(bad)
    with pytest.raises(ValueError, match=match):
        Scaling.create(**args)


def test_boundary_and_joint_round_trips():
    model = FormationModel([2.0, 1.0, 1.0])
    scaling = Scaling.create([200.0, 100.0, 100.0], 500.0, 10000.0)
    b = np.array([-120.0, 2.0, 2.5, 0.7, 0.9, 0.1, -0.2])
    x = state_from_boundary(b, 0.3)
    np.testing.assert_allclose(boundary_from_state(x), b, atol=1e-12)
    pos, vel = joint_arrays(x, model, scaling)
    assert pos[4] == pytest.approx(scaling.to_metres(lambda_3(0.7, 0.9, math.radians(-120))))
    np.testing.assert_allclose(state_from_joint_arrays(pos, vel, scaling), x, atol=1e-13)


def test_law_of_cosines_helpers():
    rel = theta_rel_for_lambda_3(1.0, 1.0, 1.5)
    assert -math.pi < rel < 0.0
    assert lambda_3(1.0, 1.0, rel) == pytest.approx(1.5)
    assert lambda_3(1.0, 1.0, math.radians(-120.0)) == pytest.approx(1.0)
    with pytest.raises(ValueError, match='cannot close'):
        theta_rel_for_lambda_3(1.0, 1.0, 2.5)
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)


def test_joint_order_finds_each_wanted_name_and_leaves_out_an_optional_one():
    from tether_formation.dynamics.state import joint_order
    names = ['tether_2', 'theta_2', 'tether_1', 'theta_1']
    wanted = ('theta_1', 'theta_2', 'tether_1', 'tether_2', 'tether_3')
    assert joint_order(names, wanted, wanted[:4]) == [3, 1, 2, 0, None]
    # Allowed extra names are skipped, not counted.
    assert joint_order(['x', 'tether_3', 'tether_1', 'tether_2'], wanted[2:],
                       others=True) == [2, 3, 1]


@pytest.mark.parametrize('names, kwargs, reason', [
    ([], {}, 'state has no joint names; expected exactly the names'),
    (['tether_1', 'boom', 'tether_3'], {}, "unknown joint names ['boom']"),
    (['tether_1', 'tether_1', 'tether_2'], {}, 'duplicate joint names'),
    (['tether_1', 'tether_3'], {}, "missing joint names ['tether_2']"),
    (['tether_1', 'tether_3', 'tether_3'], {'others': True}, 'duplicate joint names'),
    (['tether_2'], {'required': ('tether_1',)},
     "missing joint names ['tether_1']; expected the names ['tether_1'], "
     "optionally ['tether_2', 'tether_3']"),
    (['boom', 'tether_2'], {'others': True},
     "missing joint names ['tether_1', 'tether_3']; expected each of"),
])
def test_joint_order_names_the_reason(names, kwargs, reason):
    from tether_formation.dynamics.state import joint_order, JointNameError
    with pytest.raises(JointNameError) as err:
        joint_order(names, ('tether_1', 'tether_2', 'tether_3'), what='state', **kwargs)
    assert reason in str(err.value)


@pytest.mark.ros
def test_tension_names_order_maps_each_value_to_its_tether():
    from tether_formation.ros.common import tension_names_order
    values = np.array([30.0, 10.0, 20.0])  # for tether_3, tether_1, tether_2
    order = tension_names_order(['tether_3', 'tether_1', 'tether_2'])
    tensions = np.empty(3)
    tensions[order] = values
    np.testing.assert_array_equal(tensions, [10.0, 20.0, 30.0])
    with pytest.raises(ValueError, match='expected exactly the names'):
        tension_names_order(['tether_1', 'tether_2'])
