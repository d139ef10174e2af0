"""Accurate propagation of the model with tensions held over a control period."""

from __future__ import annotations

import casadi as ca
import numpy as np

from .compiled import CompiledFunction
from .model import FormationModel, INPUT_SIZE, ORBIT_STATE_SIZE, OrbitModel, STATE_SIZE

# Dormand-Prince 5(4) tableau (the pair used by ode45 / RK45). The nodes c_i are not
# needed: with the tensions held the dynamics do not depend on time.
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


def dopri54_step(dynamics: ca.Function, observe: ca.Function, rel_tol: float, abs_tol: float,
                 name: str = 'dopri54_step') -> CompiledFunction:
    """Compile one Dormand-Prince 5(4) step of ``x' = f(x, u)`` (any size), ``u`` held.

    Parameters
    ----------
    dynamics : casadi.Function
        ``(x[n], u[m]) -> xdot[n]``, autonomous.
    observe : casadi.Function
        ``x[n] -> (outputs...)``, evaluated at the end of the step (two outputs for the
        loop of :class:`HeldTensionIntegrator`: the lengths and their rates).
    rel_tol, abs_tol : float
        Of the scaled error estimate.
    name : str
        Of the compiled function (and of its cached library).

    Returns
    -------
    CompiledFunction
        ``(x, u, h) -> (x after h, scaled error estimate, outputs...)``.
    """
    n = dynamics.size1_in(0)
    x = ca.SX.sym('x', n)
    u = ca.SX.sym('u', dynamics.size1_in(1))
    h = ca.SX.sym('h')
    k = []
    for i in range(7):
        xi = x + h * sum((a * k[j] for j, a in enumerate(_A[i]) if a != 0.0), ca.SX.zeros(n))
        k.append(dynamics(xi, u))
    x5 = x + h * sum((b * ki for b, ki in zip(_B5, k) if b != 0.0), ca.SX.zeros(n))
    x4 = x + h * sum((b * ki for b, ki in zip(_B4, k) if b != 0.0), ca.SX.zeros(n))
    scale = abs_tol + rel_tol * ca.fmax(ca.fabs(x), ca.fabs(x5))
    err = ca.mmax(ca.fabs(x5 - x4) / scale)
    return CompiledFunction(ca.Function(name, [x, u, h], [x5, err, *observe(x5)]))


def checked_tolerances(rel_tol: float, abs_tol: float) -> tuple[float, float]:
    """Return the local error tolerances as floats, refusing any outside (0, 1)."""
    if not (0.0 < rel_tol < 1.0) or not (0.0 < abs_tol < 1.0):
        raise ValueError(
            f'integrator tolerances must lie in (0, 1), got rel {rel_tol}, abs {abs_tol}')
    return float(rel_tol), float(abs_tol)


