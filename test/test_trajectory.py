"""Validation and interpolation of commanded-length trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from tether_formation.control.trajectory import parse_length_trajectory, TrajectoryError

NAMES = ['tether_1', 'tether_2', 'tether_3']


def _points(times, lengths, rates=None):
    return [(t, p, [] if rates is None else r)
            for t, p, r in zip(times, lengths, rates if rates is not None else times)]


def test_hermite_interpolation_is_exact_for_cubics():
    def f(t):
        return np.array([1.0 + 0.1 * t - 0.02 * t ** 2 + 0.003 * t ** 3,
                         2.0 - 0.05 * t, 0.5 + 0.01 * t ** 2])

    def df(t):
        return np.array([0.1 - 0.04 * t + 0.009 * t ** 2, -0.05, 0.02 * t])

    times = [0.0, 1.3, 2.0, 4.5]
    prof = parse_length_trajectory(NAMES, _points(times, [f(t) for t in times],
                                                  [df(t) for t in times]))
    for t in np.linspace(0.0, 4.5, 37):
        value, rate = prof.sample(t)
        np.testing.assert_allclose(value, f(t), atol=1e-12)
        if 0.0 < t < 4.5:
            np.testing.assert_allclose(rate, df(t), atol=1e-12)
    # Ends are held, with zero rate.
    np.testing.assert_allclose(prof.sample(10.0)[0], f(4.5))
    np.testing.assert_allclose(prof.sample(10.0)[1], 0.0)


def test_reorders_joints_and_interpolates_linearly_without_rates():
    prof = parse_length_trajectory(['tether_3', 'tether_1', 'tether_2'],
                                   _points([0.0, 2.0], [[3.0, 1.0, 2.0], [5.0, 3.0, 4.0]]))
    np.testing.assert_allclose(prof.sample(1.0)[0], [2.0, 3.0, 4.0])
    np.testing.assert_allclose(prof.sample(1.0)[1], [1.0, 1.0, 1.0])


NAN = float('nan')


@pytest.mark.parametrize('names, points, match', [
    ([], _points([0.0], [[1.0]]), 'no joint names'),
    (['tether_1', 'tether_2', 'mast'], _points([0.0], [[1.0, 1.0, 1.0]]), 'unknown joint'),
    (['tether_1', 'tether_1', 'tether_2'], _points([0.0], [[1.0, 1.0, 1.0]]), 'duplicate'),
    (['tether_1', 'tether_2'], _points([0.0], [[1.0, 1.0]]), 'missing joint'),
    (NAMES, [], 'no points'),
    (NAMES, _points([0.0], [[1.0, 1.0]]), '2 positions for 3 joints'),
    (NAMES, [(0.0, [1.0, 1.0, 1.0], [0.0])], '1 velocities'),
    (NAMES, [(0.0, [1.0, 1.0, 1.0], [0.0] * 3), (1.0, [1.0] * 3, [])], 'some points only'),
    (NAMES, _points([0.0], [[1.0, NAN, 1.0]]), 'NaN or Inf'),
    (NAMES, _points([float('inf')], [[1.0, 1.0, 1.0]]), 'NaN or Inf'),
    (NAMES, _points([0.0], [[1.0, 0.0, 1.0]]), 'non-positive length'),
    (NAMES, _points([0.0], [[1.0, -2.0, 1.0]]), 'non-positive length'),
    (NAMES, _points([-1.0, 0.0], [[1.0] * 3, [1.0] * 3]), 'negative time'),
    (NAMES, _points([0.0, 1.0, 1.0], [[1.0] * 3] * 3), 'not strictly increasing at point 2'),
    (NAMES, _points([0.0, 2.0, 1.0], [[1.0] * 3] * 3), 'not strictly increasing'),
])
def test_rejections_name_the_reason(names, points, match):
    with pytest.raises(TrajectoryError, match=match):
        parse_length_trajectory(names, points)


def test_open_formation_may_omit_tether_3():
    prof = parse_length_trajectory(['tether_1', 'tether_2'], _points([0.0], [[1.0, 2.0]]),
                                   required=NAMES[:2])
    assert np.isnan(prof.lengths[0, 2])
