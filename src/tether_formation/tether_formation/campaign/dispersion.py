"""Dispersion specs of a campaign, and the seeded draw of one sample's world.

A sample's draw depends only on the campaign seed and the sample's index (one
``numpy.random.SeedSequence`` per pair), never on which worker flies it or in which
order, so a campaign gives the same rows on one worker or on many.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
import math
from typing import Any, Mapping

import numpy as np

from ..dynamics.model import STATE_SIZE
from ..world.elastic_world import ElasticSettings
from ..world.truth_model import MeasurementNoise

# The streams of one sample: its world (drawn here) and the noise of its flight.
WORLD_STREAM, FLIGHT_STREAM = 0, 1


@dataclass(frozen=True)
class DispersionSpec:
    """What varies between the samples of a campaign (1 sigma; all off by default).

    Attributes
    ----------
    mass_sigma : float
        Of each satellite's mass, as a fraction of the nominal mass.
    tension_scale_sigma : float
        Of each tether's tension scale error (fraction).
    tension_bias_sigma_n : float
        Of each tether's tension bias, N.
    tension_noise : float
        White tension noise of every sample, as a fraction of the command (not drawn:
        the same level in each, a different sequence).
    initial_angle_sigma_deg, initial_rate_sigma, initial_length_sigma, \
initial_length_rate_sigma : float
        Of the start state around the plan's: theta_1 and theta_2 (deg), their rates
        (rev/orbit), Lambda_1 and Lambda_2 (L) and their rates (w L).
    angle_noise_deg, rate_noise_deg_s, length_noise_m, length_rate_noise_m_s : float
        Measurement noise on the state the law sees (deg, deg/s, m, m/s: the units of
        the simulator's ``truth.noise.*``).
    eccentricity, start_true_anomaly_deg : float
        The orbit of every sample's world (not drawn): its eccentricity, in [0, 1), and
        the true anomaly at the start (deg, >= 0). The plan assumes a circular orbit.
    tension_lag_s : float
        Nominal time constant of the first-order lag between each tether's commanded and
        applied tension, s (0: none). A lag is not modelled on an eccentric orbit.
    tension_lag_sigma : float
        Of each tether's lag time constant, as a fraction of ``tension_lag_s`` (a draw
        below zero is no lag).
    stiffness_n : float
        Nominal axial stiffness EA of every tether, N: above 0 the samples fly the
        elastic world (:mod:`..world.elastic_world`), at 0 the rigid one.
    stiffness_sigma, tether_mass_sigma : float
        Of each tether's EA and mass, as fractions of their nominal values.
    tether_mass_kg : float
        Nominal mass of every tether in the elastic world, kg.
    out_of_plane_sigma_m : float
        Of each satellite's offset from the orbital plane at the start, m.
    winch_max_rate_m_s, winch_max_acceleration_m_s2 : float
        The winches' limits in the elastic world (not drawn).
    """

    mass_sigma: float = 0.0
    tension_scale_sigma: float = 0.0
    tension_bias_sigma_n: float = 0.0
    tension_noise: float = 0.0
    initial_angle_sigma_deg: float = 0.0
    initial_rate_sigma: float = 0.0
    initial_length_sigma: float = 0.0
    initial_length_rate_sigma: float = 0.0
    angle_noise_deg: float = 0.0
    rate_noise_deg_s: float = 0.0
    length_noise_m: float = 0.0
    length_rate_noise_m_s: float = 0.0
    eccentricity: float = 0.0
    start_true_anomaly_deg: float = 0.0
    tension_lag_s: float = 0.0
    tension_lag_sigma: float = 0.0
    stiffness_n: float = 0.0
    stiffness_sigma: float = 0.0
    tether_mass_kg: float = ElasticSettings.tether_mass_kg[0]
    tether_mass_sigma: float = 0.0
    out_of_plane_sigma_m: float = 0.0
    winch_max_rate_m_s: float = ElasticSettings.max_rate_m_s
    winch_max_acceleration_m_s2: float = ElasticSettings.max_acceleration_m_s2

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f'{f.name}: expected a finite value >= 0, got {value!r}')
        if self.mass_sigma >= 0.2:
            raise ValueError(f'mass_sigma: {self.mass_sigma} would draw masses near zero; '
                             'use less than 0.2')
        if self.eccentricity >= 1.0:
            raise ValueError(f'eccentricity: {self.eccentricity} is not an ellipse; use less '
                             'than 1')
        if self.tension_lag_s > 0.0 and self.eccentricity > 0.0:
            raise ValueError('tension_lag_s: a tension lag on an eccentric orbit is not '
                             'modelled; set tension_lag_s or eccentricity to 0')
        if self.tension_lag_sigma > 0.0 and self.tension_lag_s == 0.0:
            raise ValueError('tension_lag_sigma: disperses tension_lag_s, which is 0')
        if self.stiffness_n == 0.0:
            for name in ('stiffness_sigma', 'tether_mass_sigma', 'out_of_plane_sigma_m'):
                if getattr(self, name) > 0.0:
                    raise ValueError(f'{name}: disperses the elastic world, which is off '
                                     '(stiffness_n 0)')
        elif self.tension_lag_s > 0.0 or self.eccentricity > 0.0:
            raise ValueError('stiffness_n: the elastic world has its winches for a lag and '
                             'flies a circular orbit; set tension_lag_s and eccentricity to 0')
        elif max(self.stiffness_sigma, self.tether_mass_sigma) >= 0.5:
            raise ValueError('stiffness_sigma, tether_mass_sigma: use less than 0.5, or a '
                             'draw comes near zero')

    @property
    def elastic(self) -> bool:
        """Whether the samples fly the elastic world."""
        return self.stiffness_n > 0.0

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> 'DispersionSpec':
        """Return a spec from ``name -> value`` (e.g. command-line ``name:=value``).

        Raises
        ------
        ValueError
            Naming an unknown name (with the known ones) or a bad value.
        """
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f'unknown dispersion {", ".join(unknown)}; known: '
                             f'{", ".join(sorted(known))}')
        return cls(**{k: float(v) for k, v in values.items()})

    def as_dict(self) -> dict[str, float]:
        """Return the spec as ``name -> value``."""
        return asdict(self)

    def measurement_noise(self) -> MeasurementNoise:
        """Return the measurement noise on the state the law sees."""
        return MeasurementNoise(math.radians(self.angle_noise_deg),
                                math.radians(self.rate_noise_deg_s),
                                self.length_noise_m, self.length_rate_noise_m_s)

    def initial_sigmas(self) -> np.ndarray:
        """Return the deviations of the eight start state components (nondimensional)."""
        angle = math.radians(self.initial_angle_sigma_deg)
        return np.array([angle, angle, self.initial_length_sigma, self.initial_length_sigma,
                         self.initial_rate_sigma, self.initial_rate_sigma,
                         self.initial_length_rate_sigma, self.initial_length_rate_sigma])


@dataclass(frozen=True)
class SampleDraw:
    """One sample's world, drawn from a spec.

    Attributes
    ----------
    index : int
        The sample's number in its campaign.
    masses_kg : tuple of float
        The world's masses.
    tension_scale : tuple of float
        Per-tether scale errors (fraction).
    tension_bias_n : tuple of float
        Per-tether biases, N.
    initial_offset : tuple of float
        Added to the plan's first state (8 nondimensional components).
    tension_lag_s : tuple of float
        Per-tether lag time constants, s (0: none).
    stiffness_n, tether_mass_kg : tuple of float
        Per-tether EA (N) and mass (kg) of the elastic world (EA 0: the rigid world).
    out_of_plane_m : tuple of float
        Per-satellite offsets from the orbital plane at the start, m.
    """

    index: int
    masses_kg: tuple[float, float, float]
    tension_scale: tuple[float, float, float]
    tension_bias_n: tuple[float, float, float]
    initial_offset: tuple[float, ...]
    tension_lag_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    stiffness_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tether_mass_kg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    out_of_plane_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def columns(self) -> dict[str, float]:
        """Return the draw as flat columns of a result row."""
        out: dict[str, float] = {}
        for k in range(3):
            out[f'mass_{k + 1}_kg'] = self.masses_kg[k]
            out[f'tension_scale_{k + 1}'] = self.tension_scale[k]
            out[f'tension_bias_{k + 1}_n'] = self.tension_bias_n[k]
            out[f'tension_lag_{k + 1}_s'] = self.tension_lag_s[k]
        for k, value in enumerate(self.initial_offset):
            out[f'initial_offset_{k}'] = value
        if any(self.stiffness_n):  # the elastic world's draws, in its campaigns only
            for k in range(3):
                out[f'stiffness_{k + 1}_n'] = self.stiffness_n[k]
                out[f'tether_mass_{k + 1}_kg'] = self.tether_mass_kg[k]
                out[f'out_of_plane_{k + 1}_m'] = self.out_of_plane_m[k]
        return out


def sample_rng(seed: int, index: int, stream: int) -> np.random.Generator:
    """Return the generator of one stream of one sample of the campaign ``seed``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index), int(stream)]))


