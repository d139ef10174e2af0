"""Compile ahead the generated C that the shipped plans and flights would compile on first use.

``python -m tether_formation.tools.warm_cache [CONFIG_DIR]`` (``scripts/setup.sh`` runs it
after each build, from the workspace root, CONFIG_DIR ``config``):

- the libration feedback's recursion for the direct design and for the delay of a
  free-running flight;
- for each maneuver file of CONFIG_DIR (one with a planner section), what its plans
  compile: the planner's per-point derivatives, the validation flight, its law. A small
  plan of the file compiles all of them, as they depend on the kind of problem, not on
  its grid or its search.

Compiled libraries live in the disk cache of :mod:`tether_formation.dynamics.compiled`;
what is there already costs nothing.
"""

from __future__ import annotations

import glob
import os
import sys
import time

from ..control.gain_schedule import prepare_recursion
from ..control.law_settings import ActuatorModel, FREE_RUNNING_DELAY_PERIODS
from ..interface.param_files import read_sections, section_node
from ..planning.planner import Planner
from ..planning.settings import problem_and_settings
from ..schemas.planner import load_planner_values

# A plan small enough to take a fraction of a second once compiled: one start, no
# mirror, no refinement, in this process.
SMALL_PLAN = ['n_intervals:=20', 'search.coarse_intervals:=10', 'search.starts:=1',
              'search.mirror:=false', 'search.workers:=1', 'accuracy:=0.0']


def maneuver_files(config_dir: str) -> list[str]:
    """Return the parameter files of ``config_dir`` that have a planner section."""
    return [path for path in sorted(glob.glob(os.path.join(config_dir, '*.yaml')))
            if any(section_node(key) == 'planner' for key in read_sections(path))]


def warm(config_dir: str | None = None) -> float:
    """Build the shipped designs' recursions and plan each maneuver file small.

    Returns the wall time taken, s.
    """
    start = time.perf_counter()
    for actuator in (ActuatorModel(), ActuatorModel(delay_periods=FREE_RUNNING_DELAY_PERIODS)):
        prepare_recursion(actuator)
    for path in maneuver_files(config_dir) if config_dir else []:
        problem, settings = problem_and_settings(load_planner_values(path, SMALL_PLAN))
        planner = Planner(settings)
        try:
            planner.plan(problem)
        finally:
            planner.close()
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    """Warm the cache and say how long it took."""
    args = list(sys.argv[1:] if argv is None else argv)
    print(f'compile cache warmed in {warm(args[0] if args else None):.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
