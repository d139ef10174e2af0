"""``tension_controller``: the paper's Eq. 22 over DDS, with libration feedback.

Answers every formation/state with a formation/tension_cmd stamped like the state. The
command carries the tensions (effort, N) and, for anyone checking the tracking, the
commanded lengths and rates the law used (position, m; velocity, m/s). The commanded
lengths follow formation/commanded_lengths; with ``libration_feedback: lqr`` a
time-varying LQR correction on the full state error against formation/reference (of the
same plan: the same stamp) is added (:mod:`tether_formation.control.tracking`). Before any
trajectory the controller holds the lengths it first measured (or, with
``wait_for_plan``, sends nothing); after a plan it holds the plan's final state (its final
commanded lengths when no reference came with it). What each plan was made for arrives on
formation/plan_info; a difference from this controller's law is reported.

With ``estimator.enabled`` the controller estimates the world as it flies (the mass
fractions, each tether's tension scale and bias:
:mod:`tether_formation.estimation.world_estimator`), flies the law in the estimated world
and publishes the estimate with its deviations on formation/world_estimate, a labelled
std_msgs/Float64MultiArray, every ``estimator.publish_period_s`` of simulated time, and
once more at the first state of each replan time, marked with it (``replan_s``): the
planner replans with that one. The estimator propagates each period with the command the
simulator echoes on formation/held_command as held over it, where the echo came, and with
the last command sent where it did not.
With ``guard.enabled`` each command is checked a horizon ahead against the halt
conditions (:mod:`tether_formation.control.halt_guard`); the interventions are counted
on /diagnostics.

A plan whose plan_info names a replan time (``next_replan_s``) is replanned by the planner
from the first state stamped at or after it. The controller does not answer such a state
until the replan (stamped at or after that time, with its plan_info) has arrived, for at
most ``replan_wait_s`` of wall time: a lockstep flight then stays deterministic, and a
replan that never comes is reported and the current plan flown on (the rules are
:class:`tether_formation.control.replan_gate.ReplanGate`'s). Each switch between
plans is bumpless: the commanded lengths, their rates and the reference stay continuous,
the differences fading out over ``replan_blend_s``. All of this is
:class:`tether_formation.control.controller.TensionController`'s; the node translates.
"""

from __future__ import annotations

import time

import rclpy
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from .common import (
    Diagnostics, ESTIMATE_TOPIC, HELD_COMMAND_TOPIC, labelled_message, LENGTHS_TOPIC,
    PLAN_INFO_TOPIC, PLAN_QOS, REFERENCE_TOPIC, seconds, STATE_TOPIC, StateMessageError,
    STREAM_QOS, TENSION_TOPIC, timeline_from,
)
from .joint_state_receive import CommandMessageError, read_command, read_state
from .joint_state_wire import JointStateLike, JointStateWire
from .node_main import exit_process, ManagedNode, run
from .params import ParameterSet
from ..control.control_law import TensionLaw
from ..control.controller import Command, ControllerOptions, TensionController
from ..control.halt_guard import guard_settings, HaltGuard
from ..control.law_settings import ActuatorModel, weights_from
from ..control.tracking import PlanTracker
from ..dynamics.model import formation_from
from ..dynamics.state import JOINT_NAMES, state_from_joint_arrays, TETHER_NAMES
from ..estimation.world_estimator import estimator_settings, WorldEstimator
from ..records.step_timeline import CONTROLLER_EVENTS
from ..schemas.tension_controller import CONTROLLER_SPECS


def _options(values: dict) -> ControllerOptions:
    return ControllerOptions(values['wait_for_plan'], values['replan_wait_s'],
                             values['replan_blend_s'])


def _limits_ordered(values: dict) -> str | None:
    if values['tension_max'] <= values['tension_min']:
        return (f'tension_max ({values["tension_max"]}) must exceed tension_min '
                f'({values["tension_min"]})')
    return None


