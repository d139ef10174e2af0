"""The parametric study of the maneuvers: ``scripts/sweep.sh`` runs this module.

``python -m tether_formation.tools.sweep plan OUT [--config-dir DIR]`` plans every case
(deploy and retrieve at 2, 5 and 8 rev/orbit over one and two orbits, the spin-up and the
despin) into ``OUT/<case>/plan.json``, the search on every core.
``python -m tether_formation.tools.sweep fly OUT [--modes none,lqr,lqr_replan]
[--mismatch]`` flies each planned case over DDS (``scripts/run_maneuver.sh``, one at a
time: a lockstep flight keeps both cores busy) once per mode (``lqr_replan``: lqr with
the planner replanning from the measured state), into
``OUT/<case>/<flight>/`` (``flight_lqr``, ``flight_none_mismatch``, ...); ``--mismatch``
gives the simulator masses of 105, 100 and 95 kg while the planner and the controller
assume 100 kg each. ``python -m tether_formation.tools.sweep table OUT`` collects the
plans and the flights into ``OUT/sweep.csv`` and ``OUT/sweep.md``;
``python -m tether_formation.tools.sweep figure OUT --case deploy_s8_o1`` draws the
planned and flown spin rates of one case, every flight of it in one figure.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
import subprocess
import sys
import time
from typing import Sequence

from ..control.law_settings import FEEDBACK_MODES
from ..dynamics.geometry import lambda_3
from ..dynamics.scaling import Scaling
from ..planning.plan_export import plan_record
from ..planning.planner import Planner
from ..planning.settings import problem_and_settings
from ..records.json_file import read_json, write_json
from ..report.figures import spin_rate_comparison
from ..report.flight_data import load_flight
from ..schemas.planner import load_planner_values


# The flown modes: the libration-feedback modes, and lqr with replanning.
SWEEP_MODES = (*FEEDBACK_MODES, 'lqr_replan')
# Replanning in the lqr_replan flights: every 0.05 orbit at 500 km, none that would leave
# less than 0.08 orbit (the planner's replan_period_s and replan_min_horizon_s).
REPLAN_PERIOD_S = 285.0
REPLAN_MIN_HORIZON_S = 450.0
SPIN_RATES = (2.0, 5.0, 8.0)
DURATIONS = (1.0, 2.0)
MISMATCH_MASSES = (105.0, 100.0, 95.0)
# The longest wall time of one flight (planning included), s.
FLIGHT_TIMEOUT_S = 1800


# Collocation intervals per orbit of a deployment or retrieval (the files' 100 for one):
# at 8 rev/orbit, 100 intervals over two orbits leave a collocation error of 2e-3 in the
# flights, 200 leave 2e-4.
INTERVALS_PER_ORBIT = 100
# Intervals per orbit of the search's coarse grid (the files' 40 for one). Over two orbits
# at 8 rev/orbit, 40 intervals rank the basins wrongly (the best coarse optimum, 194,
# refines to 51.91); on 80 the best, reached by 7 of 12 starts, refines to 51.41.
COARSE_INTERVALS_PER_ORBIT = 40


def cases() -> list[tuple[str, str, list[str]]]:
    """(name, maneuver file stem, planner overrides) of every case, in table order."""
    out = [(f'{m}_s{spin:g}_o{orbits:g}', m,
            [f'spin_rate:={spin}', f'duration_orbits:={orbits}',
             f'n_intervals:={int(round(INTERVALS_PER_ORBIT * orbits))}',
             f'search.coarse_intervals:={int(round(COARSE_INTERVALS_PER_ORBIT * orbits))}'])
           for m in ('deploy', 'retrieve') for spin in SPIN_RATES for orbits in DURATIONS]
    return out + [('spin_up', 'spin_up', []), ('despin_reshape', 'despin_reshape', [])]


# The paper's law: Eq. 22 alone on the model, whatever the configuration's controller adds.
PAPER_LAW = ['tension_controller:estimator.enabled:=false',
             'tension_controller:guard.enabled:=false']


def mode_overrides(mode: str) -> list[str]:
    """run_maneuver.sh overrides that fly a sweep mode.

    The feedback modes fly the law as configured (config/formation.yaml: with the world
    estimator and the halt guard); ``none`` is the paper's law.
    """
    if mode == 'lqr_replan':
        return ['tension_controller:libration_feedback:=lqr',
                f'planner:replan_period_s:={REPLAN_PERIOD_S}',
                f'planner:replan_min_horizon_s:={REPLAN_MIN_HORIZON_S}']
    return [f'tension_controller:libration_feedback:={mode}'] + (
        PAPER_LAW if mode == 'none' else [])


def flight_name(mode: str, mismatch: bool, tag: str = '') -> str:
    """Directory of one flight of a case (``tag``: of flights with extra overrides)."""
    return f'flight_{mode}' + (f'_{tag}' if tag else '') + ('_mismatch' if mismatch else '')


def plan_all(out: str, config_dir: str) -> int:
    """Plan every case; returns the number that produced no validated plan."""
    failed = 0
    planners: dict = {}
    t0 = time.perf_counter()
    try:
        for name, stem, overrides in cases():
            values = load_planner_values(os.path.join(config_dir, f'{stem}.yaml'), overrides)
            problem, settings = problem_and_settings(values)
            # Each case with a planner of its own settings; cases that share them share it.
            if settings not in planners:
                planners[settings] = Planner(settings)
            result = planners[settings].plan(problem)
            record = plan_record(result, values)
            write_json(os.path.join(out, name, 'plan.json'), record)
            failed += not result.ok
            cost = f"{record['cost']:.5g}" if 'cost' in record else '-'
            print(f'[sweep {time.perf_counter() - t0:6.1f} s] {name}: {result.status}, '
                  f'cost {cost}', flush=True)
    finally:
        for planner in planners.values():
            planner.close()
    return failed


def fly_all(out: str, config_dir: str, modes: Sequence[str], mismatch: bool,
            script: str, only: Sequence[str] = (), extra: Sequence[str] = (),
            tag: str = '') -> int:
    """Fly every validated case (or those named) in each mode; returns the failed count.

    ``extra``: run_maneuver.sh overrides of every flight, which are then named ``tag``.
    """
    failed = 0
    for name, stem, overrides in cases():
        if only and name not in only:
            continue
        plan_path = os.path.join(out, name, 'plan.json')
        if not os.path.exists(plan_path) or read_json(plan_path).get('status') != 'converged':
            print(f'[sweep] {name}: not flown (no validated plan)', flush=True)
            continue
        for mode in modes:
            flight = flight_name(mode, mismatch, tag)
            run_dir = os.path.join(out, name, flight)
            args = [script, os.path.join(config_dir, f'{stem}.yaml'), '--out', run_dir,
                    '--timeout', str(FLIGHT_TIMEOUT_S),
                    *(f'planner:{o}' for o in overrides), *mode_overrides(mode), *extra]
            if mismatch:
                masses = ', '.join(f'{m:.1f}' for m in MISMATCH_MASSES)
                args.append(f'simulator:masses_kg:=[{masses}]')
            t0 = time.perf_counter()
            os.makedirs(run_dir, exist_ok=True)
            with open(os.path.join(out, name, f'{flight}.log'), 'w', encoding='utf-8') as log:
                code = subprocess.run(args, stdout=log, stderr=subprocess.STDOUT).returncode
            summary_path = os.path.join(run_dir, 'summary.json')
            summary = read_json(summary_path) if os.path.exists(summary_path) else {}
            dev = summary.get('max_deviation_from_plan', {}).get('max')
            be = summary.get('boundary_error', {})
            failed += code != 0
            print(f'[sweep] {name} {flight}: exit {code} in {time.perf_counter() - t0:.0f} s; '
                  f'deviation {_cell(dev)}, boundary error {_cell(be.get("max_at_plan_end"))} '
                  f'(plan end) {_cell(be.get("max_at_run_end"))} (run end)', flush=True)
    return failed


def _final_lengths(plan: dict) -> list[float]:
    b = plan['end_state']['boundary']
    return [b[3], b[4], lambda_3(b[3], b[4], math.radians(b[0]))]


def _target_errors(flight: dict, plan: dict, where: str) -> dict[str, float]:
    """Spin (relative), length and relative-angle errors against the end conditions."""
    errors = flight['boundary_error'][f'at_{where}']
    target = plan['end_conditions']['vector']
    spins = [errors[k] / abs(target[i]) for i, k in ((1, 'spin_rate_1'), (2, 'spin_rate_2'))
             if k in errors and target[i]]
    lengths = [errors[k] for k in ('length_1', 'length_2', 'lambda_3') if k in errors]
    return {'spin': max(spins, default=math.nan), 'length': max(lengths, default=math.nan),
            'angle_deg': errors.get('theta_rel_deg', math.nan)}


def _validation_error(record: dict) -> float | str | None:
    """Return a validation's largest state error, or 'halted' for a halted flight."""
    return 'halted' if 'breakdown' in record else record.get('max_state_error')


