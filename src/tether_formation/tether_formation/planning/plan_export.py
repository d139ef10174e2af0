"""What goes out with a validated plan: its SI arrays, what it was made for, plan.json.

The planner node publishes the first two; the node and the offline tools write the third.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
from typing import Any, Mapping

import numpy as np

from .planner import PlanResult
from ..control.law_settings import weights_from
from ..control.plan_contract import PlanContract
from ..dynamics.model import FormationModel
from ..dynamics.scaling import Scaling


@dataclass(frozen=True)
class PlanSI:
    """Commanded lengths and the optimal reference of a plan, SI.

    Attributes
    ----------
    times_s : numpy.ndarray
        Time from the start of the maneuver, s (M,).
    commanded_lengths_m, commanded_rates_m_s : numpy.ndarray
        Commanded lengths and rates (M, 3).
    angles_rad, angle_rates_rad_s : numpy.ndarray
        theta_1, theta_2 and their rates (M, 2).
    lengths_m, length_rates_m_s : numpy.ndarray
        Optimal tether lengths and rates (M, 3).
    tensions_n : numpy.ndarray
        Optimal tensions (M, 3).
    """

    times_s: np.ndarray
    commanded_lengths_m: np.ndarray
    commanded_rates_m_s: np.ndarray
    angles_rad: np.ndarray
    angle_rates_rad_s: np.ndarray
    lengths_m: np.ndarray
    length_rates_m_s: np.ndarray
    tensions_n: np.ndarray


def plan_in_si(result: PlanResult, scaling: Scaling) -> PlanSI:
    """Convert a converged plan, sampled on the control grid, to SI units."""
    if result.solution is None or result.sampled is None:
        raise ValueError('plan has no converged solution to export')
    plan = result.sampled
    model = FormationModel.from_masses(result.problem.masses)
    lam, dlam = (np.asarray(v) for v in model.lengths.map(plan.times.size)(plan.states))
    return PlanSI(
        times_s=np.asarray(scaling.to_seconds(plan.times)),
        commanded_lengths_m=np.asarray(scaling.to_metres(plan.commanded)),
        commanded_rates_m_s=np.asarray(scaling.to_metres_per_second(plan.commanded_rates)),
        angles_rad=plan.states[0:2].T.copy(),
        angle_rates_rad_s=np.asarray(scaling.to_rad_per_second(plan.states[4:6].T)),
        lengths_m=np.asarray(scaling.to_metres(lam.T)),
        length_rates_m_s=np.asarray(scaling.to_metres_per_second(dlam.T)),
        tensions_n=np.asarray(scaling.to_newtons(plan.tensions.T)))


def plan_contract(result: PlanResult, values: Mapping[str, Any], start_time_s: float,
                  next_replan_s: float = 0.0) -> PlanContract:
    """Return what a validated plan was made for, from the parameters it came from."""
    eq22 = result.validation_eq22
    return PlanContract(
        start_time_s=start_time_s, k1=values['k1'], k2=values['k2'],
        control_period_s=values['control_period_s'],
        libration_feedback=values['libration_feedback'], weights=weights_from(values),
        validation_error=result.validation.max_state_error,
        validation_error_eq22=eq22.max_state_error if eq22 is not None else math.nan,
        next_replan_s=next_replan_s, saturation=values['lqr.saturation'])


def plan_record(result: PlanResult, values: Mapping[str, Any]) -> dict[str, Any]:
    """Return the plan.json content: the plan's summary and the parameters it came from.

    ``validated_for`` names the law the commanded lengths were made and validated for
    (the controller reports flying them with another one).
    """
    record = result.summary()
    record['validated_for'] = {
        'k1': values['k1'], 'k2': values['k2'],
        'libration_feedback': values['libration_feedback'],
        'lqr_weights': dataclasses.asdict(weights_from(values)),
        'lqr_saturation': values['lqr.saturation'],
        'control_period_s': values['control_period_s']}
    record['parameters'] = dict(values)
    return record
