"""Node tests in-process: parameter schema, start-up validation, message translation."""

from __future__ import annotations

import dataclasses
import math
import os
import time
from types import SimpleNamespace

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from process_helpers import CONFIG_DIR, in_process_ros, params_args, write_params
import pytest
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from tether_formation.control.control_law import TensionLaw
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.scaling import Scaling
from tether_formation.dynamics.state import (
    joint_arrays, JOINT_NAMES, state_from_boundary, TETHER_NAMES,
)
from tether_formation.planning.maneuvers import (
    ACCELERATION_TENSION_BOUNDS, build_problem, MANEUVERS,
)
from tether_formation.planning.planner import SearchSettings
from tether_formation.planning.problem import ManeuverProblem
from tether_formation.records.json_file import read_json
from tether_formation.ros.common import duration, seconds as stamp_seconds, stamp
from tether_formation.ros.joint_state_wire import JointStateWire
from tether_formation.ros.params import ConfigurationError, markdown_table
from tether_formation.ros.planner_config import PLANNER_SPECS, problem_and_settings
from tether_formation.ros.recorder_node import RECORDER_SPECS, RecorderNode
from tether_formation.ros.simulator_node import SIMULATOR_SPECS, SimulatorNode
from tether_formation.ros.tension_controller_node import CONTROLLER_SPECS, TensionControllerNode
from tether_formation.world.run_protocol import EndReason, RunState, RunStatus
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

STATION_KEEPING = os.path.join(CONFIG_DIR, 'station_keeping.yaml')
pytestmark = pytest.mark.ros


def _joint_state(data: bytes) -> JointState:
    # The simulator and the controller publish states and commands as CDR bytes.
    return deserialize_message(data, JointState)


SEVEN_BOUNDARY = [-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0]


@pytest.fixture(scope='module', autouse=True)
def ros():
    with in_process_ros(9):
        yield


@pytest.fixture
def controller():
    node = TensionControllerNode(cli_args=params_args(STATION_KEEPING))
    yield node
    node.destroy_node()


def test_config_file_is_loaded(controller):
    assert controller.get_parameter('k1').value == 100.0
    assert controller.get_parameter('use_sim_time').value is True
    assert controller.scaling.reference_length_m == 10000.0


@pytest.mark.parametrize('name, value, reason', [
    ('k1', -1.0, 'k1'),
    ('k1', float('nan'), 'k1'),
    ('tension_max', float('inf'), 'tension_max'),
    ('k2', 2e6, 'k2'),
    ('tension_max', 0.0, 'tension_max'),
    ('masses_kg', [1.0, 2.0, 3.0], 'read-only'),
    ('reference_length_m', 5.0, 'read-only'),
])
def test_bad_runtime_changes_are_refused_with_a_reason(controller, name, value, reason):
    before = controller.get_parameter(name).value
    result = controller.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert reason in result.reason
    assert controller.get_parameter(name).value == before
    np.testing.assert_allclose(controller.law.k1, 100.0)


def test_wrong_type_is_refused(controller):
    result = controller.set_parameters([Parameter('k1', value=3)])[0]
    assert not result.successful
    assert controller.get_parameter('k1').value == 100.0


def test_good_runtime_change_is_applied(controller):
    result = controller.set_parameters([Parameter('k1', value=50.0),
                                        Parameter('tension_max', value=3.0)])
    assert all(r.successful for r in result)
    np.testing.assert_allclose(controller.law.k1, 50.0)
    assert controller.law.u_max == 3.0


def test_descriptors_carry_ranges_units_and_read_only(controller):
    k1, masses = controller.describe_parameters(['k1', 'masses_kg'])
    assert k1.floating_point_range[0].from_value == pytest.approx(1e-6)
    assert 'nondimensional' in k1.description
    assert masses.read_only and 'kg' in masses.description