def case_row(name: str, plan: dict, flights: dict[str, dict],
             baseline: dict | None = None) -> dict[str, object]:
    """One table row: the plan's figures and, per flight, its agreement with the plan.

    ``baseline``: the plain searches of the case (``bench.sweep_baseline``), whose
    cheapest converged cost goes beside the planner's.
    """
    params = plan.get('parameters', {})
    row: dict[str, object] = {'case': name, 'maneuver': params.get('maneuver'),
                              'spin_rate': params.get('spin_rate'),
                              'orbits': plan.get('orbits'), 'status': plan['status']}
    if 'cost' in plan:
        scaling = Scaling.from_parameters(params)
        final = _final_lengths(plan)
        rates = plan['length_rates']
        peak = max(max(abs(v) for v in rates['min']), max(abs(v) for v in rates['max']))
        row.update({
            'cost': plan['cost'],
            # Over the deployed length L for both directions, so mirrored cases read alike.
            **{f'peak_length_{j + 1}': plan['lengths']['max'][j] for j in range(3)},
            **{f'rate_min_{j + 1}': rates['min'][j] for j in range(3)},
            **{f'rate_max_{j + 1}': rates['max'][j] for j in range(3)},
            'final_length': max(final),
            'peak_reel_rate_m_s': float(scaling.to_metres_per_second(peak)),
            'validation_error': _validation_error(plan.get('validation', {})),
            'validation_eq22': _validation_error(plan.get('validation_eq22', {})),
            # Distinct local optima the search reached, the final grid and its error.
            'optima': len(plan['optima']) if 'optima' in plan else None,
            'n_intervals': plan.get('n_intervals'),
            'collocation_error': plan.get('collocation_error', {}).get('max'),
            # Wall time to the validated plan, search included (the cases one at a time,
            # each searching on every core).
            'plan_s': plan.get('total_time_s'),
        })
        found = {k: v for k, v in (baseline or {}).items()
                 if isinstance(v.get('cost'), float) and math.isfinite(v['cost'])}
        if found:
            kind = min(found, key=lambda k: found[k]['cost'])
            # The plain searches solve on the case's grid; so did the planner's validated
            # candidate, before any mesh refinement moved its cost by the grid's error.
            own = next((c['cost'] for c in plan.get('refined_candidates') or []
                        if c.get('validated')), plan['cost'])
            row.update({'baseline_cost': found[kind]['cost'], 'baseline_kind': kind,
                        'cost_on_case_grid': own,
                        'cost_over_baseline': (own - found[kind]['cost'])
                        / abs(found[kind]['cost'])})
    for flight, summary in flights.items():
        if 'max_deviation_from_plan' not in summary:
            row[f'{flight}_status'] = summary.get('run_state', 'failed')
            continue
        be = summary['boundary_error']
        row.update({f'{flight}_status': summary.get('run_state'),
                    f'{flight}_deviation': summary['max_deviation_from_plan']['max'],
                    f'{flight}_be_plan_end': be['max_at_plan_end'],
                    f'{flight}_be_run_end': be['max_at_run_end']})
        for where in ('plan_end', 'run_end'):
            for key, value in _target_errors(summary, plan, where).items():
                row[f'{flight}_{key}_{where}'] = value
        if summary.get('run_state') == 'halted':
            row[f'{flight}_halted_s'] = summary.get('sim_time_s')
        world = summary.get('node_reports', {}).get('/simulator', {})
        for key in ELASTIC_FIELDS:
            if f'elastic.{key}' in world:
                row[f'{flight}_{key}'] = float(world[f'elastic.{key}'])
    return row


