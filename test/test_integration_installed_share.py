"""The installed package runs from its share directory alone, as ``ros2 run`` users run it.

``ros2 run tether_formation simulator --ros-args --params-file <share>/config/formation.yaml
--params-file <share>/config/station_keeping.yaml``, started outside the source tree: the
simulator reads the formation from the first file and the run from the second, and
publishes the formation's state.
"""

from __future__ import annotations

import os
import signal
import subprocess

from ament_index_python.packages import get_package_prefix, get_package_share_directory
import numpy as np
from process_helpers import next_domain, Probe, ROOT
import pytest
from sensor_msgs.msg import JointState
from tether_formation.ros.common import STREAM_QOS

L = 10000.0  # reference_length_m of config/formation.yaml, m


@pytest.mark.integration
def test_simulator_runs_from_the_installed_share_directory(tmp_path):
    share = os.path.join(get_package_share_directory('tether_formation'), 'config')
    exe = os.path.join(get_package_prefix('tether_formation'), 'lib', 'tether_formation',
                       'simulator')
    cwd = tmp_path / 'elsewhere'
    cwd.mkdir()
    assert not os.path.realpath(str(cwd)).startswith(os.path.realpath(ROOT) + os.sep)
    domain = next_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    log_path = tmp_path / 'simulator.log'
    probe = Probe(domain)
    states = []
    probe.node.create_subscription(JointState, 'formation/state', states.append, STREAM_QOS)
    with open(log_path, 'w', encoding='utf-8') as log:
        sim = subprocess.Popen(
            [exe, '--ros-args', '--params-file', os.path.join(share, 'formation.yaml'),
             '--params-file', os.path.join(share, 'station_keeping.yaml')],
            cwd=str(cwd), env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        try:
            probe.wait_for(lambda: bool(states) or sim.poll() is not None, 30.0,
                           'a state from the simulator')
        except AssertionError:
            raise AssertionError(log_path.read_text()[-2000:])
        assert states, log_path.read_text()[-2000:]
    finally:
        if sim.poll() is None:
            sim.send_signal(signal.SIGINT)
            try:
                sim.wait(10.0)
            except subprocess.TimeoutExpired:
                sim.kill()
                sim.wait(5.0)
        probe.close()
    # station_keeping.yaml: all three tethers at L, stamped from its start time zero.
    first = states[0]
    np.testing.assert_allclose(np.array(first.position[2:5]) / L, 1.0, atol=1e-6)
    assert first.header.stamp.sec == 0
    assert sim.returncode == 0, log_path.read_text()[-2000:]
