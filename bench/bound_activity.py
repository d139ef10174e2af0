"""Which bounds of an optimum are weakly active: neither clearly on nor clearly off.

A bound is strongly active when the variable sits on it with a multiplier of the size of
the others, and clearly inactive when the variable is well away from it. In between are
the bounds where a tension enters or leaves a constrained arc tangentially: the variable
is near its bound and the multiplier near zero. At such a point strict complementarity
fails, and a primal-dual interior-point method converges only linearly there (the gap
halves per Newton step until it reaches about sqrt(mu / curvature)). A finer grid puts
nodes closer to each junction, so it has more of them: this is what the planning bench
counts next to the iterations each grid needs.
"""

from __future__ import annotations

import numpy as np


def weakly_active(values: np.ndarray, multipliers: np.ndarray, lower: np.ndarray,
                  upper: np.ndarray, gap_tol: float = 1e-2, ratio: float = 1e-2
                  ) -> np.ndarray:
    """Return a mask of the bounded variables whose nearer bound is weakly active.

    Parameters
    ----------
    values, multipliers : numpy.ndarray
        The variables at an optimum and their bound multipliers (IPOPT's ``lam_x``: one
        signed value per variable).
    lower, upper : numpy.ndarray
        Their bounds; a variable fixed by them (equal) or unbounded is never counted.
    gap_tol : float
        Largest distance to the bound, in the variables' units, of a weakly active one.
    ratio : float
        Largest multiplier of a weakly active bound over the median multiplier of the
        bounds the variables sit on (closer than ``1e-6 * gap_tol``): the multipliers of
        a collocation NLP scale with the interval length, so only a relative size says
        whether one is small.

    Returns
    -------
    numpy.ndarray
        Boolean mask, True where the variable is within ``gap_tol`` of its nearer bound
        and that bound's multiplier is below ``ratio`` of the median.
    """
    x, z = np.asarray(values, dtype=float), np.abs(np.asarray(multipliers, dtype=float))
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    if not (x.shape == z.shape == lo.shape == hi.shape):
        raise ValueError('values, multipliers and bounds must have the same shape')
    gap = np.minimum(np.abs(x - lo), np.abs(hi - x))
    bounded = (lo < hi) & np.isfinite(gap)
    on_bound = bounded & (gap < 1e-6 * gap_tol)
    if not on_bound.any():
        return np.zeros(x.shape, dtype=bool)
    reference = float(np.median(z[on_bound]))
    return bounded & (gap < gap_tol) & (z < ratio * reference)
