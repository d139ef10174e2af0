"""The parametric study of deployment and retrieval: ``scripts/sweep.sh`` runs this module.

``python -m tether_formation.tools.sweep plan OUT [--config-dir DIR]`` plans every case
(deploy and retrieve, spin rates 2, 5 and 8 rev/orbit, one and two orbits) with one
planner whose search uses every core, into ``OUT/<case>/plan.json``.
``python -m tether_formation.tools.sweep table OUT`` collects those plans, and the flights
of ``OUT/<case>/flight/summary.json`` where present, into ``OUT/sweep.csv`` and
``OUT/sweep.md``. ``python -m tether_formation.tools.sweep cases`` lists the cases, one
``name maneuver spin_rate duration_orbits`` line each, for the shell to fly.
"""

from __future__ import annotations

import argparse
import csv
import io
import itertools
import math
import os
import sys
import time

from ..core.planner import Planner
from ..core.state import lambda_3
from ..json_file import read_json, write_json
from ..planner_config import load_planner_values, plan_record, problem_and_settings
from ..report.flight_report import scaling_of

MANEUVERS = ('deploy', 'retrieve')
SPIN_RATES = (2.0, 5.0, 8.0)
DURATIONS = (1.0, 2.0)


def cases() -> list[tuple[str, str, float, float]]:
    """(name, maneuver, spin rate, duration in orbits) of every case, in table order."""
    return [(f'{m}_s{spin:g}_o{orbits:g}', m, spin, orbits)
            for m, spin, orbits in itertools.product(MANEUVERS, SPIN_RATES, DURATIONS)]


def plan_all(out: str, config_dir: str) -> int:
    """Plan every case; returns the number that produced no validated plan."""
    failed = 0
    planner = None
    t0 = time.perf_counter()
    try:
        for name, maneuver, spin, orbits in cases():
            values = load_planner_values(os.path.join(config_dir, f'{maneuver}.yaml'),
                                         [f'spin_rate:={spin}', f'duration_orbits:={orbits}'])
            problem, settings = problem_and_settings(values)
            if planner is None:
                planner = Planner(settings)
            result = planner.plan(problem)
            record = plan_record(result, values)
            write_json(os.path.join(out, name, 'plan.json'), record)
            failed += not result.ok
            cost = f"{record['cost']:.5g}" if 'cost' in record else '-'
            print(f'[sweep {time.perf_counter() - t0:6.1f} s] {name}: {result.status}, '
                  f'cost {cost}', flush=True)
    finally:
        if planner is not None:
            planner.close()
    return failed


def _final_lengths(plan: dict) -> list[float]:
    b = plan['end_state']['boundary']
    return [b[3], b[4], lambda_3(b[3], b[4], math.radians(b[0]))]


def case_row(name: str, maneuver: str, spin: float, orbits: float, plan: dict,
             flight: dict | None) -> dict[str, object]:
    """One table row: the plan's figures and, if flown, the flight's agreement."""
    row: dict[str, object] = {'case': name, 'maneuver': maneuver, 'spin_rate': spin,
                              'orbits': orbits, 'status': plan['status']}
    if 'cost' in plan:
        scaling = scaling_of(plan['parameters'])
        final = _final_lengths(plan)
        rates = plan['length_rates']
        peak = max(max(abs(v) for v in rates['min']), max(abs(v) for v in rates['max']))
        row.update({
            'cost': plan['cost'],
            **{f'peak_length_{j + 1}': plan['lengths']['max'][j] / final[j] for j in range(3)},
            **{f'rate_min_{j + 1}': rates['min'][j] for j in range(3)},
            **{f'rate_max_{j + 1}': rates['max'][j] for j in range(3)},
            'peak_reel_rate_m_s': float(scaling.to_metres_per_second(peak)),
            'validation_error': plan.get('validation', {}).get('max_state_error'),
        })
    if flight is not None and 'max_deviation_from_plan' in flight:
        row.update({'flown_deviation': flight['max_deviation_from_plan']['max'],
                    'flown_boundary_error': flight['boundary_error']['max_at_plan_end']})
    return row


