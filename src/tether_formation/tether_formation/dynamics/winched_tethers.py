"""Elastic tethers on tension-controlled winches, propagated over a control period.

Each tether of a :class:`~.lumped_tethers.LumpedTethers` formation is paid out by a winch
(:mod:`.winch`) at its first satellite. The winch's length is shared evenly by the
tether's segments, and its tension is that of the segment at the winch; its line speed is
the rate at which the two satellites part. Over a control period the commanded tensions
are held, and the world, the winches and the integral of each winch tension (for its mean
over the period) are integrated together by CVODES, the stiff integrator the lines need
(:mod:`.spatial_integrator`).
"""

from __future__ import annotations

from typing import NamedTuple

import casadi as ca
import numpy as np

from .integrator import checked_tolerances
from .lumped_tethers import LumpedTethers
from .winch import WINCH_PARAMETERS, winch_rates


class WinchedStep(NamedTuple):
    """The state after one period of :class:`WinchedTethers`."""

    x: np.ndarray
    rest: np.ndarray
    rate: np.ndarray
    integral: np.ndarray
    mean_tension: np.ndarray


class WinchedTethers:
    """CVODES over one span of a lumped-tether formation on winches, commands held.

    Parameters
    ----------
    tethers : LumpedTethers
        The formation (any number of elements per tether; 1 is a massless line).
    rel_tol, abs_tol : float
        CVODES's tolerances.

    Attributes
    ----------
    function : casadi.Function
        ``(x, l0[T], v[T], s[T], Tc[T], p[2K], limits[5], h) -> (x, l0, v, s, mean winch
        tension)``.
    winch_tensions : casadi.Function
        ``(x, l0, v, p) -> T[T]``: each winch's tension now.
    """

    def __init__(self, tethers: LumpedTethers, rel_tol: float = 1e-10,
                 abs_tol: float = 1e-12) -> None:
        rel_tol, abs_tol = checked_tolerances(rel_tol, abs_tol)
        self.tethers = tethers
        world = tethers.world
        n, k, t = 6 * world.n_masses, world.n_lines, len(tethers.tethers)
        e = tethers.elements
        x, rest, rate = ca.SX.sym('x', n), ca.SX.sym('l0', t), ca.SX.sym('v', t)
        command, p = ca.SX.sym('Tc', t), ca.SX.sym('p', 2 * k)
        limits, h = ca.SX.sym('limits', len(WINCH_PARAMETERS)), ca.SX.sym('h')
        order = [t_ for t_ in range(t) for _ in range(e)]  # the tether of each segment
        segments = [s for chain in tethers.segments for s in chain]
        if sorted(segments) != list(range(k)) or len(segments) != len(order):
            raise ValueError('tethers: every line must be one segment of one tether')
        seg_rest, seg_rate = ca.SX.zeros(k), ca.SX.zeros(k)
        for s, owner in zip(segments, order):
            seg_rest[s], seg_rate[s] = rest[owner] / e, rate[owner] / e
        u = ca.vertcat(seg_rest, seg_rate)
        xdot = world.dynamics(x, u, p)
        line_tensions = world.tensions(x, u, p)
        at_winch = ca.vertcat(*[line_tensions[chain[0]] for chain in tethers.segments])
        r = [x[3 * j:3 * j + 3] for j in range(world.n_masses)]
        vel = [x[n // 2 + 3 * j:n // 2 + 3 * j + 3] for j in range(world.n_masses)]
        accel = [xdot[n // 2 + 3 * j:n // 2 + 3 * j + 3] for j in range(world.n_masses)]
        integral = ca.SX.sym('s', t)
        pay, acc, wind = [], [], []
        for i, (a, b) in enumerate(tethers.tethers):
            d = r[b] - r[a]
            dd, ddd = vel[b] - vel[a], accel[b] - accel[a]
            line = ca.norm_2(d)
            line_rate = ca.dot(dd, d) / line
            line_acceleration = (ca.dot(dd, dd) + ca.dot(d, ddd) - line_rate ** 2) / line
            stiffness = p[tethers.segments[i][0]]
            dl0, dv, ds = winch_rates(command[i], at_winch[i], line, line_rate,
                                      line_acceleration, rest[i], rate[i], integral[i],
                                      stiffness, limits)
            pay.append(dl0)
            acc.append(dv)
            wind.append(ds)
        # Time scaled to [0, 1] so that one integrator serves any span h; the last T
        # states integrate the winch tensions (started at zero: their mean is q / h).
        q = ca.SX.sym('q', t)
        z = ca.vertcat(x, rest, rate, integral, q)
        dae = {'x': z, 'p': ca.vertcat(command, p, limits, h),
               'ode': h * ca.vertcat(xdot, *pay, *acc, *wind, at_winch)}
        solver = ca.integrator('winched_span', 'cvodes', dae, 0.0, 1.0,
                               {'reltol': rel_tol, 'abstol': abs_tol,
                                'max_num_steps': 200000})
        out = solver(x0=ca.vertcat(x, rest, rate, integral, ca.SX.zeros(t)),
                     p=ca.vertcat(command, p, limits, h))['xf']
        parts = [out[:n]] + [out[n + i * t:n + (i + 1) * t] for i in range(4)]
        self.function = ca.Function(
            'winched_step', [x, rest, rate, integral, command, p, limits, h],
            parts[:4] + [parts[4] / h],
            ['x', 'l0', 'v', 's', 'Tc', 'p', 'limits', 'h'],
            ['xf', 'l0f', 'vf', 'sf', 'T_mean'])
        self.winch_tensions = ca.Function('winch_tensions', [x, rest, rate, p], [at_winch],
                                          ['x', 'l0', 'v', 'p'], ['T'])

    def step(self, x: np.ndarray, rest: np.ndarray, rate: np.ndarray, integral: np.ndarray,
             command: np.ndarray, p: np.ndarray, limits: np.ndarray, h: float) -> WinchedStep:
        """Return the world and the winches after ``h`` with the tensions ``command`` held.

        Parameters
        ----------
        x : numpy.ndarray
            The spatial state of every mass (6 N).
        rest, rate, integral : numpy.ndarray
            Each winch's paid-out length, reel rate and tension-error integral (T each).
        command : numpy.ndarray
            The commanded tensions (T).
        p : numpy.ndarray
            The lines' stiffness and damping (:meth:`.spatial.SpatialFormation.parameters`).
        limits : numpy.ndarray
            The winches' :meth:`.winch.WinchLimits.vector`.
        h : float
            The span (tau, > 0).
        """
        if not h > 0.0:
            raise ValueError(f'span: need h > 0, got {h}')
        out = self.function(x, rest, rate, integral, command, p, limits, h)
        return WinchedStep(*(np.asarray(v).ravel() for v in out))
