"""Integration: bad input on every subscribed topic is rejected, reported, and survived.

Table-driven: each case publishes one bad message to a running system and checks that
(1) the receiving node reports the reason on /diagnostics, (2) it is still running and
(3) it kept its last good state, command and plan. A flood of bad messages on every
subscribed topic must not flood the logs or stop the lockstep run.
"""

from __future__ import annotations

import math
import os
import signal
import time

from builtin_interfaces.msg import Duration
from process_helpers import (
    CONFIG_DIR, DiagnosticsWatch, next_domain, NodeProcess, Probe, write_params,
)
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from tether_formation.dynamics.state import JOINT_NAMES, TETHER_NAMES
from tether_formation.ros.common import PLAN_QOS, stamp, STREAM_QOS
from tether_formation.world.run_protocol import RUN_STATUS_LABELS
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

pytestmark = pytest.mark.integration
STATION_KEEPING = os.path.join(CONFIG_DIR, 'station_keeping.yaml')
NAN, INF = float('nan'), float('inf')
L = 10000.0


def _cmd(names=TETHER_NAMES, effort=(1.0, 1.0, 1.0), t=0.0):
    return _joint(names, [], [], effort, t)


def _joint(names, position, velocity, effort, t):
    msg = JointState(name=list(names), position=list(position), velocity=list(velocity),
                     effort=list(effort))
    msg.header.stamp = stamp(t)
    return msg


def _state(position=(0.0, -2.0, L, L, L), velocity=(0.0, 0.0, 0.0, 0.0, 0.0),
           names=JOINT_NAMES, t=1.0):
    return _joint(names, position, velocity, [], t)


def _traj(names=TETHER_NAMES, times=(0.0, 50.0, 100.0), lengths=None, velocities=None):
    msg = JointTrajectory(joint_names=list(names))
    for i, t in enumerate(times):
        pos = lengths[i] if lengths is not None else [L] * len(names)
        vel = velocities[i] if velocities is not None else []
        sec = math.floor(t)
        msg.points.append(JointTrajectoryPoint(
            positions=list(pos), velocities=list(vel),
            time_from_start=Duration(sec=int(sec), nanosec=int(round((t - sec) * 1e9)))))
    return msg


# (topic, node, message factory taking the current sim time, expected reason)
CASES = [
    ('formation/tension_cmd', '/simulator',
     lambda now: _cmd(names=('tether_1', 'tether_2', 'boom'), t=now), 'unknown joint names'),
    ('formation/tension_cmd', '/simulator',
     lambda now: _cmd(names=('tether_1', 'tether_2'), effort=(1.0, 1.0), t=now),
     'expected exactly the names'),
    ('formation/tension_cmd', '/simulator',
     lambda now: _cmd(effort=(1.0, 1.0), t=now), 'expected 3 efforts'),
    ('formation/tension_cmd', '/simulator',
     lambda now: _cmd(effort=(NAN, 1.0, 1.0), t=now), 'NaN or Inf'),
    ('formation/tension_cmd', '/simulator',
     lambda now: _cmd(effort=(1.0, INF, 1.0), t=now), 'NaN or Inf'),
    ('formation/tension_cmd', '/simulator',
     lambda now: _cmd(t=now + 1e6), 'after the current state'),
    ('formation/tension_cmd', '/simulator', lambda now: JointState(), 'expected exactly'),
    ('formation/state', '/tension_controller',
     lambda now: _state(names=('theta_1', 'theta_2', 'tether_1', 'tether_2', 'mast'), t=now),
     'unknown joint names'),
    ('formation/state', '/tension_controller',
     lambda now: _state(names=('theta_1', 'tether_1', 'tether_2'), position=(0.0, L, L),
                        velocity=(0.0, 0.0, 0.0), t=now), 'missing joint names'),
    ('formation/state', '/tension_controller',
     lambda now: _state(velocity=(0.0, 0.0, 0.0, 0.0), t=now), '4 velocities'),
    ('formation/state', '/tension_controller',
     lambda now: _state(position=(NAN, -2.0, L, L, L), t=now), 'NaN or Inf'),
    ('formation/state', '/tension_controller',
     lambda now: _state(position=(0.0, -2.0, 0.0, L, L), t=now), 'non-positive tether length'),
    ('formation/state', '/tension_controller', lambda now: _state(t=0.0), 'older than'),
    # One state from far in the future must not make every later state 'older'.
    ('formation/state', '/tension_controller', lambda now: _state(t=now + 1e6),
     'ahead of /clock'),
    ('formation/state', '/tension_controller', lambda now: JointState(), 'no joint names'),
    ('formation/commanded_lengths', '/tension_controller',
     lambda now: _traj(names=('tether_1', 'tether_2', 'winch')), 'unknown joint names'),
    ('formation/commanded_lengths', '/tension_controller',
     lambda now: _traj(times=()), 'no points'),
    ('formation/commanded_lengths', '/tension_controller',
     lambda now: _traj(times=(0.0, 60.0, 60.0)), 'not strictly increasing'),
    ('formation/commanded_lengths', '/tension_controller',
     lambda now: _traj(times=(0.0, 60.0), lengths=[[L] * 3, [L, NAN, L]]), 'NaN or Inf'),
    ('formation/commanded_lengths', '/tension_controller',
     lambda now: _traj(times=(0.0, 60.0), lengths=[[L] * 3, [L, -5.0, L]]),
     'non-positive length'),
    ('formation/commanded_lengths', '/tension_controller',
     lambda now: _traj(times=(0.0, 60.0), lengths=[[L] * 3, [L, L]]), '2 positions'),
    ('formation/commanded_lengths', '/tension_controller',
     lambda now: _traj(times=(-5.0, 60.0)), 'negative time_from_start'),
    ('formation/commanded_lengths', '/tension_controller',
     lambda now: JointTrajectory(), 'no joint names'),
]


