"""``planner``: plans maneuvers with the core planner and publishes them.

Plans on start (``plan_on_start``) and on request (``~/plan``, std_srvs/Trigger), from
the configured start or from the latest formation/state (``start_from``). The solve runs
in a background thread, so the node keeps answering services and publishing progress on
/diagnostics. Only a converged and validated plan is published (formation/commanded_lengths
and formation/reference, transient_local); any other outcome is reported and the last
good plan stays in force.

With ``replan_period_s`` > 0 the planner replans the plan in force from the first
formation/state stamped at or after each replan time (the plan's stamp plus the period),
to the same end conditions over the time that remains, and publishes the result stamped
with that state's time. A replan that fails publishes the remainder of the plan in force
stamped the same way, so a controller waiting at the replan time always gets an answer.
The next replan time travels in formation/plan_info; no replan is scheduled that would
leave less than ``replan_min_horizon_s`` of the plan.

With ``replan_with_estimate`` each replan plans with the masses of the
formation/world_estimate (the controller's estimator) that the controller sends at the
state of the replan time, once estimates have begun to arrive: the plan's tensions are then
those the estimated world is to apply, as the controller's law flies in that world. A state
that comes before its estimate waits for it, ``replan_estimate_wait_s`` of wall time at
most (then the latest estimate is taken, and the wait reported), so that a lockstep flight
replans with the same masses however the two messages race. A malformed estimate is
reported and the last good one kept.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from typing import Callable

import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from .common import (
    Diagnostics, ESTIMATE_READER_QOS, ESTIMATE_TOPIC, read_state, seconds, stamp, STATE_TOPIC,
    StateMessageError, STREAM_QOS,
)
from .node_main import exit_process, ManagedNode, run
from .params import ParameterSet
from .plan_messages import PlanPublisher
from ..dynamics.scaling import Scaling
from ..dynamics.state import state_from_joint_arrays
from ..estimation.world_estimator import masses_from_labelled
from ..planning.plan_export import plan_contract, plan_in_si, plan_record
from ..planning.plan_files import plan_figures, PlanFiles, replan_entry
from ..planning.planner import PlanResult
from ..planning.replan_estimate import MassEstimate, ReplanEstimate
from ..planning.replanning import PlanInForce, Replanner, ReplanSchedule, Solvers, start_boundary
from ..planning.settings import problem_and_settings
from ..schemas.planner import PLANNER_NODE_SPECS


def read_estimate(msg: Float64MultiArray) -> MassEstimate:
    """Return the time, masses and replan time of a world estimate message.

    Raises
    ------
    ValueError
        If the labels do not match the values, the time or a mass is missing or not a
        finite value (a mass also not > 0), or the replan time is not finite and >= 0.
    """
    labels = [d.label for d in msg.layout.dim]
    values = list(msg.data)
    if len(labels) != len(values):
        raise ValueError(f'{len(labels)} labels for {len(values)} values')
    named = dict(zip(labels, values))
    if not math.isfinite(named.get('time_s', math.nan)):
        raise ValueError(f'world estimate without a finite time_s ({named.get("time_s")})')
    replan_s = named.get('replan_s', 0.0)  # absent: a periodic estimate
    if not math.isfinite(replan_s) or replan_s < 0.0:
        raise ValueError(f'world estimate with replan_s {replan_s} (a time >= 0 s)')
    return MassEstimate(float(named['time_s']), masses_from_labelled(labels, values),
                        float(replan_s))


def _problem_reason(values: dict) -> str | None:
    try:
        problem, _ = problem_and_settings(values)
    except (ValueError, KeyError) as exc:
        return f'invalid maneuver: {exc}'
    reasons = problem.problems()
    return 'invalid maneuver: ' + '; '.join(reasons) if reasons else None


class PlannerNode(ManagedNode):
    """Thin ROS layer around :class:`tether_formation.planning.planner.Planner`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('planner', **kwargs)
        # The cross-check refuses a maneuver that cannot be posed, at start-up and later.
        self.params = ParameterSet(
            self, PLANNER_NODE_SPECS, cross_check=_problem_reason,
            on_change=lambda changed: self.get_logger().info(f'parameters changed: {changed}'))
        self.scaling = Scaling.from_parameters(self.params.values())
        self.plan_pub = PlanPublisher(self)
        self.create_subscription(JointState, STATE_TOPIC, self._on_state, STREAM_QOS)
        self.create_subscription(Float64MultiArray, ESTIMATE_TOPIC, self._on_estimate,
                                 ESTIMATE_READER_QOS)
        self.create_service(Trigger, '~/plan', self._on_trigger)
        self.diagnostics = Diagnostics(self)
        self.params.report = self.diagnostics.error
        self.diagnostics.update_status('OK', 'idle')
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.params.value('diagnostics_period_s'), self._publish_diagnostics,
                          clock=steady)
        self.create_timer(0.05, self._expire_estimate_wait, clock=steady)
        self.measured: tuple[np.ndarray, object] | None = None
        self.last_good: PlanResult | None = None
        self.plans = {'requested': 0, 'published': 0, 'failed': 0, 'replans': 0,
                      'replans_failed': 0}
        # The good estimates, and a replan waiting for the one of its replan time.
        self.estimates: ReplanEstimate[tuple] = ReplanEstimate()
        self.estimate_counts = {'estimates': 0, 'estimates_rejected': 0}
        # The masses of the last replan and where they came from (estimate or configured).
        self.replan_masses: tuple[list[float], str] | None = None
        self.in_force: PlanInForce | None = None
        self.files = PlanFiles(self.diagnostics.error)
        self.solvers = Solvers()
        self._busy, self._progress, self._plan_on_first_state = False, '', False
        self._lock = threading.Lock()
        if self.params.value('plan_on_start'):
            if self.params.value('start_from') == 'measured':
                self._plan_on_first_state = True
                self._progress = 'waiting for the first formation/state'
            else:
                self.start_planning('start-up')

    def _on_state(self, msg: JointState) -> None:
        try:
            state = read_state(msg)
        except StateMessageError as exc:
            self.diagnostics.error(f'ignored state: {exc}', kind='state')
            return
        x = state_from_joint_arrays(state.position, state.velocity, self.scaling)
        self.measured = (x, msg.header.stamp)
        force = self.in_force
        if force is not None and force.due(seconds(msg.header.stamp)):
            self.start_replanning(force, x, msg.header.stamp)
        if self._plan_on_first_state:
            self._plan_on_first_state = False
            self.start_planning('start-up, from the first measured state')

    @property
    def estimate(self) -> MassEstimate | None:
        """Return the latest good world estimate, None until one has arrived."""
        return self.estimates.latest

    def _on_estimate(self, msg: Float64MultiArray) -> None:
        try:
            estimate = read_estimate(msg)
        except ValueError as exc:
            self.estimate_counts['estimates_rejected'] += 1
            kept = ('the replans keep the estimate of '
                    f'{self.estimate.time_s:.3f} s' if self.estimate is not None
                    else 'the replans keep the configured masses')
            self.diagnostics.error(f'ignored world estimate: {exc}; {kept}', kind='estimate')
            return
        # The motion does not tell the total mass: the estimator takes it as configured,
        # and so does the planner (the same total unless the nodes' masses differ).
        masses = estimate.masses_kg / estimate.masses_kg.sum() * self.scaling.total_mass
        with self._lock:
            waited = self.estimates.take(dataclasses.replace(estimate, masses_kg=masses))
            self.estimate_counts['estimates'] += 1
            if waited is not None:
                self._start_replan(waited.replan, self.estimates.for_replan)

    def _expire_estimate_wait(self) -> None:
        """Replan with the latest estimate once a replan has waited out its own."""
        with self._lock:
            wait_s = self.params.value('replan_estimate_wait_s')
            waited = self.estimates.expire(time.monotonic(), wait_s)
            if waited is None:
                return
            latest = self.estimates.latest
            self.diagnostics.error(
                f'the world estimate for the replan at {waited.due_s:.3f} s has not arrived '
                f'within replan_estimate_wait_s {wait_s} s; replanning with the estimate of '
                f'{latest.time_s:.3f} s')
            self._start_replan(waited.replan, latest)

    def _on_trigger(self, _request, response):
        response.success, response.message = self.start_planning('request')
        return response

    def start_planning(self, why: str) -> tuple[bool, str]:
        """Start a plan in the background; (started, message)."""
        with self._lock:
            if self._busy:
                return False, 'a plan is already being computed'
            values = self.params.values()
            try:
                problem, settings = problem_and_settings(values)
            except (ValueError, KeyError) as exc:
                self.diagnostics.error(f'cannot plan: {exc}')
                return False, str(exc)
            stamp_msg = stamp(values['start_time_s'])
            if values['start_from'] == 'measured':
                if self.measured is None:
                    reason = 'start_from is measured but no formation/state has arrived'
                    self.diagnostics.error(f'cannot plan: {reason}')
                    return False, reason
                x, stamp_msg = self.measured
                problem = dataclasses.replace(problem, start=start_boundary(x))
            self.plans['requested'] += 1
            self._in_background(lambda: self._plan(problem, settings, stamp_msg, why, values),
                                'planning')
            return True, f'planning {problem.name} ({why})'

    def start_replanning(self, force: PlanInForce, x: np.ndarray, stamp_msg) -> None:
        """Replan ``force`` from the state ``x`` stamped ``stamp_msg``, in the background."""
        with self._lock:
            if self._busy:
                return  # due again at the next state (a waiting controller resends it)
            due, force.next_replan = force.next_replan, None  # once per replan time
            values = self.params.values()
            replan = (force, x, stamp_msg, values)
            if not values['replan_with_estimate']:
                self._start_replan(replan, None)
                return
            # The estimate sent at the state of the replan time, if need be waited for.
            estimate = self.estimates.offer(due, replan, time.monotonic())
            if estimate is not None or self.estimates.waiting is None:
                self._start_replan(replan, estimate)
                return
            self._busy = True
            self._progress = f'waiting for the world estimate of the replan at {due:.3f} s'

    def _start_replan(self, replan: tuple, estimate: MassEstimate | None) -> None:
        """Start ``replan`` (force, state, stamp, values) with ``estimate``; lock held."""
        force, x, stamp_msg, values = replan
        self._in_background(lambda: self._replan(force, x, stamp_msg, values, estimate),
                            'replanning')

    def _in_background(self, work: Callable[[], None], what: str) -> None:
        """Run ``work`` in a thread; the caller holds the lock and found the node idle."""
        self._busy = True

        def background() -> None:
            try:
                work()
            except Exception as exc:  # a planner bug must not take the node down
                self.diagnostics.error(f'{what} crashed: {exc!r}')
            finally:
                self._busy = False
        threading.Thread(target=background, daemon=True).start()

    def _plan(self, problem, settings, stamp_msg, why: str, values: dict) -> None:
        t0 = time.monotonic()

        def progress(message: str) -> None:
            self._progress = f'{time.monotonic() - t0:.1f} s: {message}'
            self.get_logger().info(f'[{problem.name}] {message}')

        progress(f'planning ({why})')
        try:
            result = self.solvers.planner(settings).plan(problem, progress)
        except Exception as exc:  # a planner bug must not take the node down
            self._failed(values, problem.name, 'crashed', repr(exc),
                         f'planning crashed: {exc!r}')
            return
        if not result.ok:
            self._failed(values, problem.name, result.status, result.message,
                         f'plan {problem.name} not published: {result.status}: '
                         f'{result.message}; the last good plan stays in force')
            return
        s, tau_f = self.scaling, result.solution.tau_f
        schedule = ReplanSchedule(values['replan_period_s'], values['replan_min_horizon_s'])
        force = PlanInForce(schedule, s.to_tau, s.to_seconds)
        force.put(result, seconds(stamp_msg))
        self._publish(result, stamp_msg, values, force)
        self.last_good = result
        self.files.plan(values['plan_file'], plan_record(result, values))
        progress(f'published: tau_f {tau_f:.6g} ({s.to_seconds(tau_f):.1f} s), cost '
                 f'{result.solution.cost:.6g}, validation error '
                 f'{result.validation.max_state_error:.3e}')
        if values['replan_period_s'] > 0.0:
            replanner = self._replanner_for(values)
            replanner.prepare(problem)
            if values['replan_with_estimate']:
                replanner.prepare(problem, masses_input=True)
        # Counters last: whoever sees them change may start the next plan at once.
        self._busy = False
        self.plans['published'] += 1

    def _failed(self, values: dict, name: str, status: str, message: str, line: str) -> None:
        self.diagnostics.error(line)
        self.files.failure(values['failure_file'], name, status, message,
                           self.last_good is not None)
        self._busy = False
        self.plans['failed'] += 1

    def _publish(self, result: PlanResult, stamp_msg, values: dict,
                 force: PlanInForce) -> None:
        """Send a plan (its samples) stamped ``stamp_msg`` with ``force``'s next replan."""
        self.in_force = force
        self.plan_pub.publish(plan_in_si(result, self.scaling), stamp_msg, plan_contract(
            result, values, seconds(stamp_msg), force.next_replan or 0.0))

    def _replanner_for(self, values: dict) -> Replanner:
        _, settings = problem_and_settings(values)
        return self.solvers.replanner(dataclasses.replace(
            settings, max_wall_time_s=values['replan_max_wall_time_s']))

    def _replan(self, force: PlanInForce, x: np.ndarray, stamp_msg, values: dict,
                estimate: MassEstimate | None = None) -> None:
        """Replan ``force`` from the state ``x`` stamped ``stamp_msg`` and send the outcome.

        ``estimate``: plan with its masses instead of the configured ones.
        """
        t = seconds(stamp_msg)
        name = force.result.problem.name
        log = self.get_logger()
        if estimate is None:
            shown = list(self.scaling.masses_kg)
            # Back to the configured masses after a replan that took an estimate.
            same = list(force.result.problem.masses) == shown
            masses, source = (None if same else shown), 'configured'
            log.info(f'[{name}] replanning at {t:.3f} s with the configured masses '
                     f'{_kg(shown)} kg')
        else:
            masses, source = estimate.masses_kg, 'estimate'
            shown = masses.tolist()
            log.info(f'[{name}] replanning at {t:.3f} s with the estimated masses '
                     f'{_kg(shown)} kg (world estimate of {estimate.time_s:.3f} s)')
        self.replan_masses = (shown, source)
        outcome = force.replan(self._replanner_for(values), x, t,
                               lambda message: log.info(f'[{name}] {message}'), masses)
        # A failure sends the plan in force again from now, so the controller stops waiting.
        self._publish(outcome.flown, stamp_msg, values, force)
        result = outcome.attempt
        if result.ok:
            self.last_good = result
            self.plans['replans'] += 1
        else:
            self.plans['replans_failed'] += 1
            self.diagnostics.error(
                f'replan at {t:.3f} s failed: {result.status}: {result.message}; the plan '
                'in force stays (its remainder was sent again)')
        self.files.replan(values['plan_file'], replan_entry(t, result))

    def _publish_diagnostics(self) -> None:
        self.diagnostics.update_status('OK', 'planning' if self._busy else 'idle')
        force = self.in_force
        values = {'progress': self._progress, **self.plans, **self.estimate_counts,
                  **self.estimates.counts,
                  'next_replan_s': (force.next_replan if force else None) or 0.0}
        if self.estimate is not None:
            values['estimate_masses_kg'] = self.estimate.masses_kg.tolist()
            values['estimate_time_s'] = self.estimate.time_s
        if self.replan_masses is not None:
            values['replan_masses_kg'], values['replan_masses_from'] = self.replan_masses
        if self.last_good is not None:
            values.update(plan_figures(self.last_good))
        self.diagnostics.values.update(values)
        self.diagnostics.publish()

    def on_shutdown(self) -> None:
        """Stop the solver processes."""
        self.solvers.close()


def _kg(masses: list[float]) -> str:
    return ', '.join(f'{m:.6g}' for m in masses)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run tether_formation planner``."""
    exit_process(run(PlannerNode, args))


if __name__ == '__main__':
    main()
