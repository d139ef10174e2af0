"""The one receive path of formation/state and formation/tension_cmd.

A JointState arrives as CDR bytes (a raw subscription) or as rclpy's message. Bytes of
the simulator's or the controller's own layout are read in place
(:class:`~.joint_state_wire.JointStateWire`); any other bytes by
:func:`~.joint_state_wire.joint_state_from_cdr`, with rclpy as the last resort. Whichever
way they came, :func:`read_state` and :func:`read_command` put the values in one order and
validate them in one place, so that every node accepts and refuses the same messages for
the same reasons.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .joint_state_wire import CdrError, CdrStamp, joint_state_from_cdr, JointStateLike, \
    JointStateWire
from ..dynamics.state import JOINT_NAMES, joint_order, JointNameError, TETHER_NAMES


class StateMessageError(ValueError):
    """A JointState on formation/state was rejected; the message says why."""


class CommandMessageError(ValueError):
    """A JointState on formation/tension_cmd was rejected; the message says why."""


class ReceivedState(NamedTuple):
    """A validated formation/state (SI).

    Attributes
    ----------
    stamp : CdrStamp
        The header stamp (``sec``, ``nanosec``).
    position, velocity : numpy.ndarray
        The five joints in the order of JOINT_NAMES, finite; tether_3 of an open
        formation, which a state may omit, is NaN.
    effort : numpy.ndarray
        The tensions of the three tethers, N (zero where the message gives none).
    """

    stamp: CdrStamp
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    @property
    def stamp_ns(self) -> int:
        """The stamp in integer nanoseconds."""
        return self.stamp.sec * 1_000_000_000 + self.stamp.nanosec


class ReceivedCommand(NamedTuple):
    """A validated formation/tension_cmd (SI, tether order).

    Attributes
    ----------
    stamp : CdrStamp
        The header stamp.
    effort : numpy.ndarray
        The three tensions, N, finite.
    position : numpy.ndarray or None
        The commanded lengths, m, when the command gives one per tether (else None).
    """

    stamp: CdrStamp
    effort: np.ndarray
    position: np.ndarray | None

    @property
    def stamp_ns(self) -> int:
        """The stamp in integer nanoseconds."""
        return self.stamp.sec * 1_000_000_000 + self.stamp.nanosec


def _message(data: bytes | JointStateLike, error: type[ValueError]) -> JointStateLike:
    if not isinstance(data, (bytes, bytearray, memoryview)):
        return data
    try:
        return joint_state_from_cdr(bytes(data))
    except CdrError as exc:
        raise error(str(exc)) from None


def _stamp(msg: JointStateLike) -> CdrStamp:
    return CdrStamp(int(msg.header.stamp.sec), int(msg.header.stamp.nanosec))


def _check_state(position: np.ndarray, velocity: np.ndarray, present: np.ndarray) -> None:
    if not (np.isfinite(position[present]).all() and np.isfinite(velocity[present]).all()):
        raise StateMessageError('NaN or Inf in positions or velocities')
    if not (position[2:5][present[2:5]] > 0.0).all():
        raise StateMessageError(f'non-positive tether length in {position[2:].tolist()}')


def read_state(data: bytes | JointStateLike,
               wire: JointStateWire | None = None) -> ReceivedState:
    """Read and validate a formation/state given as CDR bytes or as a message.

    Parameters
    ----------
    data : bytes or JointState-like
        The raw bytes as they arrived, or a message (rclpy's, or one read from bytes).
    wire : JointStateWire, optional
        The layout of JOINT_NAMES, to read its bytes in place.

    Returns
    -------
    ReceivedState
        The same fields whichever way the message came.

    Raises
    ------
    StateMessageError
        For bytes that are no JointState, missing, unknown or repeated names (tether_3
        may be missing), sizes that do not match the names, NaN/Inf or non-positive
        lengths.
    """
    fields = wire.decode(data) if wire is not None and isinstance(data, bytes) else None
    if fields is not None:
        sec, nanosec, position, velocity, effort = fields
        stamp, effort = CdrStamp(sec, nanosec), effort[2:5]
        present = np.ones(5, dtype=bool)
    else:
        msg = _message(data, StateMessageError)
        stamp, names = _stamp(msg), list(msg.name)
        try:
            order = joint_order(names, JOINT_NAMES, JOINT_NAMES[:4], what='state')
        except JointNameError as exc:
            raise StateMessageError(str(exc)) from None
        if len(msg.position) != len(names) or len(msg.velocity) != len(names):
            raise StateMessageError(
                f'{len(names)} names but {len(msg.position)} positions and '
                f'{len(msg.velocity)} velocities')
        given = [j for j, i in enumerate(order) if i is not None]
        at = [order[j] for j in given]
        position, velocity = np.full(5, np.nan), np.full(5, np.nan)
        position[given] = np.asarray(msg.position, dtype=float)[at]
        velocity[given] = np.asarray(msg.velocity, dtype=float)[at]
        effort = np.zeros(3)
        if len(msg.effort) == len(names):
            by_name = dict(zip(names, msg.effort))
            effort = np.array([float(by_name.get(n, 0.0)) for n in TETHER_NAMES])
        present = np.array([i is not None for i in order])
    _check_state(position, velocity, present)
    return ReceivedState(stamp, position, velocity, effort)


def read_command(data: bytes | JointStateLike,
                 wire: JointStateWire | None = None) -> ReceivedCommand:
    """Read and validate a formation/tension_cmd given as CDR bytes or as a message.

    Parameters
    ----------
    data : bytes or JointState-like
        The raw bytes as they arrived, or a message.
    wire : JointStateWire, optional
        The layout of TETHER_NAMES, to read its bytes in place.

    Returns
    -------
    ReceivedCommand
        The same fields whichever way the message came.

    Raises
    ------
    CommandMessageError
        For bytes that are no JointState, names other than the three tethers (each once),
        other than three efforts, or NaN/Inf in the efforts.
    """
    fields = wire.decode(data) if wire is not None and isinstance(data, bytes) else None
    if fields is not None:
        sec, nanosec, position, _, effort = fields
        stamp = CdrStamp(sec, nanosec)
    else:
        msg = _message(data, CommandMessageError)
        stamp = _stamp(msg)
        try:
            order = joint_order(list(msg.name), TETHER_NAMES, what='command')
        except JointNameError as exc:
            raise CommandMessageError(str(exc)) from None
        if len(msg.effort) != 3:
            raise CommandMessageError(f'expected 3 efforts, got {len(msg.effort)}')
        effort = np.asarray(msg.effort, dtype=float)[order]
        position = np.asarray(msg.position, dtype=float)[order] \
            if len(msg.position) == 3 else None
    if not np.isfinite(effort).all():
        raise CommandMessageError(f'NaN or Inf in efforts {effort.tolist()}')
    return ReceivedCommand(stamp, effort, position)
