"""Every executable's parameter schema, for the tools that check or document parameters."""

from __future__ import annotations

from .fault_relay_node import RELAY_SPECS
from .params import ParamSpec
from .planner_config import PLANNER_NODE_SPECS
from .recorder_node import RECORDER_SPECS
from .simulator_node import SIMULATOR_SPECS
from .tension_controller_node import CONTROLLER_SPECS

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
