"""The plain multistart beside the planner, on every case of the sweep.

``python -m bench.sweep_baseline OUT [--cases A,B] [--baselines NAMES] [--starts 12]``
solves each deployment and retrieval case that ``scripts/sweep.sh`` planned into ``OUT``
with each plain search of :data:`bench.opti_baseline.BASELINES`, on the case's own grid,
and writes ``OUT/<case>/baseline.json``; ``scripts/sweep.sh`` (its table) then prints the
cheapest of them beside the planner's cost. One case at a time, each start after the
other: a plain search has no workers.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from bench.opti_baseline import BASELINES, search_record
from tether_formation.planning.settings import problem_and_settings
from tether_formation.records.json_file import write_json
from tether_formation.schemas.planner import load_planner_values
from tether_formation.tools.sweep import cases


def baseline_record(problem, starts: int, names: list[str] | None = None) -> dict:
    """Return the plain searches ``names`` (default: all) of ``problem``, by name."""
    return {name: search_record(problem, starts, BASELINES[name])
            for name in names or list(BASELINES)}


def main(argv: list[str] | None = None) -> int:
    """Solve the plain searches of the sweep's cases; 0 when every case had a plan."""
    parser = argparse.ArgumentParser(prog='python -m bench.sweep_baseline',
                                     description=__doc__.splitlines()[0])
    parser.add_argument('out', help='the sweep directory (scripts/sweep.sh --out)')
    parser.add_argument('--cases', default='', help='only these cases (comma-separated)')
    parser.add_argument('--starts', type=int, default=12, help='starts of each search')
    parser.add_argument('--config-dir', default='config', help='the maneuver files')
    parser.add_argument('--baselines', default=','.join(BASELINES),
                        help='the plain searches to run (comma-separated; the others a '
                        'case has already stay in its baseline.json)')
    args = parser.parse_args(argv)
    names = [n for n in args.baselines.split(',') if n]
    unknown = sorted(set(names) - set(BASELINES))
    if unknown:
        parser.error(f'--baselines: unknown {", ".join(unknown)} (known: '
                     f'{", ".join(BASELINES)})')
    wanted = {c for c in args.cases.split(',') if c}
    missing = 0
    t0 = time.perf_counter()
    for name, stem, overrides in cases():
        if stem not in ('deploy', 'retrieve') or (wanted and name not in wanted):
            continue
        if not os.path.exists(os.path.join(args.out, name, 'plan.json')):
            print(f'[baseline] {name}: not planned', flush=True)
            missing += 1
            continue
        values = load_planner_values(os.path.join(args.config_dir, f'{stem}.yaml'), overrides)
        problem, _ = problem_and_settings(values)
        path = os.path.join(args.out, name, 'baseline.json')
        record = baseline_record(problem, args.starts, names)
        kept = {}
        if os.path.exists(path):
            with open(path, encoding='utf-8') as f:
                kept = {k: v for k, v in json.load(f).items() if k not in record}
        write_json(path, {**kept, **record})
        found = ', '.join(f"{k} {v['cost']:.6g} in {v['wall_s']:.0f} s"
                          for k, v in record.items())
        print(f'[baseline {time.perf_counter() - t0:6.0f} s] {name}: {found}', flush=True)
    return 1 if missing else 0


if __name__ == '__main__':
    sys.exit(main())
