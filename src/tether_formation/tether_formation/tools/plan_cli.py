"""Offline planning (no DDS): ``scripts/plan.sh`` runs this module.

``python -m tether_formation.tools.plan_cli CONFIG [--out DIR] [name:=value ...]`` reads
the planner parameters of a maneuver file, searches, refines and validates the plan,
showing progress, and writes ``DIR/plan.json``, ``DIR/plan_histories.png`` and
``DIR/plan_shapes.png``. Exit status 0 for a validated plan, 1 otherwise, 2 for a bad
configuration, 130 when interrupted.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from typing import Any

from ..interface.param_schema import ConfigurationError
from ..planning.problem import ManeuverProblem
from ..planning.settings import problem_and_settings, SearchSettings
from ..report.figure_process import FigureFailure, FigureProcess
from ..schemas.planner import load_planner_values

# Ctrl-C seen so far. Python drops a KeyboardInterrupt raised in a finalizer or an at-fork
# handler (the workers' fork runs one) and prints it as unraisable: the next progress line
# raises it again, and the print is left out.
_INTERRUPTS: list[int] = []


def _on_interrupt(signum: int, _frame: Any) -> None:
    _INTERRUPTS.append(signum)
    raise KeyboardInterrupt


def _unraisable(info: Any) -> None:
    if info.exc_type is not KeyboardInterrupt:
        sys.__unraisablehook__(info)


def _stop_if_interrupted() -> None:
    if _INTERRUPTS:
        raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Plan one maneuver file."""
    parser = argparse.ArgumentParser(prog='plan.sh', description=__doc__.splitlines()[0])
    parser.add_argument('config', help='maneuver parameter file (config/*.yaml)')
    parser.add_argument('--out', help='output directory (default results/plan/<config>)')
    parser.add_argument('overrides', nargs='*', help='name:=value planner overrides')
    # Intermixed: overrides may come after --out DIR, as the usage line shows.
    args = parser.parse_intermixed_args(argv)
    stem = os.path.splitext(os.path.basename(args.config))[0]
    out = args.out or os.path.join('results', 'plan', stem)
    try:
        values = load_planner_values(args.config, args.overrides)
        problem, settings = problem_and_settings(values)
    except (ConfigurationError, ValueError) as exc:
        print(f'plan.sh: {exc}', file=sys.stderr)
        return 2
    signal.signal(signal.SIGINT, _on_interrupt)
    sys.unraisablehook = _unraisable
    # Forked before the solver is imported: the helper imports matplotlib on the second
    # core meanwhile, and draws the figures in parallel at the end.
    figures = FigureProcess('tether_formation.report.figures')
    written: list[str] = []
    try:
        return _plan(args.config, values, problem, settings, out, figures, written)
    except KeyboardInterrupt:
        # Ctrl-C reaches the whole process group: the workers and the helper stop too.
        print('plan.sh: interrupted' + (f' after writing {written[-1]}' if written else
                                        ' before writing the plan'), file=sys.stderr)
        return 130
    finally:
        figures.close()


def _plan(config: str, values: dict[str, Any], problem: ManeuverProblem,
          settings: SearchSettings, out: str, figures: FigureProcess,
          written: list[str]) -> int:
    """Plan, write plan.json, have the helper draw the figures; return the exit status.

    ``written`` receives the path of each file as it is written.
    """
    # Imported after the helper's fork, which should not wait for CasADi.
    from ..planning.plan_export import plan_record
    from ..planning.planner import Planner
    from ..records.json_file import write_json

    os.makedirs(out, exist_ok=True)
    t0 = time.perf_counter()

    def say(message: str) -> None:
        _stop_if_interrupted()
        print(f'[plan {time.perf_counter() - t0:6.2f} s] {message}', flush=True)

    # Nothing here runs threads but the BLAS pool, whose fork handlers are safe: the
    # workers fork from this process, with the solver imported, instead of waiting for
    # a fork server to start and import it again.
    planner = Planner(settings, start_method='fork')
    try:
        result = planner.plan(problem, progress=say)
    finally:
        planner.close()
    _stop_if_interrupted()
    record = plan_record(result, values)
    record['config'] = os.path.abspath(config)
    written.append(write_json(os.path.join(out, 'plan.json'), record))
    if result.solution is not None and result.solution.converged:
        sol = result.solution
        flown = None
        if result.validation is not None:
            flown = (result.validation.times, result.validation.states, None)
        title = f'{problem.name}: tau_f = {sol.tau_f:.4f}, cost = {sol.cost:.5g}'
        # The helper builds its own model from the masses (a few ms): only arrays travel.
        masses = tuple(float(m) for m in problem.masses)
        jobs = [('plan_histories', (masses, sol.times, sol.states, sol.tensions,
                                    os.path.join(out, 'plan_histories.png'), title),
                 {'overlay': flown}),
                ('plan_shapes', (masses, sol.times, sol.states,
                                 os.path.join(out, 'plan_shapes.png'), problem.name),
                 {'reference_length': values['reference_length_m']})]
        try:
            failures = [f for f in figures.draw(jobs) if f is not None]
        except FigureFailure as exc:
            failures = [str(exc)]
        for failure in failures:
            print(f'plan.sh: figure not written: {failure}', file=sys.stderr)
    say(f'{result.status}: {result.message}; wrote {out}/plan.json')
    return 0 if result.ok else 1


if __name__ == '__main__':
    sys.exit(main())
