"""Finding the best local optimum of a maneuver, and validating it.

The maneuvers have several local optima. The search solves the problem on a coarse grid
from several initial orientations of the formation (in parallel on the available cores),
keeps the best converged one, refines it on the final grid by warm start, converts it to
commanded lengths and flies it in simulation (:mod:`.validation`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import multiprocessing
import os
import time
from typing import Any, Callable

import numpy as np

from .collocated import CollocatedPlan, sample_plan, SampledPlan
from .control_law import REFERENCE_K1, REFERENCE_K2, SingularGeometryError, TensionLaw
from .gain_schedule import LqrWeights
from .guess import linear_guess
from .model import FormationModel
from .problem import ManeuverProblem
from .state import boundary_from_state
from .tracking import PlanTracker
from .trajectory import LengthProfile
from .transcription import HermiteSimpson, Solution
from .validation import validate, Validation

Progress = Callable[[str], None]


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
    control_period : float
        Control period of the flight (tau): the commanded lengths and the reference are
        sampled on this grid, and the validation flight holds the tensions over it.
    validation_tolerance : float
        Largest accepted state difference between flown and collocated trajectories.
    max_wall_time_s : float
        IPOPT wall-time limit of each solve.
    max_iter : int
        IPOPT iteration limit of each solve.
    """

    starts: int = 6
    coarse_intervals: int = 40
    workers: int = 0
    tau_f_guess: float = 1.5
    k1: float = REFERENCE_K1
    k2: float = REFERENCE_K2
    feedback: str = 'lqr'
    lqr_weights: LqrWeights = LqrWeights()
    control_period: float = 1.1068e-3
    validation_tolerance: float = 0.02
    max_wall_time_s: float = 300.0
    max_iter: int = 3000


@dataclass
class PlanResult:
    """Everything a planning run produced; failure is a status, never an exception.

    ``status`` is 'converged' (validated), 'validation_failed', 'infeasible',
    'iteration_limit', 'time_limit', 'failed' or 'invalid_problem'.
    """

    status: str
    message: str
    problem: ManeuverProblem
    solution: Solution | None = None
    validation: Validation | None = None
    validation_eq22: Validation | None = None
    sampled: SampledPlan | None = None
    starts_tried: int = 0
    starts_converged: int = 0
    start_costs: list[float] = field(default_factory=list)
    chosen_theta_1: float | None = None
    total_time_s: float = 0.0
    search_time_s: float = 0.0

    @property
    def ok(self) -> bool:
        """Whether the plan converged and passed validation."""
        return self.status == 'converged'

    @property
    def profile(self) -> LengthProfile | None:
        """The commanded lengths (nondimensional), once the plan converged."""
        return None if self.sampled is None else self.sampled.profile

    def summary(self) -> dict[str, Any]:
        """Return the plan.json content (nondimensional)."""
        out: dict[str, Any] = {
            'maneuver': self.problem.name, 'status': self.status, 'message': self.message,
            'n_intervals': self.problem.n_intervals,
            'starts': {'tried': self.starts_tried, 'converged': self.starts_converged,
                       'costs': self.start_costs,
                       'cost_spread': (max(self.start_costs) - min(self.start_costs))
                       if self.start_costs else None},
            'total_time_s': self.total_time_s, 'search_time_s': self.search_time_s,
            'start_conditions': self.problem.start.as_dict(),
            'end_conditions': self.problem.end.as_dict(),
            'final_time': self.problem.final_time, 'cost_kind': self.problem.cost,
        }
        sol = self.solution
        if sol is not None:
            model = FormationModel.from_masses(self.problem.masses)
            count = sol.states.shape[1]
            lam, dlam = (np.asarray(v) for v in model.lengths.map(count)(sol.states))
            for key, values in (('lengths', lam), ('length_rates', dlam),
                                ('tensions', sol.tensions)):
                out[key] = {'min': values.min(axis=1).tolist(),
                            'max': values.max(axis=1).tolist()}
            out.update({
                'tau_f': sol.tau_f, 'orbits': sol.tau_f / (2.0 * math.pi), 'cost': sol.cost,
                'iterations': sol.iterations, 'solve_time_s': sol.solve_time_s,
                'constraint_violation': sol.constraint_violation,
                'start_state': {'theta_1_rad': float(sol.states[0, 0]),
                                'boundary': boundary_from_state(sol.states[:, 0]).tolist()},
                'end_state': {'boundary': boundary_from_state(sol.states[:, -1]).tolist()},
            })
        for key, v in (('validation', self.validation),
                       ('validation_eq22', self.validation_eq22)):
            if v is not None:
                out[key] = v.summary()
        if self.sampled is not None:
            out['samples'] = int(self.sampled.times.size)
        return out


