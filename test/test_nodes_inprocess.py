"""Node tests in-process: parameter schema, start-up validation, message translation."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import resource
import signal
import time
from types import SimpleNamespace

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from kepler import kepler_true_anomaly
import numpy as np
from process_helpers import (
    CONFIG_DIR, in_process_ros, MODEL_LAW, params_args, write_params,
)
import pytest
from rcl_interfaces.msg import Log
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from simulator_peer import command, SimulatorPeer
from spinning import Spinning
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from tether_formation.control.control_law import TensionLaw
from tether_formation.control.gain_schedule import LqrWeights
from tether_formation.control.plan_contract import PlanContract
from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.scaling import Scaling
from tether_formation.dynamics.state import (
    joint_arrays, JOINT_NAMES, state_from_boundary, state_from_joint_arrays, TETHER_NAMES,
)
from tether_formation.estimation.world_estimator import WorldEstimator
from tether_formation.interface.param_schema import ConfigurationError, markdown_table
from tether_formation.planning.maneuvers import (
    ACCELERATION_TENSION_BOUNDS, build_problem, MANEUVERS,
)
from tether_formation.planning.problem import ManeuverProblem
from tether_formation.planning.settings import problem_and_settings, SearchSettings
from tether_formation.records.json_file import read_json
from tether_formation.ros.common import (
    CLOCK_TOPIC, DIAGNOSTICS_TOPIC, duration, ESTIMATE_TOPIC, HELD_COMMAND_TOPIC,
    LENGTHS_TOPIC, LEVELS, MARKERS_TOPIC, PLAN_QOS, REFERENCE_TOPIC, RUN_STATUS_TOPIC, stamp,
    STATE_TOPIC, STREAM_QOS, TENSION_TOPIC,
)
from tether_formation.ros.joint_state_wire import JointStateWire
from tether_formation.ros.recorder_node import RecorderNode
from tether_formation.ros.simulator_node import SimulatorNode
from tether_formation.ros.tension_controller_node import TensionControllerNode
from tether_formation.schemas.planner import PLANNER_SPECS
from tether_formation.schemas.recorder import RECORDER_SPECS
from tether_formation.schemas.simulator import SIMULATOR_SPECS
from tether_formation.schemas.tension_controller import CONTROLLER_SPECS
from tether_formation.world.run_protocol import EndReason, RunState, RunStatus
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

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


class _Wire(Spinning):
    """A node of the test that talks to the node under test over DDS, in this process."""

    def __init__(self, node) -> None:
        self.node = node
        self.probe = rclpy.create_node('test_wire')
        self.executor = SingleThreadedExecutor()
        for n in (node, self.probe):
            self.executor.add_node(n)
        self.commands: list[JointState] = []
        self.probe.create_subscription(JointState, TENSION_TOPIC, self.commands.append,
                                       STREAM_QOS)
        self.states = self.probe.create_publisher(JointState, STATE_TOPIC, STREAM_QOS)
        self.lengths = self.probe.create_publisher(JointTrajectory, LENGTHS_TOPIC, PLAN_QOS)
        self.reference = self.probe.create_publisher(JointTrajectory, REFERENCE_TOPIC,
                                                     PLAN_QOS)
        self.spin_until(lambda: all(p.get_subscription_count() > 0
                                    for p in (self.states, self.lengths, self.reference))
                        and self.probe.count_publishers(TENSION_TOPIC) > 0, 'the topics to match')

    def close(self) -> None:
        self.executor.shutdown()
        self.probe.destroy_node()


@pytest.fixture
def wire(controller):
    link = _Wire(controller)
    yield link
    link.close()


def test_controller_answers_a_state_with_eq22_in_newtons(wire):
    model = FormationModel([1.0, 1.0, 1.0])
    scaling = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
    x = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.3)
    pos, vel = joint_arrays(x, model, scaling)
    msg = JointState(name=list(JOINT_NAMES), position=pos.tolist(), velocity=vel.tolist())
    msg.header.stamp = stamp(42.0)
    wire.states.publish(msg)
    wire.spin_until(lambda: wire.commands, 'the command')
    wire.spin_for(0.1)
    assert len(wire.commands) == 1 and wire.commands[0].header.stamp.sec == 42
    # Holding the measured lengths: Eq. 22 reduces to u0, which zeroes the length
    # accelerations (solved here independently from the tension map).
    a_mat, b_vec = (np.asarray(v) for v in model.tension_map(x))
    u0 = np.linalg.solve(a_mat, -b_vec.ravel())
    np.testing.assert_allclose(np.array(wire.commands[0].effort) / scaling.tension_unit_n, u0,
                               rtol=1e-10)
    np.testing.assert_allclose(wire.commands[0].position, 10000.0, rtol=1e-12)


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
    peer = _peer(tmp_path, initial={'source': 'plan'}, stop_after_plan=True,
                 settle_orbits=0.25, diagnostics_period_s=0.05)
    try:
        peer.spin_until(lambda: peer.run_state() == RunState.WAITING_FOR_PLAN, 'the run status')
        peer.spin_for(0.3)
        assert peer.run_state() == RunState.WAITING_FOR_PLAN and not peer.states
        x0 = state_from_boundary([-110.0, 2.5, 2.0, 0.1, 0.12, 0.01, 0.0], 1.2)
        x1 = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.2)
        # A malformed plan is refused and changes nothing.
        peer.plans.publish(_reference([(1.0, x0), (0.5, x1)]))
        peer.spin_until(lambda: peer.reports and peer.reports[-1]['rejected_commands'] == '1')
        assert peer.run_state() == RunState.WAITING_FOR_PLAN and not peer.states
        peer.plans.publish(_reference([(0.0, x0), (100.0, x1)]))
        first = peer.first_state()
        peer.spin_until(lambda: peer.run_state() == RunState.WAITING)
        scaling = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
        x_first = state_from_joint_arrays(first.position, first.velocity, scaling)
        np.testing.assert_allclose(x_first, x0, rtol=1e-12, atol=1e-15)
        assert first.position[2] == pytest.approx(1000.0)
        # The plan starts with the run: it ends 100 s plus a quarter orbit later (Kepler's
        # third law at 500 km: 1419.2 s), as the log says to the millisecond.
        quarter_s = 0.5 * math.pi * math.sqrt(6878.137 ** 3 / 398600.4418)
        peer.spin_until(lambda: any(line.startswith('plan of') for line in peer.infos))
        line = next(line for line in peer.infos if line.startswith('plan of'))
        assert line == f'plan of 100.0 s starting at 0.000 s; the run ends at ' \
            f'{100.0 + quarter_s:.3f} s'
    finally:
        peer.destroy()


def test_controller_waiting_for_a_plan_answers_nothing(tmp_path):
    override = write_params(str(tmp_path / 'wait.yaml'),
                            {'tension_controller': {'wait_for_plan': True}})
    node = TensionControllerNode(cli_args=params_args(STATION_KEEPING, override))
    wire = _Wire(node)
    try:
        model = FormationModel([1.0, 1.0, 1.0])
        scaling = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
        x = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.3)
        pos, vel = joint_arrays(x, model, scaling)
        state = JointState(name=list(JOINT_NAMES), position=pos.tolist(),
                           velocity=vel.tolist())
        state.header.stamp = stamp(0.0)
        wire.states.publish(state)
        wire.spin_until(lambda: node.core.last_state_time == 0.0, 'the state')
        wire.spin_for(0.2)
        assert not wire.commands and node.core.phase == 'waiting for a plan'
        lengths = JointTrajectory(joint_names=['tether_1', 'tether_2', 'tether_3'])
        for t, lam in ((0.0, 10000.0), (100.0, 11000.0)):
            lengths.points.append(JointTrajectoryPoint(positions=[lam] * 3,
                                                       time_from_start=duration(t)))
        wire.lengths.publish(lengths)
        wire.spin_until(lambda: node.core.book.lengths is not None, 'the commanded lengths')
        wire.states.publish(state)  # the held state, sent again by a lockstep simulator
        wire.spin_for(0.5)
        # With libration_feedback lqr, a plan is its commanded lengths and its reference.
        assert not wire.commands and node.core.phase == 'waiting for a plan'
        reference = JointTrajectory(joint_names=list(JOINT_NAMES))
        for t in (0.0, 100.0):
            reference.points.append(JointTrajectoryPoint(
                positions=pos.tolist(), velocities=vel.tolist(),
                effort=[0.0, 0.0, 1.0, 1.0, 1.0], time_from_start=duration(t)))
        wire.reference.publish(reference)
        wire.spin_until(lambda: node.core.book.active is not None, 'the plan in force')
        wire.states.publish(state)
        wire.spin_until(lambda: wire.commands, 'the command')
        assert len(wire.commands) == 1 and node.core.plan_start == 0.0
        assert node.tracker.schedule is not None and node.core.gain_time_s > 0.0
        assert list(wire.commands[0].position) == pytest.approx([10000.0] * 3)
    finally:
        wire.close()
        node.destroy_node()


def _peer(tmp_path, name: str = 'sim', **values) -> SimulatorPeer:
    override = write_params(str(tmp_path / f'{name}.yaml'), {'simulator': {
        'start_after_subscribers': 1, 'shutdown_at_end': False, 'lockstep_resend_s': 0.05,
        **values}})
    return SimulatorPeer(SimulatorNode(cli_args=params_args(STATION_KEEPING, override)))


def test_a_flood_of_bad_commands_logs_a_line_a_second_per_kind(tmp_path):
    peer = _peer(tmp_path, diagnostics_period_s=0.05)
    try:
        peer.first_state()
        bad = [command(0, 2.0), command(0, 2.0), command(10**15, 2.0)]
        bad[0].name[2] = 'boom'
        bad[1].effort[1] = math.nan
        start = time.monotonic()
        for k in range(3000):
            peer.commands.publish(bad[k % 3])
        peer.spin_until(lambda: peer.reports and peer.reports[-1]['error_count'] == '3000')
        elapsed = time.monotonic() - start
        peer.spin_for(0.1)
        values = peer.reports[-1]
        # Three kinds (malformed names and NaN are one kind: malformed commands).
        assert 2 <= len(peer.errors) <= 2 * (1 + math.ceil(elapsed))
        assert values['rejected_commands'] == '2000' and values['future_commands'] == '1000'
        assert 'after the current state' in values['last_error']
        assert values['run_state'] == 'waiting' and values['steps'] == '0'
    finally:
        peer.destroy()


def test_simulator_publishes_each_change_of_its_run_on_run_status(tmp_path):
    # The run waits for the peer's run_status subscription too: it sees every change.
    peer = _peer(tmp_path, end_time_s=2000003.5, start_time_s=2000000.5,
                 start_after_status_subscribers=1)
    try:
        peer.fly(3)
        peer.spin_until(lambda: peer.run_state() == RunState.FINISHED)
        end_ns = 2_000_003_500_000_000
        assert peer.statuses[-2:] == [
            RunStatus(RunState.RUNNING, EndReason.NONE, end_ns - 3 * 10**9, 0),
            RunStatus(RunState.FINISHED, EndReason.END_TIME, end_ns, 3)]
    finally:
        peer.destroy()
    peer = _peer(tmp_path, start_after_status_subscribers=1)
    try:
        peer.first_state()
        peer.commands.publish(command(0, -1.0))
        peer.spin_until(lambda: peer.run_state() == RunState.HALTED)
        status = peer.statuses[-1]
        assert (status.end_reason, status.stamp_ns) == (EndReason.TENSION_VIOLATION, 0)
    finally:
        peer.destroy()


def _run_status_msg(status: RunStatus) -> Float64MultiArray:
    labels, values = status.labelled_values()
    msg = Float64MultiArray(data=values)
    msg.layout.dim = [MultiArrayDimension(label=label, size=1, stride=1) for label in labels]
    return msg


def _diag(name: str, **values: str) -> DiagnosticArray:
    return DiagnosticArray(status=[DiagnosticStatus(
        name=name, message='ok', values=[KeyValue(key=k, value=v) for k, v in values.items()])])


class _RecorderLink(Spinning):
    """Another node of the test: it feeds an in-process recorder and reads what it says.

    It stands for the other nodes of a run (their /diagnostics, the simulator's
    run_status, states and /clock) and keeps the recorder's reports and log lines.
    """

    def __init__(self, tmp_path, **values) -> None:
        self.out = tmp_path / 'out'
        override = write_params(str(tmp_path / 'rec.yaml'), {'recorder': {
            'output_dir': str(self.out), 'start_after_command_publishers': 0, **values}})
        self.node = RecorderNode(cli_args=params_args(STATION_KEEPING, override))
        self.probe = rclpy.create_node('recorder_link')
        self.executor = SingleThreadedExecutor()
        for n in (self.node, self.probe):
            self.executor.add_node(n)
        self.reports: list[DiagnosticStatus] = []
        self.logs: list[Log] = []
        self.probe.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                       self._on_diagnostics, 100)
        self.probe.create_subscription(Log, '/rosout', self._on_log, 1000)
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.diagnostics = self.probe.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                                       reliable)
        self.run_status = self.probe.create_publisher(Float64MultiArray, RUN_STATUS_TOPIC,
                                                      PLAN_QOS)
        self.states = self.probe.create_publisher(JointState, STATE_TOPIC, STREAM_QOS)
        self.clock = self.probe.create_publisher(ClockMsg, CLOCK_TOPIC, STREAM_QOS)
        self.markers = self.probe.create_publisher(MarkerArray, MARKERS_TOPIC, reliable)
        self.spin_until(lambda: all(p.get_subscription_count() > 0 for p in (
            self.diagnostics, self.run_status, self.states, self.clock, self.markers))
            and self.reports, 'the topics to match')

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        self.reports += [s for s in msg.status
                         if s.name == self.node.get_fully_qualified_name()]

    def _on_log(self, msg: Log) -> None:
        if msg.name == self.node.get_logger().name:
            self.logs.append(msg)

    def report(self) -> dict[str, str]:
        """Return the values of the recorder's latest report."""
        return {kv.key: kv.value for kv in self.reports[-1].values}

    def log_lines(self, level: int) -> list[str]:
        """Return the recorder's log lines of ``level`` so far."""
        return [m.msg for m in self.logs if m.level == level]

    def state(self, stamp_ns: int) -> None:
        """Publish a formation/state stamped ``stamp_ns``."""
        model = FormationModel([1.0, 1.0, 1.0])
        scaling = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
        pos, vel = joint_arrays(state_from_boundary(SEVEN_BOUNDARY, 0.0), model, scaling)
        msg = JointState(name=list(JOINT_NAMES), position=pos.tolist(),
                         velocity=vel.tolist(), effort=[1.0, 1.0, 1.0])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        self.states.publish(msg)

    def summary(self) -> dict:
        """Shut the recorder down as its executable would, and read its summary.json."""
        self.node.on_shutdown()
        return read_json(str(self.out / 'summary.json'))

    def close(self) -> None:
        self.node.on_shutdown()
        self.executor.shutdown()
        self.probe.destroy_node()
        self.node.destroy_node()


