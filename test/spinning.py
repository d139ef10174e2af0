"""Bounded spinning of the nodes of an in-process test: what every peer node shares."""

from __future__ import annotations

import time
from typing import Callable

from rclpy.executors import Executor


class Spinning:
    """Spin ``self.executor`` (the node under test and the test's own node) with bounds."""

    executor: Executor

    def spin_until(self, done: Callable[[], object], what: str = 'the nodes',
                   timeout_s: float = 20.0) -> None:
        """Spin until ``done()`` is true; fail after ``timeout_s`` of wall time."""
        deadline = time.monotonic() + timeout_s
        while not done():
            if time.monotonic() > deadline:
                raise TimeoutError(f'timed out waiting for {what}')
            self.executor.spin_once(timeout_sec=0.01)

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds`` of wall time."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)
