"""Propagation of the spatial world over a control period, with a stiff integrator.

An elastic line of realistic stiffness rings with a period of tens of seconds or less,
against a control period of a second and an orbit of an hour and a half: the world is
stiff, and an explicit integrator would step at the line's period throughout. CVODES
(backward differentiation formulas, through CasADi) steps at the motion's own pace and
stays stable. The unstretched lengths are part of the integrated state, paid out at the
rates the winch holds over the period.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .integrator import checked_tolerances
from .spatial import SpatialFormation


class SpatialIntegrator:
    """CVODES over one span of the spatial world, the pay-out rates held.

    Parameters
    ----------
    world : SpatialFormation
        The symbolic world.
    rel_tol, abs_tol : float
        CVODES's tolerances.

    Attributes
    ----------
    function : casadi.Function
        ``(x[6N], l0[K], dl0[K], p[2K], h) -> (x after h, l0 after h)``.
    """

    def __init__(self, world: SpatialFormation, rel_tol: float = 1e-10,
                 abs_tol: float = 1e-12) -> None:
        rel_tol, abs_tol = checked_tolerances(rel_tol, abs_tol)
        self.world = world
        n, k = 6 * world.n_masses, world.n_lines
        x = ca.SX.sym('x', n)
        rest = ca.SX.sym('l0', k)
        pay_out = ca.SX.sym('dl0', k)
        p = ca.SX.sym('p', 2 * k)
        h = ca.SX.sym('h')
        xdot = world.dynamics(x, ca.vertcat(rest, pay_out), p)
        # Time scaled to [0, 1] so that one integrator serves any span h.
        dae = {'x': ca.vertcat(x, rest), 'p': ca.vertcat(pay_out, p, h),
               'ode': h * ca.vertcat(xdot, pay_out)}
        options = {'reltol': rel_tol, 'abstol': abs_tol,
                   'max_num_steps': 200000}
        solver = ca.integrator('spatial_span', 'cvodes', dae, 0.0, 1.0, options)
        out = solver(x0=ca.vertcat(x, rest), p=ca.vertcat(pay_out, p, h))['xf']
        self.function = ca.Function('spatial_step', [x, rest, pay_out, p, h],
                                    [out[:n], out[n:]], ['x', 'l0', 'dl0', 'p', 'h'],
                                    ['xf', 'l0f'])

    def step(self, x: np.ndarray, rest: np.ndarray, pay_out: np.ndarray, p: np.ndarray,
             h: float) -> tuple[np.ndarray, np.ndarray]:
        """Return the state and the unstretched lengths after ``h``.

        Parameters
        ----------
        x : numpy.ndarray
            The spatial state (6 N).
        rest, pay_out : numpy.ndarray
            The unstretched lengths at the start and their rates over the span (K each).
        p : numpy.ndarray
            The lines' stiffness and damping (:meth:`SpatialFormation.parameters`).
        h : float
            The span (tau, > 0).
        """
        if not h > 0.0:
            raise ValueError(f'span: need h > 0, got {h}')
        xf, rf = self.function(x, rest, pay_out, p, h)
        return np.asarray(xf).ravel(), np.asarray(rf).ravel()

    def trajectory(self, x: np.ndarray, rest: np.ndarray, pay_out: np.ndarray,
                   p: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the states and unstretched lengths at ``times`` (increasing, from 0).

        The rates are held throughout; the rows of the results are the times.
        """
        times = np.asarray(times, dtype=float)
        if times.ndim != 1 or times.size < 1 or times[0] != 0.0 \
                or np.any(np.diff(times) <= 0.0):
            raise ValueError('times: need increasing values from 0')
        states, rests = [np.asarray(x, float)], [np.asarray(rest, float)]
        for h in np.diff(times):
            xf, rf = self.step(states[-1], rests[-1], pay_out, p, float(h))
            states.append(xf)
            rests.append(rf)
        return np.array(states), np.array(rests)