def test_recorder_ends_on_run_status_once_it_has_the_last_reports(tmp_path):
    link = _RecorderLink(tmp_path, bag={'enabled': False})
    node = link.node
    try:
        link.diagnostics.publish(_diag('/tension_controller', replan_timeouts='0'))
        link.diagnostics.publish(_diag('/simulator', run_state='running', steps='2'))
        link.spin_until(lambda: {'/tension_controller', '/simulator'} <= node.end.reports.keys(),
                        'the reports')
        # Malformed: refused with the reason, changes nothing.
        bad = _run_status_msg(RunStatus(RunState.FINISHED, EndReason.END_TIME, 0, 0))
        bad.data[0] = 17.0
        link.run_status.publish(bad)
        link.spin_until(lambda: 'run state code 17' in link.report()['last_error'],
                        'the refusal on /diagnostics')
        assert any(line.startswith('rejected run_status:')
                   for line in link.log_lines(Log.ERROR))
        assert node.end.deadline_s is None and node.end.run_state == 'unknown'
        final_ns = 11_354_000_000_001
        link.run_status.publish(_run_status_msg(
            RunStatus(RunState.FINISHED, EndReason.END_TIME, final_ns, 11354)))
        link.spin_until(lambda: node.end.final_stamp_ns == final_ns, 'the end')
        assert node.end.awaited == {'/tension_controller', '/simulator'}
        link.state(final_ns)
        link.spin_until(lambda: node.record.last_stamp == final_ns, 'the final state')
        link.spin_for(0.1)
        assert node.exit_code is None  # the last reports are not in yet
        link.diagnostics.publish(_diag('/tension_controller', replan_timeouts='1'))
        link.spin_until(lambda: '/tension_controller' not in node.end.awaited, 'its last report')
        link.spin_for(0.1)
        assert node.exit_code is None
        link.diagnostics.publish(_diag('/simulator', run_state='finished', steps='11354'))
        link.spin_until(lambda: node.exit_code is not None, 'the exit')
        assert node.exit_code == 0
        assert not link.log_lines(Log.WARN)  # it stopped on the reports, not on the wait
        summary = link.summary()
        assert summary['run_state'] == 'finished' and summary['end_reason'] == 'end_time'
        assert summary['steps'] == 11354
        assert summary['node_reports']['/tension_controller']['replan_timeouts'] == '1'
    finally:
        link.close()


