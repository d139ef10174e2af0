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

Before each state it has integrated to, the simulator publishes on formation/held_command
the tensions it held over that step (the command it flew, stamped with the state that ends
the step): free-running, a command lost or late leaves an older one held, and the
controller's estimator reads the world correctly only with the command that acted.

The run (its world, state, rules for commands, pauses and resends, and its end) is
:class:`tether_formation.world.simulation_run.SimulationRun`; this node translates and
keeps the timers. Each change of the run's state (and its end, with the reason and the
final state's stamp) goes out on the latched formation/run_status.
"""

from __future__ import annotations

import time

from builtin_interfaces.msg import Time
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from .common import (
    CLOCK_TOPIC, Diagnostics, HELD_COMMAND_TOPIC, labelled_message, MARKERS_TOPIC, PLAN_QOS,
    reference_start,
    REFERENCE_TOPIC, RUN_STATUS_TOPIC, stamp, STATE_TOPIC, StateMessageError, STREAM_QOS,
    TENSION_TOPIC, timeline_from, TRUE_STATE_TOPIC,
)
from .formation_markers import FormationMarkers
from .joint_state_receive import CommandMessageError, read_command
from .joint_state_wire import JointStateWire
from .node_main import exit_process, ManagedNode, run
from .params import ParameterSet
from ..dynamics.model import formation_from
from ..dynamics.state import joint_arrays, JOINT_NAMES, TETHER_NAMES
from ..interface.param_schema import ConfigurationError
from ..records.step_timeline import SIMULATOR_EVENTS
from ..schemas.simulator import SIMULATOR_SPECS
from ..world.run_protocol import RunState, RunStatus
from ..world.simulation_run import RunListener, RunSettings, SimulationRun

_ACTUATION = ('truth.tension_scale', 'truth.tension_bias_n', 'truth.tension_noise')
_NS = 1_000_000_000
# The echo carries tensions alone: its lengths and rates are not part of it.
_NO_VALUES = np.full(len(TETHER_NAMES), np.nan)
# Longest wall time the simulator waits after the end for its subscribers to acknowledge
# the final state, status and diagnostics, s.
EXIT_LINGER_S = 1.0


class SimulatorNode(ManagedNode):
    """The formation simulator: parameters and messages in, the run's reports out."""

    def __init__(self, **kwargs) -> None:
        super().__init__('simulator', **kwargs)
        self.params = ParameterSet(self, SIMULATOR_SPECS, on_change=self._on_params)
        p = self.params.values()
        self.model, self.scaling = formation_from(p)
        listener = RunListener(self._publish_state, self._publish_run_status,
                               lambda line: self.get_logger().info(line),
                               lambda line, kind=None: self.diagnostics.error(line, kind=kind),
                               self._finish, self._listeners_ready)
        try:
            self.run = SimulationRun(RunSettings.from_parameters(p), self.model, self.scaling,
                                     listener)
        except ValueError as exc:  # a combination the world does not model
            raise ConfigurationError(str(exc)) from exc
        self._runtime(p)
        self.resend_s = p['lockstep_resend_s']
        self.awaited = (p['start_after_subscribers'], p['start_after_status_subscribers'])
        self.next_marker_wall = self.next_clock_wall = self.last_publish_wall = 0.0
        self.exit_after: float | None = None
        self._exit_code_pending = 0
        self.timeline = timeline_from(p, SIMULATOR_EVENTS)
        # States go as CDR bytes packed in place (rclpy's message conversions were a large
        # share of a lockstep step).
        self.state_wire = JointStateWire(JOINT_NAMES)
        self.effort = np.zeros(len(JOINT_NAMES))
        self.clock_pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, STREAM_QOS)
        self.state_pub = self.create_publisher(JointState, STATE_TOPIC, STREAM_QOS)
        # Whenever the world is not the model, its true state goes out as well.
        self.true_state_pub = None if self.run.world is None else self.create_publisher(
            JointState, TRUE_STATE_TOPIC, STREAM_QOS)
        # The echo of the command held over each step (tensions only: the other fields NaN),
        # which an estimator needs when commands are lost or late.
        self.echo_wire = JointStateWire(TETHER_NAMES)
        self.echo_pub = self.create_publisher(JointState, HELD_COMMAND_TOPIC, STREAM_QOS)
        self.echoed_step = 0
        self.marker_pub = self.create_publisher(MarkerArray, MARKERS_TOPIC, 10)
        self.markers = FormationMarkers(self.model, self.scaling,
                                        self.run.settings.limits.closed)
        # Latched: a recorder or supervisor that joins late still learns how the run ended.
        self.status_pub = self.create_publisher(Float64MultiArray, RUN_STATUS_TOPIC, PLAN_QOS)
        # Commands are taken as CDR bytes; the controller's layout is read in place, any
        # other by joint_state_from_cdr.
        self.command_wire = JointStateWire(TETHER_NAMES)
        self.create_subscription(JointState, TENSION_TOPIC, self._on_command_data, STREAM_QOS,
                                 raw=True)
        if self.run.settings.from_plan or p['stop_after_plan']:
            self.create_subscription(JointTrajectory, REFERENCE_TOPIC, self._on_reference,
                                     PLAN_QOS)
        self.diagnostics = Diagnostics(self)
        self.params.report = self.diagnostics.error
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p['diagnostics_period_s'], self._on_diagnostics, clock=steady)
        # The watch resends unanswered states: check at least twice per resend period.
        self.create_timer(min(0.05, 0.5 * self.resend_s), self._on_watch, clock=steady)
        self.free_timer = None if self.run.settings.lockstep else self.create_timer(
            p['control_period_s'] / p['real_time_factor'], self.run.tick, clock=steady)
        self.run.begin()
        end = f'{p["settle_orbits"]:g} orbits after the plan' if p['stop_after_plan'] else \
            f'{p["end_time_s"]} s'
        self.get_logger().info(
            f'{p["mode"]} run, control period {p["control_period_s"]} s '
            f'({self.run.dt:.4e} in tau), end {end}, orbit {self.scaling.orbit_period_s:.1f} '
            f's, tension unit {self.scaling.tension_unit_n:.4g} N; {self.run.describe()}')

    def _runtime(self, p: dict) -> None:
        """Hand the parameters that may change at run time to the run and the publishers."""
        self.run.configure(p)
        self.clock_period_s, self.marker_period_s = p['clock_period_s'], p['marker_period_s']

    def _on_reference(self, msg: JointTrajectory) -> None:
        try:
            x0, duration_s, start_s = reference_start(msg, self.scaling)
        except StateMessageError as exc:
            self.run.rejected += 1
            self.diagnostics.error(f'rejected plan on formation/reference: {exc}', kind='plan')
            return
        self.run.plan_arrived(x0, int(round(duration_s * 1e9)),
                              int(round(start_s * 1e9)) if start_s > 0.0 else None)

    # ------------------------------------------------------------------ output
    def _publish_run_status(self, status: RunStatus) -> None:
        self.status_pub.publish(labelled_message(*status.labelled_values()))

    def _publish_state(self) -> None:
        run = self.run
        if self.timeline is not None:
            self.timeline.mark(1, run.time_ns)
        sec, nanosec = divmod(run.time_ns, _NS)
        now = time.monotonic()
        final = run.state.ended
        if run.step_index != self.echoed_step and run.flown is not None:
            # Before the state it ends, so that a reader has the echo when the state comes.
            self.echoed_step = run.step_index
            self.echo_pub.publish(self.echo_wire.encode(
                sec, nanosec, _NO_VALUES, _NO_VALUES, self.scaling.to_newtons(run.flown)))
        position, velocity = joint_arrays(run.x, self.model, self.scaling, run.lengths)
        self.effort[2:] = self.scaling.to_newtons(run.applied)
        truth = self.state_wire.encode(sec, nanosec, position, velocity, self.effort)
        if run.measured is not None:  # the measured state goes out, the truth aside
            x_m, lengths_m = run.measured
            position, velocity = joint_arrays(x_m, self.model, self.scaling, lengths_m)
        self.state_pub.publish(truth if run.measured is None else self.state_wire.encode(
            sec, nanosec, position, velocity, self.effort))
        if self.true_state_pub is not None:
            self.true_state_pub.publish(truth)
        if self.timeline is not None:
            self.timeline.mark(2, run.time_ns)
        # /clock after the state: a use_sim_time controller then answers the state before
        # it handles the clock (measured: a /clock ahead of its state delayed that state's
        # delivery by some 200 us). As a message, not bytes: bytes published on /clock
        # reached only some readers (none of a test's, in CI), most likely because Fast
        # DDS shares the samples of a fixed-size type such as Clock through shared memory.
        if now >= self.next_clock_wall or final:
            self.clock_pub.publish(ClockMsg(clock=Time(sec=sec, nanosec=nanosec)))
            self.next_clock_wall = now + self.clock_period_s
        self.last_publish_wall = now
        if now >= self.next_marker_wall or final:
            elastic = None if run.world is None else run.world.elastic
            self.marker_pub.publish(self.markers.update(
                run.x, Time(sec=sec, nanosec=nanosec),
                None if elastic is None or elastic.spatial is None
                else elastic.satellites()[0]))
            self.next_marker_wall = now + self.marker_period_s

    # ------------------------------------------------------------------ commands
    def _on_command_data(self, data: bytes) -> None:
        """Take a command given as CDR bytes (the controller's own layout read in place)."""
        try:
            cmd = read_command(data, self.command_wire)
        except CommandMessageError as exc:
            self._reject_command(str(exc))
            return
        if self._arrived(cmd.stamp_ns):
            self.run.command(cmd.stamp_ns, self.scaling.to_u(cmd.effort))

    def _arrived(self, cmd_ns: int) -> bool:
        """Whether the run takes commands now; after its end, an answer to the final state."""
        if self.timeline is not None:
            self.timeline.mark(0, cmd_ns)
        if self.run.arrived(cmd_ns):
            return True
        if self.run.final_answered and self.exit_after is not None:
            self._on_watch()  # the final state was delivered
        return False

    def _reject_command(self, reason: str) -> None:
        self.run.rejected += 1
        self.diagnostics.error(f'rejected tension command: {reason}', kind='malformed')

    # ------------------------------------------------------------------ end and timers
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

    def _on_watch(self) -> None:
        if self.exit_after is not None:
            if time.monotonic() >= self.exit_after or self._all_acknowledged():
                self.request_exit(self._exit_code_pending)
            return
        if self.run.resend_due(time.monotonic() - self.last_publish_wall, self.resend_s):
            self._publish_state()

    def _all_acknowledged(self) -> bool:
        """Whether the subscribers have all the final messages (the state: or its answer).

        DDS acknowledges states only at its next heartbeat, seconds later; the controller's
        answer to the final state shows sooner that it reached every reader.
        """
        now = Duration(seconds=0)
        return (self.run.final_answered or self.state_pub.wait_for_all_acked(now)) and all(
            pub.wait_for_all_acked(now)
            for pub in (self.status_pub, self.clock_pub, self.diagnostics.publisher))

    def _listeners_ready(self) -> bool:
        return (self.state_pub.get_subscription_count() >= self.awaited[0]
                and self.status_pub.get_subscription_count() >= self.awaited[1])

    def _on_diagnostics(self) -> None:
        if self.run.state == RunState.WAITING and not self._listeners_ready():
            self.diagnostics.update_status(
                'OK', f'waiting for {self.awaited[0]} subscribers of formation/state '
                f'({self.state_pub.get_subscription_count()}) and {self.awaited[1]} of '
                f'formation/run_status ({self.status_pub.get_subscription_count()})')
        elif (summary := self.run.summary()) is not None:
            self.diagnostics.update_status(*summary)
        self.diagnostics.values.update(self.run.report())
        self.diagnostics.publish(stamp(self.run.time_ns * 1e-9))

    def _on_params(self, changed: dict) -> None:
        p = self.params.values()
        self._runtime(p)
        if any(name in changed for name in _ACTUATION):
            self.run.set_actuation(p['truth.tension_scale'], p['truth.tension_bias_n'],
                                   p['truth.tension_noise'])
        if 'real_time_factor' in changed and self.free_timer is not None:
            self.free_timer.timer_period_ns = int(
                p['control_period_s'] / p['real_time_factor'] * 1e9)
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