# ---------------------------------------------------------------------- worker side
_NLP_CACHE: dict[tuple, HermiteSimpson] = {}
_SOLVER_CACHE: dict[tuple, Any] = {}


def _nlp(problem: ManeuverProblem, n: int, settings: SearchSettings,
         mapped: bool = False, warm: bool = False) -> tuple[HermiteSimpson, Any]:
    """Return the (cached) NLP of a problem on ``n`` intervals and its solver."""
    key = (problem, n, settings.max_iter, settings.max_wall_time_s, mapped)
    if key not in _NLP_CACHE:
        _NLP_CACHE[key] = HermiteSimpson(problem, n, settings.max_iter,
                                         settings.max_wall_time_s, mapped)
    nlp = _NLP_CACHE[key]
    solver_key = key + (warm,)
    if solver_key not in _SOLVER_CACHE:
        _SOLVER_CACHE[solver_key] = nlp.solver(warm=warm)
    return nlp, _SOLVER_CACHE[solver_key]


@dataclass(frozen=True)
class StartResult:
    """The coarse-grid solve from one initial orientation (what a worker sends back).

    Attributes
    ----------
    theta_1 : float
        Initial orientation of tether 1, rad.
    solution : Solution
        The solve; its layout lets the main process move it onto the fine grid without
        building the coarse NLP itself.
    """

    theta_1: float
    solution: Solution


def _solve_start(args: tuple[ManeuverProblem, SearchSettings, float]) -> StartResult:
    problem, settings, theta_0 = args
    nlp, solver = _nlp(problem, settings.coarse_intervals, settings)
    sol = nlp.solve(linear_guess(nlp, theta_0, settings.tau_f_guess), solver=solver)
    return StartResult(theta_0, sol)


# ---------------------------------------------------------------------- planning
class Planner:
    """Plans maneuvers; keeps a pool of worker processes between plans.

    Parameters
    ----------
    settings : SearchSettings
        Search and validation settings.
    start_method : str
        multiprocessing start method of the pool ('fork' is fastest; use 'forkserver'
        from a process that runs other threads, such as a ROS node).
    """

    def __init__(self, settings: SearchSettings = SearchSettings(),
                 start_method: str = 'fork') -> None:
        self.settings = settings
        self._start_method = start_method
        self._pool = None

    def close(self) -> None:
        """Stop the worker processes."""
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None

    def _map_async(self, fn, jobs: list) -> Callable[[], list]:
        """Start ``fn`` over ``jobs`` on the pool; returns a function that waits for them."""
        workers = self.settings.workers or os.cpu_count() or 1
        if workers <= 1 or len(jobs) <= 1:
            results = [fn(j) for j in jobs]
            return lambda: results
        if self._pool is None:
            ctx = multiprocessing.get_context(self._start_method)
            self._pool = ctx.Pool(min(workers, len(jobs)))
        pending = self._pool.map_async(fn, jobs, chunksize=1)
        return pending.get

    def plan(self, problem: ManeuverProblem, progress: Progress | None = None) -> PlanResult:
        """Search, refine and validate; never raises for a bad or infeasible problem."""
        say = progress or (lambda _msg: None)
        t_start = time.perf_counter()
        reasons = problem.problems()
        if reasons:
            return PlanResult('invalid_problem', '; '.join(reasons), problem)
        s = self.settings
        if problem.start.theta_1_deg is not None:
            thetas = [math.radians(problem.start.theta_1_deg)]
        else:
            thetas = list(np.linspace(0.0, 2.0 * math.pi, s.starts, endpoint=False))
        say(f'searching {len(thetas)} initial orientations on {s.coarse_intervals} '
            'intervals')
        wait = self._map_async(_solve_start, [(problem, s, th) for th in thetas])
        # Build the fine NLP and its solver while the workers search. It is solved once,
        # from a good guess, so the form that is quick to build wins.
        fine, fine_solver = _nlp(problem, problem.n_intervals, s, mapped=True, warm=True)
        results: list[StartResult] = wait()
        search_time = time.perf_counter() - t_start
        converged = [r for r in results if r.solution.converged]
        costs = sorted(float(r.solution.cost) for r in converged)
        say(f'{len(converged)} of {len(results)} starts converged'
            + (f', costs {costs[0]:.6g} .. {costs[-1]:.6g}' if costs else ''))
        common = {'starts_tried': len(results), 'starts_converged': len(converged),
                  'start_costs': costs, 'search_time_s': search_time}
        if not converged:
            statuses = sorted({r.solution.status for r in results})
            status = 'infeasible' if 'infeasible' in statuses else statuses[0]
            return PlanResult(status, f'no start converged ({", ".join(statuses)})', problem,
                              total_time_s=time.perf_counter() - t_start, **common)
        best = min(converged, key=lambda r: r.solution.cost)
        start = best.solution
        say(f'refining the best (cost {start.cost:.6g}) on {problem.n_intervals} intervals')
        guess, lam_g, lam_x = fine.resample(start.layout, start.decision, start.lam_g,
                                            start.lam_x)
        sol = fine.solve(guess, solver=fine_solver, lam_g0=lam_g, lam_x0=lam_x)
        if not sol.converged:
            say(f'primal-dual warm start ended {sol.status}; retrying from the primal guess')
            _, cold_solver = _nlp(problem, problem.n_intervals, s, mapped=True)
            sol = fine.solve(guess, solver=cold_solver)
        say(f'refined: {sol.status} ({sol.message}), cost {sol.cost:.6g}, tau_f '
            f'{sol.tau_f:.6g}, {sol.iterations} iterations')
        result = PlanResult(sol.status, sol.message, problem, sol, chosen_theta_1=best.theta_1,
                            **common)
        if sol.converged:
            validate_result(result, self.settings, say)
        result.total_time_s = time.perf_counter() - t_start
        return result


