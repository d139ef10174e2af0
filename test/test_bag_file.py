"""rosbag2 bags: the writer-reader round trip, and recovering a killed writer's bag."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores
from tether_formation.records.bag_file import bag_counts, BagTopic, BagWriter, read_bag
from tether_formation.tools.bag_reindex import main as reindex_main


def test_bag_round_trip_keeps_messages_and_counts(tmp_path):
    path = str(tmp_path / 'bag')
    writer = BagWriter(path, [BagTopic('/formation/state', 'sensor_msgs/msg/JointState')])
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    sent = []
    for k in range(5):
        header = types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=k, nanosec=0), frame_id='')
        msg = types['sensor_msgs/msg/JointState'](
            header=header, name=['theta_1', 'tether_1'],
            position=np.array([0.1 * k, 100.0 + k]), velocity=np.array([]),
            effort=np.array([]))
        sent.append(msg)
        writer.write('/formation/state', 1_000 + k,
                     store.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))
    writer.close()
    got = list(read_bag(path))
    assert [t for t, _, _ in got] == ['/formation/state'] * 5
    assert [s for _, s, _ in got] == [1_000 + k for k in range(5)]
    for (_, _, msg), ref in zip(got, sent):
        assert list(msg.name) == list(ref.name)
        assert np.allclose(msg.position, ref.position)
        assert msg.header.stamp.sec == ref.header.stamp.sec
    assert bag_counts(path) == {'/formation/state': 5}
    with pytest.raises(FileExistsError):
        BagWriter(path, [])


_KILLED_WRITER = """
import os, signal, sys
from tether_formation.records.bag_file import BagTopic, BagWriter
writer = BagWriter(sys.argv[1], [BagTopic('/a', 'std_msgs/msg/String', depth=7),
                                 BagTopic('/b', 'std_msgs/msg/String',
                                          transient_local=True)])
for k in range(6000):
    text = f'message {k:05d} '.ljust(600, 'x').encode()
    # CDR of std_msgs/String: encapsulation header, length with the NUL, text, NUL.
    writer.write('/a' if k % 3 else '/b', 1000 + k,
                 b'\\x00\\x01\\x00\\x00' + (len(text) + 1).to_bytes(4, 'little') + text + b'\\x00')
sys.stdout.flush()
os.kill(os.getpid(), signal.SIGKILL)  # as the OOM killer would: no close, no summary
"""


@pytest.mark.integration
def test_a_bag_whose_writer_was_killed_is_recovered(tmp_path):
    bag = str(tmp_path / 'bag')
    run = subprocess.run([sys.executable, '-c', _KILLED_WRITER, bag], capture_output=True)
    assert run.returncode == -9
    assert not os.path.exists(os.path.join(bag, 'metadata.yaml'))
    assert reindex_main([bag]) == 0
    counts = bag_counts(bag)
    recovered = list(read_bag(bag))
    # Whole chunks survive (1 MiB each, about 1600 of these messages); the open one is lost.
    assert 1600 <= len(recovered) < 6000
    assert sum(counts.values()) == len(recovered)
    stamps = [s for _, s, _ in recovered]
    assert stamps == list(range(1000, 1000 + len(recovered)))  # a prefix, in order
    for topic, stamp, msg in recovered[::97]:
        k = stamp - 1000
        assert topic == ('/a' if k % 3 else '/b')
        assert msg.data.startswith(f'message {k:05d} ')
    assert os.path.exists(os.path.join(bag, 'bag.mcap.broken'))


def test_reading_topics_a_bag_does_not_hold_yields_nothing(tmp_path):
    path = str(tmp_path / 'bag')
    writer = BagWriter(path, [BagTopic('/formation/state', 'sensor_msgs/msg/JointState')])
    store = get_typestore(Stores.ROS2_JAZZY)
    msg = store.types['sensor_msgs/msg/JointState'](
        header=store.types['std_msgs/msg/Header'](
            stamp=store.types['builtin_interfaces/msg/Time'](sec=1, nanosec=0), frame_id=''),
        name=[], position=np.array([]), velocity=np.array([]), effort=np.array([]))
    writer.write('/formation/state', 1, store.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))
    writer.close()
    assert list(read_bag(path, ['/sat_a/formation/state'])) == []
    assert [t for t, _, _ in read_bag(path, ['/formation/state', '/other'])] == [
        '/formation/state']
