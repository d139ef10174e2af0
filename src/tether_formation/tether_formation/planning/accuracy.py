"""The collocation error of a plan, and the mesh refinement that bounds it.

A collocated plan says that its states follow from its tensions (linear between nodes)
through the dynamics. Integrating those tensions accurately across each interval, from
either end, and comparing with the state the plan has at the other end measures how far
the collocation is from the dynamics there: the local error of the Hermite-Simpson
transcription, ``O(h^5)`` per interval on a smooth solution. The estimate of an interval is
the larger of the forward and the backward defect (largest absolute state difference,
nondimensional: rad, L, and their rates). Taking both makes the estimate invariant under
the time-reversal mirror (:mod:`.symmetry`), so a deployment and its mirrored retrieval
refine onto mirrored grids, and it bounds the forward defect that an independent check
computes.

:func:`refine_fractions` splits the intervals whose estimate exceeds the tolerance, each
into as many pieces as the local order says it needs.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

import numpy as np

from .collocated import CollocatedPlan
from ..dynamics.integrator import RampedTensionIntegrator
from ..dynamics.model import FormationModel

# Order of the local error of Hermite-Simpson in the interval length (the global one is 4);
# the split rule uses the global order, which is conservative where the local one holds.
LOCAL_ORDER = 5
SPLIT_ORDER = 4
# Largest number of pieces one interval is cut into in one refinement round.
MAX_SPLIT = 4


@dataclass(frozen=True)
class CollocationError:
    """Per-interval collocation error of a plan (nondimensional).

    Attributes
    ----------
    per_interval : numpy.ndarray
        Estimate of each interval (N,): the larger of its forward and backward defects.
    forward : numpy.ndarray
        The forward defect alone (N,): the state at the next node against the integration
        from the node before it.
    components : numpy.ndarray
        The largest estimate per state component (8,).
    node_times : numpy.ndarray
        The grid (N + 1,), tau.
    """

    per_interval: np.ndarray
    forward: np.ndarray
    components: np.ndarray
    node_times: np.ndarray

    @property
    def max(self) -> float:  # noqa: A003
        """Largest estimate over the intervals."""
        return float(self.per_interval.max(initial=0.0))

    @property
    def worst_interval(self) -> int:
        """Index of the interval with the largest estimate."""
        return int(np.argmax(self.per_interval))

    def summary(self, tolerance: float | None = None) -> dict[str, Any]:
        """Return the plan.json form (``tolerance``: the accuracy asked for, if any)."""
        out: dict[str, Any] = {
            'max': self.max, 'max_forward': float(self.forward.max(initial=0.0)),
            'worst_interval': self.worst_interval,
            'components': self.components.tolist(),
            'per_interval': self.per_interval.tolist(),
        }
        if tolerance is not None:
            out.update(tolerance=tolerance, met=bool(self.max <= tolerance))
        return out


class CollocationErrorEstimator:
    """Estimates the collocation error of plans of one model (keeps its integrator).

    Parameters
    ----------
    model : FormationModel
        The model the plans were made with.
    rel_tol, abs_tol : float
        Tolerances of the integration (far below any collocation error of interest).
    """

    def __init__(self, model: FormationModel, rel_tol: float = 1e-11,
                 abs_tol: float = 1e-13) -> None:
        self.integrator = RampedTensionIntegrator(model, rel_tol, abs_tol)

    def estimate(self, plan: CollocatedPlan) -> CollocationError:
        """Integrate each interval of ``plan`` from both ends and compare with the other."""
        t, x, u = plan.node_times, plan.node_states, plan.node_tensions
        n = t.size - 1
        fwd = np.empty((x.shape[0], n))
        bwd = np.empty((x.shape[0], n))
        for k in range(n):
            h = float(t[k + 1] - t[k])
            fwd[:, k] = self.integrator.step(x[:, k], u[:, k], u[:, k + 1], h) - x[:, k + 1]
            bwd[:, k] = self.integrator.step(x[:, k + 1], u[:, k + 1], u[:, k], -h) - x[:, k]
        both = np.maximum(np.abs(fwd), np.abs(bwd))
        return CollocationError(both.max(axis=0), np.abs(fwd).max(axis=0), both.max(axis=1),
                                t.copy())


def refine_fractions(node_times: np.ndarray, errors: np.ndarray, tolerance: float,
                     max_intervals: int) -> np.ndarray | None:
    """Split the intervals whose error exceeds ``tolerance``; return the new fractions.

    An interval with error ``e > tolerance`` is cut into ``ceil((e / tolerance) ^ (1 / 4))``
    equal pieces (at least 2, at most 4), which would bring it under the tolerance if the
    error fell with the fourth power of the interval length. When the grid would exceed
    ``max_intervals``, the worst intervals are split first, as far as the limit allows.

    Returns
    -------
    numpy.ndarray or None
        Interval lengths over the horizon (summing to one), or None when nothing can be
        split (every interval meets the tolerance, or the grid is at its limit).
    """
    t = np.asarray(node_times, dtype=float)
    h = np.diff(t) / (t[-1] - t[0])
    e = np.asarray(errors, dtype=float)
    if tolerance <= 0.0:
        raise ValueError(f'tolerance must be > 0, got {tolerance}')
    pieces = np.ones(h.size, dtype=int)
    over = e > tolerance
    with np.errstate(divide='ignore', invalid='ignore'):
        want = np.ceil((e / tolerance) ** (1.0 / SPLIT_ORDER))
    pieces[over] = np.clip(want[over], 2, MAX_SPLIT).astype(int)
    budget = int(max_intervals) - h.size
    if budget <= 0 or not np.any(over):
        return None
    if int(pieces.sum()) - h.size > budget:
        pieces[:] = 1
        for k in np.argsort(-e):
            if not over[k] or budget <= 0:
                break
            extra = min(int(math.ceil(min((e[k] / tolerance) ** (1.0 / SPLIT_ORDER),
                                          MAX_SPLIT))) - 1, budget)
            extra = max(extra, 1)
            pieces[k] += extra
            budget -= extra
    return np.repeat(h / pieces, pieces)
