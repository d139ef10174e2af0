"""The simulator node's truth model, in-process: noise, lag, truth topic, seeds, masses.

The node is stepped through its own callbacks (as tools/step_profile does), the
controller too where a closed loop is flown; every number is checked against an
independent computation: SI conversions done here from Kepler's law, the closed form of
the lag, sample statistics, and the offline core loop with the same masses.
"""

from __future__ import annotations

import math
import os

import numpy as np
from process_helpers import CONFIG_DIR, in_process_ros, params_args, write_params
import pytest
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from tether_formation.control.control_law import TensionLaw
from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.state import (
    JOINT_NAMES, state_from_boundary, state_from_joint_arrays,
)
from tether_formation.interface.topics import TRUE_STATE_TOPIC
from tether_formation.records.json_file import read_json
from tether_formation.ros.recorder_node import RecorderNode
from tether_formation.ros.simulator_node import SimulatorNode
from tether_formation.ros.tension_controller_node import TensionControllerNode
from tether_formation.world.simulated_world import INITIAL_STREAM, truth_rng

STATION_KEEPING = os.path.join(CONFIG_DIR, 'station_keeping.yaml')
pytestmark = pytest.mark.ros
W = math.sqrt(398600.4418e9 / 6878.137e3 ** 3)  # rad/s at 500 km
L = 10000.0
TENSION_UNIT_N = 300.0 * W ** 2 * L  # m w^2 L of three 100 kg satellites


@pytest.fixture(scope='module', autouse=True)
def ros():
    with in_process_ros(7):
        yield


def _simulator(tmp_path, name='sim', **values) -> SimulatorNode:
    override = write_params(str(tmp_path / f'{name}.yaml'), {'simulator': {
        'start_after_subscribers': 0, 'shutdown_at_end': False, **values}})
    return SimulatorNode(cli_args=params_args(STATION_KEEPING, override))


def _command(t: float, tensions_n) -> JointState:
    msg = JointState(name=['tether_1', 'tether_2', 'tether_3'],
                     effort=[float(v) for v in np.broadcast_to(tensions_n, 3)])
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9))
    return msg


class _Capture:
    """Stands in for a publisher: keeps the messages (CDR bytes) it is given."""

    def __init__(self) -> None:
        self.sent: list[JointState] = []
        self.raw: list[bytes] = []

    def publish(self, data) -> None:
        self.raw.append(data)
        self.sent.append(deserialize_message(data, JointState))

    def get_subscription_count(self) -> int:
        return 1


def _captured(node: SimulatorNode) -> tuple[_Capture, _Capture | None]:
    state = _Capture()
    node.state_pub = state
    truth = None
    if node.true_state_pub is not None:
        truth = _Capture()
        node.true_state_pub = truth
    return state, truth


def _fly_open_loop(node: SimulatorNode, steps: int, tensions_n=1.5) -> None:
    for k in range(steps):
        node._on_command(_command(float(k), tensions_n))
    assert node.step_index == steps, node.halt_reason


def _arrays(msgs: list[JointState]) -> np.ndarray:
    return np.array([list(m.position) + list(m.velocity) for m in msgs])


def test_the_model_world_publishes_no_truth_and_takes_the_fast_path(tmp_path):
    node = _simulator(tmp_path)
    try:
        assert node.world is None and node.true_state_pub is None
        names = [t for t, _ in node.get_publisher_names_and_types_by_node(
            'simulator', node.get_namespace())]
        assert '/' + TRUE_STATE_TOPIC not in names
    finally:
        node.destroy_node()


def test_without_noise_the_truth_topic_is_the_state_bit_for_bit(tmp_path):
    # Scale and bias on, no measurement noise: both topics carry the same state, and the
    # applied tension is (1 + scale) command + bias, in newtons.
    node = _simulator(tmp_path, truth={'tension_scale': [0.1, -0.2, 0.0],
                                       'tension_bias_n': [0.5, 0.0, -0.25]})
    try:
        assert node.true_state_pub is not None
        state, truth = _captured(node)
        _fly_open_loop(node, 5, tensions_n=2.0)
        assert len(state.sent) == len(truth.sent) == 5
        for a, b in zip(state.sent, truth.sent):
            assert list(a.position) == list(b.position)
            assert list(a.velocity) == list(b.velocity) and list(a.effort) == list(b.effort)
        np.testing.assert_allclose(state.sent[-1].effort[2:], [2.2 + 0.5, 1.6, 2.0 - 0.25],
                                   rtol=1e-12)
    finally:
        node.destroy_node()


