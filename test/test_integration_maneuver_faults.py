"""Integration: the deployment flown through faults, against the undisturbed flight.

Each test flies the deployment of deployment_flight.py through a fault and compares with
the undisturbed flight (the ``deployment`` fixture): a lockstep run that recovers from a
fault must be it, bit for bit. Faults: the controller killed and respawned, lossy links
on both sides of the controller (lockstep and free-running), and a plan request that
times out mid-flight.
"""

from __future__ import annotations

import os
import signal
import subprocess

from deployment_flight import (
    assert_end_conditions, DEPLOY, fly_deployment, RUN, run_output, SETTLE_ORBITS,
    start_deployment,
)
from process_helpers import (
    ClockWatch, DiagnosticsWatch, isolated_env, last_reports, Probe, run_node_pid,
    stopped, udp_only, wait_for_sim_time,
)
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from std_srvs.srv import Trigger
from tether_formation.records.bag_file import read_bag
from tether_formation.records.json_file import read_json

pytestmark = pytest.mark.integration


def test_controller_killed_and_restarted_mid_maneuver(deployment, tmp_path):
    """SIGKILL the controller at 30 %; ``--respawn`` starts a new one, which resumes."""
    out = str(tmp_path)
    proc, domain, log = start_deployment(out, '--respawn',
                                         f'simulator:settle_orbits:={SETTLE_ORBITS}')
    try:
        wait_for_sim_time(domain, 1800.0, 120.0)  # 30 % of the run
        os.kill(run_node_pid('tension_controller', out), signal.SIGKILL)
        proc.wait(timeout=300.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, run_output(log)
    summary = read_json(os.path.join(out, 'summary.json'))
    # The last controller is a new one: it got the latched plan (its one trajectory) and
    # answered only the states after the first one died, at least 1800 s into the run.
    controller = last_reports(os.path.join(out, 'bag'))['/tension_controller']
    assert controller['accepted_trajectories'] == '1', controller
    assert 0 < int(controller['commands']) < summary['steps'] - 1700, controller

    assert_end_conditions(summary['boundary_error']['at_plan_end'])
    assert_end_conditions(summary['boundary_error']['at_run_end'])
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
    run = fly_deployment(out, '--relay', 'simulator:lockstep_resend_s:=0.005', *FAULTS)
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
    run = fly_deployment(out, '--relay', 'simulator:mode:=free_running',
                         'simulator:real_time_factor:=500.0', 'state_relay:loss:=0.1',
                         'command_relay:loss:=0.1', 'state_relay:seed:=21',
                         'command_relay:seed:=22')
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
    """A request that times out is reported and changes nothing; the next one succeeds.

    Both requests are made during the station keeping after the maneuver, with the
    simulator stopped: a lockstep flight waits for it, so the second plan arrives while the
    formation still flies however long its search takes on this machine.
    """
    out = str(tmp_path)
    env = udp_only(isolated_env())  # a freeze over shared memory can lose a link
    _, undisturbed = deployment
    # The listeners join before the run starts: matched only once it flies, they could
    # miss the window below.
    probe = Probe(int(env['ROS_DOMAIN_ID']))
    clock = ClockWatch(probe)
    diag = DiagnosticsWatch(probe)
    set_client = probe.node.create_client(SetParameters, '/planner/set_parameters')
    trigger = probe.node.create_client(Trigger, '/planner/plan')
    # Half an orbit of station keeping (seconds of lockstep) to stop the simulator in.
    proc = subprocess.Popen([RUN, DEPLOY, '--out', out, 'simulator:settle_orbits:=0.5'],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        # Past where the undisturbed flight ended: the plan has been flown.
        probe.wait_for(lambda: clock.seconds > undisturbed['steps'], 120.0,
                       'the station keeping after the maneuver')
        with stopped(run_node_pid('simulator', out)):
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
        output, _ = proc.communicate(timeout=300.0)
    finally:
        probe.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, output[-3000:]
    summary = read_json(os.path.join(out, 'summary.json'))
    assert summary['plans_received'] == 2
    # The second plan, of the same absolute start, was out while the formation still
    # flew: the recorder had it before the run's last state.
    plans, last_state = [], 0
    for topic, received, msg in read_bag(os.path.join(out, 'bag'), [
            '/formation/commanded_lengths', '/formation/state']):
        if topic == '/formation/state':
            last_state = received
        else:
            plans.append((received, (msg.header.stamp.sec, msg.header.stamp.nanosec)))
    assert len(plans) == 2 and plans[0][1] == plans[1][1], plans
    assert plans[1][0] < last_state
    # Both plans are the same optimum: the flight over the plan is the undisturbed one,
    # bit for bit (only the station keeping is longer).
    assert summary['plan']['cost'] == undisturbed['plan']['cost']
    assert summary['max_deviation_from_plan'] == undisturbed['max_deviation_from_plan']
    assert (summary['boundary_error']['at_plan_end']
            == undisturbed['boundary_error']['at_plan_end'])
