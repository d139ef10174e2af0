"""The Jazzy start-up and shutdown pattern shared by every executable."""

from __future__ import annotations

import os
import sys
from typing import Callable, NoReturn

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import remove_ros_args

from .common import make_executor
from .params import set_command_line
from ..interface.param_schema import ConfigurationError
from ..schemas.executables import EXECUTABLE_SPECS


def _first_line(exc: Exception) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)


def interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` is, or was caused by, a Ctrl-C (``KeyboardInterrupt``).

    A SIGINT that lands while a callback is inside a C extension leaves the extension with
    an exception set, and Python reports another exception whose cause is the
    ``KeyboardInterrupt``: a ``SystemError`` from CasADi converting a matrix to an array, a
    ``TypeError`` from rclpy's pybind11 deserialisation.
    """
    seen: set[int] = set()
    current: BaseException | None = exc
    while current is not None and id(current) not in seen:
        if isinstance(current, KeyboardInterrupt):
            return True
        seen.add(id(current))
        current = current.__cause__ or current.__context__
    return False


def _security_hint() -> str:
    if os.environ.get('ROS_SECURITY_ENABLE', '').lower() != 'true':
        return ''
    return ('\n[FATAL] ROS_SECURITY_ENABLE is true: SROS2 needs a DDS built with its '
            'security plugins and a keystore with an enclave for this node '
            f'(ROS_SECURITY_KEYSTORE={os.environ.get("ROS_SECURITY_KEYSTORE", "unset")}). '
            'The Fast DDS of the PyPI wheels has no security plugins; unset '
            'ROS_SECURITY_ENABLE or use a ROS 2 install whose DDS has them (doc/world.md, '
            'Security).')


class ManagedNode(Node):
    """A node that can ask its executable to exit, and that flushes on shutdown."""

    exit_code: int | None = None

    def __init__(self, node_name: str, **kwargs) -> None:
        # rclpy does not keep a node's own command line; ParameterSet needs it to tell
        # shared parameter-file entries from ones aimed at this node.
        self.cli_args: list[str] = list(kwargs.get('cli_args') or [])
        super().__init__(node_name, **kwargs)

    def request_exit(self, code: int) -> None:
        """Leave the spin loop with ``code`` as the process exit status."""
        self.exit_code = code

    def on_shutdown(self) -> None:
        """Flush records and release resources (called once, also after Ctrl-C)."""


def help_text(factory: Callable[[], ManagedNode], argv: list[str]) -> str | None:
    """Return the usage of an executable asked for ``-h``/``--help`` (outside --ros-args).

    It is the node module's docstring and its parameters; None when help was not asked
    for (the node then starts).
    """
    if not any(a in ('-h', '--help') for a in remove_ros_args(argv)[1:]):
        return None
    module = sys.modules[factory.__module__]
    executable = os.path.basename(argv[0]) if argv else ''
    lines = [(module.__doc__ or '').strip(), '',
             f'usage: ros2 run tether_formation {executable} [--ros-args --params-file FILE '
             '-p name:=value -r from:=to ...]', '', 'parameters:']
    for spec in EXECUTABLE_SPECS.get(executable, ()):
        read_only = ', read-only' if spec.read_only else ''
        lines.append(f'  {spec.name} (default {spec.default}{read_only}): {spec.describe()}')
    return '\n'.join(lines)


def exit_process(code: int) -> NoReturn:
    """End an executable with ``code`` after :func:`run`, skipping the interpreter's teardown.

    :func:`run` has flushed every record by then (``on_shutdown``). The teardown is
    skipped because rclpy's finalisers can spin for ever at exit: a simulator was seen at
    93 % CPU in ``EventHandler.__exit__`` for minutes after its run had ended.
    """
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def run(factory: Callable[[], ManagedNode], args: list[str] | None = None) -> int:
    """Initialise rclpy, spin the node until it exits or is interrupted, shut down.

    Returns the process exit status: the node's own, 0 after Ctrl-C or SIGTERM, 2 when a
    parameter is invalid at start-up.
    """
    text = help_text(factory, sys.argv if args is None else args)
    if text is not None:
        try:
            print(text, flush=True)
        except BrokenPipeError:  # ``--help | head``: the reader has seen enough
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    set_command_line(args)
    try:
        rclpy.init(args=args)
    except Exception as exc:  # rcl reports a malformed command line or params file here
        print(f'[FATAL] cannot start: {exc}', file=sys.stderr, flush=True)
        return 2
    node = None
    code = 0
    try:
        try:
            node = factory()
        except RuntimeError as exc:
            if not rclpy.ok():
                # A Ctrl-C while the node was being built: rclpy's handler took the
                # context down under a publish of the constructor. The shutdown, no error.
                return 0
            # rclpy's RCLError (the middleware refused the node: security, for one) has no
            # public name in Jazzy; its public base is RuntimeError.
            print(f'[FATAL] cannot create the node: {_first_line(exc)}{_security_hint()}',
                  file=sys.stderr, flush=True)
            return 2
        executor = make_executor()
        executor.add_node(node)
        while rclpy.ok() and node.exit_code is None:
            try:
                executor.spin_once(timeout_sec=0.1)
            except RuntimeError:
                if rclpy.ok():
                    raise
                # The EventsExecutor can fail to hand a callback its message while Ctrl-C
                # takes the context down: that is the shutdown, not an error.
                break
        code = node.exit_code or 0
    except ConfigurationError as exc:
        print(f'[FATAL] {exc}', file=sys.stderr, flush=True)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    except Exception as exc:  # noqa: B902 - only a Ctrl-C in disguise is swallowed
        if not interrupted(exc):
            raise
        code = 0  # a Ctrl-C inside a C extension: the same interruption
    finally:
        if node is not None:
            node.on_shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
