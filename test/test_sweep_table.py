"""The sweep's table: every number it prints is the one in the sweep's JSON results.

A sweep directory is written as the sweep leaves it (each case's plan.json, each flight's
log and summary.json); ``table`` must print in sweep.md and sweep.csv what those files
hold, converted where the table says so, to the precision it prints. The format of the
cells is checked on its own.
"""

from __future__ import annotations

import csv
import math
import os

import pytest
from tether_formation.records.json_file import write_json
from tether_formation.tools.sweep import case_row, cases, flight_name, markdown, table

NAN = math.nan
DEPLOY_CASE, RETRIEVE_CASE, UNPLANNED_CASE = [c[0] for c in cases()[:3]]
# doc/model.md: one unit of length rate is 1.107 m/s per km of L at 500 km.
METRES_PER_SECOND_PER_UNIT_PER_KM = 1.107


def _plan(cost: float, spin: float, rate_peak: float, grid: int, seconds: float) -> dict:
    return {
        'status': 'converged', 'cost': cost, 'orbits': 1.0,
        'parameters': {'masses_kg': [100.0] * 3, 'altitude_km': 500.0,
                       'reference_length_m': 10000.0, 'maneuver': 'deploy',
                       'spin_rate': spin},
        'end_conditions': {'vector': [-120.0, spin, spin, 1.0, 0.5, 0.0, 0.0]},
        'end_state': {'boundary': [-120.0, spin, spin, 1.0, 0.5, 0.0, 0.0]},
        'lengths': {'min': [0.1] * 3, 'max': [1.1, 0.6, 1.5]},
        'length_rates': {'min': [-0.2, -rate_peak, -0.1], 'max': [0.4, 0.3, 0.2]},
        'validation': {'max_state_error': 1.234e-3},
        'validation_eq22': {'max_state_error': 2.5e-3},
        'optima': [{'cost': cost, 'starts': 3}, {'cost': cost + 0.5, 'starts': 1}],
        'n_intervals': grid, 'collocation_error': {'max': 7.5e-5}, 'total_time_s': seconds,
    }


def _flight(spin: float, scale: float) -> dict:
    errors = {'theta_rel_deg': 0.3 * scale, 'spin_rate_1': 0.02 * scale * spin / 2.0,
              'spin_rate_2': 0.01 * scale, 'length_1': 4e-3 * scale, 'length_2': 1e-3}
    return {'run_state': 'finished', 'max_deviation_from_plan': {'max': 0.05 * scale},
            'boundary_error': {'max_at_plan_end': 0.02 * scale, 'max_at_run_end': 0.01 * scale,
                               'at_plan_end': errors, 'at_run_end': errors}}


def _elastic_flight(spin: float, scale: float, halted: bool) -> dict:
    summary = _flight(spin, scale)
    if halted:
        summary.update(run_state='halted', sim_time_s=440.0)
    summary['node_reports'] = {'/simulator': {
        'elastic.strain_max': f'{5.1e-5 * scale:.8e}', 'elastic.slack_periods': '3',
        'elastic.lateral_max_m': '0', 'elastic.out_of_plane_max_m': f'{31.4 * scale:.8e}'}}
    return summary


PLANS = {DEPLOY_CASE: _plan(8.61234, 2.0, 0.5, 130, 12.34),
         RETRIEVE_CASE: _plan(12.3456, 2.0, 0.7, 200, 20.07)}
FLIGHTS = {'flight_lqr': 1.0, 'flight_none': 3.0, 'flight_lqr_mismatch': 2.0}


@pytest.fixture(scope='module')
def sweep(tmp_path_factory):
    """Write a sweep directory (two cases planned and flown, one not); read its tables."""
    out = str(tmp_path_factory.mktemp('sweep'))
    for case, plan in PLANS.items():
        write_json(os.path.join(out, case, 'plan.json'), plan)
        for flight, scale in FLIGHTS.items():
            with open(os.path.join(out, case, f'{flight}.log'), 'w', encoding='utf-8'):
                pass
            write_json(os.path.join(out, case, flight, 'summary.json'),
                       _flight(plan['parameters']['spin_rate'], scale))
        # In the elastic world (a tagged flight): finished in one case, halted in the other.
        with open(os.path.join(out, case, 'flight_lqr_elastic.log'), 'w', encoding='utf-8'):
            pass
        write_json(os.path.join(out, case, 'flight_lqr_elastic', 'summary.json'),
                   _elastic_flight(plan['parameters']['spin_rate'], 1.5,
                                   halted=case == RETRIEVE_CASE))
    # A flight that wrote no summary is a failed one.
    with open(os.path.join(out, RETRIEVE_CASE, 'flight_lqr_replan.log'), 'w',
              encoding='utf-8'):
        pass
    table(out)
    with open(os.path.join(out, 'sweep.md'), encoding='utf-8') as f:
        text = f.read()
    with open(os.path.join(out, 'sweep.csv'), newline='', encoding='utf-8') as f:
        rows = {r['case']: r for r in csv.DictReader(f)}
    return _tables(text), text, rows


