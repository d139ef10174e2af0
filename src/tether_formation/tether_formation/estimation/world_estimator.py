"""What the flight estimates of the world: mass fractions, tension scales and biases.

The world applies ``g_k u_k + b_k`` for a commanded tension ``u_k`` (a scale ``g_k = 1 +
scale error`` and a bias ``b_k`` per tether) to masses whose fractions may differ from the
model's. In the relative dynamics a tension acts on a mass only as ``T_k / m_j``, so the
measured motion fixes the six ratios ``g_k / m_j`` (tether ``k``, mass ``j`` at one of its
ends) and ``b_k / m_j``, and nothing more: multiplying every mass and every scale and bias
by one factor leaves the motion as it was. The estimator therefore takes the total mass as
configured and estimates

    p = [mu_1, mu_2, g_1, g_2, g_3, b_1, b_2, b_3],     mu_3 = 1 - mu_1 - mu_2,

which the ratios determine: a common error of all three tension scales is read as a
scale error (it is one, with the total mass right), an error of the total mass as a
common scale error. The law needs no more: the commanded tensions that make the length
accelerations vanish, and the planned tensions in commanded units, depend only on the
ratios. A scale and a bias are told apart only while the tension changes; at a constant
tension their covariance says so.

The estimator is an extended Kalman filter (:class:`~.kalman.AugmentedStateFilter`) on the
state augmented with ``p``, on the model's own dynamics over one control period with the
commanded tensions held. It was chosen over recursive least squares on the dynamics
residual because the residual needs accelerations, which noisy measured rates give only
by differencing: the filter uses the measured state as it is, weighs it by the declared
noise, carries the tension noise of the world as process noise, and gives the
uncertainty of every parameter with the correlations that show what is not identifiable.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from .kalman import AugmentedStateFilter, FilterNoise, LinearisedMap
from ..dynamics.compiled import CompiledFunction
from ..dynamics.model import FormationModel, parametric_dynamics, STATE_SIZE
from ..dynamics.scaling import Scaling
from ..world.truth_model import MeasurementNoise

PARAMETER_NAMES = ('mu_1', 'mu_2', 'gain_1', 'gain_2', 'gain_3', 'bias_1', 'bias_2', 'bias_3')
PARAMETER_SIZE = len(PARAMETER_NAMES)
# Runge-Kutta steps of the filter's map per control period (a period is some 1e-3 of the
# orbital rate's unit of time; the fastest motion, the length loop, is ~10 rad per unit).
_SUBSTEPS = 2
# Smallest measurement deviation (nondimensional): an exact measurement still leaves the
# filter a covariance to invert.
_MEASUREMENT_FLOOR = 1e-6
# The estimate handed to the law stays where the law is defined (a mass fraction that
# vanishes, a tether that does not pull).
_MU_RANGE = (0.02, 0.96)
_GAIN_RANGE = (0.2, 5.0)
# A gap between states longer than this (tau) restarts the state's estimate.
LONGEST_GAP = 0.05
# Echoes kept for states not yet seen (a state may arrive after the echo of a later period).
_ECHOES_KEPT = 16


@dataclass(frozen=True)
class EstimatorSettings:
    """Priors and noise levels of the world estimator (nondimensional unless named).

    Attributes
    ----------
    mass_sigma : float
        Prior deviation of each mass, as a fraction of it.
    scale_sigma : float
        Prior deviation of each tension scale (fraction).
    bias_sigma : float
        Prior deviation of each tension bias (tension units).
    tension_noise : float
        White noise of the applied tension per control period, as a fraction of the
        command (the world's, as declared to the estimator).
    measurement_sigmas : tuple of float
        Deviations of the eight measured state components.
    scale_walk : float
        Random walk of the scales and of the biases (as a fraction of ``bias_sigma``) per
        square root of tau (one orbit is 2 pi), so that the estimate follows an actuator
        that changes.
    state_floor : float
        Process noise of the state per square root of tau, for what the model does not
        hold (an eccentric orbit, a lag).
    """

    mass_sigma: float = 0.05
    scale_sigma: float = 0.05
    bias_sigma: float = 3e-4
    tension_noise: float = 0.01
    measurement_sigmas: tuple[float, ...] = (0.0,) * STATE_SIZE
    scale_walk: float = 1e-3
    state_floor: float = 1e-6

    def __post_init__(self) -> None:
        for name in ('mass_sigma', 'scale_sigma', 'bias_sigma', 'tension_noise',
                     'scale_walk', 'state_floor'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'estimator {name}: expected a finite value >= 0, got {value}')
        sigmas = tuple(float(v) for v in self.measurement_sigmas)
        if len(sigmas) != STATE_SIZE or not all(math.isfinite(v) and v >= 0.0 for v in sigmas):
            raise ValueError(f'estimator measurement_sigmas: expected {STATE_SIZE} finite '
                             f'values >= 0, got {list(self.measurement_sigmas)}')
        object.__setattr__(self, 'measurement_sigmas', sigmas)


def estimator_settings(values: Mapping[str, Any], scaling: Scaling) -> EstimatorSettings:
    """Return the settings given by the ``estimator.*`` parameter values (SI)."""
    noise = MeasurementNoise.from_values(values, 'estimator.noise')
    return EstimatorSettings(
        mass_sigma=values['estimator.mass_sigma'], scale_sigma=values['estimator.scale_sigma'],
        bias_sigma=float(scaling.to_u(values['estimator.bias_sigma_n'])),
        tension_noise=values['estimator.tension_noise'],
        measurement_sigmas=tuple(noise.sigmas(scaling)),
        scale_walk=values['estimator.scale_walk_per_orbit'] / math.sqrt(2.0 * math.pi))


def _fractions(p: np.ndarray) -> np.ndarray:
    """Return the three mass fractions of the filter's parameters (the third by the sum)."""
    return np.array([p[0], p[1], 1.0 - p[0] - p[1]])


def law_world_expression(p: ca.SX) -> ca.SX:
    """Return the nine values of a law's world from the filter's parameters ``p``, in SX.

    The fractions and the gains kept where the law is defined (the fractions then
    renormalised), the biases as estimated. The one definition: :func:`law_world`
    evaluates it compiled, and a fused flight inside its blocks.
    """
    mu = ca.fmin(ca.fmax(ca.vertcat(p[0], p[1], 1.0 - p[0] - p[1]), _MU_RANGE[0]),
                 _MU_RANGE[1])
    total = (mu[0] + mu[1]) + mu[2]
    return ca.vertcat(mu / total, ca.fmin(ca.fmax(p[2:5], _GAIN_RANGE[0]), _GAIN_RANGE[1]),
                      p[5:8])


_LAW_WORLD: CompiledFunction | None = None


def law_world(p: np.ndarray) -> np.ndarray:
    """Return :func:`law_world_expression` of the parameters ``p`` (8 values)."""
    global _LAW_WORLD
    if _LAW_WORLD is None:
        ps = ca.SX.sym('p', PARAMETER_SIZE)
        _LAW_WORLD = CompiledFunction(ca.Function('estimated_law_world', [ps],
                                                  [law_world_expression(ps)]))
    return _LAW_WORLD(p)[0]


@dataclass(frozen=True)
class WorldEstimate:
    """One estimate of the world, nondimensional, with its deviations.

    Attributes
    ----------
    mu, mu_std : numpy.ndarray
        Mass fractions (3) and their deviations.
    gain, gain_std : numpy.ndarray
        Tension scales ``g = applied / commanded`` (3) and their deviations.
    bias, bias_std : numpy.ndarray
        Tension biases (3, tension units) and their deviations.
    updates : int
        Measurements taken.
    """

    mu: np.ndarray
    mu_std: np.ndarray
    gain: np.ndarray
    gain_std: np.ndarray
    bias: np.ndarray
    bias_std: np.ndarray
    updates: int = 0

    @property
    def world(self) -> np.ndarray:
        """The nine values the law takes (fractions, gains, biases), kept where it is defined.

        See :meth:`..control.control_law.TensionLaw.set_world`.
        """
        return law_world(np.concatenate([self.mu[:2], self.gain, self.bias]))

    def labelled(self, scaling: Scaling) -> dict[str, float]:
        """Return the estimate in SI, labelled: masses kg, scale errors, biases N, and stds."""
        total = scaling.total_mass
        out: dict[str, float] = {}
        for j in range(3):
            out[f'mass_{j + 1}_kg'] = float(self.mu[j] * total)
        for j in range(3):
            out[f'tension_scale_{j + 1}'] = float(self.gain[j] - 1.0)
        for j in range(3):
            out[f'tension_bias_{j + 1}_n'] = float(scaling.to_newtons(self.bias[j]))
        for j in range(3):
            out[f'mass_{j + 1}_kg_std'] = float(self.mu_std[j] * total)
        for j in range(3):
            out[f'tension_scale_{j + 1}_std'] = float(self.gain_std[j])
        for j in range(3):
            out[f'tension_bias_{j + 1}_n_std'] = float(scaling.to_newtons(self.bias_std[j]))
        out['updates'] = float(self.updates)
        return out


def masses_from_labelled(labels: Sequence[str], values: Sequence[float]) -> np.ndarray:
    """Return the three estimated masses (kg) of a labelled estimate (its message).

    Raises
    ------
    ValueError
        If a mass is missing, not finite or not positive.
    """
    named = dict(zip(labels, values))
    try:
        masses = np.array([float(named[f'mass_{j}_kg']) for j in (1, 2, 3)])
    except KeyError as exc:
        raise ValueError(f'world estimate without {exc.args[0]}') from None
    if not np.all(np.isfinite(masses)) or np.any(masses <= 0.0):
        raise ValueError(f'world estimate masses must be finite and > 0, got {masses.tolist()}')
    return masses


def _period_map() -> ca.Function:
    """``(x, u, p, h) -> x+``: the model over ``h`` with ``g u + b`` held, Runge-Kutta 4."""
    x, u = ca.SX.sym('x', STATE_SIZE), ca.SX.sym('u', 3)
    p, h = ca.SX.sym('p', PARAMETER_SIZE), ca.SX.sym('h')
    mu = ca.vertcat(p[0], p[1], 1.0 - p[0] - p[1])
    applied = p[2:5] * u + p[5:8]
    f = parametric_dynamics()
    dt = h / _SUBSTEPS
    z = x
    for _ in range(_SUBSTEPS):
        k1 = f(z, applied, mu)
        k2 = f(z + 0.5 * dt * k1, applied, mu)
        k3 = f(z + 0.5 * dt * k2, applied, mu)
        k4 = f(z + dt * k3, applied, mu)
        z = z + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return ca.Function('world_period', [x, u, p, h], [z])


_MAP: LinearisedMap | None = None


def period_map() -> LinearisedMap:
    """Return the (shared, compiled) map of one control period and its Jacobians."""
    global _MAP
    if _MAP is None:
        _MAP = LinearisedMap(_period_map())
    return _MAP


@dataclass
class WorldEstimator:
    """Estimates the world from the measured states and the commanded tensions.

    Feed it every measured state (:meth:`observe`) and every command sent
    (:meth:`sent`); the command sent at one state is taken as held until the next. Where
    the world reports the command it held over each period (:meth:`held`, the simulator's
    echo), the periods are propagated with those instead: a command lost or late on its
    way leaves the world holding an older one, and the filter then reads the difference
    as a wrong mass or scale. A period without an echo falls back to the last command
    sent.

    Parameters
    ----------
    model : FormationModel
        The model assumed (its fractions are the prior).
    settings : EstimatorSettings
        Priors and noise levels.
    closed : bool
        False for the open formation: tether 3 carries no tension and its scale and bias
        are not estimated.
    """

    model: FormationModel
    settings: EstimatorSettings = field(default_factory=EstimatorSettings)
    closed: bool = True

    def __post_init__(self) -> None:
        s = self.settings
        tethers = np.ones(3) if self.closed else np.array([1.0, 1.0, 0.0])
        mu = np.asarray(self.model.mu, dtype=float)
        self._prior = np.concatenate([mu[:2], np.ones(3), np.zeros(3)])
        self._prior_sigma = np.concatenate([
            s.mass_sigma * mu[:2], s.scale_sigma * tethers, s.bias_sigma * tethers])
        noise = FilterNoise(
            measurement=np.maximum(np.asarray(s.measurement_sigmas), _MEASUREMENT_FLOOR),
            input_fraction=s.tension_noise, input_floor=0.0,
            state_rate=np.full(STATE_SIZE, s.state_floor),
            parameter_rate=np.concatenate([
                np.zeros(2), s.scale_walk * tethers, s.scale_walk * s.bias_sigma * tethers]))
        self.filter = AugmentedStateFilter(period_map(), noise, wrapped=(0, 1))
        self.last_tau: float | None = None
        self.last_command: np.ndarray | None = None
        self.restarts = 0
        self._echoes: dict[float, np.ndarray] = {}
        self.echoed = False  # whether any echo has arrived
        self.unechoed_periods = 0  # periods flown on the fallback once echoes arrive

    def observe(self, tau: float, x: np.ndarray) -> None:
        """Take the measured state at ``tau``; a state seen before (a resend) adds nothing."""
        f = self.filter
        if f.mean is None:
            f.start(x, self._prior, self._prior_sigma)
            self.last_tau = tau
            return
        if tau <= self.last_tau:
            return
        h = tau - self.last_tau
        segments = self._segments(tau)
        self.last_tau = tau
        if segments is None or h > LONGEST_GAP:
            self._restart_state(x)
            return
        try:
            with np.errstate(over='ignore', invalid='ignore'):  # checked just below
                for start, end, u in segments[:-1]:  # periods whose state was lost
                    f.predict(u, end - start)
                start, end, u = segments[-1]
                f.cycle(u, end - start, x)
            healthy = np.all(np.isfinite(f.mean)) and np.all(np.isfinite(f.covariance))
        except np.linalg.LinAlgError:  # a state the model cannot propagate (a fold)
            healthy = False
        if not healthy:
            self.restarts += 1
            f.start(x, self._prior, self._prior_sigma)

    def _segments(self, tau: float) -> list[tuple[float, float, np.ndarray]] | None:
        """Return the pieces ``(start, end, command)`` from the last state to ``tau``.

        Each echo ends a piece; what no echo covers is flown on the last command sent.
        None when a piece has no command at all.
        """
        last = self.last_tau
        pieces, start = [], last
        for end in sorted(t for t in self._echoes if last < t <= tau):
            pieces.append((start, end, self._echoes[end]))
            start = end
        for t in [t for t in self._echoes if t <= tau]:
            del self._echoes[t]
        if start < tau:
            if self.echoed:
                self.unechoed_periods += 1
            if self.last_command is None:
                return None
            pieces.append((start, tau, self.last_command))
        return pieces

    def _restart_state(self, x: np.ndarray) -> None:
        """Keep the parameters' estimate, start the state afresh from ``x``."""
        f = self.filter
        p, cov = f.parameters, f.parameter_covariance
        f.start(x, p, np.zeros(PARAMETER_SIZE))
        f.covariance[STATE_SIZE:, STATE_SIZE:] = cov

    def sent(self, u: np.ndarray) -> None:
        """Take the tensions commanded at the last state (held until the next)."""
        self.last_command = np.array(u, dtype=float)

    def held(self, tau: float, u: np.ndarray) -> None:
        """Take the command the world held over the period that ended at ``tau``.

        An echo of a period already propagated (it came after its state) is ignored.
        """
        if self.last_tau is not None and tau <= self.last_tau:
            return
        self.echoed = True
        self._echoes[tau] = np.array(u, dtype=float)
        while len(self._echoes) > _ECHOES_KEPT:
            del self._echoes[min(self._echoes)]

    def world(self) -> np.ndarray:
        """Return ``estimate().world`` alone: what the law flies with, at every period."""
        f = self.filter
        return law_world(self._prior if f.mean is None else f.mean[STATE_SIZE:])

    def estimate(self) -> WorldEstimate:
        """Return what is estimated now (the prior before any state)."""
        f = self.filter
        if f.mean is None:
            p, cov = self._prior, np.diag(self._prior_sigma ** 2)
        else:
            p, cov = f.parameters, f.parameter_covariance
        mu = _fractions(p)
        # mu_3 = 1 - mu_1 - mu_2: its variance from the 2x2 block.
        var3 = cov[0, 0] + cov[1, 1] + 2.0 * cov[0, 1]
        mu_std = np.sqrt(np.maximum([cov[0, 0], cov[1, 1], var3], 0.0))
        std = np.sqrt(np.maximum(np.diag(cov), 0.0))
        return WorldEstimate(mu, mu_std, p[2:5].copy(), std[2:5], p[5:8].copy(), std[5:8],
                             0 if f.mean is None else f.updates)