@contextlib.contextmanager
def _disk_full_beyond(size: int):
    """Fail every write of this process past ``size`` bytes of a file, root's too.

    With SIGXFSZ ignored a write beyond the file size limit fails with EFBIG, as writes
    to a full disk fail with ENOSPC.
    """
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (size, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, handler)


def test_recorder_survives_a_bag_it_cannot_write(tmp_path):
    link = _RecorderLink(tmp_path)
    node = link.node
    try:
        link.clock.publish(ClockMsg())
        link.spin_until(lambda: node.bag.counts['/clock'] == 1, 'the first /clock in the bag')
        # The bag file grows a chunk (1 MiB) at a time: the eleventh marker array of
        # 100 kB closes the first one, and writing it fails.
        big = MarkerArray(markers=[Marker(text='x' * 100_000)])
        with _disk_full_beyond(256 * 1024):
            for _ in range(11):
                link.markers.publish(big)
            link.spin_until(lambda: node.bag_error, 'the failed write')
            link.markers.publish(big)
            link.clock.publish(ClockMsg())
            link.state(10**9)
            link.spin_until(lambda: node.record.states == 1, 'the state')
            link.spin_until(lambda: link.report()['error_count'] == '1'
                            and link.reports[-1].level == LEVELS['ERROR'], 'the report')
        report = link.reports[-1]
        # It stops trying, it does not stop recording.
        assert report.message.startswith(f'bag write failed on /{MARKERS_TOPIC}, '
                                         'recording stopped: ')
        assert 'File too large' in report.message
        assert link.report()['last_error'] == report.message
        assert link.log_lines(Log.ERROR) == [report.message]
        summary = link.summary()
        assert summary['bag']['error'] == report.message
        assert summary['bag']['messages']['/clock'] == 1
        assert summary['bag']['messages'][f'/{MARKERS_TOPIC}'] == 10
        assert summary['states_recorded'] == 1
    finally:
        link.close()


