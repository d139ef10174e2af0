"""The planner node and formation/world_estimate, in-process.

A good estimate becomes the masses of the next replan, which says so in its log line and
on /diagnostics; a malformed one (a mass that is NaN, a missing label, labels that do
not match the values) is refused with its reason, and the last good one stays.
"""

from __future__ import annotations

import os
from typing import Callable

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from plan_cache import cached_plan
from process_helpers import CONFIG_DIR, in_process_ros, params_args, write_params
import pytest
from rcl_interfaces.msg import Log
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from spinning import Spinning
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from tether_formation.planning.maneuvers import build_problem
from tether_formation.planning.replanning import PlanInForce, ReplanSchedule
from tether_formation.planning.settings import SearchSettings
from tether_formation.ros.common import ESTIMATE_TOPIC, PLAN_QOS, stamp
from tether_formation.ros.planner_node import PlannerNode

DEPLOY = os.path.join(CONFIG_DIR, 'deploy.yaml')
# The plan in force: the deployment of test_replan_estimate (shared).
SETTINGS = SearchSettings(starts=3, mirror=False)
PROBLEM = build_problem({'maneuver': 'deploy', 'n_intervals': 40, 'closed': True})
GOOD = {'time_s': 10.0, 'mass_1_kg': 104.0, 'mass_2_kg': 101.0, 'mass_3_kg': 95.0,
        'tension_scale_1': 0.0, 'updates': 100.0}
pytestmark = pytest.mark.ros


@pytest.fixture(scope='module', autouse=True)
def ros():
    with in_process_ros(5):
        yield


def _message(values: dict[str, float], labels: list[str] | None = None) -> Float64MultiArray:
    msg = Float64MultiArray(data=[float(v) for v in values.values()])
    msg.layout.dim = [MultiArrayDimension(label=k, size=1, stride=1)
                      for k in (labels or list(values))]
    return msg


