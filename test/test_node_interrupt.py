"""A Ctrl-C that lands inside a C extension is still a Ctrl-C for the node's exit status.

A SIGINT while the simulator's markers convert a CasADi matrix came out of the conversion
as a SystemError caused by the KeyboardInterrupt, and the simulator exited with 1.
"""

from __future__ import annotations

import pytest

from tether_formation.ros.node_main import interrupted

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
