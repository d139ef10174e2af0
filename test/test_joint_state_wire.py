"""JointStateWire: the formation's JointState bytes packed and read in place, as rclpy does."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from tether_formation.core import JOINT_NAMES, TETHER_NAMES
from tether_formation.joint_state_wire import JointStateWire
from tether_formation.ros_common import stamp

RNG = np.random.default_rng(11)


def _message(names, values, t=1234.5678) -> JointState:
    msg = JointState(name=list(names), position=values[0].tolist(),
                     velocity=values[1].tolist(), effort=values[2].tolist())
    msg.header.stamp = stamp(t)
    return msg


@pytest.mark.parametrize('names', [JOINT_NAMES, TETHER_NAMES])
def test_encoded_bytes_are_the_message_rclpy_reads(names):
    wire = JointStateWire(names)
    values = RNG.normal(size=(3, len(names))) * 1e4
    msg = deserialize_message(wire.encode(1234, 567800000, *values), JointState)
    assert list(msg.name) == list(names) and msg.header.frame_id == ''
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1234, 567800000)
    for field, expected in zip((msg.position, msg.velocity, msg.effort), values):
        assert np.array_equal(np.asarray(field), expected)  # bit for bit


@pytest.mark.parametrize('names', [JOINT_NAMES, TETHER_NAMES])
def test_decoded_values_are_rclpys_bytes_bit_for_bit(names):
    # rclpy leaves its padding bytes as they were: only the fields are compared.
    wire = JointStateWire(names)
    values = RNG.normal(size=(3, len(names)))
    sec, nanosec, *fields = wire.decode(serialize_message(_message(names, values)))
    assert (sec, nanosec) == (1234, 567800000)
    for got, expected in zip(fields, values):
        assert np.array_equal(got, expected)


def test_other_layouts_are_left_to_rclpy():
    wire = JointStateWire(JOINT_NAMES)
    values = RNG.normal(size=(3, 5))
    base = _message(JOINT_NAMES, values)
    renamed = _message(['theta_1', 'theta_2', 'tether_1', 'tether_3', 'tether_2'], values)
    framed = _message(JOINT_NAMES, values)
    framed.header.frame_id = 'x'
    short = _message(JOINT_NAMES, values)
    short.effort = [1.0]
    for msg in (renamed, framed, short):
        assert wire.decode(serialize_message(msg)) is None
    data = bytearray(serialize_message(base))
    data[1] = 0  # big-endian encapsulation
    assert wire.decode(bytes(data)) is None
    assert wire.decode(serialize_message(base)[:-8]) is None
    assert JointStateWire(TETHER_NAMES).decode(serialize_message(base)) is None