def test_the_simulators_state_bytes_are_the_message_rclpy_would_send(tmp_path):
    # The simulator packs its states in place (JointStateWire).
    peer = _peer(tmp_path)
    raw = []
    peer.node.create_subscription(JointState, 'formation/state', raw.append, 5000, raw=True)
    try:
        peer.first_state()
        for k in range(3):
            peer.fly(1, tensions_n=1.5 + 0.1 * k)
        peer.spin_until(lambda: len(raw) >= len(peer.states))
        run = peer.simulator.run
        x, lengths = run.x.copy(), run.lengths
    finally:
        peer.destroy()
    # The bytes are the state rclpy would have serialised, bit for bit but for the
    # padding, which CDR leaves to the writer (rclpy's may hold whatever was in memory).
    msg = _joint_state(raw[-1])
    wire = JointStateWire(JOINT_NAMES)
    serialised = serialize_message(msg)
    assert len(serialised) == len(raw[-1])
    ours, theirs = wire.decode(raw[-1]), wire.decode(serialised)
    assert ours is not None and theirs is not None
    assert ours[:2] == theirs[:2]
    assert all(np.array_equal(a, b) for a, b in zip(ours[2:], theirs[2:]))
    model = FormationModel([1.0, 1.0, 1.0])
    scaling = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
    position, velocity = joint_arrays(x, model, scaling, lengths)
    assert np.array_equal(np.asarray(msg.position), position)
    assert np.array_equal(np.asarray(msg.velocity), velocity)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (3, 0)


