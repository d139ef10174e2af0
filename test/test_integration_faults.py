"""Integration: a lockstep run is deterministic, also when the simulator is stopped a while.

Two station-keeping runs of the same file, the second with the simulator frozen by
SIGSTOP for a few seconds of wall time (over UDP alone: see process_helpers.udp_only), must
end in exactly the same state. While the
simulator is frozen the controller's watchdog reports STALE on /diagnostics (read back
from the run's bag), and no command answers anything but a published state.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time

from process_helpers import (
    CONFIG_DIR, isolated_env, ROOT, run_node_pid, SimTimeWatch, stopped, udp_only,
)
import pytest
from tether_formation.records.bag_file import read_bag
from tether_formation.records.json_file import read_json

pytestmark = pytest.mark.integration
RUN = os.path.join(ROOT, 'scripts', 'run_maneuver.sh')
CONFIG = os.path.join(CONFIG_DIR, 'station_keeping.yaml')
RUN_S = 3000  # station keeping, steps of 1 s
ARGS = (f'simulator:end_time_s:={RUN_S}.0', 'tension_controller:state_timeout_s:=0.5')
STALE = 3  # diagnostic_msgs/DiagnosticStatus.STALE


def _start(out: str, env: dict[str, str] | None = None,
           args: tuple[str, ...] = ARGS) -> subprocess.Popen:
    """Start a run (in a fresh ROS domain unless ``env`` names one)."""
    return subprocess.Popen([RUN, CONFIG, '--out', out, '--timeout', '240', *args],
                            env=env or isolated_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def test_lockstep_runs_are_deterministic_through_a_frozen_simulator(tmp_path):
    plain, frozen = str(tmp_path / 'plain'), str(tmp_path / 'frozen')
    first = _start(plain)
    output, _ = first.communicate(timeout=300)
    assert first.returncode == 0, output[-2000:]
    # The progress of a run is reported in the simulator's log only: every tenth of it.
    with open(os.path.join(plain, 'logs', 'simulator.log'), encoding='utf-8') as f:
        percents = [int(p) for p in re.findall(r'\((\d+) %\)', f.read())]
    assert percents == list(range(10, 101, 10)), percents

    # Over UDP (udp_only): the freeze is the simulator's, not the shared-memory transport's.
    env = udp_only(isolated_env())
    watch = SimTimeWatch(int(env['ROS_DOMAIN_ID']))  # before the run: it lasts seconds
    # The run waits for the watch: over UDP alone a watch can be matched later than the
    # run takes to pass the point to stop it at.
    second = _start(frozen, env, (*ARGS, 'simulator:start_after_status_subscribers:=3'))
    try:
        watch.wait(0.2 * RUN_S, 120.0)  # a fifth of the run: the rest outlasts the stop
        with stopped(run_node_pid('simulator', frozen)):
            time.sleep(3.0)
        output, _ = second.communicate(timeout=300)
    finally:
        watch.close()
        if second.poll() is None:
            second.kill()
    assert second.returncode == 0, output[-2000:]

    a, b = (read_json(os.path.join(d, 'summary.json')) for d in (plain, frozen))
    assert a['steps'] == b['steps'] == RUN_S
    # Bit for bit: lockstep integrates the same commands whatever the wall-clock timing.
    assert a['final_state'] == b['final_state']
    assert a['max_length_error'] == b['max_length_error']

    stale, states, commands = [], set(), []
    for topic, _, msg in read_bag(os.path.join(frozen, 'bag')):
        if topic == '/diagnostics':
            stale += [s for s in msg.status
                      if s.name == '/tension_controller' and s.level == STALE]
        elif topic == '/formation/state':
            states.add((msg.header.stamp.sec, msg.header.stamp.nanosec))
        elif topic == '/formation/tension_cmd':
            commands.append((msg.header.stamp.sec, msg.header.stamp.nanosec))
    assert stale, 'the controller never reported STALE while the simulator was stopped'
    assert 'no state for more than 0.5 s' in stale[0].message
    # Every command answers a published state, and the run answered each state it used.
    assert set(commands) <= states
    assert len(set(commands)) >= b['steps']


def test_stale_clock_stops_the_commands_and_the_run_waits(tmp_path):
    """/clock sent only every 0.3 s of wall time at 100x: states outrun it by up to 30 s.

    The controller answers no state more than clock_lead_limit_s (10 s) ahead of /clock,
    so the free-running simulator runs out of commands, pauses (command_timeout_s), and
    goes on when /clock has caught up and commands come again.
    """
    out = str(tmp_path / 'stale_clock')
    run = subprocess.run(
        [RUN, CONFIG, '--out', out, '--timeout', '240', 'simulator:mode:=free_running',
         'simulator:real_time_factor:=100.0', 'simulator:clock_period_s:=0.3',
         'simulator:lockstep_resend_s:=0.05', 'simulator:end_time_s:=1000.0',
         'tension_controller:clock_lead_limit_s:=10.0'],
        env=isolated_env(), capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    summary = read_json(os.path.join(out, 'summary.json'))
    controller = summary['node_reports']['/tension_controller']
    simulator = summary['node_reports']['/simulator']
    assert int(controller['states_ahead_of_clock']) > 0, controller
    assert 'ahead of /clock' in controller['last_error']
    pauses = int(simulator['command_timeouts'])
    assert pauses > 0, simulator
    # Every pause ended (a paused run never finishes), and nothing unsafe was flown
    # meanwhile: station keeping held the lengths.
    assert summary['run_state'] == 'finished' and summary['steps'] == 1000
    assert max(abs(e) for e in summary['max_length_error']) < 1e-3


def test_killed_recorder_leaves_a_recovered_bag(tmp_path):
    """SIGKILL the recorder mid-run: the run stops with status 1 and the bag is rebuilt."""
    out = str(tmp_path / 'killed_recorder')
    env = isolated_env()
    watch = SimTimeWatch(int(env['ROS_DOMAIN_ID']))
    # A long run: the supervisor must see the recorder die well before the run's end.
    second = _start(out, env, ('simulator:end_time_s:=30000.0',))
    try:
        watch.wait(2400.0, 120.0)
        os.kill(run_node_pid('recorder', out), signal.SIGKILL)
        output, _ = second.communicate(timeout=120)
    finally:
        watch.close()
        if second.poll() is None:
            second.kill()
    assert second.returncode == 1, output[-2000:]
    # The bag was rebuilt: complete again, with the broken file kept beside it.
    bag = os.path.join(out, 'bag')
    assert os.path.exists(os.path.join(bag, 'metadata.yaml')), output[-2000:]
    assert os.path.exists(os.path.join(bag, 'bag.mcap.broken')), output[-2000:]
    states = sum(1 for topic, _, _ in read_bag(bag) if topic == '/formation/state')
    # Whole chunks of the bag survive: the states of at least the first seconds.
    assert states > 1000
