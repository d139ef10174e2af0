"""``fault_relay``: forwards one topic with seeded loss, duplication, reordering and delay.

It subscribes to ``input`` and publishes on ``output``; remap both to put it between two
nodes, for example between the simulator and the controller (one command line)::

    ros2 run tether_formation fault_relay --ros-args -r __node:=state_relay
        -r input:=formation/state -r output:=relayed/formation/state -p loss:=0.1

Messages are forwarded as the serialised bytes that arrived, so the relay costs no
conversion. Its /diagnostics count what it received, dropped, duplicated, reordered and
delivered; messages still held or delayed when it stops are counted as lost at exit.
"""

from __future__ import annotations

import heapq
import itertools
import time

from rclpy.clock import Clock, ClockType

from .common import Diagnostics, STREAM_QOS
from .node_main import exit_process, ManagedNode, run
from .params import ParameterSet
from ..schemas.fault_relay import message_type, RELAY_SPECS
from ..world.link_faults import FaultRates, FaultyLink

_RATE_NAMES = ('loss', 'duplicate', 'reorder', 'delay_s', 'jitter_s')


class FaultRelayNode(ManagedNode):
    """Thin ROS layer around :class:`tether_formation.world.link_faults.FaultyLink`."""

    def __init__(self, **kwargs) -> None:
        super().__init__('fault_relay', **kwargs)
        self.params = ParameterSet(self, RELAY_SPECS, on_change=self._on_params)
        p = self.params.values()
        self.link: FaultyLink[bytes] = FaultyLink(self._rates(p), p['seed'])
        cls = message_type(p['message_type'])
        self.queue: list[tuple[float, int, bytes]] = []
        self._order = itertools.count()
        self.pub = self.create_publisher(cls, 'output', STREAM_QOS)
        self.create_subscription(cls, 'input', self._on_message, STREAM_QOS, raw=True)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # Runs only while deliveries wait, so a relay without delays costs no wake-ups.
        self.release_timer = self.create_timer(0.001, self._release, clock=steady)
        self.release_timer.cancel()
        self.diagnostics = Diagnostics(self)
        self.params.report = self.diagnostics.error
        self.create_timer(p['diagnostics_period_s'], self._on_diagnostics, clock=steady)
        self.get_logger().info(
            f'relaying {self.resolve_topic_name("input")} -> '
            f'{self.resolve_topic_name("output")} ({p["message_type"]}), seed {p["seed"]}, '
            + ', '.join(f'{n} {p[n]}' for n in _RATE_NAMES))

    @staticmethod
    def _rates(values: dict) -> FaultRates:
        return FaultRates(**{n: values[n] for n in _RATE_NAMES})

    def _on_message(self, data: bytes) -> None:
        now = time.monotonic()
        for when, payload in self.link.offer(data, now):
            if when <= now and not self.queue:
                self.pub.publish(payload)
            else:
                heapq.heappush(self.queue, (when, next(self._order), payload))
        self._release()
        if self.queue and self.release_timer.is_canceled():
            self.release_timer.reset()

    def _release(self) -> None:
        now = time.monotonic()
        while self.queue and self.queue[0][0] <= now:
            self.pub.publish(heapq.heappop(self.queue)[2])
        if not self.queue:
            self.release_timer.cancel()

    def _on_diagnostics(self) -> None:
        self.diagnostics.update_status('OK', 'relaying')
        self.diagnostics.values.update(self.link.counts)
        self.diagnostics.values.update({'in_flight': len(self.queue) + self.link.held})
        self.diagnostics.publish()

    def _on_params(self, changed: dict) -> None:
        self.link.rates = self._rates(self.params.values())
        self.get_logger().info(f'fault rates changed: {changed}')

    def on_shutdown(self) -> None:
        """Report what never got delivered."""
        lost = len(self.queue) + self.link.held
        counts = ', '.join(f'{k} {v}' for k, v in self.link.counts.items())
        print(f'[fault_relay] {counts}; lost at exit {lost}', flush=True)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run tether_formation fault_relay``."""
    exit_process(run(FaultRelayNode, args))


if __name__ == '__main__':
    main()