@pytest.mark.parametrize('override, reason', [
    ({'initial': {'lengths': [1.0, 1.0, 1.0]}}, 'initial.lengths: expected 2 values'),
    ({'mode': 'fast'}, "mode: 'fast' is not one of"),
    ({'altitude_km': 500}, 'altitude_km'),
    ({'control_period_s': -1.0}, 'control_period_s'),
    ({'initial': {'theta_rel_deg': 10.0}}, 'initial.theta_rel_deg'),
])
def test_bad_startup_parameters_name_the_parameter(tmp_path, override, reason):
    bad = write_params(str(tmp_path / 'bad.yaml'), {'simulator': override})
    with pytest.raises(ConfigurationError, match=reason.replace('(', r'\(')):
        SimulatorNode(cli_args=params_args(STATION_KEEPING, bad))


def test_undeclared_names_aimed_at_a_node_are_refused_and_shared_ones_are_not(tmp_path):
    # A shared entry another node declares is fine; the node's own misspelt one is not.
    shared = write_params(str(tmp_path / 'shared.yaml'), {'/**': {'k1': 50.0}})
    node = SimulatorNode(cli_args=params_args(STATION_KEEPING, shared))
    node.destroy_node()
    bad = write_params(str(tmp_path / 'bad.yaml'), {'simulator': {'end_tme_s': 5.0}})
    with pytest.raises(ConfigurationError,
                       match=r"simulator declares no parameter 'end_tme_s' \(did you mean "
                             r'end_time_s'):
        SimulatorNode(cli_args=params_args(STATION_KEEPING, bad))
    with pytest.raises(ConfigurationError, match="no parameter 'bogus'"):
        SimulatorNode(cli_args=[*params_args(STATION_KEEPING), '-p', 'simulator:bogus:=1.0'])
    with pytest.raises(ConfigurationError, match="no parameter 'typo'"):
        SimulatorNode(cli_args=params_args(STATION_KEEPING),
                      parameter_overrides=[Parameter('typo', value=1.0)])


def test_controller_answers_a_state_with_eq22_in_newtons(controller):
    sent = []
    controller.cmd_pub.publish = lambda data: sent.append(
        (_joint_state(data).header.stamp.sec, list(_joint_state(data).effort),
         list(_joint_state(data).position)))
    model = FormationModel([1.0, 1.0, 1.0])
    scaling = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
    x = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.3)
    pos, vel = joint_arrays(x, model, scaling)
    msg = JointState(name=list(JOINT_NAMES), position=pos.tolist(), velocity=vel.tolist())
    msg.header.stamp = stamp(42.0)
    controller._on_state(msg)
    assert len(sent) == 1 and sent[0][0] == 42
    # Holding the measured lengths: Eq. 22 reduces to u0, which zeroes the length
    # accelerations (solved here independently from the tension map).
    a_mat, b_vec = (np.asarray(v) for v in model.tension_map(x))
    u0 = np.linalg.solve(a_mat, -b_vec.ravel())
    np.testing.assert_allclose(np.array(sent[0][1]) / scaling.tension_unit_n, u0, rtol=1e-10)
    np.testing.assert_allclose(sent[0][2], 10000.0, rtol=1e-12)


@pytest.mark.parametrize('specs', [SIMULATOR_SPECS, CONTROLLER_SPECS, RECORDER_SPECS],
                         ids=['simulator', 'tension_controller', 'recorder'])
def test_parameter_table_has_a_row_per_parameter_with_its_name_default_and_unit(specs):
    lines = markdown_table(specs).splitlines()
    assert lines[:2] == ['| name | default | read-only | description |', '|---|---|---|---|']
    rows = [[cell.strip() for cell in line.strip('|').split(' | ')] for line in lines[2:]]
    assert len(rows) == len(specs)
    for spec, (name, default, read_only, description) in zip(specs, rows):
        assert name == f'`{spec.name}`'
        assert default == f'`{spec.default}`'
        assert read_only == ('yes' if spec.read_only else 'no')
        assert description.startswith(spec.description)
        if spec.unit:
            assert f'unit: {spec.unit}' in description
        if spec.low is not None:
            assert f'range: [{spec.low}, {spec.high}]' in description


