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
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
import threading
import time

import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .common import (
    Diagnostics, duration, LENGTHS_TOPIC, measured_state, PLAN_INFO_TOPIC, PLAN_QOS,
    REFERENCE_TOPIC, seconds, stamp, STATE_TOPIC, StateMessageError, STREAM_QOS,
)
from .node_main import exit_process, ManagedNode, run
from .params import ParameterSet
from ..control.plan_contract import PlanContract
from ..dynamics.scaling import Scaling
from ..dynamics.state import boundary_from_state, JOINT_NAMES, TETHER_NAMES
from ..planning.plan_export import plan_contract, plan_in_si, plan_record, PlanSI
from ..planning.planner import Planner, PlanResult
from ..planning.problem import Boundary
from ..planning.replanning import remainder, Replanner, ReplanSchedule
from ..planning.settings import problem_and_settings
from ..records.json_file import write_json
from ..schemas.planner import PLANNER_NODE_SPECS


@dataclass
class PlanInForce:
    """The published plan the next replan starts from.

    Attributes
    ----------
    result : PlanResult
        Its solution (a failed replan keeps the previous one, with its start).
    start_s : float
        Simulated time of the solution's start, s.
    next_replan_s : float or None
        When it is replanned (None: never).
    """

    result: PlanResult
    start_s: float
    next_replan_s: float | None


def trajectory_messages(plan: PlanSI, start_stamp) -> tuple[JointTrajectory, JointTrajectory]:
    """formation/commanded_lengths and formation/reference messages of a plan."""
    lengths = JointTrajectory(joint_names=list(TETHER_NAMES))
    reference = JointTrajectory(joint_names=list(JOINT_NAMES))
    lengths.header.stamp = reference.header.stamp = start_stamp
    for k, t in enumerate(plan.times_s):
        tfs = duration(float(t))
        lengths.points.append(JointTrajectoryPoint(
            positions=plan.commanded_lengths_m[k].tolist(),
            velocities=plan.commanded_rates_m_s[k].tolist(), time_from_start=tfs))
        reference.points.append(JointTrajectoryPoint(
            positions=[*plan.angles_rad[k], *plan.lengths_m[k]],
            velocities=[*plan.angle_rates_rad_s[k], *plan.length_rates_m_s[k]],
            effort=[0.0, 0.0, *plan.tensions_n[k]], time_from_start=tfs))
    return lengths, reference


