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

    def __call__(self, x: np.ndarray, u: np.ndarray, p: np.ndarray,
                 h: float) -> tuple[np.ndarray, ...]:
        """Return ``x+`` and the Jacobians with respect to ``x``, ``p`` and ``u``."""
        n, k, m = self.sizes
        nxt, f_x, f_p, f_u = self._function(x, u, p, h)
        return (nxt, f_x.reshape((n, n), order='F'), f_p.reshape((n, m), order='F'),
                f_u.reshape((n, k), order='F'))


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
        joseph[:, :n] -= gain
        cov = joseph @ cov @ joseph.T + gain @ self._r @ gain.T
        self.covariance = 0.5 * (cov + cov.T)
        self.updates += 1
        return innovation

    @property
    def parameters(self) -> np.ndarray:
        """The parameters' estimate."""
        return self.mean[self.sizes[0]:].copy()

    @property
    def parameter_covariance(self) -> np.ndarray:
        """The parameters' covariance."""
        n = self.sizes[0]
        return self.covariance[n:, n:].copy()