class TensionControllerNode(ManagedNode):
    """The ROS side of :class:`tether_formation.control.controller.TensionController`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('tension_controller', **kwargs)
        self.params = ParameterSet(self, CONTROLLER_SPECS, on_change=self._on_params,
                                   cross_check=_limits_ordered)
        p = self.params.values()
        self.timeline = timeline_from(p, CONTROLLER_EVENTS)
        self.clock_read_s = 0.0  # the latest reading of /clock by _ahead_of_clock
        self.model, self.scaling = formation_from(p)
        self.law = TensionLaw(self.model, p['k1'], p['k2'], p['tension_min'],
                              p['tension_max'], closed=p['closed_formation'])
        self.estimator = (WorldEstimator(self.model, estimator_settings(p, self.scaling),
                                         closed=p['closed_formation'])
                          if p['estimator.enabled'] else None)
        self.guard = HaltGuard(self.law, guard_settings(p)) if p['guard.enabled'] else None
        actuator = ActuatorModel(tuple(float(self.scaling.to_tau(v)) for v in p['tension_lag_s']),
                                 p['command_delay_periods'])
        self.tracker = PlanTracker(self.law, p['libration_feedback'], weights_from(p),
                                   estimator=self.estimator, guard=self.guard,
                                   actuator=actuator, saturation=p['lqr.saturation'])
        self.estimate_pub = None
        self.estimate_sent_s: float | None = None  # sim time of the last estimate sent
        self.estimate_replan_s: float | None = None  # the replan time last sent for
        if self.estimator is not None:
            self.estimate_pub = self.create_publisher(Float64MultiArray, ESTIMATE_TOPIC,
                                                      PLAN_QOS)
        if p['libration_feedback'] == 'lqr':
            # The gains need scipy: import it now, while the planner plans, rather than
            # between the plan's arrival and the first command.
            import scipy.linalg  # noqa: F401
        self.last_state_wall: float | None = None
        # States and commands go as CDR bytes, packed and read in place: rclpy's message
        # conversions build every message through its classes' checking setters, a large
        # share of a lockstep step. Other layouts are read by read_state too.
        self.state_wire = JointStateWire(JOINT_NAMES)
        self.cmd_wire = JointStateWire(TETHER_NAMES)
        self.cmd_pub = self.create_publisher(JointState, TENSION_TOPIC, STREAM_QOS)
        # The estimator's tensions: the echoes of the commands held, or those the states
        # carry as measured (then the echoes are not needed).
        self.measured_input = (self.estimator is not None
                               and p['estimator.tension_input'] == 'measured')
        if self.estimator is not None and not self.measured_input:
            # Created before the states' subscription: an executor that finds both ready
            # takes the echo of a step before the state that ends it.
            self.create_subscription(JointState, HELD_COMMAND_TOPIC, self._on_held,
                                     STREAM_QOS, raw=True)
        self.create_subscription(JointState, STATE_TOPIC, self._on_state, STREAM_QOS,
                                 raw=True)
        self.create_subscription(JointTrajectory, LENGTHS_TOPIC, self._on_trajectory, PLAN_QOS)
        self.create_subscription(JointTrajectory, REFERENCE_TOPIC, self._on_reference,
                                 PLAN_QOS)
        self.create_subscription(Float64MultiArray, PLAN_INFO_TOPIC, self._on_plan_info,
                                 PLAN_QOS)
        self.diagnostics = Diagnostics(self)
        self.params.report = self.diagnostics.error
        self.core = TensionController(
            self.tracker, self.scaling, _options(p), log=self.get_logger().info,
            report=lambda reason, kind: self.diagnostics.error(reason, kind=kind))
        self.diagnostics.update_status('OK', 'waiting for the first state')
        self.create_timer(p['diagnostics_period_s'], self._on_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'Eq. 22 with k1 = {p["k1"]}, k2 = {p["k2"]}, libration feedback '
            f'{p["libration_feedback"]}, tensions in [{p["tension_min"]}, '
            f'{p["tension_max"]}] x {self.scaling.tension_unit_n:.4g} N')

    # ------------------------------------------------------------------ plans
    def _on_trajectory(self, msg: JointTrajectory) -> None:
        points = [(seconds(p.time_from_start), list(p.positions), list(p.velocities))
                  for p in msg.points]
        self._send(self.core.add_lengths(seconds(msg.header.stamp), msg.joint_names, points),
                   again=True)

    def _on_reference(self, msg: JointTrajectory) -> None:
        points = [(seconds(p.time_from_start), list(p.positions), list(p.velocities),
                   list(p.effort)) for p in msg.points]
        self._send(self.core.add_reference(seconds(msg.header.stamp), msg.joint_names,
                                           points), again=True)

    def _on_plan_info(self, msg: Float64MultiArray) -> None:
        self._send(self.core.add_contract([d.label for d in msg.layout.dim], list(msg.data)),
                   again=True)

    # ------------------------------------------------------------------ control
    def _on_held(self, data: bytes | JointStateLike) -> None:
        """Take the simulator's echo of the command it held over a step."""
        try:
            echo = read_command(data, self.cmd_wire)
        except CommandMessageError as exc:
            self.diagnostics.error(f'rejected held-command echo: {exc}', kind='malformed')
            return
        self.core.held(echo.stamp, self.scaling.to_u(echo.effort))

    def _on_state(self, data: bytes | JointStateLike) -> None:
        """Answer a state: CDR bytes (the simulator's layout read in place) or a message."""
        try:
            state = read_state(data, self.state_wire)
        except StateMessageError as exc:
            self.core.reject_state(str(exc))
            return
        if self.timeline is not None:
            self.timeline.mark(0, state.stamp_ns)
        t = seconds(state.stamp)
        if self._ahead_of_clock(t):
            return
        x = state_from_joint_arrays(state.position, state.velocity, self.scaling)
        if self.measured_input:
            self.core.measured(state.stamp, self.scaling.to_u(state.effort))
        command = self.core.answer(x, state.stamp)
        if self.core.last_state_time == t:  # taken, if not answered (yet)
            self.last_state_wall = time.monotonic()
        self._send(command)
        if self.estimate_pub is None:
            return
        due = self.core.replan_due()
        if due is not None and t >= due and self.estimate_replan_s != due:
            # The one the planner's replan from this state waits for (whether this state
            # is held for the replan or answered already).
            self.estimate_replan_s = due
            self._publish_estimate(t, force=True, replan_s=due)
        else:
            self._publish_estimate(t)

    def _publish_estimate(self, t: float, force: bool = False, replan_s: float = 0.0) -> None:
        """Publish the world estimate once per ``estimator.publish_period_s`` (or now).

        ``t``: the time of the state being answered; ``replan_s``: the replan time the
        estimate is sent for (0: none).
        """
        last = self.estimate_sent_s
        if not force and last is not None and \
                t - last < self.params.value('estimator.publish_period_s'):
            return
        if not replan_s:  # the periodic schedule goes on as if it had not been sent
            self.estimate_sent_s = t
        # A state held for a replan is not taken yet: the time is that of the last taken
        # (``t`` itself, exact, when that is the state just answered).
        taken = self.estimator.last_tau
        taken_s = t if taken is None or taken == self.scaling.to_tau(t) \
            else self.scaling.to_seconds(taken)
        values = {'time_s': taken_s,
                  'replan_s': replan_s, **self.estimator.estimate().labelled(self.scaling)}
        self.estimate_pub.publish(labelled_message(list(values), list(values.values())))

    def _send(self, command: Command | None, again: bool = False) -> None:
        """Publish a command; ``again``: it answers a state held for a replan."""
        if command is None:
            return
        key = command.stamp.sec * 1_000_000_000 + command.stamp.nanosec
        if again:
            self.last_state_wall = time.monotonic()
            if self.timeline is not None:
                self.timeline.mark(0, key)
        s = self.scaling
        data = self.cmd_wire.encode(command.stamp.sec, command.stamp.nanosec,
                                    s.to_metres(command.lengths),
                                    s.to_metres_per_second(command.rates),
                                    s.to_newtons(command.tensions))
        if self.timeline is not None:
            self.timeline.mark(1, key)
        self.cmd_pub.publish(data)
        if self.timeline is not None:
            self.timeline.mark(2, key)

    def _ahead_of_clock(self, t: float) -> bool:
        """Refuse (and report) a state stamped too far ahead of the latest /clock."""
        limit = self.params.value('clock_lead_limit_s')
        if limit <= 0.0:
            return False
        # /clock only moves forward, so a state within the limit of the last reading needs
        # no new one (reading rclpy's clock costs some 15 us).
        if self.clock_read_s > 0.0 and t - self.clock_read_s <= limit:
            return False
        now = self.clock_read_s = self.get_clock().now().nanoseconds * 1e-9
        # Before the first /clock (sim time 0) there is nothing to compare with.
        if now <= 0.0 or t - now <= limit:
            return False
        self.core.counts['states_ahead_of_clock'] += 1
        self.diagnostics.error(
            f'rejected state stamped {t:.3f} s, {t - now:.3f} s ahead of /clock at '
            f'{now:.3f} s (clock_lead_limit_s {limit}): /clock is stale or the stamp wrong',
            kind='ahead of clock')
        return True

    # ------------------------------------------------------------------ reporting
    def _on_diagnostics(self) -> None:
        core, timeout = self.core, self.params.value('state_timeout_s')
        if self.last_state_wall is None:
            self.diagnostics.update_status('OK', 'waiting for the first state')
        elif time.monotonic() - self.last_state_wall > timeout:
            self.diagnostics.update_status(
                'STALE', f'no state for more than {timeout} s; last at '
                f'{core.last_state_time:.3f} s')
        elif core.plan_mismatch:
            self.diagnostics.update_status(
                'WARN', f'{core.phase}; plan made for another law: {core.plan_mismatch}')
        else:
            self.diagnostics.update_status('OK', core.phase)
        self.diagnostics.values.update(core.status_values())
        if self.estimator is not None:
            self.diagnostics.values.update(
                {f'estimate.{k}': v
                 for k, v in self.estimator.estimate().labelled(self.scaling).items()})
            self.diagnostics.values['estimator_restarts'] = self.estimator.restarts
            # Periods flown on the last command sent because no echo of theirs came.
            self.diagnostics.values['estimator_unechoed_periods'] = \
                self.estimator.unechoed_periods if self.estimator.echoed else 'no echoes'
        if self.guard is not None:
            self.diagnostics.values.update(self.guard.counts)
            self.diagnostics.values['guard_last_reason'] = self.guard.last_reason
        self.diagnostics.publish()

    def _on_params(self, changed: dict) -> None:
        values = self.params.values()
        self.core.options = _options(values)
        self.core.set_law(values['k1'], values['k2'], values['tension_min'],
                          values['tension_max'], values['libration_feedback'],
                          weights_from(values), values['lqr.saturation'])
        self.get_logger().info(f'parameters changed: {changed}')

    def on_shutdown(self) -> None:
        """Send the last estimate (while the context lives); write the step timeline."""
        if self.estimate_pub is not None and self.core.last_state_time is not None \
                and rclpy.ok():
            try:
                self._publish_estimate(self.core.last_state_time, force=True)
            except RuntimeError:  # Ctrl-C took the context down meanwhile: nothing to send on
                pass
        if self.timeline is not None:
            self.timeline.save(self.params.value('timeline_file'))


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run tether_formation tension_controller``."""
    exit_process(run(TensionControllerNode, args))


if __name__ == '__main__':
    main()