def draw_sample(spec: DispersionSpec, nominal_masses_kg, seed: int, index: int) -> SampleDraw:
    """Draw sample ``index`` of the campaign ``seed``: the same whoever draws it, whenever."""
    rng = sample_rng(seed, index, WORLD_STREAM)
    nominal = np.asarray(nominal_masses_kg, dtype=float)
    # Every component is drawn even when its sigma is 0, so that turning one dispersion
    # on does not change the draws of the others.
    masses = nominal * (1.0 + spec.mass_sigma * rng.standard_normal(3))
    scale = spec.tension_scale_sigma * rng.standard_normal(3)
    bias = spec.tension_bias_sigma_n * rng.standard_normal(3)
    offset = spec.initial_sigmas() * rng.standard_normal(STATE_SIZE)
    # Drawn last, so that the draws above are those of campaigns before lags were drawn.
    lag = np.maximum(spec.tension_lag_s * (1.0 + spec.tension_lag_sigma
                                           * rng.standard_normal(3)), 0.0)
    # The elastic world's, after those: the draws of earlier campaigns stay as they were.
    stiffness = spec.stiffness_n * (1.0 + spec.stiffness_sigma * rng.standard_normal(3))
    tether_mass = spec.tether_mass_kg * (1.0 + spec.tether_mass_sigma * rng.standard_normal(3))
    lift = spec.out_of_plane_sigma_m * rng.standard_normal(3)
    if not spec.elastic:  # drawn all the same, and zero: the rigid world has no tethers
        stiffness = tether_mass = lift = np.zeros(3)
    return SampleDraw(int(index), tuple(masses.tolist()), tuple(scale.tolist()),
                      tuple(bias.tolist()), tuple(offset.tolist()), tuple(lag.tolist()),
                      tuple(stiffness.tolist()), tuple(tether_mass.tolist()),
                      tuple(lift.tolist()))
