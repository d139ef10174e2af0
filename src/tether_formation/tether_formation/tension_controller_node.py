"""``tension_controller``: the paper's Eq. 22 over DDS.

Answers every formation/state with a formation/tension_cmd stamped like the state. The
command carries the tensions (effort, N) and, for anyone checking the tracking, the
commanded lengths and rates the law used (position, m; velocity, m/s). The commanded
lengths follow formation/commanded_lengths; before any trajectory the controller holds
the lengths it first measured (or, with ``wait_for_plan``, sends nothing), after a trajectory
it holds its final lengths.
"""

from __future__ import annotations

import time

import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from .core import (
    LengthProfile, parse_length_trajectory, SingularGeometryError,
    TensionLaw, TETHER_NAMES, TrajectoryError,
)
from .ros_common import (
    Diagnostics, float_array, formation_from, FORMATION_SPECS, LENGTHS_TOPIC, measured_state,
    PLAN_QOS, seconds, STATE_TOPIC, StateMessageError, STREAM_QOS, TENSION_TOPIC,
)
from .ros_main import ManagedNode, run
from .ros_params import ParameterSet, ParamSpec

CONTROLLER_SPECS = FORMATION_SPECS + (
    ParamSpec('k1', 100.0, 'Eq. 22 length gain (u per unit of Lambda - Lambda_c)',
              'nondimensional', low=1e-6, high=1e6),
    ParamSpec('k2', 10.0, "Eq. 22 length-rate gain (u per unit of Lambda')",
              'nondimensional', low=0.0, high=1e6),
    ParamSpec('tension_min', 0.0, 'Lower tension limit (a tether cannot push)', 'm w^2 L',
              low=0.0, high=1e6),
    ParamSpec('tension_max', 1000.0, 'Upper tension limit', 'm w^2 L', low=0.0, high=1e9),
    ParamSpec('wait_for_plan', False,
              'Send no command before a commanded-length trajectory has arrived: a lockstep '
              'simulation holds its first state until then'),
    ParamSpec('state_timeout_s', 5.0,
              'Wall time without a state after which the controller reports STALE', 's',
              low=0.01, high=3600.0),
    ParamSpec('clock_lead_limit_s', 600.0,
              'A state stamped further than this ahead of /clock is not answered: either '
              '/clock is stale or the stamp is wrong (0: no check). Keep it above the '
              "simulator's control_period_s times the steps it takes per clock_period_s",
              's', low=0.0, high=1e9),
    ParamSpec('diagnostics_period_s', 1.0, 'Wall time between /diagnostics messages', 's',
              low=0.05, high=60.0),
)


def _limits_ordered(values: dict) -> str | None:
    if values['tension_max'] <= values['tension_min']:
        return (f'tension_max ({values["tension_max"]}) must exceed tension_min '
                f'({values["tension_min"]})')
    return None