def test_planner_parameter_defaults_are_the_core_defaults():
    """The schema's defaults build the problem and settings the core builds with none."""
    values = {s.name: s.default for s in PLANNER_SPECS}
    for maneuver in MANEUVERS:
        problem, settings = problem_and_settings(dict(values, maneuver=maneuver))
        config = {'maneuver': maneuver}
        if maneuver == 'reconfigure':  # which has no default conditions in the core
            config.update(start=values['start'], end=values['end'])
        if problem.cost == 'acceleration':
            # The one default that differs: the schema has a single tension_bounds (the
            # minimum-time maneuvers'); the core lets acceleration-cost maneuvers pull
            # harder (the maneuver files set it).
            assert tuple(values['tension_bounds']) == ManeuverProblem.tension_bounds
            assert build_problem(config).tension_bounds == ACCELERATION_TENSION_BOUNDS
            config['tension_bounds'] = values['tension_bounds']
        assert problem == build_problem(config)
    # The control period is given in seconds: 1 s at 500 km, rounded in the core.
    assert settings.control_period == pytest.approx(SearchSettings.control_period, rel=1e-4)
    assert dataclasses.replace(settings, control_period=SearchSettings.control_period) == \
        SearchSettings()


def _reference(points, stamp_s=0.0):
    """Return a formation/reference plan through the given (time s, state) points."""
    model = FormationModel([1.0, 1.0, 1.0])
    scaling = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
    msg = JointTrajectory(joint_names=list(JOINT_NAMES))
    msg.header.stamp = stamp(stamp_s)
    for t, x in points:
        pos, vel = joint_arrays(x, model, scaling)
        msg.points.append(JointTrajectoryPoint(positions=pos.tolist(), velocities=vel.tolist(),
                                               time_from_start=duration(t)))
    return msg


def test_simulator_starts_from_the_plan_and_ends_after_the_settle_time(tmp_path):
    override = write_params(str(tmp_path / 'plan.yaml'), {'simulator': {
        'initial': {'source': 'plan'}, 'stop_after_plan': True, 'settle_orbits': 0.25,
        'start_after_subscribers': 0}})
    node = SimulatorNode(cli_args=params_args(STATION_KEEPING, override))
    try:
        sent = []
        node.state_pub.publish = lambda data: sent.append(list(_joint_state(data).position))
        assert node.run_state == 'waiting_for_plan' and not sent
        x0 = state_from_boundary([-110.0, 2.5, 2.0, 0.1, 0.12, 0.01, 0.0], 1.2)
        x1 = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.2)
        # A malformed plan is refused and changes nothing.
        node._on_reference(_reference([(1.0, x0), (0.5, x1)]))
        assert node.run_state == 'waiting_for_plan' and node.counts['rejected'] == 1
        node._on_reference(_reference([(0.0, x0), (100.0, x1)]))
        assert node.run_state == 'waiting'
        np.testing.assert_allclose(node.x, x0, rtol=1e-12, atol=1e-15)
        assert len(sent) == 1 and sent[0][2] == pytest.approx(1000.0)
        # The plan starts with the run: it ends 100 s plus a quarter orbit later (Kepler's
        # third law at 500 km: 1419.2 s).
        quarter_s = 0.5 * math.pi * math.sqrt(6878.137 ** 3 / 398600.4418)
        assert node._end_ns() == pytest.approx((100.0 + quarter_s) * 1e9, abs=1.0)
    finally:
        node.destroy_node()


def test_controller_waiting_for_a_plan_answers_nothing(tmp_path):
    override = write_params(str(tmp_path / 'wait.yaml'),
                            {'tension_controller': {'wait_for_plan': True}})
    node = TensionControllerNode(cli_args=params_args(STATION_KEEPING, override))
    try:
        sent = []
        node.cmd_pub.publish = lambda data: sent.append(_joint_state(data))
        model = FormationModel([1.0, 1.0, 1.0])
        scaling = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
        x = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.3)
        pos, vel = joint_arrays(x, model, scaling)
        state = JointState(name=list(JOINT_NAMES), position=pos.tolist(),
                           velocity=vel.tolist())
        state.header.stamp = stamp(0.0)
        node._on_state(state)
        assert not sent and node.phase == 'waiting for a plan'
        lengths = JointTrajectory(joint_names=['tether_1', 'tether_2', 'tether_3'])
        for t, lam in ((0.0, 10000.0), (100.0, 11000.0)):
            lengths.points.append(JointTrajectoryPoint(positions=[lam] * 3,
                                                       time_from_start=duration(t)))
        node._on_trajectory(lengths)
        node._on_state(state)  # the held state, sent again by a lockstep simulator
        # With libration_feedback lqr, a plan is its commanded lengths and its reference.
        assert not sent and node.phase == 'waiting for a plan'
        reference = JointTrajectory(joint_names=list(JOINT_NAMES))
        for t in (0.0, 100.0):
            reference.points.append(JointTrajectoryPoint(
                positions=pos.tolist(), velocities=vel.tolist(),
                effort=[0.0, 0.0, 1.0, 1.0, 1.0], time_from_start=duration(t)))
        node._on_reference(reference)
        node._on_state(state)
        assert len(sent) == 1 and node.plan_start == 0.0
        assert node.tracker.schedule is not None and node.gain_time_s > 0.0
        assert list(sent[0].position) == pytest.approx([10000.0] * 3)
    finally:
        node.destroy_node()


