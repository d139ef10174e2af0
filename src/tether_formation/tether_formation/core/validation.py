"""Commanded lengths from an optimal plan (inverse Eq. 22) and validation by propagation.

The optimal tensions are turned into commanded lengths along the collocated state,
``Lambda_c = Lambda - (u - u0 - k2 Lambda') / k1``. The plan is then flown in simulation
as it will be flown over DDS: Eq. 22 evaluated once per control period on the exact
dynamics, tensions held in between, the commanded lengths interpolated (cubic Hermite)
between the collocation points. The largest state difference from the collocated
trajectory is the validation error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .control_law import TensionLaw
from .integrator import HeldTensionIntegrator
from .model import FormationModel
from .trajectory import LengthProfile


@dataclass(frozen=True)
class Validation:
    """Result of flying a plan in simulation.

    Attributes
    ----------
    max_state_error : float
        Largest absolute difference, over the maneuver, between propagated and collocated
        states (rad, rev/orbit rates, L, w L mixed: all nondimensional and of order one).
    component_errors : numpy.ndarray
        The same per state component (8 values).
    tolerance : float
        The acceptance threshold.
    control_period : float
        Zero-order-hold period of the propagation (tau).
    times, states : numpy.ndarray
        The propagated trajectory.
    """

    max_state_error: float
    component_errors: np.ndarray
    tolerance: float
    control_period: float
    times: np.ndarray
    states: np.ndarray

    @property
    def passed(self) -> bool:
        """Whether the plan flies as planned, within the tolerance."""
        return bool(self.max_state_error <= self.tolerance)


def commanded_lengths(law: TensionLaw, states: np.ndarray, tensions: np.ndarray,
                      times: np.ndarray) -> LengthProfile:
    """Commanded-length profile (nondimensional) of a collocated plan.

    Parameters
    ----------
    law : TensionLaw
        The law (gains) the plan will be flown with.
    states, tensions : numpy.ndarray
        Collocated states (8, M) and tensions (3, M) at ``times`` (M,).
    """
    lam_c = np.array([law.commanded_lengths(states[:, k], tensions[:, k])
                      for k in range(states.shape[1])])
    rates = np.gradient(lam_c, times, axis=0, edge_order=2)
    return LengthProfile(np.asarray(times, dtype=float), lam_c, rates)


def fly(model: FormationModel, law: TensionLaw, profile: LengthProfile, x0: np.ndarray,
        duration: float, control_period: float,
        integrator: HeldTensionIntegrator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Propagate the sampled closed loop; returns times and states (8, K)."""
    integrator = integrator or HeldTensionIntegrator(model)
    steps = max(int(np.ceil(duration / control_period - 1e-9)), 1)
    times = np.arange(steps + 1) * control_period
    states = np.empty((8, steps + 1))
    x = np.asarray(x0, dtype=float)
    states[:, 0] = x
    for k in range(steps):
        lam_c, _ = profile.sample(times[k])
        x = integrator.step(x, law.evaluate(x, lam_c).tensions, control_period)
        states[:, k + 1] = x
    return times, states


def state_deviation(t_flown: np.ndarray, x_flown: np.ndarray, t_plan: np.ndarray,
                    x_plan: np.ndarray) -> np.ndarray:
    """Largest difference per state component between a flown run and its plan.

    Compared at the flown times that lie within the plan, the plan interpolated linearly
    between its points. Both trajectories are nondimensional states (8, K) with the
    angles unwrapped.

    Returns
    -------
    numpy.ndarray
        Eight maximal absolute differences (rad, rev/orbit, L, w L).
    """
    t_flown = np.asarray(t_flown, dtype=float)
    inside = (t_flown >= t_plan[0] - 1e-12) & (t_flown <= t_plan[-1] + 1e-12)
    if not np.any(inside):
        raise ValueError('the flown run does not overlap the plan in time')
    reference = np.array([np.interp(t_flown[inside], t_plan, x_plan[i]) for i in range(8)])
    return np.max(np.abs(np.asarray(x_flown)[:, inside] - reference), axis=1)


def validate(model: FormationModel, law: TensionLaw, times: np.ndarray, states: np.ndarray,
             tensions: np.ndarray, control_period: float, tolerance: float) -> Validation:
    """Fly the plan and compare with the collocated states at the propagation times."""
    profile = commanded_lengths(law, states, tensions, times)
    t_fly, x_fly = fly(model, law, profile, states[:, 0], float(times[-1]), control_period)
    errors = state_deviation(t_fly, x_fly, times, states)
    return Validation(float(errors.max()), errors, float(tolerance), float(control_period),
                      t_fly, x_fly)
