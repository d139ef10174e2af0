"""The world estimate in a run's record: the recorder's bag and summary.json, in-process.

A test node stands for the controller: it publishes labelled estimates on
formation/world_estimate with the controller's QoS, one of them before the recorder
exists (the publisher latches it).
"""

from __future__ import annotations

import os

import numpy as np
from process_helpers import CONFIG_DIR, in_process_ros, params_args, write_params
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from spinning import Spinning
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from tether_formation.dynamics.scaling import Scaling
from tether_formation.estimation.world_estimator import WorldEstimate
from tether_formation.records.bag_file import read_bag
from tether_formation.records.json_file import read_json
from tether_formation.records.world_estimate import labelled_estimate
from tether_formation.ros.common import ESTIMATE_TOPIC, PLAN_QOS
from tether_formation.ros.recorder_node import RecorderNode

STATION_KEEPING = os.path.join(CONFIG_DIR, 'station_keeping.yaml')
pytestmark = pytest.mark.ros
SCALING = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)


@pytest.fixture(scope='module', autouse=True)
def ros():
    with in_process_ros(5):
        yield


def _estimate(time_s: float, masses_kg) -> dict[str, float]:
    """Return an estimate labelled as the controller labels it."""
    mu = np.asarray(masses_kg) / SCALING.total_mass
    third = np.full(3, 1.0 / 3.0)
    estimate = WorldEstimate(mu, 0.01 * mu, np.array([1.02, 0.99, 1.0]), 0.01 * third,
                             np.array([1e-4, 0.0, -2e-4]), 1e-5 * third, updates=1234)
    return {'time_s': time_s, **estimate.labelled(SCALING)}


def _message(values: dict[str, float]) -> Float64MultiArray:
    msg = Float64MultiArray(data=list(values.values()))
    msg.layout.dim = [MultiArrayDimension(label=k, size=1, stride=1) for k in values]
    return msg


def test_an_estimate_is_read_label_by_label_and_refused_when_malformed():
    assert labelled_estimate(['time_s', 'mass_1_kg'], [10.0, 99.5]) == {
        'time_s': 10.0, 'mass_1_kg': 99.5}
    for labels, values, reason in ((['time_s'], [1.0, 2.0], '1 labels for 2 values'),
                                   ([], [], 'no values'),
                                   (['time_s', ''], [1.0, 2.0], 'without a label'),
                                   (['a', 'b', 'a'], [1.0, 2.0, 3.0], 'given twice: a')):
        with pytest.raises(ValueError, match=reason):
            labelled_estimate(labels, values)


class _EstimateLink(Spinning):
    """The test's node, publishing estimates, and a recorder started after it."""

    def __init__(self, tmp_path) -> None:
        self.probe = rclpy.create_node('estimate_link')
        self.publisher = self.probe.create_publisher(Float64MultiArray, ESTIMATE_TOPIC,
                                                     PLAN_QOS)
        self.tmp_path = tmp_path
        self.node: RecorderNode | None = None
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.probe)

    def start_recorder(self) -> RecorderNode:
        self.out = self.tmp_path / 'out'
        override = write_params(str(self.tmp_path / 'rec.yaml'), {'recorder': {
            'output_dir': str(self.out), 'start_after_command_publishers': 0}})
        self.node = RecorderNode(cli_args=params_args(STATION_KEEPING, override))
        self.executor.add_node(self.node)
        return self.node

    def summary(self) -> dict:
        self.node.write_summary()
        return read_json(str(self.out / 'summary.json'))

    def close(self) -> None:
        if self.node is not None:
            self.node.on_shutdown()
        self.executor.shutdown()
        self.probe.destroy_node()
        if self.node is not None:
            self.node.destroy_node()


def test_the_recorder_keeps_the_last_estimate_in_its_bag_and_summary(tmp_path):
    link = _EstimateLink(tmp_path)
    try:
        first = _estimate(10.0, [99.0, 101.0, 100.0])
        link.publisher.publish(_message(first))  # before the recorder: latched
        node = link.start_recorder()
        assert 'estimate' not in link.summary()  # absent until one arrives
        link.spin_until(lambda: node.estimate is not None, 'the latched estimate')
        assert node.estimate == first
        # A malformed estimate is refused and leaves the last good one.
        bad = _message(first)
        bad.layout.dim = bad.layout.dim[:-1]
        link.publisher.publish(bad)
        link.spin_until(lambda: node.diagnostics.error_count == 1, 'the refusal')
        assert node.diagnostics.last_error.startswith('rejected world_estimate: ')
        assert node.estimate == first
        last = _estimate(20.0, [98.25, 102.5, 99.25])
        link.publisher.publish(_message(last))
        link.spin_until(lambda: node.estimate['time_s'] == 20.0, 'the last estimate')
        summary = link.summary()
        # Every label with its value, in SI, as sent.
        assert summary['estimate'] == last
        assert list(summary['estimate']) == list(last)
        np.testing.assert_allclose([summary['estimate'][f'mass_{k}_kg'] for k in (1, 2, 3)],
                                   [98.25, 102.5, 99.25], rtol=1e-12)
        assert summary['estimate']['tension_scale_1'] == pytest.approx(0.02, rel=1e-12)
        assert summary['estimate']['updates'] == 1234.0
        topic = f'/{ESTIMATE_TOPIC}'
        assert summary['bag']['messages'][topic] == 3  # the bag holds what arrived
        node.on_shutdown()
        labels = [[d.label for d in msg.layout.dim]
                  for _, _, msg in read_bag(str(link.out / 'bag'), [topic])]
        assert labels == [list(first), list(first)[:-1], list(last)]
    finally:
        link.close()
