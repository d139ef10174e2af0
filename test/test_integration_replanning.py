"""Integration: replanning from the measured state, over DDS.

The deployment at 5 rev/orbit in one orbit is flown with the simulator's masses at 105,
100 and 95 kg while the planner and the controller assume 100 kg each, replanned every
285 s. It must meet the maneuver's end conditions. Two spin-ups under the same mismatch,
replanned twice, must be the same bit for bit (the flight waits at each replan time for
that replan). Two more spin-ups check the failures: replans that cannot finish (the plan
in force is kept and sent again, and nobody waits out a timeout), and a planner frozen at
a replan time (the controller stops waiting after replan_wait_s and flies on).
"""

from __future__ import annotations

import os
import subprocess

from process_helpers import (
    CONFIG_DIR, DiagnosticsWatch, isolated_env, Probe, ROOT, run_node_pid, stopped, udp_only,
)
import pytest
from std_msgs.msg import Float64MultiArray
from tether_formation.records.json_file import read_json
from tether_formation.ros.common import PLAN_INFO_TOPIC, PLAN_QOS

pytestmark = pytest.mark.integration
RUN = os.path.join(ROOT, 'scripts', 'run_maneuver.sh')
DEPLOY = os.path.join(CONFIG_DIR, 'deploy.yaml')
SPIN_UP = os.path.join(CONFIG_DIR, 'spin_up.yaml')
OTHER_MASSES = 'simulator:masses_kg:=[105.0, 100.0, 95.0]'
MISMATCH = ['planner:spin_rate:=5.0', 'planner:replan_period_s:=285.0',
            'planner:replan_min_horizon_s:=450.0', OTHER_MASSES, 'simulator:settle_orbits:=0.05']
# Spin-up (1362 s) replanned at 401 and 801 s: the next would leave less than 300 s.
SPIN_UP_REPLANS = ['planner:replan_period_s:=400.0', 'planner:replan_min_horizon_s:=300.0',
                   'simulator:settle_orbits:=0.02']


def _fly(config: str, out: str, *args: str) -> subprocess.CompletedProcess:
    run = subprocess.run([RUN, config, '--out', out, '--timeout', '500', *args],
                         env=isolated_env(), capture_output=True, text=True, timeout=560)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return run


def _reports(out: str, node: str) -> dict[str, str]:
    """Return the key/values of the last /diagnostics status of ``node`` in summary.json.

    These are the counts at the end of the run: the recorder waits for one report after
    the end from every node, so that a replan timeout in the last second of a flight is
    counted too.
    """
    return read_json(os.path.join(out, 'summary.json'))['node_reports'][node]


@pytest.fixture(scope='module')
def mismatched(tmp_path_factory):
    out = str(tmp_path_factory.mktemp('mismatched'))
    _fly(DEPLOY, out, *MISMATCH)
    return out


def test_mismatched_deployment_with_replanning_meets_its_end_conditions(mismatched):
    summary = read_json(os.path.join(mismatched, 'summary.json'))
    errors = summary['boundary_error']['at_plan_end']
    assert max(errors['spin_rate_1'], errors['spin_rate_2']) < 0.01 * 5.0, errors
    assert max(errors['length_1'], errors['length_2']) < 5e-3, errors
    assert errors['theta_rel_deg'] < 0.5, errors
    # Replans at 286, 571, ... 5131 s: 18, each flown (the first plan makes 19).
    replans = read_json(os.path.join(mismatched, 'plan.json'))['replans']
    assert [r['status'] for r in replans] == ['converged'] * 18
    assert [r['time_s'] for r in replans] == [1.0 + 285.0 * k for k in range(1, 19)]
    assert summary['plans_received'] == 19
    controller = _reports(mismatched, '/tension_controller')
    assert controller['replans_received'] == '18' and controller['replan_timeouts'] == '0'


def test_lockstep_with_replanning_is_deterministic(tmp_path):
    """Two spin-ups under the mass mismatch, each replanned twice from its measured state."""
    outs = [str(tmp_path / name) for name in ('first', 'second')]
    for out in outs:
        _fly(SPIN_UP, out, *SPIN_UP_REPLANS, OTHER_MASSES)
        replans = read_json(os.path.join(out, 'plan.json'))['replans']
        assert [r['status'] for r in replans] == ['converged'] * 2
    a, b = (read_json(os.path.join(out, 'summary.json')) for out in outs)
    assert a['final_state'] == b['final_state']
    assert a['boundary_error'] == b['boundary_error']
    assert a['max_deviation_from_plan'] == b['max_deviation_from_plan']


def test_replans_that_fail_keep_the_plan_in_force(tmp_path):
    out = str(tmp_path)
    _fly(SPIN_UP, out, *SPIN_UP_REPLANS, 'planner:replan_max_wall_time_s:=0.0001')
    replans = read_json(os.path.join(out, 'plan.json'))['replans']
    assert [r['status'] for r in replans] == ['time_limit', 'time_limit']
    controller = _reports(out, '/tension_controller')
    # The remainder answered each replan time: nobody waited out a timeout.
    assert controller['replans_received'] == '2' and controller['replan_timeouts'] == '0'
    planner = _reports(out, '/planner')
    assert planner['replans_failed'] == '2' and planner['replans'] == '0'
    summary = read_json(os.path.join(out, 'summary.json'))
    assert summary['plans_received'] == 3
    # The kept plan flies as it did before the failures (nominal world).
    assert summary['max_deviation_from_plan']['max'] < 1e-3
    assert summary['boundary_error']['max_at_plan_end'] < 1e-3


def test_a_replan_that_never_comes_is_waited_out(tmp_path):
    """The planner frozen after its first plan: the flight goes on after replan_wait_s."""
    out = str(tmp_path)
    env = udp_only(isolated_env())  # a freeze over shared memory can lose a link
    # The listeners join before the run starts: matched only once the plan is out, they
    # would hear of it when the flight, and the replan, may already be past.
    probe = Probe(int(env['ROS_DOMAIN_ID']))
    diag = DiagnosticsWatch(probe)
    infos = []
    probe.node.create_subscription(Float64MultiArray, PLAN_INFO_TOPIC, infos.append, PLAN_QOS)
    # One replan, at 1001 s: two thousand steps of 0.5 s after the plan to freeze the
    # planner in (a replan takes only some 0.05 s, so the steps are the margin).
    proc = subprocess.Popen(
        [RUN, SPIN_UP, '--out', out, '--timeout', '500', 'planner:replan_period_s:=1000.0',
         'planner:replan_min_horizon_s:=300.0', 'simulator:settle_orbits:=0.02',
         'tension_controller:replan_wait_s:=1.0', 'control_period_s:=0.5'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        probe.wait_for(lambda: bool(infos), 240.0, 'the first plan')
        with stopped(run_node_pid('planner', out)):
            probe.wait_for(lambda: diag.values('/tension_controller').get('replan_timeouts')
                           == '1', 120.0, 'the controller to stop waiting')
        output, _ = proc.communicate(timeout=400.0)
    finally:
        probe.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, output[-3000:]
    controller = _reports(out, '/tension_controller')
    assert int(controller['replan_timeouts']) >= 1
    assert 'has not arrived within replan_wait_s' in controller['last_error']
    # Flown on the plan in force, and on the late replan once it came: still on target.
    summary = read_json(os.path.join(out, 'summary.json'))
    assert summary['boundary_error']['max_at_plan_end'] < 5e-3
