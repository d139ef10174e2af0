"""A first-order lag between the tension a winch is asked for and the tension it applies.

A real winch does not reach a new tension at once. With a time constant ``tau_j`` per
tether the applied tension ``a_j`` follows the command ``c_j`` (held over the control
period) as

    a_j' = (c_j - a_j) / tau_j,

so that after a step of the command ``a(t) = c + (a(0) - c) exp(-t / tau)``. The lag is
integrated exactly, not sampled: the formation state is augmented with the three applied
tensions (and with their integrals, which give the mean tension over the period), and the
augmented system is built from :attr:`FormationModel.dynamics` (the dynamics are not
written a second time) and propagated by the same adaptive Dormand-Prince 5(4) step as
:class:`~.integrator.HeldTensionIntegrator`, whose step loop it reuses.

Tethers never push. A first-order lag of a command that is never negative stays in the
convex hull of its start and the commands, so it is never negative either when it
starts at a tension >= 0; the formation nevertheless sees ``max(a, 0)``, so that an
integration error of the order of the tolerance cannot make a slack tether push.

A tether with ``tau_j = 0`` has no lag: its command acts at once. With no lag at all use
:class:`~.integrator.HeldTensionIntegrator` itself (:func:`held_tension_stepper` does).
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from ..dynamics.integrator import dopri54_step, HeldTensionIntegrator, world_integrator
from ..dynamics.model import FormationModel, INPUT_SIZE, STATE_SIZE

# Augmented state: the formation, the applied tensions, their integrals over the period.
_APPLIED = slice(STATE_SIZE, STATE_SIZE + INPUT_SIZE)
_INTEGRAL = slice(STATE_SIZE + INPUT_SIZE, STATE_SIZE + 2 * INPUT_SIZE)
AUGMENTED_SIZE = STATE_SIZE + 2 * INPUT_SIZE


def lag_constants(tau: float | Sequence[float]) -> np.ndarray:
    """Return the three lag time constants of one value for all tethers or one each.

    Raises
    ------
    ValueError
        For anything but one or three finite values >= 0.
    """
    values = np.atleast_1d(np.asarray(tau, dtype=float))
    if values.shape == (1,):
        values = np.repeat(values, INPUT_SIZE)
    if values.shape != (INPUT_SIZE,) or not np.all(np.isfinite(values)) or np.any(values < 0):
        raise ValueError(f'tension lag: expected one or {INPUT_SIZE} finite time constants '
                         f'>= 0, got {np.asarray(tau).tolist()}')
    return values


def lagged_dynamics(model: FormationModel, tau: Sequence[float]) -> ca.Function:
    """Return ``(z[14], c[3]) -> dz/dtau`` of the formation with lagged tensions.

    ``z`` is the model state, the applied tensions and their integrals; ``c`` the
    commanded tensions, held. ``tau`` (nondimensional, one per tether) 0: no lag.
    """
    tau = lag_constants(tau)
    z = ca.SX.sym('z', AUGMENTED_SIZE)
    c = ca.SX.sym('c', INPUT_SIZE)
    applied, rates = [], []
    for j in range(INPUT_SIZE):
        if tau[j] > 0.0:
            a_j = z[STATE_SIZE + j]
            applied.append(ca.fmax(a_j, 0.0))
            rates.append((c[j] - a_j) / float(tau[j]))
        else:
            applied.append(c[j])
            rates.append(ca.SX(0.0))
    u = ca.vertcat(*applied)
    xdot = model.dynamics(z[:STATE_SIZE], u)
    return ca.Function('lagged_dynamics', [z, c],
                       [ca.vertcat(xdot, ca.vertcat(*rates), u)], ['z', 'c'], ['zdot'])


class LaggedTensionIntegrator(HeldTensionIntegrator):
    """Dormand-Prince 5(4) propagation of the formation with lagged tensions.

    The applied tensions are state of the integrator (:attr:`tension`): each call of
    :meth:`step_observed` starts from the tensions the previous one ended with. Before the
    first step (or after :meth:`reset`) there are none, and the first command is taken as
    already applied: the lag starts at rest rather than from slack tethers.

    Parameters
    ----------
    model : FormationModel
        Source of the dynamics.
    tau : float or sequence of float
        Lag time constant(s), nondimensional (``w`` times seconds); one for all tethers or
        one each, 0 for none.
    rel_tol, abs_tol : float
        Local error tolerances (also on the applied tensions and their integrals).

    Attributes
    ----------
    tension : numpy.ndarray or None
        The applied tensions at the end of the last step (m w^2 L).
    mean_tension : numpy.ndarray
        Their mean over the last step: what acted on the formation over the period.
    """

    def __init__(self, model: FormationModel, tau: float | Sequence[float],
                 rel_tol: float = 1e-10, abs_tol: float = 1e-12) -> None:
        self._setup(model, rel_tol, abs_tol)
        self.tau = lag_constants(tau)
        z = ca.SX.sym('z', AUGMENTED_SIZE)
        lengths = ca.Function('lagged_lengths', [z], model.lengths(z[:STATE_SIZE]))
        # The loop of HeldTensionIntegrator.step_observed calls this on the augmented state.
        self._rk = dopri54_step(lagged_dynamics(model, self.tau), lengths, self.rel_tol,
                                self.abs_tol, 'dopri54_lagged_step')
        self.tension: np.ndarray | None = None
        self.mean_tension = np.zeros(INPUT_SIZE)

    def reset(self, tension: Sequence[float] | None = None) -> None:
        """Set the applied tensions (None: the next command is taken as applied)."""
        self.tension = None if tension is None else np.maximum(
            np.asarray(tension, dtype=float), 0.0)

    def step_observed(self, x: np.ndarray, u: np.ndarray,
                      dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Propagate ``x`` over ``dt > 0`` with commanded tensions ``u`` held.

        The applied tensions follow ``u`` with the lag; :attr:`tension` and
        :attr:`mean_tension` are updated only when the step succeeds.

        Returns
        -------
        tuple of numpy.ndarray
            The state after ``dt``, the three tether lengths and their rates there.

        Raises
        ------
        RuntimeError
            If the state becomes non-finite or the step size collapses.
        """
        if not dt > 0.0:
            raise ValueError(f'the lagged step needs dt > 0, got {dt}')
        command = np.asarray(u, dtype=float)
        start = np.where(self.tau > 0.0, command if self.tension is None else self.tension,
                         command)
        z = np.concatenate([np.asarray(x, dtype=float), start, np.zeros(INPUT_SIZE)])
        z_end, lam, dlam = super().step_observed(z, command, dt)
        self.tension = np.where(self.tau > 0.0, np.maximum(z_end[_APPLIED], 0.0), command)
        self.mean_tension = z_end[_INTEGRAL] / dt
        return z_end[:STATE_SIZE].copy(), lam, dlam


def held_tension_stepper(model: FormationModel, tau: float | Sequence[float],
                         rel_tol: float = 1e-10, abs_tol: float = 1e-12,
                         eccentricity: float = 0.0,
                         true_anomaly: float = 0.0) -> HeldTensionIntegrator:
    """Return the integrator of a world with lag ``tau`` (nondimensional) on an orbit.

    Without any lag this is :func:`~.integrator.world_integrator` (on a circular orbit
    the plain :class:`HeldTensionIntegrator`, bit for bit the model's path); otherwise a
    :class:`LaggedTensionIntegrator`.

    Raises
    ------
    ValueError
        For a lag on an eccentric orbit, which is not modelled (yet).
    """
    tau = lag_constants(tau)
    if not np.any(tau > 0.0):
        return world_integrator(model, eccentricity, true_anomaly, rel_tol, abs_tol)
    if eccentricity != 0.0:
        raise ValueError('truth.tension_lag_s: a tension lag on an eccentric orbit '
                         '(orbit.eccentricity > 0) is not modelled; set one of them to 0')
    return LaggedTensionIntegrator(model, tau, rel_tol, abs_tol)