PLAN_COLUMNS = ('case', 'maneuver', 'spin_rate', 'orbits', 'status', 'cost',
                'peak_length_1', 'peak_length_2', 'peak_length_3',
                'rate_min_1', 'rate_max_1', 'rate_min_2', 'rate_max_2', 'rate_min_3',
                'rate_max_3', 'peak_reel_rate_m_s', 'validation_error', 'validation_eq22',
                'optima', 'n_intervals', 'collocation_error', 'plan_s', 'baseline_cost',
                'baseline_kind', 'cost_on_case_grid', 'cost_over_baseline')
FLIGHT_FIELDS = ('status', 'deviation', 'be_plan_end', 'be_run_end', 'spin_plan_end',
                 'length_plan_end', 'angle_deg_plan_end', 'spin_run_end', 'length_run_end',
                 'angle_deg_run_end', 'halted_s')
# The elastic world's extremes of a flight (the simulator's elastic.* report).
ELASTIC_FIELDS = ('strain_max', 'slack_periods', 'lateral_max_m', 'out_of_plane_max_m')


def _cell(value, fmt: str = '.3g') -> str:
    if value is None or value == '' or (isinstance(value, float) and math.isnan(value)):
        return '-'
    if isinstance(value, float):
        return f'{value:{fmt}}'
    return str(value)