def _command(t: float, tensions_n: float = 2.0) -> JointState:
    msg = JointState(name=['tether_1', 'tether_2', 'tether_3'], effort=[tensions_n] * 3)
    msg.header.stamp = stamp(t)
    return msg


def test_free_running_simulator_pauses_on_a_command_timeout(tmp_path):
    override = write_params(str(tmp_path / 'free.yaml'), {'simulator': {
        'mode': 'free_running', 'command_timeout_s': 3.0, 'start_after_subscribers': 0,
        'lockstep_resend_s': 0.1}})
    node = SimulatorNode(cli_args=params_args(STATION_KEEPING, override))
    try:
        sent = []
        node.state_pub.publish = lambda data: sent.append(
            stamp_seconds(_joint_state(data).header.stamp))
        for t in (0.0, 1.0, 2.0):  # a command answers each state, then none comes
            node._on_command(_command(t))
            node._on_free_tick()
        assert node.time_ns == 3_000_000_000 and node.counts['late_command_steps'] == 0
        for _ in range(3):  # the command of 2 s is held for 3 s: late, but within timeout
            node._on_free_tick()
        assert node.time_ns == 6_000_000_000 and node.counts['late_command_steps'] == 3
        frozen = node.x.copy()
        for _ in range(5):
            node._on_free_tick()
        assert node.run_state == 'paused' and node.counts['command_timeouts'] == 1
        assert node.time_ns == 6_000_000_000 and np.array_equal(node.x, frozen)
        assert 'command timeout' in node.diagnostics.last_error
        # While paused the state goes out again, so that a controller can answer it.
        node.last_publish_wall = 0.0
        node._on_watch()
        assert sent[-1] == 6.0
        # A late answer to an older state does not resume; the answer to this one does.
        node._on_command(_command(5.0))
        node._on_free_tick()
        assert node.run_state == 'paused' and node.time_ns == 6_000_000_000
        node._on_command(_command(6.0))
        node._on_free_tick()
        assert node.run_state == 'running' and node.time_ns == 7_000_000_000
    finally:
        node.destroy_node()


def test_recorder_survives_a_bag_it_cannot_write(tmp_path):
    override = write_params(str(tmp_path / 'rec.yaml'), {'recorder': {
        'output_dir': str(tmp_path / 'out')}})
    node = RecorderNode(cli_args=params_args(STATION_KEEPING, override))
    try:
        attempts = []

        def full_disk(*args):
            attempts.append(args)
            raise OSError(28, 'No space left on device')

        node.bag.write = full_disk
        on_clock = node._recorder('/clock', ClockMsg, None)
        on_clock(b'\x00\x01\x00\x00' + bytes(8))
        on_clock(b'\x00\x01\x00\x00' + bytes(8))
        assert len(attempts) == 1  # it stops trying, it does not stop recording
        assert 'bag write failed on /clock' in node.diagnostics.last_error
        assert 'No space left on device' in node.bag_error
        node._publish_diagnostics()
        assert node.diagnostics.level == 'ERROR'
        summary = read_json(node.write_summary())
        assert 'No space left on device' in summary['bag']['error']
    finally:
        node.on_shutdown()
        node.destroy_node()


