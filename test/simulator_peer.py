"""A second node that drives an in-process simulator through its topics, as a user would.

It publishes tension commands and plans, and keeps every state, true state, run status,
/diagnostics report and error log line the simulator sends; both nodes are spun by one
executor in the test's process.
"""

from __future__ import annotations

import itertools
import time
from typing import Sequence

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rcl_interfaces.msg import Log
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from spinning import Spinning
from std_msgs.msg import Float64MultiArray
from tether_formation.dynamics.state import TETHER_NAMES
from tether_formation.interface.topics import (
    REFERENCE_TOPIC, RUN_STATUS_TOPIC, STATE_TOPIC, TENSION_TOPIC, TRUE_STATE_TOPIC,
)
from tether_formation.ros.common import PLAN_QOS, stamp_ns, STREAM_QOS
from tether_formation.world.run_protocol import RunState, RunStatus
from trajectory_msgs.msg import JointTrajectory

_COUNT = itertools.count()


def command(t_ns: int, tensions_n: float | Sequence[float],
            names: Sequence[str] = TETHER_NAMES) -> JointState:
    """Return a tension command stamped ``t_ns`` (efforts in the order of ``names``)."""
    msg = JointState(name=list(names),
                     effort=[float(v) for v in np.broadcast_to(tensions_n, 3)])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    return msg


class SimulatorPeer(Spinning):
    """Talks to ``simulator`` over DDS in this process.

    Parameters
    ----------
    simulator : rclpy.node.Node
        The node under test (spun with the peer).
    """

    def __init__(self, simulator: Node) -> None:
        self.simulator = simulator
        self.node = rclpy.create_node(f'simulator_peer_{next(_COUNT)}')
        self.states: list[JointState] = []
        self.true_states: list[JointState] = []
        self.statuses: list[RunStatus] = []
        self.reports: list[dict[str, str]] = []
        self.errors: list[str] = []
        self.infos: list[str] = []
        self.node.create_subscription(JointState, STATE_TOPIC, self.states.append, STREAM_QOS)
        self.node.create_subscription(JointState, TRUE_STATE_TOPIC, self.true_states.append,
                                      STREAM_QOS)
        self.node.create_subscription(Float64MultiArray, RUN_STATUS_TOPIC, self._on_status,
                                      PLAN_QOS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                      100)
        self.node.create_subscription(Log, '/rosout', self._on_log, 1000)
        self.commands = self.node.create_publisher(JointState, TENSION_TOPIC, STREAM_QOS)
        self.plans = self.node.create_publisher(JointTrajectory, REFERENCE_TOPIC, PLAN_QOS)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(simulator)
        self.executor.add_node(self.node)

    def _on_status(self, msg: Float64MultiArray) -> None:
        self.statuses.append(RunStatus.from_labelled_values(
            [d.label for d in msg.layout.dim], list(msg.data)))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == self.simulator.get_fully_qualified_name():
                self.reports.append({kv.key: kv.value for kv in status.values})

    def _on_log(self, msg: Log) -> None:
        if msg.name == self.simulator.get_logger().name:
            if msg.level == Log.ERROR:
                self.errors.append(msg.msg)
            elif msg.level == Log.INFO:
                self.infos.append(msg.msg)

    def run_state(self) -> RunState | None:
        """State of the latest run status received (None: none yet)."""
        return self.statuses[-1].state if self.statuses else None

    def last_stamp_ns(self) -> int:
        """Stamp of the latest state received, ns (-1: none yet)."""
        return stamp_ns(self.states[-1].header.stamp) if self.states else -1

    def wait_matched(self, count: int = 1, timeout_s: float = 20.0) -> None:
        """Wait, without spinning, until ``count`` readers take each simulator state topic.

        The simulator sends its first state once formation/state has its subscribers; a
        reader of formation/true_state discovered later would miss it.
        """
        publishers = [p for p in (self.simulator.state_pub, self.simulator.true_state_pub)
                      if p is not None]
        deadline = time.monotonic() + timeout_s
        while any(p.get_subscription_count() < count for p in publishers):
            if time.monotonic() > deadline:
                raise TimeoutError("the simulator's state topics were not matched")
            time.sleep(0.01)

    def first_state(self) -> JointState:
        """Wait for the run's first state and return it."""
        if not self.states:
            self.wait_matched()
        self.spin_until(lambda: bool(self.states))
        return self.states[-1]

    def fly(self, steps: int, tensions_n: float | Sequence[float] = 1.5,
            period_ns: int = 1_000_000_000) -> None:
        """Answer ``steps`` states in lockstep, each with the same tensions."""
        self.first_state()
        for _ in range(steps):
            t_ns = self.last_stamp_ns()
            self.commands.publish(command(t_ns, tensions_n))
            self.spin_until(lambda: self.last_stamp_ns() >= t_ns + period_ns)

    def destroy(self) -> None:
        """Destroy the peer and the simulator."""
        self.executor.shutdown()
        self.node.destroy_node()
        self.simulator.destroy_node()
