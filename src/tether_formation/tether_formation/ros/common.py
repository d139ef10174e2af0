"""What the nodes share: topic names, QoS, stamps, state messages, diagnostics."""

from __future__ import annotations

import math
import os
import time
from typing import Any, Mapping, Sequence

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory

from .joint_state_receive import read_state, StateMessageError  # noqa: F401 (re-exported)
from ..dynamics.scaling import Scaling
from ..dynamics.state import state_from_joint_arrays
from ..interface.stamps import seconds
from ..interface.topics import (  # noqa: F401 (the nodes import the topic names from here)
    CLOCK_TOPIC, DIAGNOSTICS_TOPIC, ESTIMATE_TOPIC, HELD_COMMAND_TOPIC, LENGTHS_TOPIC,
    MARKERS_TOPIC, PLAN_INFO_TOPIC, REFERENCE_TOPIC, RUN_STATUS_TOPIC, STATE_TOPIC, TENSION_TOPIC,
    TRUE_STATE_TOPIC,
)
from ..records.log_throttle import LogThrottle
from ..records.step_timeline import StepTimeline

ORBITAL_FRAME = 'orbital_frame'

# Lockstep needs every state and every command: reliable. A reliable keep-last writer
# can resend only what is still in its history, so the depth sets how long a reader (a
# recorder on a loaded machine, say) may miss samples and still get them repaired: 5000
# samples is about 4 s at the lockstep rate, longer than Fast DDS's 3 s heartbeat period.
STREAM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE)
# A plan is a latched value: a late subscriber gets the last one.
PLAN_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL)
# The world estimate is latched by its publisher (PLAN_QOS): transient_local gets the
# latest after a late match, and the deeper queue keeps those that come faster than they
# are taken (the one sent for a replan time must not be overwritten by the next).
ESTIMATE_READER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL)


def make_executor() -> Executor:
    """Return the executor every executable spins.

    rclpy's C++ EventsExecutor (rclpy.experimental, Jazzy) when present: it dispatches a
    message several times faster than the Python SingleThreadedExecutor, which matters
    for the lockstep round trip. ``TF_EXECUTOR=single_threaded`` forces the Python one.
    """
    if os.environ.get('TF_EXECUTOR', 'events') != 'single_threaded':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            pass
        else:
            return EventsExecutor()
    return SingleThreadedExecutor()


def timeline_from(values: Mapping[str, Any], events: Sequence[str]) -> StepTimeline | None:
    """Return the node's step timeline, or None when ``timeline_file`` is empty."""
    return StepTimeline(events) if values['timeline_file'] else None