def _flights_in(rows: list[dict]) -> list[str]:
    found = {k[:-len('_status')] for r in rows for k in r if k.endswith('_status')
             and k != 'status'}
    order = [flight_name(m, mm) for mm in (False, True) for m in SWEEP_MODES]
    return [f for f in order if f in found] + sorted(found - set(order))


def markdown(rows: list[dict]) -> str:
    """Return the sweep tables in markdown: the plans, then the flights by world."""
    out = io.StringIO()
    out.write('Deployment (0.1 L to L) and retrieval (L to 0.1 L) at constant spin, minimum '
              'acceleration, and the two minimum-time maneuvers. Peak length: largest planned '
              'length of each tether, in L (the deployed length) for both directions. '
              'Length-rate ranges in w L. Optima: distinct local optima the search reached. '
              'Grid: final intervals; collocation error: the largest estimate of an '
              'interval. Validation: largest state error of the '
              "planner's flight with the libration feedback (lqr) and with Eq. 22 alone "
              '(halted: the flight broke down before its end). '
              'Plan s: wall time to the validated plan, search included. '
              'Plain search: the cheapest optimum of the plain multistart searches on the '
              "case's grid (bench.sweep_baseline; which one in the CSV), and the planner's "
              'cost on that grid (before mesh refinement) less it, relative to it '
              '(negative: the planner is cheaper).\n\n')
    header = ['case', 'cost', 'optima', 'peak length 1/2/3', "Lambda_1' range",
              "Lambda_2' range", 'peak reel rate m/s', 'grid', 'collocation error',
              'validation lqr', 'validation Eq. 22', 'plan s', 'plain search',
              'planner - plain', 'status']
    out.write('| ' + ' | '.join(header) + ' |\n|' + '---|' * len(header) + '\n')
    for r in rows:
        if 'cost' in r:
            peaks = '/'.join(f"{r[f'peak_length_{j}']:.3f}" for j in (1, 2, 3))
            ranges = [f"{r[f'rate_min_{j}']:.3f} .. {r[f'rate_max_{j}']:.3f}" for j in (1, 2)]
            cells = [r['case'], f"{r['cost']:.5g}", _cell(r.get('optima')), peaks, *ranges,
                     f"{r['peak_reel_rate_m_s']:.2f}", _cell(r.get('n_intervals')),
                     _cell(r.get('collocation_error')), _cell(r['validation_error']),
                     _cell(r['validation_eq22']), _cell(r.get('plan_s'), '.1f'),
                     _cell(r.get('baseline_cost'), '.6g'),
                     _cell(r.get('cost_over_baseline'), '.2g'), r['status']]
        else:
            cells = [r['case'], *['-'] * (len(header) - 2), r['status']]
        out.write('| ' + ' | '.join(str(c) for c in cells) + ' |\n')
    planned = [r['plan_s'] for r in rows if r.get('plan_s') is not None]
    if planned:
        out.write(f'\nPlanning wall time of the {len(planned)} cases, one after the other, each '
                  f'searching on every core: {sum(planned):.0f} s.\n')
    flights = _flights_in(rows)
    elastic = [f for f in flights if any(f'{f}_strain_max' in r for r in rows)]
    nominal = [f for f in flights if not f.endswith('_mismatch') and f not in elastic]
    mismatched = [f for f in flights if f.endswith('_mismatch') and f not in elastic]
    if nominal:
        out.write('\nFlights over DDS, world = model: largest deviation from the plan '
                  '(nondimensional state) and largest end-condition error at the end of the '
                  'plan and of the run (after station keeping; the relative angle in rad).\n\n')
        header = ['case'] + [f'{f[len("flight_"):]}: {c}' for f in nominal
                             for c in ('deviation', 'end of plan', 'end of run')]
        out.write('| ' + ' | '.join(header) + ' |\n|' + '---|' * len(header) + '\n')
        for r in rows:
            cells = [r['case']] + [_cell(r.get(f'{f}_{k}')) if f'{f}_deviation' in r else
                                   (r.get(f'{f}_status', '-') if k == 'deviation' else '-')
                                   for f in nominal
                                   for k in ('deviation', 'be_plan_end', 'be_run_end')]
            out.write('| ' + ' | '.join(cells) + ' |\n')
    if mismatched:
        masses = ', '.join(f'{m:g}' for m in MISMATCH_MASSES)
        out.write(f"\nFlights over DDS with the simulator's masses {masses} kg (the planner "
                  'and the controller assume 100 kg each): at the end of the plan and of the '
                  'run, the largest spin-rate error relative to the target, the largest '
                  'length error (L) and the relative-angle error (deg).\n\n')
        header = ['case'] + [f'{f[len("flight_"):-len("_mismatch")]}: {c}' for f in mismatched
                             for c in ('spin, length, angle (plan end)',
                                       'spin, length, angle (run end)')]
        out.write('| ' + ' | '.join(header) + ' |\n|' + '---|' * len(header) + '\n')
        for r in rows:
            cells = [r['case']]
            for f in mismatched:
                for where in ('plan_end', 'run_end'):
                    if f'{f}_deviation' not in r:
                        cells.append(r.get(f'{f}_status', '-') if where == 'plan_end' else '-')
                        continue
                    spin = r[f'{f}_spin_{where}']
                    cells.append(f"{_cell(100.0 * spin, '.2f')} %, "
                                 f"{_cell(r[f'{f}_length_{where}'], '.1e')}, "
                                 f"{_cell(r[f'{f}_angle_deg_{where}'], '.2f')}")
            out.write('| ' + ' | '.join(cells) + ' |\n')
    if elastic:
        out.write(_elastic_table(rows, elastic))
    return out.getvalue()