class EstimatePeer(Spinning):
    """Sends world estimates to a planner and keeps its reports and log lines."""

    def __init__(self, planner: PlannerNode) -> None:
        self.planner = planner
        self.node = rclpy.create_node('estimate_peer')
        self.estimates = self.node.create_publisher(Float64MultiArray, ESTIMATE_TOPIC,
                                                    PLAN_QOS)
        self.reports: list[dict[str, str]] = []
        self.lines: list[str] = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_report, 100)
        self.node.create_subscription(Log, '/rosout', self._on_log, 1000)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(planner)
        self.executor.add_node(self.node)

    def _on_report(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith('planner'):
                self.reports.append({kv.key: kv.value for kv in status.values})

    def _on_log(self, msg: Log) -> None:
        if msg.name.endswith('planner'):
            self.lines.append(msg.msg)

    def send(self, msg: Float64MultiArray) -> None:
        """Publish an estimate and wait until the planner has taken or refused it."""
        counts = self.planner.estimate_counts
        before = sum(counts.values())
        self.estimates.publish(msg)
        self.spin_until(lambda: sum(counts.values()) > before, 'the estimate')

    def report(self, ready: Callable[[dict[str, str]], bool] = lambda _: True
               ) -> dict[str, str]:
        """Return the first /diagnostics report from now on for which ``ready`` is true.

        A report sent before what the test waits for may arrive after it: ``ready``
        tells the one that follows it (a count it shows, say).
        """
        count = len(self.reports)

        def arrived() -> bool:
            return any(ready(r) for r in self.reports[count:])
        self.spin_until(arrived, 'a report')
        return next(r for r in self.reports[count:] if ready(r))

    def destroy(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def peer(tmp_path):
    quiet = write_params(str(tmp_path / 'quiet.yaml'), {
        'planner': {'plan_on_start': False, 'diagnostics_period_s': 0.05}})
    planner = PlannerNode(cli_args=params_args(DEPLOY, quiet))
    peer = EstimatePeer(planner)
    yield peer
    peer.destroy()
    planner.on_shutdown()
    planner.destroy_node()


def _masses(peer: EstimatePeer) -> list[float]:
    return peer.planner.estimate.masses_kg.tolist()


def test_a_bad_estimate_leaves_the_masses_and_says_why(peer):
    planner = peer.planner
    peer.send(_message(GOOD))
    np.testing.assert_allclose(_masses(peer), [104.0, 101.0, 95.0], rtol=1e-15)
    nan_mass = dict(GOOD, time_s=20.0, mass_2_kg=float('nan'))
    missing = {k: v for k, v in GOOD.items() if k != 'mass_3_kg'}
    cases = [
        (_message(nan_mass), 'world estimate masses must be finite and > 0'),
        (_message(missing), 'world estimate without mass_3_kg'),
        (_message(GOOD, list(GOOD)[:-1]), '5 labels for 6 values'),
        (_message(dict(GOOD, time_s=float('nan'))), 'world estimate without a finite time_s'),
    ]
    for count, (msg, reason) in enumerate(cases, start=1):
        peer.send(msg)
        assert planner.estimate_counts == {'estimates': 1, 'estimates_rejected': count}
        np.testing.assert_allclose(_masses(peer), [104.0, 101.0, 95.0], rtol=1e-15)
        assert planner.estimate.time_s == 10.0
        values = peer.report(lambda v: v.get('estimates_rejected') == str(count))
        error = values['last_error']
        assert error.startswith(f'ignored world estimate: {reason}'), error
        assert error.endswith('; the replans keep the estimate of 10.000 s'), error
        assert values['estimates_rejected'] == str(count)
        assert values['estimate_masses_kg'] == '[104, 101, 95]'
    # The first refusal of its kind is logged at once (the others within the second).
    assert any(line.startswith('ignored world estimate: world estimate masses must be')
               for line in peer.lines), peer.lines


def _replan(peer: EstimatePeer, force: PlanInForce, plan, k: int) -> None:
    """Start the replan of the plan in force from its own sample ``k`` and wait for it."""
    planner = peer.planner
    done = planner.plans['replans'] + planner.plans['replans_failed']
    x = plan.sampled.states[:, k].copy()
    x[4] += 0.01  # off the plan: a replan with something to do
    planner.start_replanning(force, x, stamp(planner.scaling.to_seconds(plan.sampled.times[k])))
    peer.spin_until(lambda: planner.plans['replans'] + planner.plans['replans_failed'] > done,
                    'the replan', timeout_s=120.0)


def test_a_replan_plans_with_the_latest_estimate_and_says_so(peer):
    plan = cached_plan(PROBLEM, SETTINGS)
    assert plan.ok, plan.message
    planner, scaling = peer.planner, peer.planner.scaling
    force = PlanInForce(ReplanSchedule(), scaling.to_tau, scaling.to_seconds)
    force.put(plan, 0.0)
    peer.send(_message(GOOD))
    _replan(peer, force, plan, 1000)
    assert planner.plans['replans'] == 1, planner.diagnostics.last_error
    np.testing.assert_allclose(force.result.problem.masses, [104.0, 101.0, 95.0], rtol=1e-15)
    values = peer.report(lambda v: v.get('replans') == '1')
    assert values['replan_masses_kg'] == '[104, 101, 95]'
    assert values['replan_masses_from'] == 'estimate'
    peer.spin_until(lambda: any('with the estimated masses 104, 101, 95 kg (world estimate '
                                'of 10.000 s)' in line for line in peer.lines), 'the log line')
    # Switched off: the configured masses, whatever the estimate.
    planner.set_parameters([Parameter('replan_with_estimate', value=False)])
    _replan(peer, force, plan, 2000)
    assert planner.plans['replans'] == 2, planner.diagnostics.last_error
    assert force.result.problem.masses == (100.0, 100.0, 100.0)
    values = peer.report(lambda v: v.get('replans') == '2')
    assert values['replan_masses_kg'] == '[100, 100, 100]'
    assert values['replan_masses_from'] == 'configured'


def _scheduled(planner: PlannerNode, plan) -> PlanInForce:
    """Return the plan in force from 0 s with a replan due at 100 s."""
    scaling = planner.scaling
    force = PlanInForce(ReplanSchedule(100.0, 10.0), scaling.to_tau, scaling.to_seconds)
    force.put(plan, 0.0)
    assert force.next_replan == 100.0
    return force


def _replan_at_100_s(planner: PlannerNode, force: PlanInForce, plan) -> int:
    """Offer the state of the replan time (the plan's own, 100 s in); the replans done."""
    k = int(np.searchsorted(plan.sampled.times, planner.scaling.to_tau(100.0)))
    x = plan.sampled.states[:, k].copy()
    x[4] += 0.01
    done = planner.plans['replans'] + planner.plans['replans_failed']
    planner.start_replanning(force, x, stamp(100.0))
    return done


def test_a_replan_waits_for_the_estimate_of_its_replan_time(peer):
    """The state of the replan time comes before the estimate the controller sent at it."""
    plan = cached_plan(PROBLEM, SETTINGS)
    planner = peer.planner
    force = _scheduled(planner, plan)
    peer.send(_message(GOOD))
    done = _replan_at_100_s(planner, force, plan)
    # A periodic estimate does not start it; the one marked with 100 s does, with its masses.
    peer.send(_message(dict(GOOD, time_s=95.0, mass_1_kg=103.0, mass_2_kg=102.0)))
    peer.spin_for(0.3)
    assert planner.plans['replans'] + planner.plans['replans_failed'] == done
    assert planner.estimates.waiting is not None
    peer.send(_message(dict(GOOD, time_s=99.5, mass_1_kg=105.0, mass_2_kg=100.0,
                            replan_s=100.0)))
    peer.spin_until(lambda: planner.plans['replans'] + planner.plans['replans_failed'] > done,
                    'the replan', timeout_s=120.0)
    assert planner.plans['replans'] == 1, planner.diagnostics.last_error
    np.testing.assert_allclose(force.result.problem.masses, [105.0, 100.0, 95.0], rtol=1e-15)
    values = peer.report(lambda v: v.get('replans') == '1')
    assert values['estimate_waits'] == '1' and values['estimate_wait_timeouts'] == '0'


def test_a_replan_whose_estimate_came_first_takes_it(peer):
    plan = cached_plan(PROBLEM, SETTINGS)
    planner = peer.planner
    force = _scheduled(planner, plan)
    peer.send(_message(dict(GOOD, time_s=99.5, mass_1_kg=105.0, mass_2_kg=100.0,
                            replan_s=100.0)))
    peer.send(_message(dict(GOOD, time_s=100.0)))  # periodic, later: not this replan's
    done = _replan_at_100_s(planner, force, plan)
    peer.spin_until(lambda: planner.plans['replans'] + planner.plans['replans_failed'] > done,
                    'the replan', timeout_s=120.0)
    np.testing.assert_allclose(force.result.problem.masses, [105.0, 100.0, 95.0], rtol=1e-15)
    assert planner.estimates.counts['estimate_waits'] == 0


def test_a_missing_estimate_is_waited_out_and_said(peer):
    plan = cached_plan(PROBLEM, SETTINGS)
    planner = peer.planner
    planner.set_parameters([Parameter('replan_estimate_wait_s', value=0.2)])
    force = _scheduled(planner, plan)
    peer.send(_message(GOOD))
    done = _replan_at_100_s(planner, force, plan)
    peer.spin_until(lambda: planner.plans['replans'] + planner.plans['replans_failed'] > done,
                    'the replan', timeout_s=120.0)
    np.testing.assert_allclose(force.result.problem.masses, [104.0, 101.0, 95.0], rtol=1e-15)
    values = peer.report(lambda v: v.get('replans') == '1')
    assert values['estimate_wait_timeouts'] == '1'
    assert values['last_error'] == (
        'the world estimate for the replan at 100.000 s has not arrived within '
        'replan_estimate_wait_s 0.2 s; replanning with the estimate of 10.000 s')


def test_an_estimate_with_a_bad_replan_time_is_refused(peer):
    peer.send(_message(dict(GOOD, replan_s=-1.0)))
    assert peer.planner.estimate_counts == {'estimates': 0, 'estimates_rejected': 1}
    assert peer.report(lambda v: v.get('estimates_rejected') == '1')['last_error'].startswith(
        'ignored world estimate: world estimate with replan_s -1.0 (a time >= 0 s)')
