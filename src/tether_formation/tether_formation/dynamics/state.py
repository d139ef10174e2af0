"""Coordinate maps between the model state, boundary-condition vectors and joint arrays.

The joint arrays are the SI content of a ``sensor_msgs/JointState`` on formation/state,
in the order of :data:`JOINT_NAMES`; the conversion here is ROS-free.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .geometry import relative_angle
from .model import FormationModel, STATE_SIZE
from .scaling import Scaling

JOINT_NAMES = ('theta_1', 'theta_2', 'tether_1', 'tether_2', 'tether_3')
TETHER_NAMES = ('tether_1', 'tether_2', 'tether_3')
BOUNDARY_NAMES = (
    'theta_rel_deg', 'dtheta_1', 'dtheta_2', 'Lambda_1', 'Lambda_2', 'dLambda_1', 'dLambda_2')


class JointNameError(ValueError):
    """A message's joint names do not fit what it must carry; the message says why."""


def joint_order(names: Sequence[str], wanted: Sequence[str],
                required: Sequence[str] | None = None, others: bool = False,
                what: str = 'message') -> list[int | None]:
    """Return where each of ``wanted`` stands in a message's joint names.

    The one check of joint names for every message the suite reads (states, commands,
    trajectories, references, bag records).

    Parameters
    ----------
    names : sequence of str
        The message's joint names, in the order of its values.
    wanted : sequence of str
        The names the caller reads, in the order it wants them.
    required : sequence of str or None
        The names that must be present (default: all of ``wanted``); the others of
        ``wanted`` are optional.
    others : bool
        Whether names outside ``wanted`` are allowed (and ignored).
    what : str
        What carries the names, for the message of an empty list.

    Returns
    -------
    list of int or None
        For each of ``wanted``, its index in ``names`` (None for an optional name that
        is absent).

    Raises
    ------
    JointNameError
        For no names, unknown (unless ``others``), duplicate or missing names; the
        message ends with what was expected.
    """
    names = list(names)
    wanted = list(wanted)
    required = wanted if required is None else list(required)
    if others:
        expected = f'each of {required} once'
    elif required == wanted:
        expected = f'exactly the names {wanted}'
    else:
        expected = f'the names {required}, optionally {[n for n in wanted if n not in required]}'
    if not names:
        raise JointNameError(f'{what} has no joint names; expected {expected}')
    unknown = [] if others else sorted(set(names) - set(wanted))
    if unknown:
        raise JointNameError(f'unknown joint names {unknown}; expected {expected}')
    if len(set(names)) != len(names):
        raise JointNameError(f'duplicate joint names in {names}; expected {expected}')
    missing = [n for n in required if n not in names]
    if missing:
        raise JointNameError(f'missing joint names {missing}; expected {expected}')
    return [names.index(n) if n in names else None for n in wanted]


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle in radians into ``(-pi, pi]``."""
    wrapped = np.mod(np.asarray(angle) + math.pi, 2.0 * math.pi) - math.pi
    wrapped = np.where(wrapped == -math.pi, math.pi, wrapped)
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


def state_from_boundary(boundary: Sequence[float], theta_1: float = 0.0) -> np.ndarray:
    """Build a full state from the paper's boundary-condition vector.

    Parameters
    ----------
    boundary : sequence of 7 floats
        ``[theta_1 - theta_2 (deg), theta_1', theta_2', Lambda_1, Lambda_2, Lambda_1',
        Lambda_2']``, nondimensional except the angle.
    theta_1 : float
        Orientation of tether 1 from the local vertical, rad.

    Returns
    -------
    numpy.ndarray
        The 8-element state.
    """
    b = np.asarray(boundary, dtype=float)
    if b.shape != (7,):
        raise ValueError(f'boundary: expected 7 values, got {b.size}')
    if not np.all(np.isfinite(b)) or not math.isfinite(theta_1):
        raise ValueError('boundary: values must be finite')
    theta_2 = theta_1 - math.radians(b[0])
    return np.array([theta_1, theta_2, b[3], b[4], b[1], b[2], b[5], b[6]])


def boundary_from_state(x: np.ndarray) -> np.ndarray:
    """Inverse of :func:`state_from_boundary` (drops the absolute orientation)."""
    return np.array([math.degrees(relative_angle(x)), x[4], x[5], x[2], x[3], x[6], x[7]])


def joint_arrays(x: np.ndarray, model: FormationModel, scaling: Scaling,
                 lengths: tuple[np.ndarray, np.ndarray] | None = None,
                 ) -> tuple[np.ndarray, np.ndarray]:
    """SI joint positions and velocities (order :data:`JOINT_NAMES`) of a model state.

    ``lengths`` (the three lengths and rates at ``x``) saves recomputing them.
    """
    lam, dlam = model.length_state(x) if lengths is None else lengths
    position = np.concatenate([x[0:2], scaling.to_metres(lam)])
    velocity = np.concatenate(
        [scaling.to_rad_per_second(x[4:6]), scaling.to_metres_per_second(dlam)])
    return position, velocity


def state_from_joint_arrays(position: Sequence[float], velocity: Sequence[float],
                            scaling: Scaling) -> np.ndarray:
    """Model state from SI joint positions and velocities (order :data:`JOINT_NAMES`).

    Only theta_1, theta_2, tether_1 and tether_2 are used: tether_3 follows from them.
    """
    p = np.asarray(position, dtype=float)
    v = np.asarray(velocity, dtype=float)
    x = np.empty(STATE_SIZE)
    x[0:2] = p[0:2]
    x[2:4] = scaling.to_lambda(p[2:4])
    x[4:6] = scaling.to_theta_rate(v[0:2])
    x[6:8] = scaling.to_lambda_rate(v[2:4])
    return x
