"""What the libration feedback does when its correction would push a tension past a limit.

The LQR correction is one vector over the three tethers: near a degenerate triangle its
parts only work together (a slack tether cannot lengthen while the others pull it in).
Clipping each tension on its own (``clip``) drops the part that would cross a limit and
keeps the others, so the tethers within the limits get a correction made for a command
that is not sent. ``scale`` keeps its direction instead: the whole correction is shortened
until every tension Eq. 22 alone keeps within the limits stays there, so a saturating
correction gives way to Eq. 22 rather than turning into another one. A tether that Eq. 22
alone already drives past a limit is clipped there, as before; it does not shorten the
others' correction.
"""

from __future__ import annotations

import casadi as ca


def scaled_command(plain: ca.SX, raw: ca.SX, lo: ca.SX, hi: ca.SX, tethers: int) -> ca.SX:
    """Return Eq. 22 plus its correction shortened to the tension limits (SX, clipped).

    Parameters
    ----------
    plain : casadi.SX
        Eq. 22 alone (3,), in command units.
    raw : casadi.SX
        Eq. 22 with the whole correction (3,), in the same units.
    lo, hi : casadi.SX
        The tension limits.
    tethers : int
        The tethers that carry tension (3 closed, 2 open).

    Returns
    -------
    casadi.SX
        ``plain + s (raw - plain)`` within ``[lo, hi]``, with the largest ``s`` in [0, 1]
        that keeps every tension ``plain`` holds within the limits inside them; ``raw``
        itself (clipped) when nothing saturates, to the bit.
    """
    step = raw - plain
    share = ca.SX(1.0)
    saturated = ca.SX(0)
    for j in range(tethers):
        inside = ca.logic_and(plain[j] >= lo, plain[j] <= hi)
        above = ca.logic_and(inside, raw[j] > hi)
        below = ca.logic_and(inside, raw[j] < lo)
        # Only where a bound is crossed is the step nonzero, so the divisions are safe.
        share = ca.fmin(share, ca.if_else(above, (hi - plain[j]) / step[j],
                                          ca.if_else(below, (lo - plain[j]) / step[j], 1.0)))
        saturated = ca.logic_or(saturated, ca.logic_or(above, below))
    unchanged = ca.fmin(ca.fmax(raw, lo), hi)
    shortened = ca.fmin(ca.fmax(plain + share * step, lo), hi)
    return ca.if_else(saturated, shortened, unchanged)
