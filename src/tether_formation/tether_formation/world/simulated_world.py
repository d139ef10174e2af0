"""The simulator's world when it is not the model: the truth model assembled from SI settings.

:class:`TruthSettings` holds what the simulator node's ``truth.*`` parameters say, in SI
units; :class:`SimulatedWorld` builds from it the core objects of :mod:`.truth_model` and
:mod:`.tension_lag` (actuation errors, the lagged or plain integrator, measurement noise,
the dispersed start) and flies them. The node only translates parameters and messages.

Every random draw comes from one of three generators seeded by ``seed`` (one stream each
for the start, the actuation noise and the measurement noise), so the same seed repeats a
run, and turning one part on does not change the draws of another.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import numpy as np

from .elastic_world import ElasticSettings, ElasticStepper
from .tension_lag import held_tension_stepper, lag_constants
from .truth_model import ActuationErrors, dispersed_state, MeasurementNoise, TruthWorld
from ..dynamics.integrator import HeldTensionIntegrator, WorldIntegrator
from ..dynamics.model import FormationModel
from ..dynamics.scaling import Scaling

INITIAL_STREAM, ACTUATION_STREAM, MEASUREMENT_STREAM = 0, 1, 2


def truth_rng(seed: int, stream: int) -> np.random.Generator:
    """Return the generator of one stream of the world seeded by ``seed``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(stream)]))


@dataclass(frozen=True)
class TruthSettings:
    """How the simulated world departs from the model, SI; everything off by default.

    Attributes
    ----------
    tension_scale : sequence of float
        Fractional scale error of each tether's applied tension.
    tension_bias_n : sequence of float
        Additive error of each tether's tension, N.
    tension_noise : float
        White noise per control period, as a fraction of the command.
    tension_lag_s : float or sequence of float
        First-order lag time constant(s) of the applied tensions, s (0: none).
    noise : MeasurementNoise
        Noise on the published state (SI deviations).
    initial_sigma : MeasurementNoise
        Deviations of the start state around the nominal one, same units.
    seed : int
        Seed of every draw.
    elastic : ElasticSettings or None
        Elastic tethers on winches, out of the plane (:mod:`.elastic_world`); None: the
        model's rigid planar formation.
    """

    tension_scale: Sequence[float] = (0.0, 0.0, 0.0)
    tension_bias_n: Sequence[float] = (0.0, 0.0, 0.0)
    tension_noise: float = 0.0
    tension_lag_s: float | Sequence[float] = (0.0, 0.0, 0.0)
    noise: MeasurementNoise = field(default_factory=MeasurementNoise)
    initial_sigma: MeasurementNoise = field(default_factory=MeasurementNoise)
    seed: int = 0
    elastic: ElasticSettings | None = None

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> 'TruthSettings':
        """Build from the simulator's ``truth.*`` parameter values (SI, angles in deg)."""
        def sigmas(group: str) -> MeasurementNoise:
            return MeasurementNoise.from_values(values, f'truth.{group}')
        return cls(tension_scale=tuple(values['truth.tension_scale']),
                   tension_bias_n=tuple(values['truth.tension_bias_n']),
                   tension_noise=values['truth.tension_noise'],
                   tension_lag_s=tuple(values['truth.tension_lag_s']),
                   noise=sigmas('noise'), initial_sigma=sigmas('initial_sigma'),
                   seed=values['truth.seed'], elastic=elastic_settings(values))

    def __post_init__(self) -> None:
        object.__setattr__(self, 'tension_lag_s', tuple(lag_constants(self.tension_lag_s)))
        # The same checks as the core objects make (they name the field).
        ActuationErrors(self.tension_scale, self.tension_bias_n, self.tension_noise)
        object.__setattr__(self, 'tension_scale', tuple(float(v) for v in self.tension_scale))
        object.__setattr__(self, 'tension_bias_n',
                           tuple(float(v) for v in self.tension_bias_n))
        if int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f'seed: expected an integer >= 0, got {self.seed}')
        if self.elastic is not None and self.lagged:
            raise ValueError('truth.tension_lag_s: the elastic world has winches, whose '
                             'loop is its lag; set the lag to 0')

    @property
    def lagged(self) -> bool:
        """Whether any tether's tension lags its command."""
        return any(v > 0.0 for v in self.tension_lag_s)

    @property
    def is_model(self) -> bool:
        """Whether the world is exactly the model (nothing on)."""
        return (not self.lagged and self.noise.is_exact and self.initial_sigma.is_exact
                and self.elastic is None
                and not (any(self.tension_scale) or any(self.tension_bias_n)
                         or self.tension_noise))

    def actuation(self, scaling: Scaling) -> ActuationErrors:
        """Return the actuation errors, nondimensional."""
        bias = np.asarray(scaling.to_u(np.asarray(self.tension_bias_n, dtype=float)))
        return ActuationErrors(self.tension_scale, tuple(bias.tolist()), self.tension_noise)


