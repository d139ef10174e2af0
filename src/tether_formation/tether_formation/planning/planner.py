"""Finding the best local optimum of a maneuver, and validating it.

The maneuvers have several local optima. The search solves the problem on a coarse grid
from several initial orientations of the formation (in parallel on the available cores);
where the problem has a time-reversed mirror image (:mod:`.symmetry`: deployment and
retrieval), it solves the mirror problem from the same orientations too and maps those
optima back, which are optima of the problem itself; a free final time is searched from
several guesses. The cheapest few distinct optima are solved again on the starting grid
by warm start (the coarse ranking is not reliable) and the best is kept. The grid is then
refined where the collocation error concentrates until the error estimate
(:mod:`.accuracy`) meets the accuracy asked for, and the plan is converted to commanded
lengths and flown in simulation (:mod:`.validation`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import enum
import functools
import math
import time
from typing import Any, Callable

import numpy as np

from .accuracy import CollocationError, CollocationErrorEstimator, refine_fractions
from .collocated import CollocatedPlan, sample_plan, SampledPlan
from .guess import linear_guess
from .problem import ManeuverProblem, PAPER_MASSES_KG
from .settings import SearchSettings
from .symmetry import (
    has_mirror, mirror_problem, mirror_solution, orientation_period, search_orientations,
    wrap_start_orientation,
)
from .transcription import HermiteSimpson, Solution
from .validation import validate, Validation
from .worker_pool import WorkerFailure, WorkerPool
from ..control.control_law import SingularGeometryError, TensionLaw
from ..control.tracking import PlanTracker
from ..control.trajectory import LengthProfile
from ..dynamics.model import FormationModel, mass_fractions, model_world
from ..dynamics.state import boundary_from_state

Progress = Callable[[str], None]


class PlanStatus(enum.StrEnum):
    """Outcome of a planning run; its value is the status plan.json and the tables show.

    A solve's own status (:attr:`.transcription.Solution.status`) is one of the values
    from ``converged`` to ``failed``.
    """

    CONVERGED = 'converged'                  # solved, refined and validated
    INFEASIBLE = 'infeasible'                # IPOPT detected an infeasible problem
    ITERATION_LIMIT = 'iteration_limit'
    TIME_LIMIT = 'time_limit'
    FAILED = 'failed'                        # any other end of IPOPT, or a worker's
    VALIDATION_FAILED = 'validation_failed'  # solved, but its flight is not the plan
    INVALID_PROBLEM = 'invalid_problem'      # refused before any solve


@dataclass(frozen=True)
class PlanResult:
    """Everything a planning run produced; failure is a status, never an exception.

    ``status`` is a :class:`PlanStatus` (its value is accepted too). ``coarse`` is the
    search's solve the plan was refined from, ``candidates`` the optima solved again on
    the starting grid, ``refinements`` one entry per grid of the mesh refinement.
    ``breakdowns`` holds, by plan.json key (``validation``, ``validation_eq22``), why a
    validation flight broke down before its end. A result is a value: the stages of a
    plan (refinement, validation) return new ones.
    """

    status: PlanStatus
    message: str
    problem: ManeuverProblem
    solution: Solution | None = None
    validation: Validation | None = None
    validation_eq22: Validation | None = None
    sampled: SampledPlan | None = None
    starts_tried: int = 0
    starts_converged: int = 0
    orientation_period_deg: float | None = None
    start_costs: list[float] = field(default_factory=list)
    chosen_theta_1: float | None = None
    total_time_s: float = 0.0
    search_time_s: float = 0.0
    chosen_family: str | None = None
    optima: list[dict[str, Any]] = field(default_factory=list)
    collocation_error: CollocationError | None = None
    accuracy: float | None = None
    refinements: list[dict[str, Any]] = field(default_factory=list)
    candidates: list[dict[str, Any]] = field(default_factory=list)
    coarse: Solution | None = None
    breakdowns: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # A solve's status is its string value; ValueError for anything else.
        object.__setattr__(self, 'status', PlanStatus(self.status))

    @property
    def ok(self) -> bool:
        """Whether the plan converged and passed validation."""
        return self.status is PlanStatus.CONVERGED

    @property
    def profile(self) -> LengthProfile | None:
        """The commanded lengths (nondimensional), once the plan converged."""
        return None if self.sampled is None else self.sampled.profile

    def summary(self) -> dict[str, Any]:
        """Return the plan.json content (nondimensional)."""
        sol = self.solution
        layout = None if sol is None else sol.layout
        out: dict[str, Any] = {
            'maneuver': self.problem.name, 'status': self.status.value,
            'message': self.message,
            'n_intervals': layout.n if layout is not None else self.problem.n_intervals,
            'starts': {'tried': self.starts_tried, 'converged': self.starts_converged,
                       'orientation_period_deg': self.orientation_period_deg,
                       'costs': self.start_costs,
                       'cost_spread': (max(self.start_costs) - min(self.start_costs))
                       if self.start_costs else None,
                       'chosen_family': self.chosen_family},
            'optima': self.optima, 'refined_candidates': self.candidates,
            'total_time_s': self.total_time_s, 'search_time_s': self.search_time_s,
            'start_conditions': self.problem.start.as_dict(),
            'end_conditions': self.problem.end.as_dict(),
            'final_time': self.problem.final_time, 'cost_kind': self.problem.cost,
        }
        if layout is not None:
            out['grid'] = {'start_intervals': self.problem.n_intervals,
                           'n_intervals': layout.n, 'uniform': layout.fractions is None,
                           'node_times': (layout.node_grid * sol.tau_f).tolist(),
                           'refinements': self.refinements}
        if self.collocation_error is not None:
            out['collocation_error'] = self.collocation_error.summary(self.accuracy)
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
            elif key in self.breakdowns:
                # A flight that halted is a failed validation with its reason, not a gap.
                out[key] = {'passed': False, 'breakdown': self.breakdowns[key]}
        if self.sampled is not None:
            out['samples'] = int(self.sampled.times.size)
        return out


# ---------------------------------------------------------------------- worker side
_NLP_CACHE: dict[tuple, HermiteSimpson] = {}
_SOLVER_CACHE: dict[tuple, Any] = {}


def _nlp(problem: ManeuverProblem, n: int, settings: SearchSettings,
         mapped: bool = False, warm: bool = False,
         fractions: tuple[float, ...] | None = None) -> tuple[HermiteSimpson, Any]:
    """Return the (cached) NLP of a problem on ``n`` intervals (or a grid) and its solver."""
    key = (problem, n, settings.max_iter, settings.max_wall_time_s, mapped, fractions)
    if key not in _NLP_CACHE:
        _NLP_CACHE[key] = HermiteSimpson(problem, n, settings.max_iter,
                                         settings.max_wall_time_s, mapped,
                                         fractions=fractions)
    nlp = _NLP_CACHE[key]
    # Keyed by the symbolic NLP: a problem and its mirror image share their solvers.
    solver_key = (nlp.structure_key(), warm)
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
    family : str
        Where its initial guess came from: 'orientation' (blended boundary conditions
        from ``theta_1``) or 'mirror' (the mirror image of such a solve of the mirror
        problem).
    tau_f_guess : float or None
        The final-time guess it started from.
    """

    theta_1: float
    solution: Solution
    family: str = 'orientation'
    tau_f_guess: float | None = None