def test_the_simulator_reads_command_bytes_of_any_layout_and_refuses_garbage(tmp_path):
    # The controller's layout is read in place; others by the CDR reader; both the same.
    wire = JointStateWire(TETHER_NAMES)
    order = [2, 0, 1]
    finals = []
    for layout in ('controller', 'reordered'):
        peer = _peer(tmp_path, clock_period_s=0.0, diagnostics_period_s=0.05)
        clocks = []
        peer.node.create_subscription(ClockMsg, '/clock', clocks.append, 100)
        try:
            peer.first_state()
            for k in range(4):
                tensions = np.array([1.5, 2.0, 2.5]) + 0.1 * k
                if layout == 'controller':
                    data = wire.encode(k, 0, np.zeros(3), np.zeros(3), tensions)
                else:
                    data = serialize_message(command(
                        k * 10**9, tensions[order], [TETHER_NAMES[j] for j in order]))
                peer.commands.publish(data)
                peer.spin_until(lambda: peer.last_stamp_ns() == (k + 1) * 10**9)
            finals.append(peer.simulator.run.x.copy())
            assert list(peer.states[-1].position) == list(joint_arrays(
                finals[-1], peer.simulator.model, peer.simulator.scaling,
                peer.simulator.run.lengths)[0])
            # /clock follows each state: the clock of the first step's state.
            peer.spin_until(lambda: any((c.clock.sec, c.clock.nanosec) == (1, 0)
                                        for c in clocks))
            if layout == 'reordered':
                peer.commands.publish(b'\x00\x01\x00\x00' + b'\xff' * 40)
                peer.spin_until(lambda: peer.reports
                                and peer.reports[-1]['rejected_commands'] == '1')
                assert 'not a JointState' in peer.reports[-1]['last_error']
                assert peer.simulator.run.step_index == 4
        finally:
            peer.destroy()
    assert np.array_equal(finals[0], finals[1])  # bit for bit