class _Lines:
    """A stand-in logger that keeps the error lines."""

    def __init__(self) -> None:
        self.errors: list[str] = []

    def error(self, line: str) -> None:
        self.errors.append(line)

    def info(self, line: str) -> None:
        pass

    warning = info


def _simulator(tmp_path, **values) -> SimulatorNode:
    override = write_params(str(tmp_path / 'sim.yaml'), {'simulator': {
        'start_after_subscribers': 0, **values}})
    return SimulatorNode(cli_args=params_args(STATION_KEEPING, override))


def test_a_flood_of_bad_commands_logs_a_line_a_second_per_kind(tmp_path):
    node = _simulator(tmp_path)
    try:
        lines = _Lines()
        node.get_logger = lambda: lines
        published = []
        node.diagnostics.publisher.publish = published.append
        bad = [_command(0.0), _command(0.0), _command(1e6)]
        bad[0].name[2] = 'boom'
        bad[1].effort[1] = math.nan
        start = time.monotonic()
        for k in range(3000):
            node._on_command(bad[k % 3])
        elapsed = time.monotonic() - start
        # Three kinds (malformed names and NaN are one kind: malformed commands).
        assert 2 <= len(lines.errors) <= 2 * (1 + math.ceil(elapsed))
        assert node.diagnostics.error_count == 3000
        assert node.counts['rejected'] == 2000 and node.counts['future'] == 1000
        node._on_diagnostics()
        values = {kv.key: kv.value for kv in published[-1].status[0].values}
        assert values['rejected_commands'] == '2000' and values['future_commands'] == '1000'
        assert values['error_count'] == '3000' and 'after the current state' in \
            values['last_error']
        assert node.run_state == 'waiting' and node.step_index == 0
    finally:
        node.destroy_node()


def _statuses(node) -> list[RunStatus]:
    out = []
    node.status_pub.publish = lambda msg: out.append(RunStatus.from_labelled_values(
        [d.label for d in msg.layout.dim], list(msg.data)))
    return out


def test_simulator_publishes_each_change_of_its_run_on_run_status(tmp_path):
    node = _simulator(tmp_path, end_time_s=2000003.5, start_time_s=2000000.5)
    try:
        sent = _statuses(node)
        t0 = 2000000.5
        for k in range(3):
            node._on_command(_command(t0 + k))
        end_ns = 2_000_003_500_000_000
        assert sent == [RunStatus(RunState.RUNNING, EndReason.NONE, end_ns - 3 * 10**9, 0),
                        RunStatus(RunState.FINISHED, EndReason.END_TIME, end_ns, 3)]
    finally:
        node.destroy_node()
    node = _simulator(tmp_path)
    try:
        sent = _statuses(node)
        node._on_command(_command(0.0, tensions_n=-1.0))
        assert [(s.state, s.end_reason, s.stamp_ns) for s in sent] == [
            (RunState.HALTED, EndReason.TENSION_VIOLATION, 0)]
    finally:
        node.destroy_node()


def _run_status_msg(status: RunStatus) -> Float64MultiArray:
    labels, values = status.labelled_values()
    msg = Float64MultiArray(data=values)
    msg.layout.dim = [MultiArrayDimension(label=label, size=1, stride=1) for label in labels]
    return msg


def _diag(name: str, **values: str) -> DiagnosticArray:
    return DiagnosticArray(status=[DiagnosticStatus(
        name=name, message='ok', values=[KeyValue(key=k, value=v) for k, v in values.items()])])