def _tables(text: str) -> list[list[dict[str, str]]]:
    """Return the Markdown tables of ``text``, each a list of rows keyed by the header."""
    tables, lines = [], text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith('| ') and i + 1 < len(lines) and lines[i + 1].startswith('|---'):
            header = [c.strip() for c in line.strip('|').split('|')]
            body = []
            for row in lines[i + 2:]:
                if not row.startswith('|'):
                    break
                body.append(dict(zip(header, (c.strip() for c in row.strip('|').split('|')))))
            tables.append(body)
    return tables


def _close(cell: str, value: float, digits: int) -> bool:
    """Whether a cell printed with ``digits`` significant digits shows ``value``."""
    return float(cell) == pytest.approx(value, rel=0.51 * 10.0 ** (1 - digits))


def _decimals(cell: str, value: float, places: int) -> bool:
    """Whether a cell printed with ``places`` decimals shows ``value``."""
    return abs(float(cell) - value) <= 0.51 * 10.0 ** -places


def test_the_plan_table_prints_each_plans_numbers(sweep):
    (plans, *_), text, _ = sweep
    by_case = {r['case']: r for r in plans}
    assert [r['case'] for r in plans] == [c[0] for c in cases()]  # every case, in order
    for case, plan in PLANS.items():
        row = by_case[case]
        assert _close(row['cost'], plan['cost'], 5)
        assert int(row['optima']) == len(plan['optima'])
        assert [float(v) for v in row['peak length 1/2/3'].split('/')] == pytest.approx(
            plan['lengths']['max'], abs=5e-4)
        for j, column in ((0, "Lambda_1' range"), (1, "Lambda_2' range")):
            low, high = (float(v) for v in row[column].split(' .. '))
            assert low == pytest.approx(plan['length_rates']['min'][j], abs=5e-4)
            assert high == pytest.approx(plan['length_rates']['max'][j], abs=5e-4)
        peak = max(abs(v) for v in plan['length_rates']['min'] + plan['length_rates']['max'])
        km = plan['parameters']['reference_length_m'] / 1000.0
        assert float(row['peak reel rate m/s']) == pytest.approx(
            peak * km * METRES_PER_SECOND_PER_UNIT_PER_KM, rel=2e-3)
        assert int(row['grid']) == plan['n_intervals']
        assert _close(row['collocation error'], plan['collocation_error']['max'], 3)
        assert _close(row['validation lqr'], plan['validation']['max_state_error'], 3)
        assert _close(row['validation Eq. 22'], plan['validation_eq22']['max_state_error'], 3)
        assert _decimals(row['plan s'], plan['total_time_s'], 1)
        assert row['status'] == plan['status']
    # A case without a plan says so and prints no numbers.
    assert by_case[UNPLANNED_CASE]['status'] == 'not planned'
    assert by_case[UNPLANNED_CASE]['cost'] == '-'
    # The planning wall time: the planned cases' times to a validated plan, summed.
    total = sum(p['total_time_s'] for p in PLANS.values())
    assert f'Planning wall time of the {len(PLANS)} cases, one after the other, each ' \
        f'searching on every core: {total:.0f} s.' in text


def test_the_flight_tables_print_each_flights_errors(sweep):
    (_, nominal, mismatched, _), _, _ = sweep
    nominal = {r['case']: r for r in nominal}
    mismatched = {r['case']: r for r in mismatched}
    for case, plan in PLANS.items():
        spin = plan['parameters']['spin_rate']
        for flight in ('flight_lqr', 'flight_none'):
            summary = _flight(spin, FLIGHTS[flight])
            be = summary['boundary_error']
            label = flight[len('flight_'):]
            row = nominal[case]
            assert _close(row[f'{label}: deviation'],
                          summary['max_deviation_from_plan']['max'], 3)
            assert _close(row[f'{label}: end of plan'], be['max_at_plan_end'], 3)
            assert _close(row[f'{label}: end of run'], be['max_at_run_end'], 3)
        # The mismatched flight: the spin error relative to the target (in %), the
        # largest length error and the relative angle, as the sweep's row has them.
        summary = _flight(spin, FLIGHTS['flight_lqr_mismatch'])
        for where in ('plan', 'run'):
            errors = summary['boundary_error'][f'at_{where}_end']
            cell = mismatched[case][f'lqr: spin, length, angle ({where} end)']
            spin_cell, length_cell, angle_cell = (c.strip() for c in cell.split(','))
            relative = max(errors['spin_rate_1'], errors['spin_rate_2']) / spin
            assert spin_cell.endswith(' %')
            assert _decimals(spin_cell[:-2], 100.0 * relative, 2)
            assert _close(length_cell, max(errors['length_1'], errors['length_2']), 2)
            assert _decimals(angle_cell, errors['theta_rel_deg'], 2)
    # The flight that left no summary failed; the cases that were not flown have none.
    assert nominal[RETRIEVE_CASE]['lqr_replan: deviation'] == 'failed'
    assert nominal[DEPLOY_CASE]['lqr_replan: deviation'] == '-'
    assert nominal[UNPLANNED_CASE]['lqr: deviation'] == '-'


