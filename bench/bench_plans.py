"""Planner benchmarks: seconds to a validated plan (first, cold, warm) and grid scaling.

``python -m bench.bench_plans OUT.json CONFIG...`` prints a table and
writes the ``plans``, ``opti_baseline``, ``plan_over_opti`` and ``scaling`` entries of
results/bench/bench.json. The baseline (:mod:`.opti_baseline`, a plain 12-start Opti
search) is solved in the same run for the spin-up and deployment files.
"""

from __future__ import annotations

import math
import os
import statistics
import subprocess
import sys
import tempfile
import time

from bench.bound_activity import weakly_active
from bench.opti_baseline import BASELINES, search_record
from tether_formation.planning.planner import _nlp, Planner, PlanResult
from tether_formation.planning.settings import problem_and_settings
from tether_formation.records.json_file import update_json
from tether_formation.schemas.planner import load_planner_values

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _timed_plan(planner: Planner, problem) -> tuple[float, PlanResult]:
    t0 = time.perf_counter()
    result = planner.plan(problem)
    return time.perf_counter() - t0, result


def bench_plans(configs: list[str]) -> dict:
    """Time each file's plan inside a process: first, cold and warm.

    First: a new planner with an empty compile cache (the planner's per-point derivatives
    and the validation flight's functions are compiled to C once per machine and problem
    kind, :mod:`tether_formation.dynamics.compiled`); cold: a new planner (its workers
    start and build their solvers), the cache filled; warm: that planner again. The first
    file's first plan also pays what all files share. The plan from the shell is timed
    apart (:func:`shell_plan_times`, :func:`bench_baseline`).
    """
    plans = {}
    saved = os.environ.get('TF_CACHE_DIR')
    with tempfile.TemporaryDirectory(prefix='tf_bench_cache_') as cache:
        # Set before the first planner starts its fork server, which its workers inherit.
        os.environ['TF_CACHE_DIR'] = cache
        try:
            for path in configs:
                problem, settings = problem_and_settings(load_planner_values(path))
                planner = Planner(settings)
                first, _ = _timed_plan(planner, problem)
                planner.close()
                planner = Planner(settings)
                cold, result_cold = _timed_plan(planner, problem)
                warm, result = _timed_plan(planner, problem)
                planner.close()
                plans[os.path.basename(path)] = {
                    'first_s': first, 'cold_s': cold, 'warm_s': warm, 'status': result.status,
                    'status_cold': result_cold.status,
                    'cost': float(result.solution.cost) if result.solution else math.nan}
        finally:
            if saved is None:
                os.environ.pop('TF_CACHE_DIR', None)
            else:
                os.environ['TF_CACHE_DIR'] = saved
    return plans


def stronger(searches: dict) -> str:
    """Name the stronger of several plain searches of one problem.

    The one with the cheaper optimum (beyond a relative 1e-6, the planner's own
    ``optimum_rtol``); among equal optima, the faster.
    """
    best = min(v['cost'] for v in searches.values())
    equal = [k for k, v in searches.items() if v['cost'] <= best * (1.0 + 1e-6)]
    return min(equal, key=lambda k: searches[k]['wall_s'])


