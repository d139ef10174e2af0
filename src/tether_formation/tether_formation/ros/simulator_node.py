"""``simulator``: integrates the formation, publishes /clock and its state, applies tensions.

Lockstep mode publishes the state at ``t_k`` and waits for the tension command stamped
``t_k`` before it integrates to ``t_k+1``; the run is deterministic whatever the load.
Free-running mode integrates one control period every ``control_period_s /
real_time_factor`` of wall time with the latest command held; once that command is older
than ``command_timeout_s`` of simulated time the run pauses until a command answers the
current state.

With any ``truth.*`` parameter set, the simulated world departs from the model
(:mod:`tether_formation.world.simulated_world`): tension scale, bias and noise, a
first-order tension lag, a dispersed start, and measurement noise on formation/state; the
true state then goes out on formation/true_state too. The simulator's ``masses_kg`` may
differ from the planner's and the controller's as well.

The rules for commands, pauses and resends are those of
:class:`tether_formation.world.run_protocol.RunProtocol`; this node keeps the timers and
the I/O. Each change of the run's state (and its end, with the reason and the final
state's stamp) goes out on the latched formation/run_status.
"""

from __future__ import annotations

import math
import time

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from .common import (
    CLOCK_TOPIC, Diagnostics, MARKERS_TOPIC, ORBITAL_FRAME, PLAN_QOS, reference_start,
    REFERENCE_TOPIC, RUN_STATUS_TOPIC, stamp, stamp_ns, STATE_TOPIC, StateMessageError,
    STREAM_QOS, tension_names_order, TENSION_TOPIC, timeline_from, TRUE_STATE_TOPIC,
)
from .joint_state_wire import CdrError, joint_state_from_cdr, JointStateLike, JointStateWire
from .node_main import exit_process, ManagedNode, run
from .params import ParameterSet
from ..dynamics.integrator import OrbitIntegrator, world_integrator
from ..dynamics.model import formation_from
from ..dynamics.safety import PhysicalLimits, state_violations, tension_violations
from ..dynamics.state import joint_arrays, JOINT_NAMES, state_from_boundary, TETHER_NAMES
from ..interface.param_schema import ConfigurationError
from ..interface.schemas.simulator import SIMULATOR_SPECS
from ..records.step_timeline import SIMULATOR_EVENTS
from ..world.run_protocol import EndReason, RunProtocol, RunState, RunStatus, Tick, Verdict
from ..world.simulated_world import SimulatedWorld, TruthSettings
from ..world.truth_model import MeasurementNoise

_ACTUATION = ('truth.tension_scale', 'truth.tension_bias_n', 'truth.tension_noise')


def _sigmas(values: dict, group: str) -> MeasurementNoise:
    """Return the SI deviations of one ``truth.<group>.*`` set of parameters."""
    return MeasurementNoise(
        angle_rad=math.radians(values[f'truth.{group}.angle_deg']),
        rate_rad_s=math.radians(values[f'truth.{group}.rate_deg_s']),
        length_m=values[f'truth.{group}.length_m'],
        length_rate_m_s=values[f'truth.{group}.length_rate_m_s'])


def truth_settings(values: dict) -> TruthSettings:
    """Return the truth model given by the simulator's ``truth.*`` parameter values."""
    return TruthSettings(
        tension_scale=tuple(values['truth.tension_scale']),
        tension_bias_n=tuple(values['truth.tension_bias_n']),
        tension_noise=values['truth.tension_noise'],
        tension_lag_s=tuple(values['truth.tension_lag_s']),
        noise=_sigmas(values, 'noise'), initial_sigma=_sigmas(values, 'initial_sigma'),
        seed=values['truth.seed'])


# Longest wall time the simulator waits after the end for its subscribers to acknowledge
# the final state, status and diagnostics, s.
EXIT_LINGER_S = 1.0