@pytest.fixture
def running_system(tmp_path):
    """Start the simulator (free-running at 100x), controller and recorder with a plan."""
    domain = next_domain()
    probe = Probe(domain)
    fast = write_params(str(tmp_path / 'fast.yaml'), {
        # A command timeout is 0.1 s of wall time at 100x: under load one fires between a
        # bad message and its report and takes last_error. This test is about bad input.
        'simulator': {'mode': 'free_running', 'real_time_factor': 100.0, 'end_time_s': 0.0,
                      'diagnostics_period_s': 0.2, 'command_timeout_s': 1000.0},
        'tension_controller': {'diagnostics_period_s': 0.2},
        'recorder': {'output_dir': str(tmp_path / 'record')},
    })
    params = [STATION_KEEPING, fast]
    procs = {name: NodeProcess(name, domain, str(tmp_path), params)
             for name in ('tension_controller', 'recorder', 'simulator')}
    diag = DiagnosticsWatch(probe)
    publishers = {
        'formation/tension_cmd': probe.node.create_publisher(
            JointState, 'formation/tension_cmd', STREAM_QOS),
        'formation/state': probe.node.create_publisher(JointState, 'formation/state',
                                                       STREAM_QOS),
        'formation/commanded_lengths': probe.node.create_publisher(
            JointTrajectory, 'formation/commanded_lengths', PLAN_QOS),
    }
    try:
        publishers['formation/commanded_lengths'].publish(_traj())
        probe.wait_for(
            lambda: diag.values('/tension_controller').get('accepted_trajectories') == '1',
            30.0, 'the good trajectory to be accepted')
        probe.wait_for(lambda: diag.values('/simulator').get('run_state') == 'running', 30.0,
                       'the simulator to run')
        yield probe, diag, publishers, procs, tmp_path
    finally:
        for p in procs.values():
            if p.alive():
                p.stop(signal.SIGKILL)
        probe.close()


def test_bad_inputs_are_rejected_and_survived(running_system):
    probe, diag, publishers, procs, tmp_path = running_system
    outcomes = []
    for topic, node, make, reason in CASES:
        before = int(diag.values(node).get('error_count', '0'))
        now = float(diag.values('/simulator').get('sim_time_s', '0'))
        publishers[topic].publish(make(now))
        probe.wait_for(lambda: int(diag.values(node).get('error_count', '0')) > before, 10.0,
                       f'{node} to report a bad message on {topic} ({reason})')
        last_error = diag.values(node)['last_error']
        outcomes.append((topic, reason, last_error))
        assert reason in last_error, f'{topic}: expected "{reason}", got "{last_error}"'
        assert all(p.alive() for p in procs.values()), f'a node died after "{reason}"'
    # The last good plan is still in force and the run went on.
    controller = diag.values('/tension_controller')
    assert controller['accepted_trajectories'] == '1'
    assert float(controller['trajectory_duration_s']) == pytest.approx(100.0)
    assert int(controller['rejected_trajectories']) == sum(
        1 for c in CASES if c[0] == 'formation/commanded_lengths')
    steps = int(diag.values('/simulator')['steps'])
    probe.wait_for(lambda: int(diag.values('/simulator')['steps']) > steps + 20, 10.0,
                   'the simulation to keep running')
    assert diag.values('/simulator')['run_state'] == 'running'
    assert int(diag.values('/simulator')['rejected_commands']) >= 6
    # Ctrl-C: every node exits cleanly and the recorder flushes its summary.
    for name in ('simulator', 'tension_controller', 'recorder'):
        assert procs[name].stop(signal.SIGINT, timeout=10.0) == 0, procs[name].log()[-2000:]
    assert (tmp_path / 'record' / 'summary.json').exists()


