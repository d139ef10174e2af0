"""A plan as the planner sends it: commanded lengths, reference and plan_info messages."""

from __future__ import annotations

from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .common import (
    duration, labelled_message, LENGTHS_TOPIC, PLAN_INFO_TOPIC, PLAN_QOS, REFERENCE_TOPIC,
)
from ..control.plan_contract import PlanContract
from ..dynamics.state import JOINT_NAMES, TETHER_NAMES
from ..planning.plan_export import PlanSI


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
    return labelled_message(*contract.labelled_values())


class PlanPublisher:
    """Publishes plans on the three plan topics (latched) of a node."""

    def __init__(self, node: Node) -> None:
        self.lengths_pub = node.create_publisher(JointTrajectory, LENGTHS_TOPIC, PLAN_QOS)
        self.reference_pub = node.create_publisher(JointTrajectory, REFERENCE_TOPIC, PLAN_QOS)
        self.info_pub = node.create_publisher(Float64MultiArray, PLAN_INFO_TOPIC, PLAN_QOS)

    def publish(self, plan: PlanSI, start_stamp, contract: PlanContract) -> None:
        """Send a plan stamped ``start_stamp``: its lengths, its reference, its contract."""
        lengths, reference = trajectory_messages(plan, start_stamp)
        self.lengths_pub.publish(lengths)
        self.reference_pub.publish(reference)
        self.info_pub.publish(plan_info_message(contract))
