"""Elastic tethers on tension-controlled winches, propagated over a control period.

Each tether of a :class:`~.lumped_tethers.LumpedTethers` formation is paid out by a winch
(:mod:`.winch`) at its first satellite. The winch's length is shared evenly by the
tether's segments; its tension and its line speed are those of the segment at the winch
(for a massless line, the rate at which the two satellites part). Over a control period
the commanded tensions are held, and the world, the winches and the integral of each
winch tension (for its mean over the period) are integrated together.
"""

from __future__ import annotations

from typing import NamedTuple

import casadi as ca
import numpy as np

from .integrator import AdaptiveDopri54, dopri54_step
from .lumped_tethers import LumpedTethers
from .winch import WINCH_PARAMETERS, winch_rates


class WinchedStep(NamedTuple):
    """The state after one period of :class:`WinchedTethers`."""

    x: np.ndarray
    rest: np.ndarray
    rate: np.ndarray
    integral: np.ndarray
    mean_tension: np.ndarray


class WinchedTethers(AdaptiveDopri54):
    """A lumped-tether formation on winches over one span, commands held.

    The world, the winches and the integrals of the winch tensions are propagated
    together by the adaptive Dormand-Prince 5(4) step of :mod:`.integrator`, compiled.
    Stiff as the lines are against the model, their axial periods (some 14 s for 10 km
    of a 1e5 N line) are longer than the control period and lightly damped: an explicit
    step follows them in about 20 steps a period, four times faster than CVODES.

    Parameters
    ----------
    tethers : LumpedTethers
        The formation (any number of elements per tether; 1 is a massless line).
    rel_tol, abs_tol : float
        Local error tolerances.

    Attributes
    ----------
    rhs : casadi.Function
        ``(z, w) -> z'`` with ``z = (x, l0[T], v[T], s[T], q[T])`` (the spatial state,
        each winch's paid-out length, reel rate and tension-error integral, and the
        integral of its tension) and ``w = (Tc[T], p[2K], limits[5])``.
    winch_tensions : casadi.Function
        ``(x, l0, v, p) -> T[T]``: each winch's tension now.
    """

    def __init__(self, tethers: LumpedTethers, rel_tol: float = 1e-10,
                 abs_tol: float = 1e-12) -> None:
        super().__init__(rel_tol, abs_tol)
        self.tethers = tethers
        world = tethers.world
        n, k, t = 6 * world.n_masses, world.n_lines, len(tethers.tethers)
        self.sizes = (n, t)
        e = tethers.elements
        x, rest, rate = ca.SX.sym('x', n), ca.SX.sym('l0', t), ca.SX.sym('v', t)
        command, p = ca.SX.sym('Tc', t), ca.SX.sym('p', 2 * k)
        limits = ca.SX.sym('limits', len(WINCH_PARAMETERS))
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
            # The winch follows the line it pays out: the segment from its satellite to
            # the first bead (the whole line when massless). The distance between the
            # satellites would mislead it: a bowing line draws them together at constant
            # tension, and reeling in after them tightens the bow further.
            near = (tethers.beads(i) or [b])[0]
            d = r[near] - r[a]
            dd, ddd = vel[near] - vel[a], accel[near] - accel[a]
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
        # The last T states integrate the winch tensions (started at zero: their mean
        # over the span is q / h).
        q = ca.SX.sym('q', t)
        self.rhs = ca.Function('winched_rhs', [ca.vertcat(x, rest, rate, integral, q),
                                               ca.vertcat(command, p, limits)],
                               [ca.vertcat(xdot, *pay, *acc, *wind, at_winch)])
        self._step = dopri54_step(self.rhs, None, self.rel_tol, self.abs_tol,
                                  name='winched_dopri54_step')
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
        n, t = self.sizes
        w = np.concatenate([command, p, limits]).astype(float)
        z = np.concatenate([x, rest, rate, integral, np.zeros(t)]).astype(float)
        z, _ = self._propagate(lambda zs, _t, span: self._step(zs, w, span), z, h, 'period')
        return WinchedStep(z[:n], z[n:n + t], z[n + t:n + 2 * t], z[n + 2 * t:n + 3 * t],
                           z[n + 3 * t:] / h)