def test_tether_commanded_to_push_stops_the_run(tmp_path):
    """The test answers the simulator itself, with a negative tension."""
    domain = next_domain()
    probe = Probe(domain)
    sim = NodeProcess('simulator', domain, str(tmp_path), [STATION_KEEPING])
    try:
        diag = DiagnosticsWatch(probe)
        pub = probe.node.create_publisher(JointState, 'formation/tension_cmd', STREAM_QOS)
        answered = []

        def answer(state):
            if not answered:
                answered.append(state.header.stamp)
                cmd = _cmd(effort=(-1.0, 1.0, 1.0))
                cmd.header.stamp = state.header.stamp
                pub.publish(cmd)

        probe.node.create_subscription(JointState, 'formation/state', answer, STREAM_QOS)
        probe.wait_for(lambda: not sim.alive(), 30.0, 'the simulator to stop')
        assert sim.wait(1.0) == 1
        # The reason travels in the simulator's last report.
        assert 'tether_1 commanded to push' in diag.values('/simulator')['halt_reason'], \
            sim.log()[-2000:]
    finally:
        sim.stop(signal.SIGKILL)
        probe.close()


def _bad_plan_info():
    msg = Float64MultiArray(data=[1.0, 2.0])
    msg.layout.dim = [MultiArrayDimension(label='k1', size=1, stride=1)]
    return msg