def _solve_start(args: tuple[ManeuverProblem, SearchSettings, float, float]) -> StartResult:
    problem, settings, theta_0, tau_guess = args
    nlp, solver = _nlp(problem, settings.coarse_intervals, settings)
    sol = nlp.solve(linear_guess(nlp, theta_0, tau_guess), solver=solver)
    return StartResult(theta_0, sol, tau_f_guess=tau_guess)


def _solve_fine(args: tuple[ManeuverProblem, SearchSettings, Solution]) -> Solution:
    """Solve on the starting grid from a coarse solve (primal-dual, else primal only)."""
    problem, settings, start = args
    fine, warm = _nlp(problem, problem.n_intervals, settings, mapped=True, warm=True)
    guess, lam_g, lam_x = fine.resample(start.layout, start.decision, start.lam_g,
                                        start.lam_x)
    sol = None
    if lam_g is not None:
        sol = fine.solve(guess, solver=warm, lam_g0=lam_g, lam_x0=lam_x)
    if sol is None or not sol.converged:
        _, cold = _nlp(problem, problem.n_intervals, settings, mapped=True)
        sol = fine.solve(guess, solver=cold)
    return sol


def best_of_distinct(converged: list[StartResult], count: int,
                     rtol: float) -> list[StartResult]:
    """Return the cheapest start of each of the ``count`` cheapest distinct optima."""
    out: list[StartResult] = []
    for r in sorted(converged, key=lambda r: r.solution.cost):
        if len(out) == count:
            break
        if out and abs(r.solution.cost - out[-1].solution.cost) <= rtol * max(
                abs(out[-1].solution.cost), 1e-300):
            continue
        out.append(r)
    return out