class TensionControllerNode(ManagedNode):
    """Eq. 22 with the exact u0 at every measured state."""

    def __init__(self, **kwargs) -> None:
        super().__init__('tension_controller', **kwargs)
        self.params = ParameterSet(self, CONTROLLER_SPECS, on_change=self._on_params,
                                   cross_check=_limits_ordered)
        p = self.params.values()
        self.model, self.scaling = formation_from(p)
        self.closed = p['closed_formation']
        self.law = TensionLaw(self.model, p['k1'], p['k2'], p['tension_min'],
                              p['tension_max'], closed=self.closed)
        self.hold: np.ndarray | None = None
        self.profile: LengthProfile | None = None
        self.profile_start: float | None = None
        self.profile_pending_start = False
        self.last_state_time: float | None = None
        self.last_state_wall: float | None = None
        self.counts = {'commands': 0, 'rejected_states': 0, 'rejected_trajectories': 0,
                       'accepted_trajectories': 0, 'saturated_commands': 0,
                       'singular_states': 0, 'states_ahead_of_clock': 0}
        self.last_tensions = np.zeros(3)
        self.phase = 'holding'

        self.cmd_msg = JointState(name=list(TETHER_NAMES))
        self.cmd_pub = self.create_publisher(JointState, TENSION_TOPIC, STREAM_QOS)
        self.create_subscription(JointState, STATE_TOPIC, self._on_state, STREAM_QOS)
        self.create_subscription(JointTrajectory, LENGTHS_TOPIC, self._on_trajectory, PLAN_QOS)
        self.diagnostics = Diagnostics(self)
        self.params.report = self.diagnostics.error
        self.diagnostics.update_status('OK', 'waiting for the first state')
        self.create_timer(p['diagnostics_period_s'], self._on_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'Eq. 22 with k1 = {p["k1"]}, k2 = {p["k2"]}, tensions in '
            f'[{p["tension_min"]}, {p["tension_max"]}] x {self.scaling.tension_unit_n:.4g} N')

    # ------------------------------------------------------------------ references
    def _commanded(self, t: float) -> tuple[np.ndarray, np.ndarray, str]:
        """Commanded lengths and rates (nondimensional) at sim time ``t`` and the phase."""
        if self.profile is None or self.profile_start is None or t < self.profile_start:
            return self.hold.copy(), np.zeros(3), 'holding'
        lengths_m, rates_m_s = self.profile.sample(t - self.profile_start)
        lam_c = self.scaling.to_lambda(lengths_m)
        dlam_c = self.scaling.to_lambda_rate(rates_m_s)
        missing = ~np.isfinite(lam_c)
        lam_c[missing] = self.hold[missing]
        dlam_c[missing] = 0.0
        if t >= self.profile_start + self.profile.duration:
            return lam_c, np.zeros(3), 'station keeping'
        return lam_c, dlam_c, 'following'

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        points = [(seconds(p.time_from_start), list(p.positions), list(p.velocities))
                  for p in msg.points]
        required = TETHER_NAMES if self.closed else TETHER_NAMES[:2]
        try:
            profile = parse_length_trajectory(msg.joint_names, points, required)
        except TrajectoryError as exc:
            self.counts['rejected_trajectories'] += 1
            self.diagnostics.error(f'rejected commanded-length trajectory: {exc}')
            return
        start = seconds(msg.header.stamp)
        if self.profile is not None and self.last_state_time is not None:
            # The new trajectory starts from what is commanded now.
            self.hold, _, _ = self._commanded(self.last_state_time)
        self.profile = profile
        self.counts['accepted_trajectories'] += 1
        if start == 0.0:
            self.profile_pending_start = self.last_state_time is None
            self.profile_start = self.last_state_time
        else:
            self.profile_pending_start = False
            self.profile_start = start
        when = 'at the next state' if self.profile_start is None else \
            f'at {self.profile_start:.3f} s'
        self.get_logger().info(
            f'following {len(points)}-point commanded-length trajectory of '
            f'{profile.duration:.1f} s starting {when}')

    # ------------------------------------------------------------------ control
    def _on_state(self, msg: JointState) -> None:
        try:
            x, _, _ = measured_state(msg, self.scaling)
        except StateMessageError as exc:
            self.counts['rejected_states'] += 1
            self.diagnostics.error(f'rejected state: {exc}')
            return
        t = seconds(msg.header.stamp)
        if self._ahead_of_clock(t):
            return
        if self.last_state_time is not None and t < self.last_state_time:
            self.counts['rejected_states'] += 1
            self.diagnostics.error(
                f'rejected state stamped {t:.3f} s, older than the last one at '
                f'{self.last_state_time:.3f} s')
            return
        self.last_state_time, self.last_state_wall = t, time.monotonic()
        if self.hold is None:
            self.hold, _ = self.model.length_state(x)
            self.get_logger().info(
                f'holding the measured lengths {np.round(self.hold, 6).tolist()} L')
        if self.profile is None and self.params.value('wait_for_plan'):
            self.phase = 'waiting for a plan'
            return
        if self.profile_pending_start:
            self.profile_start, self.profile_pending_start = t, False
        lam_c, dlam_c, phase = self._commanded(t)
        try:
            out = self.law.evaluate(x, lam_c)
        except SingularGeometryError as exc:
            self.counts['singular_states'] += 1
            self.diagnostics.error(f'no command at {t:.3f} s: {exc}')
            return
        if np.any(out.saturated):
            self.counts['saturated_commands'] += 1
        self.last_tensions = out.tensions
        cmd = self.cmd_msg
        cmd.header.stamp = msg.header.stamp
        cmd.position = float_array(self.scaling.to_metres(lam_c))
        cmd.velocity = float_array(self.scaling.to_metres_per_second(dlam_c))
        cmd.effort = float_array(self.scaling.to_newtons(out.tensions))
        self.cmd_pub.publish(cmd)
        self.counts['commands'] += 1
        self.phase = phase

    def _ahead_of_clock(self, t: float) -> bool:
        """Refuse (and report) a state stamped too far ahead of the latest /clock."""
        limit = self.params.value('clock_lead_limit_s')
        if limit <= 0.0:
            return False
        now = self.get_clock().now().nanoseconds * 1e-9
        # Before the first /clock (sim time 0) there is nothing to compare with.
        if now <= 0.0 or t - now <= limit:
            return False
        self.counts['states_ahead_of_clock'] += 1
        self.diagnostics.error(
            f'rejected state stamped {t:.3f} s, {t - now:.3f} s ahead of /clock at '
            f'{now:.3f} s (clock_lead_limit_s {limit}): /clock is stale or the stamp wrong')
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
        else:
            self.diagnostics.update_status('OK', self.phase)
        self.diagnostics.values.update(self.counts)
        self.diagnostics.values.update({
            'k1': self.law.k1[0], 'k2': self.law.k2[0],
            'last_state_time_s': self.last_state_time if self.last_state_time else 0.0,
            'tensions_n': self.scaling.to_newtons(self.last_tensions),
            'trajectory_duration_s': self.profile.duration if self.profile else 0.0,
        })
        self.diagnostics.publish()

    def _on_params(self, changed: dict) -> None:
        values = self.params.values()
        self.law.set_gains(values['k1'], values['k2'])
        self.law.set_limits(values['tension_min'], values['tension_max'])
        self.get_logger().info(f'parameters changed: {changed}')


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run tether_formation tension_controller``."""
    raise SystemExit(run(TensionControllerNode, args))


if __name__ == '__main__':
    main()