def plan_info_message(contract: PlanContract) -> Float64MultiArray:
    """formation/plan_info: one labelled double per figure of the contract."""
    labels, values = contract.labelled_values()
    msg = Float64MultiArray(data=values)
    msg.layout.dim = [MultiArrayDimension(label=label, size=1, stride=1) for label in labels]
    return msg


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
        self.params = ParameterSet(self, PLANNER_NODE_SPECS, on_change=self._on_params,
                                   cross_check=_problem_reason)
        self.scaling = Scaling.from_parameters(self.params.values())
        self.lengths_pub = self.create_publisher(JointTrajectory, LENGTHS_TOPIC, PLAN_QOS)
        self.reference_pub = self.create_publisher(JointTrajectory, REFERENCE_TOPIC, PLAN_QOS)
        self.info_pub = self.create_publisher(Float64MultiArray, PLAN_INFO_TOPIC, PLAN_QOS)
        self.create_subscription(JointState, STATE_TOPIC, self._on_state, STREAM_QOS)
        self.create_service(Trigger, '~/plan', self._on_trigger)
        self.diagnostics = Diagnostics(self)
        self.params.report = self.diagnostics.error
        self.diagnostics.update_status('OK', 'idle')
        self.create_timer(self.params.value('diagnostics_period_s'), self._publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.measured: tuple[np.ndarray, object] | None = None
        self.last_good: PlanResult | None = None
        self.plans = {'requested': 0, 'published': 0, 'failed': 0, 'replans': 0,
                      'replans_failed': 0}
        self.in_force: PlanInForce | None = None
        self._replanner: Replanner | None = None
        self._record: dict | None = None
        self._failures: list[dict] = []
        self._worker: threading.Thread | None = None
        self._busy = False
        self._lock = threading.Lock()
        self._progress = ''
        self._planner: Planner | None = None
        self._plan_on_first_state = False
        if self.params.value('plan_on_start'):
            if self.params.value('start_from') == 'measured':
                self._plan_on_first_state = True
                self._progress = 'waiting for the first formation/state'
            else:
                self.start_planning('start-up')

    # ------------------------------------------------------------------ inputs
    def _on_state(self, msg: JointState) -> None:
        try:
            x, _, _ = measured_state(msg, self.scaling)
        except StateMessageError as exc:
            self.diagnostics.error(f'ignored state: {exc}', kind='state')
            return
        self.measured = (x, msg.header.stamp)
        force = self.in_force
        if force is not None and force.next_replan_s is not None and \
                seconds(msg.header.stamp) >= force.next_replan_s:
            self.start_replanning(force, x, msg.header.stamp)
        if self._plan_on_first_state:
            self._plan_on_first_state = False
            self.start_planning('start-up, from the first measured state')

    def _on_trigger(self, _request, response):
        started, message = self.start_planning('request')
        response.success, response.message = started, message
        return response

    def _on_params(self, changed: dict) -> None:
        self.get_logger().info(f'parameters changed: {changed}')

    # ------------------------------------------------------------------ planning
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
                b = boundary_from_state(x)
                start = Boundary.from_vector(b.tolist(), theta_1_deg=math.degrees(x[0]))
                problem = dataclasses.replace(problem, start=start)
            self.plans['requested'] += 1
            self._busy = True
            self._worker = threading.Thread(
                target=self._plan, args=(problem, settings, stamp_msg, why, values),
                daemon=True)
            self._worker.start()
            return True, f'planning {problem.name} ({why})'

    def _plan(self, problem, settings, stamp_msg, why: str, values: dict) -> None:
        try:
            self._solve_and_publish(problem, settings, stamp_msg, why, values)
        finally:
            self._busy = False

    def _solve_and_publish(self, problem, settings, stamp_msg, why: str,
                           values: dict) -> None:
        t0 = time.monotonic()

        def progress(message: str) -> None:
            self._progress = f'{time.monotonic() - t0:.1f} s: {message}'
            self.get_logger().info(f'[{problem.name}] {message}')

        progress(f'planning ({why})')
        if self._planner is None or self._planner.settings != settings:
            if self._planner is not None:
                self._planner.close()
            self._planner = Planner(settings)
        try:
            result = self._planner.plan(problem, progress)
        except Exception as exc:  # a planner bug must not take the node down
            self.diagnostics.error(f'planning crashed: {exc!r}')
            self._write_failure_file(values, problem.name, 'crashed', repr(exc))
            self._busy = False
            self.plans['failed'] += 1
            return
        if not result.ok:
            self.diagnostics.error(
                f'plan {problem.name} not published: {result.status}: {result.message}; '
                'the last good plan stays in force')
            self._write_failure_file(values, problem.name, result.status, result.message)
            self._busy = False
            self.plans['failed'] += 1
            return
        scaling = self.scaling
        start_s = seconds(stamp_msg)
        self._record = plan_record(result, values)
        self._record['replans'] = []
        self._publish(result, stamp_msg, values, PlanInForce(
            result, start_s, self._schedule(values).next_replan(
                start_s, start_s + scaling.to_seconds(result.solution.tau_f))))
        self.last_good = result
        self._write_plan_file(values)
        progress(f'published: tau_f {result.solution.tau_f:.6g} '
                 f'({scaling.to_seconds(result.solution.tau_f):.1f} s), cost '
                 f'{result.solution.cost:.6g}, validation error '
                 f'{result.validation.max_state_error:.3e}')
        if values['replan_period_s'] > 0.0:
            self._replanner_for(values).prepare(problem)
        # Counters last: whoever sees them change may start the next plan at once.
        self._busy = False
        self.plans['published'] += 1

    def _publish(self, result: PlanResult, stamp_msg, values: dict,
                 force: PlanInForce) -> None:
        """Send a plan (its samples) stamped ``stamp_msg`` and put ``force`` in force."""
        lengths, reference = trajectory_messages(plan_in_si(result, self.scaling), stamp_msg)
        next_s = force.next_replan_s
        self.in_force = force
        self.lengths_pub.publish(lengths)
        self.reference_pub.publish(reference)
        self.info_pub.publish(plan_info_message(plan_contract(
            result, values, seconds(stamp_msg), 0.0 if next_s is None else next_s)))

    @staticmethod
    def _schedule(values: dict) -> ReplanSchedule:
        return ReplanSchedule(values['replan_period_s'], values['replan_min_horizon_s'])

    def _replanner_for(self, values: dict) -> Replanner:
        _, settings = problem_and_settings(values)
        settings = dataclasses.replace(settings,
                                       max_wall_time_s=values['replan_max_wall_time_s'])
        if self._replanner is None or self._replanner.settings != settings:
            self._replanner = Replanner(settings)
        return self._replanner

    # ------------------------------------------------------------------ replanning
    def start_replanning(self, force: PlanInForce, x: np.ndarray, stamp_msg) -> None:
        """Replan ``force`` from the state ``x`` stamped ``stamp_msg``, in the background."""
        with self._lock:
            if self._busy:
                return  # due again at the next state (a waiting controller resends it)
            force.next_replan_s = None  # once per replan time, whatever happens
            self._busy = True
            values = self.params.values()
            self._worker = threading.Thread(target=self._replan,
                                            args=(force, x, stamp_msg, values), daemon=True)
            self._worker.start()

    def _replan(self, force: PlanInForce, x: np.ndarray, stamp_msg, values: dict) -> None:
        try:
            self._replan_and_publish(force, x, stamp_msg, values)
        except Exception as exc:  # a planner bug must not take the node down
            self.diagnostics.error(f'replanning crashed: {exc!r}')
        finally:
            self._busy = False

    def _replan_and_publish(self, force: PlanInForce, x: np.ndarray, stamp_msg,
                            values: dict) -> None:
        t = seconds(stamp_msg)
        s = self.scaling
        name = force.result.problem.name
        elapsed = s.to_tau(t - force.start_s)
        replanner = self._replanner_for(values)
        result = replanner.replan(
            force.result, elapsed, x,
            lambda message: self.get_logger().info(f'[{name}] {message}'))
        end_s = force.start_s + s.to_seconds(force.result.solution.tau_f)
        next_s = self._schedule(values).next_replan(t, end_s)
        entry = {'time_s': t, 'status': result.status, 'message': result.message,
                 'total_time_s': result.total_time_s}
        if result.solution is not None:
            entry.update({'cost_to_go': result.solution.cost,
                          'iterations': result.solution.iterations,
                          'solve_time_s': result.solution.solve_time_s})
        if result.ok:
            entry['validation_error'] = result.validation.max_state_error
            self._publish(result, stamp_msg, values, PlanInForce(result, t, next_s))
            self.last_good = result
            self.plans['replans'] += 1
        else:
            # The plan in force stays, sent again from now so the controller stops waiting.
            kept = remainder(force.result, elapsed, replanner.settings)
            self._publish(kept, stamp_msg, values,
                          PlanInForce(force.result, force.start_s, next_s))
            self.plans['replans_failed'] += 1
            self.diagnostics.error(
                f'replan at {t:.3f} s failed: {result.status}: {result.message}; the plan '
                'in force stays (its remainder was sent again)')
        if self._record is not None:
            self._record['replans'].append(entry)
            self._write_plan_file(values)

    def _write_plan_file(self, values: dict) -> None:
        path = values['plan_file']
        if not path or self._record is None:
            return
        try:
            write_json(path, self._record)
        except OSError as exc:
            self.diagnostics.error(f'plan_file: cannot write {path}: {exc}')

    def _write_failure_file(self, values: dict, name: str, status: str, message: str) -> None:
        # A record that readers (the flight supervisor) can act on without parsing the log.
        path = values['failure_file']
        if not path:
            return
        self._failures.append({'problem': name, 'status': status, 'message': message})
        try:
            write_json(path, {'failures': self._failures,
                              'plan_in_force': self.last_good is not None})
        except OSError as exc:
            self.diagnostics.error(f'failure_file: cannot write {path}: {exc}')

    # ------------------------------------------------------------------ reporting
    def _publish_diagnostics(self) -> None:
        self.diagnostics.update_status('OK', 'planning' if self._busy else 'idle')
        force = self.in_force
        values = {'progress': self._progress, **self.plans,
                  'next_replan_s': force.next_replan_s
                  if force is not None and force.next_replan_s is not None else 0.0}
        good = self.last_good
        if good is not None:
            values.update({'last_plan': good.problem.name, 'last_tau_f': good.solution.tau_f,
                           'last_cost': good.solution.cost,
                           'last_validation_error': good.validation.max_state_error,
                           'last_solve_time_s': good.total_time_s,
                           'last_intervals': good.solution.layout.n
                           if good.solution.layout is not None else 0,
                           'last_collocation_error': good.collocation_error.max
                           if good.collocation_error is not None else 0.0})
        self.diagnostics.values.update(values)
        self.diagnostics.publish()

    def on_shutdown(self) -> None:
        """Stop the solver processes."""
        if self._planner is not None:
            self._planner.close()


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run tether_formation planner``."""
    exit_process(run(PlannerNode, args))


if __name__ == '__main__':
    main()