# ---------------------------------------------------------------------- planning
class Planner:
    """Plans maneuvers; keeps a pool of worker processes between plans.

    Parameters
    ----------
    settings : SearchSettings
        Search and validation settings.
    start_method : str
        How the worker processes start (:class:`.worker_pool.WorkerPool`): 'forkserver'
        is safe in any process; 'fork' starts faster but only from a process that runs
        no other threads.
    """

    def __init__(self, settings: SearchSettings = SearchSettings(),
                 start_method: str = 'forkserver') -> None:
        self.settings = settings
        self._pool = WorkerPool(settings.workers, start_method)
        self._estimators: dict[tuple, CollocationErrorEstimator] = {}

    def close(self) -> None:
        """Stop the worker processes."""
        self._pool.close()

    def _map(self, fn, jobs: list) -> list:
        """Run ``fn`` over ``jobs`` in the workers; raises :class:`WorkerFailure`."""
        # Each solve stops itself at IPOPT's wall-time limit; twice that per round of
        # solves, and the builds, bound a wait that only a dead or stuck worker reaches.
        rounds = math.ceil(len(jobs) / self._pool.workers)
        return self._pool.run(fn, jobs, rounds * 2.0 * self.settings.max_wall_time_s + 300.0)

    def plan(self, problem: ManeuverProblem, progress: Progress | None = None) -> PlanResult:
        """Search, refine and validate; never raises for a bad or infeasible problem."""
        say = progress or (lambda _msg: None)
        t_start = time.perf_counter()
        reasons = problem.problems()
        if reasons:
            return PlanResult(PlanStatus.INVALID_PROBLEM, '; '.join(reasons), problem)
        s = self.settings
        if problem.start.theta_1_deg is not None:
            thetas = [math.radians(problem.start.theta_1_deg)]
        else:
            # The rotation by half a turn is a symmetry of the Hill equations: an
            # orientation and its opposite give the same plan turned, so half a turn holds
            # every distinct start; a relabelling of the satellites may shorten it.
            thetas = search_orientations(problem, s.starts)
        tau_guesses = ([s.tau_f_guess * f for f in s.tau_f_factors]
                       if problem.final_time is None else [s.tau_f_guess])
        starts = [(th, tg) for tg in tau_guesses for th in thetas]
        jobs = [(problem, s, th, tg) for th, tg in starts]
        mirrored = s.mirror and has_mirror(problem)
        if mirrored:
            twin = mirror_problem(problem)
            jobs += [(twin, s, th, tg) for th, tg in starts]
        say(f'searching {len(thetas)} initial orientations'
            + (f' x {len(tau_guesses)} final-time guesses' if len(tau_guesses) > 1 else '')
            + f' on {s.coarse_intervals} intervals'
            + (', and as many of the mirror problem' if mirrored else ''))
        try:
            results: list[StartResult] = self._map(_solve_start, jobs)
        except WorkerFailure as exc:
            return PlanResult(PlanStatus.FAILED, f'search: {exc}', problem,
                              total_time_s=time.perf_counter() - t_start)
        if mirrored:
            # The mirror images of the mirror problem's solves solve this problem.
            own, twins = results[:len(starts)], results[len(starts):]
            results = own + [
                StartResult(float(m.states[0, 0]), m, 'mirror', r.tau_f_guess)
                for r, m in ((r, wrap_start_orientation(mirror_solution(r.solution)))
                             for r in twins)]
        search_time = time.perf_counter() - t_start
        converged = [r for r in results if r.solution.converged]
        costs = sorted(float(r.solution.cost) for r in converged)
        say(f'{len(converged)} of {len(results)} starts converged'
            + (f', costs {costs[0]:.6g} .. {costs[-1]:.6g}' if costs else ''))
        common = {'starts_tried': len(results), 'starts_converged': len(converged),
                  'orientation_period_deg': (math.degrees(orientation_period(problem))
                                             if problem.start.theta_1_deg is None else None),
                  'start_costs': costs, 'search_time_s': search_time,
                  'optima': distinct_optima(converged, s.optimum_rtol)}
        if not converged:
            statuses = sorted({r.solution.status for r in results})
            status = PlanStatus.INFEASIBLE if 'infeasible' in statuses else statuses[0]
            return PlanResult(status, f'no start converged ({", ".join(statuses)})', problem,
                              total_time_s=time.perf_counter() - t_start, **common)
        # The coarse ranking can put the wrong basin first: the cheapest member of each of
        # the refine_best cheapest distinct optima is solved on the starting grid.
        few = best_of_distinct(converged, s.refine_best, s.optimum_rtol)
        say(f'solving the best {len(few)} (coarse costs '
            f'{", ".join(f"{r.solution.cost:.6g}" for r in few)}) on {problem.n_intervals} '
            'intervals')
        try:
            fines: list[Solution] = self._map(
                _solve_fine, [(problem, s, r.solution) for r in few])
        except WorkerFailure as exc:
            return PlanResult(PlanStatus.FAILED, f'refinement of the best optima: {exc}',
                              problem, total_time_s=time.perf_counter() - t_start, **common)
        candidates = [{'coarse_cost': float(r.solution.cost), 'family': r.family,
                       'theta_1': r.theta_1, 'tau_f_guess': r.tau_f_guess,
                       'status': f.status, 'cost': float(f.cost), 'iterations': f.iterations,
                       'solve_time_s': f.solve_time_s} for r, f in zip(few, fines)]
        # The cheapest refined candidate that validates is the plan; one whose flight
        # fails validation gives way to the next, and if none validates the cheapest
        # stands, with its reason.
        order = sorted((i for i, f in enumerate(fines) if f.converged),
                       key=lambda i: fines[i].cost) or [0]
        first = None
        for pick in order:
            best, sol = few[pick], fines[pick]
            say(f'refined: {sol.status} ({sol.message}), cost {sol.cost:.6g}, tau_f '
                f'{sol.tau_f:.6g}, {sol.iterations} iterations'
                + (f' (candidate {pick + 1} of {len(few)})' if len(few) > 1 else ''))
            result = PlanResult(sol.status, sol.message, problem, sol,
                                chosen_theta_1=best.theta_1, chosen_family=best.family,
                                accuracy=s.accuracy if s.accuracy > 0.0 else None,
                                coarse=best.solution, **common)
            if not sol.converged:
                break
            result = with_validation(self._refine(result, say), self.settings, say)
            candidates[pick]['validated'] = result.ok
            if result.ok:
                break
            candidates[pick]['validation_message'] = result.message
            first = first or result
            say(f'candidate {pick + 1} of {len(few)} failed validation: {result.message}')
        if not result.ok and first is not None:
            result = first
            if len(order) > 1:
                result = replace(result, message=result.message + (
                    f' (and so did the other {len(order) - 1} candidates)'))
        # The candidates' entries are complete only now, with every validation's outcome.
        return replace(result, candidates=candidates, total_time_s=time.perf_counter() - t_start)

    def _estimator(self, problem: ManeuverProblem) -> CollocationErrorEstimator:
        """Return the (kept) collocation error estimator of a problem's model."""
        key = tuple(problem.masses)
        if key not in self._estimators:
            self._estimators[key] = CollocationErrorEstimator(
                FormationModel.from_masses(problem.masses))
        return self._estimators[key]

    def _refine(self, result: PlanResult, say: Progress) -> PlanResult:
        """Refine the grid of a converged plan until its collocation error meets the accuracy.

        Each round estimates the error per interval, splits the intervals above the
        accuracy (:func:`.accuracy.refine_fractions`) and solves on the new grid from the
        previous solution and its multipliers. Returns ``result`` with the refined
        ``solution``, its ``collocation_error`` and the ``refinements`` (one entry per
        grid); a round that fails to converge keeps the previous plan, with the reason in
        the message.
        """
        s, problem = self.settings, result.problem
        estimator = self._estimator(problem)
        sol, error = result.solution, result.collocation_error
        refinements = list(result.refinements)
        note = ''
        for round_ in range(s.max_refinements + 1):
            t0 = time.perf_counter()
            error = estimator.estimate(continuous_plan(problem, sol))
            entry = {'n_intervals': sol.layout.n, 'cost': sol.cost,
                     'max_error': error.max, 'iterations': sol.iterations,
                     'solve_time_s': sol.solve_time_s,
                     'estimate_time_s': time.perf_counter() - t0}
            refinements.append(entry)
            say(f'collocation error estimate {error.max:.3e} on {sol.layout.n} intervals'
                + (f' (accuracy {s.accuracy:g})' if s.accuracy > 0.0 else ''))
            if s.accuracy <= 0.0 or error.max <= s.accuracy:
                break
            if round_ == s.max_refinements:
                note = (f'; accuracy {s.accuracy:g} not met after {s.max_refinements} '
                        f'refinements ({error.max:.3e})')
                break
            fractions = refine_fractions(error.node_times, error.per_interval, s.accuracy,
                                         s.max_intervals)
            if fractions is None:
                note = (f'; accuracy {s.accuracy:g} not met within {s.max_intervals} '
                        f'intervals ({error.max:.3e})')
                break
            nlp = HermiteSimpson(problem, None, s.max_iter, s.max_wall_time_s, mapped=True,
                                 fractions=fractions)
            guess, lam_g, lam_x = nlp.resample(sol.layout, sol.decision, sol.lam_g, sol.lam_x)
            new = None
            if lam_g is not None:
                new = nlp.solve(guess, solver=nlp.solver(warm=True), lam_g0=lam_g,
                                lam_x0=lam_x)
            if new is None or not new.converged:
                new = nlp.solve(guess)
            say(f'refined grid of {nlp.n} intervals: {new.status}, cost {new.cost:.8g}, '
                f'{new.iterations} iterations')
            if not new.converged:
                entry['next'] = f'{nlp.n} intervals: {new.status} ({new.message})'
                note = (f'; refinement to {nlp.n} intervals ended {new.status}, the previous '
                        'grid kept')
                break
            sol = new
        return replace(result, solution=sol, collocation_error=error, refinements=refinements,
                       message=result.message + note)


