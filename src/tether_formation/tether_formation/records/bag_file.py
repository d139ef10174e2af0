"""rosbag2 bags in MCAP storage, written and read with the ``rosbags`` library (no rclpy).

The recorder hands over each message as the CDR bytes DDS delivered, so nothing is
serialised twice; the reports read the bag back into plain messages. The bags are what
``ros2 bag record -s mcap`` writes: a directory with ``metadata.yaml`` and one ``.mcap``
file, readable by ``ros2 bag info/play`` and Foxglove.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from typing import Any, Iterator, Sequence

from rosbags.interfaces import (
    Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime,
)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_INFINITE = QosTime(0x7FFFFFFF, 0xFFFFFFFF)


@dataclass(frozen=True)
class BagTopic:
    """One recorded topic.

    Attributes
    ----------
    name : str
        Fully qualified topic name (``/formation/state``).
    msgtype : str
        ROS 2 type name, ``package/msg/Type``.
    reliable, transient_local : bool
        Offered QoS, stored so that ``ros2 bag play`` offers the same.
    depth : int
        History depth of the offered QoS.
    """

    name: str
    msgtype: str
    reliable: bool = True
    transient_local: bool = False
    depth: int = 10

    def qos(self) -> Qos:
        """Return the offered QoS in the form the bag metadata holds."""
        return Qos(
            QosHistory.KEEP_LAST, self.depth,
            QosReliability.RELIABLE if self.reliable else QosReliability.BEST_EFFORT,
            QosDurability.TRANSIENT_LOCAL if self.transient_local else QosDurability.VOLATILE,
            _INFINITE, _INFINITE, QosLiveliness.AUTOMATIC, _INFINITE, False)


class BagWriter:
    """Writes serialised messages into a new rosbag2 bag (MCAP storage).

    Parameters
    ----------
    path : str
        Bag directory; it must not exist yet.
    topics : sequence of BagTopic
        The topics that will be written.
    """

    def __init__(self, path: str, topics: Sequence[BagTopic]) -> None:
        if os.path.exists(path):
            raise FileExistsError(f'bag directory {path} already exists')
        parent = os.path.dirname(os.path.abspath(path))
        os.makedirs(parent, exist_ok=True)
        self.path = path
        self._writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections = {}
        self.counts: dict[str, int] = {}
        for topic in topics:
            self._connections[topic.name] = self._writer.add_connection(
                topic.name, topic.msgtype, typestore=_TYPESTORE,
                offered_qos_profiles=[topic.qos()])
            self.counts[topic.name] = 0
        self.closed = False

    def write(self, topic: str, stamp_ns: int, data: bytes) -> None:
        """Append one CDR-serialised message received at ``stamp_ns``."""
        self._writer.write(self._connections[topic], stamp_ns, data)
        self.counts[topic] += 1

    def close(self) -> None:
        """Write the MCAP summary and metadata.yaml; the bag is complete afterwards."""
        if not self.closed:
            self._writer.close()
            self.closed = True


def read_bag(path: str, topics: Sequence[str] | None = None) -> Iterator[tuple[str, int, Any]]:
    """Yield ``(topic, receive stamp ns, message)`` in time order.

    Messages are the ``rosbags`` dataclasses (same field names as the ROS messages).
    """
    with Reader(path) as reader:
        connections = [c for c in reader.connections if topics is None or c.topic in topics]
        if not connections:
            return  # rosbags reads every connection when given none
        for conn, stamp_ns, data in reader.messages(connections=connections):
            yield conn.topic, stamp_ns, _TYPESTORE.deserialize_cdr(data, conn.msgtype)


def bag_counts(path: str) -> dict[str, int]:
    """Message count per topic, from the bag's metadata."""
    with Reader(path) as reader:
        return {c.topic: c.msgcount for c in reader.connections}
