"""The sweep's table: units, peaks and target errors of one row."""

from __future__ import annotations

import pytest
from tether_formation.tools.sweep import case_row, markdown


def test_sweep_row_units_peaks_and_target_errors():
    plan = {
        'status': 'converged', 'cost': 8.6, 'orbits': 1.0,
        'parameters': {'masses_kg': [100.0] * 3, 'altitude_km': 500.0,
                       'reference_length_m': 10000.0, 'maneuver': 'deploy',
                       'spin_rate': 2.0},
        'end_conditions': {'vector': [-120.0, 2.0, 2.0, 1.0, 0.5, 0.0, 0.0]},
        'end_state': {'boundary': [-120.0, 2.0, 2.0, 1.0, 0.5, 0.0, 0.0]},
        'lengths': {'min': [0.1] * 3, 'max': [1.1, 0.6, 1.5]},
        'length_rates': {'min': [-0.2, -0.5, -0.1], 'max': [0.4, 0.3, 0.2]},
        'validation': {'max_state_error': 1e-3},
        'validation_eq22': {'max_state_error': 2e-3},
        'optima': [{'cost': 8.6, 'starts': 3}, {'cost': 9.1, 'starts': 1}],
        'n_intervals': 130, 'collocation_error': {'max': 7.5e-5}, 'total_time_s': 12.34,
    }
    errors = {'theta_rel_deg': 0.3, 'spin_rate_1': 0.02, 'spin_rate_2': 0.01,
              'length_1': 4e-3, 'length_2': 1e-3}
    flight = {'run_state': 'finished', 'max_deviation_from_plan': {'max': 0.05},
              'boundary_error': {'max_at_plan_end': 0.02, 'max_at_run_end': 0.01,
                                 'at_plan_end': errors, 'at_run_end': errors}}
    row = case_row('deploy_s2_o1', plan, {'flight_lqr_mismatch': flight})
    # Peak lengths in L, the deployed length, for both directions.
    assert row['peak_length_3'] == pytest.approx(1.5)
    assert row['peak_length_2'] == pytest.approx(0.6)
    # doc/model.md: one unit of length rate is 1.107 m/s per km of L at 500 km.
    assert row['peak_reel_rate_m_s'] == pytest.approx(0.5 * 10.0 * 1.107, rel=1e-3)
    assert row['flight_lqr_mismatch_spin_run_end'] == pytest.approx(0.02 / 2.0)
    assert row['flight_lqr_mismatch_length_run_end'] == pytest.approx(4e-3)
    assert row['flight_lqr_mismatch_angle_deg_plan_end'] == pytest.approx(0.3)
    assert '1.00 %, 4.0e-03, 0.30' in markdown([row])
    # The search's distinct optima, the final grid and its collocation error estimate.
    assert '| deploy_s2_o1 | 8.6 | 2 | 1.100/0.600/1.500 |' in markdown([row])
    assert '| 130 | 7.5e-05 | 0.001 | 0.002 | 12.3 | converged |' in markdown([row])
    # The sweep's planning wall time: its cases' times to a validated plan, summed.
    assert 'one after the other, each searching on every core: 25 s.' in markdown([row, row])
