"""Integration: a planned deployment flown over DDS by scripts/run_maneuver.sh.

The deployment (deployment_flight.py) is checked against the maneuver's end conditions
and against an independent prediction: the planner's own validation flight, which flies
the same commanded lengths through the same law in one process, without DDS. Its bag,
report and figures are checked as written. Other flights of it: at 8 rev/orbit with the
libration feedback, planned from the measured state, interrupted by Ctrl-C, and on two
hosts (the same numbers as on one).
"""

from __future__ import annotations

import math
import os
import signal
import subprocess

from deployment_flight import (
    assert_end_conditions, DEPLOY, fly_deployment, ROOT, run_output, SETTLE_ORBITS,
    start_deployment,
)
from mcap.reader import make_reader
import numpy as np
from process_helpers import isolated_env, wait_for_sim_time
import pytest
from tether_formation.records.bag_file import bag_counts, read_bag
from tether_formation.records.json_file import read_json
from tether_formation.world.run_protocol import EndReason, RunState, RunStatus
import yaml

pytestmark = pytest.mark.integration
TOPICS = {'/formation/state', '/formation/tension_cmd', '/formation/commanded_lengths',
          '/formation/reference', '/formation/plan_info', '/formation/run_status',
          '/formation/satellites', '/clock', '/diagnostics', '/formation/true_state',
          '/formation/world_estimate', '/formation/held_command'}


def test_configured_start_orientation_is_the_one_the_planner_chooses(deployment):
    """deploy.yaml states the search's choice of theta_1 for --start measured: keep it true."""
    out, _ = deployment
    plan = read_json(os.path.join(out, 'plan.json'))
    with open(DEPLOY, encoding='utf-8') as f:
        configured = yaml.safe_load(f)['simulator']['ros__parameters']['initial']
    chosen = math.degrees(plan['start_state']['theta_1_rad'])
    difference = (configured['theta_1_deg'] - chosen + 180.0) % 360.0 - 180.0
    assert abs(difference) < 0.01, (configured['theta_1_deg'], chosen)


def test_deployment_meets_its_end_conditions(deployment):
    _, summary = deployment
    assert summary['run_state'] == 'finished'
    assert_end_conditions(summary['boundary_error']['at_plan_end'])
    # After the settle time of station keeping too, which holds the plan's final state.
    assert_end_conditions(summary['boundary_error']['at_run_end'])
    be = summary['boundary_error']
    assert be['max_at_plan_end'] < 1e-3 and be['max_at_run_end'] < 1e-3, be
    final = summary['final_state']
    assert all(abs(lam - 1.0) < 1e-3 for lam in final['lengths'][:2])
    assert all(abs(w - 2.0) < 1e-3 for w in final['spin_rates'])


def test_deployment_at_8_rev_per_orbit_flies_with_the_libration_feedback(tmp_path):
    """Fly the deployment at 8 rev/orbit, which needs the libration feedback.

    Eq. 22 alone cannot fly this plan (its validation fails); with lqr it meets its end
    conditions over DDS, within 1e-3 at the end of the plan and of the run.
    """
    out = str(tmp_path)
    run = fly_deployment(out, 'planner:spin_rate:=8.0')
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = read_json(os.path.join(out, 'summary.json'))
    plan = summary['plan']
    assert plan['validation']['libration_feedback'] == 'lqr' and plan['validation']['passed']
    assert not plan['validation_eq22']['passed'], plan['validation_eq22']
    be = summary['boundary_error']
    assert be['max_at_plan_end'] < 1e-3 and be['max_at_run_end'] < 1e-3, be
    assert summary['max_deviation_from_plan']['max'] < 1e-3
    assert summary['max_deviation_from_plan']['max'] == pytest.approx(
        plan['validation']['max_state_error'], rel=0.02, abs=1e-5)
    controller = summary['node_reports']['/tension_controller']
    assert controller['feedback_active'] == 'True' and controller['plan_mismatch'] == ''
    assert float(controller['gain_computation_s']) > 0.0


