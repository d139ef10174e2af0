"""Print the parameter reference of every node as Markdown, from the nodes' own schemas.

``python -m tether_formation.tools.param_docs`` prints what README.md holds between its
``<!-- parameters -->`` markers; a test keeps the two identical.
"""

from __future__ import annotations

from ..planner_node import NODE_SPECS as PLANNER_NODE_SPECS
from ..recorder_node import RECORDER_SPECS
from ..ros_common import FORMATION_SPECS
from ..ros_params import markdown_table
from ..simulator_node import SIMULATOR_SPECS
from ..tension_controller_node import CONTROLLER_SPECS

NODES = (
    ('simulator', SIMULATOR_SPECS),
    ('tension_controller', CONTROLLER_SPECS),
    ('planner', PLANNER_NODE_SPECS),
    ('recorder', RECORDER_SPECS),
)


def render() -> str:
    """Return the Markdown parameter reference."""
    shared = {s.name for s in FORMATION_SPECS}
    parts = ['Shared by every node (put them under `/**:` in a parameter file):', '',
             markdown_table(FORMATION_SPECS)]
    for name, specs in NODES:
        own = [s for s in specs if s.name not in shared]
        parts += ['', f'`{name}`:', '', markdown_table(own)]
    return '\n'.join(parts) + '\n'


if __name__ == '__main__':
    print(render(), end='')