def distinct_optima(converged: list[StartResult], rtol: float) -> list[dict[str, Any]]:
    """Cluster converged starts by cost: the distinct local optima and who reached them.

    Costs within ``rtol`` (relative) of the cheapest member of a cluster join it. Returns,
    cheapest first, each optimum's cost, how many starts reached it, and how many of
    each family of initial guesses.
    """
    out: list[dict[str, Any]] = []
    for r in sorted(converged, key=lambda r: r.solution.cost):
        cost = float(r.solution.cost)
        if out and abs(cost - out[-1]['cost']) <= rtol * max(abs(out[-1]['cost']), 1e-300):
            entry = out[-1]
        else:
            entry = {'cost': cost, 'starts': 0, 'families': {}}
            out.append(entry)
        entry['starts'] += 1
        entry['families'][r.family] = entry['families'].get(r.family, 0) + 1
    return out


@functools.lru_cache(maxsize=16)
def _model_of(masses: tuple[float, ...]) -> FormationModel:
    # Building a model's functions costs milliseconds, and a replan needs it three times.
    return FormationModel.from_masses(masses)


def continuous_plan(problem: ManeuverProblem, sol: Solution) -> CollocatedPlan:
    """Return the collocation's continuous representation of a solve of ``problem``."""
    model = _model_of(tuple(float(m) for m in problem.masses))
    return CollocatedPlan.from_interleaved(model, sol.times, sol.states, sol.tensions)