def elastic_settings(values: Mapping[str, Any]) -> ElasticSettings | None:
    """Return the elastic world of the ``truth.elastic.*`` parameter values (None: off)."""
    if not values.get('truth.elastic.enabled', False):
        return None
    e = 'truth.elastic.'
    return ElasticSettings(
        stiffness_n=tuple(values[e + 'stiffness_n']), damping_s=values[e + 'damping_s'],
        tether_mass_kg=tuple(values[e + 'tether_mass_kg']), elements=values[e + 'elements'],
        max_rate_m_s=values[e + 'winch.max_rate_m_s'],
        max_acceleration_m_s2=values[e + 'winch.max_acceleration_m_s2'],
        tension_time_s=values[e + 'winch.tension_time_s'],
        integral_time_s=values[e + 'winch.integral_time_s'],
        speed_time_s=values[e + 'winch.speed_time_s'],
        out_of_plane_m=tuple(values[e + 'out_of_plane_m']),
        out_of_plane_rate_m_s=tuple(values[e + 'out_of_plane_rate_m_s']))


class SimulatedWorld:
    """The world a simulator flies: the truth model of :class:`TruthSettings`.

    Parameters
    ----------
    settings : TruthSettings
        What departs from the model.
    model : FormationModel
        The world's dynamics (the simulator's own masses).
    scaling : Scaling
        SI to nondimensional units.
    rel_tol, abs_tol : float
        The integrator's tolerances.
    eccentricity, true_anomaly : float
        The orbit of the centre of mass (0: circular) and its true anomaly at the start
        (rad).
    masses_as_inputs : bool
        On a circular orbit without a lag, fly the masses as numbers of code compiled
        once (a :class:`~..dynamics.integrator.WorldIntegrator`) rather than as constants
        of code compiled for them: a campaign's worlds, each of its own masses, then
        build nothing. The same steps to the bit.
    closed : bool
        Whether tether 3 exists (the elastic world builds only the tethers there are).
    """

    def __init__(self, settings: TruthSettings, model: FormationModel, scaling: Scaling,
                 rel_tol: float = 1e-10, abs_tol: float = 1e-12, eccentricity: float = 0.0,
                 true_anomaly: float = 0.0, masses_as_inputs: bool = False,
                 closed: bool = True) -> None:
        self.settings = settings
        self.scaling = scaling
        self.model = model
        tau = scaling.to_tau(np.asarray(settings.tension_lag_s, dtype=float))
        self.elastic: ElasticStepper | None = None
        if settings.elastic is not None:
            if eccentricity != 0.0:
                raise ValueError('truth.elastic.enabled: the elastic world flies a circular '
                                 'orbit (orbit.eccentricity 0)')
            masses = np.asarray(model.mu) * scaling.total_mass
            self.elastic = ElasticStepper(settings.elastic, model, masses, scaling, closed,
                                          rel_tol, abs_tol)
            self.integrator = self.elastic
        elif masses_as_inputs and eccentricity == 0.0 and not settings.lagged:
            self.integrator: HeldTensionIntegrator = WorldIntegrator(
                model, rel_tol=rel_tol, abs_tol=abs_tol, name='simulated_world_step')
        else:
            self.integrator = held_tension_stepper(model, tau, rel_tol, abs_tol,
                                                   eccentricity, true_anomaly)
        self.truth = TruthWorld(self.integrator, settings.actuation(scaling),
                                truth_rng(settings.seed, ACTUATION_STREAM))
        self._initial_rng = truth_rng(settings.seed, INITIAL_STREAM)
        self._measurement_rng = truth_rng(settings.seed, MEASUREMENT_STREAM)

    @property
    def applied(self) -> np.ndarray:
        """The tensions that acted over the last period (their mean, with a lag)."""
        return self.truth.applied

    @property
    def noisy(self) -> bool:
        """Whether the published state carries measurement noise."""
        return not self.settings.noise.is_exact

    def start(self, x0: np.ndarray) -> np.ndarray:
        """Return the true start state: ``x0``, dispersed by ``initial_sigma`` (one draw)."""
        sigma = self.settings.initial_sigma
        if sigma.is_exact:
            return np.asarray(x0, dtype=float)
        return dispersed_state(x0, sigma.sigmas(self.scaling), self._initial_rng)

    def step_observed(self, x: np.ndarray, command: np.ndarray,
                      dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fly the true state over ``dt`` for ``command``; also the lengths and rates."""
        return self.truth.step_observed(x, command, dt)

    @property
    def measurement_rng(self) -> np.random.Generator:
        """The generator of the measurement noise (one draw of 8 per measurement)."""
        return self._measurement_rng

    def measure(self, x: np.ndarray) -> np.ndarray:
        """Return one measurement of the true state ``x`` (itself without noise)."""
        return self.settings.noise.measure(x, self.scaling, self._measurement_rng)

    def set_actuation(self, tension_scale: Sequence[float], tension_bias_n: Sequence[float],
                      tension_noise: float) -> None:
        """Change the actuation errors from the next step on (the draws go on)."""
        self.settings = replace(self.settings, tension_scale=tuple(tension_scale),
                                tension_bias_n=tuple(tension_bias_n),
                                tension_noise=float(tension_noise))
        self.truth.actuation = self.settings.actuation(self.scaling)