def _elastic_table(rows: list[dict], flights: list[str]) -> str:
    """Return the table of the flights in the elastic world, a row per case and flight."""
    out = io.StringIO()
    out.write('\nFlights over DDS in the elastic world: how the flight ended, the largest '
              'deviation from the plan (nondimensional state), the largest end-condition '
              'error at the end of the plan, the periods with a slack tether, the largest '
              'strain, the largest distance of a bead from its chord (m) and the largest '
              'distance of a satellite from the orbital plane (m).\n\n')
    header = ['case', 'flight', 'ended', 'deviation', 'end of plan', 'slack periods',
              'strain', 'lateral m', 'out of plane m']
    out.write('| ' + ' | '.join(header) + ' |\n|' + '---|' * len(header) + '\n')
    for r in rows:
        for f in flights:
            if f'{f}_status' not in r:
                continue
            halted = r.get(f'{f}_halted_s')
            ended = f'halted at {halted:.0f} s' if halted is not None else r[f'{f}_status']
            cells = [r['case'], f[len('flight_'):], ended,
                     _cell(r.get(f'{f}_deviation')),
                     '-' if halted is not None else _cell(r.get(f'{f}_be_plan_end')),
                     _cell(r.get(f'{f}_slack_periods'), '.0f'),
                     _cell(r.get(f'{f}_strain_max'), '.2g'),
                     _cell(r.get(f'{f}_lateral_max_m'), '.3g'),
                     _cell(r.get(f'{f}_out_of_plane_max_m'), '.3g')]
            out.write('| ' + ' | '.join(str(c) for c in cells) + ' |\n')
    return out.getvalue()


def table(out: str) -> list[dict]:
    """Write OUT/sweep.csv and OUT/sweep.md from the planned (and flown) cases."""
    rows = []
    for name, _stem, _ in cases():
        plan_path = os.path.join(out, name, 'plan.json')
        if not os.path.exists(plan_path):
            rows.append({'case': name, 'status': 'not planned'})
            continue
        flights = {}
        baseline_path = os.path.join(out, name, 'baseline.json')
        baseline = read_json(baseline_path) if os.path.exists(baseline_path) else None
        for log in sorted(os.listdir(os.path.join(out, name))):
            if not (log.startswith('flight_') and log.endswith('.log')):
                continue
            flight = log[:-len('.log')]
            path = os.path.join(out, name, flight, 'summary.json')
            flights[flight] = read_json(path) if os.path.exists(path) else \
                {'run_state': 'failed'}
        rows.append(case_row(name, read_json(plan_path), flights, baseline))
    flight_columns = [f'{f}_{k}' for f in _flights_in(rows)
                      for k in FLIGHT_FIELDS + ELASTIC_FIELDS]
    with open(os.path.join(out, 'sweep.csv'), 'w', newline='', encoding='utf-8') as f:
        writer = csv.DictWriter(f, fieldnames=list(PLAN_COLUMNS) + flight_columns,
                                restval='', extrasaction='ignore')
        writer.writeheader()
        writer.writerows(rows)
    with open(os.path.join(out, 'sweep.md'), 'w', encoding='utf-8') as f:
        f.write(markdown(rows))
    return rows


