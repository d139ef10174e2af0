"""The formation's JointState messages as CDR bytes, packed and read without rclpy.

rclpy converts a JointState to and from CDR through Python objects: the names, three
float lists and a header each way, some 15 to 30 us per message, a large share of a
lockstep step. The simulator's states and the controller's commands always have the same
names and sizes, so their bytes differ only in the stamp and the numbers: a
:class:`JointStateWire` keeps the bytes of one such message and writes or reads those
fields in place. The simulator and the controller publish with it; the recorder, which
takes every message raw for the bag, reads them with it. A message of any other layout
(other names, sizes or byte order, a frame id) is not read (``decode`` returns None) and
goes through rclpy as before.

The layout is plain CDR (XCDR1, what rmw_fastrtps sends for ROS 2 types): a 4-byte
encapsulation header, then the fields in order, each aligned to its size counted from the
end of that header.

A JointState of any other layout is read by :func:`joint_state_from_cdr`: a small CDR
reader for this one type (either byte order), some six times cheaper than rclpy's
deserialisation, which builds the message class through its checking setters. So a node
that takes its states or commands raw pays less for a malformed message, too, than a typed
take would. Bytes it cannot read (another encapsulation, a truncated message) go to rclpy,
which has the last word.
"""

from __future__ import annotations

import struct
from typing import NamedTuple, Sequence

import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

_CDR_LE = b'\x00\x01\x00\x00'


class _Layout:
    """A CDR body under construction: bytes, and a mask of the bytes that are padding."""

    def __init__(self) -> None:
        self.body = bytearray()
        self.padding: list[int] = []

    def align(self, size: int) -> None:
        while len(self.body) % size:
            self.padding.append(len(self.body))
            self.body.append(0)

    def uint32(self, value: int) -> int:
        self.align(4)
        at = len(self.body)
        self.body += struct.pack('<I', value)
        return at

    def string(self, text: str) -> None:
        raw = text.encode('utf-8') + b'\x00'
        self.uint32(len(raw))
        self.body += raw

    def doubles(self, count: int) -> int:
        self.uint32(count)
        self.align(8)
        at = len(self.body)
        self.body += bytes(8 * count)
        return at


class JointStateWire:
    """Pack and read CDR JointState messages with fixed names and ``size`` values each.

    Parameters
    ----------
    names : sequence of str
        The joint names, in order.
    size : int, optional
        Number of positions, velocities and efforts (default: one per name).
    """

    def __init__(self, names: Sequence[str], size: int | None = None) -> None:
        self.names = tuple(names)
        self.size = len(self.names) if size is None else int(size)
        if self.size < 1:
            raise ValueError('a JointStateWire needs at least one value per field')
        layout = _Layout()
        layout.uint32(0)  # stamp.sec
        layout.uint32(0)  # stamp.nanosec
        layout.string('')  # frame_id
        layout.uint32(len(self.names))
        for name in self.names:
            layout.string(name)
        offsets = [layout.doubles(self.size) for _ in range(3)]
        head = len(_CDR_LE)
        self._template = bytes(_CDR_LE + layout.body)
        self._buffer = bytearray(self._template)
        # Views of the three value arrays in the buffer (float64, little-endian).
        self._fields = [np.ndarray(self.size, dtype='<f8', buffer=self._buffer,
                                   offset=head + at) for at in offsets]
        # What a message of this layout must repeat exactly: every byte but the stamp,
        # the values and the padding (which a writer may leave as it was), compared as
        # one masked integer.
        fixed = bytearray(b'\xff' * len(self._template))
        fixed[head:head + 8] = bytes(8)
        for at in offsets:
            fixed[head + at:head + at + 8 * self.size] = bytes(8 * self.size)
        for at in layout.padding:
            fixed[head + at] = 0
        self._mask = int.from_bytes(fixed, 'little')
        self._expected = int.from_bytes(self._template, 'little') & self._mask
        # The values are read as one run of doubles from the first position: between two
        # arrays lie their count and its padding, one double's worth (the next array is
        # 8-aligned and its count 4 bytes).
        if any(b - a != 8 * (self.size + 1) for a, b in zip(offsets, offsets[1:])):
            raise AssertionError('unexpected JointState layout')
        self._values_at = head + offsets[0]

    @property
    def length(self) -> int:
        """Size of a message in bytes."""
        return len(self._template)

    def encode(self, sec: int, nanosec: int, position: np.ndarray, velocity: np.ndarray,
               effort: np.ndarray) -> bytes:
        """Return the CDR bytes of a message with this stamp and these values."""
        struct.pack_into('<iI', self._buffer, len(_CDR_LE), sec, nanosec)
        p, v, e = self._fields
        p[:], v[:], e[:] = position, velocity, effort
        return bytes(self._buffer)

    def decode(self, data: bytes) -> tuple[int, int, np.ndarray, np.ndarray,
                                           np.ndarray] | None:
        """Return the stamp (sec, nanosec) and the three value arrays of a message.

        Returns None unless ``data`` has exactly this layout (the names, sizes, an empty
        frame id, little-endian): such a message is for rclpy to read. The arrays are
        new (not views of ``data``).
        """
        if len(data) != len(self._template) or \
                int.from_bytes(data, 'little') & self._mask != self._expected:
            return None
        sec, nanosec = struct.unpack_from('<iI', data, len(_CDR_LE))
        n = self.size
        values = np.frombuffer(data, dtype='<f8', count=3 * n + 2,
                               offset=self._values_at).astype(np.float64)
        return sec, nanosec, values[:n], values[n + 1:2 * n + 1], values[2 * n + 2:]


