"""The two-body truth the eccentric-orbit tests compare with: Kepler's equation."""

from __future__ import annotations

import math


def kepler_true_anomaly(e: float, nu0: float, tau: float) -> float:
    """Return the true anomaly after ``tau`` (1 / mean motion) from ``nu0``, eccentricity ``e``.

    Newton's iteration on Kepler's equation M = E - e sin E, from the mean anomaly.
    """
    e0 = 2.0 * math.atan(math.sqrt((1.0 - e) / (1.0 + e)) * math.tan(nu0 / 2.0))
    mean = e0 - e * math.sin(e0) + tau
    ecc = mean
    for _ in range(50):
        ecc -= (ecc - e * math.sin(ecc) - mean) / (1.0 - e * math.cos(ecc))
    return 2.0 * math.atan2(math.sqrt(1.0 + e) * math.sin(ecc / 2.0),
                            math.sqrt(1.0 - e) * math.cos(ecc / 2.0))
