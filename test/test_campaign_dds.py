"""campaign.sh --dds: a sample flown through the nodes over DDS repeats its offline flight."""

from __future__ import annotations

import csv
import json
import os
import subprocess

from process_helpers import next_domain
import pytest
from tether_formation.dynamics.model import STATE_NAMES
from tether_formation.tools.campaign_dds import AGREEMENT, compare, final_state

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEPLOY = os.path.join(ROOT, 'config', 'deploy.yaml')
pytestmark = pytest.mark.integration


def test_offline_and_dds_flights_of_a_dispersed_sample_agree(tmp_path):
    """Every dispersion on at once: masses, actuation errors and lags, noise, start, sensors.

    The eccentric orbit, which excludes a lag, is not flown here; the law is the model's
    (the estimator over DDS is the next test's).
    """
    out = tmp_path / 'campaign'
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()))
    run = subprocess.run(
        [os.path.join(ROOT, 'scripts', 'campaign.sh'), DEPLOY, '--samples', '1', '--dds', '1',
         '--modes', 'none,lqr', '--workers', '1', '--out', str(out),
         'mass_sigma:=0.02', 'tension_scale_sigma:=0.02',
         'tension_bias_sigma_n:=0.05', 'tension_noise:=0.01', 'tension_lag_s:=5.0',
         'tension_lag_sigma:=0.2', 'initial_angle_sigma_deg:=0.2',
         'initial_length_sigma:=1e-3', 'angle_noise_deg:=0.005', 'length_noise_m:=0.5',
         'estimator:=false', 'guard:=false'],
        env=env, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    flights = {c['mode']: c for c in summary['dds']['flights']}
    assert summary['dds']['all_agree'] and set(flights) == {'none', 'lqr'}
    for mode, flight in flights.items():
        assert flight['max_state_difference'] <= AGREEMENT, (mode, flight)
        assert abs(flight['spin_rate_error_dds'] - flight['spin_rate_error_offline']) < 1e-6
    assert 'Offline flights against the nodes over DDS' in (out / 'report.md').read_text()
    # The comparison can fail: the other mode's DDS flight is not this mode's offline one.
    with open(out / 'rows.csv', encoding='utf-8') as f:
        header, *lines = [line.rstrip('\n').split(',') for line in f]
    rows = {r['mode']: r for r in (dict(zip(header, line)) for line in lines)}
    offline_lqr = {k: float(v) for k, v in rows['lqr'].items() if k.startswith('end_')
                   or k.endswith('_error') or k == 'angle_error_deg'}
    dds_none = json.loads((out / 'dds' / 'none_0' / 'summary.json').read_text())
    crossed = {'sample': 0, 'mode': 'none', 'exit_status': 0,
               'spin_rate_error': 0.0, 'length_error': 0.0, 'angle_error_deg': 0.0,
               **{f'end_{n}': v for n, v in zip(STATE_NAMES, final_state(dds_none))}}
    assert not compare(offline_lqr, crossed)['agrees']


def test_a_sample_flown_with_the_estimator_estimates_the_same_world_over_dds(tmp_path):
    """The controller's estimator over DDS: the recorder's last estimate is the offline one."""
    out = tmp_path / 'estimated'
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()))
    run = subprocess.run(
        [os.path.join(ROOT, 'scripts', 'campaign.sh'), DEPLOY, '--samples', '1', '--dds', '1',
         '--modes', 'lqr', '--workers', '1', '--out', str(out), 'estimator:=true',
         'mass_sigma:=0.02', 'tension_scale_sigma:=0.02', 'tension_noise:=0.01',
         'angle_noise_deg:=0.005', 'length_noise_m:=0.5'],
        env=env, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    [flight] = summary['dds']['flights']
    assert flight['agrees'] and flight['max_state_difference'] <= AGREEMENT, flight
    assert flight['max_mass_estimate_difference_kg'] < 1e-6, flight
    recorded = json.loads((out / 'dds' / 'lqr_0' / 'summary.json').read_text())
    estimate = recorded['estimate']
    # Every state's estimate went out (the recorder's depth of one may drop some while it
    # is busy); the one it kept last is that of the last state.
    assert recorded['bag']['messages']['/formation/world_estimate'] > 0
    assert estimate['updates'] >= recorded['steps'] - 1
    with open(out / 'rows.csv', encoding='utf-8') as f:
        [row] = list(csv.DictReader(f))
    assert row['status'] == 'met', row
    drawn = [float(row[f'mass_{k}_kg']) for k in (1, 2, 3)]
    # The estimated fractions of the drawn masses (the total is taken as configured).
    total = sum(estimate[f'mass_{k}_kg'] for k in (1, 2, 3))
    for k, mass in enumerate(drawn, 1):
        assert abs(estimate[f'mass_{k}_kg'] * sum(drawn) / total - mass) < 0.5
