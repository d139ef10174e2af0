"""``python -m tether_formation.flight``: fly one run (see ``scripts/run_maneuver.sh``)."""

from __future__ import annotations

import os
import sys

from .options import parse_arguments, UsageError
from .supervisor import EXIT_USAGE, find_prefix, Flight


def main(argv: list[str] | None = None) -> int:
    """Parse the command line, fly, and return the exit status."""
    argv = sys.argv[1:] if argv is None else argv
    if any(a in ('-h', '--help') for a in argv):
        print(sys.modules['tether_formation.flight'].__doc__.strip())
        return 0
    try:
        options = parse_arguments(argv, os.environ.get('TF_ROOT', os.getcwd()))
        flight = Flight(options, find_prefix())
    except UsageError as exc:
        print(f'run_maneuver.sh: {exc}', file=sys.stderr)
        return EXIT_USAGE
    return flight.run()


if __name__ == '__main__':
    sys.exit(main())