@pytest.fixture
def model_wire(tmp_path):
    """Return a wire to a controller that flies the model: the same state, the same command.

    (With the configuration's estimator a state taken again a second later moves the
    estimate, and with it the command.)
    """
    node = TensionControllerNode(cli_args=params_args(
        STATION_KEEPING, write_params(str(tmp_path / 'model.yaml'), MODEL_LAW)))
    link = _Wire(node)
    yield link
    link.close()
    node.destroy_node()


def test_the_controller_reads_state_bytes_of_any_layout_and_refuses_garbage(model_wire):
    wire = model_wire
    model = FormationModel([1.0, 1.0, 1.0])
    scaling = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
    pos, vel = joint_arrays(state_from_boundary(SEVEN_BOUNDARY, 0.3), model, scaling)
    wire.states.publish(JointStateWire(JOINT_NAMES).encode(7, 0, pos, vel, np.zeros(5)))
    order = [4, 0, 3, 1, 2]
    msg = JointState(name=[JOINT_NAMES[j] for j in order], position=pos[order].tolist(),
                     velocity=vel[order].tolist())
    msg.header.stamp = stamp(8.0)
    wire.spin_until(lambda: len(wire.commands) == 1, 'the first command')
    wire.states.publish(serialize_message(msg))
    wire.spin_until(lambda: len(wire.commands) == 2, 'the second command')
    assert np.array_equal(wire.commands[0].effort, wire.commands[1].effort)
    counts = wire.node.core.counts
    rejected = counts['rejected_states']
    wire.states.publish(b'\x00\x01\x00\x00' + b'\xff' * 40)
    wire.spin_until(lambda: counts['rejected_states'] == rejected + 1, 'the rejection')
    wire.spin_for(0.1)
    assert len(wire.commands) == 2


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


def test_an_eccentric_world_keeps_its_true_anomaly_with_the_simulated_time(tmp_path):
    """The anomaly integrated with the state is Kepler's at the published time (to 1e-5 deg).

    The diagnostics print 9 digits; the integrator runs at its default tolerances. Half
    way, an actuator fault (truth.tension_scale) is set through the parameter service:
    the world keeps flying its orbit from where it is.
    """
    runs = {}
    for e in (0.0, 0.2):
        peer = _peer(tmp_path, f'e{int(10 * e)}', control_period_s=10.0, start_time_s=100.0,
                     end_time_s=1300.0,
                     orbit={'eccentricity': e, 'start_true_anomaly_deg': 150.0})
        model = FormationModel([1.0, 1.0, 1.0])
        scaling = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
        law = TensionLaw(model)
        client = AsyncParameterClient(peer.node, 'simulator')
        try:
            first = peer.first_state()
            x = state_from_joint_arrays(first.position, first.velocity, scaling)
            lam_c = model.length_state(x)[0]
            for k in range(120):  # 1200 s, about a fifth of an orbit
                if k == 60:
                    peer.spin_until(lambda: client.wait_for_services(timeout_sec=0.0))
                    future = client.set_parameters(
                        [Parameter('truth.tension_scale', value=[0.01, 0.01, 0.01])])
                    peer.spin_until(future.done)
                    assert future.result().results[0].successful
                # Each state answered by Eq. 22 holding the start's lengths.
                state = peer.states[-1]
                x = state_from_joint_arrays(state.position, state.velocity, scaling)
                u = law.evaluate(x, lam_c).tensions
                t_ns = peer.last_stamp_ns()
                peer.commands.publish(command(t_ns, scaling.to_newtons(u)))
                peer.spin_until(lambda: peer.last_stamp_ns() == t_ns + 10 * 10**9)
            peer.spin_until(lambda: peer.reports and peer.reports[-1]['run_state'] == 'finished')
            values = peer.reports[-1]
            runs[e] = x
        finally:
            peer.destroy()
        assert values['steps'] == '120', values['halt_reason']
        tau = scaling.to_tau(float(values['sim_time_s']) - 100.0)
        expected = math.degrees(kepler_true_anomaly(e, math.radians(150.0), tau)) % 360.0
        assert abs(float(values['true_anomaly_deg']) - expected) < 1e-5
    # The eccentric world is another world: the same law flies it elsewhere.
    assert np.max(np.abs(runs[0.0] - runs[0.2])) > 1e-3


