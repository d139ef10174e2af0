"""Every executable's parameter schema, by executable name.

For what checks or documents parameters: the flight supervisor, param_docs, each node's
``--help``.
"""

from __future__ import annotations

from .fault_relay import RELAY_SPECS
from .planner import PLANNER_NODE_SPECS
from .recorder import RECORDER_SPECS
from .simulator import SIMULATOR_SPECS
from .tension_controller import CONTROLLER_SPECS
from ..interface.param_schema import ParamSpec

EXECUTABLE_SPECS: dict[str, tuple[ParamSpec, ...]] = {
    'simulator': SIMULATOR_SPECS,
    'tension_controller': CONTROLLER_SPECS,
    'planner': PLANNER_NODE_SPECS,
    'recorder': RECORDER_SPECS,
    'fault_relay': RELAY_SPECS,
}

# Declared by rclpy itself on every node.
BUILTIN_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service'})


def declared_names(executable: str) -> frozenset[str]:
    """Return every parameter name a node of ``executable`` declares."""
    return frozenset(s.name for s in EXECUTABLE_SPECS[executable]) | BUILTIN_PARAMETERS
