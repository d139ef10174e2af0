"""A formation held in place: the shortest plan a tracker can fly, shared by the law tests."""

from __future__ import annotations

import math

import numpy as np
from tether_formation.control.control_law import TensionLaw
from tether_formation.control.gain_schedule import hold_state
from tether_formation.control.trajectory import LengthProfile, Reference
from tether_formation.dynamics.model import FormationModel

# One second at 500 km, in tau: the suite's control period.
PERIOD = 1.1068e-3


def hold_only(model: FormationModel) -> tuple[np.ndarray, LengthProfile, Reference]:
    """Return an equilateral formation at 3 rev/orbit and a one-period plan holding it."""
    x = hold_state(np.array([0.0, math.radians(120.0), 1.0, 1.0, 3.0, 3.0, 0.0, 0.0]))
    u0 = TensionLaw(model).equilibrium(x)
    reference = Reference(np.array([0.0, PERIOD]), np.column_stack([x, x]),
                          np.column_stack([u0, u0]))
    return x, LengthProfile(reference.times, np.tile(model.length_state(x)[0], (2, 1))), \
        reference
