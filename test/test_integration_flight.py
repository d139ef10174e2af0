"""Integration: the executables as separate processes over DDS, flying real runs."""

from __future__ import annotations

import json
import math
import os
import subprocess

from builtin_interfaces.msg import Duration
import numpy as np
from process_helpers import (
    CONFIG_DIR, DiagnosticsWatch, next_domain, NodeProcess, Probe, ROOT, write_params,
)
import pytest
from sensor_msgs.msg import JointState
from tether_formation.dynamics.scaling import orbit_rate
from tether_formation.dynamics.state import TETHER_NAMES
from tether_formation.ros.common import PLAN_QOS, stamp, STREAM_QOS
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

pytestmark = pytest.mark.integration
STATION_KEEPING = os.path.join(CONFIG_DIR, 'station_keeping.yaml')
L = 10000.0  # reference length of station_keeping.yaml, m


def test_station_keeping_for_two_orbits(tmp_path):
    """Issue #2 acceptance: lengths within 1e-4 L and spin within 0.1 % for two orbits."""
    out = tmp_path / 'station_keeping'
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()))
    run = subprocess.run(
        [os.path.join(ROOT, 'scripts', 'run_maneuver.sh'), STATION_KEEPING, '--out', str(out),
         '--timeout', '600'], env=env, capture_output=True, text=True, timeout=700)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    two_orbits = 4.0 * math.pi / orbit_rate(500.0)
    assert summary['run_state'] == 'finished'
    assert summary['sim_time_s'] == pytest.approx(two_orbits, abs=1.0)
    assert summary['steps'] == 11354
    assert summary['states_recorded'] == summary['steps'] + 1, 'the recorder lost states'
    assert max(summary['max_length_error']) < 1e-4
    for bound in ('min', 'max'):
        np.testing.assert_allclose(summary['lengths'][bound], 1.0, atol=1e-4)
        np.testing.assert_allclose(summary['spin_rates'][bound], 2.0, rtol=1e-3)
    final = summary['final_state']
    assert final['theta_rel_deg'] == pytest.approx(-120.0, abs=0.01)
    assert len(final['spin_rates']) == 2 and len(final['length_rates']) == 3
    assert 'wall_time_s' in summary


def test_a_run_in_a_namespace_is_flown_recorded_and_timed(tmp_path):
    """--namespace moves every relative topic; the supervisor's run.json matches the run."""
    out = tmp_path / 'namespaced'
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()))
    run = subprocess.run(
        [os.path.join(ROOT, 'scripts', 'run_maneuver.sh'), STATION_KEEPING, '--out', str(out),
         '--namespace', 'sat_a', '--timeout', '300', 'simulator:end_time_s:=500.0'],
        env=env, capture_output=True, text=True, timeout=400)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['steps'] == 500 and summary['states_recorded'] == 501
    topics = set(summary['bag']['messages'])
    assert {'/sat_a/formation/state', '/sat_a/formation/tension_cmd',
            '/sat_a/formation/run_status', '/clock', '/diagnostics'} <= topics
    assert not any(t.startswith('/formation/') for t in topics), topics
    record = json.loads((out / 'run.json').read_text())
    assert record['exit_status'] == 0
    assert record['run'] == {**record['run'], 'state': 'finished', 'end_reason': 'end_time',
                             'steps': 500, 'sim_time_s': 500.0}
    timeline = record['timeline_s']
    assert timeline['nodes_started'] < timeline['run_started'] < timeline['run_ended'] \
        <= timeline['simulator_exited'] <= timeline['nodes_stopped'] <= timeline['done']


def _smoothstep(s):
    return 3 * s ** 2 - 2 * s ** 3, 6 * s - 6 * s ** 2


