"""How the libration feedback's results depend on its weights (no DDS, the core's flights).

``python -m bench.lqr_sensitivity OUT [--config-dir DIR] [--cases a,b]``
plans the sweep's cases (:mod:`.sweep`), then flies each plan as the validation flight does
(one command per control period on the exact dynamics, then a quarter orbit of station
keeping) with the default weights and with each weight ten times smaller and ten times
larger, in the world of the model and in one whose masses are 105, 100 and 95 kg. It
writes ``OUT/lqr_sensitivity.json`` and ``OUT/lqr_sensitivity.md``: per variant, the
largest deviation from the plan and end-condition error over the cases, and the cases
that broke down.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, fields, replace
import io
import math
import os
import sys
import time

import numpy as np

from tether_formation.control.control_law import SingularGeometryError, TensionLaw
from tether_formation.control.law_settings import LqrWeights, REFERENCE_K1, REFERENCE_K2
from tether_formation.control.tracking import fly, PlanTracker
from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.model import FormationModel
from tether_formation.planning.planner import Planner
from tether_formation.planning.settings import problem_and_settings
from tether_formation.planning.validation import state_deviation
from tether_formation.records.json_file import write_json
from tether_formation.schemas.planner import load_planner_values
from tether_formation.tools.sweep import cases, MISMATCH_MASSES

# A quarter orbit of station keeping after each plan, as the maneuver files fly it.
SETTLE_TAU = 0.5 * math.pi


def _largest(errors: dict[str, float]) -> float:
    return max((math.radians(v) if k.endswith('_deg') else v for k, v in errors.items()),
               default=0.0)


def fly_case(result, weights: LqrWeights, masses, control_period: float) -> dict:
    """Fly one planned case with the LQR of ``weights`` in a world of ``masses``."""
    model = FormationModel.from_masses(result.problem.masses)
    plan = result.sampled
    tracker = PlanTracker(TensionLaw(model, REFERENCE_K1, REFERENCE_K2, 0.0, 1e3), 'lqr', weights)
    tracker.set_plan(0.0, plan.profile, plan.reference, control_period)
    world = HeldTensionIntegrator(FormationModel.from_masses(masses))
    duration = float(plan.times[-1])
    times = np.arange(int((duration + SETTLE_TAU) / control_period) + 1) * control_period
    try:
        states = fly(tracker, world, plan.states[:, 0], times, control_period)
    except (RuntimeError, SingularGeometryError) as exc:
        return {'broke_down': str(exc)}
    at_end = np.array([np.interp(duration, times, row) for row in states])
    deviation = state_deviation(times, states, plan.times, plan.states)
    errors = {'end_of_plan': result.problem.end.errors(at_end),
              'end_of_run': result.problem.end.errors(states[:, -1])}
    return {'deviation': float(deviation.max()),
            **{k: _largest(v) for k, v in errors.items()},
            **{f'{k}_errors': v for k, v in errors.items()},
            'within_targets': {k: _within_targets(v, result.problem.end)
                               for k, v in errors.items()},
            'saturated_steps': tracker.saturated_steps}


def _within_targets(errors: dict[str, float], end) -> bool:
    """Return whether errors meet the targets of a mismatch: spin 1 %, 5e-3 L, 0.5 deg."""
    spins = [errors[k] / abs(v) for k, v in (('spin_rate_1', end.spin_rates[0]),
                                             ('spin_rate_2', end.spin_rates[1]))
             if k in errors and v]
    lengths = [errors[k] for k in ('length_1', 'length_2', 'lambda_3') if k in errors]
    return (max(spins, default=0.0) <= 0.01 and max(lengths, default=0.0) <= 5e-3
            and errors.get('theta_rel_deg', 0.0) <= 0.5)


def variants() -> list[tuple[str, LqrWeights]]:
    """Return the default weights, then each one scaled by 0.1 and 10."""
    base = LqrWeights()
    out = [('default', base)]
    for f in fields(LqrWeights):
        value = getattr(base, f.name)
        for scale in (0.1, 10.0):
            if value == 0.0:
                if scale < 1.0:
                    continue
                out.append((f'{f.name} = 1', replace(base, **{f.name: 1.0})))
            else:
                out.append((f'{f.name} x {scale:g}', replace(base, **{f.name: value * scale})))
    return out


def markdown(results: dict) -> str:
    """Return the sensitivity table in markdown."""
    out = io.StringIO()
    count = len(results['cases'])
    out.write(f'{count} cases: {", ".join(results["cases"])}. World = model: the largest '
              'deviation from the plan over the cases, and the cases whose end-condition '
              'errors are all within 1e-3 at the end of the plan and after a quarter orbit of '
              'station keeping. Masses 105, 100, 95 kg: the cases within 1 % of the target '
              'spin, 5e-3 L of the target lengths and 0.5 deg of the target relative angle. '
              'Broken-down flights count as outside.\n\n')
    out.write('| weights | model: deviation | model: within 1e-3 (plan end, run end) | '
              'masses: within targets (plan end, run end) | broke down |\n'
              '|---|---|---|---|---|\n')
    for name, worlds in results['variants'].items():
        model, mismatch = worlds['model'], worlds['mismatch']
        flown = [r for r in model.values() if 'broke_down' not in r]

        def within(world, test) -> str:
            return ', '.join(
                str(sum(1 for r in world.values() if 'broke_down' not in r and test(r, key)))
                for key in ('end_of_plan', 'end_of_run'))

        broke = sorted(f'{c} ({w})' for w, rows in worlds.items() for c, r in rows.items()
                       if 'broke_down' in r)
        cells = [name, f'{max(r["deviation"] for r in flown):.2e}' if flown else '-',
                 within(model, lambda r, k: r[k] <= 1e-3),
                 within(mismatch, lambda r, k: r['within_targets'][k]),
                 ', '.join(broke) or '-']
        out.write('| ' + ' | '.join(cells) + ' |\n')
    return out.getvalue()


def main(argv: list[str] | None = None) -> int:
    """Plan the cases, fly every variant, write the tables."""
    parser = argparse.ArgumentParser(prog='lqr_sensitivity',
                                     description=__doc__.splitlines()[0])
    parser.add_argument('out', nargs='?', default=os.path.join('results', 'lqr_sensitivity'))
    parser.add_argument('--config-dir', default='config')
    parser.add_argument('--cases', help='comma-separated case names (default: all)')
    args = parser.parse_args(argv)
    wanted = set(args.cases.split(',')) if args.cases else None
    t0 = time.perf_counter()
    planned = {}
    planners: dict = {}
    try:
        for name, stem, overrides in cases():
            if wanted and name not in wanted:
                continue
            values = load_planner_values(os.path.join(args.config_dir, f'{stem}.yaml'),
                                         overrides)
            problem, settings = problem_and_settings(values)
            planner = planners.setdefault(settings, Planner(settings))
            result = planner.plan(problem)
            print(f'[sensitivity {time.perf_counter() - t0:6.0f} s] planned {name}: '
                  f'{result.status}', flush=True)
            if result.sampled is not None:
                planned[name] = (result, settings.control_period)
    finally:
        for planner in planners.values():
            planner.close()
    results = {'cases': sorted(planned), 'mismatch_masses': list(MISMATCH_MASSES),
               'variants': {}}
    for label, weights in variants():
        worlds = {}
        for world, masses in (('model', None), ('mismatch', MISMATCH_MASSES)):
            worlds[world] = {
                name: fly_case(result, weights, masses or result.problem.masses, period)
                for name, (result, period) in planned.items()}
        results['variants'][label] = worlds
        results.setdefault('weights', {})[label] = asdict(weights)
        print(f'[sensitivity {time.perf_counter() - t0:6.0f} s] flew {label}', flush=True)
    os.makedirs(args.out, exist_ok=True)
    write_json(os.path.join(args.out, 'lqr_sensitivity.json'), results)
    text = markdown(results)
    with open(os.path.join(args.out, 'lqr_sensitivity.md'), 'w', encoding='utf-8') as f:
        f.write(text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
