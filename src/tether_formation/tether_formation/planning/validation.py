"""Validation of a plan by flying it in simulation, with the law it will be flown with.

The plan is sampled on the control grid from the collocation's own representation
(:mod:`.collocated`), Eq. 22 is inverted along it into commanded lengths, and the closed
loop (:class:`.tracking.PlanTracker`: Eq. 22, with or without the libration feedback) is
flown on the exact dynamics, one command per control period with the tensions held in
between, exactly as over DDS. The largest state difference from the plan is the
validation error.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from .collocated import SampledPlan
from ..control.control_law import TensionLaw
from ..control.tracking import fly, PlanTracker
from ..dynamics.integrator import HeldTensionIntegrator, WorldIntegrator
from ..dynamics.model import FormationModel


@dataclass(frozen=True)
class Validation:
    """Result of flying a plan in simulation.

    Attributes
    ----------
    max_state_error : float
        Largest absolute difference, over the maneuver, between propagated and planned
        states (rad, rev/orbit rates, L, w L mixed: all nondimensional and of order one).
    component_errors : numpy.ndarray
        The same per state component (8 values).
    tolerance : float
        The acceptance threshold.
    control_period : float
        Zero-order-hold period of the propagation (tau).
    feedback : str
        The libration feedback flown ('none' or 'lqr').
    times, states : numpy.ndarray
        The propagated trajectory.
    gain_time_s : float
        Wall time of the gain computation (0 without feedback).
    saturated_steps : int
        Control periods in which a tension was at a limit.
    hold_cost : numpy.ndarray or None
        The Riccati matrix at the start of the feedback's hold (None without feedback):
        where the gains of a replan of this plan start their hold iteration.
    """

    max_state_error: float
    component_errors: np.ndarray
    tolerance: float
    control_period: float
    feedback: str
    times: np.ndarray
    states: np.ndarray
    gain_time_s: float = 0.0
    saturated_steps: int = 0
    hold_cost: np.ndarray | None = None

    @property
    def passed(self) -> bool:
        """Whether the plan flies as planned, within the tolerance."""
        return bool(self.max_state_error <= self.tolerance)

    def summary(self) -> dict:
        """JSON form (plan.json ``validation`` entries)."""
        return {'max_state_error': self.max_state_error, 'tolerance': self.tolerance,
                'passed': self.passed, 'control_period_tau': self.control_period,
                'libration_feedback': self.feedback,
                'component_errors': self.component_errors.tolist(),
                'gain_time_s': self.gain_time_s, 'saturated_steps': self.saturated_steps}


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


# The integrators of the last few laws validated, in their model or in their world: a
# replan is validated with the law of the plan it replaces, and compiling a step again
# costs more than the flight.
_INTEGRATORS: OrderedDict[tuple[int, bool], tuple[FormationModel, HeldTensionIntegrator]] = \
    OrderedDict()


def _integrator_of(law: TensionLaw) -> HeldTensionIntegrator:
    """Return the world a law is validated in: its model's, or its estimated world."""
    model, key = law.model, (id(law.model), law.world is not None)
    entry = _INTEGRATORS.get(key)
    if entry is None or entry[0] is not model:
        made = HeldTensionIntegrator(model) if law.world is None else WorldIntegrator(model)
        entry = _INTEGRATORS[key] = (model, made)
        while len(_INTEGRATORS) > 8:
            _INTEGRATORS.popitem(last=False)
    _INTEGRATORS.move_to_end(key)
    if law.world is not None:
        entry[1].world = law.world.copy()
    return entry[1]


def validate(tracker: PlanTracker, plan: SampledPlan, control_period: float,
             tolerance: float, integrator: HeldTensionIntegrator | None = None,
             hold_start: np.ndarray | None = None) -> Validation:
    """Fly a sampled plan with ``tracker`` and compare with the plan.

    Parameters
    ----------
    tracker : PlanTracker
        The law to fly (reset first: this plan is its first).
    plan : SampledPlan
        The plan on the control grid.
    control_period, tolerance : float
        Zero-order hold (tau) and acceptance threshold.
    integrator : HeldTensionIntegrator, optional
        The world flown in (default: the tracker's own model, or the world its law is set
        to fly in).
    hold_start : numpy.ndarray, optional
        Where the gains' hold iteration starts (the ``hold_cost`` of the plan this one
        replaces); default: a first plan's start.

    Raises
    ------
    RuntimeError, SingularGeometryError
        If the flight itself breaks down (stiff divergence, folded triangle).
    """
    integrator = integrator or _integrator_of(tracker.law)
    tracker.reset()
    gain_time = tracker.set_plan(0.0, plan.profile, plan.reference, control_period,
                                 hold_start=hold_start)
    duration = float(plan.times[-1])
    steps = max(int(np.ceil(duration / control_period - 1e-9)), 1)
    times = np.arange(steps + 1) * control_period
    states = fly(tracker, integrator, plan.states[:, 0], times, control_period)
    errors = state_deviation(times, states, plan.times, plan.states)
    hold_cost = None if tracker.schedule is None else tracker.schedule.hold_cost
    return Validation(float(errors.max()), errors, float(tolerance), float(control_period),
                      tracker.feedback, times, states, gain_time, tracker.saturated_steps,
                      hold_cost)
