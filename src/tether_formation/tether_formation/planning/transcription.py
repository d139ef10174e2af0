"""Hermite-Simpson direct collocation of a :class:`ManeuverProblem`, solved with IPOPT.

Separated form: the states at the ``N + 1`` nodes and the ``N`` interval midpoints are
all decision variables, with the Hermite interpolation and Simpson quadrature defects as
equality constraints. Tensions are decision variables at the nodes and are linear in
between (their midpoint value is the mean of the two ends), so a bound that holds at the
nodes holds everywhere. The intervals are equal unless a grid of interval fractions is
given (mesh refinement splits the intervals where the collocation error concentrates).
The NLP is built from the model's SX functions, so IPOPT gets exact sparse first and
second derivatives; they are assembled from each collocation point's own
(:mod:`.lifted_derivatives`), everything nonlinear passing through :func:`point_outputs`.
"""

from __future__ import annotations

from dataclasses import dataclass
import hashlib
import math
import time
from typing import Callable, Sequence

import casadi as ca
import numpy as np

from .lifted_derivatives import LiftedDerivatives, PointGroup
from .problem import ManeuverProblem
from ..dynamics.model import FormationModel, mass_fractions, parametric_motion, STATE_SIZE

_CONVERGED = ('Solve_Succeeded', 'Solved_To_Acceptable_Level')
# IPOPT calls the progress callback every this many iterations.
_PROGRESS_STEP = 5
# The rows of a collocation point's outputs (point_outputs): the state derivative, the
# third tether's length, then the cost's integrand (acceleration cost only).
_XDOT, _LAMBDA_3, _INTEGRAND = slice(0, STATE_SIZE), STATE_SIZE, STATE_SIZE + 1
_STATUS = {
    'Infeasible_Problem_Detected': 'infeasible',
    'Maximum_Iterations_Exceeded': 'iteration_limit',
    'Maximum_CpuTime_Exceeded': 'time_limit',
    'Maximum_WallTime_Exceeded': 'time_limit',
}


