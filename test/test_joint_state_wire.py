"""JointState CDR bytes: the formation's packed and read in place, any other read as rclpy does."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from tether_formation.dynamics.state import JOINT_NAMES, TETHER_NAMES
from tether_formation.ros.common import stamp
from tether_formation.ros.joint_state_wire import (
    CdrError, joint_state_from_cdr, JointStateWire, read_cdr_joint_state,
)

RNG = np.random.default_rng(11)
pytestmark = pytest.mark.ros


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


def _random_message(rng: np.random.Generator) -> JointState:
    """Return a JointState of any shape: names (also non-ASCII, empty), 0 to 6 values."""
    n = int(rng.integers(0, 6))
    words = ['theta_1', 'tether_2', '', 'ä-joint', 'x' * int(rng.integers(1, 12))]
    msg = JointState(name=[words[int(rng.integers(len(words)))] for _ in range(n)])
    msg.position, msg.velocity, msg.effort = (rng.normal(size=int(rng.integers(0, 7))).tolist()
                                              for _ in range(3))
    msg.header.frame_id = ['', 'orbital_frame', 'ab'][int(rng.integers(3))]
    msg.header.stamp.sec = int(rng.integers(-2**31, 2**31))
    msg.header.stamp.nanosec = int(rng.integers(0, 10**9))
    return msg


def _same(read, msg: JointState) -> bool:
    return (read.header.stamp.sec, read.header.stamp.nanosec, read.header.frame_id,
            list(read.name)) == (msg.header.stamp.sec, msg.header.stamp.nanosec,
                                 msg.header.frame_id, list(msg.name)) and all(
        np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
        for a, b in ((read.position, msg.position), (read.velocity, msg.velocity),
                     (read.effort, msg.effort)))


def test_the_cdr_reader_reads_what_rclpy_writes():
    rng = np.random.default_rng(5)
    for _ in range(400):
        msg = _random_message(rng)
        assert _same(read_cdr_joint_state(serialize_message(msg)), msg), msg


def _hand_packed(msg: JointState, order: str = '>', xcdr2: bool = False) -> bytes:
    """Return the message in plain CDR packed by hand (a second writer).

    Big-endian by default; XCDR2 aligns doubles to 4 bytes only.
    """
    body = bytearray()

    def pad(size: int) -> None:
        body.extend(bytes(-len(body) % size))

    def string(text: str) -> None:
        raw = text.encode('utf-8') + b'\x00'
        pad(4)
        body.extend(struct.pack(f'{order}I', len(raw)) + raw)

    body.extend(struct.pack(f'{order}iI', msg.header.stamp.sec, msg.header.stamp.nanosec))
    string(msg.header.frame_id)
    pad(4)
    body.extend(struct.pack(f'{order}I', len(msg.name)))
    for name in msg.name:
        string(name)
    for values in (msg.position, msg.velocity, msg.effort):
        pad(4)
        body.extend(struct.pack(f'{order}I', len(values)))
        if len(values):
            pad(4 if xcdr2 else 8)
            body.extend(struct.pack(f'{order}{len(values)}d', *values))
    kind = (6 if xcdr2 else 0) + (order == '<')
    return bytes([0, kind, 0, 0]) + bytes(body)


def test_the_cdr_reader_reads_big_endian_bytes_too():
    rng = np.random.default_rng(6)
    for _ in range(200):
        msg = _random_message(rng)
        data = _hand_packed(msg)
        assert _same(read_cdr_joint_state(data), msg)
        assert _same(deserialize_message(data, JointState), msg)  # rclpy agrees


def test_bytes_the_reader_cannot_read_go_to_rclpy_and_garbage_is_an_error():
    msg = _random_message(np.random.default_rng(7))
    data = serialize_message(msg)
    for cut in (3, 10, len(data) - 1):
        with pytest.raises(CdrError):
            read_cdr_joint_state(data[:cut])
        with pytest.raises(CdrError):  # rclpy cannot read it either
            joint_state_from_cdr(data[:cut])
    other = _hand_packed(msg, '<', xcdr2=True)  # another encapsulation: rclpy's to read
    with pytest.raises(CdrError):
        read_cdr_joint_state(other)
    assert _same(joint_state_from_cdr(other), msg)
    with pytest.raises(CdrError):
        joint_state_from_cdr(b'\x00\x01\x00\x00' + b'\xff' * 40)
