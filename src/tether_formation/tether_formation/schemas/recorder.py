"""The recorder's parameters: the formation, where the run is written, when to start."""

from __future__ import annotations

from .shared import FORMATION_SPECS
from ..interface.param_schema import ParamSpec

RECORDER_SPECS = FORMATION_SPECS + (
    ParamSpec('output_dir', 'results/run', 'Directory of summary.json', read_only=True),
    ParamSpec('simulator_name', '/simulator',
              'Fully qualified name of the simulator whose /diagnostics give the halt '
              'reason in summary.json (the end itself comes on formation/run_status)',
              read_only=True),
    ParamSpec('stop_with_simulator', True,
              'Exit once formation/run_status says the run finished or halted (after the '
              'final state and the last reports, at most 3 s later)'),
    ParamSpec('start_after_command_publishers', 1,
              'Subscribe to formation/state (and so count as a listener for a simulator that '
              'waits for its listeners) only once formation/tension_cmd has this many '
              'publishers, so that the commands of the first steps are recorded too; 0: at '
              'once', '', read_only=True, low=0, high=100),
    ParamSpec('bag.enabled', True, 'Record the run into a rosbag2 bag (MCAP storage)',
              read_only=True),
    ParamSpec('bag.path', '',
              'Bag directory, which must not exist yet (empty: <output_dir>/bag)',
              read_only=True),
)