def test_measurement_noise_on_formation_state_has_its_moments(tmp_path):
    sigma_si = {'angle_deg': 0.01, 'rate_deg_s': 1e-4, 'length_m': 2.0,
                'length_rate_m_s': 0.01}
    # Open loop (held tensions) for 100 s: short enough for the triangle to keep its shape.
    node = _simulator(tmp_path, truth={'noise': sigma_si, 'seed': 3}, control_period_s=0.05)
    steps = 2000
    try:
        state, truth = _captured(node)
        for k in range(steps):
            node._on_command(_command(0.05 * k, 1.2))
        assert node.step_index == steps, node.halt_reason
        noisy, true = _arrays(state.sent[1:]), _arrays(truth.sent[1:])
    finally:
        node.destroy_node()
    errors = noisy - true
    # Columns: theta_1, theta_2, tether 1..3 (rad, m), then their rates (rad/s, m/s).
    expected = {0: math.radians(0.01), 1: math.radians(0.01), 2: 2.0, 3: 2.0,
                5: math.radians(1e-4), 6: math.radians(1e-4), 7: 0.01, 8: 0.01}
    for column, sigma in expected.items():
        e = errors[:, column]
        assert abs(e.mean()) < 5.0 * sigma / math.sqrt(steps), column
        assert abs(e.std() / sigma - 1.0) < 5.0 / math.sqrt(2 * steps), (column, e.std())
    # Tether 3 follows from the geometry of the noisy state, not from a draw of its own.
    assert np.std(errors[:, 4]) > 0.0
    model = FormationModel([1.0, 1.0, 1.0])
    for msg in state.sent[-3:]:
        x = state_from_joint_arrays(np.asarray(msg.position), np.asarray(msg.velocity),
                                    _scaling())
        lam, _ = model.length_state(x)
        assert msg.position[4] == pytest.approx(lam[2] * L, rel=1e-12)


def _scaling():
    from tether_formation.dynamics.scaling import Scaling
    return Scaling.create([100.0, 100.0, 100.0], 500.0, L)


def test_a_resent_state_repeats_its_noise(tmp_path):
    node = _simulator(tmp_path, truth={'noise': {'length_m': 5.0}})
    try:
        state, _ = _captured(node)
        _fly_open_loop(node, 2)
        node._publish_state()  # what the lockstep resend does
        assert list(state.sent[-1].position) == list(state.sent[-2].position)
    finally:
        node.destroy_node()


def _flight(tmp_path, name, **truth) -> np.ndarray:
    node = _simulator(tmp_path, name, truth=truth)
    try:
        state, _ = _captured(node)
        _fly_open_loop(node, 30, tensions_n=1.4)
        return np.array([list(m.position) + list(m.velocity) + list(m.effort)
                         for m in state.sent])
    finally:
        node.destroy_node()


def test_the_same_seed_repeats_a_run_and_another_does_not(tmp_path):
    truth = {'tension_noise': 0.02, 'noise': {'angle_deg': 0.01, 'length_m': 1.0},
             'initial_sigma': {'angle_deg': 0.2, 'length_m': 10.0}}
    first = _flight(tmp_path, 'a', seed=5, **truth)
    again = _flight(tmp_path, 'b', seed=5, **truth)
    other = _flight(tmp_path, 'c', seed=6, **truth)
    assert np.array_equal(first, again)
    assert not np.any(np.all(first == other, axis=1))  # every state differs


def test_the_start_is_dispersed_once_by_the_seeds_initial_stream(tmp_path):
    node = _simulator(tmp_path, truth={'seed': 9, 'initial_sigma': {
        'angle_deg': 0.5, 'rate_deg_s': 1e-3, 'length_m': 20.0, 'length_rate_m_s': 0.05}})
    try:
        nominal = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.0)
        sigma = np.array([math.radians(0.5)] * 2 + [20.0 / L] * 2
                         + [math.radians(1e-3) / W] * 2 + [0.05 / (W * L)] * 2)
        expected = nominal + sigma * truth_rng(9, INITIAL_STREAM).standard_normal(8)
        np.testing.assert_allclose(node.x, expected, rtol=1e-9, atol=1e-15)
    finally:
        node.destroy_node()


def test_the_lag_gives_the_closed_form_mean_tension_over_each_period(tmp_path):
    # Period 1 s, lag 3 s: at rest at 1.5 N after the first step, then a step to 3.0 N.
    tau = 3.0
    node = _simulator(tmp_path, truth={'tension_lag_s': [tau, tau, 0.0]})
    try:
        state, truth = _captured(node)
        node._on_command(_command(0.0, 1.5))
        for k in range(1, 6):
            node._on_command(_command(float(k), 3.0))
        efforts = np.array([m.effort[2:] for m in truth.sent])
    finally:
        node.destroy_node()
    # The states after each step (the first state went out before the capture).
    np.testing.assert_allclose(efforts[0], [1.5, 1.5, 1.5], rtol=1e-12)
    for k in range(1, 6):  # the mean over [k - 1, k] s of the step's closed form
        mean = 3.0 - 1.5 * tau * (math.exp(-(k - 1) / tau) - math.exp(-k / tau))
        np.testing.assert_allclose(efforts[k], [mean, mean, 3.0], rtol=1e-9)


