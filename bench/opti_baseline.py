"""The planner's yardstick: a plain multistart Hermite-Simpson search written with Opti.

What a user would write first with CasADi's ``Opti`` stack: the same problem (the model's
dynamics, boundary conditions, path constraints, bounds and cost), Hermite-Simpson
collocation in its separated form on the problem's own grid, built once and solved from
each initial orientation spread over a turn from the planner's initial guess, IPOPT with
its default settings or as a user would tune it (:data:`BASELINES`), and the cheapest
converged solve kept. No coarse search, no symmetry, no warm start, no refinement, no
validation flight.

It is written independently of :mod:`tether_formation.planning.transcription` (only the
model and the guess are shared), so its optimum is also a second computation of the planner's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import time
from typing import Sequence

import casadi as ca
import numpy as np

from tether_formation.dynamics.model import FormationModel, STATE_SIZE
from tether_formation.planning.guess import linear_guess
from tether_formation.planning.problem import ManeuverProblem
from tether_formation.planning.settings import SearchSettings
from tether_formation.planning.transcription import HermiteSimpson

# The planner's default guess of a free final time, so that both start from one guess.
TAU_F_GUESS = SearchSettings().tau_f_guess


@dataclass
class OptiSearch:
    """Result of :func:`opti_search`.

    Attributes
    ----------
    cost : float
        Cheapest converged cost (nan if none converged).
    tau_f : float
        Its final time.
    wall_s : float
        Wall time of the whole search: every build and every solve.
    statuses : list of str
        IPOPT's return status per start.
    costs : list of float
        Cost per start (nan where the solve failed).
    states, mid_states, tensions : ndarray or None
        The cheapest solve's node states (8, N+1), midpoint states (8, N) and node
        tensions (3, N+1).
    """

    cost: float
    tau_f: float
    wall_s: float
    statuses: list[str] = field(default_factory=list)
    costs: list[float] = field(default_factory=list)
    states: np.ndarray | None = None
    mid_states: np.ndarray | None = None
    tensions: np.ndarray | None = None


def _hermite_simpson(opti: ca.Opti, problem: ManeuverProblem, model: FormationModel,
                     n: int):
    """Declare the collocation problem on ``opti``; returns its decision variables."""
    p = problem
    x = opti.variable(STATE_SIZE, n + 1)
    xm = opti.variable(STATE_SIZE, n)
    u = opti.variable(3, n + 1)
    tf = opti.variable() if p.final_time is None else p.final_time
    h = tf / n
    f = model.dynamics
    lengths = model.lengths
    cost = 0
    w1, w2 = p.weights
    rel_lo, rel_hi = (math.radians(v) for v in p.theta_rel_bounds_deg)
    u_lo, u_hi = p.tension_bounds

    def integrand(xk, uk):
        rates = f(xk, uk)
        lacc = model.length_accelerations(xk, uk)
        return w1 * ca.sumsqr(rates[4:6]) + w2 * ca.sumsqr(lacc)

    def path(xk, uk):
        opti.subject_to(opti.bounded(rel_lo, xk[0] - xk[1], rel_hi))
        opti.subject_to(xk[2:4] >= p.min_length)
        if p.closed:
            opti.subject_to(lengths(xk)[0][2] >= p.min_length)
        if uk is not None:
            opti.subject_to(opti.bounded(u_lo, uk, u_hi))

    for k in range(n):
        xa, xb, ua, ub = x[:, k], x[:, k + 1], u[:, k], u[:, k + 1]
        um = 0.5 * (ua + ub)
        fa, fb, fm = f(xa, ua), f(xb, ub), f(xm[:, k], um)
        opti.subject_to(xm[:, k] == 0.5 * (xa + xb) + h / 8.0 * (fa - fb))
        opti.subject_to(xb == xa + h / 6.0 * (fa + 4.0 * fm + fb))
        path(xa, ua)
        path(xm[:, k], None)
        if p.cost == 'acceleration':
            cost = cost + h / 6.0 * (integrand(xa, ua) + 4.0 * integrand(xm[:, k], um)
                                     + integrand(xb, ub))
    path(x[:, n], u[:, n])
    if not p.closed:
        opti.subject_to(u[2, :] == 0.0)
    for col, bnd in ((x[:, 0], p.start), (x[:, n], p.end)):
        for row, value in bnd.fixed_states().items():
            opti.subject_to(col[row] == value)
        if bnd.theta_rel_deg is not None:
            opti.subject_to(col[0] - col[1] == math.radians(bnd.theta_rel_deg))
        if bnd.lambda_3 is not None:
            opti.subject_to(lengths(col)[0][2] == bnd.lambda_3)
    if p.final_time is None:
        opti.subject_to(opti.bounded(*p.final_time_bounds, tf))
        cost = tf
    opti.minimize(cost)
    return x, xm, u, tf


@dataclass(frozen=True)
class BaselineOptions:
    """How a plain search is set up: where its starts lie and what IPOPT is told.

    Attributes
    ----------
    span_deg : float
        The initial orientations of tether 1 are spread evenly over this angle.
    ipopt : tuple of (str, object)
        IPOPT options beyond silence (none: its defaults).
    expand : bool
        Expand Opti's MX graph to SX before solving (CasADi's ``expand``).
    """

    span_deg: float = 360.0
    ipopt: tuple[tuple[str, object], ...] = ()
    expand: bool = False

    def describe(self) -> str:
        """Return the options in words, for the tables that name them."""
        told = ', '.join(f'{k}: {v}' for k, v in self.ipopt) or 'IPOPT defaults'
        return (f'starts over {self.span_deg:g} deg; {told}'
                + ('; expand' if self.expand else ''))


# The two plain searches the planner is held against: Opti as first written (IPOPT's
# defaults, starts over a full turn), and as a CasADi user would tune it (the adaptive
# barrier, the graph expanded, the starts over half a turn: a formation turned by
# 180 deg is the same problem, so the same starts lie twice as densely).
BASELINES = {
    'default': BaselineOptions(),
    'adaptive': BaselineOptions(180.0, (('mu_strategy', 'adaptive'),), True),
}


def opti_search(problem: ManeuverProblem, starts: int = 12,
                n_intervals: int | None = None,
                options: BaselineOptions = BaselineOptions(),
                orientations_deg: Sequence[float] | None = None) -> OptiSearch:
    """Solve ``problem`` from ``starts`` orientations; keep the cheapest.

    Parameters
    ----------
    problem : ManeuverProblem
        The maneuver (its ``n_intervals`` unless ``n_intervals`` is given).
    starts : int
        Initial orientations of tether 1, evenly spread over ``options.span_deg``.
    n_intervals : int or None
        Collocation intervals.
    options : BaselineOptions
        The spread of the starts and IPOPT's options.
    orientations_deg : sequence of float or None
        The initial orientations of tether 1 instead (``starts`` and the spread unused).

    Returns
    -------
    OptiSearch
        The cheapest optimum, every start's status and cost, and the wall time.
    """
    n = int(n_intervals or problem.n_intervals)
    model = FormationModel.from_masses(problem.masses)
    # Only for the initial guess's layout: the planner's guess, so both start alike (not
    # timed: the baseline is charged with its own builds and solves only).
    layout = HermiteSimpson(problem, n, mapped=True)
    t0 = time.perf_counter()
    statuses, costs = [], []
    best = OptiSearch(math.nan, math.nan, 0.0, statuses, costs)
    thetas = (np.radians(np.asarray(orientations_deg, dtype=float))
              if orientations_deg is not None
              else np.linspace(0.0, math.radians(options.span_deg), starts, endpoint=False))
    # Built once and solved from each start, as a user of Opti would: only the initial
    # values change between the solves, so Opti keeps its solver.
    opti = ca.Opti()
    x, xm, u, tf = _hermite_simpson(opti, problem, model, n)
    opti.solver('ipopt', {'print_time': False, 'expand': options.expand},
                {'print_level': 0, 'sb': 'yes', **dict(options.ipopt)})
    for theta in thetas:
        states, mids, tensions, tau_f = layout.unpack(
            linear_guess(layout, float(theta), TAU_F_GUESS), problem.final_time)
        opti.set_initial(x, states)
        opti.set_initial(xm, mids)
        opti.set_initial(u, tensions)
        if problem.final_time is None:
            opti.set_initial(tf, tau_f)
        try:
            sol = opti.solve()
        except RuntimeError:  # IPOPT did not succeed: a failed start, as in the planner
            statuses.append(opti.stats().get('return_status', 'failed'))
            costs.append(math.nan)
            continue
        statuses.append(opti.stats()['return_status'])
        costs.append(float(sol.value(opti.f)))
        if not costs[-1] >= best.cost:
            best.cost, best.tau_f = costs[-1], float(sol.value(tf))
            best.states, best.mid_states, best.tensions = (
                np.asarray(sol.value(v)).reshape(v.shape) for v in (x, xm, u))
    best.wall_s = time.perf_counter() - t0
    return best


def search_record(problem: ManeuverProblem, starts: int = 12,
                  options: BaselineOptions = BaselineOptions()) -> dict:
    """Run :func:`opti_search` on ``problem``'s grid; return what the results keep of it.

    Its options in words, wall time, cheapest cost and final time, starts (tried and
    converged), every start's cost, and the grid.
    """
    search = opti_search(problem, starts, options=options)
    return {'options': options.describe(), 'wall_s': search.wall_s, 'cost': search.cost,
            'tau_f': search.tau_f, 'starts': starts,
            'starts_converged': sum(s == 'Solve_Succeeded' for s in search.statuses),
            'costs': search.costs, 'n_intervals': problem.n_intervals}
