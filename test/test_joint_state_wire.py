"""JointState CDR bytes: the formation's packed and read in place, any other read as rclpy does."""

from __future__ import annotations

import math
import re
import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from tether_formation.dynamics.state import JOINT_NAMES, TETHER_NAMES
from tether_formation.ros.common import stamp
from tether_formation.ros.joint_state_receive import (
    CommandMessageError, read_command, read_state, StateMessageError,
)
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


def _state_message(order, t=8.25) -> tuple[JointState, np.ndarray, np.ndarray]:
    pos = np.array([0.3, -0.2, 10000.0, 10500.0, 9800.0])
    vel = np.array([0.01, 0.02, 0.5, -0.25, 0.125])
    msg = JointState(name=[JOINT_NAMES[j] for j in order], position=pos[order].tolist(),
                     velocity=vel[order].tolist(), effort=[0.0] * len(order))
    msg.header.stamp = stamp(t)
    return msg, pos, vel


def _fields(state) -> tuple:
    return (state.stamp, state.position.tolist(), state.velocity.tolist(),
            state.effort.tolist())


def test_a_state_reads_the_same_as_bytes_in_place_as_other_bytes_and_as_a_message():
    wire = JointStateWire(JOINT_NAMES)
    msg, pos, vel = _state_message([0, 1, 2, 3, 4])
    msg.effort = [0.0, 0.0, 1.5, 2.5, 3.5]
    data = serialize_message(msg)
    assert wire.decode(data) is not None  # the in-place path
    reordered, _, _ = _state_message([4, 0, 3, 1, 2])
    reordered.effort = [3.5, 0.0, 2.5, 0.0, 1.5]
    reads = [read_state(data, wire), read_state(data), read_state(msg),
             read_state(serialize_message(reordered), wire), read_state(reordered),
             read_state(_hand_packed(msg))]
    expected = ((8, 250000000), pos.tolist(), vel.tolist(), [1.5, 2.5, 3.5])
    for state in reads:
        assert _fields(state) == expected
    assert reads[0].stamp_ns == 8_250_000_000


def test_an_open_formation_state_may_omit_tether_3():
    msg, pos, vel = _state_message([0, 1, 2, 3])
    state = read_state(msg)
    np.testing.assert_array_equal(state.position[:4], pos[:4])
    assert np.isnan(state.position[4]) and np.isnan(state.velocity[4])
    assert state.effort.tolist() == [0.0, 0.0, 0.0]


def _bad(change):
    msg, _, _ = _state_message([0, 1, 2, 3, 4])
    change(msg)
    return msg


@pytest.mark.parametrize('change, reason', [
    (lambda m: setattr(m, 'position', [0.3, -0.2, 1e4, math.nan, 1e4]),
     'NaN or Inf in positions or velocities'),
    (lambda m: setattr(m, 'velocity', [0.0, math.inf, 0.0, 0.0, 0.0]),
     'NaN or Inf in positions or velocities'),
    (lambda m: setattr(m, 'position', [0.3, -0.2, 1e4, 0.0, 1e4]),
     'non-positive tether length in [10000.0, 0.0, 10000.0]'),
    (lambda m: setattr(m, 'velocity', [0.0] * 4), '5 names but 5 positions and 4 velocities'),
    (lambda m: setattr(m, 'name', ['theta_1', 'theta_2', 'tether_1', 'tether_2', 'x']),
     "unknown joint names ['x']"),
    (lambda m: setattr(m, 'name', ['theta_1', 'theta_2', 'tether_1', 'tether_1', 'tether_3']),
     'tether_1'),
])
def test_each_bad_state_is_refused_with_its_reason_whichever_way_it_came(change, reason):
    wire = JointStateWire(JOINT_NAMES)
    msg = _bad(change)
    for data in (msg, serialize_message(msg)):
        with pytest.raises(StateMessageError, match=re.escape(reason)):
            read_state(data, wire)
    with pytest.raises(StateMessageError, match='not a JointState'):
        read_state(b'\x00\x01\x00\x00' + b'\xff' * 40, wire)


def test_a_command_reads_the_same_whichever_way_it_came_and_bad_ones_say_why():
    wire = JointStateWire(TETHER_NAMES)
    fast = wire.encode(3, 5, np.array([1e4, 2e4, 3e4]), np.zeros(3), np.array([1.0, 2.0, 3.0]))
    other = JointState(name=['tether_3', 'tether_1', 'tether_2'], position=[3e4, 1e4, 2e4],
                       effort=[3.0, 1.0, 2.0])
    other.header.stamp.sec, other.header.stamp.nanosec = 3, 5
    for data in (fast, other, serialize_message(other)):
        command = read_command(data, wire)
        assert command.stamp_ns == 3_000_000_005
        assert command.effort.tolist() == [1.0, 2.0, 3.0]
        assert command.position.tolist() == [1e4, 2e4, 3e4]
    other.position = []
    assert read_command(other).position is None
    for change, reason in (({'effort': [1.0, 2.0]}, 'expected 3 efforts, got 2'),
                           ({'effort': [1.0, math.nan, 2.0]}, 'NaN or Inf in efforts'),
                           ({'name': ['tether_1', 'tether_2']}, 'tether_3')):
        bad = JointState(name=list(TETHER_NAMES), effort=[1.0, 2.0, 3.0])
        for key, value in change.items():
            setattr(bad, key, value)
        for data in (bad, serialize_message(bad)):
            with pytest.raises(CommandMessageError, match=re.escape(reason)):
                read_command(data, wire)
    with pytest.raises(CommandMessageError, match=re.escape('NaN or Inf in efforts')):
        read_command(wire.encode(0, 0, np.ones(3), np.ones(3), np.array([1.0, np.inf, 0])),
                     wire)
