"""``recorder``: records a run into a rosbag2 bag and writes its summary when it stops.

Records the formation topics, /clock and /diagnostics into ``<output_dir>/bag`` (MCAP
storage, the bytes as DDS delivered them). When the simulator publishes
formation/true_state (its truth model is on), the summary's final state, length errors and
ranges are those of the true state, the measured ones go under ``measured``, and
``errors_from`` names the source. It also matches each formation/tension_cmd
with the state it answers and, on shutdown (Ctrl-C, SIGTERM or the end of the
simulator's run), closes the bag and writes ``<output_dir>/summary.json``.

The end of the run comes on formation/run_status (typed and latched, not parsed out of
/diagnostics): the recorder then waits, for at most FINAL_STATE_WAIT_S, for the final
state it names and for one more report of every node that reported lately, so that
node_reports in the summary holds each node's counts at the end (see RunEnd).

The controller's world estimate (formation/world_estimate, when its estimator is on) is
recorded too; the last one received goes into the summary as ``estimate``, by label.
"""

from __future__ import annotations

import os
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from .common import (
    CLOCK_TOPIC, Diagnostics, DIAGNOSTICS_TOPIC, ESTIMATE_READER_QOS, ESTIMATE_TOPIC,
    HELD_COMMAND_TOPIC, LENGTHS_TOPIC, LEVELS, MARKERS_TOPIC, PLAN_INFO_TOPIC, PLAN_QOS,
    REFERENCE_TOPIC, RUN_STATUS_TOPIC, STATE_TOPIC, STREAM_QOS, TENSION_TOPIC, TRUE_STATE_TOPIC,
)
from .joint_state_receive import CommandMessageError, read_command, read_state, StateMessageError
from .joint_state_wire import JointStateWire
from .node_main import exit_process, ManagedNode, run
from .params import ParameterSet
from ..dynamics.scaling import Scaling
from ..dynamics.state import JOINT_NAMES, state_from_joint_arrays, TETHER_NAMES
from ..interface.param_schema import ConfigurationError
from ..records.bag_file import BagTopic, BagWriter
from ..records.json_file import write_json
from ..records.run_end import RunEnd
from ..records.run_record import RunRecord
from ..records.world_estimate import labelled_estimate
from ..schemas.recorder import RECORDER_SPECS

# Deep queue: the recorder must not drop states when it falls briefly behind.
RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                        reliability=ReliabilityPolicy.RELIABLE)
_OTHER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# topic, message class, subscription QoS, offered QoS stored in the bag
_RECORDED = (
    (STATE_TOPIC, JointState, RECORD_QOS, STREAM_QOS),
    (TRUE_STATE_TOPIC, JointState, RECORD_QOS, STREAM_QOS),
    (TENSION_TOPIC, JointState, RECORD_QOS, STREAM_QOS),
    (HELD_COMMAND_TOPIC, JointState, RECORD_QOS, STREAM_QOS),
    (LENGTHS_TOPIC, JointTrajectory, PLAN_QOS, PLAN_QOS),
    (REFERENCE_TOPIC, JointTrajectory, PLAN_QOS, PLAN_QOS),
    (PLAN_INFO_TOPIC, Float64MultiArray, PLAN_QOS, PLAN_QOS),
    (RUN_STATUS_TOPIC, Float64MultiArray, PLAN_QOS, PLAN_QOS),
    (ESTIMATE_TOPIC, Float64MultiArray, ESTIMATE_READER_QOS, PLAN_QOS),
    (MARKERS_TOPIC, MarkerArray, _OTHER_QOS, _OTHER_QOS),
    (CLOCK_TOPIC, ClockMsg, RECORD_QOS, STREAM_QOS),
    (DIAGNOSTICS_TOPIC, DiagnosticArray, _OTHER_QOS, _OTHER_QOS),
)

# What the summary takes from the true state when the simulator publishes it.
_TRUTH_KEYS = ('final_state', 'max_length_error', 'lengths', 'spin_rates', 'tensions')


def _level(level) -> int:
    # diagnostic_msgs levels are a byte, which rclpy gives as bytes.
    return level[0] if isinstance(level, bytes) else int(level)


_LEVEL_NAMES = {_level(value): name for name, value in LEVELS.items()}


def _msgtype(cls) -> str:
    module = cls.__module__.split('.')  # e.g. sensor_msgs.msg._joint_state
    return f'{module[0]}/msg/{cls.__name__}'


def _bag_topic(name: str, cls, offered: QoSProfile) -> BagTopic:
    return BagTopic(name, _msgtype(cls),
                    reliable=offered.reliability == ReliabilityPolicy.RELIABLE,
                    transient_local=offered.durability == DurabilityPolicy.TRANSIENT_LOCAL,
                    depth=offered.depth)