def _bad_run_status():
    msg = Float64MultiArray(data=[99.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    msg.layout.dim = [MultiArrayDimension(label=label, size=1, stride=1)
                      for label in RUN_STATUS_LABELS]
    return msg


# Every topic a node of the closed loop subscribes to, with messages each refused: topic,
# message class, QoS, messages (cycled), nodes that reject them.
FLOOD = [
    ('formation/tension_cmd', JointState, STREAM_QOS,
     [_cmd(names=('tether_1', 'tether_2', 'boom')), _cmd(effort=(NAN, 1.0, 1.0)),
      _cmd(t=1e8)], ('simulator',)),
    ('formation/state', JointState, STREAM_QOS,
     [_state(position=(NAN, -2.0, L, L, L)), _state(names=('a', 'b', 'c', 'd', 'e'))],
     ('tension_controller', 'recorder')),
    ('formation/commanded_lengths', JointTrajectory, PLAN_QOS, [_traj(times=(0.0, 5.0, 5.0))],
     ('tension_controller',)),
    ('formation/reference', JointTrajectory, PLAN_QOS, [JointTrajectory()],
     ('tension_controller', 'simulator')),
    ('formation/plan_info', Float64MultiArray, PLAN_QOS, [_bad_plan_info()],
     ('tension_controller',)),
    ('formation/run_status', Float64MultiArray, PLAN_QOS, [_bad_run_status()], ('recorder',)),
]
FLOOD_S = 5.0


def _steps_and_wall(diag, probe, seconds: float) -> tuple[int, float]:
    """Return the simulator's steps at the end of a spin of ``seconds``, and that time."""
    probe.spin_for(seconds)
    return int(diag.values('/simulator')['steps']), time.monotonic()


def _error_lines(proc: NodeProcess) -> int:
    return sum(1 for line in proc.log().splitlines() if '[ERROR]' in line)


def test_a_flood_of_bad_input_is_counted_not_logged(tmp_path):
    """Bad messages on every subscribed topic as fast as one publisher goes, for 5 s.

    The log gets at most a line a second per kind of rejection; /diagnostics keeps every
    count; the lockstep run keeps stepping.
    """
    domain = next_domain()
    probe = Probe(domain)
    params = write_params(str(tmp_path / 'flood.yaml'), {
        # Runs until stopped (no plan comes), subscribed to formation/reference too.
        'simulator': {'end_time_s': 0.0, 'stop_after_plan': True, 'start_after_subscribers': 2,
                      'diagnostics_period_s': 0.2},
        'tension_controller': {'diagnostics_period_s': 0.2},
        'recorder': {'output_dir': str(tmp_path / 'record'), 'bag': {'enabled': False}},
    })
    procs = {name: NodeProcess(name, domain, str(tmp_path), [STATION_KEEPING, params])
             for name in ('tension_controller', 'recorder', 'simulator')}
    try:
        diag = DiagnosticsWatch(probe)
        pubs = [(probe.node.create_publisher(cls, topic, qos), msgs)
                for topic, cls, qos, msgs, _ in FLOOD]
        probe.wait_for(lambda: int(diag.values('/simulator').get('steps', '0')) > 500, 60.0,
                       'the lockstep run to be under way')
        errors_before = {n: _error_lines(p) for n, p in procs.items()}
        counting_since = time.monotonic()
        s0, w0 = _steps_and_wall(diag, probe, 0.5)
        s1, w1 = _steps_and_wall(diag, probe, 1.0)
        sent = [0] * len(FLOOD)
        end = time.monotonic() + FLOOD_S
        s2, w2 = _steps_and_wall(diag, probe, 0.0)
        while time.monotonic() < end:
            for k, (pub, msgs) in enumerate(pubs):
                for _ in range(20 if k == 0 else 5):
                    pub.publish(msgs[sent[k] % len(msgs)])
                    sent[k] += 1
            probe.executor.spin_once(timeout_sec=0.0)
        s3, w3 = _steps_and_wall(diag, probe, 0.0)
        probe.spin_for(2.0)  # the nodes work off their queues and report
        assert all(p.alive() for p in procs.values())
        rate_before = (s1 - s0) / (w1 - w0)
        rate_flood = (s3 - s2) / (w3 - w2)
        sim = {k: int(v) for k, v in diag.values('/simulator').items()
               if k in ('rejected_commands', 'future_commands', 'error_count', 'steps')}
        ctl = diag.values('/tension_controller')
        rec = diag.values('/recorder')
        lines = {n: _error_lines(p) - errors_before[n] for n, p in procs.items()}
        counted_s = time.monotonic() - counting_since
        print(f'sent {sent}; simulator {sim}; controller rejected states '
              f'{ctl["rejected_states"]}, errors {ctl["error_count"]}; recorder errors '
              f'{rec["error_count"]}; error lines {lines}; steps/s {rate_before:.0f} before, '
              f'{rate_flood:.0f} under the flood')
        # Every rejection counted on /diagnostics: the simulator refused nothing else.
        assert sim['error_count'] == sim['rejected_commands'] + sim['future_commands']
        assert sim['rejected_commands'] > 0 and sim['future_commands'] > 0
        assert int(ctl['rejected_states']) > 0 and int(ctl['rejected_trajectories']) > 0
        # Kinds per node: simulator 3 (malformed, future, plan), controller 4 (state,
        # trajectory, reference, plan_info), recorder 2 (state, run_status); a line a
        # second each while the lines were counted, plus the first of each kind.
        for name, kinds in (('simulator', 3), ('tension_controller', 4), ('recorder', 2)):
            assert lines[name] <= kinds * (math.ceil(counted_s) + 1), (name, lines[name])
        assert sim['error_count'] > 20 * lines['simulator']
        assert int(ctl['error_count']) > 20 * lines['tension_controller']
        # Still stepping, under the flood and after it. The rates are printed, not
        # compared: their ratio is the machine's (what else runs on its cores), and the
        # line counts above are what keeps a flood cheap.
        assert s3 > s2, (s2, s3)
        s4, _ = _steps_and_wall(diag, probe, 1.0)
        assert s4 > s3 and diag.values('/simulator')['run_state'] == 'running'
        for name in ('simulator', 'tension_controller', 'recorder'):
            assert procs[name].stop(signal.SIGINT, timeout=10.0) == 0, procs[name].log()[-2000:]
    finally:
        for p in procs.values():
            if p.alive():
                p.stop(signal.SIGKILL)
        probe.close()