@dataclass(frozen=True)
class NlpLayout:
    """Where the parts of a collocation NLP's decision vector and constraints lie.

    The decision vector holds the node states (8, N+1), the midpoint states (8, N) and
    the node tensions (3, N+1), each column after column, then the final time when it is
    free. The constraints are blocks of ``rows`` values at every interval, at every node,
    or once at the start or end; the multipliers of both follow the same layout.

    Attributes
    ----------
    n : int
        Collocation intervals.
    free_time : bool
        Whether the final time is the last decision variable.
    constraints : tuple of (int, str, bool)
        The constraint blocks in order: rows, where ('interval', 'node', 'start' or
        'end') and whether its size scales with the interval length.
    fractions : tuple of float or None
        Interval lengths as fractions of the horizon (summing to one); None: equal.
    """

    n: int
    free_time: bool
    constraints: tuple[tuple[int, str, bool], ...] = ()
    fractions: tuple[float, ...] | None = None

    @property
    def node_grid(self) -> np.ndarray:
        """Node times over the final time, from 0 to 1 (N + 1,)."""
        return normalised_nodes(self.n, self.fractions)

    @property
    def grid(self) -> np.ndarray:
        """Node and midpoint times over the final time, in time order (2N + 1,)."""
        return with_midpoints(self.node_grid)

    @property
    def nodes(self) -> slice:
        """Return the node states' part of the decision vector."""
        return slice(0, STATE_SIZE * (self.n + 1))

    @property
    def midpoints(self) -> slice:
        """Return the midpoint states' part of the decision vector."""
        return slice(self.nodes.stop, self.nodes.stop + STATE_SIZE * self.n)

    @property
    def tensions(self) -> slice:
        """Return the node tensions' part of the decision vector."""
        return slice(self.midpoints.stop, self.midpoints.stop + 3 * (self.n + 1))

    @property
    def size(self) -> int:
        """Length of the decision vector."""
        return self.tensions.stop + int(self.free_time)

    def pack(self, states: np.ndarray, mid_states: np.ndarray, tensions: np.ndarray,
             tau_f: float) -> np.ndarray:
        """Decision vector from node states (8, N+1), midpoint states (8, N), tensions."""
        parts = [np.ravel(states, order='F'), np.ravel(mid_states, order='F'),
                 np.ravel(tensions, order='F')]
        if self.free_time:
            parts.append([tau_f])
        return np.concatenate(parts)

    def split(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Node states, midpoint states, tensions and the rest (final time) of a vector.

        Also splits the bound multipliers, which follow the same layout.
        """
        w = np.asarray(w, dtype=float).ravel()
        if w.size != self.size:
            raise ValueError(f'a vector of {w.size} values does not fit a layout of '
                             f'{self.size} ({self.n} intervals)')
        n = self.n
        return (w[self.nodes].reshape(n + 1, STATE_SIZE).T,
                w[self.midpoints].reshape(n, STATE_SIZE).T,
                w[self.tensions].reshape(n + 1, 3).T, w[self.tensions.stop:])

    def unpack(self, w: np.ndarray, tau_f: float | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Node states, midpoint states, node tensions and tau_f of a decision vector.

        ``tau_f``: the final time when it is fixed (not part of the vector).
        """
        x, xm, u, rest = self.split(w)
        if self.free_time:
            tau_f = rest[0]
        elif tau_f is None:
            raise ValueError('a fixed-time layout needs the final time to unpack')
        return x, xm, u, float(tau_f)

    def interleave(self, w: np.ndarray, tau_f: float | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return times, states and tensions at nodes and midpoints of a decision vector."""
        x, xm, u, tf = self.unpack(w, tau_f)
        return interleave(x, xm, u, tf, self.node_grid)

    def split_constraints(self, g: np.ndarray) -> list[tuple[str, bool, np.ndarray]]:
        """Cut constraint values (or their multipliers) into blocks.

        Returns
        -------
        list of (str, bool, numpy.ndarray)
            Per block: where, whether it scales with the interval length, and its values,
            (rows, points) with a column per interval or node (one for start and end).
        """
        out, offset = [], 0
        points_of = {'interval': self.n, 'node': self.n + 1}
        for rows, where, scaled in self.constraints:
            points = points_of.get(where, 1)
            out.append((where, scaled,
                        np.asarray(g[offset:offset + rows * points]).reshape(points, rows).T))
            offset += rows * points
        if offset != np.size(g):
            raise ValueError(f'{np.size(g)} constraint values do not fit a layout of '
                             f'{offset} ({self.n} intervals)')
        return out


@dataclass
class Solution:
    """One IPOPT solve of the collocation NLP (nondimensional).

    Attributes
    ----------
    status : str
        'converged', 'infeasible', 'iteration_limit', 'time_limit' or 'failed'.
    message : str
        IPOPT's return status.
    cost, tau_f : float
        Objective and final time.
    iterations : int
        IPOPT iterations.
    solve_time_s : float
        Wall time of the solve.
    constraint_violation : float
        Largest violation of the NLP constraints and bounds at the returned point.
    times : numpy.ndarray
        Node and midpoint times, shape (2N + 1,).
    states : numpy.ndarray
        States at those times, shape (8, 2N + 1).
    tensions : numpy.ndarray
        Tensions at those times, shape (3, 2N + 1).
    decision : numpy.ndarray
        The raw NLP solution (for warm starts).
    lam_g, lam_x : numpy.ndarray or None
        Constraint and bound multipliers (for primal-dual warm starts).
    layout : NlpLayout or None
        How the NLP that produced it is laid out (to move the solution and its
        multipliers onto another grid or horizon).
    """

    status: str
    message: str
    cost: float
    tau_f: float
    iterations: int
    solve_time_s: float
    constraint_violation: float
    times: np.ndarray
    states: np.ndarray
    tensions: np.ndarray
    decision: np.ndarray
    lam_g: np.ndarray | None = None
    lam_x: np.ndarray | None = None
    layout: NlpLayout | None = None

    @property
    def converged(self) -> bool:
        """Whether IPOPT reported success."""
        return self.status == 'converged'


class HermiteSimpson:
    """The collocation NLP of one problem on one grid.

    Parameters
    ----------
    problem : ManeuverProblem
        What to solve.
    n_intervals : int
        Number of collocation intervals (overrides the problem's).
    max_iter : int
        IPOPT iteration limit.
    max_wall_time_s : float
        IPOPT wall-time limit.
    fractions : sequence of float or None
        Interval lengths as fractions of the horizon, N positive values (normalised to
        sum to one); None: N equal intervals.
    mapped : bool
        False: the constraints and cost as one expanded SX graph. True: an MX graph of
        calls to mapped SX functions, cheaper to build on fine grids. Either way IPOPT's
        derivatives are those of ``derivatives``.
    derivatives : str
        'lifted' (default): assembled point by point (:mod:`.lifted_derivatives`), as
        fast per iteration as CasADi's expanded SX derivatives and built in a tenth of
        the time. 'automatic': CasADi's differentiation of the whole graph (the check of
        the former).
    from_state : bool
        The replanning form: the whole start state and a fixed final time are inputs of
        each :meth:`solve` (bounds and an NLP parameter), so one NLP and one solver
        serve every replan; the problem's start conditions are not used.
    masses_input : bool
        The masses are inputs of each :meth:`solve` too (NLP parameters, after a fixed
        final time): one NLP and its compiled derivatives then serve any masses, where
        masses folded into the expressions as constants make a new NLP, and new code to
        compile, for each. The problem's masses are not used.
    """

    def __init__(self, problem: ManeuverProblem, n_intervals: int | None = None,
                 max_iter: int = 3000, max_wall_time_s: float = 600.0,
                 mapped: bool = False, from_state: bool = False,
                 fractions: Sequence[float] | None = None,
                 derivatives: str = 'lifted', masses_input: bool = False) -> None:
        if derivatives not in ('lifted', 'automatic'):
            raise ValueError(f"derivatives: expected 'lifted' or 'automatic', got "
                             f'{derivatives!r}')
        self.problem = problem
        self.derivatives = derivatives
        self.mapped = bool(mapped)
        self.from_state = bool(from_state)
        self.masses_input = bool(masses_input)
        if fractions is not None:
            frac = np.asarray(fractions, dtype=float)
            if frac.ndim != 1 or frac.size < 1 or not np.all(frac > 0.0):
                raise ValueError('fractions: expected positive interval fractions')
            self.fractions: tuple[float, ...] | None = tuple(frac / frac.sum())
            self.n = frac.size
        else:
            self.fractions = None
            self.n = int(n_intervals or problem.n_intervals)
        self.model = FormationModel.from_masses(problem.masses)
        self.max_iter, self.max_wall_time_s = max_iter, max_wall_time_s
        self._build()

    # ------------------------------------------------------------------ NLP
    def _build(self) -> None:
        p, n = self.problem, self.n
        sym = ca.MX if self.mapped else ca.SX
        x = sym.sym('X', STATE_SIZE, n + 1)
        xm = sym.sym('Xm', STATE_SIZE, n)
        u = sym.sym('U', 3, n + 1)
        free_time = p.final_time is None
        # The replanning form takes a fixed final time as a parameter.
        self._time_input = self.from_state and not free_time
        param = sym.sym('T') if self._time_input else sym(0, 1)
        # The mass fractions follow it when they are inputs; every point takes them.
        mu = sym.sym('mu', 3) if self.masses_input else None
        masses = [] if mu is None else [mu]
        if mu is not None:
            param = ca.vertcat(param, mu)
        if free_time:
            tf = sym.sym('tf')
            self._scale: str | float = 'decision'
        elif self.from_state:
            tf, self._scale = param if mu is None else param[0], 'parameter'
        else:
            tf, self._scale = sym(p.final_time), float(p.final_time)
        node_phi, mid_phi = point_outputs(self.model, p, self.masses_input)
        # Node k has (x_k, u_k), midpoint k (xm_k, u_k, u_k+1): the tension is linear
        # over an interval, its midpoint value the mean of the two ends.
        z_nodes, z_mids = ca.vertcat(x, u), ca.vertcat(xm, u[:, :-1], u[:, 1:])
        phi = ca.vertcat(ca.vec(node_phi.map(n + 1)(z_nodes, *masses)),
                         ca.vec(mid_phi.map(n)(z_mids, *masses)))
        lifted, blocks, bounds_g = self._lifted(node_phi.size1_out(0))
        v = ca.vertcat(ca.vec(x), ca.vec(xm), ca.vec(u))
        g, cost = lifted(v, tf, phi)
        self._lifted_fn = lifted
        self._points = (node_phi, mid_phi)

        # Decision vector and its bounds.
        w = ca.vertcat(v, tf) if free_time else v
        lbx_x = np.full((STATE_SIZE, n + 1), -np.inf)
        ubx_x = np.full((STATE_SIZE, n + 1), np.inf)
        lbx_x[2:4, :] = p.min_length
        ends = [] if self.from_state else [(0, p.start)]
        for col, bnd in ends + [(n, p.end)]:
            for row, value in bnd.fixed_states().items():
                lbx_x[row, col] = ubx_x[row, col] = value
        lbx_m = np.full((STATE_SIZE, n), -np.inf)
        ubx_m = np.full((STATE_SIZE, n), np.inf)
        lbx_m[2:4, :] = p.min_length
        u_lo, u_hi = p.tension_bounds
        lbx_u = np.full((3, n + 1), u_lo)
        ubx_u = np.full((3, n + 1), u_hi)
        if not p.closed:
            lbx_u[2, :] = ubx_u[2, :] = 0.0
        lbx = [lbx_x.ravel(order='F'), lbx_m.ravel(order='F'), lbx_u.ravel(order='F')]
        ubx = [ubx_x.ravel(order='F'), ubx_m.ravel(order='F'), ubx_u.ravel(order='F')]
        if free_time:
            lbx.append([p.final_time_bounds[0]])
            ubx.append([p.final_time_bounds[1]])

        self._w, self._p = w, param
        self.layout = NlpLayout(n, free_time, blocks, self.fractions)
        self.lbx, self.ubx = np.concatenate(lbx), np.concatenate(ubx)
        self.lbg, self.ubg = bounds_g
        nlp = {'x': w, 'f': cost, 'g': g, 'p': param}
        self._nlp = nlp
        self._structure: str | None = None
        self._derivatives: tuple[ca.Function, ...] | None = None
        self._g = ca.Function('g', [w, param], [nlp['g']])
        self._f = ca.Function('f', [w, param], [cost])

    def _lifted(self, n_phi: int) -> tuple[ca.Function, tuple, tuple[np.ndarray, np.ndarray]]:
        """Return the constraints and cost in terms of the variables and the point outputs.

        An SX function ``(v, s, phi) -> (g, cost)`` of the decision variables other than
        the final time (node states, midpoint states, node tensions), the time scale
        ``s`` and the point outputs of :func:`point_outputs` (nodes, then midpoints);
        with the layout of its constraint blocks and their bounds.
        """
        p, n = self.problem, self.n
        x = ca.SX.sym('X', STATE_SIZE, n + 1)
        xm = ca.SX.sym('Xm', STATE_SIZE, n)
        u = ca.SX.sym('U', 3, n + 1)
        s = ca.SX.sym('s')
        phi_nodes = ca.SX.sym('phi', n_phi, n + 1)
        phi_mids = ca.SX.sym('phim', n_phi, n)
        if self.fractions is None:
            h = s / n
            h_rows = h
        else:
            h = s * ca.DM(self.fractions).T  # (1, N): the interval lengths
            h_rows = ca.repmat(h, STATE_SIZE, 1)
        f_nodes, f_mid = phi_nodes[_XDOT, :], phi_mids[_XDOT, :]
        defect_mid = (xm - 0.5 * (x[:, :-1] + x[:, 1:])
                      - h_rows / 8.0 * (f_nodes[:, :-1] - f_nodes[:, 1:]))
        defect = x[:, 1:] - x[:, :-1] - h_rows / 6.0 * (
            f_nodes[:, :-1] + 4.0 * f_mid + f_nodes[:, 1:])

        g, lbg, ubg = [], [], []
        # How each block of constraints is laid out, for moving multipliers between grids:
        # (rows, where: 'interval' | 'node' | 'start' | 'end', scales with h).
        blocks: list[tuple[int, str, bool]] = []

        def add(expr, lo, hi, rows, where, scaled):
            expr = ca.vec(expr)
            g.append(expr)
            lbg.append(np.full(expr.numel(), lo))
            ubg.append(np.full(expr.numel(), hi))
            blocks.append((rows, where, scaled))

        add(defect_mid, 0.0, 0.0, STATE_SIZE, 'interval', True)
        add(defect, 0.0, 0.0, STATE_SIZE, 'interval', False)
        rel_lo, rel_hi = (math.radians(v) for v in p.theta_rel_bounds_deg)
        add(x[0, :] - x[1, :], rel_lo, rel_hi, 1, 'node', True)
        add(xm[0, :] - xm[1, :], rel_lo, rel_hi, 1, 'interval', True)
        if p.closed:
            add(phi_nodes[_LAMBDA_3, :], p.min_length, np.inf, 1, 'node', True)
            add(phi_mids[_LAMBDA_3, :], p.min_length, np.inf, 1, 'interval', True)
        ends = [] if self.from_state else [(0, p.start, 'start')]
        for col, bnd, where in ends + [(n, p.end, 'end')]:
            if bnd.theta_rel_deg is not None:
                add(x[0, col] - x[1, col], math.radians(bnd.theta_rel_deg),
                    math.radians(bnd.theta_rel_deg), 1, where, False)
            if bnd.lambda_3 is not None:
                add(phi_nodes[_LAMBDA_3, col], bnd.lambda_3, bnd.lambda_3, 1, where, False)
        if p.cost == 'min_time':
            cost = s
        else:
            cost = ca.sum2(h / 6.0 * (phi_nodes[_INTEGRAND, :-1] + 4.0 * phi_mids[_INTEGRAND, :]
                                      + phi_nodes[_INTEGRAND, 1:]))
        v = ca.vertcat(ca.vec(x), ca.vec(xm), ca.vec(u))
        phi = ca.vertcat(ca.vec(phi_nodes), ca.vec(phi_mids))
        lifted = ca.Function('lifted', [v, s, phi], [ca.vertcat(*g), cost])
        return lifted, tuple(blocks), (np.concatenate(lbg), np.concatenate(ubg))

    def lifted_derivatives(self) -> LiftedDerivatives:
        """Return the point-by-point derivatives of this NLP (:mod:`.lifted_derivatives`)."""
        lay = self.layout
        # Where each node's and midpoint's variables lie: the layout split of the indices.
        nodes, mids, tens, _ = (a.astype(np.intp) for a in lay.split(np.arange(lay.size)))
        node_phi, mid_phi = self._points
        # The mass fractions are the last three NLP parameters.
        mu = (np.arange(self._p.numel() - 3, self._p.numel()) if self.masses_input
              else None)
        groups = [PointGroup(node_phi, np.vstack([nodes, tens]), mu),
                  PointGroup(mid_phi, np.vstack([mids, tens[:, :-1], tens[:, 1:]]), mu)]
        return LiftedDerivatives(self._lifted_fn, groups, lay.size, self._scale,
                                 self._p.numel())

    def structure_key(self) -> str:
        """Return a digest of the symbolic NLP and its solver options.

        Two problems that differ only in values the solver takes at each solve (bounds:
        the boundary conditions, the tension and length limits) have the same digest and
        can share one solver: building one is most of a coarse NLP's cost (0.7 s at 40
        intervals), and a problem and its mirror image are such a pair.
        """
        if self._structure is None:
            nlp = self._nlp
            text = ca.Function('nlp', [nlp['x'], nlp['p']], [nlp['f'], nlp['g']]).serialize()
            text += f'|{self.max_iter}|{self.max_wall_time_s!r}|{self.derivatives}'
            self._structure = hashlib.sha256(text.encode()).hexdigest()
        return self._structure

    def solver(self, progress: Callable[[int, float, float], None] | None = None,
               warm: bool = False):
        """Return an IPOPT solver of this NLP (``warm``: for primal-dual warm starts)."""
        opts = {
            'ipopt.print_level': 0, 'print_time': False, 'ipopt.sb': 'yes',
            'ipopt.max_iter': self.max_iter, 'ipopt.tol': 1e-9,
            'ipopt.constr_viol_tol': 1e-10, 'ipopt.acceptable_tol': 1e-7,
            'ipopt.max_wall_time': float(self.max_wall_time_s),
            'ipopt.mu_strategy': 'adaptive',
            # AMF ordering: on the banded collocation KKT systems MUMPS' automatic choice
            # needs up to ten times more iterations (inertia corrections) at 400 intervals.
            'ipopt.mumps_pivot_order': 2,
        }
        if warm:
            # QAMD, made for quasi-dense rows (a free final time couples every node): on
            # the warm-started fine grids it took 21 % off the spin-up's 400-interval
            # solve and 24 % off the despin's, with the same iterations; on the search's
            # coarse grids from cold starts it was 20 % slower than AMF.
            opts['ipopt.mumps_pivot_order'] = 6
            # Start from given multipliers near the optimum: a small barrier and no push
            # away from active bounds (bang-bang tensions sit on them).
            opts.update({'ipopt.warm_start_init_point': 'yes', 'ipopt.mu_init': 1e-6,
                         'ipopt.warm_start_bound_push': 1e-9,
                         'ipopt.warm_start_mult_bound_push': 1e-9,
                         'ipopt.warm_start_slack_bound_push': 1e-9,
                         # Inertia-free curvature test: near the optimum it spares the
                         # repeated factorisations of inertia correction on fine grids.
                         'ipopt.neg_curv_test_tol': 1e-10})
        if self.derivatives == 'lifted':
            if self._derivatives is None:
                lifted = self.lifted_derivatives()
                self._derivatives = (lifted.gradient_function(), lifted.jacobian_function(),
                                     lifted.hessian_function())
            opts['grad_f'], opts['jac_g'], opts['hess_lag'] = self._derivatives
        if progress is not None:
            # CasADi keeps only a weak reference to a Python callback: hold it here, or it
            # is collected and IPOPT fails at its first report.
            self._progress_callback = _Progress(progress, self._nlp, self)
            opts['iteration_callback'] = self._progress_callback
            opts['iteration_callback_step'] = _PROGRESS_STEP
        return ca.nlpsol('hermite_simpson', 'ipopt', self._nlp, opts)

    # ------------------------------------------------------------------ guesses
    def pack(self, states: np.ndarray, mid_states: np.ndarray, tensions: np.ndarray,
             tau_f: float) -> np.ndarray:
        """Decision vector from node states (8, N+1), midpoint states (8, N), tensions."""
        return self.layout.pack(states, mid_states, tensions, tau_f)

    def unpack(self, w: np.ndarray, final_time: float | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Node states, midpoint states, node tensions and tau_f of a decision vector.

        ``final_time``: the fixed final time of the replanning form.
        """
        if self.layout.free_time:
            return self.layout.unpack(w)
        fixed = self._time(final_time)[0] if self.from_state else self.problem.final_time
        return self.layout.unpack(w, fixed)

    def _time(self, final_time: float | None) -> list[float]:
        """Return the fixed final time of the replanning form as a parameter, or none."""
        if not self._time_input:
            return []
        if final_time is None or not final_time > 0.0:
            raise ValueError(f'the replanning form needs a final time > 0, got {final_time}')
        return [float(final_time)]

    def _param(self, final_time: float | None,
               masses: Sequence[float] | None = None) -> list[float]:
        """Return the NLP parameters: a fixed final time, then the mass fractions, or none."""
        out = self._time(final_time)
        if self.masses_input:
            if masses is None:
                raise ValueError('this NLP takes the masses as inputs: none were given')
            out += mass_fractions(masses).tolist()
        return out

    def bounds(self, start_state: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the decision vector (the replanning form: with the start state fixed)."""
        if not self.from_state:
            return self.lbx, self.ubx
        if start_state is None or np.shape(start_state) != (STATE_SIZE,):
            raise ValueError('the replanning form needs the start state (8 values)')
        lbx, ubx = self.lbx.copy(), self.ubx.copy()
        lbx[:STATE_SIZE] = ubx[:STATE_SIZE] = np.asarray(start_state, dtype=float)
        return lbx, ubx

    # ------------------------------------------------------------------ solve
    def solve(self, guess: np.ndarray,
              progress: Callable[[int, float, float], None] | None = None,
              solver=None, lam_g0: np.ndarray | None = None,
              lam_x0: np.ndarray | None = None, start_state: np.ndarray | None = None,
              final_time: float | None = None,
              masses: Sequence[float] | None = None) -> Solution:
        """Solve from the decision vector ``guess``; failure is a status, not an error.

        ``lam_g0``, ``lam_x0``: multipliers for a solver built with ``warm=True``.
        ``start_state``, ``final_time``: the inputs of the replanning form; ``masses``
        those of ``masses_input`` (any unit: their fractions are taken).
        """
        solver = solver or self.solver(progress)
        t0 = time.perf_counter()
        lbx, ubx = self.bounds(start_state)
        param = self._param(final_time, masses)
        args = {'x0': guess, 'lbx': lbx, 'ubx': ubx, 'lbg': self.lbg, 'ubg': self.ubg,
                'p': param}
        if lam_g0 is not None and lam_x0 is not None:
            args.update(lam_g0=lam_g0, lam_x0=lam_x0)
        try:
            out = solver(**args)
            stats = solver.stats()
            message = str(stats.get('return_status', 'unknown'))
        except RuntimeError as exc:  # evaluation errors (NaN in a derivative) end up here
            out, stats, message = None, {}, f'error: {exc}'
        elapsed = time.perf_counter() - t0
        lam_g = lam_x = None
        if out is None:
            w = np.asarray(guess, dtype=float)
            cost = float('nan')
        else:
            w = np.asarray(out['x']).ravel()
            cost = float(out['f'])
            lam_g = np.asarray(out['lam_g']).ravel()
            lam_x = np.asarray(out['lam_x']).ravel()
        status = 'converged' if message in _CONVERGED else _STATUS.get(message, 'failed')
        x, xm, u, tf = self.unpack(w, final_time)
        times, states, tensions = interleave(x, xm, u, tf, self.layout.node_grid)
        return Solution(
            status=status, message=message, cost=cost, tau_f=tf,
            iterations=int(stats.get('iter_count', 0)), solve_time_s=elapsed,
            constraint_violation=self.violation(w, start_state, final_time, masses),
            times=times,
            states=states, tensions=tensions, decision=w, lam_g=lam_g, lam_x=lam_x,
            layout=self.layout)

    def resample(self, other: 'HermiteSimpson | NlpLayout', w: np.ndarray,
                 lam_g: np.ndarray | None = None, lam_x: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Move a solution of the same problem on another grid onto this one.

        ``other`` is the NLP it came from, or just its layout (``Solution.layout``).
        States and tensions are interpolated in normalised time. Multipliers, if given,
        are interpolated too; those of constraints whose size is proportional to the
        interval length (midpoint defects, path constraints, interior bounds) are scaled
        by the ratio of interval lengths, the defect multipliers (costates) are not.
        """
        source = other.layout if isinstance(other, HermiteSimpson) else other
        return self.move(source.interleave(w, self.problem.final_time), lam_g, lam_x, source)

    def move(self, trajectory: tuple[np.ndarray, ...], lam_g: np.ndarray | None = None,
             lam_x: np.ndarray | None = None, layout: NlpLayout | None = None,
             window: tuple[float, float] = (0.0, 1.0)
             ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Move the part ``window`` (in normalised time) of a solution here.

        Parameters
        ----------
        trajectory : tuple of numpy.ndarray
            Its times, states and tensions at nodes and midpoints (:func:`interleave`), on
            any grid, of the same problem in either form.
        lam_g, lam_x : numpy.ndarray or None
            Its multipliers.
        layout : NlpLayout or None
            The layout of the NLP it came from (``Solution.layout``), needed to move the
            multipliers.
        window : pair of float
            The fraction of its horizon that becomes this NLP's whole horizon: (0, 1) to
            change grids, (elapsed / tau_f, 1) for the remainder of a plan (a replan: by
            the principle of optimality the tail of an optimum is the optimum of the tail,
            so its primal and dual values are the natural warm start).

        Returns
        -------
        tuple
            Decision vector and, when both were given, the multipliers on this NLP.
        """
        times, states, tensions = trajectory
        tf = float(times[-1])
        a, b = window
        s_c = times / tf
        s_f = a + (b - a) * self.layout.grid
        xs = np.array([np.interp(s_f, s_c, row) for row in states])
        us = np.array([np.interp(s_f, s_c, row) for row in tensions])
        w_new = self.pack(xs[:, 0::2], xs[:, 1::2], us[:, 0::2], (b - a) * tf)
        if lam_g is None or lam_x is None or layout is None:
            return w_new, None, None
        if times.size != 2 * layout.n + 1:
            raise ValueError(f'a trajectory of {times.size} points does not fit the layout '
                             f'of {layout.n} intervals')
        nodes_c, nodes_f = layout.node_grid, self.layout.node_grid
        mids_c, mids_f = with_midpoints(nodes_c)[1::2], with_midpoints(nodes_f)[1::2]

        def at(grid_c: np.ndarray, grid_f: np.ndarray, block: np.ndarray) -> np.ndarray:
            return np.array([np.interp(a + (b - a) * grid_f, grid_c, r) for r in block])

        # New interval length over the old one where it lies, at the midpoints and nodes
        # (multipliers of constraints that scale with the interval length scale with it).
        h_c, h_f = np.diff(nodes_c), (b - a) * np.diff(nodes_f)
        ratio_mid = h_f / np.interp(a + (b - a) * mids_f, mids_c, h_c)
        ratio_node = np.interp(nodes_f, mids_f, ratio_mid)
        ratios = {'interval': ratio_mid, 'node': ratio_node}
        grids = {'interval': (mids_c, mids_f), 'node': (nodes_c, nodes_f)}
        keep_start = any(where == 'start' for _, where, _ in self.layout.constraints)
        parts = []
        for where, scaled, block in layout.split_constraints(lam_g):
            if where in ('start', 'end'):
                if where == 'end' or keep_start:
                    parts.append(block.T.ravel())
                continue
            coarse_t, fine_t = grids[where]
            parts.append((at(coarse_t, fine_t, block) * (ratios[where] if scaled else 1.0)
                          ).T.ravel())
        lg = np.concatenate(parts)
        if lg.size != self.lbg.size:
            return w_new, None, None
        t_node, f_node = grids['node']
        t_mid, f_mid = grids['interval']
        lx_nodes, lx_mid, lx_u, lx_rest = layout.split(lam_x)
        # The end nodes' multipliers belong to their boundary conditions, not to a time.
        interior = at(t_node[1:-1], f_node[1:-1], lx_nodes[:, 1:-1]) * ratio_node[1:-1]
        first = lx_nodes[:, :1] if a == 0.0 else np.zeros((STATE_SIZE, 1))
        lx_nodes = np.hstack([first, interior, lx_nodes[:, -1:]])
        lx_mid = at(t_mid, f_mid, lx_mid) * ratio_mid
        lx_u = at(t_node, f_node, lx_u) * ratio_node
        lx = self.layout.pack(lx_nodes, lx_mid, lx_u, lx_rest[0] if lx_rest.size else 0.0)
        return w_new, lg, lx

    def cost(self, w: np.ndarray, final_time: float | None = None,
             masses: Sequence[float] | None = None) -> float:
        """Objective at the decision vector ``w``."""
        return float(self._f(w, self._param(final_time, masses)))

    def violation(self, w: np.ndarray, start_state: np.ndarray | None = None,
                  final_time: float | None = None,
                  masses: Sequence[float] | None = None) -> float:
        """Largest violation of constraints and bounds at ``w``."""
        g = np.asarray(self._g(w, self._param(final_time, masses))).ravel()
        lbx, ubx = self.bounds(start_state)
        viol_g = np.maximum(self.lbg - g, 0.0) + np.maximum(g - self.ubg, 0.0)
        viol_x = np.maximum(lbx - w, 0.0) + np.maximum(w - ubx, 0.0)
        return float(max(viol_g.max(initial=0.0), viol_x.max(initial=0.0)))


def point_outputs(model: FormationModel, problem: ManeuverProblem,
                  masses_input: bool = False) -> tuple[ca.Function, ca.Function]:
    """Return what the collocation NLP needs of the model at a node and at a midpoint.

    SX functions of the point's variables: ``(x, u)`` at a node, ``(x, u_left, u_right)``
    at a midpoint (whose tension is the mean of its interval's ends), to the state
    derivative, the third tether's length and, for an acceleration cost, the integrand
    ``w1 |spin accelerations|^2 + w2 |length accelerations|^2``. Everything nonlinear in
    the NLP passes through them (:mod:`.lifted_derivatives`). With ``masses_input`` the
    mass fractions are their second input and ``model`` is not used.
    """
    x = ca.SX.sym('x', STATE_SIZE)
    u = ca.SX.sym('u', 3)
    if masses_input:
        mu = ca.SX.sym('mu', 3)
        xdot, lacc, lam3 = parametric_motion()(x, u, mu)
        extra, suffix = [mu], '_of_masses'
    else:
        xdot, lam3 = model.dynamics(x, u), model.lengths(x)[0][2]
        lacc = None
        extra, suffix = [], ''
    rows = [xdot, lam3]
    if problem.cost != 'min_time':
        w1, w2 = problem.weights
        lacc = model.length_accelerations(x, u) if lacc is None else lacc
        rows.append(w1 * ca.sumsqr(xdot[4:6]) + w2 * ca.sumsqr(lacc))
    outputs = ca.Function('outputs', [x, u, *extra], [ca.vertcat(*rows)])
    z = ca.SX.sym('z', STATE_SIZE + 3)
    node = ca.Function('node_outputs' + suffix, [z, *extra],
                       [outputs(z[:STATE_SIZE], z[STATE_SIZE:], *extra)])
    zm = ca.SX.sym('zm', STATE_SIZE + 6)
    mid = ca.Function('mid_outputs' + suffix, [zm, *extra], [outputs(
        zm[:STATE_SIZE], 0.5 * (zm[STATE_SIZE:STATE_SIZE + 3] + zm[STATE_SIZE + 3:]),
        *extra)])
    return node, mid


def normalised_nodes(n: int, fractions: Sequence[float] | None = None) -> np.ndarray:
    """Node times over the final time (N + 1,) of N equal intervals or of ``fractions``."""
    if fractions is None:
        return np.linspace(0.0, 1.0, n + 1)
    nodes = np.concatenate([[0.0], np.cumsum(fractions)])
    return nodes / nodes[-1]


def with_midpoints(nodes: np.ndarray) -> np.ndarray:
    """Node times with the interval midpoints between them (2N + 1,)."""
    out = np.empty(2 * nodes.size - 1)
    out[0::2] = nodes
    out[1::2] = 0.5 * (nodes[:-1] + nodes[1:])
    return out


def interleave(x: np.ndarray, xm: np.ndarray, u: np.ndarray, tau_f: float,
               node_grid: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return times, states and tensions at nodes and midpoints in time order.

    ``node_grid``: the node times over the final time (None: equal intervals).
    """
    n = xm.shape[1]
    if node_grid is None:
        node_grid = normalised_nodes(n)
    times = tau_f * with_midpoints(np.asarray(node_grid, dtype=float))
    states = np.empty((STATE_SIZE, 2 * n + 1))
    states[:, 0::2], states[:, 1::2] = x, xm
    tensions = np.empty((3, 2 * n + 1))
    tensions[:, 0::2] = u
    tensions[:, 1::2] = 0.5 * (u[:, :-1] + u[:, 1:])
    return times, states, tensions


class _Progress(ca.Callback):
    """IPOPT iteration callback: reports iteration count, objective and infeasibility."""

    def __init__(self, report: Callable[[int, float, float], None], nlp: dict,
                 owner: HermiteSimpson) -> None:
        """Wrap ``report`` for the NLP ``nlp`` of ``owner`` (called every few iterations)."""
        ca.Callback.__init__(self)
        self._report = report
        self._nx = nlp['x'].numel()
        self._ng = nlp['g'].numel()
        self._iter = 0
        self._owner = owner
        self.construct('progress', {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return 'ret'

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name in ('f',):
            return ca.Sparsity.scalar()
        if name in ('x', 'lam_x'):
            return ca.Sparsity.dense(self._nx)
        if name in ('g', 'lam_g'):
            return ca.Sparsity.dense(self._ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):  # noqa: A003
        self._iter += _PROGRESS_STEP
        g = np.asarray(arg[ca.nlpsol_out().index('g')]).ravel()
        owner = self._owner
        infeasibility = float(np.max(np.maximum(owner.lbg - g, 0.0)
                                     + np.maximum(g - owner.ubg, 0.0), initial=0.0))
        self._report(self._iter, float(arg[ca.nlpsol_out().index('f')]), infeasibility)
        return [0]
