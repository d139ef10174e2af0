"""Raw DDS round-trip benchmark: two processes bounce a JointState back and forth.

``python -m bench.round_trip echo`` answers every ``bench/ping`` on
``bench/pong``; ``... ping --count N`` sends the next ping as soon as the pong of the
previous one arrives and prints the achieved rate as JSON. Same message type, QoS and
executor as the simulator and the controller, so that the closed-loop step rate can be
compared with it. With ``--raw`` (on both sides) the messages go as CDR bytes, packed in
place and taken raw as the simulator and the controller do theirs: what is left is DDS
and the executor.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState

from tether_formation.dynamics.state import JOINT_NAMES
from tether_formation.ros.common import make_executor, stamp, STREAM_QOS
from tether_formation.ros.joint_state_wire import JointStateWire


def _echo(raw: bool) -> None:
    node = Node('round_trip_echo')
    pub = node.create_publisher(JointState, 'bench/pong', STREAM_QOS)
    node.create_subscription(JointState, 'bench/ping', pub.publish, STREAM_QOS, raw=raw)
    executor = make_executor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown()
        node.destroy_node()


def _ping(count: int, warmup: int, timeout: float, raw: bool) -> dict:
    node = Node('round_trip_ping')
    pub = node.create_publisher(JointState, 'bench/ping', STREAM_QOS)
    state = {'received': 0, 't0': 0.0}
    msg = JointState(name=list(JOINT_NAMES), position=[0.0] * 5, velocity=[0.0] * 5,
                     effort=[0.0] * 5)
    wire = JointStateWire(JOINT_NAMES)
    zeros = np.zeros(5)

    def send() -> None:
        if raw:
            pub.publish(wire.encode(state['received'], 0, zeros, zeros, zeros))
            return
        msg.header.stamp = stamp(float(state['received']))
        pub.publish(msg)

    def on_pong(_: JointState) -> None:
        state['received'] += 1
        if state['received'] == warmup:
            state['t0'] = time.perf_counter()
        send()

    node.create_subscription(JointState, 'bench/pong', on_pong, STREAM_QOS, raw=raw)
    executor = make_executor()
    executor.add_node(node)
    deadline = time.monotonic() + timeout
    last_kick = 0.0
    while state['received'] < warmup + count and time.monotonic() < deadline:
        if state['received'] == 0 and time.monotonic() - last_kick > 0.5:
            send()  # until the echo is discovered
            last_kick = time.monotonic()
        executor.spin_once(timeout_sec=0.1)
    elapsed = time.perf_counter() - state['t0']
    done = state['received'] - warmup
    executor.shutdown()
    node.destroy_node()
    if done < count:
        raise RuntimeError(f'only {max(done, 0)} of {count} round trips in {timeout} s')
    return {'round_trips': done, 'seconds': elapsed, 'dds_round_trip_hz': done / elapsed}


def main(argv: list[str] | None = None) -> int:
    """Run one side of the benchmark."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('role', choices=('echo', 'ping'))
    parser.add_argument('--count', type=int, default=5000)
    parser.add_argument('--warmup', type=int, default=200)
    parser.add_argument('--timeout', type=float, default=120.0)
    parser.add_argument('--raw', action='store_true',
                        help='CDR bytes packed in place and taken raw (give it to both)')
    args, ros_args = parser.parse_known_args(argv)
    rclpy.init(args=ros_args)
    try:
        if args.role == 'echo':
            _echo(args.raw)
        else:
            print(json.dumps(_ping(args.count, args.warmup, args.timeout, args.raw)),
                  flush=True)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