def test_flight_agrees_with_the_planners_validation_flight(deployment):
    _, summary = deployment
    predicted = summary['plan']['validation']['max_state_error']
    flown = summary['max_deviation_from_plan']['max']
    # Same law, same hold period, same dynamics: only the integrator tolerances, the
    # SI round trip of the messages and the sampling of the commanded profile differ.
    assert flown == pytest.approx(predicted, rel=0.02, abs=1e-5)
    assert flown < summary['plan']['validation']['tolerance']
    # The plan flown is the one the planner reported in plan.json.
    assert summary['plans_received'] == 1
    assert summary['plan']['status'] == 'converged'


def test_bag_reads_back_with_every_topic(deployment):
    out, summary = deployment
    bag = os.path.join(out, 'bag')
    counts = bag_counts(bag)
    assert set(counts) == TOPICS
    assert counts == summary['bag']['messages']
    stamps = set()
    statuses = []
    commands: dict[int, list] = {}
    echoes: dict[int, list] = {}
    read = dict.fromkeys(TOPICS, 0)
    for topic, _, msg in read_bag(bag):
        read[topic] += 1
        if topic == '/formation/state':
            stamps.add((msg.header.stamp.sec, msg.header.stamp.nanosec))
        elif topic in ('/formation/tension_cmd', '/formation/held_command'):
            key = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            (commands if topic.endswith('tension_cmd') else echoes)[key] = list(msg.effort)
        elif topic == '/formation/run_status':
            statuses.append(RunStatus.from_labelled_values(
                [d.label for d in msg.layout.dim], list(msg.data)))
    assert read == counts
    # The run's end as the recorder stopped on it: the final state's exact stamp.
    assert statuses[-1].state == RunState.FINISHED
    assert statuses[-1].end_reason == EndReason.PLAN_END
    assert statuses[-1].steps == summary['steps']
    assert (statuses[-1].stamp_ns // 10**9, statuses[-1].stamp_ns % 10**9) == max(stamps)
    # One state per step and the initial one (resends of a held state share a stamp).
    assert len(stamps) == summary['steps'] + 1 == summary['states_recorded']
    assert counts['/formation/tension_cmd'] >= summary['steps']
    # The simulator's echo: one per step; in lockstep the command that answered the
    # state the step starts from (the control period is 1 s).
    assert counts['/formation/held_command'] == summary['steps']
    assert all(echoes[t] == commands[t - 10**9] for t in echoes)
    # The recorder matched a command to every state but the last: it lost none.
    assert summary['states_without_command'] == 0
    assert counts['/formation/commanded_lengths'] == counts['/formation/reference'] == 1
    # The world is the model: nothing on the truth topic (its channel is there, empty).
    assert counts['/formation/true_state'] == 0
    # The controller estimates the world as configured: the model's own masses.
    assert counts['/formation/world_estimate'] > 0
    np.testing.assert_allclose([summary['estimate'][f'mass_{k}_kg'] for k in (1, 2, 3)],
                               [100.0, 100.0, 100.0], atol=1e-3)
    assert counts['/clock'] >= 1 and counts['/diagnostics'] >= 1
    # The MCAP project's reader (what Foxglove uses) sees a ros2 profile with CDR messages.
    [mcap_file] = [f for f in os.listdir(bag) if f.endswith('.mcap')]
    with open(os.path.join(bag, mcap_file), 'rb') as f:
        reader = make_reader(f)
        assert reader.get_header().profile == 'ros2'
        mcap_summary = reader.get_summary()
    channels = mcap_summary.channels.values()
    assert {c.topic: mcap_summary.statistics.channel_message_counts[c.id]
            for c in channels} == counts
    assert {c.message_encoding for c in channels} == {'cdr'}
    assert mcap_summary.schemas[next(iter(channels)).schema_id].encoding == 'ros2msg'


def test_report_and_figures_are_written(deployment):
    out, _ = deployment
    for name in ('report.md', 'flight_histories.png', 'flight_shapes.png', 'plan.json'):
        assert os.path.getsize(os.path.join(out, name)) > 0, name
    with open(os.path.join(out, 'report.md'), encoding='utf-8') as f:
        report = f.read()
    assert 'm/s' in report and ' N |' in report and 'deviation' in report


def test_planning_from_the_measured_held_state(tmp_path):
    out = str(tmp_path)
    run = fly_deployment(out, '--start', 'measured')
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = read_json(os.path.join(out, 'summary.json'))
    assert summary['start_mode'] == 'measured'
    # The plan starts from the simulator's configured first state.
    with open(DEPLOY, encoding='utf-8') as f:
        configured = yaml.safe_load(f)['simulator']['ros__parameters']['initial']
    assert math.degrees(summary['plan']['start_state']['theta_1_rad']) == pytest.approx(
        configured['theta_1_deg'], abs=1e-6)
    assert_end_conditions(summary['boundary_error']['at_plan_end'])
    assert summary['max_deviation_from_plan']['max'] == pytest.approx(
        summary['plan']['validation']['max_state_error'], rel=0.02, abs=1e-5)


def test_sigint_leaves_a_readable_bag(tmp_path):
    out = str(tmp_path)
    proc, domain, log = start_deployment(out)
    try:
        wait_for_sim_time(domain, 1400.0, 120.0)  # a fifth of the run
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, run_output(log)
    summary = read_json(os.path.join(out, 'summary.json'))
    counts = bag_counts(os.path.join(out, 'bag'))
    assert counts['/formation/state'] > 1000
    read = dict.fromkeys(counts, 0)
    for topic, _, _ in read_bag(os.path.join(out, 'bag')):
        read[topic] += 1
    assert read == counts
    assert summary['bag']['messages'] == counts


def _network_namespaces() -> str:
    """Return why network namespaces cannot be made here ('' when they can)."""
    if os.geteuid() != 0:
        return 'network namespaces need root'
    name = f'tf_probe_{os.getpid()}'
    made = subprocess.run(['ip', 'netns', 'add', name], capture_output=True, text=True)
    if made.returncode != 0:
        return f'ip netns add failed: {made.stderr.strip()}'
    subprocess.run(['ip', 'netns', 'del', name], check=True)
    return ''


def test_two_hosts_fly_the_same_deployment_as_one(deployment, tmp_path):
    """Simulator and recorder on one host, planner and controller on the other, over UDP."""
    why_not = _network_namespaces()
    if why_not:
        pytest.skip(why_not)
    out = str(tmp_path)
    # The supervisor's own --timeout ends a stuck flight, so that the script removes its
    # namespaces and nothing outlives the test.
    cmd = [os.path.join(ROOT, 'scripts', 'two_hosts.sh'), DEPLOY, '--out', out,
           '--timeout', '370', f'simulator:settle_orbits:={SETTLE_ORBITS}']
    run = subprocess.run(cmd, env=isolated_env(), capture_output=True, text=True, timeout=400.0)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = read_json(os.path.join(out, 'summary.json'))
    # The supervisor on the sim host watched the run from start to end.
    record = read_json(os.path.join(out, 'run.json'))['run']
    assert (record['state'], record['end_reason'], record['steps']) == \
        ('finished', 'plan_end', summary['steps']), record
    _, one_host = deployment
    # Lockstep makes the run independent of transport and timing: the same numbers.
    for key in ('steps', 'final_state', 'max_length_error', 'max_deviation_from_plan',
                'boundary_error'):
        assert summary[key] == one_host[key], key
    # Every state crossed the link twice (to the controller and to the planner): a
    # JointState of five joints is over 200 bytes of CDR.
    link = read_json(os.path.join(out, 'link.json'))
    assert link['sim']['tx_bytes'] > 2 * summary['states_recorded'] * 200
    # What one end sent the other received: the counters are read one after the other, so
    # a packet of the kernel's own (neighbour discovery, a few dozen bytes) may fall
    # between the two reads.
    assert abs(link['sim']['tx_bytes'] - link['gnc']['rx_bytes']) <= 1500, link