def shell_plan_times(config: str, rounds: int = 3) -> list[float]:
    """Wall times of ``scripts/plan.sh CONFIG`` from the shell, as a user runs it.

    Process start-up, imports, the workers, the plan, plan.json and both figures; the
    compile cache is the user's (filled by ``scripts/setup.sh``).
    """
    script = os.path.join(ROOT, 'scripts', 'plan.sh')
    times = []
    with tempfile.TemporaryDirectory(prefix='tf_bench_shell_') as out:
        for _ in range(rounds):
            t0 = time.perf_counter()
            subprocess.run([script, config, '--out', out], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            times.append(time.perf_counter() - t0)
    return times


def bench_baseline(configs: list[str], plans: dict, starts: int = 12,
                   pairs: int = 3) -> tuple[dict, dict]:
    """Solve each file's plain searches; divide the planner's times by the stronger's.

    The shell's ratio comes from ``pairs`` turns of a plan from the shell and the stronger
    search, one after the other: the median of the turns' ratios. This machine's speed
    drifts by a quarter over minutes, and a ratio of two times taken minutes apart
    carried that drift.

    Returns the ``opti_baseline`` entries (per search of :data:`BASELINES`: its options,
    wall time, cheapest cost, starts converged; which is the stronger, and its wall time
    in each turn) and ``plan_over_opti``: the shell's ratio, its ratio in each turn, the
    first, cold and warm times to a validated plan over the median wall time of the
    stronger search (aims: shell <= 0.15, in the end 0.1), and the planner's cost less the
    stronger's (<= 0: the planner found an optimum at least as good).
    """
    baseline, ratios = {}, {}
    for path in configs:
        name = os.path.basename(path)
        problem, _ = problem_and_settings(load_planner_values(path))
        searches = {kind: search_record(problem, starts, options)
                    for kind, options in BASELINES.items()}
        kind = stronger(searches)
        walls = [searches[kind]['wall_s']]
        shells = shell_plan_times(path, rounds=1)
        for _ in range(pairs - 1):
            walls.append(search_record(problem, starts, BASELINES[kind])['wall_s'])
            shells += shell_plan_times(path, rounds=1)
        baseline[name] = {'searches': searches, 'stronger': kind, 'stronger_walls_s': walls}
        wall = statistics.median(walls)
        turns = [shell / w for shell, w in zip(shells, walls)]
        ratios[name] = {'against': kind, 'shell': statistics.median(turns),
                        'shell_turns': turns, 'shell_turns_s': shells,
                        **{key: plans[name][f'{key}_s'] / wall
                           for key in ('first', 'cold', 'warm')},
                        'cost_difference': plans[name]['cost'] - searches[kind]['cost']}
    return baseline, ratios


def bench_scaling(config: str, grids=(100, 200, 400, 800), rounds: int = 3) -> dict:
    """Time the refinement solve against n_intervals.

    As the planner refines: from the best coarse-grid optimum of the search, with a
    primal-dual warm start. The grids are solved in turn, ``rounds`` times over, and each
    keeps its median time: the machine's speed drifts within minutes, and taking the
    grids in turn exposes them all to the same drift. Each grid also counts its weakly
    active tension bounds (:mod:`bench.bound_activity`), where IPOPT converges only
    linearly: what a finer grid's extra iterations go to.
    """
    problem, settings = problem_and_settings(load_planner_values(config))
    planner = Planner(settings.__class__(**{**settings.__dict__, 'workers': 1,
                                            'accuracy': 0.0}))
    result = planner.plan(problem)
    planner.close()
    start = result.coarse  # the search's optimum the planner refined
    times: dict[int, list[float]] = {n: [] for n in grids}
    out = {}
    for _ in range(rounds):
        for n in grids:
            fine, solver = _nlp(problem, n, settings, mapped=True, warm=True)
            guess, lam_g, lam_x = fine.resample(start.layout, start.decision, start.lam_g,
                                                start.lam_x)
            t0 = time.perf_counter()
            sol = fine.solve(guess, solver=solver, lam_g0=lam_g, lam_x0=lam_x)
            times[n].append(time.perf_counter() - t0)
            tensions = fine.layout.tensions
            weak = weakly_active(sol.decision[tensions], sol.lam_x[tensions],
                                 fine.lbx[tensions], fine.ubx[tensions])
            out[str(n)] = {'solve_s': statistics.median(times[n]), 'solve_times_s': times[n],
                           'iterations': sol.iterations, 'status': sol.status,
                           'tau_f': sol.tau_f, 'cost': sol.cost,
                           'weakly_active_tension_bounds': int(weak.sum())}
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
    compared = [c for c in configs if 'spin_up' in c or 'deploy' in c]
    baseline, over_opti = bench_baseline(compared, plans)
    # The compared files' plans from the shell are those of the turns; the others' are
    # timed three times here.
    for path in configs:
        name = os.path.basename(path)
        times = (over_opti[name]['shell_turns_s'] if name in over_opti
                 else shell_plan_times(path))
        plans[name].update(shell_s=statistics.median(times), shell_times_s=times)
    scaling = {os.path.basename(c): bench_scaling(c) for c in compared}
    data = {
        'plans': plans, 'opti_baseline': baseline, 'plan_over_opti': over_opti,
        'scaling': scaling,
        'scaling_ratio_400_over_100': {name: grid['400']['solve_s'] / grid['100']['solve_s']
                                       for name, grid in scaling.items()},
        'scaling_exponent': {name: growth_exponent(grid) for name, grid in scaling.items()},
        # What a finer grid costs per IPOPT iteration, apart from needing more of them.
        'scaling_per_iteration_400_over_100': {
            name: (grid['400']['solve_s'] / max(grid['400']['iterations'], 1))
            / (grid['100']['solve_s'] / max(grid['100']['iterations'], 1))
            for name, grid in scaling.items()}}
    update_json(out_path, data)
    print('| plan | shell s | first s (empty compile cache) | cold s | warm s | status |')
    print('|---|---|---|---|---|---|')
    for name, v in plans.items():
        print(f"| {name} | {v['shell_s']:.2f} | {v['first_s']:.2f} | {v['cold_s']:.2f} "
              f"| {v['warm_s']:.2f} | {v['status']} |")
    print('| plan | search | options | s | converged | cost |')
    print('|---|---|---|---|---|---|')
    for name, v in baseline.items():
        for kind, search in v['searches'].items():
            mark = ' (stronger)' if kind == v['stronger'] else ''
            print(f"| {name} | {kind}{mark} | {search['options']} | {search['wall_s']:.1f} "
                  f"| {search['starts_converged']}/{search['starts']} | {search['cost']:.6g} |")
    print('| plan | planner cost | stronger search s, per turn | shell s, per turn '
          '| shell/plain (aim <= 0.15), median of the turns | first/plain | cold/plain '
          '| warm/plain |')
    print('|---|---|---|---|---|---|---|---|')
    for name, r in over_opti.items():
        walls = ', '.join(f'{w:.1f}' for w in baseline[name]['stronger_walls_s'])
        shells = ', '.join(f'{t:.2f}' for t in r['shell_turns_s'])
        turns = ', '.join(f'{t:.3f}' for t in r['shell_turns'])
        print(f"| {name} | {plans[name]['cost']:.6g} | {walls} | {shells} "
              f"| {r['shell']:.3f} ({turns}) | {r['first']:.3f} | {r['cold']:.3f} "
              f"| {r['warm']:.3f} |")
    print('| plan | n_intervals | refine solve s | iterations | weakly active bounds |')
    print('|---|---|---|---|---|')
    for name, grid in scaling.items():
        for n, v in grid.items():
            print(f"| {name} | {n} | {v['solve_s']:.3f} | {v['iterations']} "
                  f"| {v['weakly_active_tension_bounds']} |")
        print(f"| {name} | 400/100 | {data['scaling_ratio_400_over_100'][name]:.2f} "
              '(linear: 4.0), per iteration '
              f"{data['scaling_per_iteration_400_over_100'][name]:.2f} | | |")
        exponent = data['scaling_exponent'][name]
        print(f"| {name} | exponent | {exponent['from_100']:.2f} (all), "
              f"{exponent['from_200']:.2f} (200-800); linear: 1.0 | | |")
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
