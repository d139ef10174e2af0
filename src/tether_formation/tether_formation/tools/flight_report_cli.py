"""Post-flight report of a run directory: ``scripts/run_maneuver.sh`` runs this module.

``python -m tether_formation.tools.flight_report_cli RUN_DIR [--start plan|measured]
[--namespace NS]`` reads ``summary.json``, ``plan.json`` and ``bag/``, adds the plan's figures,
``max_deviation_from_plan`` and ``boundary_error`` to summary.json, and writes
``flight_histories.png``, ``flight_shapes.png`` and ``report.md``. Exit status 0 when the
report was written, 1 when the run left too little to report on.

The run's topics are found in the namespace its nodes ran in: the one the bag holds
formation/state in, unless ``--namespace`` names it (needed only for a bag that holds
several runs).
"""

from __future__ import annotations

import argparse
import os
import sys

from ..dynamics.model import FormationModel
from ..dynamics.scaling import Scaling
from ..planning.problem import Boundary
from ..records.json_file import read_json, write_json
from ..report.flight_data import load_flight
from ..report.flight_report import analyse, figures, report_markdown


def write_flight_report(run_dir: str, start_mode: str, namespace: str | None = None) -> dict:
    """Analyse a run directory and write its report files; returns the new summary.

    ``namespace``: of the run's nodes ('' or '/': the root; None: the bag's own).
    """
    summary = read_json(os.path.join(run_dir, 'summary.json'))
    plan = read_json(os.path.join(run_dir, 'plan.json'))
    parameters = plan['parameters']
    scaling = Scaling.from_parameters(parameters)
    flight = load_flight(os.path.join(run_dir, 'bag'), scaling, namespace)
    analysis = analyse(flight, Boundary.from_dict(plan['end_conditions']), scaling)
    model = FormationModel.from_masses(parameters['masses_kg'])
    figures(flight, model, run_dir, plan['maneuver'], parameters['reference_length_m'])
    summary['start_mode'] = start_mode
    summary['plan'] = {k: v for k, v in plan.items() if k != 'parameters'}
    summary['plans_received'] = flight.plans_received
    summary.update(analysis)
    write_json(os.path.join(run_dir, 'summary.json'), summary)
    with open(os.path.join(run_dir, 'report.md'), 'w', encoding='utf-8') as f:
        f.write(report_markdown(summary, plan, analysis, scaling, start_mode))
    return summary


def main(argv: list[str] | None = None) -> int:
    """Report on one run directory."""
    parser = argparse.ArgumentParser(prog='flight_report', description=__doc__.splitlines()[0])
    parser.add_argument('run_dir')
    parser.add_argument('--start', choices=('plan', 'measured'), default='plan',
                        help='how the flight started (recorded in the report)')
    parser.add_argument('--namespace', default=None,
                        help="namespace of the run's nodes, e.g. /sat_a, or / for the root "
                        '(default: the one the bag holds formation/state in)')
    args = parser.parse_args(argv)
    try:
        summary = write_flight_report(args.run_dir, args.start, args.namespace)
    except (OSError, KeyError, ValueError) as exc:
        print(f'flight_report: {args.run_dir}: {exc}', file=sys.stderr)
        return 1
    dev = summary['max_deviation_from_plan']
    be = summary['boundary_error']
    print(f"[report] deviation from plan {dev['max']:.3e} ({dev['worst']}); boundary error "
          f"{be['max_at_plan_end']:.3e} at the plan's end, {be['max_at_run_end']:.3e} at the "
          f"run's end; wrote {os.path.join(args.run_dir, 'report.md')}")
    return 0


if __name__ == '__main__':
    sys.exit(main())
