"""Triangle geometry of the formation: light functions of angles and lengths (no CasADi)."""

from __future__ import annotations

import math

import numpy as np


def relative_angle(x: np.ndarray) -> float:
    """Relative angle ``theta_1 - theta_2`` wrapped into ``(-pi, pi]``, rad."""
    rel = math.remainder(float(x[0] - x[1]), 2.0 * math.pi)
    return math.pi if rel == -math.pi else rel


def lambda_3(lam1: float, lam2: float, theta_rel: float) -> float:
    """Length of tether 3 from the law of cosines (``theta_rel`` in rad)."""
    return math.sqrt(lam1 ** 2 + lam2 ** 2 + 2.0 * lam1 * lam2 * math.cos(theta_rel))


def theta_rel_for_lambda_3(lam1: float, lam2: float, lam3: float) -> float:
    """Relative angle (rad, in ``(-pi, 0)``) that gives tether 3 the length ``lam3``."""
    c = (lam3 ** 2 - lam1 ** 2 - lam2 ** 2) / (2.0 * lam1 * lam2)
    if not -1.0 < c < 1.0:
        raise ValueError(
            f'Lambda_3 = {lam3} cannot close a triangle with sides {lam1} and {lam2}')
    return -math.acos(c)
