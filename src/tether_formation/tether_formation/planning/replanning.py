"""Replanning the remainder of a maneuver from a measured state.

A replan solves the same problem (same end conditions, bounds and cost) from the state
measured at a replan time over the time that remains, or with a free final time for a
minimum-time maneuver. Everything that changes from one replan to the next (the start
state, the remaining time) is an input of one NLP in its replanning form, so the NLP and
its solvers are built once per problem structure and reused. Each replan is warm-started
with the remainder of the plan in force, primal and dual: by the principle of optimality
the tail of an optimum is the optimum of the tail, so a flight on its plan replans in a
few iterations.

A replan may be given the masses to plan with (a flight's estimate of them, instead of
the problem's): the replan is then the problem with those masses, validated with them,
and its tensions are those the estimated world is to apply. The masses are then inputs
of the NLP too, so that a new estimate at every replan costs no new NLP and no new code
to compile (the masses of the other NLPs are constants of their compiled derivatives).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
import time
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from .collocated import sample_plan
from .planner import (
    continuous_plan, flight_law, Planner, PlanResult, PlanStatus, Progress, with_validation,
    world_law,
)
from .problem import Boundary, ManeuverProblem, PAPER_MASSES_KG
from .settings import SearchSettings
from .transcription import HermiteSimpson
from ..control.tracking import PlanTracker
from ..dynamics.integrator import HeldTensionIntegrator
from ..dynamics.state import boundary_from_state, wrap_angle


@dataclass(frozen=True)
class ReplanSchedule:
    """When replans happen (one time unit throughout: s on the nodes, tau in the core).

    Attributes
    ----------
    period : float
        Time between a plan's start and its replan (<= 0: no replanning).
    min_horizon : float
        A replan is scheduled only if at least this much of the plan remains after it;
        after the last one the plan in force is flown to its end.
    """

    period: float = 0.0
    min_horizon: float = 0.0

    def next_replan(self, start: float, end: float) -> float | None:
        """Time of the replan of a plan from ``start`` to ``end``, or None for none."""
        if self.period <= 0.0:
            return None
        when = start + self.period
        return when if end - when >= max(self.min_horizon, 0.0) else None


def structure_of(problem: ManeuverProblem, masses_input: bool = False) -> ManeuverProblem:
    """Return the problem with what a replan changes taken out: the key of its NLP.

    The start conditions and a fixed final time are inputs of the replanning form, and
    so are the masses with ``masses_input``; the name is only a label.
    """
    fixed = problem.final_time is not None
    key = replace(problem, name='', start=Boundary(), final_time=1.0 if fixed else None)
    return replace(key, masses=PAPER_MASSES_KG) if masses_input else key


def mass_reasons(masses: Sequence[float]) -> list[str]:
    """Reasons three masses cannot be planned with (empty when they can)."""
    values = list(masses)
    if len(values) != 3 or not all(math.isfinite(m) and m > 0.0 for m in values):
        return [f'masses must be three finite values > 0, got {values}']
    return []


def start_boundary(x: np.ndarray) -> Boundary:
    """Return the boundary conditions that fix every component of the state ``x``."""
    return Boundary.from_vector(boundary_from_state(x).tolist(),
                                theta_1_deg=math.degrees(float(x[0])))


class Replanner:
    """Replans plans from measured states, keeping one NLP per problem structure.

    Parameters
    ----------
    settings : SearchSettings
        Solver limits and the law the replans are validated for.
    """

    def __init__(self, settings: SearchSettings) -> None:
        self.settings = settings
        self._nlps: dict[tuple[ManeuverProblem, bool], tuple[HermiteSimpson, Any, Any]] = {}
        self.builds = 0

    def solvers(self, problem: ManeuverProblem,
                masses_input: bool = False) -> tuple[HermiteSimpson, Any, Any]:
        """Return the replanning NLP of a problem with its warm and cold IPOPT (built once).

        ``masses_input``: the NLP that takes the masses as inputs (one for any masses).
        """
        key = (structure_of(problem, masses_input), masses_input)
        if key not in self._nlps:
            s = self.settings
            nlp = HermiteSimpson(key[0], problem.n_intervals, s.max_iter, s.max_wall_time_s,
                                 mapped=True, from_state=True, masses_input=masses_input)
            self._nlps[key] = (nlp, nlp.solver(warm=True), nlp.solver())
            self.builds += 1
        return self._nlps[key]

    def prepare(self, problem: ManeuverProblem, masses_input: bool = False) -> None:
        """Build the replanning NLP of a problem ahead of its first replan."""
        self.solvers(problem, masses_input)

    def replan(self, current: PlanResult, elapsed: float, x: np.ndarray,
               progress: Progress | None = None, masses: Sequence[float] | None = None,
               world: np.ndarray | None = None) -> PlanResult:
        """Replan the remainder of ``current`` from the state ``x`` at plan time ``elapsed``.

        Parameters
        ----------
        current : PlanResult
            The plan in force (converged).
        elapsed : float
            Time since its start (tau).
        x : numpy.ndarray
            Measured state then (nondimensional).
        progress : callable, optional
            Receives progress lines.
        masses : sequence of 3 floats, optional
            Plan with these masses (the unit of the problem's) instead of the problem's.
        world : numpy.ndarray, optional
            With ``masses``: the estimate they come from, as the flight's law flies in it
            (:meth:`.TensionLaw.set_world`); the replan is validated in it, so that the
            flight's gains are the validation's. Default: the world of the masses alone.

        Returns
        -------
        PlanResult
            Converged and validated (starting at ``x``, times from the replan), or a
            failure status with the reason; never raises for a bad state or bad masses.
        """
        say = progress or (lambda _msg: None)
        t0 = time.perf_counter()
        sol = current.solution
        base = current.problem
        x = np.asarray(x, dtype=float)
        if sol is None or not current.ok:
            return PlanResult(PlanStatus.INVALID_PROBLEM, 'no plan in force to replan', base)
        remaining = sol.tau_f - elapsed
        if x.shape != (8,) or not np.all(np.isfinite(x)):
            return PlanResult(PlanStatus.INVALID_PROBLEM,
                              f'measured state is not 8 finite values: {x.tolist()}', base)
        if not remaining > 0.0:
            return PlanResult(PlanStatus.INVALID_PROBLEM, f'nothing remains of the plan at '
                              f'{elapsed:.6g} (tau_f {sol.tau_f:.6g})', base)
        planned = continuous_plan(current.problem, current.solution)
        x0 = x.copy()
        # The angles as close as whole turns allow to the plan's, so that the warm start and
        # the reference stay continuous with the plan in force.
        x_plan = planned.evaluate(np.array([elapsed]))[0][:, 0]
        x0[0:2] = x_plan[0:2] + wrap_angle(x[0:2] - x_plan[0:2])
        fixed_time = base.final_time is not None
        problem = replace(base, start=start_boundary(x0),
                          final_time=remaining if fixed_time else None)
        if masses is not None:
            reasons = mass_reasons(masses)
            if reasons:
                return PlanResult(PlanStatus.INVALID_PROBLEM, '; '.join(reasons), problem)
            problem = replace(problem, masses=tuple(float(m) for m in masses))
        reasons = problem.problems()
        if reasons:
            return PlanResult(PlanStatus.INVALID_PROBLEM, '; '.join(reasons), problem)
        nlp, warm_solver, cold_solver = self.solvers(base, masses is not None)
        window = (elapsed / sol.tau_f, 1.0)
        guess, lam_g, lam_x = nlp.move((sol.times, sol.states, sol.tensions), sol.lam_g,
                                       sol.lam_x, sol.layout, window)
        inputs = {'start_state': x0, 'final_time': remaining if fixed_time else None}
        if masses is not None:
            inputs['masses'] = problem.masses
        new = None
        if lam_g is not None:
            new = nlp.solve(guess, solver=warm_solver, lam_g0=lam_g, lam_x0=lam_x, **inputs)
        if new is None or not new.converged:
            if new is not None:
                say(f'replan: primal-dual warm start ended {new.status}; retrying from the '
                    'primal guess')
            new = nlp.solve(guess, solver=cold_solver, **inputs)
        with_masses = ('' if masses is None else ' with masses '
                       + ', '.join(f'{m:.6g}' for m in problem.masses))
        say(f'replan at {elapsed:.6g} of {sol.tau_f:.6g}{with_masses}: {new.status} '
            f'({new.message}), cost to go {new.cost:.6g}, {new.iterations} iterations, '
            f'{new.solve_time_s:.2f} s')
        result = PlanResult(new.status, new.message, problem, new, starts_tried=1,
                            starts_converged=int(new.converged),
                            start_costs=[new.cost] if new.converged else [],
                            chosen_theta_1=float(x0[0]))
        if new.converged:
            # A plan of estimated masses is validated in their world, with code built once.
            law = None if masses is None else world_law(problem, self.settings, world)
            result = with_validation(result, self.settings, say, with_eq22=False,
                                     replaces=current, law=law)
        return replace(result, total_time_s=time.perf_counter() - t0)


def remainder(result: PlanResult, elapsed: float, settings: SearchSettings) -> PlanResult:
    """Return what remains of a plan from plan time ``elapsed`` on, sampled from then.

    This is what a failed replan keeps in force, so that it can be sent stamped at the
    replan time like a replan.
    """
    sampled = sample_plan(continuous_plan(result.problem, result.solution),
                          flight_law(result.problem, settings), settings.control_period,
                          start=elapsed)
    return replace(result, sampled=sampled)


class Solvers:
    """The planner and the replanner of one set of settings each, rebuilt when they change.

    A planner keeps worker processes and a replanner its NLPs: both are kept from one
    plan to the next while the settings stay the same.
    """

    def __init__(self) -> None:
        self._planner: Planner | None = None
        self._replanner: Replanner | None = None

    def planner(self, settings: SearchSettings) -> Planner:
        """Return the planner of these settings (the previous one is closed)."""
        if self._planner is None or self._planner.settings != settings:
            self.close()
            self._planner = Planner(settings)
        return self._planner

    def replanner(self, settings: SearchSettings) -> Replanner:
        """Return the replanner of these settings."""
        if self._replanner is None or self._replanner.settings != settings:
            self._replanner = Replanner(settings)
        return self._replanner

    def close(self) -> None:
        """Stop the planner's worker processes."""
        if self._planner is not None:
            self._planner.close()


@dataclass(frozen=True)
class ReplanOutcome:
    """What a replan at a replan time gave.

    Attributes
    ----------
    attempt : PlanResult
        The replanner's answer (converged and validated, or a failure with its reason).
    flown : PlanResult
        What is flown from the replan time: the replan, or (when it failed) the
        remainder of the plan in force, sampled from then.
    """

    attempt: PlanResult
    flown: PlanResult


class PlanInForce:
    """The plan in force, what a failed replan keeps, and when the next replan is due.

    The one policy of the planner node and of the offline flights with replanning: a
    replan that converges is put in force from its replan time; one that fails keeps the
    plan in force, whose remainder is flown (and sent) from that time as a replan would
    be; either way the next replan is scheduled from the replan time to the end of the
    plan that was in force.

    Parameters
    ----------
    schedule : ReplanSchedule
        Replan times, in the caller's time unit.
    to_tau : callable, optional
        Caller's time span to tau (default: the caller counts in tau).
    to_time : callable, optional
        The inverse of ``to_tau``.
    tolerance : float
        A replan is due from this much before its time on (the caller's unit).

    Attributes
    ----------
    result : PlanResult or None
        The solution in force (None before the first plan).
    start : float
        Time of its start.
    next_replan : float or None
        When it is replanned (None: never, or its replan has begun).
    """

    def __init__(self, schedule: ReplanSchedule,
                 to_tau: Callable[[float], float] = float,
                 to_time: Callable[[float], float] = float, tolerance: float = 0.0) -> None:
        self.schedule, self.to_tau, self.to_time = schedule, to_tau, to_time
        self.tolerance = tolerance
        self.result: PlanResult | None = None
        self.start = 0.0
        self.next_replan: float | None = None

    def _end(self) -> float:
        return self.start + self.to_time(self.result.solution.tau_f)

    def put(self, result: PlanResult, start: float) -> None:
        """Put a new plan (converged) in force from ``start``."""
        self.result, self.start = result, start
        self.next_replan = self.schedule.next_replan(start, self._end())

    def due(self, t: float) -> bool:
        """Whether the plan in force is to be replanned from the state at ``t``."""
        return self.next_replan is not None and t >= self.next_replan - self.tolerance

    def replan(self, replanner: Replanner, x: np.ndarray, t: float,
               progress: Progress | None = None, masses: Sequence[float] | None = None,
               world: np.ndarray | None = None) -> ReplanOutcome:
        """Replan the plan in force from the state ``x`` at ``t`` and apply the outcome.

        ``masses``, ``world``: plan with these masses instead of the problem's, validated
        in that world (:meth:`Replanner.replan`).
        """
        elapsed = self.to_tau(t - self.start)
        attempt = replanner.replan(self.result, elapsed, x, progress, masses, world)
        next_replan = self.schedule.next_replan(t, self._end())
        if attempt.ok:
            self.result, self.start, flown = attempt, t, attempt
        else:
            flown = remainder(self.result, elapsed, replanner.settings)
        self.next_replan = next_replan
        return ReplanOutcome(attempt, flown)


class SegmentFlier(Protocol):
    """What flies a run of periods of :func:`fly_with_replanning` in one go."""

    def fly(self, times: np.ndarray, k: int, stop: int, x: np.ndarray, states: np.ndarray,
            commanded: np.ndarray, tensions: np.ndarray) -> tuple[int, list[str]]:
        """Fly periods ``k`` to at most ``stop - 1`` from ``x`` into the arrays.

        Returns the periods flown and the limits the state after the last of them
        crosses (empty: none). With none flown the loop flies period ``k`` itself.
        """


@dataclass
class ReplannedFlight:
    """An offline flight with replanning (nondimensional).

    Attributes
    ----------
    times, states : numpy.ndarray
        Command times (K,) and the states flown (8, K).
    commanded : numpy.ndarray
        Commanded lengths Eq. 22 used at each time (3, K).
    replans : list of tuple
        (time, status) of each replan, in order.
    plans : list of tuple
        (start time, plan) of every plan flown, the first at 0.
    """

    times: np.ndarray
    states: np.ndarray
    commanded: np.ndarray
    replans: list
    plans: list
    tensions: np.ndarray | None = None


def estimated_masses(tracker: PlanTracker, total: float) -> np.ndarray | None:
    """Return the masses the tracker's estimator estimates now, or None without one.

    The fractions are those the law flies with (the estimate kept where the law is
    defined), times the total mass as configured: the motion does not tell the total.
    """
    if tracker.estimator is None:
        return None
    return tracker.estimator.world()[0:3] * float(total)


def fly_with_replanning(first: PlanResult, tracker: PlanTracker, world: HeldTensionIntegrator,
                        replanner: Replanner, schedule: ReplanSchedule, duration: float,
                        blend: float = 0.0, x0: np.ndarray | None = None,
                        measure: Callable[[np.ndarray], np.ndarray] | None = None,
                        check: Callable[[np.ndarray], list[str]] | None = None,
                        replan_with_estimate: bool = True,
                        segments: SegmentFlier | None = None) -> ReplannedFlight:
    """Fly a plan in ``world`` with ``tracker``, replanning as the nodes do over DDS.

    With an estimator in the tracker each replan plans with the masses estimated then
    (``replan_with_estimate``; False: the problem's, as without one).

    Parameters
    ----------
    first : PlanResult
        The validated plan, started at time 0 from its first state.
    tracker : PlanTracker
        The law flown (reset first).
    world : HeldTensionIntegrator
        The dynamics flown in (another model than the plan's for a model error).
    replanner : Replanner
        Replans the plan in force at each replan time from the state then.
    schedule : ReplanSchedule
        Replan times, in tau.
    duration : float
        Length of the flight, tau (past the plan's end: station keeping).
    blend : float
        Bumpless transfer time at each switch (tau).
    x0 : numpy.ndarray, optional
        The true start state (default: the plan's first state).
    measure : callable, optional
        ``x -> measured x``: what the law and the replans see of the true state
        (default: the truth itself).
    check : callable, optional
        ``x -> reasons``: the physical limits of the true state, checked at every step
        as the simulator checks them (default: none).
    replan_with_estimate : bool
        Whether the replans take the estimator's masses (when there is one).
    segments : SegmentFlier, optional
        Flies the periods between replans faster where it can (the same flight to
        rounding: it measures, commands, steps and checks as this loop does).

    Returns
    -------
    ReplannedFlight
        The true states; ``tensions`` holds the commanded tensions (3, K); each plan's
        problem has the masses it was planned with.

    Raises
    ------
    RuntimeError
        When the integration breaks down, or (with ``check``) when a state violates the
        limits: the flight halts there, as the simulator halts.
    """
    step = replanner.settings.control_period
    tracker.reset()
    tracker.set_plan(0.0, first.sampled.profile, first.sampled.reference, step)
    force = PlanInForce(schedule, tolerance=1e-12)
    force.put(first, 0.0)
    count = int(np.ceil(duration / step - 1e-9)) + 1
    times = np.arange(count) * step
    states = np.empty((8, count))
    commanded = np.empty((3, count))
    tensions = np.empty((3, count))
    replans, plans = [], [(0.0, first)]
    x = (first.sampled.states[:, 0] if x0 is None else np.asarray(x0, dtype=float)).copy()
    total = float(sum(first.problem.masses))
    k = 0
    while k < count:
        t = times[k]
        states[:, k] = x
        if segments is not None and k + 1 < count and not force.due(t):
            # The next replan's period, or the last (which commands without a step).
            stop = count - 1 if force.next_replan is None else min(count - 1, int(
                np.searchsorted(times, force.next_replan - force.tolerance)))
            done, reasons = segments.fly(times, k, stop, x, states, commanded, tensions)
            if done:
                k += done
                x = states[:, k].copy()
                if reasons:
                    raise RuntimeError(f'halted at {times[k] / (2.0 * np.pi):.4f} orbits: '
                                       + '; '.join(reasons))
                continue
        seen = x if measure is None else measure(x)
        if force.due(t):
            # The estimate of the states so far: the one the law flies with now.
            masses = estimated_masses(tracker, total) if replan_with_estimate else None
            # Validated in the world the law flies in now: the gains it designs for the
            # replan are then the validation's own.
            estimate = None if masses is None else tracker.law.world
            outcome = force.replan(replanner, seen, float(t), masses=masses, world=estimate)
            replans.append((float(t), outcome.attempt.status))
            if outcome.attempt.ok:
                plans.append((float(t), outcome.attempt))
            sampled = outcome.flown.sampled
            tracker.set_plan(float(t), sampled.profile, sampled.reference, step, blend)
        out = tracker.command(float(t), seen)
        commanded[:, k] = out.commanded
        tensions[:, k] = out.tensions
        if k + 1 < count:
            x = world.step(x, out.tensions, step)
            reasons = check(x) if check is not None else None
            if reasons:
                raise RuntimeError(f'halted at {times[k + 1] / (2.0 * np.pi):.4f} orbits: '
                                   + '; '.join(reasons))
        k += 1
    return ReplannedFlight(times, states, commanded, replans, plans, tensions)