def test_controller_with_the_estimator_publishes_what_it_makes_of_the_world(tmp_path):
    """States flown in a world of 105, 100 and 95 kg: the estimate moves towards it."""
    override = write_params(str(tmp_path / 'estimate.yaml'), {'tension_controller': {
        'estimator.enabled': True, 'estimator.publish_period_s': 0.0}})
    node = TensionControllerNode(cli_args=params_args(STATION_KEEPING, override))
    wire = _Wire(node)
    estimates: list[Float64MultiArray] = []
    wire.probe.create_subscription(Float64MultiArray, ESTIMATE_TOPIC, estimates.append,
                                   PLAN_QOS)
    try:
        model = FormationModel([1.0, 1.0, 1.0])
        scaling = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
        world = HeldTensionIntegrator(FormationModel.from_masses([105.0, 100.0, 95.0]))
        x = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.3)
        for k in range(30):
            pos, vel = joint_arrays(x, model, scaling)
            msg = JointState(name=list(JOINT_NAMES), position=pos.tolist(),
                             velocity=vel.tolist())
            msg.header.stamp = stamp(1.0 + k)
            wire.states.publish(msg)
            wire.spin_until(lambda: len(wire.commands) == k + 1, 'the command')
            u = np.array(wire.commands[-1].effort) / scaling.tension_unit_n
            x = world.step(x, u, float(scaling.to_tau(1.0)))
        wire.spin_until(lambda: len(estimates) == 30, 'the estimates')
        last = dict(zip((d.label for d in estimates[-1].layout.dim), estimates[-1].data))
        assert last['time_s'] == 30.0 and last['updates'] == 29.0
        masses = np.array([last[f'mass_{j}_kg'] for j in (1, 2, 3)])
        first = dict(zip((d.label for d in estimates[0].layout.dim), estimates[0].data))
        assert first['mass_1_kg'] == 100.0 and first['updates'] == 0.0
        # Thirty seconds of a holding formation: far from converged, but on its way.
        assert np.all(np.abs(masses - [105.0, 100.0, 95.0]) < 2.5), masses
        assert masses.sum() == pytest.approx(300.0, rel=1e-12)
        assert last['mass_1_kg_std'] < first['mass_1_kg_std']
    finally:
        wire.close()
        node.destroy_node()


def test_controller_estimates_on_the_commands_the_world_echoes_as_held(tmp_path):
    """A world that flies every command a step late, and says so on formation/held_command.

    The node's estimate is that of the core's estimator given the same states, the same
    commands and the same echoes (a second computation of the same filter), and no period
    falls back to the command sent.
    """
    override = write_params(str(tmp_path / 'estimate.yaml'), {'tension_controller': {
        'estimator.enabled': True}})
    node = TensionControllerNode(cli_args=params_args(STATION_KEEPING, override))
    wire = _Wire(node)
    echoes = wire.probe.create_publisher(JointState, HELD_COMMAND_TOPIC, STREAM_QOS)
    wire.spin_until(lambda: echoes.get_subscription_count() > 0, 'the echo to match')
    scaling = node.scaling
    reference = WorldEstimator(node.model, node.estimator.settings)
    unechoed = WorldEstimator(node.model, node.estimator.settings)
    try:
        world = HeldTensionIntegrator(FormationModel.from_masses([105.0, 100.0, 95.0]))
        x = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.3)
        held = late = None
        for k in range(20):
            pos, vel = joint_arrays(x, node.model, scaling)
            msg = JointState(name=list(JOINT_NAMES), position=pos.tolist(),
                             velocity=vel.tolist())
            msg.header.stamp = stamp(1.0 + k)
            tau = float(scaling.to_tau(1.0 + k))
            if held is not None:
                echo = JointState(name=list(TETHER_NAMES), effort=held.tolist())
                echo.header.stamp = msg.header.stamp
                echoes.publish(echo)
                reference.held(tau, scaling.to_u(held))
                wire.spin_until(lambda: tau in node.estimator._echoes, 'the echo')
            wire.states.publish(msg)
            wire.spin_until(lambda: len(wire.commands) == k + 1, 'the command')
            sent = np.array(wire.commands[-1].effort)
            for e in (reference, unechoed):
                e.observe(tau, state_from_joint_arrays(pos, vel, scaling))
                e.sent(scaling.to_u(sent))
            held, late = (sent if late is None else late), sent
            x = world.step(x, scaling.to_u(held), float(scaling.to_tau(1.0)))
        assert node.estimator.echoed and node.estimator.unechoed_periods == 0
        np.testing.assert_allclose(node.estimator.filter.mean, reference.filter.mean,
                                   rtol=1e-9, atol=1e-12)
        # Taking the command sent as held reads the world otherwise.
        assert np.max(np.abs(unechoed.filter.mean - reference.filter.mean)) > 1e-6
    finally:
        wire.close()
        node.destroy_node()


