"""Integration: a planned deployment flown over DDS by scripts/run_maneuver.sh.

Four processes (planner, simulator, tension controller, recorder) fly the deployment at
2 rev/orbit in one orbit. The flight is checked against the maneuver's end conditions
and against an independent prediction: the planner's own validation flight, which flies
the same commanded lengths through the same law in one process, without DDS.

The fault tests fly the same deployment through a fault and compare with that
undisturbed flight: a lockstep run that recovers from a fault must be it, bit for bit.
Faults: the controller killed and respawned, lossy links on both sides of the controller
(lockstep and free-running), and a plan request that times out mid-flight.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess

from mcap.reader import make_reader
from process_helpers import (
    CONFIG_DIR, DiagnosticsWatch, isolated_env, last_reports, Probe, ROOT, run_node_pid,
    wait_for_sim_time,
)
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from std_srvs.srv import Trigger
from tether_formation.records.bag_file import bag_counts, read_bag
from tether_formation.records.json_file import read_json
from tether_formation.world.run_protocol import EndReason, RunState, RunStatus
import yaml

pytestmark = pytest.mark.integration
RUN = os.path.join(ROOT, 'scripts', 'run_maneuver.sh')
DEPLOY = os.path.join(CONFIG_DIR, 'deploy.yaml')
SETTLE_ORBITS = 0.05  # 284 s at 500 km
TOPICS = {'/formation/state', '/formation/tension_cmd', '/formation/commanded_lengths',
          '/formation/reference', '/formation/plan_info', '/formation/run_status',
          '/formation/satellites', '/clock', '/diagnostics', '/formation/true_state'}


def _fly(out: str, *args: str, timeout: float = 400.0) -> subprocess.CompletedProcess:
    cmd = [RUN, DEPLOY, '--out', out, '--timeout', str(int(timeout) - 30), *args,
           f'simulator:settle_orbits:={SETTLE_ORBITS}']
    return subprocess.run(cmd, env=isolated_env(), capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope='module')
def deployment(tmp_path_factory):
    out = str(tmp_path_factory.mktemp('deploy'))
    run = _fly(out)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return out, read_json(os.path.join(out, 'summary.json'))


def _assert_end_conditions(errors: dict[str, float]) -> None:
    # Deployment ends at L (lengths 1) spinning at 2 rev/orbit.
    assert errors['length_1'] < 0.01 and errors['length_2'] < 0.01, errors
    assert errors['spin_rate_1'] < 0.02 * 2.0 and errors['spin_rate_2'] < 0.02 * 2.0, errors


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
    _assert_end_conditions(summary['boundary_error']['at_plan_end'])
    # After the settle time of station keeping too, which holds the plan's final state.
    _assert_end_conditions(summary['boundary_error']['at_run_end'])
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
    run = _fly(out, 'planner:spin_rate:=8.0')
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
    read = dict.fromkeys(TOPICS, 0)
    for topic, _, msg in read_bag(bag):
        read[topic] += 1
        if topic == '/formation/state':
            stamps.add((msg.header.stamp.sec, msg.header.stamp.nanosec))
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
    # The recorder matched a command to every state but the last: it lost none.
    assert summary['states_without_command'] == 0
    assert counts['/formation/commanded_lengths'] == counts['/formation/reference'] == 1
    # The world is the model: nothing on the truth topic (its channel is there, empty).
    assert counts['/formation/true_state'] == 0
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
    run = _fly(out, '--start', 'measured')
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = read_json(os.path.join(out, 'summary.json'))
    assert summary['start_mode'] == 'measured'
    # The plan starts from the simulator's configured first state.
    with open(DEPLOY, encoding='utf-8') as f:
        configured = yaml.safe_load(f)['simulator']['ros__parameters']['initial']
    assert math.degrees(summary['plan']['start_state']['theta_1_rad']) == pytest.approx(
        configured['theta_1_deg'], abs=1e-6)
    _assert_end_conditions(summary['boundary_error']['at_plan_end'])
    assert summary['max_deviation_from_plan']['max'] == pytest.approx(
        summary['plan']['validation']['max_state_error'], rel=0.02, abs=1e-5)


def _start(out: str, *args: str) -> tuple[subprocess.Popen, int, str]:
    """Start a deployment; returns the run, its ROS domain and the file of its output."""
    env = isolated_env()
    log = os.path.join(out, 'run_maneuver.out')
    with open(log, 'w', encoding='utf-8') as f:
        proc = subprocess.Popen([RUN, DEPLOY, '--out', out, *args], env=env, stdout=f,
                                stderr=subprocess.STDOUT, text=True)
    return proc, int(env['ROS_DOMAIN_ID']), log


def _output(log: str) -> str:
    with open(log, encoding='utf-8') as f:
        return f.read()[-3000:]


def test_sigint_leaves_a_readable_bag(tmp_path):
    out = str(tmp_path)
    proc, domain, log = _start(out)
    try:
        wait_for_sim_time(domain, 1400.0, 120.0)  # a fifth of the run
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, _output(log)
    summary = read_json(os.path.join(out, 'summary.json'))
    counts = bag_counts(os.path.join(out, 'bag'))
    assert counts['/formation/state'] > 1000
    read = dict.fromkeys(counts, 0)
    for topic, _, _ in read_bag(os.path.join(out, 'bag')):
        read[topic] += 1
    assert read == counts
    assert summary['bag']['messages'] == counts


def test_controller_killed_and_restarted_mid_maneuver(deployment, tmp_path):
    """SIGKILL the controller at 30 %; ``--respawn`` starts a new one, which resumes."""
    out = str(tmp_path)
    proc, domain, log = _start(out, '--respawn', f'simulator:settle_orbits:={SETTLE_ORBITS}')
    try:
        wait_for_sim_time(domain, 1800.0, 120.0)  # 30 % of the run
        os.kill(run_node_pid('tension_controller', out), signal.SIGKILL)
        proc.wait(timeout=300.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, _output(log)
    summary = read_json(os.path.join(out, 'summary.json'))
    # The last controller is a new one: it got the latched plan (its one trajectory) and
    # answered only the states after the first one died, at least 1800 s into the run.
    controller = last_reports(os.path.join(out, 'bag'))['/tension_controller']
    assert controller['accepted_trajectories'] == '1', controller
    assert 0 < int(controller['commands']) < summary['steps'] - 1700, controller

    _assert_end_conditions(summary['boundary_error']['at_plan_end'])
    _assert_end_conditions(summary['boundary_error']['at_run_end'])
    # Lockstep held the state while no controller answered. The law's only memory is the
    # integral of the length errors, which the new controller starts again from zero: in
    # a world that is the model it holds ~1e-6, so the flight is the undisturbed one to
    # that order (with libration_feedback none it is the same bit for bit).
    _, undisturbed = deployment
    assert summary['plan']['cost'] == undisturbed['plan']['cost']
    assert summary['steps'] == undisturbed['steps']
    for key in ('spin_rates', 'lengths', 'length_rates'):
        assert summary['final_state'][key] == pytest.approx(
            undisturbed['final_state'][key], abs=1e-6), key
    assert summary['max_deviation_from_plan']['max'] == pytest.approx(
        undisturbed['max_deviation_from_plan']['max'], abs=1e-6)


FAULTS = ['state_relay:loss:=0.1', 'command_relay:loss:=0.1',
          'state_relay:duplicate:=0.05', 'command_relay:duplicate:=0.05',
          'state_relay:reorder:=0.05', 'command_relay:reorder:=0.05',
          'state_relay:seed:=11', 'command_relay:seed:=12']


def _counter(summary: dict, node: str, key: str) -> int:
    return int(float(summary['node_reports'][node][key]))


def test_lockstep_through_lossy_links_is_the_undisturbed_flight(deployment, tmp_path):
    """10 % loss, 5 % duplicates and 5 % reordering on both sides of the controller."""
    out = str(tmp_path)
    run = _fly(out, '--relay', 'simulator:lockstep_resend_s:=0.005', *FAULTS)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = read_json(os.path.join(out, 'summary.json'))
    for relay in ('/state_relay', '/command_relay'):
        assert _counter(summary, relay, 'dropped') > 0.05 * summary['steps'], relay
        assert _counter(summary, relay, 'duplicated') > 0, relay
        assert _counter(summary, relay, 'reordered') > 0, relay
    sim = summary['node_reports']['/simulator']
    # Lost messages were made good by resending the state; stale answers were refused.
    assert int(sim['state_resends']) > 0.1 * summary['steps']
    assert int(sim['stale_commands']) > 0
    # Lockstep applied exactly one fresh command per step: the flight is bit for bit the
    # undisturbed one.
    _, undisturbed = deployment
    assert summary['plan']['cost'] == undisturbed['plan']['cost']
    assert summary['final_state'] == undisturbed['final_state']
    assert summary['max_deviation_from_plan'] == undisturbed['max_deviation_from_plan']


def test_free_running_through_a_lossy_link_ends_and_reports_the_loss(tmp_path):
    """Free-running at 500x through 10 % loss each way: the run ends and says what happened.

    How such a flight goes is the machine's: a round trip through two relays that takes
    longer than the 2 ms between steps leaves the previous command held, and under load a
    run of them longer than command_timeout_s pauses the run or flies it on stale commands
    until a limit halts it. So only what holds at any load is checked here: the run ends,
    finished or halted, with the exit status and the report that end calls for, and the
    summary counts the loss. What held commands cost the flight is checked in simulated
    time, where the loss is the seed's alone (test_held_commands.py).
    """
    out = str(tmp_path)
    run = _fly(out, '--relay', 'simulator:mode:=free_running',
               'simulator:real_time_factor:=500.0', 'state_relay:loss:=0.1',
               'command_relay:loss:=0.1', 'state_relay:seed:=21', 'command_relay:seed:=22')
    output = run.stdout[-3000:] + run.stderr[-3000:]
    summary = read_json(os.path.join(out, 'summary.json'))
    # The supervisor's status is the simulator's: 0 for a run that ended as planned, 1 for
    # one a limit halted, which the summary and the terminal then name.
    assert (summary['run_state'], run.returncode) in {('finished', 0), ('halted', 1)}, output
    if summary['run_state'] == 'halted':
        assert summary['halt_reason'] and f"[run] halted: {summary['halt_reason']}" \
            in run.stdout, output
    assert 'Traceback' not in run.stdout + run.stderr
    assert os.path.getsize(os.path.join(out, 'report.md')) > 0
    # The loss is counted where it happened: by each relay, out of what it received, and
    # by the simulator as the steps flown on a held command.
    for relay in ('/state_relay', '/command_relay'):
        dropped = _counter(summary, relay, 'dropped')
        assert 0 < dropped < _counter(summary, relay, 'received'), relay
    assert int(summary['node_reports']['/simulator']['late_command_steps']) > 0


def _set_parameter(probe, client, name: str, value: float) -> None:
    request = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=value))])
    assert client.wait_for_service(timeout_sec=20.0)
    future = client.call_async(request)
    probe.wait_for(future.done, 20.0, f'setting {name}')
    assert future.result().results[0].successful, future.result().results[0].reason


def _trigger(probe, client) -> None:
    assert client.wait_for_service(timeout_sec=20.0)
    future = client.call_async(Trigger.Request())
    probe.wait_for(future.done, 20.0, 'the plan request')
    assert future.result().success, future.result().message


def test_planner_timing_out_mid_flight_leaves_the_plan_in_force(deployment, tmp_path):
    """A request that times out is reported and changes nothing; the next one succeeds."""
    out = str(tmp_path)
    env = isolated_env()
    domain = int(env['ROS_DOMAIN_ID'])
    # Station keeping long enough (10 orbits, about a minute of lockstep) for a full search
    # to publish the second plan while the flight goes on.
    proc = subprocess.Popen([RUN, DEPLOY, '--out', out, 'simulator:settle_orbits:=10.0'],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    probe = Probe(domain)
    try:
        diag = DiagnosticsWatch(probe)
        set_client = probe.node.create_client(SetParameters, '/planner/set_parameters')
        trigger = probe.node.create_client(Trigger, '/planner/plan')
        probe.wait_for(lambda: diag.values('/simulator').get('run_state') == 'running', 120.0,
                       'the flight to start')
        _set_parameter(probe, set_client, 'search.max_wall_time_s', 0.1)
        _trigger(probe, trigger)
        probe.wait_for(lambda: diag.values('/planner').get('failed') == '1', 120.0,
                       'the timed-out plan to be reported')
        planner = diag.values('/planner')
        assert planner['published'] == '1'
        assert 'time_limit' in planner['last_error'], planner['last_error']
        assert 'the last good plan stays in force' in planner['last_error']
        _set_parameter(probe, set_client, 'search.max_wall_time_s', 300.0)
        _trigger(probe, trigger)
        probe.wait_for(lambda: diag.values('/planner').get('published') == '2', 120.0,
                       'the second plan')
        # The new plan reached the controller while it was still flying.
        assert diag.values('/simulator').get('run_state') == 'running'
        output, _ = proc.communicate(timeout=300.0)
    finally:
        probe.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, output[-3000:]
    summary = read_json(os.path.join(out, 'summary.json'))
    assert summary['plans_received'] == 2
    # Both plans are the same optimum with the same absolute start: the flight over the
    # plan is the undisturbed one, bit for bit (only the station keeping is longer).
    _, undisturbed = deployment
    assert summary['plan']['cost'] == undisturbed['plan']['cost']
    assert summary['max_deviation_from_plan'] == undisturbed['max_deviation_from_plan']
    assert (summary['boundary_error']['at_plan_end']
            == undisturbed['boundary_error']['at_plan_end'])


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
    assert link['sim']['tx_bytes'] == link['gnc']['rx_bytes']