def flight_law(problem: ManeuverProblem, settings: SearchSettings) -> TensionLaw:
    """Eq. 22 as a plan is inverted and validated with (the planner's model, no limits)."""
    model = FormationModel.from_masses(problem.masses)
    return TensionLaw(model, settings.k1, settings.k2, 0.0, np.inf, closed=problem.closed)


def collocated(result: PlanResult) -> CollocatedPlan:
    """Return the continuous representation of a converged plan."""
    sol = result.solution
    model = FormationModel.from_masses(result.problem.masses)
    return CollocatedPlan.from_interleaved(model, sol.times, sol.states, sol.tensions)


def validate_result(result: PlanResult, settings: SearchSettings, say: Progress,
                    with_eq22: bool = True) -> None:
    """Sample a converged plan on the control grid and fly it with the configured law.

    Sets ``result.sampled``, ``result.validation`` and (``with_eq22``, when the feedback
    is not already Eq. 22 alone) ``result.validation_eq22``; a flight that departs or
    breaks down turns the status into 'validation_failed', and so do commanded lengths
    that are not all positive (no controller could fly them: it refuses the plan).
    """
    s = settings
    law = flight_law(result.problem, s)
    result.sampled = sample_plan(collocated(result), law, s.control_period)
    commanded = result.sampled.commanded
    held = commanded[:, :3 if result.problem.closed else 2]
    if not np.all(held > 0.0):
        k, j = np.argwhere(~(held > 0.0))[0]
        result.status = 'validation_failed'
        result.message = (f'commanded length of tether {j + 1} is {held[k, j]:.4g} L at '
                          f'{result.sampled.times[k]:.6g} (sample {k}): Eq. 22 cannot hold '
                          'this plan with positive lengths')
        say(result.message)
        return
    modes = [s.feedback] + (['none'] if s.feedback != 'none' and with_eq22 else [])
    for mode in modes:
        try:
            v = validate(PlanTracker(law, mode, s.lqr_weights), result.sampled,
                         s.control_period, s.validation_tolerance)
        except (RuntimeError, SingularGeometryError) as exc:
            # The flight itself broke down (stiff divergence, folded triangle).
            say(f'validation flight ({mode}) failed: {exc}')
            if mode == s.feedback:
                result.status = 'validation_failed'
                result.message = f'validation flight failed: {exc}'
            continue
        say(f'validation ({mode}): flown vs planned max state error '
            f'{v.max_state_error:.3e} (tolerance {s.validation_tolerance:g})')
        if mode == 'none':
            result.validation_eq22 = v
        if mode == s.feedback:
            result.validation = v
            if not v.passed:
                result.status = 'validation_failed'
                result.message = (f'flown trajectory departs from the plan by '
                                  f'{v.max_state_error:.3e} > {s.validation_tolerance:g}')
