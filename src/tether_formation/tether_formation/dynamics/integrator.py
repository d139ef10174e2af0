"""Accurate propagation of the model over a control period or a collocation interval.

One Dormand-Prince 5(4) tableau and one adaptive step loop serve every integrator here:
tensions held over the step (:class:`HeldTensionIntegrator` and its variants) or linear
in time across it (:class:`RampedTensionIntegrator`).
"""

from __future__ import annotations

from typing import Callable, Sequence

import casadi as ca
import numpy as np

from .compiled import CompiledFunction
from .model import (
    FormationModel, model_world, ORBIT_STATE_SIZE, OrbitModel, parametric_dynamics,
    STATE_SIZE, WORLD_SIZE,
)

# Dormand-Prince 5(4) tableau (the pair used by ode45 / RK45): stage coefficients, the
# weights of the fifth- and fourth-order solutions, and the stage times as fractions of
# the step (only a tension that varies over the step needs these).
_A = (
    (),
    (1 / 5,),
    (3 / 40, 9 / 40),
    (44 / 45, -56 / 15, 32 / 9),
    (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
    (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
    (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84),
)
_B5 = (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0.0)
_B4 = (5179 / 57600, 0.0, 7571 / 16695, 393 / 640, -92097 / 339200, 187 / 2100, 1 / 40)
_C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0)


def dopri54_step(dynamics: ca.Function, observe: ca.Function | None, rel_tol: float,
                 abs_tol: float, name: str = 'dopri54_step',
                 ramped: bool = False) -> CompiledFunction:
    """Compile one Dormand-Prince 5(4) step of ``x' = f(x, u)`` (any size).

    Parameters
    ----------
    dynamics : casadi.Function
        ``(x[n], u[m]) -> xdot[n]``, autonomous.
    observe : casadi.Function or None
        ``x[n] -> (outputs...)``, evaluated at the end of the step (two outputs for the
        loop of :class:`HeldTensionIntegrator`: the lengths and their rates); None: none.
    rel_tol, abs_tol : float
        Of the scaled error estimate.
    name : str
        Of the compiled function (and of its cached library).
    ramped : bool
        False: ``u`` is held over the step. True: ``u`` goes linearly from ``u0`` at the
        start to ``u1`` at the end, and each stage sees it at its own time.

    Returns
    -------
    CompiledFunction
        ``(x, u, h) -> (x after h, scaled error estimate, outputs...)``; ramped,
        ``(x, u0, u1, h) -> ...``.
    """
    n, m = dynamics.size1_in(0), dynamics.size1_in(1)
    x = ca.SX.sym('x', n)
    # Held: one input, u. Ramped: the tensions at the start and at the end of the step.
    tensions = [ca.SX.sym('ua', m), ca.SX.sym('ub', m)] if ramped else [ca.SX.sym('u', m)]
    h = ca.SX.sym('h')
    k = []
    for i in range(7):
        xi = x + h * sum((a * k[j] for j, a in enumerate(_A[i]) if a != 0.0), ca.SX.zeros(n))
        u_i = tensions[0] + _C[i] * (tensions[1] - tensions[0]) if ramped else tensions[0]
        k.append(dynamics(xi, u_i))
    x5 = x + h * sum((b * ki for b, ki in zip(_B5, k) if b != 0.0), ca.SX.zeros(n))
    x4 = x + h * sum((b * ki for b, ki in zip(_B4, k) if b != 0.0), ca.SX.zeros(n))
    scale = abs_tol + rel_tol * ca.fmax(ca.fabs(x), ca.fabs(x5))
    err = ca.mmax(ca.fabs(x5 - x4) / scale)
    outputs = [] if observe is None else observe(x5)
    return CompiledFunction(ca.Function(name, [x, *tensions, h], [x5, err, *outputs]))


def checked_tolerances(rel_tol: float, abs_tol: float) -> tuple[float, float]:
    """Return the local error tolerances as floats, refusing any outside (0, 1)."""
    if not (0.0 < rel_tol < 1.0) or not (0.0 < abs_tol < 1.0):
        raise ValueError(
            f'integrator tolerances must lie in (0, 1), got rel {rel_tol}, abs {abs_tol}')
    return float(rel_tol), float(abs_tol)


class AdaptiveDopri54:
    """The adaptive step loop of the Dormand-Prince 5(4) integrators.

    A step is accepted when the scaled error ``max |e_i| / (abs_tol + rel_tol |x_i|)`` is
    at most one; otherwise the span is split and the step size adapted as usual. The
    step itself (a function compiled by :func:`dopri54_step`) is the subclass's.

    Parameters
    ----------
    rel_tol, abs_tol : float
        Local error tolerances.

    Attributes
    ----------
    steps_taken, steps_rejected : int
        Steps accepted and rejected since construction.
    """

    def __init__(self, rel_tol: float, abs_tol: float) -> None:
        self.rel_tol, self.abs_tol = checked_tolerances(rel_tol, abs_tol)
        self.steps_taken = 0
        self.steps_rejected = 0

    def _propagate(self, step: Callable[[np.ndarray, float, float], Sequence[np.ndarray]],
                   x: np.ndarray, span: float,
                   what: str) -> tuple[np.ndarray, list[np.ndarray] | None]:
        """Propagate ``x`` over ``span`` in accepted steps.

        Parameters
        ----------
        step : callable
            ``(x, t, h) -> (x after h, scaled error estimate, outputs...)``: the step of
            size ``h`` from ``t`` into the span.
        x : numpy.ndarray
            The state at the start.
        span : float
            Its length; nothing is done unless it is positive.
        what : str
            The span, for the message of too many steps.

        Returns
        -------
        tuple
            The state at the end, and the outputs of the last accepted step (None when
            no step was taken).

        Raises
        ------
        RuntimeError
            If the step size collapses or the steps are too many.
        """
        t, h = 0.0, span
        xc = np.asarray(x, dtype=float)
        observed = None
        for _ in range(100000):
            if t >= span:
                break
            h = min(h, span - t)
            x5, err, *outputs = step(xc, t, h)
            e = float(err[0])
            if not np.isfinite(e):
                e = np.inf
            if e <= 1.0:
                xc = x5
                observed = outputs
                t += h
                self.steps_taken += 1
            else:
                self.steps_rejected += 1
            # Standard step-size update with safety factor and growth limits.
            factor = 5.0 if e == 0.0 else min(5.0, max(0.2, 0.9 * e ** -0.2))
            h *= factor
            if h < 1e-14 * max(span, 1.0):
                raise RuntimeError(f'step size collapsed to {h:.3e} (error {e:.3e})')
        else:
            raise RuntimeError(f'too many integration steps in one {what}')
        return xc, observed


class HeldTensionIntegrator(AdaptiveDopri54):
    """Adaptive Dormand-Prince 5(4) propagation with tensions held (zero-order hold).

    One compiled function (generated C, see :mod:`.compiled`, built by
    :func:`dopri54_step`) evaluates a whole Runge-Kutta step, its embedded error estimate
    and the tether lengths of the result, so that a control period usually costs a single
    call; the loop of :class:`AdaptiveDopri54` splits the period when the step is
    rejected. The loop works on a state of any size (``_rk`` decides: subclasses augment
    the state) whose first eight components are the formation's.

    Parameters
    ----------
    model : FormationModel
        Source of the dynamics.
    rel_tol, abs_tol : float
        Local error tolerances.
    """

    def __init__(self, model: FormationModel, rel_tol: float = 1e-10,
                 abs_tol: float = 1e-12) -> None:
        self._setup(model, rel_tol, abs_tol)
        self._rk = dopri54_step(model.dynamics, model.lengths, self.rel_tol, self.abs_tol)

    def _setup(self, model: FormationModel, rel_tol: float, abs_tol: float) -> None:
        # What every variant shares; each then compiles its own step as ``_rk``.
        super().__init__(rel_tol, abs_tol)
        self.model = model

    def step_observed(self, x: np.ndarray, u: np.ndarray,
                      dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Propagate ``x`` over ``dt`` with tensions ``u``; also return lengths and rates.

        Returns
        -------
        tuple of numpy.ndarray
            The state after ``dt``, the three tether lengths and their rates there.

        Raises
        ------
        RuntimeError
            If the state becomes non-finite or the step size collapses.
        """
        xc, observed = self._propagate(lambda xs, _, h: self._rk(xs, u, h), x, dt,
                                       'control period')
        if observed is None:
            lam_np, dlam_np = self.model.length_state(xc[:STATE_SIZE])
            return xc, lam_np, dlam_np
        if not np.all(np.isfinite(xc)):
            raise RuntimeError('integration produced a non-finite state')
        lam, dlam = observed
        return xc, lam, dlam

    def step(self, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """Propagate ``x`` over ``dt`` (nondimensional) with tensions ``u`` held."""
        return self.step_observed(x, u, dt)[0]


class WorldIntegrator(HeldTensionIntegrator):
    """:class:`HeldTensionIntegrator` in a world given by numbers, not by its model.

    The world is nine values: mass fractions, and per tether the gain ``g`` and bias
    ``b`` that make a held tension ``u`` act as ``max(g u + b, 0)``. They are an input of
    the compiled step, so one compiled function serves every world (a flight's estimate,
    a replan's masses) without new code to build.

    Parameters
    ----------
    model : FormationModel
        Source of the lengths (those do not depend on the masses).
    world : numpy.ndarray, optional
        The world flown in (default: ``model``'s own); :attr:`world` may be replaced
        between steps.
    rel_tol, abs_tol : float
        Local error tolerances.
    name : str
        Of the compiled step.
    """

    def __init__(self, model: FormationModel, world: np.ndarray | None = None,
                 rel_tol: float = 1e-10, abs_tol: float = 1e-12,
                 name: str = 'world_dopri54_step') -> None:
        self._setup(model, rel_tol, abs_tol)
        x, v = ca.SX.sym('x', STATE_SIZE), ca.SX.sym('v', 3 + WORLD_SIZE)
        w = v[3:]
        applied = ca.fmax(w[3:6] * v[:3] + w[6:9], 0.0)
        dynamics = ca.Function('world_dynamics', [x, v],
                               [parametric_dynamics()(x, applied, w[0:3])])
        self._rk = dopri54_step(dynamics, model.lengths, self.rel_tol, self.abs_tol, name)
        self.world = model_world(model.mu) if world is None else np.asarray(world, float)
        self._input = np.zeros(3 + WORLD_SIZE)

    def step_observed(self, x: np.ndarray, u: np.ndarray,
                      dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Propagate ``x`` over ``dt`` with tensions ``u`` held, in :attr:`world`."""
        self._input[:3] = u
        self._input[3:] = self.world
        return super().step_observed(x, self._input, dt)


class OrbitIntegrator(HeldTensionIntegrator):
    """Propagation on an eccentric orbit, with the eight-state API of the circular one.

    The step of :attr:`OrbitModel.dynamics` (the formation's state and the true anomaly)
    in the loop of :class:`HeldTensionIntegrator`. The true anomaly is kept here and
    advanced by every step, so callers pass and receive the eight formation components;
    steps must therefore follow each other in time (a world, not a planner's what-if).

    Parameters
    ----------
    orbit : OrbitModel
        Source of the dynamics.
    rel_tol, abs_tol : float
        Local error tolerances.
    true_anomaly : float
        Of the centre of mass at the first state, rad.

    Attributes
    ----------
    true_anomaly : float
        Of the centre of mass at the latest state, rad (not wrapped).
    """

    def __init__(self, orbit: OrbitModel, rel_tol: float = 1e-10, abs_tol: float = 1e-12,
                 true_anomaly: float = 0.0) -> None:
        self._setup(orbit.formation, rel_tol, abs_tol)
        self.orbit = orbit
        z = ca.SX.sym('z', ORBIT_STATE_SIZE)
        lengths = ca.Function('orbit_lengths', [z], self.model.lengths(z[:STATE_SIZE]))
        self._rk = dopri54_step(orbit.dynamics, lengths, self.rel_tol, self.abs_tol,
                                'dopri54_orbit_step')
        self.true_anomaly = float(true_anomaly)
        self._z = np.zeros(ORBIT_STATE_SIZE)

    def step_observed(self, x: np.ndarray, u: np.ndarray,
                      dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Propagate ``x`` (8) over ``dt`` from the current true anomaly, tensions held.

        Returns
        -------
        tuple of numpy.ndarray
            The state after ``dt`` (8), the three tether lengths and their rates there.

        Raises
        ------
        RuntimeError
            If the state becomes non-finite or the step size collapses (the true anomaly
            is then left as it was).
        """
        self._z[:STATE_SIZE] = x
        self._z[STATE_SIZE] = self.true_anomaly
        z_end, lam, dlam = super().step_observed(self._z, u, dt)
        self.true_anomaly = float(z_end[STATE_SIZE])
        return z_end[:STATE_SIZE].copy(), lam, dlam


def world_integrator(model: FormationModel, eccentricity: float = 0.0,
                     true_anomaly: float = 0.0, rel_tol: float = 1e-10,
                     abs_tol: float = 1e-12) -> HeldTensionIntegrator:
    """Return the integrator of a simulated world on an orbit of ``eccentricity``.

    A circular orbit (``eccentricity == 0``) gets the :class:`HeldTensionIntegrator` of
    ``model`` itself, whatever ``true_anomaly``: the circular world is exactly the model's.
    Otherwise an :class:`OrbitIntegrator` starting at ``true_anomaly`` (rad).
    """
    if eccentricity == 0.0:
        return HeldTensionIntegrator(model, rel_tol, abs_tol)
    return OrbitIntegrator(OrbitModel(model, eccentricity), rel_tol, abs_tol, true_anomaly)


class RampedTensionIntegrator(AdaptiveDopri54):
    """Adaptive Dormand-Prince 5(4) propagation with tensions linear in time.

    This is how a collocated plan represents its tensions between two nodes;
    integrating them accurately from a node and comparing with the next node measures
    the collocation error of that interval. Each Runge-Kutta stage sees the tension at
    its own time. Step acceptance and size control are those of
    :class:`AdaptiveDopri54`.

    Parameters
    ----------
    model : FormationModel
        Source of the dynamics.
    rel_tol, abs_tol : float
        Local error tolerances.
    """

    def __init__(self, model: FormationModel, rel_tol: float = 1e-11,
                 abs_tol: float = 1e-13) -> None:
        super().__init__(rel_tol, abs_tol)
        self._rk = dopri54_step(model.dynamics, None, self.rel_tol, self.abs_tol,
                                'dopri54_ramp_step', ramped=True)

    def step(self, x: np.ndarray, u0: np.ndarray, u1: np.ndarray, dt: float) -> np.ndarray:
        """Propagate ``x`` over ``dt`` with tensions going linearly from ``u0`` to ``u1``.

        A negative ``dt`` integrates backwards in time (``u0`` is then the tension at the
        start, the later time).

        Raises
        ------
        RuntimeError
            If the state becomes non-finite or the step size collapses.
        """
        u0, u1 = np.asarray(u0, dtype=float), np.asarray(u1, dtype=float)
        sign, span = (1.0 if dt >= 0.0 else -1.0), abs(float(dt))

        def ramp_step(xs: np.ndarray, t: float, h: float) -> list[np.ndarray]:
            ua = u0 + (t / span) * (u1 - u0)
            ub = u0 + (min(t + h, span) / span) * (u1 - u0)
            return self._rk(xs, ua, ub, sign * h)
        xc, _ = self._propagate(ramp_step, x, span, 'interval')
        if not np.all(np.isfinite(xc)):
            raise RuntimeError('integration produced a non-finite state')
        return np.array(xc, dtype=float).ravel()