class HeldTensionIntegrator:
    """Adaptive Dormand-Prince 5(4) propagation with tensions held (zero-order hold).

    One compiled function (generated C, see :mod:`.compiled`, built by
    :func:`dopri54_step`) evaluates a whole Runge-Kutta step, its embedded error estimate
    and the tether lengths of the result, so that a control period usually costs a single
    call. The step is accepted when the scaled error ``max |e_i| / (abs_tol + rel_tol
    |x_i|)`` is at most one; otherwise the period is split and the step size adapted as
    usual. The loop works on a state of any size (``_rk`` decides: subclasses augment the
    state) whose first eight components are the formation's.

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
        self.rel_tol, self.abs_tol = checked_tolerances(rel_tol, abs_tol)
        self.model = model
        self.steps_taken = 0
        self.steps_rejected = 0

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
        t, h = 0.0, dt
        xc = np.asarray(x, dtype=float)
        lam = dlam = None
        for _ in range(100000):
            if t >= dt:
                break
            h = min(h, dt - t)
            x5, err, lam_h, dlam_h = self._rk(xc, u, h)
            e = float(err[0])
            if not np.isfinite(e):
                e = np.inf
            if e <= 1.0:
                xc = x5
                lam, dlam = lam_h, dlam_h
                t += h
                self.steps_taken += 1
            else:
                self.steps_rejected += 1
            # Standard step-size update with safety factor and growth limits.
            factor = 5.0 if e == 0.0 else min(5.0, max(0.2, 0.9 * e ** -0.2))
            h *= factor
            if h < 1e-14 * max(dt, 1.0):
                raise RuntimeError(f'step size collapsed to {h:.3e} (error {e:.3e})')
        else:
            raise RuntimeError('too many integration steps in one control period')
        if lam is None:
            lam_np, dlam_np = self.model.length_state(xc[:STATE_SIZE])
            return xc, lam_np, dlam_np
        if not np.all(np.isfinite(xc)):
            raise RuntimeError('integration produced a non-finite state')
        return xc, lam, dlam

    def step(self, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """Propagate ``x`` over ``dt`` (nondimensional) with tensions ``u`` held."""
        return self.step_observed(x, u, dt)[0]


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


# Stage times of the Dormand-Prince tableau, as fractions of the step.
_C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0)


class RampedTensionIntegrator:
    """Adaptive Dormand-Prince 5(4) propagation with tensions linear in time.

    This is how a collocated plan represents its tensions between two nodes
    (:mod:`.collocated`); integrating them accurately from a node and comparing with the
    next node measures the collocation error of that interval. Each Runge-Kutta stage sees
    the tension at its own time. Step acceptance and size control are those of
    :class:`HeldTensionIntegrator`.

    Parameters
    ----------
    model : FormationModel
        Source of the dynamics.
    rel_tol, abs_tol : float
        Local error tolerances.
    """

    def __init__(self, model: FormationModel, rel_tol: float = 1e-11,
                 abs_tol: float = 1e-13) -> None:
        self.rel_tol, self.abs_tol = checked_tolerances(rel_tol, abs_tol)
        x = ca.SX.sym('x', STATE_SIZE)
        ua = ca.SX.sym('ua', INPUT_SIZE)
        ub = ca.SX.sym('ub', INPUT_SIZE)
        h = ca.SX.sym('h')
        k = []
        for i in range(7):
            xi = x + h * sum((a * k[j] for j, a in enumerate(_A[i]) if a != 0.0),
                             ca.SX.zeros(STATE_SIZE))
            k.append(model.dynamics(xi, ua + _C[i] * (ub - ua)))
        x5 = x + h * sum((b * ki for b, ki in zip(_B5, k) if b != 0.0), ca.SX.zeros(STATE_SIZE))
        x4 = x + h * sum((b * ki for b, ki in zip(_B4, k) if b != 0.0), ca.SX.zeros(STATE_SIZE))
        scale = self.abs_tol + self.rel_tol * ca.fmax(ca.fabs(x), ca.fabs(x5))
        err = ca.mmax(ca.fabs(x5 - x4) / scale)
        self._rk = CompiledFunction(
            ca.Function('dopri54_ramp_step', [x, ua, ub, h], [x5, err]))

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
        t, h = 0.0, span
        xc = np.asarray(x, dtype=float)
        for _ in range(100000):
            if t >= span:
                break
            h = min(h, span - t)
            ua = u0 + (t / span) * (u1 - u0)
            ub = u0 + (min(t + h, span) / span) * (u1 - u0)
            x5, err = self._rk(xc, ua, ub, sign * h)
            e = float(err[0])
            if not np.isfinite(e):
                e = np.inf
            if e <= 1.0:
                xc = x5
                t += h
            factor = 5.0 if e == 0.0 else min(5.0, max(0.2, 0.9 * e ** -0.2))
            h *= factor
            if h < 1e-14 * max(span, 1.0):
                raise RuntimeError(f'step size collapsed to {h:.3e} (error {e:.3e})')
        else:
            raise RuntimeError('too many integration steps in one interval')
        if not np.all(np.isfinite(xc)):
            raise RuntimeError('integration produced a non-finite state')
        return np.array(xc, dtype=float).ravel()
