"""The suite's topic names, and where they land in a namespace (ROS-free).

The names are relative, so that a node's namespace (``-r __ns:=/sat_a``) prefixes them;
the tools that read a run's bag qualify them the same way.
"""

from __future__ import annotations

import re

STATE_TOPIC = 'formation/state'
# The true state, where the simulator's truth model adds noise to formation/state.
TRUE_STATE_TOPIC = 'formation/true_state'
TENSION_TOPIC = 'formation/tension_cmd'
# The simulator's echo of the command it held over each step, stamped at the step's end.
HELD_COMMAND_TOPIC = 'formation/held_command'
LENGTHS_TOPIC = 'formation/commanded_lengths'
REFERENCE_TOPIC = 'formation/reference'
PLAN_INFO_TOPIC = 'formation/plan_info'
RUN_STATUS_TOPIC = 'formation/run_status'
# What the controller's estimator makes of the world: masses, tension scales and biases.
ESTIMATE_TOPIC = 'formation/world_estimate'
MARKERS_TOPIC = 'formation/satellites'
DIAGNOSTICS_TOPIC = '/diagnostics'
CLOCK_TOPIC = '/clock'

# A ROS namespace: tokens of letters, digits and underscores (not starting with a digit)
# joined by '/'; leading and trailing '/' are optional here, and '' is the root.
_NAMESPACE = re.compile(r'/?([A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*)?/?')


def normalised_namespace(namespace: str) -> str:
    """Return a namespace as ROS writes it: '' for the root, else '/a/b' (validated).

    Raises
    ------
    ValueError
        For a string that is not a ROS namespace.
    """
    if not _NAMESPACE.fullmatch(namespace) or namespace == '//':
        raise ValueError(f'{namespace!r} is not a ROS namespace (e.g. /sat_a, or / for the '
                         'root)')
    inner = namespace.strip('/')
    return f'/{inner}' if inner else ''


def in_namespace(name: str, namespace: str = '') -> str:
    """Return the fully qualified name of topic ``name`` in ``namespace``.

    Absolute names (``/clock``, ``/diagnostics``) are the same in every namespace.
    """
    if name.startswith('/'):
        return name
    return f'{normalised_namespace(namespace)}/{name}'


def namespaces_of(topics: list[str] | tuple[str, ...], name: str) -> list[str]:
    """Return the namespaces (sorted, '' for the root) in which ``topics`` hold ``name``."""
    suffix = '/' + name
    return sorted(t[:-len(suffix)] for t in topics if t.endswith(suffix))