class CdrStamp(NamedTuple):
    """The stamp of a :class:`CdrJointState` (fields of builtin_interfaces/Time)."""

    sec: int
    nanosec: int


class CdrHeader(NamedTuple):
    """The header of a :class:`CdrJointState` (fields of std_msgs/Header)."""

    stamp: CdrStamp
    frame_id: str


class CdrJointState(NamedTuple):
    """A JointState read from its CDR bytes, with the message's field names (read-only)."""

    header: CdrHeader
    name: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class CdrError(ValueError):
    """Bytes that are not a JointState in plain CDR."""


_UINT32 = {True: struct.Struct('<I'), False: struct.Struct('>I')}
_STAMP = {True: struct.Struct('<iI'), False: struct.Struct('>iI')}
_FLOAT64 = {True: np.dtype('<f8'), False: np.dtype('>f8')}


def read_cdr_joint_state(data: bytes) -> CdrJointState:
    """Read a sensor_msgs/JointState from its plain CDR bytes (either byte order).

    Raises
    ------
    CdrError
        For another encapsulation, truncated bytes or a malformed field.
    """
    size = len(data)
    if size < 16 or data[0] != 0 or data[1] not in (0, 1):
        raise CdrError('not plain CDR')
    little = data[1] == 1
    uint32 = _UINT32[little].unpack_from
    sec, nanosec = _STAMP[little].unpack_from(data, 4)
    at = 12  # offsets count from the start; alignment from the end of the 4-byte header
    strings: list[str] = []
    count = 1  # the frame id, then the names
    try:
        for k in range(2):
            for _ in range(count):
                at += -at % 4
                (length,) = uint32(data, at)
                end = at + 4 + length
                if end > size or (length and data[end - 1]):
                    raise CdrError('malformed string')
                strings.append(data[at + 4:end - 1].decode('utf-8') if length else '')
                at = end
            if k == 0:
                at += -at % 4
                (count,) = uint32(data, at)
                at += 4
                if 4 * count > size - at:
                    raise CdrError('more names than bytes')
        arrays = []
        for _ in range(3):
            at += -at % 4
            (count,) = uint32(data, at)
            at += 4
            if count:
                at += -(at - 4) % 8
            if at + 8 * count > size:
                raise CdrError('truncated')
            arrays.append(np.frombuffer(data, dtype=_FLOAT64[little], count=count,
                                        offset=at).astype(np.float64))
            at += 8 * count
    except struct.error:
        raise CdrError('truncated') from None
    except UnicodeDecodeError:
        raise CdrError('a string is not UTF-8') from None
    return CdrJointState(CdrHeader(CdrStamp(sec, nanosec), strings[0]), tuple(strings[1:]),
                         *arrays)


# What joint_state_from_cdr returns: either has the fields of a JointState message.
JointStateLike = CdrJointState | JointState


def joint_state_from_cdr(data: bytes) -> JointStateLike:
    """Return the JointState of raw bytes: read in place, or by rclpy when it cannot be.

    Either result has the message's fields (``header.stamp``, ``name``, ``position``,
    ``velocity``, ``effort``).

    Raises
    ------
    CdrError
        When rclpy cannot read the bytes either.
    """
    try:
        return read_cdr_joint_state(data)
    except CdrError:
        pass
    try:
        return deserialize_message(data, JointState)
    except RuntimeError as exc:  # rclpy's RMWError
        raise CdrError(f'not a JointState: {str(exc).splitlines()[0]}') from None