def spin_figure(out: str, case: str, path: str) -> str:
    """Draw the planned and flown spin rates of one case, every flight of it in one figure."""
    plan = read_json(os.path.join(out, case, 'plan.json'))
    scaling = Scaling.from_parameters(plan['parameters'])
    flights, reference = {}, None
    for mismatch in (False, True):
        for mode in SWEEP_MODES:
            name = flight_name(mode, mismatch)
            bag = os.path.join(out, case, name, 'bag')
            if not os.path.isdir(bag):
                continue
            flight = load_flight(bag, scaling)
            # Against the first plan: a replanned flight's last plan starts late.
            start, first = flight.plans[0]
            flights[name[len('flight_'):]] = (flight.flown.times - start, flight.flown.states)
            reference = reference or (first.times, first.states)
    if reference is None:
        raise ValueError(f'{case}: no flight to draw')
    return spin_rate_comparison(reference, flights, path,
                                f'{case}: planned and flown spin rates')


def _modes(text: str) -> list[str]:
    modes = [m for m in text.split(',') if m]
    unknown = [m for m in modes if m not in SWEEP_MODES]
    if unknown or not modes:
        raise argparse.ArgumentTypeError(
            f'--modes: {unknown or text!r} not among {list(SWEEP_MODES)}')
    return modes


def main(argv: list[str] | None = None) -> int:
    """Run one step of the sweep."""
    parser = argparse.ArgumentParser(prog='sweep', description=__doc__.splitlines()[0])
    parser.add_argument('step', choices=('plan', 'fly', 'table', 'cases', 'figure'))
    parser.add_argument('out', nargs='?', default=os.path.join('results', 'sweep'))
    parser.add_argument('--config-dir', default='config')
    parser.add_argument('--modes', type=_modes, default=list(SWEEP_MODES),
                        help='modes to fly, comma separated: libration feedback none or lqr, '
                        'lqr_replan (lqr with replanning)')
    parser.add_argument('--mismatch', action='store_true',
                        help='simulator masses 105, 100, 95 kg')
    parser.add_argument('--script', default=os.path.join('scripts', 'run_maneuver.sh'))
    parser.add_argument('--cases', type=lambda text: [c for c in text.split(',') if c],
                        default=[], help='fly: only these cases (comma separated)')
    parser.add_argument('--set', dest='extra', action='append', default=[],
                        help='fly: an override of every flight (node:name:=value), '
                        'repeatable; needs --tag')
    parser.add_argument('--tag', default='',
                        help='fly: name of the flights with --set (flight_<mode>_<tag>...)')
    parser.add_argument('--case', default='deploy_s8_o1', help='figure: the case to draw')
    parser.add_argument('--png', help='figure: the file (default OUT/<case>_spin_rates.png)')
    args = parser.parse_args(argv)
    if args.step == 'cases':
        for name, stem, overrides in cases():
            print(name, stem, *overrides)
        return 0
    if args.step == 'plan':
        return 1 if plan_all(args.out, args.config_dir) else 0
    if args.step == 'fly':
        unknown = sorted(set(args.cases) - {c[0] for c in cases()})
        if unknown:
            parser.error(f'--cases: unknown {unknown}')
        if bool(args.extra) != bool(args.tag):
            parser.error('--set and --tag go together (flights with other overrides need '
                         'another name)')
        return 1 if fly_all(args.out, args.config_dir, args.modes, args.mismatch,
                            args.script, args.cases, args.extra, args.tag) else 0
    if args.step == 'figure':
        print(spin_figure(args.out, args.case, args.png or os.path.join(
            args.out, f'{args.case}_spin_rates.png')))
        return 0
    table(args.out)
    with open(os.path.join(args.out, 'sweep.md'), encoding='utf-8') as f:
        print(f.read())
    return 0


if __name__ == '__main__':
    sys.exit(main())