def test_follows_a_published_trajectory(tmp_path):
    """A commanded-length trajectory from a test publisher, with an absolute start stamp."""
    domain = next_domain()
    probe = Probe(domain)
    procs = []
    try:
        start, duration, growth = 200.0, 1000.0, 0.05
        traj = JointTrajectory(joint_names=list(TETHER_NAMES))
        traj.header.stamp = stamp(start)
        for t in np.linspace(0.0, duration, 41):
            s, ds = _smoothstep(t / duration)
            point = JointTrajectoryPoint(
                positions=[L * (1.0 + growth * s)] * 3,
                velocities=[L * growth * ds / duration] * 3,
                time_from_start=Duration(sec=int(t), nanosec=int(round((t % 1) * 1e9))))
            traj.points.append(point)
        pub = probe.node.create_publisher(JointTrajectory, 'formation/commanded_lengths',
                                          PLAN_QOS)
        pub.publish(traj)
        diag = DiagnosticsWatch(probe)
        states, commands = {}, {}
        probe.node.create_subscription(
            JointState, 'formation/state',
            lambda m: states.__setitem__(m.header.stamp.sec, np.array(m.position)), STREAM_QOS)
        probe.node.create_subscription(
            JointState, 'formation/tension_cmd',
            lambda m: commands.__setitem__(m.header.stamp.sec, np.array(m.position)),
            STREAM_QOS)
        procs.append(NodeProcess('tension_controller', domain, str(tmp_path), [STATION_KEEPING]))
        probe.wait_for(
            lambda: diag.values('/tension_controller').get('accepted_trajectories') == '1',
            30.0, 'the controller to accept the trajectory')
        # Start once the controller and this probe both listen.
        overrides = write_params(str(tmp_path / 'p.yaml'), {
            'simulator': {'end_time_s': 1800.0, 'start_after_subscribers': 2}})
        sim = NodeProcess('simulator', domain, str(tmp_path), [STATION_KEEPING, overrides])
        procs.append(sim)
        probe.wait_for(lambda: not sim.alive(), 120.0, 'the simulator to finish')
        assert sim.wait(1.0) == 0, sim.log()[-2000:]
        probe.wait_for(lambda: 1800 in states and 1799 in commands, 10.0, 'the last messages')
    finally:
        for p in procs:
            p.stop()
        probe.close()
    lengths = {t: p[2:5] / L for t, p in states.items()}
    # Before the start stamp: the measured lengths are held.
    for t in range(0, int(start)):
        np.testing.assert_allclose(lengths[t], 1.0, atol=1e-4)
    # The controller's commanded lengths are the trajectory, interpolated at the state time.
    for t in (200, 450, 700, 1100, 1500):
        s, _ = _smoothstep(min(max((t - start) / duration, 0.0), 1.0))
        np.testing.assert_allclose(commands[t] / L, 1.0 + growth * s, atol=1e-9)
    # While reeling, Eq. 22 lags by about (k2 / k1) Lambda' (steady-ramp solution).
    w = orbit_rate(500.0)
    peak_rate = growth * 1.5 / (duration * w)
    lag_bound = 0.1 * peak_rate * 1.2 + 1e-4
    for t in range(int(start), int(start + duration)):
        assert np.max(np.abs(lengths[t] - commands[t] / L)) < lag_bound, t
    # After the trajectory the final lengths are held.
    np.testing.assert_allclose(lengths[1800], 1.0 + growth, atol=1e-4)


def _truth_run(tmp_path, name: str, seed: int) -> dict:
    out = tmp_path / name
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain()))
    run = subprocess.run(
        [os.path.join(ROOT, 'scripts', 'run_maneuver.sh'), STATION_KEEPING, '--out', str(out),
         '--timeout', '300', 'simulator:end_time_s:=1500.0',
         'simulator:truth.noise.length_m:=2.0', 'simulator:truth.noise.angle_deg:=0.01',
         'simulator:truth.tension_lag_s:=[5.0,5.0,5.0]',
         'simulator:truth.tension_scale:=[0.02,-0.02,0.0]',
         f'simulator:truth.seed:={seed}'],
        env=env, capture_output=True, text=True, timeout=400)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return json.loads((out / 'summary.json').read_text())


def test_a_noisy_lagged_world_is_flown_recorded_from_its_truth_and_repeated_by_its_seed(
        tmp_path):
    """The truth model over DDS: both state topics recorded, the summary from the truth.

    Eq. 22 holds the lengths against a 5 s tension lag, 2 % scale errors and 2 m of
    length noise (2e-4 L): the true lengths stay within 2e-3 L of 1. The same seed gives
    the same final state bit for bit (lockstep, seeded noise); another seed does not.
    """
    first = _truth_run(tmp_path, 'a', 3)
    assert first['errors_from'] == 'formation/true_state'
    assert first['steps'] == 1500
    assert first['true_states_recorded'] == first['states_recorded'] == 1501
    assert first['bag']['messages']['/formation/true_state'] == 1501
    for bound in ('min', 'max'):
        np.testing.assert_allclose(first['lengths'][bound], 1.0, atol=2e-3)
    true_lengths = np.array(first['final_state']['lengths'])
    measured = np.array(first['measured']['final_state']['lengths'])
    assert 0.0 < np.max(np.abs(measured - true_lengths)) < 5 * 2e-4 * math.sqrt(2.0)
    again = _truth_run(tmp_path, 'b', 3)
    assert again['final_state'] == first['final_state']
    other = _truth_run(tmp_path, 'c', 4)
    assert other['final_state'] != first['final_state']
