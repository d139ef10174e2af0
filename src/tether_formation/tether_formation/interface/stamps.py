"""Message stamps as numbers (ROS-free: any object with ``sec`` and ``nanosec``)."""

from __future__ import annotations

from typing import Protocol


class Stamp(Protocol):
    """A builtin_interfaces/Time or Duration, as rclpy or a bag reader gives it."""

    sec: int
    nanosec: int


def seconds(msg_stamp: Stamp) -> float:
    """Seconds of a builtin_interfaces/Time or Duration."""
    return msg_stamp.sec + 1e-9 * msg_stamp.nanosec
