"""The simulator node's truth model over its topics, in-process: truth topic, noise, faults.

The node is driven as a user drives it: a second node publishes the commands, receives
formation/state and formation/true_state, and changes parameters through the parameter
service; the controller and the recorder join where a closed loop or a summary is
checked. The physics of the truth model (noise moments, seeds, the dispersed start, the
lag) is checked on the run object itself in test_simulation_run.py; here every number is
checked against an independent computation too: the SI conversions done here, the
model's geometry, and the offline core loop with the same masses.
"""

from __future__ import annotations

import os

import numpy as np
from process_helpers import (
    CONFIG_DIR, in_process_ros, MODEL_LAW, params_args, write_params,
)
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from simulator_peer import SimulatorPeer
from tether_formation.control.control_law import TensionLaw
from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.scaling import Scaling
from tether_formation.dynamics.state import (
    JOINT_NAMES, state_from_boundary, state_from_joint_arrays,
)
from tether_formation.interface.topics import TRUE_STATE_TOPIC
from tether_formation.records.json_file import read_json
from tether_formation.ros.recorder_node import RecorderNode
from tether_formation.ros.simulator_node import SimulatorNode
from tether_formation.ros.tension_controller_node import TensionControllerNode

STATION_KEEPING = os.path.join(CONFIG_DIR, 'station_keeping.yaml')
pytestmark = pytest.mark.ros
L = 10000.0
SCALING = Scaling.create([100.0, 100.0, 100.0], 500.0, L)


@pytest.fixture(scope='module', autouse=True)
def ros():
    with in_process_ros(7):
        yield


def _peer(tmp_path, name='sim', **values) -> SimulatorPeer:
    override = write_params(str(tmp_path / f'{name}.yaml'), {'simulator': {
        'start_after_subscribers': 1, 'shutdown_at_end': False, 'lockstep_resend_s': 0.05,
        **values}})
    return SimulatorPeer(SimulatorNode(cli_args=params_args(STATION_KEEPING, override)))


def _arrays(msgs) -> np.ndarray:
    return np.array([list(m.position) + list(m.velocity) + list(m.effort) for m in msgs])


def test_the_model_world_publishes_no_truth(tmp_path):
    peer = _peer(tmp_path)
    try:
        names = [t for t, _ in peer.simulator.get_publisher_names_and_types_by_node(
            'simulator', peer.simulator.get_namespace())]
        assert '/' + TRUE_STATE_TOPIC not in names
        peer.fly(2)
        assert not peer.true_states
    finally:
        peer.destroy()


def test_without_noise_the_truth_topic_is_the_state_bit_for_bit(tmp_path):
    # Scale and bias on, no measurement noise: both topics carry the same state, and the
    # applied tension is (1 + scale) command + bias, in newtons.
    peer = _peer(tmp_path, truth={'tension_scale': [0.1, -0.2, 0.0],
                                  'tension_bias_n': [0.5, 0.0, -0.25]})
    try:
        peer.fly(5, tensions_n=2.0)
        peer.spin_until(lambda: len(peer.true_states) >= len(peer.states))
        assert np.array_equal(_arrays(peer.states), _arrays(peer.true_states))
        np.testing.assert_allclose(peer.states[-1].effort[2:], [2.2 + 0.5, 1.6, 2.0 - 0.25],
                                   rtol=1e-12)
        assert list(peer.true_states[-1].name) == list(JOINT_NAMES)
    finally:
        peer.destroy()


def test_measured_states_carry_noise_and_tether_3_follows_their_geometry(tmp_path):
    peer = _peer(tmp_path, truth={'noise': {'length_m': 2.0, 'angle_deg': 0.01}, 'seed': 3})
    try:
        peer.fly(10, tensions_n=1.2)
        peer.spin_until(lambda: len(peer.true_states) >= len(peer.states))
        noisy, true = _arrays(peer.states[1:]), _arrays(peer.true_states[1:])
        assert list(peer.states[-1].name) == list(JOINT_NAMES)
    finally:
        peer.destroy()
    # Columns: theta_1, theta_2, tether 1..3 (rad, m), then their rates; efforts alike.
    errors = noisy - true
    assert np.all(errors[:, [0, 1, 2, 3, 4]] != 0.0)
    assert np.all(np.abs(errors[:, [2, 3]]) < 5 * 2.0)
    assert np.array_equal(noisy[:, 10:], true[:, 10:])  # the applied tensions are exact
    model = FormationModel([1.0, 1.0, 1.0])
    for row in noisy[-3:]:
        x = state_from_joint_arrays(row[:5], row[5:10], SCALING)
        assert row[4] == pytest.approx(model.length_state(x)[0][2] * L, rel=1e-12)


def test_a_resent_state_repeats_its_noise(tmp_path):
    peer = _peer(tmp_path, truth={'noise': {'length_m': 5.0}})
    try:
        peer.fly(2)
        peer.spin_until(lambda: len(peer.states) >= 5)  # unanswered: sent again
        stamps = {(m.header.stamp.sec, m.header.stamp.nanosec) for m in peer.states[-3:]}
        assert stamps == {(2, 0)}
        assert len({tuple(m.position) for m in peer.states[-3:]}) == 1
        assert peer.states[-1].position[2] != peer.true_states[-1].position[2]
    finally:
        peer.destroy()