COLUMNS = ('case', 'maneuver', 'spin_rate', 'orbits', 'status', 'cost',
           'peak_length_1', 'peak_length_2', 'peak_length_3',
           'rate_min_1', 'rate_max_1', 'rate_min_2', 'rate_max_2', 'rate_min_3', 'rate_max_3',
           'peak_reel_rate_m_s', 'validation_error', 'flown_deviation', 'flown_boundary_error')


def _cell(value) -> str:
    if value is None or value == '':
        return '-'
    if isinstance(value, float):
        return f'{value:.4g}'
    return str(value)


def markdown(rows: list[dict]) -> str:
    """Return the sweep table in markdown."""
    out = io.StringIO()
    out.write('Deployment (0.1 L to L) and retrieval (L to 0.1 L) at constant spin, '
              'minimum acceleration. Peak length: largest planned length of each tether '
              'over its final length. Length-rate ranges in w L, per tether. Validation '
              'error: nondimensional state. Flown columns: deviation of the DDS flight '
              'from its plan and largest end-condition error at the end of the plan '
              '(empty when not flown).\n\n')
    header = ['case', 'cost', 'peak length 1/2/3', "Lambda_1' range", "Lambda_2' range",
              "Lambda_3' range", 'peak reel rate m/s', 'validation error', 'flown deviation',
              'flown boundary error', 'status']
    out.write('| ' + ' | '.join(header) + ' |\n')
    out.write('|' + '---|' * len(header) + '\n')
    for r in rows:
        if 'cost' in r:
            peaks = '/'.join(f"{r[f'peak_length_{j}']:.3f}" for j in (1, 2, 3))
            ranges = [f"{r[f'rate_min_{j}']:.3f} .. {r[f'rate_max_{j}']:.3f}" for j in (1, 2, 3)]
            cells = [r['case'], f"{r['cost']:.5g}", peaks, *ranges,
                     f"{r['peak_reel_rate_m_s']:.2f}", _cell(r['validation_error']),
                     _cell(r.get('flown_deviation')), _cell(r.get('flown_boundary_error')),
                     r['status']]
        else:
            cells = [r['case'], *['-'] * 9, r['status']]
        out.write('| ' + ' | '.join(str(c) for c in cells) + ' |\n')
    return out.getvalue()


def table(out: str) -> list[dict]:
    """Write OUT/sweep.csv and OUT/sweep.md from the planned (and flown) cases."""
    rows = []
    for name, maneuver, spin, orbits in cases():
        plan_path = os.path.join(out, name, 'plan.json')
        if not os.path.exists(plan_path):
            rows.append({'case': name, 'maneuver': maneuver, 'spin_rate': spin,
                         'orbits': orbits, 'status': 'not planned'})
            continue
        flight_path = os.path.join(out, name, 'flight', 'summary.json')
        flight = read_json(flight_path) if os.path.exists(flight_path) else None
        rows.append(case_row(name, maneuver, spin, orbits, read_json(plan_path), flight))
    with open(os.path.join(out, 'sweep.csv'), 'w', newline='', encoding='utf-8') as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS, restval='')
        writer.writeheader()
        writer.writerows(rows)
    with open(os.path.join(out, 'sweep.md'), 'w', encoding='utf-8') as f:
        f.write(markdown(rows))
    return rows


def main(argv: list[str] | None = None) -> int:
    """Run one step of the sweep."""
    parser = argparse.ArgumentParser(prog='sweep', description=__doc__.splitlines()[0])
    parser.add_argument('step', choices=('plan', 'table', 'cases'))
    parser.add_argument('out', nargs='?', default=os.path.join('results', 'sweep'))
    parser.add_argument('--config-dir', default='config')
    args = parser.parse_args(argv)
    if args.step == 'cases':
        for name, maneuver, spin, orbits in cases():
            print(name, maneuver, spin, orbits)
        return 0
    if args.step == 'plan':
        return 1 if plan_all(args.out, args.config_dir) else 0
    table(args.out)
    with open(os.path.join(args.out, 'sweep.md'), encoding='utf-8') as f:
        print(f.read())
    return 0


if __name__ == '__main__':
    sys.exit(main())
