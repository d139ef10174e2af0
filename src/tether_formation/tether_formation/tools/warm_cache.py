"""Compile ahead the generated C that the shipped flights would compile on first use.

``python -m tether_formation.tools.warm_cache`` (``scripts/setup.sh`` runs it after each
build): the libration feedback's recursion for the direct design and for the delay of a
free-running flight. Compiled libraries live in the disk cache of
:mod:`tether_formation.dynamics.compiled`; what is there already costs nothing.
"""

from __future__ import annotations

import sys
import time

from ..control.gain_schedule import prepare_recursion
from ..control.law_settings import ActuatorModel, FREE_RUNNING_DELAY_PERIODS


def warm() -> float:
    """Build the recursions of the shipped designs; returns the wall time taken, s."""
    start = time.perf_counter()
    for actuator in (ActuatorModel(), ActuatorModel(delay_periods=FREE_RUNNING_DELAY_PERIODS)):
        prepare_recursion(actuator)
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    """Warm the cache and say how long it took."""
    del argv
    print(f'compile cache warmed in {warm():.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
