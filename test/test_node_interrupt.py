"""A Ctrl-C that lands inside a C extension is still a Ctrl-C for the node's exit status.

A SIGINT while the simulator's markers convert a CasADi matrix came out of the conversion
as a SystemError caused by the KeyboardInterrupt; one while the recorder deserialised a
message came out of rclpy as a TypeError. Either made the node exit with 1. One while
the simulator was still being built took the context down under its constructor's
publish, which then failed, and the node exited with 2 as if it could not be created.
"""

from __future__ import annotations

import pytest

import rclpy
from std_msgs.msg import String
from tether_formation.ros.node_main import interrupted, ManagedNode, run

pytestmark = pytest.mark.ros


def test_an_interrupt_and_what_it_causes_are_recognised():
    assert interrupted(KeyboardInterrupt())
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise SystemError('returned a result with an exception set') from exc
    except SystemError as exc:
        assert interrupted(exc)
    assert not interrupted(SystemError('a real one'))
    assert not interrupted(ValueError('bad input'))


def test_a_cycle_of_causes_ends():
    a, b = ValueError('a'), ValueError('b')
    a.__cause__, b.__cause__ = b, a
    assert not interrupted(a)


class _Raising(ManagedNode):
    """A node whose first timer callback fails as a callback inside rclpy's C code would."""

    disguised = True  # a TypeError caused by a Ctrl-C; otherwise a real ValueError
    flushed = False

    def __init__(self) -> None:
        super().__init__('interrupt_probe')
        self.create_timer(0.01, self._fail)

    def _fail(self) -> None:
        if not self.disguised:
            raise ValueError('a real one')
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise TypeError('Unable to convert function return value') from exc

    def on_shutdown(self) -> None:
        type(self).flushed = True


def test_a_disguised_interrupt_in_a_callback_exits_0_after_flushing():
    _Raising.flushed = False
    assert run(_Raising, ['interrupt_probe']) == 0
    assert _Raising.flushed


def test_a_real_error_in_a_callback_is_not_swallowed():
    class Failing(_Raising):
        disguised = False

    with pytest.raises(ValueError, match='a real one'):
        run(Failing, ['interrupt_probe'])
    assert Failing.flushed


class _BuiltDuringCtrlC(ManagedNode):
    """A node whose constructor publishes after a Ctrl-C has shut the context down."""

    def __init__(self) -> None:
        super().__init__('interrupt_probe')
        publisher = self.create_publisher(String, 'probe', 1)
        rclpy.shutdown()  # what rclpy's SIGINT handler does
        publisher.publish(String(data='late'))


class _Refused(ManagedNode):
    """A node the middleware refuses while the context is up."""

    def __init__(self) -> None:
        raise RuntimeError('refused')


def test_a_ctrl_c_while_the_node_is_built_is_the_shutdown_not_a_failure():
    assert run(_BuiltDuringCtrlC, ['interrupt_probe']) == 0


def test_a_node_that_cannot_be_created_still_exits_2(capsys):
    assert run(_Refused, ['interrupt_probe']) == 2
    assert 'cannot create the node: refused' in capsys.readouterr().err