def test_recorder_ends_on_run_status_once_it_has_the_last_reports(tmp_path):
    override = write_params(str(tmp_path / 'rec.yaml'), {'recorder': {
        'output_dir': str(tmp_path / 'out'), 'bag': {'enabled': False}}})
    node = RecorderNode(cli_args=params_args(STATION_KEEPING, override))
    try:
        exits = []
        node.request_exit = exits.append
        node._on_diagnostics(_diag('/tension_controller', replan_timeouts='0'))
        node._on_diagnostics(_diag('/simulator', run_state='running', steps='2'))
        # Malformed: refused, changes nothing.
        bad = _run_status_msg(RunStatus(RunState.FINISHED, EndReason.END_TIME, 0, 0))
        bad.data[0] = 17.0
        node._on_run_status(bad)
        assert 'run state code 17' in node.diagnostics.last_error
        assert node.stop_deadline is None and node.run_state == 'unknown'
        final_ns = 11_354_000_000_001
        node._on_run_status(_run_status_msg(
            RunStatus(RunState.FINISHED, EndReason.END_TIME, final_ns, 11354)))
        assert node.final_stamp_ns == final_ns
        assert node.awaited_reports == {'/tension_controller', '/simulator'}
        x = state_from_boundary(SEVEN_BOUNDARY, 0.0)
        node.record.add_state(final_ns, x, np.ones(3), np.zeros(3), np.zeros(3), 0.0)
        node._check_stop()
        assert not exits  # the last reports are not in yet
        node._on_diagnostics(_diag('/tension_controller', replan_timeouts='1'))
        node._check_stop()
        assert not exits
        node._on_diagnostics(_diag('/simulator', run_state='finished', steps='11354'))
        node._check_stop()
        assert exits == [0]
        summary = read_json(node.write_summary())
        assert summary['run_state'] == 'finished' and summary['end_reason'] == 'end_time'
        assert summary['steps'] == 11354
        assert summary['node_reports']['/tension_controller']['replan_timeouts'] == '1'
    finally:
        node.on_shutdown()
        node.destroy_node()


def test_the_simulators_state_bytes_are_the_message_rclpy_would_send(tmp_path):
    # The simulator packs its states in place (JointStateWire).
    node = _simulator(tmp_path)
    try:
        states = []
        node.state_pub.publish = states.append
        for k in range(3):
            node._on_command(_command(float(k), tensions_n=1.5 + 0.1 * k))
        # The bytes are the state rclpy would have serialised, bit for bit.
        msg = _joint_state(states[-1])
        position, velocity = joint_arrays(node.x, node.model, node.scaling, node.lengths)
        assert np.array_equal(np.asarray(msg.position), position)
        assert np.array_equal(np.asarray(msg.velocity), velocity)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (3, 0)
    finally:
        node.destroy_node()


def test_the_simulator_reads_command_bytes_of_any_layout_and_refuses_garbage(tmp_path):
    # The controller's layout is read in place; others by the CDR reader; both the same.
    fast, other = _simulator(tmp_path), _simulator(tmp_path)
    try:
        out = []
        fast.state_pub.publish = lambda data: out.append(('state', data))
        fast.clock_pub.publish = lambda data: out.append(('clock', data))
        wire = JointStateWire(TETHER_NAMES)
        order = [2, 0, 1]
        for k in range(4):
            tensions = np.array([1.5, 2.0, 2.5]) + 0.1 * k
            fast._on_command_data(wire.encode(k, 0, np.zeros(3), np.zeros(3), tensions))
            msg = _command(float(k))
            msg.name, msg.effort = [TETHER_NAMES[j] for j in order], tensions[order].tolist()
            other._on_command_data(serialize_message(msg))
        assert fast.step_index == other.step_index == 4
        assert np.array_equal(fast.x, other.x)  # bit for bit
        rejected = other.rejected
        other._on_command_data(b'\x00\x01\x00\x00' + b'\xff' * 40)
        assert other.rejected == rejected + 1 and other.step_index == 4
        assert 'not a JointState' in other.diagnostics.last_error
        # /clock goes out after the state it matches.
        kinds = [kind for kind, _ in out]
        assert kinds[:2] == ['state', 'clock']
        clock = out[1][1]
        assert isinstance(clock, ClockMsg) and (clock.clock.sec, clock.clock.nanosec) == (1, 0)
    finally:
        fast.destroy_node()
        other.destroy_node()


def test_the_controller_reads_state_bytes_of_any_layout_and_refuses_garbage(controller):
    sent = []
    controller.cmd_pub.publish = sent.append
    model = FormationModel([1.0, 1.0, 1.0])
    scaling = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
    pos, vel = joint_arrays(state_from_boundary(SEVEN_BOUNDARY, 0.3), model, scaling)
    controller._on_state_data(JointStateWire(JOINT_NAMES).encode(7, 0, pos, vel, np.zeros(5)))
    order = [4, 0, 3, 1, 2]
    msg = JointState(name=[JOINT_NAMES[j] for j in order], position=pos[order].tolist(),
                     velocity=vel[order].tolist())
    msg.header.stamp = stamp(8.0)
    controller._on_state_data(serialize_message(msg))
    assert len(sent) == 2
    assert np.array_equal(_joint_state(sent[0]).effort, _joint_state(sent[1]).effort)
    rejected = controller.counts['rejected_states']
    controller._on_state_data(b'\x00\x01\x00\x00' + b'\xff' * 40)
    assert controller.counts['rejected_states'] == rejected + 1 and len(sent) == 2


