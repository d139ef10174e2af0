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

A plan whose plan_info names a replan time (``next_replan_s``) is replanned by the planner
from the first state stamped at or after it. The controller does not answer such a state
until the replan (stamped at or after that time, with its plan_info) has arrived, for at
most ``replan_wait_s`` of wall time: a lockstep flight then stays deterministic, and a
replan that never comes is reported and the current plan flown on (the rules are
:class:`tether_formation.control.replan_gate.ReplanGate`'s). Each switch between
plans is bumpless: the commanded lengths, their rates and the reference stay continuous,
the differences fading out over ``replan_blend_s``.
"""

from __future__ import annotations

import time

import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from .common import (
    check_joint_values, Diagnostics, LENGTHS_TOPIC, parse_state_message, PLAN_INFO_TOPIC,
    PLAN_QOS, REFERENCE_TOPIC, seconds, stamp_ns, STATE_TOPIC, StateMessageError, STREAM_QOS,
    TENSION_TOPIC, timeline_from,
)
from .joint_state_wire import CdrError, joint_state_from_cdr, JointStateLike, JointStateWire
from .node_main import exit_process, ManagedNode, run
from .params import ParameterSet
from ..control.control_law import SingularGeometryError, TensionLaw
from ..control.law_settings import weights_from
from ..control.plan_contract import PlanContract
from ..control.replan_gate import GateDecision, ReplanGate
from ..control.tracking import PlanTracker
from ..control.trajectory import (
    LengthProfile, parse_length_trajectory, parse_reference, Reference, TrajectoryError,
)
from ..dynamics.model import formation_from
from ..dynamics.state import JOINT_NAMES, state_from_joint_arrays, TETHER_NAMES
from ..records.step_timeline import CONTROLLER_EVENTS
from ..schemas.tension_controller import CONTROLLER_SPECS


# States seen before their spacing counts as the control period (its minimum: a lost
# state doubles one spacing).
_SPACINGS_FOR_PERIOD = 20


def _limits_ordered(values: dict) -> str | None:
    if values['tension_max'] <= values['tension_min']:
        return (f'tension_max ({values["tension_max"]}) must exceed tension_min '
                f'({values["tension_min"]})')
    return None


class TensionControllerNode(ManagedNode):
    """Eq. 22 with the exact u0 at every measured state, plus the libration feedback."""

    def __init__(self, **kwargs) -> None:
        super().__init__('tension_controller', **kwargs)
        self.params = ParameterSet(self, CONTROLLER_SPECS, on_change=self._on_params,
                                   cross_check=_limits_ordered)
        p = self.params.values()
        self.timeline = timeline_from(p, CONTROLLER_EVENTS)
        self.clock_read_s = 0.0  # the latest reading of /clock by _ahead_of_clock
        self.model, self.scaling = formation_from(p)
        self.closed = p['closed_formation']
        self.law = TensionLaw(self.model, p['k1'], p['k2'], p['tension_min'],
                              p['tension_max'], closed=self.closed)
        self.tracker = PlanTracker(self.law, p['libration_feedback'], weights_from(p))
        if p['libration_feedback'] == 'lqr':
            # The gains need scipy: import it now, while the planner plans, rather than
            # between the plan's arrival and the first command.
            import scipy.linalg  # noqa: F401
        self.hold: np.ndarray | None = None
        # The latest commanded lengths (with their stamp, s), and the references and plan
        # contracts by stamp: the parts of one plan arrive on three topics in any order.
        self.profile: tuple[float, LengthProfile] | None = None
        self.references: dict[float, Reference] = {}
        self.contracts: dict[float, PlanContract] = {}
        # The plan in force: its stamp, commanded lengths and reference (None: without).
        self.active: tuple[float, LengthProfile, Reference | None] | None = None
        self.plan_start: float | None = None  # simulated start (s); None: next state
        self.last_state_time: float | None = None
        self.last_state_wall: float | None = None
        self.state_period_s: float | None = None
        self.spacings_seen = 0
        self.counts = {'commands': 0, 'rejected_states': 0, 'rejected_trajectories': 0,
                       'accepted_trajectories': 0, 'rejected_references': 0,
                       'saturated_commands': 0, 'singular_states': 0,
                       'states_ahead_of_clock': 0}
        # Holds the state at a replan time (counts replans_received, replan_timeouts): its
        # CDR bytes, or the message read from them.
        self.replan_gate: ReplanGate[bytes | JointStateLike] = ReplanGate()
        self.gain_time_s = 0.0
        self.plan_mismatch = ''
        self.last_tensions = np.zeros(3)
        self.last_correction = np.zeros(3)
        self.phase = 'holding'

        # States and commands go as CDR bytes, packed and read in place: rclpy's message
        # conversions build every message through its classes' checking setters, a large
        # share of a lockstep step. Other layouts are read by joint_state_from_cdr.
        self.state_wire = JointStateWire(JOINT_NAMES)
        self.cmd_wire = JointStateWire(TETHER_NAMES)
        self.cmd_pub = self.create_publisher(JointState, TENSION_TOPIC, STREAM_QOS)
        self.create_subscription(JointState, STATE_TOPIC, self._on_state_data, STREAM_QOS,
                                 raw=True)
        self.create_subscription(JointTrajectory, LENGTHS_TOPIC, self._on_trajectory, PLAN_QOS)
        self.create_subscription(JointTrajectory, REFERENCE_TOPIC, self._on_reference,
                                 PLAN_QOS)
        self.create_subscription(Float64MultiArray, PLAN_INFO_TOPIC, self._on_plan_info,
                                 PLAN_QOS)
        self.diagnostics = Diagnostics(self)
        self.params.report = self.diagnostics.error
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
        required = TETHER_NAMES if self.closed else TETHER_NAMES[:2]
        try:
            profile = parse_length_trajectory(msg.joint_names, points, required)
        except TrajectoryError as exc:
            self.counts['rejected_trajectories'] += 1
            self.diagnostics.error(f'rejected commanded-length trajectory: {exc}',
                                   kind='trajectory')
            return
        s = self.scaling
        self.profile = (seconds(msg.header.stamp), LengthProfile(
            np.asarray(s.to_tau(profile.times)), np.asarray(s.to_lambda(profile.lengths)),
            None if profile.rates is None else np.asarray(s.to_lambda_rate(profile.rates))))
        self.counts['accepted_trajectories'] += 1
        self.get_logger().info(
            f'commanded-length trajectory of {len(points)} points, {profile.duration:.1f} s, '
            f'stamped {self.profile[0]:.3f} s')
        self._activate()

    def _on_reference(self, msg: JointTrajectory) -> None:
        points = [(seconds(p.time_from_start), list(p.positions), list(p.velocities),
                   list(p.effort)) for p in msg.points]
        try:
            reference = parse_reference(msg.joint_names, points, self.scaling)
        except TrajectoryError as exc:
            self.counts['rejected_references'] += 1
            self.diagnostics.error(f'rejected reference: {exc}', kind='reference')
            return
        self.references = self._pending(self.references)
        self.references[seconds(msg.header.stamp)] = reference
        self._activate()

    def _on_plan_info(self, msg: Float64MultiArray) -> None:
        try:
            contract = PlanContract.from_labelled_values(
                [d.label for d in msg.layout.dim], list(msg.data))
        except ValueError as exc:
            self.diagnostics.error(f'rejected plan_info: {exc}', kind='plan_info')
            return
        self.contracts = self._pending(self.contracts)
        self.contracts[contract.start_time_s] = contract
        self._check_contract()
        self._resume()

    def _pending(self, parts: dict) -> dict:
        """Return the entries that may belong to the plan in force or a later one."""
        return {k: v for k, v in parts.items() if self.active is None or k >= self.active[0]}

    def _activate(self) -> None:
        """Put the latest plan in force once the parts it needs have arrived."""
        if self.profile is None:
            return
        stamp_s, profile = self.profile
        reference = self.references.get(stamp_s)
        if self.active is not None and self.active[1] is profile and \
                self.active[2] is reference:
            return  # nothing new
        lqr = self.params.value('libration_feedback') == 'lqr'
        if reference is None and lqr and self.params.value('wait_for_plan'):
            return  # the plan is flown with its reference or not at all
        if self.last_state_time is not None and self.active is not None:
            # A plan that starts later begins from what is commanded now.
            self.hold = self._commanded_now()
        self.active = (stamp_s, profile, reference)
        self.plan_start = stamp_s if stamp_s > 0.0 else self.last_state_time
        if self.plan_start is not None:  # else at the first state (_on_state)
            self._set_plan(profile, reference)
        when = 'at the next state' if self.plan_start is None else \
            f'at {self.plan_start:.3f} s'
        self.get_logger().info(
            f'following the plan stamped {stamp_s:.3f} s ({profile.times.size} points, '
            f'{self.scaling.to_seconds(profile.duration):.1f} s) starting {when}, '
            + ('with its reference' if reference is not None else 'without a reference')
            + (f'; LQR gains in {self.gain_time_s:.3f} s' if self.tracker.schedule else ''))
        self._check_contract()
        self._resume()

    def _set_plan(self, profile: LengthProfile, reference: Reference | None) -> None:
        # The hold gains need the control period: the states' spacing once measured,
        # else the plan's own sampling (made for the simulator's period).
        hold_step = self.scaling.to_tau(self.state_period_s) if self.state_period_s else (
            float(profile.times[1] - profile.times[0]) if profile.times.size > 1 else 1e-3)
        self.gain_time_s = self.tracker.set_plan(
            self.scaling.to_tau(self.plan_start), profile, reference, hold_step,
            blend=self.scaling.to_tau(self.params.value('replan_blend_s')))

    def _holding(self, t: float) -> bool:
        """Whether sim time ``t`` is before any plan in force (the held lengths apply)."""
        return self.active is None or self.plan_start is None or t < self.plan_start

    def _commanded_now(self) -> np.ndarray:
        """Commanded lengths (nondimensional) at the last state's time."""
        t = self.last_state_time
        if self._holding(t):
            return self.hold.copy()
        return self.tracker.commanded(self.scaling.to_tau(t - self.plan_start))[0]

    # ------------------------------------------------------------------ replans
    def _replan_due(self) -> float | None:
        """Replan time of the plan in force (from its plan_info), or None."""
        if self.active is None:
            return None
        contract = self.contracts.get(self.active[0])
        if contract is None or contract.next_replan_s <= 0.0:
            return None
        return contract.next_replan_s

    def _hold_for_replan(self, t: float, msg: bytes | JointStateLike) -> bool:
        """Whether the state at ``t`` waits for a replan (then it is kept to answer later)."""
        due = self._replan_due()
        wait = self.params.value('replan_wait_s')
        decision = self.replan_gate.offer(t, due, wait, msg, time.monotonic())
        if decision == GateDecision.PASS:
            return False
        if decision == GateDecision.TIMED_OUT:
            self.diagnostics.error(
                f'the replan due at {due:.3f} s has not arrived within replan_wait_s '
                f'{wait} s; flying on the current plan')
            return False
        if decision == GateDecision.HOLD_NEW:
            self.get_logger().info(f'holding the state at {t:.3f} s for the replan due at '
                                   f'{due:.3f} s')
        self.phase = 'waiting for a replan'
        return True

    def _resume(self) -> None:
        """Answer a state held for a replan once that replan and its plan_info are in force."""
        stamp_s = None if self.active is None else self.active[0]
        msg = self.replan_gate.release(stamp_s, stamp_s in self.contracts)
        if isinstance(msg, bytes):
            self._on_state_data(msg)
        elif msg is not None:
            self._on_state(msg)

    def _check_contract(self) -> None:
        if self.active is None or self.active[0] not in self.contracts:
            return
        values = self.params.values()
        period = self.state_period_s if self.spacings_seen >= _SPACINGS_FOR_PERIOD else None
        differences = self.contracts[self.active[0]].differences(
            values['k1'], values['k2'], period, values['libration_feedback'],
            weights_from(values))
        mismatch = '; '.join(differences)
        if mismatch and mismatch != self.plan_mismatch:
            self.diagnostics.error(f'flying a plan made for another law: {mismatch}')
        self.plan_mismatch = mismatch

    # ------------------------------------------------------------------ control
    def _on_state_data(self, data: bytes) -> None:
        """Answer a state given as CDR bytes (the simulator's own layout read in place)."""
        fields = self.state_wire.decode(data)
        if fields is None:
            try:
                msg = joint_state_from_cdr(data)
            except CdrError as exc:
                self._reject_state(StateMessageError(str(exc)))
                return
            self._on_state(msg)
            return
        sec, nanosec, position, velocity, _ = fields
        if self.timeline is not None:
            self.timeline.mark(0, sec * 1_000_000_000 + nanosec)
        try:
            check_joint_values(position, velocity)
        except StateMessageError as exc:
            self._reject_state(exc)
            return
        self._answer(sec, nanosec, position, velocity, data)

    def _on_state(self, msg: JointStateLike) -> None:
        """Answer a state message (any layout parse_state_message accepts)."""
        if self.timeline is not None:
            self.timeline.mark(0, stamp_ns(msg.header.stamp))
        try:
            position, velocity = parse_state_message(msg)
        except StateMessageError as exc:
            self._reject_state(exc)
            return
        self._answer(msg.header.stamp.sec, msg.header.stamp.nanosec, position, velocity, msg)

    def _reject_state(self, exc: StateMessageError) -> None:
        self.counts['rejected_states'] += 1
        self.diagnostics.error(f'rejected state: {exc}', kind='state')

    def _answer(self, sec: int, nanosec: int, position: np.ndarray, velocity: np.ndarray,
                msg: bytes | JointStateLike) -> None:
        """Command the measured state stamped ``sec``, ``nanosec``; ``msg`` is what came."""
        x = state_from_joint_arrays(position, velocity, self.scaling)
        t = sec + 1e-9 * nanosec  # as seconds() of the stamp
        if self._ahead_of_clock(t):
            return
        if self.last_state_time is not None and t < self.last_state_time:
            self.counts['rejected_states'] += 1
            self.diagnostics.error(
                f'rejected state stamped {t:.3f} s, older than the last one at '
                f'{self.last_state_time:.3f} s', kind='old state')
            return
        if self.last_state_time is not None and t > self.last_state_time:
            # The control period is the shortest spacing seen: a lost state makes one
            # spacing twice as long.
            period = t - self.last_state_time
            self.spacings_seen += 1
            if self.state_period_s is None or period < self.state_period_s - 1e-9:
                self.state_period_s = period
            if self.spacings_seen == _SPACINGS_FOR_PERIOD:
                self._check_contract()
        self.last_state_time, self.last_state_wall = t, time.monotonic()
        if self.hold is None:
            self.hold, _ = self.model.length_state(x)
            self.get_logger().info(
                f'holding the measured lengths {np.round(self.hold, 6).tolist()} L')
        if self.active is None and self.params.value('wait_for_plan'):
            self.phase = 'waiting for a plan'
            return
        if self.active is not None and self.plan_start is None:
            self.plan_start = t  # a plan stamped zero starts with this state
            self._set_plan(*self.active[1:])
        if self._hold_for_replan(t, msg):
            return
        try:
            if self._holding(t):
                lam_c, dlam_c, phase = self.hold.copy(), np.zeros(3), 'holding'
                out = self.law.evaluate(x, lam_c)
                tensions, saturated, correction = out.tensions, out.saturated, np.zeros(3)
            else:
                cmd = self.tracker.command(self.scaling.to_tau(t), x)
                lam_c, dlam_c, phase = cmd.commanded, cmd.commanded_rates, cmd.phase
                tensions, saturated, correction = cmd.tensions, cmd.saturated, cmd.correction
        except SingularGeometryError as exc:
            self.counts['singular_states'] += 1
            self.diagnostics.error(f'no command at {t:.3f} s: {exc}', kind='singular')
            return
        if saturated.any():
            self.counts['saturated_commands'] += 1
        if not self.closed:  # tether 3 of an open formation has no commanded length
            missing = ~np.isfinite(lam_c)
            lam_c[missing] = self.hold[missing]
            dlam_c[missing] = 0.0
        self.last_tensions, self.last_correction = tensions, correction
        s = self.scaling
        data = self.cmd_wire.encode(sec, nanosec, s.to_metres(lam_c),
                                    s.to_metres_per_second(dlam_c), s.to_newtons(tensions))
        if self.timeline is not None:
            self.timeline.mark(1, sec * 1_000_000_000 + nanosec)
        self.cmd_pub.publish(data)
        if self.timeline is not None:
            self.timeline.mark(2, sec * 1_000_000_000 + nanosec)
        self.counts['commands'] += 1
        self.phase = phase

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
        self.counts['states_ahead_of_clock'] += 1
        self.diagnostics.error(
            f'rejected state stamped {t:.3f} s, {t - now:.3f} s ahead of /clock at '
            f'{now:.3f} s (clock_lead_limit_s {limit}): /clock is stale or the stamp wrong',
            kind='ahead of clock')
        return True

    # ------------------------------------------------------------------ reporting
    def _on_diagnostics(self) -> None:
        timeout = self.params.value('state_timeout_s')
        if self.last_state_wall is None:
            self.diagnostics.update_status('OK', 'waiting for the first state')
        elif time.monotonic() - self.last_state_wall > timeout:
            self.diagnostics.update_status(
                'STALE', f'no state for more than {timeout} s; last at '
                f'{self.last_state_time:.3f} s')
        elif self.plan_mismatch:
            self.diagnostics.update_status(
                'WARN', f'{self.phase}; plan made for another law: {self.plan_mismatch}')
        else:
            self.diagnostics.update_status('OK', self.phase)
        self.diagnostics.values.update(self.counts)
        self.diagnostics.values.update(self.replan_gate.counts)
        profile = self.tracker.profile
        self.diagnostics.values.update({
            'k1': self.law.k1[0], 'k2': self.law.k2[0],
            'libration_feedback': self.tracker.feedback,
            'feedback_active': self.tracker.schedule is not None,
            'gain_computation_s': self.gain_time_s,
            'saturated_lqr_steps': self.tracker.saturated_steps,
            'length_integral': self.tracker.integral,
            'last_correction': self.last_correction,
            'plan_mismatch': self.plan_mismatch,
            'next_replan_s': self._replan_due() or 0.0,
            'last_state_time_s': self.last_state_time if self.last_state_time else 0.0,
            'tensions_n': self.scaling.to_newtons(self.last_tensions),
            'trajectory_duration_s': self.scaling.to_seconds(profile.duration)
            if profile is not None and self.active is not None else 0.0,
        })
        self.diagnostics.publish()

    def _on_params(self, changed: dict) -> None:
        values = self.params.values()
        self.law.set_gains(values['k1'], values['k2'])
        self.law.set_limits(values['tension_min'], values['tension_max'])
        feedback = {'libration_feedback'} | {n for n in values if n.startswith('lqr.')}
        if feedback & set(changed):
            self.tracker.set_feedback(values['libration_feedback'], weights_from(values))
        if ({'k1', 'k2'} | feedback) & set(changed) and self.active is not None \
                and self.plan_start is not None:
            # The gains depend on the law and the weights: recompute them for this plan.
            self._set_plan(*self.active[1:])
        self._check_contract()
        self.get_logger().info(f'parameters changed: {changed}')

    def on_shutdown(self) -> None:
        """Write the step timeline, when one is kept."""
        if self.timeline is not None:
            self.timeline.save(self.params.value('timeline_file'))


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run tether_formation tension_controller``."""
    exit_process(run(TensionControllerNode, args))


if __name__ == '__main__':
    main()
