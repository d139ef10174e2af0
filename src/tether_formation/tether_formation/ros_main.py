"""The Jazzy start-up and shutdown pattern shared by every executable."""

from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from .ros_common import make_executor
from .ros_params import ConfigurationError


class ManagedNode(Node):
    """A node that can ask its executable to exit, and that flushes on shutdown."""

    exit_code: int | None = None

    def request_exit(self, code: int) -> None:
        """Leave the spin loop with ``code`` as the process exit status."""
        self.exit_code = code

    def on_shutdown(self) -> None:
        """Flush records and release resources (called once, also after Ctrl-C)."""


def run(factory: Callable[[], ManagedNode], args: list[str] | None = None) -> int:
    """Initialise rclpy, spin the node until it exits or is interrupted, shut down.

    Returns the process exit status: the node's own, 0 after Ctrl-C or SIGTERM, 2 when a
    parameter is invalid at start-up.
    """
    try:
        rclpy.init(args=args)
    except Exception as exc:  # rcl reports a malformed command line or params file here
        print(f'[FATAL] cannot start: {exc}', file=sys.stderr, flush=True)
        return 2
    node = None
    code = 0
    try:
        node = factory()
        executor = make_executor()
        executor.add_node(node)
        while rclpy.ok() and node.exit_code is None:
            executor.spin_once(timeout_sec=0.1)
        code = node.exit_code or 0
    except ConfigurationError as exc:
        print(f'[FATAL] {exc}', file=sys.stderr, flush=True)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    finally:
        if node is not None:
            node.on_shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
