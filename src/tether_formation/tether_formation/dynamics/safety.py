"""Physical admissibility of a state and a tension command."""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping

import numpy as np

from .geometry import relative_angle
from .model import FormationModel
from .state import TETHER_NAMES


@dataclass(frozen=True)
class PhysicalLimits:
    """Where the model stops describing a real formation.

    Parameters
    ----------
    min_length : float
        Shortest admissible tether length (nondimensional, > 0): below it the tether is
        considered fully reeled in and the polar coordinates become singular.
    fold_margin_rad : float
        The triangle is folding when ``theta_1 - theta_2`` comes within this margin of
        0 or -180 deg (two tethers about to cross).
    closed : bool
        Whether tether 3 exists (False: the open V formation, no folding check).
    """

    min_length: float = 1e-3
    fold_margin_rad: float = math.radians(0.5)
    closed: bool = True

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> 'PhysicalLimits':
        """Build from the parameter values ``limits.*`` and ``closed_formation``."""
        return cls(values['limits.min_length'], math.radians(values['limits.fold_margin_deg']),
                   values['closed_formation'])


def state_violations(model: FormationModel, x: np.ndarray, limits: PhysicalLimits,
                     lengths: np.ndarray | None = None) -> list[str]:
    """Reasons the state is physically inadmissible (empty when it is fine).

    ``lengths`` (the three lengths at ``x``) saves recomputing them.
    """
    reasons = []
    if not np.all(np.isfinite(x)):
        return ['state is not finite']
    lam = model.length_state(x)[0] if lengths is None else lengths
    count = 3 if limits.closed else 2
    for k in range(count):
        if not lam[k] > limits.min_length:
            reasons.append(
                f'{TETHER_NAMES[k]} length {lam[k]:.6g} L at or below the minimum '
                f'{limits.min_length:.6g} L')
    if limits.closed:
        rel = relative_angle(x)
        if not (-math.pi + limits.fold_margin_rad < rel < -limits.fold_margin_rad):
            reasons.append(
                f'triangle folding: theta_1 - theta_2 = {math.degrees(rel):.3f} deg, outside '
                f'({-180.0 + math.degrees(limits.fold_margin_rad):.3f}, '
                f'{-math.degrees(limits.fold_margin_rad):.3f}) deg')
    return reasons


def tension_violations(u: np.ndarray) -> list[str]:
    """Reasons a tension command is physically impossible (a tether cannot push)."""
    return [f'{TETHER_NAMES[k]} commanded to push (u = {u[k]:.6g} < 0)'
            for k in range(3) if u[k] < 0.0]