def test_controller_estimates_on_the_tensions_the_states_carry_as_measured(tmp_path):
    """With estimator.tension_input measured, the states' efforts are the filter's input.

    The world applies 3 % more than commanded on tether 2; each state carries what was
    applied over the period it ends. The node's estimate is the core estimator's given
    those tensions, and it reads no scale error: the measured tension is what acted.
    """
    override = write_params(str(tmp_path / 'estimate.yaml'), {'tension_controller': {
        'estimator.enabled': True, 'estimator.tension_input': 'measured'}})
    node = TensionControllerNode(cli_args=params_args(STATION_KEEPING, override))
    wire = _Wire(node)
    scaling = node.scaling
    reference = WorldEstimator(node.model, node.estimator.settings)
    try:
        world = HeldTensionIntegrator(FormationModel.from_masses([100.0] * 3))
        x = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.3)
        applied = np.zeros(3)
        for k in range(20):
            pos, vel = joint_arrays(x, node.model, scaling)
            msg = JointState(name=list(JOINT_NAMES), position=pos.tolist(),
                             velocity=vel.tolist(),
                             effort=[0.0, 0.0, *(applied * scaling.tension_unit_n)])
            msg.header.stamp = stamp(1.0 + k)
            tau = float(scaling.to_tau(1.0 + k))
            if k:
                reference.held(tau, applied)
            wire.states.publish(msg)
            wire.spin_until(lambda: len(wire.commands) == k + 1, 'the command')
            sent = scaling.to_u(np.array(wire.commands[-1].effort))
            reference.observe(tau, state_from_joint_arrays(pos, vel, scaling))
            reference.sent(sent)
            applied = sent * [1.0, 1.03, 1.0]
            x = world.step(x, applied, float(scaling.to_tau(1.0)))
        assert node.estimator.unechoed_periods == 0
        np.testing.assert_allclose(node.estimator.filter.mean, reference.filter.mean,
                                   rtol=1e-9, atol=1e-12)
        assert np.max(np.abs(node.estimator.estimate().gain - 1.0)) < 1e-3
    finally:
        wire.close()
        node.destroy_node()


def test_controller_marks_the_estimate_of_a_replan_time(tmp_path):
    """At the first state of the replan time an estimate goes out marked with it, once."""
    override = write_params(str(tmp_path / 'estimate.yaml'), {'tension_controller': {
        'estimator.enabled': True, 'estimator.publish_period_s': 1000.0,
        'replan_wait_s': 30.0}})
    node = TensionControllerNode(cli_args=params_args(STATION_KEEPING, override))
    wire = _Wire(node)
    estimates: list[dict[str, float]] = []
    wire.probe.create_subscription(
        Float64MultiArray, ESTIMATE_TOPIC,
        lambda msg: estimates.append(dict(zip((d.label for d in msg.layout.dim), msg.data))),
        PLAN_QOS)
    try:
        names = ['tether_1', 'tether_2', 'tether_3']
        node.core.add_lengths(0.0, names, [(t, [10000.0] * 3, [0.0] * 3) for t in (0.0, 100.0)])
        node.core.add_contract(*PlanContract(
            0.0, 100.0, 10.0, 1.0, 'none', LqrWeights(), 1e-6, 1e-6, 5.0).labelled_values())
        model = FormationModel([1.0, 1.0, 1.0])
        scaling = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
        pos, vel = joint_arrays(state_from_boundary(SEVEN_BOUNDARY, 0.3), model, scaling)
        for k, t in enumerate([1.0, 2.0, 3.0, 4.0, 5.0, 5.0, 6.0]):
            msg = JointState(name=list(JOINT_NAMES), position=pos.tolist(),
                             velocity=vel.tolist())
            msg.header.stamp = stamp(t)
            wire.states.publish(msg)
            wire.spin_until(lambda: node.core.last_state_time == t, 'the state')
        wire.spin_until(lambda: len(estimates) == 2, 'the estimates')
        wire.spin_for(0.2)
        # The periodic one at the first state; the state at 5 s is held for the replan
        # (not taken): its estimate is that of the states up to 4 s. The resend of 5 s and
        # the state at 6 s (held in its place) send no other.
        assert len(wire.commands) == 4 and node.core.phase == 'waiting for a replan'
        assert [(e['time_s'], e['replan_s'], e['updates']) for e in estimates] == [
            (1.0, 0.0, 0.0), (4.0, 5.0, 3.0)]
    finally:
        wire.close()
        node.destroy_node()
