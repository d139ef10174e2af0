"""The supervisor's view of a run: when the plan came and when the run started and ended.

It listens to the two latched, typed topics (``formation/plan_info`` and
``formation/run_status``) in a context of its own, on a thread of its own, and notes the
wall time at which each milestone was first seen. It never subscribes to the state
stream, so the closed loop does not pay for it.
"""

from __future__ import annotations

import threading
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Float64MultiArray

from ..ros.common import PLAN_INFO_TOPIC, PLAN_QOS, RUN_STATUS_TOPIC
from ..world.run_protocol import RunState, RunStatus


class RunWatch:
    """Wall times (``time.monotonic``) of a run's milestones, as they are published.

    Parameters
    ----------
    namespace : str
        The run's ROS namespace ('' for the root).
    domain_id : int
        Its ROS domain.
    """

    def __init__(self, namespace: str, domain_id: int) -> None:
        self.milestones: dict[str, float] = {}
        self.last_status: RunStatus | None = None
        self._lock = threading.Lock()
        self._context = Context()
        rclpy.init(context=self._context, domain_id=domain_id)
        self._node = rclpy.create_node(
            'flight_supervisor', namespace=namespace or '/', context=self._context,
            start_parameter_services=False, enable_rosout=False)
        self._node.create_subscription(Float64MultiArray, RUN_STATUS_TOPIC, self._on_status,
                                       PLAN_QOS)
        self._node.create_subscription(Float64MultiArray, PLAN_INFO_TOPIC, self._on_plan,
                                       PLAN_QOS)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self._context.ok():
            try:
                self._executor.spin_once(timeout_sec=0.1)
            except Exception:  # the context went down under the executor: we are done
                if self._context.ok():
                    raise
                return

    def _note(self, milestone: str) -> None:
        with self._lock:
            self.milestones.setdefault(milestone, time.monotonic())

    def _on_plan(self, _msg: Float64MultiArray) -> None:
        self._note('plan_published')

    def _on_status(self, msg: Float64MultiArray) -> None:
        try:
            status = RunStatus.from_labelled_values([d.label for d in msg.layout.dim],
                                                    msg.data)
        except ValueError:
            return  # the simulator's own checks report a malformed status
        with self._lock:
            self.last_status = status
        if status.state in (RunState.RUNNING, RunState.PAUSED):
            self._note('run_started')
        if status.state.ended:
            self._note('run_ended')

    def close(self) -> None:
        """Stop listening and release the context."""
        self._context.try_shutdown()
        self._thread.join(2.0)
        self._node.destroy_node()
