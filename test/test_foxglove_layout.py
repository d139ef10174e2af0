"""The shipped Foxglove layout: generated from the suite's names, and plotting what it says."""

from __future__ import annotations

import json
import os
import re

import numpy as np
from sensor_msgs.msg import JointState
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.scaling import Scaling
from tether_formation.dynamics.state import (
    joint_arrays, JOINT_NAMES, state_from_boundary, TETHER_NAMES,
)
from tether_formation.tools.foxglove_layout import layout, render

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED = os.path.join(ROOT, 'config', 'foxglove_layout.json')
PATH = re.compile(r'^(?P<topic>/[\w/]+)\.(?P<field>\w+)\[(?P<index>\d+)\]$')


def _series(doc: dict) -> list[dict]:
    return [s for panel in doc['configById'].values() for s in panel.get('paths', [])]


def test_shipped_layout_is_the_generated_one():
    with open(SHIPPED, encoding='utf-8') as f:
        assert f.read() == render(), 'regenerate: python -m tether_formation.tools.' \
            'foxglove_layout --write config/foxglove_layout.json'


def test_every_plotted_series_reads_the_joint_its_label_names():
    """Evaluate each message path on messages built the way the nodes build them."""
    model = FormationModel([1.0, 1.0, 1.0])
    scaling = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
    x = state_from_boundary([-110.0, 2.5, 1.5, 0.4, 0.7, 0.1, -0.2], 0.3)
    position, velocity = joint_arrays(x, model, scaling)
    state = JointState(name=list(JOINT_NAMES), position=position.tolist(),
                       velocity=velocity.tolist(), effort=[0.0, 0.0, 11.0, 22.0, 33.0])
    # A tension command: lengths 1000 m more than flown, tensions 1, 2, 3 N.
    command = JointState(name=list(TETHER_NAMES), position=(position[2:] + 1000.0).tolist(),
                         velocity=velocity[2:].tolist(), effort=[1.0, 2.0, 3.0])
    # The true state of a noisy run: the same joints, other values.
    truth = JointState(name=list(JOINT_NAMES), position=(position + 0.5).tolist(),
                       velocity=(velocity - 0.25).tolist(), effort=state.effort)
    messages = {'/formation/state': state, '/formation/tension_cmd': command,
                '/formation/true_state': truth}
    series = _series(layout())
    # Lengths flown, commanded, true; spin rates flown, true; tensions commanded, applied.
    assert len(series) == 3 * 3 + 2 * 2 + 2 * 3
    for s in series:
        match = PATH.match(s['value'])
        assert match, s['value']
        msg = messages[match['topic']]
        value = getattr(msg, match['field'])[int(match['index'])]
        joint = s['label'].split()[0].rstrip("'")
        expected = getattr(msg, match['field'])[list(msg.name).index(joint)]
        assert value == expected and np.isfinite(value), s
        assert s['timestampMethod'] == 'headerStamp'  # simulated time, not reception


def test_markers_are_shown_in_the_orbital_frame_and_a_namespace_moves_every_topic():
    doc = layout('/sat_a')
    view = doc['configById']['3D!formation']
    assert view['followTf'] == 'orbital_frame'
    assert list(view['topics']) == ['/sat_a/formation/satellites']
    assert all(s['value'].startswith('/sat_a/formation/') for s in _series(doc))
    assert json.loads(render('/sat_a')) == doc