def test_an_actuation_error_changed_at_run_time_acts_from_the_next_step(tmp_path):
    node = _simulator(tmp_path)
    try:
        state, _ = _captured(node)
        _fly_open_loop(node, 2, tensions_n=2.0)
        result = node.set_parameters([Parameter('truth.tension_scale', value=[0.5, 0.0, 0.0])])
        assert result[0].successful
        node._on_command(_command(2.0, 2.0))
        np.testing.assert_allclose(state.sent[-1].effort[2:], [3.0, 2.0, 2.0], rtol=1e-12)
        assert state.sent[-2].effort[2] == pytest.approx(2.0)
        refused = node.set_parameters([Parameter('truth.seed', value=4)])[0]
        assert not refused.successful and 'read-only' in refused.reason
    finally:
        node.destroy_node()


def _closed_loop(sim: SimulatorNode, ctl: TensionControllerNode, steps: int) -> None:
    """Fly ``steps`` lockstep steps through both nodes' callbacks, messages as CDR bytes."""
    states, commands = _Capture(), _Capture()
    sim.state_pub, ctl.cmd_pub = states, commands
    sim._start()
    for _ in range(steps):
        ctl._on_state(states.sent[-1])
        sim._on_command(commands.sent[-1])
    assert sim.step_index == steps, sim.halt_reason


def test_a_simulator_with_other_masses_flies_the_offline_loop_with_those_masses(tmp_path):
    """The controller's model has 100 kg each, the world 105, 100, 95 kg.

    Independent computation: the core integrator with the world's masses and Eq. 22 with
    the controller's, holding the first lengths (what the controller does without a plan),
    one command per second. They agree to 1e-9; the mismatch itself moves the state by
    far more than that (the Eq. 22 length offset (u0_true - u0_model) / k1).
    """
    masses = [105.0, 100.0, 95.0]
    steps = 600
    override = write_params(str(tmp_path / 'masses.yaml'), {'simulator': {
        'start_after_subscribers': 0, 'shutdown_at_end': False, 'masses_kg': masses}})
    sim = SimulatorNode(cli_args=params_args(STATION_KEEPING, override))
    ctl = TensionControllerNode(cli_args=params_args(STATION_KEEPING))
    try:
        _closed_loop(sim, ctl, steps)
        x_node = sim.x.copy()
    finally:
        ctl.destroy_node()
        sim.destroy_node()
    x = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.0)
    world = FormationModel.from_masses(masses)
    integrator = HeldTensionIntegrator(world, 1e-10, 1e-12)
    law = TensionLaw(FormationModel.from_masses([100.0] * 3), 100.0, 10.0, 0.0, 1000.0)
    hold, _ = law.model.length_state(x)
    dt = W * 1.0
    x_matched = x.copy()
    matched = HeldTensionIntegrator(law.model, 1e-10, 1e-12)
    for _ in range(steps):
        x = integrator.step(x, law.evaluate(x, hold).tensions, dt)
        x_matched = matched.step(x_matched, law.evaluate(x_matched, hold).tensions, dt)
    np.testing.assert_allclose(x_node, x, rtol=0.0, atol=1e-9)
    lam_node, _ = world.length_state(x_node)
    lam_matched, _ = law.model.length_state(x_matched)
    assert np.max(np.abs(lam_node - lam_matched)) > 1e-5


def test_the_truth_names_are_in_the_joint_order(tmp_path):
    node = _simulator(tmp_path, truth={'tension_noise': 0.01})
    try:
        _, truth = _captured(node)
        _fly_open_loop(node, 1)
        assert list(truth.sent[-1].name) == list(JOINT_NAMES)
    finally:
        node.destroy_node()


def test_the_recorder_summarises_the_truth_and_keeps_the_measured_state_aside(tmp_path):
    node = _simulator(tmp_path, truth={'noise': {'length_m': 50.0, 'angle_deg': 0.1}})
    try:
        state, truth = _captured(node)
        _fly_open_loop(node, 4)
        x_true = node.x.copy()
    finally:
        node.destroy_node()
    override = write_params(str(tmp_path / 'rec.yaml'), {'recorder': {
        'output_dir': str(tmp_path / 'record'), 'bag': {'enabled': False}}})
    recorder = RecorderNode(cli_args=params_args(STATION_KEEPING, override))
    try:
        for noisy, true in zip(state.raw, truth.raw):
            recorder._on_state_data(noisy)
            recorder._on_true_state_data(true)
        summary = read_json(recorder.write_summary())
    finally:
        recorder.destroy_node()
    assert summary['errors_from'] == 'formation/true_state'
    assert summary['true_states_recorded'] == 4
    final, measured = summary['final_state'], summary['measured']['final_state']
    model = FormationModel([1.0, 1.0, 1.0])
    lam, _ = model.length_state(x_true)
    np.testing.assert_allclose(final['lengths'], lam, rtol=1e-12)
    assert final['theta_1_rad'] == pytest.approx(x_true[0], abs=1e-15)
    # The measured lengths are off by the noise: 50 m is 5e-3 L.
    assert 0.0 < abs(measured['lengths'][0] - lam[0]) < 5 * 5e-3
