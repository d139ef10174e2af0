"""Commanded-length profiles: validation of incoming trajectories and interpolation.

A profile is a list of points (time from start, three lengths, optionally three length
rates), unit-agnostic (the controller feeds it seconds, metres and m/s). Between points it
is a cubic Hermite curve when rates are given and linear otherwise; before the first point
and after the last it holds the end values.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from functools import cached_property
from typing import Sequence

import numpy as np

from ..dynamics.state import (
    JOINT_NAMES, joint_order, JointNameError, state_from_joint_arrays, TETHER_NAMES,
)


class TrajectoryError(ValueError):
    """A commanded-length trajectory was rejected; the message says why."""


@dataclass(frozen=True)
class LengthProfile:
    """A validated commanded-length profile.

    Attributes
    ----------
    times : numpy.ndarray
        Strictly increasing times from start, shape (N,), first >= 0.
    lengths : numpy.ndarray
        Commanded lengths, shape (N, 3), all > 0, tethers in :data:`TETHER_NAMES` order.
    rates : numpy.ndarray or None
        Commanded length rates, shape (N, 3), or None (linear interpolation).
    """

    times: np.ndarray
    lengths: np.ndarray
    rates: np.ndarray | None = None

    @property
    def duration(self) -> float:
        """Time of the last point."""
        return float(self.times[-1])

    @property
    def final_lengths(self) -> np.ndarray:
        """Lengths held after the last point."""
        return self.lengths[-1].copy()

    @cached_property
    def _pieces(self) -> tuple[list[float], np.ndarray, np.ndarray]:
        """Point times, interval lengths and per-interval polynomial coefficients.

        On interval i, with ``s`` from 0 to 1, the value is ``[1, s, s^2, s^3] @ c[i]``
        (the cubic Hermite of the end values and rates; linear without rates). Computed
        once: the controller samples the profile at every state.
        """
        h = np.diff(self.times)
        p0, p1 = self.lengths[:-1], self.lengths[1:]
        coeffs = np.zeros((h.size, 4, 3))
        coeffs[:, 0] = p0
        if self.rates is None:
            coeffs[:, 1] = p1 - p0
        else:
            m0, m1 = self.rates[:-1] * h[:, None], self.rates[1:] * h[:, None]
            coeffs[:, 1] = m0
            coeffs[:, 2] = -3.0 * p0 - 2.0 * m0 + 3.0 * p1 - m1
            coeffs[:, 3] = 2.0 * p0 + m0 - 2.0 * p1 + m1
        return self.times.tolist(), h, coeffs

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Commanded lengths and rates at time ``t`` from start (held, rate zero, outside)."""
        times, steps, coeffs = self._pieces
        if t < times[0] or len(times) == 1:
            return self.lengths[0].copy(), np.zeros(3)
        if t >= times[-1]:
            return self.lengths[-1].copy(), np.zeros(3)
        i = bisect.bisect_right(times, t) - 1
        h = steps[i]
        s = (t - times[i]) / h
        c = coeffs[i]
        value = np.array([1.0, s, s * s, s * s * s]) @ c
        rate = np.array([0.0, 1.0, 2.0 * s, 3.0 * s * s]) @ c / h
        return value, rate

    def sample_many(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`sample` at each of the times ``t`` (K,): lengths and rates (K, 3).

        The same arithmetic per time, so the same values to the last bit.
        """
        times, steps, coeffs = self._pieces
        t = np.asarray(t, dtype=float)
        value = np.repeat(self.lengths[-1][None, :], t.size, axis=0)
        rate = np.zeros((t.size, 3))
        value[t < times[0]] = self.lengths[0]
        inside = (t >= times[0]) & (t < times[-1])
        if len(times) == 1 or not inside.any():
            return value, rate
        ti = t[inside]
        i = np.searchsorted(times, ti, side='right') - 1
        h = steps[i]
        s = (ti - np.asarray(times)[i]) / h
        c = coeffs[i]
        one, zero = np.ones_like(s), np.zeros_like(s)
        value[inside] = np.matmul(np.stack([one, s, s * s, s * s * s], axis=1)[:, None, :],
                                  c)[:, 0]
        rate[inside] = np.matmul(np.stack([zero, one, 2.0 * s, 3.0 * s * s], axis=1)[:, None, :],
                                 c)[:, 0] / h[:, None]
        return value, rate


def _finite(values: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(values)))


def parse_length_trajectory(
        joint_names: Sequence[str],
        points: Sequence[tuple[float, Sequence[float], Sequence[float]]],
        required: Sequence[str] = TETHER_NAMES) -> LengthProfile:
    """Validate the content of a commanded-length trajectory and build its profile.

    Parameters
    ----------
    joint_names : sequence of str
        Names of the trajectory's joints, in the order of each point's values.
    points : sequence of (time, positions, velocities)
        Time from start, the lengths and (possibly empty) length rates per point.
    required : sequence of str
        Tether names that must be present (``tether_3`` may be omitted only for an open
        formation, in which case it is held at its current value by the caller).

    Returns
    -------
    LengthProfile
        Lengths and rates reordered to :data:`TETHER_NAMES` (a missing optional tether
        gets NaN, which the caller replaces).

    Raises
    ------
    TrajectoryError
        With the first reason the trajectory is unacceptable.
    """
    names = list(joint_names)
    try:
        joint_order(names, TETHER_NAMES, required, what='trajectory')
    except JointNameError as exc:
        raise TrajectoryError(str(exc)) from None
    if len(points) == 0:
        raise TrajectoryError('trajectory has no points')

    n_pts, n_j = len(points), len(names)
    times = np.empty(n_pts)
    lengths = np.full((n_pts, 3), np.nan)
    rates = np.full((n_pts, 3), np.nan)
    with_rates = None
    columns = [TETHER_NAMES.index(n) for n in names]
    for k, (t, pos, vel) in enumerate(points):
        pos_a = np.asarray(pos, dtype=float)
        vel_a = np.asarray(vel, dtype=float)
        if pos_a.shape != (n_j,):
            raise TrajectoryError(
                f'point {k}: {pos_a.size} positions for {n_j} joints')
        has_rates = vel_a.size > 0
        if has_rates and vel_a.shape != (n_j,):
            raise TrajectoryError(
                f'point {k}: {vel_a.size} velocities for {n_j} joints')
        if with_rates is None:
            with_rates = has_rates
        elif with_rates != has_rates:
            raise TrajectoryError(f'point {k}: velocities given for some points only')
        if not np.isfinite(t) or not _finite(pos_a) or not _finite(vel_a):
            raise TrajectoryError(f'point {k}: NaN or Inf in time, positions or velocities')
        if np.any(pos_a <= 0.0):
            raise TrajectoryError(f'point {k}: non-positive length {pos_a.tolist()}')
        times[k] = t
        lengths[k, columns] = pos_a
        if has_rates:
            rates[k, columns] = vel_a
    if times[0] < 0.0:
        raise TrajectoryError(f'negative time_from_start {times[0]} at point 0')
    steps = np.diff(times)
    if np.any(steps <= 0.0):
        bad = int(np.argmax(steps <= 0.0)) + 1
        raise TrajectoryError(
            f'time_from_start not strictly increasing at point {bad} '
            f'({times[bad - 1]} then {times[bad]})')
    return LengthProfile(times, lengths, rates if with_rates else None)


@dataclass(frozen=True)
class Reference:
    """A validated optimal reference (formation/reference content), nondimensional.

    Attributes
    ----------
    times : numpy.ndarray
        tau from the plan's start (K,), strictly increasing from 0.
    states : numpy.ndarray
        States (8, K).
    tensions : numpy.ndarray
        Tensions (3, K).
    """

    times: np.ndarray
    states: np.ndarray
    tensions: np.ndarray


def parse_reference(joint_names: Sequence[str],
                    points: Sequence[tuple[float, Sequence[float], Sequence[float],
                                           Sequence[float]]],
                    scaling) -> Reference:
    """Validate the content of a formation/reference trajectory (SI) and convert it.

    Parameters
    ----------
    joint_names : sequence of str
        Must hold every name of :data:`JOINT_NAMES`.
    points : sequence of (time_s, positions, velocities, efforts)
        One entry per point, values in the order of ``joint_names``; efforts are the
        tensions of the tethers (N), zero for the angles.
    scaling : Scaling
        SI to nondimensional units.

    Raises
    ------
    TrajectoryError
        With the first reason the reference is unacceptable.
    """
    try:
        order = joint_order(joint_names, JOINT_NAMES, others=True, what='reference')
    except JointNameError as exc:
        raise TrajectoryError(f'reference: {exc}') from None
    if len(points) < 2:
        raise TrajectoryError(f'reference has {len(points)} points; at least 2 are needed')
    n_j = len(joint_names)
    times = np.empty(len(points))
    pos = np.empty((len(points), 5))
    vel = np.empty((len(points), 5))
    eff = np.empty((len(points), 5))
    for k, (t, p, v, e) in enumerate(points):
        arrays = [np.asarray(a, dtype=float) for a in (p, v, e)]
        if any(a.shape != (n_j,) for a in arrays):
            raise TrajectoryError(f'reference point {k}: positions, velocities and efforts '
                                  f'need {n_j} values each')
        if not (np.isfinite(t) and all(_finite(a) for a in arrays)):
            raise TrajectoryError(f'reference point {k}: NaN or Inf')
        times[k] = t
        pos[k], vel[k], eff[k] = (a[order] for a in arrays)
    if times[0] != 0.0 or np.any(np.diff(times) <= 0.0):
        raise TrajectoryError('reference time_from_start must start at 0 and increase '
                              'strictly')
    if np.any(pos[:, 2:] <= 0.0):
        raise TrajectoryError('reference has a non-positive tether length')
    states = np.array([state_from_joint_arrays(p, v, scaling) for p, v in zip(pos, vel)]).T
    return Reference(np.asarray(scaling.to_tau(times)), states,
                     np.asarray(scaling.to_u(eff[:, 2:5])).T)
