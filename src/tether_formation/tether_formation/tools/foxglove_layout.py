"""A Foxglove layout for the suite's bags and live topics, from the suite's own names.

``python -m tether_formation.tools.foxglove_layout [--namespace NS] [--write FILE]``
prints (or writes) the layout: the formation's markers in ``orbital_frame`` seen from
above the orbital plane, and plots of the tether lengths, the spin rates and the
tensions against simulated time (header stamps), commanded beside flown where both
exist. ``config/foxglove_layout.json`` is this tool's output for the root namespace; a
test keeps the two identical.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from ..dynamics.state import JOINT_NAMES, TETHER_NAMES
from ..interface.topics import (
    in_namespace, MARKERS_TOPIC, STATE_TOPIC, TENSION_TOPIC, TRUE_STATE_TOPIC,
)
from ..ros.common import ORBITAL_FRAME

# One colour per tether and per spin rate, the same in every plot.
_COLOURS = ('#1f77b4', '#ff7f0e', '#2ca02c')


def _series(topic: str, field: str, joint: str, label: str, colour: str,
            dashed: bool = False) -> dict[str, Any]:
    """Return one plotted series: ``field[index of joint]`` of ``topic``."""
    index = (TETHER_NAMES if topic.endswith(TENSION_TOPIC) else JOINT_NAMES).index(joint)
    series = {'value': f'{topic}.{field}[{index}]', 'enabled': True,
              'timestampMethod': 'headerStamp', 'label': label, 'color': colour}
    if dashed:
        series['lineSize'] = 1
    return series


def _plot(title: str, unit: str, paths: list[dict[str, Any]]) -> dict[str, Any]:
    return {'title': f'{title} ({unit})', 'paths': paths, 'showLegend': True,
            'legendDisplay': 'floating', 'showXAxisLabels': True, 'showYAxisLabels': True,
            'isSynced': True, 'xAxisVal': 'timestamp'}


def layout(namespace: str = '') -> dict[str, Any]:
    """Return the layout for a run in ``namespace`` ('' for the root namespace)."""
    state = in_namespace(STATE_TOPIC, namespace)
    truth = in_namespace(TRUE_STATE_TOPIC, namespace)
    command = in_namespace(TENSION_TOPIC, namespace)
    # "flown" is what the controller sees; "true" (thin) is there only when the
    # simulator's truth model is on (formation/true_state), and differs with noise on.
    lengths = [_series(state, 'position', t, f'{t} flown', c)
               for t, c in zip(TETHER_NAMES, _COLOURS)]
    lengths += [_series(command, 'position', t, f'{t} commanded', c, dashed=True)
                for t, c in zip(TETHER_NAMES, _COLOURS)]
    lengths += [_series(truth, 'position', t, f'{t} true', c, dashed=True)
                for t, c in zip(TETHER_NAMES, _COLOURS)]
    spins = [_series(state, 'velocity', j, f"{j}' flown", c)
             for j, c in zip(JOINT_NAMES[:2], _COLOURS)]
    spins += [_series(truth, 'velocity', j, f"{j}' true", c, dashed=True)
              for j, c in zip(JOINT_NAMES[:2], _COLOURS)]
    tensions = [_series(command, 'effort', t, f'{t} commanded', c)
                for t, c in zip(TETHER_NAMES, _COLOURS)]
    # Applied over the last period: the command through the truth model (lag, errors).
    tensions += [_series(state, 'effort', t, f'{t} applied', c, dashed=True)
                 for t, c in zip(TETHER_NAMES, _COLOURS)]
    panels = {
        '3D!formation': {
            'followTf': ORBITAL_FRAME, 'followMode': 'follow-pose',
            'topics': {in_namespace(MARKERS_TOPIC, namespace): {'visible': True}},
            # Looking down on the orbital plane: x radial, y along-track.
            'cameraState': {'perspective': False, 'distance': 40000.0, 'phi': 0.0,
                            'thetaOffset': 0.0, 'target': [0.0, 0.0, 0.0],
                            'targetOffset': [0.0, 0.0, 0.0],
                            'targetOrientation': [0.0, 0.0, 0.0, 1.0],
                            'fovy': 45.0, 'near': 0.5, 'far': 1e6},
            'scene': {}, 'layers': {}, 'transforms': {}},
        'Plot!lengths': _plot('Tether lengths', 'm', lengths),
        'Plot!spin_rates': _plot("Spin rates theta_1', theta_2'", 'rad/s', spins),
        'Plot!tensions': _plot('Tensions', 'N', tensions),
    }
    arrangement = {
        'direction': 'row', 'splitPercentage': 45.0, 'first': '3D!formation',
        'second': {'direction': 'column', 'first': 'Plot!lengths',
                   'second': {'direction': 'column', 'first': 'Plot!spin_rates',
                              'second': 'Plot!tensions'}}}
    return {'configById': panels, 'globalVariables': {}, 'userNodes': {},
            'playbackConfig': {'speed': 1.0}, 'layout': arrangement}


def render(namespace: str = '') -> str:
    """Return the layout as the JSON text Foxglove imports."""
    return json.dumps(layout(namespace), indent=2) + '\n'


def main(argv: list[str] | None = None) -> int:
    """Print or write the layout."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--namespace', default='', help='ROS namespace of the run')
    parser.add_argument('--write', metavar='FILE', help='write the layout to FILE')
    args = parser.parse_args(argv)
    text = render(args.namespace)
    if args.write:
        with open(args.write, 'w', encoding='utf-8') as f:
            f.write(text)
    else:
        print(text, end='')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
