"""An extended Kalman filter on a state augmented with constant parameters.

The system is a discrete map ``x+ = F(x, u, p, h)`` over one sampling interval ``h``
with the input ``u`` held, given as a CasADi function; the parameters ``p`` are constant
but unknown (a slow random walk lets them follow a change). The whole state is measured
with white noise, so the measurement matrix is ``[I 0]``. The process noise of the state
comes from white noise on the held input (its standard deviation per component, given
per interval), mapped through ``dF/du``, plus a floor per unit time for what the map does
not model.

The filter takes its derivatives from the map itself, so that the model is written once:
one compiled function returns ``x+`` and the Jacobians with respect to ``x``, ``p`` and
``u``. The covariance update is Joseph's form, which stays symmetric and positive.
:meth:`AugmentedStateFilter.predict` and :meth:`~AugmentedStateFilter.update` are that
arithmetic in NumPy; :meth:`~AugmentedStateFilter.cycle` is the same prediction and update
as one compiled call, for a filter run at every control period.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np

from ..dynamics.compiled import CompiledFunction


@dataclass(frozen=True)
class FilterNoise:
    """Noise levels of :class:`AugmentedStateFilter` (units of its state and input).

    Attributes
    ----------
    measurement : sequence of float
        Standard deviation of each measured state component.
    input_fraction : float
        Standard deviation of the input noise, as a fraction of the input's magnitude.
    input_floor : float
        Standard deviation of the input noise added to that, in input units.
    state_rate : sequence of float
        Process noise of each state component per unit time (variance rate, its root).
    parameter_rate : sequence of float
        Random walk of each parameter per unit time (variance rate, its root).
    """

    measurement: Sequence[float]
    input_fraction: float
    input_floor: float
    state_rate: Sequence[float]
    parameter_rate: Sequence[float]


class LinearisedMap:
    """A discrete map and its Jacobians, compiled once and shared by the filters using it.

    Parameters
    ----------
    step : casadi.Function
        ``(x[n], u[k], p[m], h) -> x+[n]``.
    """

    def __init__(self, step: ca.Function) -> None:
        n, k, m = (step.size1_in(i) for i in range(3))
        self.sizes = (n, k, m)
        x, u = ca.SX.sym('x', n), ca.SX.sym('u', k)
        p, h = ca.SX.sym('p', m), ca.SX.sym('h')
        nxt = step(x, u, p, h)
        self._function = CompiledFunction(ca.Function(
            f'{step.name()}_linearised', [x, u, p, h],
            [nxt, ca.jacobian(nxt, x), ca.jacobian(nxt, p), ca.jacobian(nxt, u)]))
        self._cycles: dict[tuple[int, ...], CompiledFunction] = {}

    def symbolic(self, x: ca.SX, u: ca.SX, p: ca.SX, h: ca.SX) -> list[ca.SX]:
        """``x+`` and the Jacobians as expressions (what :meth:`__call__` evaluates)."""
        return self._function.function(x, u, p, h)

    def cycle(self, wrapped: Sequence[int]) -> CompiledFunction:
        """Return one prediction and update of :class:`AugmentedStateFilter`, compiled.

        ``(mean, covariance, u, h, y, r, q_state, q_param, fraction, floor) -> (mean+,
        covariance+, innovation)``, the covariances flat (column-major), ``r`` and the
        ``q`` their diagonals; built once per set of wrapped components.
        """
        key = tuple(int(i) for i in wrapped)
        if key not in self._cycles:
            self._cycles[key] = _compiled_cycle(self, key)
        return self._cycles[key]

    def __call__(self, x: np.ndarray, u: np.ndarray, p: np.ndarray,
                 h: float) -> tuple[np.ndarray, ...]:
        """Return ``x+`` and the Jacobians with respect to ``x``, ``p`` and ``u``."""
        n, k, m = self.sizes
        nxt, f_x, f_p, f_u = self._function(x, u, p, h)
        return (nxt, f_x.reshape((n, n), order='F'), f_p.reshape((n, m), order='F'),
                f_u.reshape((n, k), order='F'))


def _compiled_cycle(step: LinearisedMap, wrapped: tuple[int, ...]) -> CompiledFunction:
    """:meth:`AugmentedStateFilter.predict` then :meth:`~AugmentedStateFilter.update`, in SX."""
    n, k, m = step.sizes
    size = n + m
    mean, cov = ca.SX.sym('mean', size), ca.SX.sym('covariance', size, size)
    u, h, y = ca.SX.sym('u', k), ca.SX.sym('h'), ca.SX.sym('y', n)
    r, q_state, q_param = ca.SX.sym('r', n), ca.SX.sym('q_state', n), ca.SX.sym('q_param', m)
    fraction, floor = ca.SX.sym('fraction'), ca.SX.sym('floor')
    x, p = mean[:n], mean[n:]
    nxt, f_x, f_p, f_u = step.symbolic(x, u, p, h)
    phi = ca.SX.eye(size)
    phi[:n, :n], phi[:n, n:] = f_x, f_p
    sigma_u = fraction * ca.fabs(u) + floor
    q = ca.SX.zeros(size, size)
    q[:n, :n] = ca.mtimes(f_u * ca.repmat((sigma_u ** 2).T, n, 1), f_u.T) + ca.diag(q_state * h)
    q[n:, n:] = ca.diag(q_param * h)
    predicted = ca.mtimes(ca.mtimes(phi, cov), phi.T) + q
    predicted = 0.5 * (predicted + predicted.T)
    innovation = y - nxt
    for i in wrapped:
        innovation[i] = ca.atan2(ca.sin(innovation[i]), ca.cos(innovation[i]))
    s = predicted[:n, :n] + ca.diag(r)
    gain = ca.solve(s, predicted[:n, :]).T
    updated = ca.vertcat(nxt, p) + ca.mtimes(gain, innovation)
    joseph = ca.SX.eye(size)
    joseph[:, :n] = joseph[:, :n] - gain
    corrected = (ca.mtimes(ca.mtimes(joseph, predicted), joseph.T)
                 + ca.mtimes(gain * ca.repmat(r.T, size, 1), gain.T))
    corrected = 0.5 * (corrected + corrected.T)
    return CompiledFunction(ca.Function(
        'augmented_filter_cycle',
        [mean, cov, u, h, y, r, q_state, q_param, fraction, floor],
        [updated, corrected, innovation]))


class AugmentedStateFilter:
    """EKF on ``[x; p]`` for a discrete map with a fully measured state.

    Parameters
    ----------
    step : LinearisedMap
        The map ``(x[n], u[k], p[m], h) -> x+[n]`` with its Jacobians.
    noise : FilterNoise
        The noise levels.
    wrapped : sequence of int
        Indices of state components that are angles: their innovations are wrapped to
        (-pi, pi].
    """

    def __init__(self, step: LinearisedMap, noise: FilterNoise,
                 wrapped: Sequence[int] = ()) -> None:
        self.sizes = step.sizes
        self._step = step
        self.noise = noise
        self._r = np.diag(np.asarray(noise.measurement, dtype=float) ** 2)
        self._q_state = np.asarray(noise.state_rate, dtype=float) ** 2
        self._q_param = np.asarray(noise.parameter_rate, dtype=float) ** 2
        self._wrapped = np.asarray(wrapped, dtype=int)
        self.mean: np.ndarray | None = None
        self.covariance: np.ndarray | None = None
        self.updates = 0
        self._cycle = step.cycle(self._wrapped)

    def start(self, x: np.ndarray, p: np.ndarray, p_sigma: Sequence[float]) -> None:
        """Start from a measured state and the parameters' prior (mean and deviation)."""
        n, _, m = self.sizes
        self.mean = np.concatenate([np.asarray(x, dtype=float), np.asarray(p, dtype=float)])
        self.covariance = np.zeros((n + m, n + m))
        self.covariance[:n, :n] = self._r
        self.covariance[n:, n:] = np.diag(np.asarray(p_sigma, dtype=float) ** 2)
        self.updates = 0

    def predict(self, u: np.ndarray, h: float) -> np.ndarray:
        """Propagate the estimate over ``h`` with the input ``u`` held; returns ``x+``."""
        n, _, m = self.sizes
        x, p = self.mean[:n], self.mean[n:]
        nxt, f_x, f_p, f_u = self._step(x, u, p, h)
        phi = np.eye(n + m)
        phi[:n, :n], phi[:n, n:] = f_x, f_p
        sigma_u = self.noise.input_fraction * np.abs(u) + self.noise.input_floor
        q = np.zeros((n + m, n + m))
        q[:n, :n] = (f_u * sigma_u ** 2) @ f_u.T + np.diag(self._q_state * h)
        q[n:, n:] = np.diag(self._q_param * h)
        self.mean = np.concatenate([nxt, p])
        cov = phi @ self.covariance @ phi.T + q
        self.covariance = 0.5 * (cov + cov.T)
        return nxt

    def update(self, y: np.ndarray) -> np.ndarray:
        """Correct the estimate with a measurement of the whole state; returns the innovation."""
        n = self.sizes[0]
        innovation = np.asarray(y, dtype=float) - self.mean[:n]
        if self._wrapped.size:
            w = innovation[self._wrapped]
            innovation[self._wrapped] = np.arctan2(np.sin(w), np.cos(w))
        cov = self.covariance
        s = cov[:n, :n] + self._r
        gain = np.linalg.solve(s, cov[:n, :]).T  # P H' S^-1, S symmetric
        self.mean = self.mean + gain @ innovation
        joseph = np.eye(cov.shape[0])
        joseph[:, :n] = joseph[:, :n] - gain
        cov = joseph @ cov @ joseph.T + gain @ self._r @ gain.T
        self.covariance = 0.5 * (cov + cov.T)
        self.updates += 1
        return innovation

    def cycle(self, u: np.ndarray, h: float, y: np.ndarray) -> np.ndarray:
        """:meth:`predict` with ``u`` over ``h``, then :meth:`update` with ``y``, compiled.

        The same arithmetic as the two calls (to rounding), as one call of generated C;
        returns the innovation. A singular innovation covariance leaves a non-finite
        estimate instead of raising: the caller checks it.
        """
        n, _, m = self.sizes
        size = n + m
        mean, cov, innovation = self._cycle(
            self.mean, self.covariance.ravel(order='F'), u, h, y, *self.noise_inputs())
        self.mean, self.covariance = mean, cov.reshape((size, size), order='F')
        self.updates += 1
        return innovation

    def noise_inputs(self) -> list:
        """Return the noise arguments of :attr:`cycle_function`, after its first five.

        The measurement variances, the state's and the parameters' rates of process
        variance, and the input noise's fraction and floor.
        """
        return [np.diag(self._r), self._q_state, self._q_param, self.noise.input_fraction,
                self.noise.input_floor]

    @property
    def cycle_function(self) -> CompiledFunction:
        """The compiled :meth:`cycle` (its inputs are those of :meth:`LinearisedMap.cycle`)."""
        return self._cycle

    @property
    def parameters(self) -> np.ndarray:
        """The parameters' estimate."""
        return self.mean[self.sizes[0]:].copy()

    @property
    def parameter_covariance(self) -> np.ndarray:
        """The parameters' covariance."""
        n = self.sizes[0]
        return self.covariance[n:, n:].copy()
