"""A simulated world that differs from the model: actuation and sensing errors, seeded.

The planner and the controller assume the model. The truth model says how the simulated
world departs from it, each part off by default:

- :class:`ActuationErrors`: per tether a scale error and a bias of the applied tension,
  and white noise as a fraction of the command, drawn once per control period (the
  tension is held over the period, as a zero-order hold applies it). Tethers never
  push: a negative result is applied as zero.
- :class:`MeasurementNoise`: Gaussian noise on the published state, per kind of
  component (angles, spin rates, lengths, length rates), in SI units.
- :func:`dispersed_state`: a start state drawn around the nominal one.

:class:`TruthWorld` flies the truth: the world's own integrator (whose model may have
other masses than the plan's) with the actuation errors. Every draw comes from a
``numpy.random.Generator`` seeded by the caller, so a run is reproduced by its seed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Mapping, Protocol, Sequence

import numpy as np

from ..dynamics.model import INPUT_SIZE, STATE_SIZE
from ..dynamics.scaling import Scaling


class HeldTensionStepper(Protocol):
    """What flies a state over a control period with tensions held (an integrator)."""

    def step(self, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """Return the state after ``dt`` with tensions ``u`` held."""


def _triple(values: Sequence[float], name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.shape != (INPUT_SIZE,) or not np.all(np.isfinite(array)):
        raise ValueError(f'{name}: expected {INPUT_SIZE} finite values, got {list(values)}')
    return array


@dataclass(frozen=True)
class ActuationErrors:
    """How the applied tensions depart from the commanded ones (nondimensional).

    ``applied = max(0, (1 + scale) * command + bias + noise * |command| * N(0, 1))``

    Attributes
    ----------
    scale : sequence of float
        Fractional scale error per tether (0.02: 2 % more than commanded).
    bias : sequence of float
        Additive error per tether, in tension units (m w^2 L).
    noise : float
        Standard deviation of the white noise, as a fraction of the command.
    """

    scale: Sequence[float] = (0.0, 0.0, 0.0)
    bias: Sequence[float] = (0.0, 0.0, 0.0)
    noise: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, 'scale', tuple(_triple(self.scale, 'scale')))
        object.__setattr__(self, 'bias', tuple(_triple(self.bias, 'bias')))
        if not (np.isfinite(self.noise) and self.noise >= 0.0):
            raise ValueError(f'noise: expected a finite fraction >= 0, got {self.noise}')

    @property
    def is_exact(self) -> bool:
        """Whether the commanded tensions are applied exactly."""
        return not (any(self.scale) or any(self.bias) or self.noise)

    def applied(self, command: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """Return the tensions applied for ``command`` (one draw of the noise)."""
        u = np.asarray(command, dtype=float)
        if self.is_exact:
            return u
        out = (1.0 + np.asarray(self.scale)) * u + np.asarray(self.bias)
        if self.noise:
            if rng is None:
                raise ValueError('tension noise needs a random generator')
            out = out + self.noise * np.abs(u) * rng.standard_normal(INPUT_SIZE)
        return np.maximum(out, 0.0)


@dataclass(frozen=True)
class MeasurementNoise:
    """Standard deviations of the noise on the published state, SI.

    Attributes
    ----------
    angle_rad, rate_rad_s, length_m, length_rate_m_s : float
        For theta_1 and theta_2, their rates, Lambda_1 and Lambda_2 (the third length
        follows from the geometry of the noisy state), and their rates.
    """

    angle_rad: float = 0.0
    rate_rad_s: float = 0.0
    length_m: float = 0.0
    length_rate_m_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ('angle_rad', 'rate_rad_s', 'length_m', 'length_rate_m_s'):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name}: expected a finite deviation >= 0, got {value}')

    @classmethod
    def from_values(cls, values: Mapping[str, Any], group: str) -> 'MeasurementNoise':
        """Build from the parameter values ``<group>.<component>`` (angles in degrees).

        The components are ``angle_deg``, ``rate_deg_s``, ``length_m`` and
        ``length_rate_m_s``.
        """
        return cls(angle_rad=math.radians(values[f'{group}.angle_deg']),
                   rate_rad_s=math.radians(values[f'{group}.rate_deg_s']),
                   length_m=values[f'{group}.length_m'],
                   length_rate_m_s=values[f'{group}.length_rate_m_s'])

    @property
    def is_exact(self) -> bool:
        """Whether the state is published without noise."""
        return not (self.angle_rad or self.rate_rad_s or self.length_m
                    or self.length_rate_m_s)

    def sigmas(self, scaling: Scaling) -> np.ndarray:
        """Return the deviations of the eight model state components (nondimensional)."""
        angle = self.angle_rad
        rate = float(scaling.to_theta_rate(self.rate_rad_s))
        length = float(scaling.to_lambda(self.length_m))
        length_rate = float(scaling.to_lambda_rate(self.length_rate_m_s))
        return np.array([angle, angle, length, length, rate, rate, length_rate, length_rate])

    def measure(self, x: np.ndarray, scaling: Scaling,
                rng: np.random.Generator | None) -> np.ndarray:
        """Return one noisy measurement of the true state ``x``."""
        x = np.asarray(x, dtype=float)
        if self.is_exact:
            return x
        if rng is None:
            raise ValueError('measurement noise needs a random generator')
        return x + self.sigmas(scaling) * rng.standard_normal(STATE_SIZE)


def dispersed_state(x0: np.ndarray, sigmas: Sequence[float],
                    rng: np.random.Generator) -> np.ndarray:
    """Return a start state drawn around ``x0`` with per-component deviations ``sigmas``.

    Parameters
    ----------
    x0 : numpy.ndarray
        The nominal start (8 model state components).
    sigmas : sequence of float
        Eight standard deviations, nondimensional (see :meth:`MeasurementNoise.sigmas`
        for the conversion from SI).
    rng : numpy.random.Generator
        The source of the draw.
    """
    sigmas = np.asarray(sigmas, dtype=float)
    if sigmas.shape != (STATE_SIZE,) or np.any(sigmas < 0.0) or not np.all(np.isfinite(sigmas)):
        raise ValueError(f'expected {STATE_SIZE} finite deviations >= 0, got {sigmas.tolist()}')
    return np.asarray(x0, dtype=float) + sigmas * rng.standard_normal(STATE_SIZE)


@dataclass
class TruthWorld:
    """The simulated world: its own dynamics with the actuation errors applied.

    Parameters
    ----------
    integrator : HeldTensionStepper
        The world's dynamics (its model may have other masses than the plan's).
    actuation : ActuationErrors
        How applied tensions depart from commanded ones.
    rng : numpy.random.Generator or None
        Source of the tension noise (needed only when there is noise).

    Attributes
    ----------
    applied : numpy.ndarray
        The tensions applied over the last control period.
    """

    integrator: HeldTensionStepper
    actuation: ActuationErrors = field(default_factory=ActuationErrors)
    rng: np.random.Generator | None = None
    applied: np.ndarray = field(default_factory=lambda: np.zeros(INPUT_SIZE))

    def step(self, x: np.ndarray, command: np.ndarray, dt: float) -> np.ndarray:
        """Fly ``x`` over ``dt`` with the tensions the world applies for ``command``."""
        self.applied = self.actuation.applied(command, self.rng)
        return self.integrator.step(x, self.applied, dt)

    def step_observed(self, x: np.ndarray, command: np.ndarray,
                      dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fly ``x`` over ``dt`` like :meth:`step`; also return the lengths and rates.

        The integrator must have ``step_observed`` (both of the simulator's have). With a
        tension lag (:class:`~.tension_lag.LaggedTensionIntegrator`) the tensions after
        the errors are what the lag follows, and :attr:`applied` is their lagged mean
        over the period.
        """
        target = self.actuation.applied(command, self.rng)
        out = self.integrator.step_observed(x, target, dt)
        self.applied = np.array(getattr(self.integrator, 'mean_tension', target), dtype=float)
        return out