def test_the_elastic_table_prints_each_flights_extremes(sweep):
    (_, nominal, _, elastic), _, rows = sweep
    assert all('lqr_elastic: deviation' not in r for r in nominal)
    by_case = {r['case']: r for r in elastic if r['flight'] == 'lqr_elastic'}
    assert set(by_case) == set(PLANS)
    for case, plan in PLANS.items():
        summary = _elastic_flight(plan['parameters']['spin_rate'], 1.5, case == RETRIEVE_CASE)
        row, world = by_case[case], summary['node_reports']['/simulator']
        assert _close(row['deviation'], summary['max_deviation_from_plan']['max'], 3)
        assert _close(row['strain'], float(world['elastic.strain_max']), 2)
        assert _close(row['out of plane m'], float(world['elastic.out_of_plane_max_m']), 3)
        assert row['slack periods'] == '3' and row['lateral m'] == '0'
        assert float(rows[case]['flight_lqr_elastic_strain_max']) == float(
            world['elastic.strain_max'])
    assert by_case[DEPLOY_CASE]['ended'] == 'finished'
    assert _close(by_case[DEPLOY_CASE]['end of plan'],
                  _flight(2.0, 1.5)['boundary_error']['max_at_plan_end'], 3)
    assert by_case[RETRIEVE_CASE]['ended'] == 'halted at 440 s'
    assert by_case[RETRIEVE_CASE]['end of plan'] == '-'


def test_the_csv_holds_the_same_numbers_unrounded(sweep):
    _, _, rows = sweep
    for case, plan in PLANS.items():
        row = rows[case]
        assert float(row['cost']) == plan['cost']
        assert float(row['validation_error']) == plan['validation']['max_state_error']
        assert int(row['n_intervals']) == plan['n_intervals']
        summary = _flight(plan['parameters']['spin_rate'], FLIGHTS['flight_lqr'])
        assert float(row['flight_lqr_deviation']) == summary['max_deviation_from_plan']['max']
        assert row['flight_lqr_status'] == 'finished'
    assert rows[UNPLANNED_CASE]['status'] == 'not planned'
    assert float(rows[DEPLOY_CASE]['rate_min_3']) == PLANS[DEPLOY_CASE]['length_rates']['min'][2]


def test_cell_format():
    """The format alone: widths, units and the separators of the compound cells."""
    plan = PLANS[DEPLOY_CASE]
    row = case_row(DEPLOY_CASE, plan, {flight_name('lqr', True): _flight(2.0, 1.0)})
    text = markdown([row])
    assert f'| {DEPLOY_CASE} | 8.6123 | 2 | 1.100/0.600/1.500 | -0.200 .. 0.400 | ' \
        '-0.500 .. 0.300 | 5.53 | 130 | 7.5e-05 | 0.00123 | 0.0025 | 12.3 | - | - | ' \
        'converged |' in text
    # The cheapest converged plain search goes beside the planner's cost; a failed one
    # (nan) is no optimum.
    searches = {'default': {'cost': 8.70001}, 'adaptive': {'cost': 8.61}, 'x': {'cost': NAN}}
    row = case_row(DEPLOY_CASE, plan, {}, searches)
    assert (row['baseline_kind'], row['baseline_cost']) == ('adaptive', 8.61)
    assert row['cost_over_baseline'] == pytest.approx((plan['cost'] - 8.61) / 8.61,
                                                      rel=1e-12)
    assert '| 12.3 | 8.61 | 0.00027 | converged |' in markdown([row])
    # A refined plan is compared on the case's grid: its validated candidate's cost there.
    refined = {**plan, 'refined_candidates': [
        {'cost': 8.65, 'validated': False}, {'cost': 8.6109, 'validated': True},
        {'cost': 8.7}]}
    row = case_row(DEPLOY_CASE, refined, {}, searches)
    assert row['cost_on_case_grid'] == 8.6109
    assert row['cost_over_baseline'] == pytest.approx(0.0009 / 8.61, rel=1e-9)
    assert '| 1.00 %, 4.0e-03, 0.30 | 1.00 %, 4.0e-03, 0.30 |' in text
