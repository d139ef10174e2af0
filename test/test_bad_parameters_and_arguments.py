"""Bad parameters, configuration files and script arguments, table-driven.

Run-time changes (every node, in-process): each bad value is refused with a reason that
names what was wrong, the value stays, the refusal is reported on the node's
/diagnostics (``last_error``), and the node keeps its state. Start-up: a bad
configuration stops the node before it does anything, with the parameter named. Scripts:
a bad argument exits with status 2 and a message that names it.
"""

from __future__ import annotations

import copy
import math
import os
import subprocess

import numpy as np
from process_helpers import CONFIG_DIR, in_process_ros, params_args, ROOT, write_params
import pytest
from rclpy.parameter import Parameter
from tether_formation.interface.param_schema import ConfigurationError
from tether_formation.ros.fault_relay_node import FaultRelayNode
from tether_formation.ros.planner_node import PlannerNode
from tether_formation.ros.recorder_node import RecorderNode
from tether_formation.ros.simulator_node import SimulatorNode
from tether_formation.ros.tension_controller_node import TensionControllerNode
from tether_formation.schemas.executables import EXECUTABLE_SPECS
from tether_formation.schemas.planner import load_planner_values

STATION_KEEPING = os.path.join(CONFIG_DIR, 'station_keeping.yaml')
DEPLOY = os.path.join(CONFIG_DIR, 'deploy.yaml')
RECONFIGURE = os.path.join(CONFIG_DIR, 'reconfigure.yaml')
NAN, INF = math.nan, math.inf
pytestmark = pytest.mark.ros


@pytest.fixture(scope='module', autouse=True)
def ros():
    with in_process_ros(8):
        yield


def _state_of(node) -> object:
    """Return what the node must keep through a refused change (beyond its parameters)."""
    if isinstance(node, SimulatorNode):
        return node.run.x.copy(), node.run.state, node.run.step_index, node.run.world is None
    if isinstance(node, TensionControllerNode):
        return (node.law.k1.copy(), node.law.k2.copy(), node.law.u_min, node.law.u_max,
                node.core.book.lengths)
    if isinstance(node, PlannerNode):
        return node.last_good, dict(node.plans)
    if isinstance(node, FaultRelayNode):
        return node.link.rates
    return node.record.states


