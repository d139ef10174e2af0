"""Replanning benchmark: what a replan costs against the time between replans.

``python -m bench.bench_replan OUT.json [CONFIG]`` plans a maneuver file
(default the deployment at 5 rev/orbit, with the simulator's masses 105, 100, 95 kg),
flies it offline with replanning every ``--period`` seconds as the nodes do over DDS, and
reports per replan the solve time, the planner's total (the solve and its validation
flight) and the controller's gain computation, against the first plan's time and against
the period. Writes the ``replanning`` entry of results/bench/bench.json.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.scaling import Scaling
from tether_formation.planning.planner import flight_law, flight_tracker, Planner
from tether_formation.planning.replanning import fly_with_replanning, Replanner, ReplanSchedule
from tether_formation.planning.settings import problem_and_settings
from tether_formation.records.json_file import update_json
from tether_formation.schemas.planner import load_planner_values

MISMATCH = (105.0, 100.0, 95.0)


def bench_replanning(config: str, overrides: list[str], period_s: float,
                     min_horizon_s: float) -> dict:
    """Plan, fly with replanning in a mismatched world, and time every replan."""
    values = load_planner_values(config, overrides)
    problem, settings = problem_and_settings(values)
    scaling = Scaling.from_parameters(values)
    planner = Planner(settings)
    t0 = time.perf_counter()
    try:
        first = planner.plan(problem)
    finally:
        planner.close()
    plan_s = time.perf_counter() - t0
    if not first.ok:
        raise SystemExit(f'bench_replan: the plan failed: {first.status}: {first.message}')
    tracker = flight_tracker(flight_law(problem, settings), settings)
    schedule = ReplanSchedule(scaling.to_tau(period_s), scaling.to_tau(min_horizon_s))
    flight = fly_with_replanning(
        first, tracker, HeldTensionIntegrator(FormationModel.from_masses(MISMATCH)),
        Replanner(settings), schedule, first.solution.tau_f)
    replans = [plan for _, plan in flight.plans[1:]]
    solve = [r.solution.solve_time_s for r in replans]
    total = [r.total_time_s for r in replans]
    gains = [r.validation.gain_time_s for r in replans]
    iterations = [r.solution.iterations for r in replans]
    per_replan = statistics.median(t + g for t, g in zip(total, gains))
    return {
        'config': os.path.basename(config), 'overrides': overrides, 'period_s': period_s,
        'replans': len(replans), 'first_plan_s': plan_s,
        'solve_s': statistics.median(solve), 'solve_s_max': max(solve),
        'total_s': statistics.median(total), 'gain_computation_s': statistics.median(gains),
        'iterations': statistics.median(iterations), 'iterations_max': max(iterations),
        'replan_over_first_plan': statistics.median(total) / plan_s,
        'replan_over_period': per_replan / period_s,
    }


def main(argv: list[str]) -> int:
    """Run the benchmark, print its table and merge it into the bench file."""
    parser = argparse.ArgumentParser(prog='bench_replan', description=__doc__.splitlines()[0])
    parser.add_argument('out')
    parser.add_argument('config', nargs='?', default=os.path.join('config', 'deploy.yaml'))
    parser.add_argument('--set', dest='overrides', action='append',
                        default=None, help='planner override name:=value (repeatable)')
    parser.add_argument('--period', type=float, default=285.0, help='replan period, s')
    parser.add_argument('--min-horizon', type=float, default=450.0,
                        help='no replan leaves less of the plan, s')
    args = parser.parse_args(argv)
    overrides = args.overrides if args.overrides is not None else ['spin_rate:=5.0']
    entry = bench_replanning(args.config, overrides, args.period, args.min_horizon)
    update_json(args.out, {'replanning': entry})
    print(f"| replanning ({entry['config']} {' '.join(overrides)}, masses 105/100/95 kg) "
          '| value |')
    print('|---|---|')
    print(f"| replans | {entry['replans']} every {args.period:g} s |")
    print(f"| first plan (search, refinement, validation) | {entry['first_plan_s']:.2f} s |")
    print(f"| replan solve, median (max) | {entry['solve_s']:.3f} s "
          f"({entry['solve_s_max']:.3f} s), {entry['iterations']:.0f} iterations "
          f"({entry['iterations_max']} max) |")
    print(f"| replan with its validation flight, median | {entry['total_s']:.2f} s |")
    print(f"| controller gain computation per replan | {entry['gain_computation_s']:.2f} s |")
    print(f"| replan / first plan | {entry['replan_over_first_plan']:.3f} |")
    print(f"| (replan + gains) / period | {entry['replan_over_period']:.4f} |")
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