def flight_law(problem: ManeuverProblem, settings: SearchSettings) -> TensionLaw:
    """Eq. 22 as a plan is inverted and validated with (the planner's model, no limits)."""
    model = _model_of(tuple(float(m) for m in problem.masses))
    return TensionLaw(model, settings.k1, settings.k2, 0.0, np.inf, closed=problem.closed)


def flight_tracker(law: TensionLaw, settings: SearchSettings, feedback: str | None = None,
                   **options: Any) -> PlanTracker:
    """Return a tracker of ``law`` with the settings' feedback, weights and saturation mode.

    ``feedback`` replaces the settings' mode; ``options`` go to :class:`.PlanTracker`
    (an estimator, a guard, an actuator model).
    """
    return PlanTracker(law, settings.feedback if feedback is None else feedback,
                       settings.lqr_weights, saturation=settings.lqr_saturation, **options)


def world_law(problem: ManeuverProblem, settings: SearchSettings,
              world: np.ndarray | None = None) -> TensionLaw:
    """:func:`flight_law` for a plan of any masses, with nothing new to compile.

    A law of fixed masses (the paper's) set to fly in the world of the problem's masses
    (:meth:`.TensionLaw.set_world`), or in ``world`` (an estimate: fractions, gains and
    biases; its fractions those of the problem's masses): the masses are numbers of the
    compiled functions then, not constants, so a replan with a new estimate of them
    validates with code built once. In a world the law's own masses play no part.
    """
    law = flight_law(replace(problem, masses=PAPER_MASSES_KG), settings)
    law.set_world(model_world(mass_fractions(problem.masses)) if world is None
                  else np.array(world, dtype=float))
    return law