class RecorderNode(ManagedNode):
    """Collects a run into a :class:`RunRecord` and writes its summary."""

    def __init__(self, **kwargs) -> None:
        super().__init__('recorder', **kwargs)
        self.params = ParameterSet(self, RECORDER_SPECS)
        p = self.params.values()
        self.scaling = Scaling.from_parameters(p)
        self.record = RunRecord()
        self.truth = RunRecord()  # formation/true_state, when the simulator sends it
        self.end = RunEnd(p['simulator_name'], self.get_fully_qualified_name())
        self.written = False
        self.estimate: dict[str, float] | None = None  # the last formation/world_estimate
        self.bag: BagWriter | None = None
        self.bag_error = ''
        if p['bag.enabled']:
            self.bag = self._open_bag(p['bag.path'] or os.path.join(p['output_dir'], 'bag'))
        # States and commands of the simulator's and the controller's layout are read from
        # their bytes in place (see JointStateWire); anything else is read by read_state
        # and read_command.
        self.state_wire = JointStateWire(JOINT_NAMES)
        self.command_wire = JointStateWire(TETHER_NAMES)
        handlers = {TENSION_TOPIC: self._on_command_data,
                    TRUE_STATE_TOPIC: self._on_true_state_data,
                    DIAGNOSTICS_TOPIC: self._typed(DiagnosticArray, self._on_diagnostics),
                    RUN_STATUS_TOPIC: self._typed(Float64MultiArray, self._on_run_status),
                    ESTIMATE_TOPIC: self._typed(Float64MultiArray, self._on_estimate)}
        # Raw subscriptions: the bag gets the CDR bytes as they arrived; only what the
        # summary needs is deserialised. formation/state may have to wait (see below).
        self._state_subscribed = False
        for topic, cls, qos, _ in _RECORDED:
            if topic != STATE_TOPIC:
                self._subscribe(topic, cls, qos, handlers.get(topic))
        self.diagnostics = Diagnostics(self)
        self.params.report = self.diagnostics.error
        self.diagnostics.update_status('OK', 'recording')
        self._subscribe_to_states_when_ready()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self.create_timer(0.05, self._check_stop, clock=steady)

    def _subscribe(self, topic: str, cls, qos: QoSProfile, handler) -> None:
        name = self.resolve_topic_name(topic)
        self.create_subscription(cls, topic, self._recorder(name, cls, handler), qos, raw=True)

    def _subscribe_to_states_when_ready(self) -> None:
        # A lockstep simulator starts once its listeners subscribe to formation/state: by
        # then the controller's command publisher must reach this recorder too, or the
        # first commands go unrecorded (seen as 155 lost steps on a loaded machine).
        if self._state_subscribed:
            return
        wanted = self.params.value('start_after_command_publishers')
        if self.count_publishers(self.resolve_topic_name(TENSION_TOPIC)) < wanted:
            self.diagnostics.update_status(
                'OK', f'waiting for {wanted} formation/tension_cmd publishers before '
                'subscribing to formation/state')
            return
        self._subscribe(STATE_TOPIC, JointState, RECORD_QOS, self._on_state_data)
        self._state_subscribed = True
        self.diagnostics.update_status('OK', 'recording')

    def _open_bag(self, path: str) -> BagWriter:
        topics = [_bag_topic(self.resolve_topic_name(topic), cls, offered)
                  for topic, cls, _, offered in _RECORDED]
        try:
            return BagWriter(path, topics)
        except (FileExistsError, OSError) as exc:
            raise ConfigurationError(f'bag.path: cannot record: {exc}') from exc

    def _typed(self, cls, handler):
        """Return a handler of CDR bytes that deserialises them for ``handler``."""
        def on_data(data: bytes) -> None:
            try:
                msg = deserialize_message(data, cls)
            except RuntimeError as exc:  # bytes of no such message (rclpy's RMWError)
                self.diagnostics.error(f'ignored a {cls.__name__} that cannot be read: '
                                       f'{str(exc).splitlines()[0]}', kind='unreadable')
                return
            handler(msg)
        return on_data

    def _recorder(self, name: str, cls, handler):
        def on_message(data: bytes) -> None:
            if self.bag is not None and not self.bag.closed and not self.bag_error:
                try:
                    self.bag.write(name, time.time_ns(), data)
                except (OSError, ValueError) as exc:
                    # A full disk, say: keep the summary going, say what the bag lacks.
                    self.bag_error = f'bag write failed on {name}, recording stopped: {exc}'
                    self.diagnostics.error(self.bag_error)
            if handler is not None:
                handler(data)
        return on_message

    def _on_true_state_data(self, data: bytes) -> None:
        self._on_state_data(data, self.truth)

    def _on_state_data(self, data: bytes, record: RunRecord | None = None) -> None:
        try:
            state = read_state(data, self.state_wire)
        except StateMessageError as exc:
            self.diagnostics.error(f'ignored state: {exc}', kind='state')
            return
        s = self.scaling
        (self.record if record is None else record).add_state(
            state.stamp_ns, state_from_joint_arrays(state.position, state.velocity, s),
            s.to_lambda(state.position[2:5]), s.to_lambda_rate(state.velocity[2:5]),
            s.to_u(state.effort), time.monotonic())

    def _on_command_data(self, data: bytes) -> None:
        try:
            command = read_command(data, self.command_wire)
        except CommandMessageError:
            return  # the simulator reports bad commands; the summary skips them
        if command.position is None:
            return
        lam_c = self.scaling.to_lambda(command.position)
        self.record.add_command(command.stamp_ns, lam_c)
        self.truth.add_command(command.stamp_ns, lam_c)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for status in msg.status:
            self.end.on_report(status.name,
                               _LEVEL_NAMES.get(_level(status.level), str(status.level)),
                               status.message, {kv.key: kv.value for kv in status.values},
                               now)

    def _on_run_status(self, msg: Float64MultiArray) -> None:
        try:
            self.end.on_run_status([d.label for d in msg.layout.dim], list(msg.data),
                                   time.monotonic(),
                                   self.params.value('stop_with_simulator'))
        except ValueError as exc:
            self.diagnostics.error(f'rejected run_status: {exc}', kind='run_status')

    def _on_estimate(self, msg: Float64MultiArray) -> None:
        try:
            self.estimate = labelled_estimate([d.label for d in msg.layout.dim],
                                              list(msg.data))
        except ValueError as exc:
            self.diagnostics.error(f'rejected world_estimate: {exc}', kind='world_estimate')

    def _check_stop(self) -> None:
        self._subscribe_to_states_when_ready()
        # Stop once the simulator's final state and the last reports are in, or after a
        # bounded wait for them.
        stop = self.end.stop(self.record, self.truth, time.monotonic())
        if stop is None:
            return
        if stop.final_state_missing:
            self.diagnostics.error("the simulator's final state never arrived")
        elif stop.unreported:
            self.get_logger().warning(
                'no report after the end from ' + ', '.join(stop.unreported)
                + ': their node_reports in summary.json may miss the last counts')
        self.request_exit(0)

    def _publish_diagnostics(self) -> None:
        if self.bag_error:
            self.diagnostics.update_status('ERROR', self.bag_error)
        self.diagnostics.values.update({'states': self.record.states,
                                        'commands': self.record.commands})
        self.diagnostics.publish()

    def write_summary(self) -> str:
        """Write summary.json now; returns its path."""
        out_dir = self.params.value('output_dir')
        os.makedirs(out_dir, exist_ok=True)
        summary = self.record.summary()
        summary['states_recorded'] = summary.pop('states')
        if self.truth.states:
            # The errors of the run are those of the truth; the noisy state is kept aside.
            truth = self.truth.summary()
            summary['measured'] = {k: summary[k] for k in _TRUTH_KEYS if k in summary}
            summary.update({k: truth[k] for k in _TRUTH_KEYS if k in truth})
            summary['true_states_recorded'] = truth['states']
            summary['errors_from'] = TRUE_STATE_TOPIC
        else:
            summary['errors_from'] = STATE_TOPIC
        summary.update(self.end.summary())
        if self.estimate is not None:
            summary['estimate'] = dict(self.estimate)
        if self.bag is not None:
            summary['bag'] = {'path': os.path.abspath(self.bag.path), 'storage': 'mcap',
                              'messages': dict(self.bag.counts), 'error': self.bag_error}
        # The last word of every node, counters of rejected, lost and resent messages too.
        summary['node_reports'] = dict(sorted(self.end.reports.items()))
        summary['units'] = {
            'lengths': 'L', 'length_rates': 'w L', 'spin_rates': 'rev/orbit (w)',
            'tensions': 'm w^2 L', 'reference_length_m': self.scaling.reference_length_m,
            'orbit_rate_rad_s': self.scaling.rate, 'tension_unit_n': self.scaling.tension_unit_n,
            'tethers': list(TETHER_NAMES)}
        path = write_json(os.path.join(out_dir, 'summary.json'), summary)
        self.written = True
        return path

    def on_shutdown(self) -> None:
        """Close the bag and write the summary whatever ended the run."""
        if self.bag is not None:
            self.bag.close()
        if not self.written:
            path = self.write_summary()
            print(f'[recorder] wrote {path} ({self.record.states} states)', flush=True)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run tether_formation recorder``."""
    exit_process(run(RecorderNode, args))


if __name__ == '__main__':
    main()
