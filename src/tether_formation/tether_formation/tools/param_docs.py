"""Print the parameter reference of every node as Markdown, from the nodes' own schemas.

``python -m tether_formation.tools.param_docs`` prints what doc/parameters.md holds
between its ``<!-- parameters -->`` markers; a test keeps the two identical.
``--write doc/parameters.md`` replaces the block in place.
"""

from __future__ import annotations

import argparse

from ..interface.param_schema import markdown_table
from ..schemas.executables import EXECUTABLE_SPECS
from ..schemas.shared import FORMATION_SPECS, LAW_SPECS

BEGIN, END = '<!-- parameters -->\n', '<!-- /parameters -->'


def render() -> str:
    """Return the Markdown parameter reference."""
    shared = {s.name for s in FORMATION_SPECS + LAW_SPECS}
    parts = ['Shared by the simulator, the controller, the planner and the recorder '
             '(config/formation.yaml states them, under `/**:`):', '',
             markdown_table(FORMATION_SPECS), '',
             'Shared by the tension controller, which flies plans with them, and the '
             'planner, which makes and validates plans for them (in config/formation.yaml '
             'too):',
             '', markdown_table(LAW_SPECS)]
    for name, specs in EXECUTABLE_SPECS.items():
        own = [s for s in specs if s.name not in shared]
        parts += ['', f'`{name}`:', '', markdown_table(own)]
    return '\n'.join(parts) + '\n'


def write(path: str) -> None:
    """Replace the parameter block of the Markdown file ``path``."""
    with open(path, encoding='utf-8') as f:
        text = f.read()
    start = text.index(BEGIN) + len(BEGIN)
    end = text.index(END)
    with open(path, 'w', encoding='utf-8') as f:
        f.write(text[:start] + render() + text[end:])


if __name__ == '__main__':
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--write', metavar='MARKDOWN',
                        help='update this file in place (doc/parameters.md)')
    options = parser.parse_args()
    if options.write:
        write(options.write)
    else:
        print(render(), end='')