def _set(peer: SimulatorPeer, parameter: Parameter):
    """Set one simulator parameter through its parameter service; return the result."""
    client = AsyncParameterClient(peer.node, 'simulator')
    peer.spin_until(lambda: client.wait_for_services(timeout_sec=0.0))
    future = client.set_parameters([parameter])
    peer.spin_until(future.done)
    return future.result().results[0]


def test_an_actuation_error_changed_at_run_time_acts_from_the_next_step(tmp_path):
    peer = _peer(tmp_path)
    try:
        peer.fly(2, tensions_n=2.0)
        result = _set(peer, Parameter('truth.tension_scale', value=[0.5, 0.0, 0.0]))
        assert result.successful
        peer.fly(1, tensions_n=2.0)
        np.testing.assert_allclose(peer.states[-1].effort[2:], [3.0, 2.0, 2.0], rtol=1e-12)
        assert peer.states[-2].effort[2] == pytest.approx(2.0)
        refused = _set(peer, Parameter('truth.seed', value=4))
        assert not refused.successful and 'read-only' in refused.reason
    finally:
        peer.destroy()


def test_a_simulator_with_other_masses_flies_the_offline_loop_with_those_masses(tmp_path):
    """The controller's model has 100 kg each, the world 105, 100, 95 kg.

    Both nodes over DDS in this process. Independent computation: the core integrator
    with the world's masses and Eq. 22 with the controller's, holding the first lengths
    (what the controller does without a plan), one command per second. They agree to
    1e-9; the mismatch itself moves the state by far more than that (the Eq. 22 length
    offset (u0_true - u0_model) / k1).
    """
    masses = [105.0, 100.0, 95.0]
    steps = 600
    peer = _peer(tmp_path, 'masses', masses_kg=masses, end_time_s=float(steps))
    # The model's law, as the offline loop flies it (no estimator, no guard).
    ctl = TensionControllerNode(cli_args=params_args(
        STATION_KEEPING, write_params(str(tmp_path / 'model.yaml'), MODEL_LAW)))
    peer.executor.add_node(ctl)
    try:
        peer.spin_until(lambda: peer.last_stamp_ns() >= steps * 1_000_000_000, timeout_s=60.0)
        final = peer.states[-1]
    finally:
        peer.executor.remove_node(ctl)
        ctl.destroy_node()
        peer.destroy()
    x_node = state_from_joint_arrays(final.position, final.velocity, SCALING)
    x = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.0)
    world = FormationModel.from_masses(masses)
    integrator = HeldTensionIntegrator(world, 1e-10, 1e-12)
    law = TensionLaw(FormationModel.from_masses([100.0] * 3), 100.0, 10.0, 0.0, 1000.0)
    hold, _ = law.model.length_state(x)
    dt = SCALING.to_tau(1.0)
    x_matched = x.copy()
    matched = HeldTensionIntegrator(law.model, 1e-10, 1e-12)
    for _ in range(steps):
        x = integrator.step(x, law.evaluate(x, hold).tensions, dt)
        x_matched = matched.step(x_matched, law.evaluate(x_matched, hold).tensions, dt)
    # The joint values carry ~1e-16 relative rounding of the SI conversion.
    np.testing.assert_allclose(x_node, x, rtol=0.0, atol=1e-9)
    lam_node, _ = world.length_state(x_node)
    lam_matched, _ = law.model.length_state(x_matched)
    assert np.max(np.abs(lam_node - lam_matched)) > 1e-5


def test_the_recorder_summarises_the_truth_and_keeps_the_measured_state_aside(tmp_path):
    override = write_params(str(tmp_path / 'rec.yaml'), {'recorder': {
        'output_dir': str(tmp_path / 'record'), 'bag': {'enabled': False}}})
    recorder = RecorderNode(cli_args=params_args(STATION_KEEPING, override))
    peer = _peer(tmp_path, truth={'noise': {'length_m': 50.0, 'angle_deg': 0.1}},
                 start_after_subscribers=2)
    try:
        # The recorder subscribes to formation/true_state once it sees it: let it, before
        # the run's first state goes out.
        sim = peer.simulator
        while min(sim.state_pub.get_subscription_count(),
                  sim.true_state_pub.get_subscription_count()) < 2:
            rclpy.spin_once(recorder, timeout_sec=0.01)
        peer.executor.add_node(recorder)
        peer.fly(4)
        peer.spin_until(lambda: len(peer.true_states) >= 5)
        peer.spin_until(lambda: recorder.truth.states == 5 and recorder.record.states == 5,
                        'the recorder to have them too')
        final_true = peer.true_states[-1]
        summary = read_json(recorder.write_summary())
    finally:
        peer.executor.remove_node(recorder)
        recorder.destroy_node()
        peer.destroy()
    x_true = state_from_joint_arrays(final_true.position, final_true.velocity, SCALING)
    assert summary['errors_from'] == 'formation/true_state'
    assert summary['true_states_recorded'] == 5
    final, measured = summary['final_state'], summary['measured']['final_state']
    model = FormationModel([1.0, 1.0, 1.0])
    lam, _ = model.length_state(x_true)
    np.testing.assert_allclose(final['lengths'], lam, rtol=1e-12)
    assert final['theta_1_rad'] == pytest.approx(x_true[0], abs=1e-15)
    # The measured lengths are off by the noise: 50 m is 5e-3 L.
    assert 0.0 < abs(measured['lengths'][0] - lam[0]) < 5 * 5e-3
