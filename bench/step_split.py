"""Split a lockstep run's steps by where their wall time went, from the nodes' timelines.

``python -m bench.step_split SIMULATOR.npz CONTROLLER.npz`` reads the
files the simulator and the controller wrote with ``timeline_file`` set, and prints as
JSON the mean and median of each part of a step (see
:data:`tether_formation.records.step_timeline.PARTS`) in microseconds and its share of the
period. The control period is the smallest spacing of the simulator's state stamps.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from tether_formation.records.step_timeline import PARTS, step_parts, summary_us


def load(path: str) -> dict[str, np.ndarray]:
    """Return the arrays of a timeline file."""
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def control_period_ns(simulator: dict[str, np.ndarray]) -> int:
    """Return the smallest spacing of the simulator's state stamps: the control period."""
    spacing = np.diff(np.unique(simulator['state_out_begin_key']))
    if not len(spacing):
        raise ValueError('the simulator timeline has fewer than two states')
    return int(spacing.min())


def main(argv: list[str] | None = None) -> int:
    """Print the split of the steps as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('simulator', help="the simulator's timeline_file")
    parser.add_argument('controller', help="the controller's timeline_file")
    args = parser.parse_args(argv)
    sim, ctl = load(args.simulator), load(args.controller)
    parts = step_parts(sim, ctl, control_period_ns(sim))
    print(json.dumps({'steps': int(len(parts['period'])), 'parts': summary_us(parts),
                      'descriptions': PARTS,
                      'dropped_marks': int(sim['dropped'] + ctl['dropped'])}, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