@pytest.fixture(scope='module')
def nodes(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('nodes')
    quiet = write_params(str(tmp / 'quiet.yaml'), {
        'planner': {'plan_on_start': False},
        'recorder': {'output_dir': str(tmp / 'record'), 'bag': {'enabled': False}},
        'simulator': {'start_after_subscribers': 50}})
    made = {
        'simulator': SimulatorNode(cli_args=params_args(STATION_KEEPING, quiet)),
        'controller': TensionControllerNode(cli_args=params_args(STATION_KEEPING, quiet)),
        'planner': PlannerNode(cli_args=params_args(DEPLOY, quiet)),
        'reconfigure_planner': PlannerNode(cli_args=params_args(RECONFIGURE, quiet)),
        'recorder': RecorderNode(cli_args=params_args(STATION_KEEPING, quiet)),
        'relay': FaultRelayNode(cli_args=['--ros-args', '-p', 'loss:=0.1']),
    }
    yield made
    for node in made.values():
        node.on_shutdown()
        node.destroy_node()


SEVEN = [-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0]
# (node, parameter, bad value, what the reason must say)
RUNTIME_CASES = [
    ('simulator', 'real_time_factor', NAN, 'real_time_factor: nan is not a finite number'),
    ('simulator', 'real_time_factor', 0.0, 'real_time_factor: 0.0 is below the minimum'),
    ('simulator', 'end_time_s', -5.0, 'end_time_s: -5.0 is below the minimum'),
    ('simulator', 'command_timeout_s', INF, 'command_timeout_s: inf is not a finite'),
    ('simulator', 'end_time_s', 100, 'end_time_s: expected a double (write 1.0, not 1)'),
    ('simulator', 'stop_after_plan', 'yes', 'stop_after_plan: expected a bool, got a string'),
    ('simulator', 'mode', 'free_running', 'mode: read-only'),
    ('simulator', 'initial.lengths', [0.5, 0.5], 'initial.lengths: read-only'),
    ('simulator', 'lockstep_resend_s', 0.1, 'lockstep_resend_s: read-only'),
    ('simulator', 'truth.tension_scale', [0.1, NAN, 0.0],
     'truth.tension_scale: nan is not a finite number'),
    ('simulator', 'truth.tension_scale', [0.1, 0.0], 'truth.tension_scale: expected 3 values'),
    ('simulator', 'truth.tension_scale', [0.1, -2.0, 0.0],
     'truth.tension_scale: -2.0 is below the minimum -1.0'),
    ('simulator', 'truth.tension_bias_n', [INF, 0.0, 0.0],
     'truth.tension_bias_n: inf is not a finite number'),
    ('simulator', 'truth.tension_noise', -0.1, 'truth.tension_noise: -0.1 is below the minimum'),
    ('simulator', 'truth.tension_noise', 1, 'truth.tension_noise: expected a double'),
    ('simulator', 'truth.tension_lag_s', [1.0, 1.0, 1.0], 'truth.tension_lag_s: read-only'),
    ('simulator', 'truth.seed', 3, 'truth.seed: read-only'),
    ('simulator', 'truth.noise.angle_deg', 0.1, 'truth.noise.angle_deg: read-only'),
    ('simulator', 'truth.initial_sigma.length_m', 1.0,
     'truth.initial_sigma.length_m: read-only'),
    ('controller', 'k1', -1.0, 'k1: -1.0 is below the minimum'),
    ('controller', 'k2', 2e6, 'k2: 2000000.0 is above the maximum'),
    ('controller', 'k1', [1.0], 'k1: expected a double, got a double array'),
    ('controller', 'tension_max', 0.0, 'tension_max (0.0) must exceed tension_min'),
    ('controller', 'state_timeout_s', NAN, 'state_timeout_s: nan is not a finite number'),
    ('controller', 'masses_kg', [1.0, 2.0, 3.0], 'masses_kg: read-only'),
    ('controller', 'wait_for_plan', 1, 'wait_for_plan: expected a bool, got an integer'),
    ('planner', 'maneuver', 'loop', "maneuver: 'loop' is not one of"),
    ('planner', 'n_intervals', 2, 'n_intervals: 2 is below the minimum 4'),
    ('planner', 'n_intervals', 100.0, 'n_intervals: expected an integer, got a double'),
    ('planner', 'tension_bounds', [2.0, 1.0], 'tension_bounds'),
    ('planner', 'tension_bounds', [0.01, 1.0, 2.0], 'tension_bounds: expected 2 values'),
    ('planner', 'min_length', 1.5, 'min_length: 1.5 is above the maximum'),
    ('planner', 'spin_rate', NAN, 'spin_rate: nan is not a finite number'),
    ('planner', 'start_time_s', -1.0, 'start_time_s: -1.0 is below the minimum'),
    ('planner', 'start_from', 'guess', "start_from: 'guess' is not one of"),
    ('planner', 'theta_rel_bounds_deg', [-10.0, -20.0], 'theta_rel_bounds_deg'),
    ('reconfigure_planner', 'cost', 'min_time', 'min_time needs a free final time'),
    ('reconfigure_planner', 'start', [-190.0] + SEVEN[1:],
     'start.theta_rel_deg must lie in (-180, 0)'),
    ('reconfigure_planner', 'end', SEVEN[:3] + [-0.6] + SEVEN[4:],
     'end.length_1 must be > 0'),
    ('reconfigure_planner', 'start', SEVEN[:6], 'start: expected 7 values'),
    ('reconfigure_planner', 'start', [INF] + SEVEN[1:], 'start'),
    ('recorder', 'output_dir', '/elsewhere', 'output_dir: read-only'),
    ('recorder', 'stop_with_simulator', 'no', 'stop_with_simulator: expected a bool'),
    ('relay', 'loss', 1.5, 'loss: 1.5 is above the maximum 1.0'),
    ('relay', 'jitter_s', -0.1, 'jitter_s: -0.1 is below the minimum'),
    ('relay', 'seed', 5, 'seed: read-only'),
    ('relay', 'delay_s', '1 ms', 'delay_s: expected a double, got a string'),
]


@pytest.mark.parametrize('node_key, name, value, reason', RUNTIME_CASES,
                         ids=[f'{c[0]}-{c[1]}-{c[2]!r}' for c in RUNTIME_CASES])
def test_bad_runtime_change_is_refused_reported_and_changes_nothing(
        nodes, node_key, name, value, reason):
    node = nodes[node_key]
    before_value = node.get_parameter(name).value
    before_state = copy.deepcopy(_state_of(node))
    before_errors = node.diagnostics.error_count
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    # The caller's reason names the parameter (rclpy words the descriptor refusals, the
    # node all others); the node's own reason goes to /diagnostics.
    assert name.split('.')[0] in result.reason, result.reason
    # The value and the node's state stay; the refusal is on /diagnostics.
    after = node.get_parameter(name).value
    assert after == before_value or (np.asarray(after) == np.asarray(before_value)).all()
    after_state = _state_of(node)
    if isinstance(before_state, tuple):
        for a, b in zip(before_state, after_state):
            assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b
    else:
        assert before_state == after_state
    assert node.diagnostics.error_count == before_errors + 1
    assert reason in node.diagnostics.last_error


def test_a_good_runtime_change_still_applies(nodes):
    relay = nodes['relay']
    assert relay.set_parameters([Parameter('loss', value=0.25)])[0].successful
    assert relay.link.rates.loss == 0.25


# (node class, config file, node section overrides, what the error must say)
STARTUP_CASES = [
    (PlannerNode, DEPLOY, {'maneuver': 'loop'}, "maneuver: 'loop' is not one of"),
    (PlannerNode, RECONFIGURE, {'start': [-190.0] + SEVEN[1:]},
     'start.theta_rel_deg must lie in (-180, 0)'),
    (PlannerNode, RECONFIGURE, {'cost': 'min_time'}, 'min_time needs a free final time'),
    (PlannerNode, DEPLOY, {'spin_rate': 2}, 'spin_rate: expected a double (write 1.0'),
    (PlannerNode, DEPLOY, {'tension_bounds': [1, 2]},
     'tension_bounds: expected a double array (write 1.0, not 1), got an integer array'),
    (TensionControllerNode, STATION_KEEPING, {'tension_min': 5.0, 'tension_max': 1.0},
     'tension_max (1.0) must exceed tension_min (5.0)'),
    (TensionControllerNode, STATION_KEEPING, {'state_timeout_s': 'long'},
     'state_timeout_s: expected a double, got a string'),
    (SimulatorNode, STATION_KEEPING, {'initial': {'spin_rates': [2.0]}},
     'initial.spin_rates: expected 2 values'),
    (SimulatorNode, STATION_KEEPING, {'initial': {'source': 'disk'}},
     "initial.source: 'disk' is not one of"),
    (SimulatorNode, STATION_KEEPING, {'masses_kg': [100.0, 0.0, 100.0]}, 'masses_kg'),
    (SimulatorNode, STATION_KEEPING, {'limits': {'min_length': 2.0}},
     'limits.min_length: Invalid parameter value (2.0)'),
    (SimulatorNode, STATION_KEEPING, {'truth': {'tension_lag_s': [1.0, -1.0, 0.0]}},
     'truth.tension_lag_s: -1.0 is below the minimum 0.0'),
    (SimulatorNode, STATION_KEEPING, {'truth': {'tension_lag_s': [1.0]}},
     'truth.tension_lag_s: expected 3 values'),
    (SimulatorNode, STATION_KEEPING,
     {'truth': {'tension_lag_s': [1.0, 1.0, 1.0]}, 'orbit': {'eccentricity': 0.1}},
     'truth.tension_lag_s: a tension lag on an eccentric orbit'),
    (SimulatorNode, STATION_KEEPING, {'truth': {'seed': -1}},
     'truth.seed: Invalid parameter value (-1)'),
    (SimulatorNode, STATION_KEEPING, {'truth': {'noise': {'length_m': -1.0}}},
     'truth.noise.length_m: Invalid parameter value (-1.0)'),
    (SimulatorNode, STATION_KEEPING, {'truth': {'initial_sigma': {'angle_deg': NAN}}},
     'truth.initial_sigma.angle_deg'),
    (SimulatorNode, STATION_KEEPING, {'truth': {'tension_noise': 1}},
     'truth.tension_noise: expected a double (write 1.0, not 1)'),
    (RecorderNode, STATION_KEEPING, {'bag': {'path': CONFIG_DIR}}, 'bag.path: cannot record'),
    (FaultRelayNode, STATION_KEEPING, {'message_type': 'nowhere_msgs/msg/Thing'},
     'message_type: not an importable message type'),
    (FaultRelayNode, STATION_KEEPING, {'reorder': 2.0}, 'reorder: Invalid parameter value'),
]


@pytest.mark.parametrize('cls, config, override, reason', STARTUP_CASES,
                         ids=[f'{c[0].__name__}-{c[3][:30]}' for c in STARTUP_CASES])
def test_bad_configuration_stops_the_node_naming_the_parameter(
        tmp_path, cls, config, override, reason):
    section = {PlannerNode: 'planner', TensionControllerNode: 'tension_controller',
               SimulatorNode: 'simulator', RecorderNode: 'recorder',
               FaultRelayNode: 'fault_relay'}[cls]
    values = dict(override)
    if cls is RecorderNode:
        values['output_dir'] = str(tmp_path)
    bad = write_params(str(tmp_path / 'bad.yaml'), {section: values})
    with pytest.raises(ConfigurationError) as caught:
        cls(cli_args=params_args(config, bad))
    assert reason in str(caught.value)


# Offline planning (plan.sh, sweep) reads the files itself: (file text, overrides, reason)
OFFLINE_CASES = [
    ('planner:\n  ros__parameters:\n    maneuver: loop\n', [], "maneuver: 'loop' is not one"),
    ('planner:\n  ros__parameters:\n    spin_rate: 2\n', [], 'spin_rate: expected a double'),
    ('- just\n- a list\n', [], 'not a ROS parameter file'),
    ('planner: [unclosed\n', [], 'cannot read parameter file'),
    ('planner:\n  ros__parameters:\n    maneuver: deploy\n', ['n_intervals:=2'],
     'n_intervals: 2 is below the minimum'),
    ('planner:\n  ros__parameters:\n    maneuver: deploy\n', ['intervals:=200'],
     "override 'intervals:=200'"),
    ('planner:\n  ros__parameters:\n    maneuver: deploy\n    n_intervls: 50\n', [],
     "planner declares no parameter 'n_intervls' (did you mean n_intervals"),
    ('/**:\n  ros__parameters:\n    tension_min: 0.0\n'
     'planner:\n  ros__parameters:\n    maneuver: deploy\n', ['n_intervals:=2'],
     'n_intervals: 2 is below the minimum'),  # a shared entry of another node is fine
]


@pytest.mark.parametrize('text, overrides, reason', OFFLINE_CASES)
def test_bad_planner_file_or_override_names_the_problem(tmp_path, text, overrides, reason):
    path = tmp_path / 'maneuver.yaml'
    path.write_text(text, encoding='utf-8')
    with pytest.raises(ConfigurationError, match=reason.replace('(', r'\(')):
        load_planner_values(str(path), overrides)


def test_missing_configuration_file_names_the_file(tmp_path):
    with pytest.raises(ConfigurationError, match='cannot read parameter file .*nowhere'):
        load_planner_values(str(tmp_path / 'nowhere.yaml'))


def _script(name: str) -> str:
    return os.path.join(ROOT, 'scripts', name)


# (script and arguments, what stderr must say); every case exits with status 2
SCRIPT_CASES = [
    (['run_maneuver.sh'], 'CONFIG is required'),
    (['run_maneuver.sh', 'config/nowhere.yaml'], "CONFIG 'config/nowhere.yaml' does not exist"),
    (['run_maneuver.sh', DEPLOY, '--start', 'sideways'], "'sideways' is neither plan nor"),
    (['run_maneuver.sh', DEPLOY, '--timeout', '-3'], "--timeout: '-3' is not a positive"),
    (['run_maneuver.sh', DEPLOY, '--timeout'], '--timeout needs a number of seconds'),
    (['run_maneuver.sh', DEPLOY, '--bogus'], "unknown option '--bogus'"),
    (['run_maneuver.sh', DEPLOY, 'k1=5'], 'more than one CONFIG given'),
    (['run_maneuver.sh', DEPLOY, 'k1:='], "override 'k1:=' is not name:=value"),
    (['run_maneuver.sh', DEPLOY, 'oops:k1:=5.0'], "names unknown node 'oops'"),
    (['run_maneuver.sh', DEPLOY, '--netns', 'planner'], '--netns needs NODE=NAMESPACE'),
    (['run_maneuver.sh', DEPLOY, '--netns', 'planner=tf_no_such_ns'],
     'planner=tf_no_such_ns: no such network namespace'),
    (['run_maneuver.sh', DEPLOY, '--netns', 'viewer=ns'], '--netns names unknown node'),
    (['run_maneuver.sh', DEPLOY, 'state_relay:loss:=0.1'], "unknown node 'state_relay'"),
    (['plan.sh', 'config/nowhere.yaml'], "CONFIG 'config/nowhere.yaml' does not exist"),
    (['plan.sh', DEPLOY, 'bogus:=1'], "override 'bogus:=1'"),
    (['plan.sh', DEPLOY, 'n_intervals:=2'], 'n_intervals: 2 is below the minimum'),
    (['sweep.sh', '--bogus'], "unknown argument '--bogus'"),
    (['sweep.sh', '--out'], '--out needs a directory'),
    (['two_hosts.sh', 'config/nowhere.yaml'], "CONFIG 'config/nowhere.yaml' does not exist"),
]


SCRIPTS = sorted(n for n in os.listdir(os.path.join(ROOT, 'scripts'))
                 if n.endswith('.sh') and not n.startswith('_'))


@pytest.mark.integration
@pytest.mark.parametrize('name', SCRIPTS)
def test_help_is_the_scripts_header_and_does_nothing_else(name):
    """--help prints the header comment, without the comment marks or any shell code."""
    run = subprocess.run([_script(name), '--help'], cwd=ROOT, capture_output=True,
                         text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert run.returncode == 0, run.stdout[-1500:] + run.stderr[-1500:]
    with open(_script(name), encoding='utf-8') as f:
        header = f.read().splitlines()[1]  # the first line after the shebang
    assert run.stdout.splitlines()[0] == header.lstrip('#').strip()
    assert 'set -euo pipefail' not in run.stdout and 'shellcheck' not in run.stdout
    assert not any(line.startswith('#') for line in run.stdout.splitlines())


@pytest.mark.integration
@pytest.mark.parametrize('argv, reason', SCRIPT_CASES,
                         ids=[' '.join(os.path.basename(a) for a in c[0]) for c in SCRIPT_CASES])
def test_bad_script_argument_exits_2_naming_it(tmp_path, argv, reason):
    run = subprocess.run([_script(argv[0]), *argv[1:]], cwd=ROOT, capture_output=True,
                         text=True, timeout=120, env=dict(os.environ, ROS_DOMAIN_ID='0'),
                         stdin=subprocess.DEVNULL)
    assert run.returncode == 2, run.stdout[-1500:] + run.stderr[-1500:]
    assert reason in run.stderr, run.stderr[-1500:]


@pytest.mark.integration
def test_security_enabled_without_dds_support_is_refused_clearly(tmp_path):
    """SROS2 asked for where the DDS cannot do it: exit 2 and say why, no traceback."""
    keystore = tmp_path / 'keystore'
    (keystore / 'enclaves').mkdir(parents=True)
    env = dict(os.environ, ROS_SECURITY_ENABLE='true', ROS_SECURITY_STRATEGY='Enforce',
               ROS_SECURITY_KEYSTORE=str(keystore), ROS_DOMAIN_ID='0',
               ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    exe = os.path.join(ROOT, 'install', 'tether_formation', 'lib', 'tether_formation',
                       'tension_controller')
    run = subprocess.run([exe, *params_args(STATION_KEEPING)], env=env,
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stdout[-1500:] + run.stderr[-1500:]
    assert '[FATAL] cannot create the node' in run.stderr
    # Whatever the DDS build: no enclave in the keystore, or no security plugins at all.
    assert 'ROS_SECURITY_ENABLE is true: SROS2 needs a DDS built with its security' in run.stderr
    assert 'Traceback' not in run.stderr


@pytest.mark.integration
@pytest.mark.parametrize('executable', ['simulator', 'tension_controller', 'planner',
                                        'recorder', 'fault_relay'])
def test_executable_help_prints_its_usage_and_parameters_and_starts_nothing(executable):
    exe = os.path.join(ROOT, 'install', 'tether_formation', 'lib', 'tether_formation',
                       executable)
    run = subprocess.run([exe, '--help'], capture_output=True, text=True, timeout=60,
                         env=dict(os.environ, ROS_DOMAIN_ID='0'), stdin=subprocess.DEVNULL)
    assert run.returncode == 0, run.stdout[-1500:] + run.stderr[-1500:]
    assert f'usage: ros2 run tether_formation {executable}' in run.stdout
    specs = EXECUTABLE_SPECS[executable]
    assert all(f'  {spec.name} (default ' in run.stdout for spec in specs)
    assert '[INFO]' not in run.stdout + run.stderr  # no node came up


@pytest.mark.integration
def test_executable_help_into_a_reader_that_stops_early_ends_quietly():
    # As `simulator --help | head -2`: the reader closes the pipe before the text ends.
    exe = os.path.join(ROOT, 'install', 'tether_formation', 'lib', 'tether_formation',
                       'simulator')
    read, write = os.pipe()
    os.close(read)  # a reader that has already stopped
    try:
        run = subprocess.run([exe, '--help'], stdout=write, stderr=subprocess.PIPE,
                             text=True, timeout=60, stdin=subprocess.DEVNULL,
                             env=dict(os.environ, ROS_DOMAIN_ID='0'))
    finally:
        os.close(write)
    assert run.returncode == 0, run.stderr[-1500:]
    assert 'Traceback' not in run.stderr and 'BrokenPipeError' not in run.stderr
