"""Planner benchmarks: seconds to a validated plan (cold and warm) and grid scaling.

``python -m tether_formation.tools.bench_plans OUT.json CONFIG...`` prints a table and
writes the ``plans`` and ``scaling`` entries of results/bench/bench.json.
"""

from __future__ import annotations

import math
import os
import sys
import time

from ..core.planner import _nlp, Planner
from ..json_file import update_json
from ..planner_config import load_planner_values, problem_and_settings


def _timed_plan(planner: Planner, problem) -> tuple[float, str]:
    t0 = time.perf_counter()
    result = planner.plan(problem)
    return time.perf_counter() - t0, result.status


def bench_plans(configs: list[str]) -> dict:
    """Cold (new planner: worker start-up, solver construction) and warm (same planner)."""
    plans = {}
    for path in configs:
        problem, settings = problem_and_settings(load_planner_values(path))
        planner = Planner(settings)
        cold, status_cold = _timed_plan(planner, problem)
        warm, status_warm = _timed_plan(planner, problem)
        planner.close()
        plans[os.path.basename(path)] = {'cold_s': cold, 'warm_s': warm,
                                         'status': status_warm, 'status_cold': status_cold}
    return plans


def bench_scaling(config: str, grids=(100, 200, 400, 800)) -> dict:
    """Time the refinement solve against n_intervals.

    As the planner refines: from the best coarse-grid optimum of the search, with a
    primal-dual warm start.
    """
    problem, settings = problem_and_settings(load_planner_values(config))
    planner = Planner(settings.__class__(**{**settings.__dict__, 'workers': 1,
                                            'accuracy': 0.0}))
    result = planner.plan(problem)
    planner.close()
    start = result.coarse  # the search's optimum the planner refined
    out = {}
    for n in grids:
        fine, solver = _nlp(problem, n, settings, mapped=True, warm=True)
        guess, lam_g, lam_x = fine.resample(start.layout, start.decision, start.lam_g,
                                            start.lam_x)
        t0 = time.perf_counter()
        sol = fine.solve(guess, solver=solver, lam_g0=lam_g, lam_x0=lam_x)
        out[str(n)] = {'solve_s': time.perf_counter() - t0, 'iterations': sol.iterations,
                       'status': sol.status, 'tau_f': sol.tau_f, 'cost': sol.cost}
    return out


def growth_exponent(grid: dict) -> dict:
    """Least-squares slope of log(solve time) against log(n_intervals), in two ranges.

    1 is linear growth. ``from_100`` spans all grids, ``from_200`` leaves out the
    smallest, whose KKT system still fits the processor caches.
    """
    def slope(keys):
        xs = [math.log(int(k)) for k in keys]
        ys = [math.log(grid[k]['solve_s']) for k in keys]
        mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
        return (sum((x - mx) * (y - my) for x, y in zip(xs, ys))
                / sum((x - mx) ** 2 for x in xs))
    keys = sorted(grid, key=int)
    return {'from_100': slope(keys), 'from_200': slope([k for k in keys if int(k) >= 200])}


def main(argv: list[str]) -> int:
    """Run both benchmarks and merge them into the bench JSON file."""
    out_path, configs = argv[0], argv[1:]
    plans = bench_plans(configs)
    scaling = {os.path.basename(c): bench_scaling(c) for c in configs
               if 'spin_up' in c or 'deploy' in c}
    data = {
        'plans': plans, 'scaling': scaling,
        'scaling_ratio_400_over_100': {name: grid['400']['solve_s'] / grid['100']['solve_s']
                                       for name, grid in scaling.items()},
        'scaling_exponent': {name: growth_exponent(grid) for name, grid in scaling.items()}}
    update_json(out_path, data)
    print('| plan | cold s | warm s | status |')
    print('|---|---|---|---|')
    for name, v in plans.items():
        print(f"| {name} | {v['cold_s']:.2f} | {v['warm_s']:.2f} | {v['status']} |")
    print('| plan | n_intervals | refine solve s | iterations |')
    print('|---|---|---|---|')
    for name, grid in scaling.items():
        for n, v in grid.items():
            print(f"| {name} | {n} | {v['solve_s']:.3f} | {v['iterations']} |")
        print(f"| {name} | 400/100 | {data['scaling_ratio_400_over_100'][name]:.2f} "
              '(linear: 4.0) | |')
        exponent = data['scaling_exponent'][name]
        print(f"| {name} | exponent | {exponent['from_100']:.2f} (all), "
              f"{exponent['from_200']:.2f} (200-800); linear: 1.0 | |")
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
