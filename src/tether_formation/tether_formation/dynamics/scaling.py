"""Conversion between SI units and the nondimensional units of the model."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
import math
from typing import Any, Mapping, Sequence

import numpy as np

MU_EARTH_KM3_S2 = 398600.4418
EARTH_EQUATORIAL_RADIUS_KM = 6378.137


def orbit_rate(altitude_km: float) -> float:
    """Mean motion in rad/s of a circular orbit at ``altitude_km`` above the equator radius.

    Parameters
    ----------
    altitude_km : float
        Altitude of the circular orbit of the centre of mass, km (> -R so that R > 0).

    Returns
    -------
    float
        ``w = sqrt(mu_earth / R^3)`` in rad/s.
    """
    radius_km = EARTH_EQUATORIAL_RADIUS_KM + float(altitude_km)
    if not math.isfinite(radius_km) or radius_km <= 0.0:
        raise ValueError(f'altitude_km: orbit radius must be > 0, got {radius_km} km')
    return math.sqrt(MU_EARTH_KM3_S2 / radius_km ** 3)


@dataclass(frozen=True)
class Scaling:
    """SI <-> nondimensional conversion for one formation on one orbit.

    Parameters
    ----------
    masses_kg : sequence of float
        The three satellite masses, kg.
    altitude_km : float
        Altitude of the centre-of-mass orbit, km.
    reference_length_m : float
        Reference (fully deployed) tether length ``L``, m.
    """

    masses_kg: tuple[float, float, float]
    altitude_km: float
    reference_length_m: float

    def __post_init__(self) -> None:
        masses = np.asarray(self.masses_kg, dtype=float)
        if masses.shape != (3,) or not np.all(np.isfinite(masses)) or np.any(masses <= 0.0):
            raise ValueError(f'masses_kg: need three finite masses > 0, got {self.masses_kg}')
        if not math.isfinite(self.reference_length_m) or self.reference_length_m <= 0.0:
            raise ValueError(
                f'reference_length_m: must be finite and > 0, got {self.reference_length_m}')
        orbit_rate(self.altitude_km)
        object.__setattr__(self, 'masses_kg', tuple(float(v) for v in masses))

    @classmethod
    def create(cls, masses_kg: Sequence[float], altitude_km: float,
               reference_length_m: float) -> 'Scaling':
        """Build a scaling from plain numbers (validated)."""
        return cls(tuple(masses_kg), float(altitude_km), float(reference_length_m))

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> 'Scaling':
        """Build from the formation parameters: masses_kg, altitude_km, reference_length_m.

        The nodes' parameter values and the ``parameters`` of a plan.json both hold them.
        """
        return cls.create(values['masses_kg'], values['altitude_km'],
                          values['reference_length_m'])

    @cached_property
    def rate(self) -> float:
        """Orbit rate ``w``, rad/s."""
        return orbit_rate(self.altitude_km)

    @cached_property
    def total_mass(self) -> float:
        """Total mass ``m``, kg."""
        return float(sum(self.masses_kg))

    @cached_property
    def orbit_period_s(self) -> float:
        """One orbit (``tau = 2 pi``), s."""
        return 2.0 * math.pi / self.rate

    @cached_property
    def tension_unit_n(self) -> float:
        """One nondimensional tension, N (``m w^2 L``)."""
        return self.total_mass * self.rate ** 2 * self.reference_length_m

    @cached_property
    def length_rate_unit_m_s(self) -> float:
        """One nondimensional length rate, m/s (``w L``)."""
        return self.rate * self.reference_length_m

    # Time -----------------------------------------------------------------------------
    def to_seconds(self, tau: float | np.ndarray) -> float | np.ndarray:
        """Nondimensional time to seconds."""
        return tau / self.rate

    def to_tau(self, seconds: float | np.ndarray) -> float | np.ndarray:
        """Seconds to nondimensional time."""
        return seconds * self.rate

    # Lengths and their rates --------------------------------------------------------
    def to_metres(self, lam: float | np.ndarray) -> float | np.ndarray:
        """Nondimensional length to metres."""
        return lam * self.reference_length_m

    def to_lambda(self, metres: float | np.ndarray) -> float | np.ndarray:
        """Metres to nondimensional length."""
        return metres / self.reference_length_m

    def to_metres_per_second(self, dlam: float | np.ndarray) -> float | np.ndarray:
        """Nondimensional length rate to m/s."""
        return dlam * self.length_rate_unit_m_s

    def to_lambda_rate(self, m_s: float | np.ndarray) -> float | np.ndarray:
        """Length rate in m/s to nondimensional."""
        return m_s / self.length_rate_unit_m_s

    # Angle rates and tensions -------------------------------------------------------
    def to_rad_per_second(self, dtheta: float | np.ndarray) -> float | np.ndarray:
        """Nondimensional angle rate (per unit tau) to rad/s."""
        return dtheta * self.rate

    def to_theta_rate(self, rad_s: float | np.ndarray) -> float | np.ndarray:
        """Angle rate in rad/s to nondimensional."""
        return rad_s / self.rate

    def to_newtons(self, u: float | np.ndarray) -> float | np.ndarray:
        """Nondimensional tension to newtons."""
        return u * self.tension_unit_n

    def to_u(self, newtons: float | np.ndarray) -> float | np.ndarray:
        """Tension in newtons to nondimensional."""
        return newtons / self.tension_unit_n