def commanded_length_violation(sampled: SampledPlan, closed: bool) -> str | None:
    """Return why a sampled plan's commanded lengths cannot be flown, or None.

    A controller refuses a trajectory with a commanded length that is not positive, so
    such a plan is not validated.
    """
    held = sampled.commanded[:, :3 if closed else 2]
    bad = np.argwhere(~(held > 0.0))
    if bad.size == 0:
        return None
    k, j = bad[0]
    return (f'commanded length of tether {j + 1} is {held[k, j]:.4g} L at '
            f'{sampled.times[k]:.6g} (sample {k}): Eq. 22 cannot hold this plan with '
            'positive lengths')


def with_validation(result: PlanResult, settings: SearchSettings, say: Progress,
                    with_eq22: bool = True, replaces: PlanResult | None = None,
                    law: TensionLaw | None = None) -> PlanResult:
    """Sample a converged plan on the control grid and fly it with the configured law.

    Returns ``result`` with ``sampled``, ``validation`` and (``with_eq22``, when the
    feedback is not already Eq. 22 alone) ``validation_eq22``; a flight that departs or
    breaks down makes its status :attr:`PlanStatus.VALIDATION_FAILED`, and so do
    commanded lengths that are not all positive (no controller could fly them: it
    refuses the plan). ``replaces``: the plan a replan replaces, whose feedback's hold
    the new gains start their hold iteration from (as the controller does). ``law``: the
    law to invert and fly the plan with (default: :func:`flight_law`).
    """
    s = settings
    law = law or flight_law(result.problem, s)
    sampled = sample_plan(continuous_plan(result.problem, result.solution), law,
                          s.control_period)
    found: dict[str, Any] = {'sampled': sampled}
    unflyable = commanded_length_violation(sampled, result.problem.closed)
    if unflyable:
        say(unflyable)
        return replace(result, status=PlanStatus.VALIDATION_FAILED, message=unflyable,
                       **found)
    modes = [s.feedback] + (['none'] if s.feedback != 'none' and with_eq22 else [])
    replaced = None if replaces is None else replaces.validation
    hold_start = None if replaced is None else replaced.hold_cost
    for mode in modes:
        # The plan.json records this flight is: the configured law's, Eq. 22 alone's, or both.
        keys = (['validation'] if mode == s.feedback else []) + (
            ['validation_eq22'] if mode == 'none' else [])
        try:
            v = validate(flight_tracker(law, s, mode), sampled, s.control_period,
                         s.validation_tolerance, hold_start=hold_start)
        except (RuntimeError, SingularGeometryError) as exc:
            # The flight itself broke down (stiff divergence, folded triangle).
            say(f'validation flight ({mode}) failed: {exc}')
            found['breakdowns'] = {**found.get('breakdowns', result.breakdowns),
                                   **dict.fromkeys(keys, str(exc))}
            if mode == s.feedback:
                found.update(status=PlanStatus.VALIDATION_FAILED,
                             message=f'validation flight failed: {exc}')
            continue
        say(f'validation ({mode}): flown vs planned max state error '
            f'{v.max_state_error:.3e} (tolerance {s.validation_tolerance:g})')
        found.update(dict.fromkeys(keys, v))
        if mode == s.feedback:
            if not v.passed:
                found.update(status=PlanStatus.VALIDATION_FAILED,
                             message=(f'flown trajectory departs from the plan by '
                                      f'{v.max_state_error:.3e} > {s.validation_tolerance:g}'))
    return replace(result, **found)
