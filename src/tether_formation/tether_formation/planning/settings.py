"""How the planner searches, and the planner parameters' values as problem and settings.

The planner node and the offline tools (plan.sh, sweep, campaigns) turn one set of
parameter values (the planner's schema, schemas.planner) into the same problem
and search settings here. Light: no CasADi, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from .maneuvers import build_problem
from .problem import ManeuverProblem
from ..control.law_settings import LqrWeights, REFERENCE_K1, REFERENCE_K2, weights_from
from ..dynamics.scaling import Scaling


@dataclass(frozen=True)
class SearchSettings:
    """How hard to search and how to validate.

    Attributes
    ----------
    starts : int
        Initial orientations tried on the coarse grid.
    coarse_intervals : int
        Collocation intervals of the search.
    workers : int
        Parallel processes (0: one per core).
    tau_f_guess : float
        Initial guess of a free final time.
    k1, k2 : float
        Gains of the law the plan will be flown with.
    feedback : str
        Libration feedback it will be flown with ('none' or 'lqr').
    lqr_weights : LqrWeights
        Weights of that feedback.
    lqr_saturation : str
        What its correction becomes where it saturates ('clip' or 'scale').
    control_period : float
        Control period of the flight (tau): the commanded lengths and the reference are
        sampled on this grid, and the validation flight holds the tensions over it.
    validation_tolerance : float
        Largest accepted state difference between flown and collocated trajectories.
    max_wall_time_s : float
        IPOPT wall-time limit of each solve.
    max_iter : int
        IPOPT iteration limit of each solve.
    tau_f_factors : tuple of float
        A free final time is searched from each of these multiples of ``tau_f_guess``.
    refine_best : int
        Distinct optima of the search (the cheapest first) solved on the starting grid;
        the best of them is kept.
    mirror : bool
        Also search the time-reversed mirror image of the problem (where it has one) and
        map its optima back.
    accuracy : float
        Largest accepted collocation error estimate of any interval (nondimensional); the
        grid is refined until it is met (0: no refinement, the estimate is still made).
    max_intervals : int
        Most intervals refinement may reach.
    max_refinements : int
        Most refinement rounds (each a solve on a new grid).
    optimum_rtol : float
        Relative difference of converged search costs below which two starts count as
        having reached the same local optimum.
    """

    starts: int = 6
    coarse_intervals: int = 40
    workers: int = 0
    tau_f_guess: float = 1.5
    k1: float = REFERENCE_K1
    k2: float = REFERENCE_K2
    feedback: str = 'lqr'
    lqr_weights: LqrWeights = LqrWeights()
    lqr_saturation: str = 'clip'
    control_period: float = 1.1068e-3
    validation_tolerance: float = 0.02
    max_wall_time_s: float = 300.0
    max_iter: int = 3000
    mirror: bool = True
    tau_f_factors: tuple[float, ...] = (0.7, 1.0, 1.4)
    refine_best: int = 3
    accuracy: float = 1e-4
    max_intervals: int = 1600
    max_refinements: int = 4
    optimum_rtol: float = 1e-6


def problem_and_settings(values: Mapping[str, Any]) -> tuple[ManeuverProblem, SearchSettings]:
    """Return the problem and search settings a set of planner parameter values asks for."""
    scaling = Scaling.from_parameters(values)
    config = {
        'maneuver': values['maneuver'], 'masses': scaling.masses_kg,
        'n_intervals': values['n_intervals'], 'min_length': values['min_length'],
        'theta_rel_bounds_deg': values['theta_rel_bounds_deg'],
        'weights': values['weights'], 'closed': values['closed_formation'],
        'tension_bounds': values['tension_bounds'], 'spin_rate': values['spin_rate'],
        'tension_floor_spin_fraction': values['tension_floor_spin_fraction'],
        'duration_orbits': values['duration_orbits'],
        'final_lambda_3': values['final_lambda_3'], 'start': values['start'],
        'end': values['end'], 'cost': values['cost'], 'final_time': values['final_time'],
    }
    settings = SearchSettings(
        starts=values['search.starts'], coarse_intervals=values['search.coarse_intervals'],
        workers=values['search.workers'], tau_f_guess=values['search.tau_f_guess'],
        k1=values['k1'], k2=values['k2'], feedback=values['libration_feedback'],
        lqr_weights=weights_from(values), lqr_saturation=values['lqr.saturation'],
        control_period=scaling.to_tau(values['control_period_s']),
        validation_tolerance=values['validation.tolerance'],
        max_wall_time_s=values['search.max_wall_time_s'], max_iter=values['search.max_iter'],
        mirror=values['search.mirror'],
        tau_f_factors=tuple(values['search.tau_f_factors']),
        refine_best=values['search.refine_best'], accuracy=values['accuracy'],
        max_intervals=values['refine.max_intervals'],
        max_refinements=values['refine.max_rounds'])
    return build_problem(config), settings
