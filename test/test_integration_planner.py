"""Integration: the planner node as a process.

Plans are latched for late subscribers, a failed or infeasible plan never replaces the last
good one, and a later feasible request succeeds.
"""

from __future__ import annotations

import os

from process_helpers import CONFIG_DIR, DiagnosticsWatch, next_domain, NodeProcess, Probe
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from std_srvs.srv import Trigger
from tether_formation.dynamics.scaling import orbit_rate
from tether_formation.dynamics.state import JOINT_NAMES, TETHER_NAMES
from tether_formation.ros.common import PLAN_QOS
from trajectory_msgs.msg import JointTrajectory

pytestmark = pytest.mark.integration
SPIN_UP = os.path.join(CONFIG_DIR, 'spin_up.yaml')


def _call(probe, client, request, timeout=20.0):
    assert client.wait_for_service(timeout_sec=timeout), 'service not available'
    future = client.call_async(request)
    probe.wait_for(future.done, timeout, 'the service response')
    return future.result()


def _late_subscriber(probe, topic):
    got = []
    probe.node.create_subscription(JointTrajectory, topic, got.append, PLAN_QOS)
    probe.wait_for(lambda: bool(got), 20.0, f'the latched {topic}')
    return got[-1]


def test_planner_publishes_latched_plans_and_keeps_the_last_good_one(tmp_path):
    domain = next_domain()
    probe = Probe(domain)
    planner = NodeProcess('planner', domain, str(tmp_path), [SPIN_UP])
    try:
        diag = DiagnosticsWatch(probe)
        probe.wait_for(lambda: diag.values('/planner').get('published') == '1', 120.0,
                       'the start-up plan')
        # A subscriber that appears after publication still gets the plan.
        lengths = _late_subscriber(probe, 'formation/commanded_lengths')
        reference = _late_subscriber(probe, 'formation/reference')
        assert list(lengths.joint_names) == list(TETHER_NAMES)
        assert list(reference.joint_names) == list(JOINT_NAMES)
        times = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec
                 for p in lengths.points]
        assert all(b > a for a, b in zip(times, times[1:]))
        tau_f = float(diag.values('/planner')['last_tau_f'])
        assert tau_f == pytest.approx(1.503, rel=5e-3)
        assert times[-1] == pytest.approx(tau_f / orbit_rate(500.0), rel=1e-8)
        assert lengths.points[0].positions[0] == pytest.approx(10000.0, rel=0.02)
        assert len(reference.points[0].effort) == 5

        # Make the next solve fail (one IPOPT iteration), then ask for a plan.
        set_client = probe.node.create_client(SetParameters, '/planner/set_parameters')
        request = SetParameters.Request(parameters=[Parameter(
            name='search.max_iter', value=ParameterValue(
                type=ParameterType.PARAMETER_INTEGER, integer_value=1))])
        assert _call(probe, set_client, request).results[0].successful
        bad = SetParameters.Request(parameters=[Parameter(
            name='n_intervals', value=ParameterValue(
                type=ParameterType.PARAMETER_INTEGER, integer_value=2))])
        refused = _call(probe, set_client, bad).results[0]
        assert not refused.successful and 'n_intervals' in refused.reason
        trigger = probe.node.create_client(Trigger, '/planner/plan')
        response = _call(probe, trigger, Trigger.Request())
        assert response.success, response.message
        probe.wait_for(lambda: diag.values('/planner').get('failed') == '1', 60.0,
                       'the failed plan to be reported')
        values = diag.values('/planner')
        assert values['published'] == '1'
        assert 'last good plan stays in force' in values['last_error']
        again = _late_subscriber(probe, 'formation/commanded_lengths')
        assert again.points[-1].time_from_start == lengths.points[-1].time_from_start

        # An infeasible request: no tether may pull harder than 0.02 m w^2 L, far below
        # what holding the formation together at 3 rev/orbit takes.
        restore = SetParameters.Request(parameters=[
            Parameter(name='search.max_iter', value=ParameterValue(
                type=ParameterType.PARAMETER_INTEGER, integer_value=3000)),
            Parameter(name='tension_bounds', value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[0.01, 0.02]))])
        assert all(r.successful for r in _call(probe, set_client, restore).results)
        assert _call(probe, trigger, Trigger.Request()).success
        probe.wait_for(lambda: diag.values('/planner').get('failed') == '2', 120.0,
                       'the infeasible plan to be reported')
        values = diag.values('/planner')
        assert values['published'] == '1'
        assert 'not published: infeasible' in values['last_error'], values['last_error']
        # A later, feasible request succeeds and replaces the plan.
        feasible = SetParameters.Request(parameters=[Parameter(
            name='tension_bounds', value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[0.01, 2.0]))])
        assert _call(probe, set_client, feasible).results[0].successful
        assert _call(probe, trigger, Trigger.Request()).success
        probe.wait_for(lambda: diag.values('/planner').get('published') == '2', 120.0,
                       'the later plan')
        assert float(diag.values('/planner')['last_tau_f']) == pytest.approx(tau_f, rel=1e-6)
        assert planner.alive()
    finally:
        code = planner.stop()
        probe.close()
    assert code == 0, planner.log()[-2000:]