class SimulatorNode(ManagedNode):
    """The formation simulator; all physics comes from :mod:`tether_formation`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('simulator', **kwargs)
        self.params = ParameterSet(self, SIMULATOR_SPECS, on_change=self._on_params)
        p = self.params.values()
        self.model, self.scaling = formation_from(p)
        # The world: the model itself (the fast path), or its truth model; either on a
        # circular or an eccentric orbit.
        self.world: SimulatedWorld | None = None
        self.start_true_anomaly = math.radians(p['orbit.start_true_anomaly_deg'])
        settings = truth_settings(p)
        if settings.is_model:
            self.integrator = world_integrator(
                self.model, p['orbit.eccentricity'], self.start_true_anomaly,
                p['integrator.rel_tol'], p['integrator.abs_tol'])
        else:
            try:
                self.world = SimulatedWorld(settings, self.model, self.scaling,
                                            p['integrator.rel_tol'], p['integrator.abs_tol'],
                                            p['orbit.eccentricity'], self.start_true_anomaly)
            except ValueError as exc:  # a combination the world does not model
                raise ConfigurationError(str(exc)) from exc
            self.integrator = self.world.integrator
        # The published (measured) state and its lengths; None: the true one.
        self.measured: tuple[np.ndarray, tuple[np.ndarray, np.ndarray]] | None = None
        self.limits = PhysicalLimits(
            p['limits.min_length'], math.radians(p['limits.fold_margin_deg']),
            p['closed_formation'])
        self.lockstep = p['mode'] == 'lockstep'
        period_ns = int(round(p['control_period_s'] * 1e9))
        self.dt = self.scaling.to_tau(period_ns * 1e-9)
        boundary = [p['initial.theta_rel_deg'], *p['initial.spin_rates'],
                    *p['initial.lengths'], *p['initial.length_rates']]
        self.x = state_from_boundary(boundary, math.radians(p['initial.theta_1_deg']))
        self.applied = np.zeros(3)
        self.from_plan = p['initial.source'] == 'plan'
        # The run states and the rules for commands, ticks and resends.
        self.protocol: RunProtocol[np.ndarray] = RunProtocol(
            self.lockstep, period_ns, int(round(p['start_time_s'] * 1e9)), self.from_plan,
            on_change=self._publish_run_status)
        self.rejected = 0  # malformed commands and plans (the protocol counts the rest)
        self.plan_end_ns: int | None = None
        self.halt_reason = ''
        self.next_marker_wall = 0.0
        self.next_clock_wall = 0.0
        self.next_progress = 0.1
        self.wall_run_start: float | None = None
        self.last_publish_wall = 0.0
        self.exit_after: float | None = None
        self.final_state_answered = False
        self._exit_code_pending = 0
        self.timeline = timeline_from(p, SIMULATOR_EVENTS)

        # States go as CDR bytes packed in place (rclpy's message conversions were a large
        # share of a lockstep step).
        self.state_wire = JointStateWire(JOINT_NAMES)
        self.effort = np.zeros(len(JOINT_NAMES))
        self.clock_pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, STREAM_QOS)
        self.state_pub = self.create_publisher(JointState, STATE_TOPIC, STREAM_QOS)
        # Whenever the world is not the model, its true state goes out as well.
        self.true_state_pub = None if self.world is None else self.create_publisher(
            JointState, TRUE_STATE_TOPIC, STREAM_QOS)
        self.marker_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, 10)
        self.markers = self._marker_array()
        # Latched: a recorder or supervisor that joins late still learns how the run ended.
        self.status_pub = self.create_publisher(Float64MultiArray, RUN_STATUS_TOPIC, PLAN_QOS)
        # Commands are taken as CDR bytes; the controller's layout is read in place, any
        # other by joint_state_from_cdr.
        self.command_wire = JointStateWire(TETHER_NAMES)
        self.create_subscription(JointState, TENSION_TOPIC, self._on_command_data, STREAM_QOS,
                                 raw=True)
        if self.from_plan or p['stop_after_plan']:
            self.create_subscription(JointTrajectory, REFERENCE_TOPIC, self._on_reference,
                                     PLAN_QOS)
        self.diagnostics = Diagnostics(self)
        self.params.report = self.diagnostics.error
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p['diagnostics_period_s'], self._on_diagnostics, clock=steady)
        # The watch resends unanswered states: check at least twice per resend period.
        self.create_timer(min(0.05, 0.5 * p['lockstep_resend_s']), self._on_watch,
                          clock=steady)
        self.free_timer = None
        if not self.lockstep:
            self.free_timer = self.create_timer(
                p['control_period_s'] / p['real_time_factor'], self._on_free_tick, clock=steady)

        self._publish_run_status(self.protocol.status())
        if not self.from_plan:
            self._start()
        end = f'{p["settle_orbits"]:g} orbits after the plan' if p['stop_after_plan'] else \
            f'{p["end_time_s"]} s'
        self.get_logger().info(
            f'{p["mode"]} run, control period {p["control_period_s"]} s '
            f'({self.dt:.4e} in tau), end {end}, orbit {self.scaling.orbit_period_s:.1f} s, '
            f'tension unit {self.scaling.tension_unit_n:.4g} N; '
            + ('the world is the model' if self.world is None else
               f'truth model on: {self._truth_summary()}') + '; waiting for '
            + ('the plan on formation/reference' if self.from_plan else 'tension commands'))

    def _truth_summary(self) -> str:
        s = self.world.settings
        parts = [f'{name} {value}' for name, value in (
            ('tension scale', [float(v) for v in s.tension_scale]),
            ('bias N', [float(v) for v in s.tension_bias_n]),
            ('tension noise', s.tension_noise),
            ('lag s', [float(v) for v in s.tension_lag_s]))
            if np.any(np.asarray(value) != 0.0)]
        if not s.noise.is_exact:
            parts.append('measurement noise (formation/true_state has the truth)')
        if not s.initial_sigma.is_exact:
            parts.append('dispersed start')
        return ', '.join(parts) + f', seed {s.seed}'

    def _measure(self) -> None:
        """Draw the measurement of the current state (once per state: resends repeat it)."""
        if self.world is not None and self.world.noisy:
            x = self.world.measure(self.x)
            self.measured = (x, self.model.length_state(x))

    def _start(self) -> None:
        """Check the initial state and publish it once the listeners are there."""
        if self.world is not None:
            self.x = self.world.start(self.x)
        self.lengths = self.model.length_state(self.x)
        self._measure()
        initial = state_violations(self.model, self.x, self.limits)
        if initial:
            self._halt('initial state inadmissible: ' + '; '.join(initial),
                       EndReason.INITIAL_STATE)
        elif self._listeners_ready():
            self._publish_state()

    def _on_reference(self, msg: JointTrajectory) -> None:
        try:
            x0, duration_s, start_s = reference_start(msg, self.scaling)
        except StateMessageError as exc:
            self.rejected += 1
            self.diagnostics.error(f'rejected plan on formation/reference: {exc}',
                                   kind='plan')
            return
        if self.run_state.ended:
            return
        # A plan stamped zero starts with the run (or now, if the run is under way).
        start_ns = int(round(start_s * 1e9)) if start_s > 0.0 else self.time_ns
        if self.params.value('stop_after_plan'):
            settle_ns = int(round(self.params.value('settle_orbits')
                                  * self.scaling.orbit_period_s * 1e9))
            self.plan_end_ns = start_ns + int(round(duration_s * 1e9)) + settle_ns
            self.get_logger().info(
                f'plan of {duration_s:.1f} s starting at {start_ns * 1e-9:.3f} s; the run '
                f'ends at {self.plan_end_ns * 1e-9:.3f} s')
        if self.run_state == RunState.WAITING_FOR_PLAN:
            self.x = x0
            self.protocol.plan_arrived(start_ns if start_s > 0.0 else None)
            self.get_logger().info(
                f'initial state from the plan: {np.round(x0, 6).tolist()}')
            self._start()

    # ------------------------------------------------------------------ time and output
    @property
    def time_ns(self) -> int:
        """Simulated time of the current state, ns."""
        return self.protocol.time_ns

    @property
    def epoch_ns(self) -> int:
        """Simulated time of the first state, ns."""
        return self.protocol.epoch_ns

    @property
    def step_index(self) -> int:
        """Integration steps taken."""
        return self.protocol.step_index

    @property
    def run_state(self) -> RunState:
        """State of the run."""
        return self.protocol.state

    @property
    def counts(self) -> dict[str, int]:
        """Counters of refused commands, resends, late steps and timeouts."""
        return {'rejected': self.rejected, **self.protocol.counts}

    def _publish_run_status(self, status: RunStatus) -> None:
        labels, values = status.labelled_values()
        msg = Float64MultiArray(data=values)
        msg.layout.dim = [MultiArrayDimension(label=label, size=1, stride=1)
                          for label in labels]
        self.status_pub.publish(msg)

    def _end_ns(self) -> int:
        if self.params.value('stop_after_plan'):
            return -1 if self.plan_end_ns is None else self.plan_end_ns
        end = self.params.value('end_time_s')
        return int(round(end * 1e9)) if end > 0.0 else -1

    def _publish_state(self) -> None:
        if self.timeline is not None:
            self.timeline.mark(1, self.time_ns)
        sec, nanosec = divmod(self.time_ns, 1_000_000_000)
        now = time.monotonic()
        final = self.run_state.ended
        position, velocity = joint_arrays(self.x, self.model, self.scaling, self.lengths)
        self.effort[2:] = self.scaling.to_newtons(self.applied)
        truth = self.state_wire.encode(sec, nanosec, position, velocity, self.effort)
        if self.measured is not None:
            position, velocity = joint_arrays(self.measured[0], self.model, self.scaling,
                                              self.measured[1])
            self.state_pub.publish(
                self.state_wire.encode(sec, nanosec, position, velocity, self.effort))
        else:
            self.state_pub.publish(truth)
        if self.true_state_pub is not None:
            self.true_state_pub.publish(truth)
        if self.timeline is not None:
            self.timeline.mark(2, self.time_ns)
        # /clock after the state: a use_sim_time controller then answers the state before
        # it handles the clock (measured: a /clock ahead of its state delayed that state's
        # delivery by some 200 us). As a message, not bytes: bytes published on /clock
        # reached only some readers (none of a test's, in CI), most likely because Fast
        # DDS shares the samples of a fixed-size type such as Clock through shared memory.
        if now >= self.next_clock_wall or final:
            self.clock_pub.publish(ClockMsg(clock=Time(sec=sec, nanosec=nanosec)))
            self.next_clock_wall = now + self.params.value('clock_period_s')
        self.last_publish_wall = now
        if now >= self.next_marker_wall or final:
            self._publish_markers(Time(sec=sec, nanosec=nanosec))
            self.next_marker_wall = now + self.params.value('marker_period_s')

    def _marker_array(self) -> MarkerArray:
        """Build the formation/satellites message once; each publish moves its points."""
        size = 0.03 * self.scaling.reference_length_m
        markers = MarkerArray()
        colours = ((0.9, 0.2, 0.2), (0.2, 0.8, 0.2), (0.2, 0.4, 0.9))
        for j in range(3):
            m = Marker(ns='satellites', id=j, type=Marker.SPHERE, action=Marker.ADD)
            m.header.frame_id = ORBITAL_FRAME
            m.pose.orientation.w = 1.0
            m.scale.x = m.scale.y = m.scale.z = size
            m.color.r, m.color.g, m.color.b = colours[j]
            m.color.a = 1.0
            markers.markers.append(m)
        lines = Marker(ns='tethers', id=0, type=Marker.LINE_LIST, action=Marker.ADD)
        lines.header.frame_id = ORBITAL_FRAME
        lines.pose.orientation.w = 1.0
        lines.scale.x = 0.2 * size
        lines.color.r = lines.color.g = lines.color.b = lines.color.a = 1.0
        pairs = ((0, 1), (1, 2), (2, 0)) if self.limits.closed else ((0, 1), (1, 2))
        lines.points = [Point() for _ in range(2 * len(pairs))]
        markers.markers.append(lines)
        # Where each satellite appears: its sphere's position, then its tether ends.
        self._marker_points = [[m.pose.position] for m in markers.markers[:3]]
        for k, (a, b) in enumerate(pairs):
            self._marker_points[a].append(lines.points[2 * k])
            self._marker_points[b].append(lines.points[2 * k + 1])
        return markers

    def _publish_markers(self, t: Time) -> None:
        r, _ = self.model.positions(self.x)
        r_m = self.scaling.to_metres(np.asarray(r))
        for j, points in enumerate(self._marker_points):
            x, y = float(r_m[j, 0]), float(r_m[j, 1])
            for point in points:
                point.x, point.y = x, y
        for m in self.markers.markers:
            m.header.stamp = t
        self.marker_pub.publish(self.markers)

    # ------------------------------------------------------------------ commands
    def _parse_command(self, msg: JointStateLike) -> np.ndarray | None:
        """Nondimensional tensions of a command, or None (counted and reported)."""
        try:
            order = tension_names_order(msg.name)
        except ValueError as exc:
            self._reject_command(str(exc))
            return None
        if len(msg.effort) != 3:
            self._reject_command(f'expected 3 efforts, got {len(msg.effort)}')
            return None
        effort = np.empty(3)
        effort[order] = msg.effort
        return self._parse_efforts(effort)

    def _parse_efforts(self, effort: np.ndarray) -> np.ndarray | None:
        """Nondimensional tensions of three efforts in tether order, or None."""
        if not np.isfinite(effort).all():
            self._reject_command(f'NaN or Inf in efforts {effort.tolist()}')
            return None
        return self.scaling.to_u(effort)

    def _on_command_data(self, data: bytes) -> None:
        """Take a command given as CDR bytes (the controller's own layout read in place)."""
        fields = self.command_wire.decode(data)
        if fields is None:
            try:
                msg = joint_state_from_cdr(data)
            except CdrError as exc:
                self._reject_command(str(exc))
                return
            self._on_command(msg)
            return
        sec, nanosec, _, _, effort = fields
        cmd_ns = sec * 1_000_000_000 + nanosec
        if self._command_arrived(cmd_ns):
            u = self._parse_efforts(effort)
            if u is not None:
                self._take(cmd_ns, u)

    def _on_command(self, msg: JointStateLike) -> None:
        """Take a command message (tether names in any order)."""
        cmd_ns = stamp_ns(msg.header.stamp)
        if self._command_arrived(cmd_ns):
            u = self._parse_command(msg)
            if u is not None:
                self._take(cmd_ns, u)

    def _command_arrived(self, cmd_ns: int) -> bool:
        """Whether the run takes commands now; after its end, note the final answer."""
        if self.timeline is not None:
            self.timeline.mark(0, cmd_ns)
        if self.protocol.accepting:
            return True
        if self.run_state.ended and self.exit_after is not None and cmd_ns == self.time_ns:
            self.final_state_answered = True  # the final state was delivered
            self._on_watch()
        return False

    def _reject_command(self, reason: str) -> None:
        self.rejected += 1
        self.diagnostics.error(f'rejected tension command: {reason}', kind='malformed')

    def _take(self, cmd_ns: int, u: np.ndarray) -> None:
        """Apply the rules of the run to a well-formed command stamped ``cmd_ns``."""
        verdict = self.protocol.classify(cmd_ns)
        if verdict == Verdict.FUTURE:
            self.diagnostics.error(
                f'rejected tension command stamped {cmd_ns * 1e-9:.3f} s, after the '
                f'current state at {self.time_ns * 1e-9:.3f} s', kind='future')
        if verdict != Verdict.ACCEPTED:
            return  # stale and duplicate commands are only counted
        push = tension_violations(u)
        if push:
            self._halt('; '.join(push), EndReason.TENSION_VIOLATION)
            return
        was = self.run_state
        entered, step = self.protocol.accept(cmd_ns, u)
        if entered == RunState.RUNNING and was == RunState.WAITING:
            self.wall_run_start = time.monotonic()
        elif entered == RunState.RUNNING:
            self.get_logger().info(f'command at {cmd_ns * 1e-9:.3f} s: the run goes on')
        if step:
            self._advance(u)

    def _on_free_tick(self) -> None:
        timeout_ns = int(round(self.params.value('command_timeout_s') * 1e9))
        tick = self.protocol.tick(timeout_ns)
        if tick == Tick.PAUSE:
            self.diagnostics.error(
                f'command timeout: the latest command answers '
                f'{self.protocol.command_age_ns * 1e-9:.3f} s ago (command_timeout_s '
                f'{timeout_ns * 1e-9}); paused at {self.time_ns * 1e-9:.3f} s until a '
                'command answers this state', kind='timeout')
        elif tick == Tick.STEP:
            self._advance(self.protocol.held)
        elif tick == Tick.REPEAT and self._listeners_ready():
            self._publish_state()  # time stands still until the first command

    # ------------------------------------------------------------------ integration
    def _advance(self, u: np.ndarray) -> None:
        stepper = self.integrator if self.world is None else self.world
        try:
            x_next, lam, dlam = stepper.step_observed(self.x, u, self.dt)
        except RuntimeError as exc:
            self._halt(f'integration failed: {exc}', EndReason.INTEGRATION_FAILED)
            return
        self.x, self.lengths = x_next, (lam, dlam)
        if self.world is None:
            self.applied = np.asarray(u, dtype=float).copy()
        else:
            self.applied = self.world.applied.copy()
            self._measure()
        self.protocol.stepped()
        violations = state_violations(self.model, self.x, self.limits, lam)
        end_ns = self._end_ns()
        if violations:
            self._halt('; '.join(violations), EndReason.STATE_VIOLATION)
            return
        finished = self.protocol.finish_if_due(
            end_ns, EndReason.PLAN_END if self.params.value('stop_after_plan')
            else EndReason.END_TIME)
        self._report_progress(end_ns)
        self._publish_state()
        if finished:
            wall = time.monotonic() - (self.wall_run_start or time.monotonic())
            rate = self.step_index / wall if wall > 0.0 else 0.0
            self._finish(0, f'run complete at {self.time_ns * 1e-9:.3f} s: '
                            f'{self.step_index} steps in {wall:.3f} s wall ({rate:.1f} steps/s)')

    def _report_progress(self, end_ns: int) -> None:
        if end_ns <= self.epoch_ns:
            return
        elapsed_ns = self.time_ns - self.epoch_ns
        fraction = elapsed_ns / (end_ns - self.epoch_ns)
        if fraction >= self.next_progress or self.run_state == RunState.FINISHED:
            orbits = elapsed_ns * 1e-9 / self.scaling.orbit_period_s
            total = (end_ns - self.epoch_ns) * 1e-9 / self.scaling.orbit_period_s
            self.get_logger().info(
                f'simulated {orbits:.3f} of {total:.3f} orbits ({100.0 * fraction:.0f} %), '
                f'{self.step_index} steps')
            while self.next_progress <= fraction:
                self.next_progress += 0.1

    def _halt(self, reason: str, why: EndReason) -> None:
        self.halt_reason = reason
        self.protocol.halt(why)
        self.diagnostics.error(f'run stopped at {self.time_ns * 1e-9:.3f} s: {reason}')
        self._publish_state()
        self._finish(1, f'halted: {reason}')

    def _finish(self, code: int, message: str) -> None:
        self.diagnostics.update_status('OK' if code == 0 else 'ERROR', message)
        self._on_diagnostics()
        if code == 0:
            self.get_logger().info(message)
        if self.params.value('shutdown_at_end'):
            # Linger until every subscriber has the final state, status and diagnostics
            # (acknowledged), for at most EXIT_LINGER_S.
            self.exit_after = time.monotonic() + EXIT_LINGER_S
            self._exit_code_pending = code
            self._on_watch()

    # ------------------------------------------------------------------ timers
    def _on_watch(self) -> None:
        if self.exit_after is not None:
            if time.monotonic() >= self.exit_after or self._all_acknowledged():
                self.request_exit(self._exit_code_pending)
            return
        if self.protocol.resend_due(time.monotonic() - self.last_publish_wall,
                                    self.params.value('lockstep_resend_s'),
                                    self._listeners_ready()):
            self._publish_state()

    def _all_acknowledged(self) -> bool:
        """Whether the subscribers have all the final messages.

        DDS acknowledges the state stream only at its next heartbeat, seconds later; the
        controller's answer to the final state shows sooner that it was delivered (to
        every reader at once, as each state is).
        """
        now = Duration(seconds=0)
        return (self.final_state_answered or self.state_pub.wait_for_all_acked(now)) and all(
            pub.wait_for_all_acked(now)
            for pub in (self.status_pub, self.clock_pub, self.diagnostics.publisher))

    def _listeners_ready(self) -> bool:
        return (self.state_pub.get_subscription_count()
                >= self.params.value('start_after_subscribers')
                and self.status_pub.get_subscription_count()
                >= self.params.value('start_after_status_subscribers'))

    def _on_diagnostics(self) -> None:
        if self.run_state == RunState.WAITING_FOR_PLAN:
            self.diagnostics.update_status('OK', 'waiting for the plan on formation/reference')
        elif self.run_state == RunState.WAITING and not self._listeners_ready():
            self.diagnostics.update_status(
                'OK', f'waiting for {self.params.value("start_after_subscribers")} '
                f'subscribers of formation/state ({self.state_pub.get_subscription_count()}) '
                f'and {self.params.value("start_after_status_subscribers")} of '
                f'formation/run_status ({self.status_pub.get_subscription_count()})')
        elif self.run_state == RunState.WAITING:
            self.diagnostics.update_status('OK', 'waiting for the first tension command')
        elif self.run_state == RunState.RUNNING:
            self.diagnostics.update_status('OK', 'running')
        elif self.run_state == RunState.PAUSED:
            self.diagnostics.update_status(
                'WARN', f'paused at {self.time_ns * 1e-9:.3f} s: command timeout')
        sim_s = self.time_ns * 1e-9
        elapsed_s = (self.time_ns - self.epoch_ns) * 1e-9
        wall = time.monotonic() - (self.wall_run_start or time.monotonic())
        counts = self.counts
        self.diagnostics.values.update({
            'run_state': self.run_state.value,
            'mode': 'lockstep' if self.lockstep else 'free_running',
            'sim_time_s': sim_s, 'steps': self.step_index,
            'orbits': elapsed_s / self.scaling.orbit_period_s,
            'achieved_real_time_factor': elapsed_s / wall if wall > 0.0 else 0.0,
            'rejected_commands': counts['rejected'],
            'stale_commands': counts['stale'],
            'duplicate_commands': counts['duplicate'],
            'future_commands': counts['future'],
            'state_resends': counts['resends'],
            'late_command_steps': counts['late_command_steps'],
            'command_timeouts': counts['command_timeouts'],
            'applied_tensions_n': self.scaling.to_newtons(self.applied),
            'truth_model': 'off' if self.world is None else self._truth_summary(),
            'halt_reason': self.halt_reason,
            'true_anomaly_deg': math.degrees(self._true_anomaly()) % 360.0,
        })
        self.diagnostics.publish(stamp(sim_s))

    def _true_anomaly(self) -> float:
        """Return the true anomaly of the centre of mass at the current state, rad."""
        if isinstance(self.integrator, OrbitIntegrator):
            return self.integrator.true_anomaly  # integrated with the state
        return self.start_true_anomaly + self.scaling.to_tau(
            (self.time_ns - self.epoch_ns) * 1e-9)

    def _on_params(self, changed: dict) -> None:
        if any(name in changed for name in _ACTUATION):
            p = self.params.values()
            if self.world is None:  # the model until now: from here on its truth model
                self.world = SimulatedWorld(truth_settings(p), self.model, self.scaling,
                                            p['integrator.rel_tol'], p['integrator.abs_tol'])
                self.integrator = self.world.integrator
            else:
                self.world.set_actuation(p['truth.tension_scale'], p['truth.tension_bias_n'],
                                         p['truth.tension_noise'])
        if 'real_time_factor' in changed and self.free_timer is not None:
            self.free_timer.cancel()
            self.destroy_timer(self.free_timer)
            self.free_timer = self.create_timer(
                self.params.value('control_period_s') / changed['real_time_factor'],
                self._on_free_tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'parameters changed: {changed}')

    def on_shutdown(self) -> None:
        """Write the step timeline, when one is kept."""
        if self.timeline is not None:
            self.timeline.save(self.params.value('timeline_file'))


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run tether_formation simulator``."""
    exit_process(run(SimulatorNode, args))


if __name__ == '__main__':
    main()