def _sec_nanosec(seconds_value: float) -> dict[str, int]:
    total_ns = int(round(seconds_value * 1e9))
    return {'sec': total_ns // 1_000_000_000, 'nanosec': total_ns % 1_000_000_000}


def labelled_message(labels: Sequence[str], values: Sequence[float]) -> Float64MultiArray:
    """Return a Float64MultiArray with one double per label (``layout.dim[i].label``)."""
    msg = Float64MultiArray(data=[float(v) for v in values])
    msg.layout.dim = [MultiArrayDimension(label=label, size=1, stride=1) for label in labels]
    return msg


def stamp(seconds_value: float) -> Time:
    """builtin_interfaces/Time for a time in seconds (>= 0)."""
    return Time(**_sec_nanosec(seconds_value))


def duration(seconds_value: float) -> Duration:
    """Return the builtin_interfaces/Duration of a time span in seconds (>= 0)."""
    return Duration(**_sec_nanosec(seconds_value))


def stamp_ns(msg_stamp: Time) -> int:
    """Integer nanoseconds of a stamp (exact comparison of stamps)."""
    return msg_stamp.sec * 1_000_000_000 + msg_stamp.nanosec


def reference_start(msg: JointTrajectory,
                    scaling: Scaling) -> tuple[np.ndarray, float, float]:
    """Start state, duration (s) and start stamp (s, 0: now) of a formation/reference plan.

    Raises
    ------
    StateMessageError
        For an empty plan, times that do not increase, or a first point that is not a
        valid formation state (the reasons of :func:`.joint_state_receive.read_state`).
    """
    if not msg.points:
        raise StateMessageError('reference has no points')
    times = np.array([seconds(p.time_from_start) for p in msg.points])
    if times[0] != 0.0 or np.any(np.diff(times) <= 0.0):
        raise StateMessageError(
            'reference time_from_start must start at 0 and increase strictly')
    first = msg.points[0]
    state = read_state(JointState(name=list(msg.joint_names), position=list(first.positions),
                                  velocity=list(first.velocities)))
    x = state_from_joint_arrays(state.position, state.velocity, scaling)
    return x, float(times[-1]), seconds(msg.header.stamp)


# How long a rejected input keeps an otherwise healthy node at WARN, s (wall).
RECENT_ERROR_S = 5.0
# Shortest wall time between two log lines of one kind of error, s: a flood of bad input
# logs a line a second with its count; /diagnostics keeps the exact counts.
ERROR_LOG_PERIOD_S = 1.0
LEVELS = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN,
          'ERROR': DiagnosticStatus.ERROR, 'STALE': DiagnosticStatus.STALE}


def _format(value: Any) -> str:
    if isinstance(value, float):
        return f'{value:.9g}' if math.isfinite(value) else str(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        return '[' + ', '.join(_format(float(v)) for v in value) + ']'
    return str(value)


class Diagnostics:
    """Publishes one DiagnosticStatus per node on /diagnostics.

    Parameters
    ----------
    node : rclpy.node.Node
        The reporting node (its fully qualified name names the status).
    """

    def __init__(self, node: Node) -> None:
        self._node = node
        self.publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self.level = 'OK'
        self.message = 'starting'
        self.values: dict[str, Any] = {}
        self.last_error = ''
        self.error_count = 0
        self._last_error_wall = -math.inf
        self._throttle = LogThrottle(ERROR_LOG_PERIOD_S)

    def update_status(self, level: str, message: str, **values: Any) -> None:
        """Set the summary (level one of OK, WARN, ERROR, STALE) and update values."""
        self.level, self.message = level, message
        self.values.update(values)

    def error(self, reason: str, kind: str | None = None) -> None:
        """Record an error, shown as last_error until the next one, and log it.

        Errors of one ``kind`` (default: the reason itself) are logged at most once per
        ERROR_LOG_PERIOD_S, the line saying how many it stands for; ``error_count`` and
        ``last_error`` take every error.
        """
        now = time.monotonic()
        self.last_error = reason
        self.error_count += 1
        self._last_error_wall = now
        line = self._throttle.offer(reason if kind is None else kind, reason, now)
        if line is not None:
            self._node.get_logger().error(line)

    def publish(self, stamp_msg: Time | None = None) -> None:
        """Publish the current status now.

        An OK status is raised to WARN while an error is recent (RECENT_ERROR_S), so that
        a rejected input is visible on /diagnostics and not only in the log. Errors
        held back by the log limit are logged now if their period is over.
        """
        for line in self._throttle.flush(time.monotonic()):
            self._node.get_logger().error(line)
        level, message = self.level, self.message
        if level == 'OK' and time.monotonic() - self._last_error_wall < RECENT_ERROR_S:
            level, message = 'WARN', f'{message}; {self.last_error}'
        status = DiagnosticStatus(
            level=LEVELS[level], name=self._node.get_fully_qualified_name(),
            message=message, hardware_id='tether_formation')
        values = dict(self.values)
        values['last_error'] = self.last_error
        values['error_count'] = self.error_count
        status.values = [KeyValue(key=k, value=_format(v)) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        if stamp_msg is not None:
            array.header.stamp = stamp_msg
        self.publisher.publish(array)