def test_step_profile_accounts_for_the_in_process_step(monkeypatch):
    """The stages bench/step_profile times are the step: they add up to 90 % of it or more.

    What they leave out is the profiling loop's own bookkeeping (about 2 %). Timed in this
    thread's CPU time, which stands still while the machine runs something else, the
    shares do not depend on the load.
    """
    from bench import step_profile
    monkeypatch.setattr(step_profile, 'time', SimpleNamespace(perf_counter_ns=time.thread_time_ns))
    result = step_profile.profile(STATION_KEEPING, steps=50, warmup=10)
    times = result['per_step_us']
    assert set(times) == {*step_profile.STAGES, 'in_process_total'}
    assert all(times[k] > 0.0 for k in step_profile.STAGES), times
    staged = sum(times[k] for k in step_profile.STAGES)
    assert 0.9 * times['in_process_total'] <= staged <= times['in_process_total'], times


def _kepler_true_anomaly(e: float, nu0: float, tau: float) -> float:
    """Return the true anomaly after ``tau`` (1 / mean motion), by Kepler's equation."""
    ecc = 2.0 * math.atan(math.sqrt((1.0 - e) / (1.0 + e)) * math.tan(nu0 / 2.0))
    mean = ecc - e * math.sin(ecc) + tau
    for _ in range(50):
        ecc -= (ecc - e * math.sin(ecc) - mean) / (1.0 - e * math.cos(ecc))
    return 2.0 * math.atan2(math.sqrt(1.0 + e) * math.sin(ecc / 2.0),
                            math.sqrt(1.0 - e) * math.cos(ecc / 2.0))


def test_an_eccentric_world_keeps_its_true_anomaly_with_the_simulated_time(tmp_path):
    """The anomaly integrated with the state is Kepler's at the published time (to 1e-5 deg).

    The diagnostics print 9 digits; the integrator runs at its default tolerances.
    """
    from tether_formation.dynamics.integrator import HeldTensionIntegrator, OrbitIntegrator
    runs = {}
    for e in (0.0, 0.2):
        node = _simulator(tmp_path, control_period_s=10.0, start_time_s=100.0,
                          orbit={'eccentricity': e, 'start_true_anomaly_deg': 150.0})
        law = TensionLaw(node.model)
        lam_c = node.model.length_state(node.x)[0]
        try:
            assert type(node.integrator) is (HeldTensionIntegrator if e == 0.0
                                             else OrbitIntegrator)
            published = []
            node.diagnostics.publisher.publish = published.append
            for k in range(120):  # 1200 s, about a fifth of an orbit
                # Each state answered by Eq. 22 holding the start's lengths.
                u = law.evaluate(node.x, lam_c).tensions
                msg = JointState(name=['tether_1', 'tether_2', 'tether_3'],
                                 effort=node.scaling.to_newtons(u).tolist())
                msg.header.stamp = stamp(100.0 + 10.0 * k)
                node._on_command(msg)
            assert node.run_state == RunState.RUNNING and node.step_index == 120, \
                node.halt_reason
            node._on_diagnostics()
            values = {kv.key: kv.value for kv in published[-1].status[0].values}
            tau = node.scaling.to_tau(float(values['sim_time_s']) - 100.0)
            runs[e] = node.x.copy()
        finally:
            node.destroy_node()
        expected = math.degrees(_kepler_true_anomaly(e, math.radians(150.0), tau)) % 360.0
        assert abs(float(values['true_anomaly_deg']) - expected) < 1e-5
    # The eccentric world is another world: the same law flies it elsewhere.
    assert np.max(np.abs(runs[0.0] - runs[0.2])) > 1e-3
