"""The elastic world: three satellites in 3-D, elastic tethers with mass, winches with limits.

A truth model a step closer to orbit than the planar rigid model the planner and the
controller use (:mod:`..dynamics.spatial`, :mod:`..dynamics.lumped_tethers`,
:mod:`..dynamics.winched_tethers`). The commanded tension of each tether goes to a
tension-controlled winch, which reels the elastic line to bring its tension to the
command; the satellites move in three dimensions. :class:`ElasticStepper` plays the part
of the rigid world's integrator for :class:`.truth_model.TruthWorld`: it keeps the full
state itself and returns the state a sensor reports in the model's coordinates:

- the lengths as the distances between the satellites (a ranging sensor's view, and what
  the model's lengths are: its geometry, the law's ``Lambda``), not the winches' paid-out
  lengths, which differ from them by the stretch;
- the angles of the tethers as seen in the orbital plane (their projection), continuous
  from one state to the next.

The settings are SI (:class:`ElasticSettings`); defaults describe a braided high-modulus
line of some 1 mm: 1e5 N of axial stiffness, 0.7 kg per km.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
import math
from typing import Sequence

import numpy as np

from ..dynamics.lumped_tethers import lumped_formation, LumpedTethers
from ..dynamics.model import FormationModel
from ..dynamics.scaling import Scaling
from ..dynamics.spatial import spatial_state, TRIANGLE
from ..dynamics.winch import WinchLimits
from ..dynamics.winched_tethers import WinchedTethers


@dataclass(frozen=True)
class ElasticSettings:
    """The elastic world in SI units.

    Attributes
    ----------
    stiffness_n : sequence of float
        Axial stiffness EA of each tether, N.
    damping_s : float
        Material damping as a retardation time: the line's damping coefficient is
        ``EA damping_s`` (N s), s.
    tether_mass_kg : sequence of float
        Mass of each tether, kg (fixed: the mass paid out is not followed).
    elements : int
        Lumped elements per tether (1: a massless line, its mass at its ends).
    max_rate_m_s, max_acceleration_m_s2 : float
        The winches' reel-rate and reel-acceleration limits.
    tension_time_s, integral_time_s, speed_time_s : float
        The winches' tension-loop time constant, its integral time and the motor's rate
        time constant, s.
    out_of_plane_m, out_of_plane_rate_m_s : sequence of float
        Each satellite's offset from the orbital plane at the start, and its rate.
    """

    stiffness_n: Sequence[float] = (1e5, 1e5, 1e5)
    damping_s: float = 0.1
    tether_mass_kg: Sequence[float] = (7.0, 7.0, 7.0)
    elements: int = 1
    max_rate_m_s: float = 10.0
    max_acceleration_m_s2: float = 0.5
    tension_time_s: float = 5.0
    integral_time_s: float = 20.0
    speed_time_s: float = 0.5
    out_of_plane_m: Sequence[float] = (0.0, 0.0, 0.0)
    out_of_plane_rate_m_s: Sequence[float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (list, tuple, np.ndarray)):
                value = tuple(float(v) for v in value)
                if len(value) != 3 or not all(math.isfinite(v) for v in value):
                    raise ValueError(f'elastic {f.name}: expected 3 finite values, got '
                                     f'{list(value)}')
                object.__setattr__(self, f.name, value)
        if any(v <= 0.0 for v in self.stiffness_n):
            raise ValueError(f'elastic stiffness_n: expected values > 0, got '
                             f'{list(self.stiffness_n)}')
        if any(v < 0.0 for v in self.tether_mass_kg):
            raise ValueError(f'elastic tether_mass_kg: expected values >= 0, got '
                             f'{list(self.tether_mass_kg)}')
        if not (math.isfinite(self.damping_s) and self.damping_s >= 0.0):
            raise ValueError(f'elastic damping_s: expected a finite value >= 0, got '
                             f'{self.damping_s}')
        if isinstance(self.elements, bool) or int(self.elements) != self.elements \
                or self.elements < 1:
            raise ValueError(f'elastic elements: expected an integer >= 1, got '
                             f'{self.elements}')
        if self.elements > 1 and any(v <= 0.0 for v in self.tether_mass_kg):
            raise ValueError('elastic tether_mass_kg: tethers of several elements need a '
                             'mass > 0 each')
        self.winch_limits(Scaling.create([1.0, 1.0, 1.0], 500.0, 1.0))  # names what is wrong

    def winch_limits(self, scaling: Scaling) -> WinchLimits:
        """Return the winches' limits, nondimensional."""
        tau = scaling.to_tau
        return WinchLimits(
            tension_time=tau(self.tension_time_s), integral_time=tau(self.integral_time_s),
            speed_time=tau(self.speed_time_s),
            max_rate=float(scaling.to_lambda_rate(self.max_rate_m_s)),
            max_acceleration=float(scaling.to_lambda(self.max_acceleration_m_s2))
            / scaling.rate ** 2)


def _wrapped(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def _sides(r: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, ...]:
    """Return the triangle's sides of satellites at ``r``, moving at ``v`` (rows).

    The vectors from each tether's first end to its second and their rates (3 x 3), and
    the sides' lengths and their rates (3).
    """
    d = np.array([r[b] - r[a] for a, b in TRIANGLE])
    dd = np.array([v[b] - v[a] for a, b in TRIANGLE])
    lengths = np.linalg.norm(d, axis=1)
    return d, dd, lengths, np.einsum('ij,ij->i', d, dd) / lengths


class ElasticStepper:
    """The elastic world as the simulator's integrator: commanded tensions in, state out.

    Parameters
    ----------
    settings : ElasticSettings
        The world (SI).
    model : FormationModel
        The simulator's own planar model (its masses are the satellites').
    masses_kg : sequence of float
        The satellites' masses, kg (the model's fractions times the total).
    scaling : Scaling
        SI to nondimensional units.
    closed : bool
        Whether tether 3 exists.
    rel_tol, abs_tol : float
        The integrator's local error tolerances.

    Attributes
    ----------
    mean_tension : numpy.ndarray
        Each winch's tension over the last period (its mean), model units; tether 3 of an
        open formation 0.
    spatial : numpy.ndarray or None
        The full state of every mass (before the first step: None).
    """

    def __init__(self, settings: ElasticSettings, model: FormationModel,
                 masses_kg: Sequence[float], scaling: Scaling, closed: bool = True,
                 rel_tol: float = 1e-10, abs_tol: float = 1e-12) -> None:
        self.settings = settings
        self.model = model
        self.scaling = scaling
        self.closed = closed
        tethers = TRIANGLE if closed else TRIANGLE[:2]
        count = len(tethers)
        self.tethers: LumpedTethers = lumped_formation(
            masses_kg, settings.tether_mass_kg[:count], settings.elements, tethers)
        self.integrator = WinchedTethers(self.tethers, rel_tol, abs_tol)
        unit = scaling.tension_unit_n
        kappa = np.repeat(np.asarray(settings.stiffness_n[:count]) / unit, settings.elements)
        self.p = self.tethers.world.parameters(
            kappa, kappa * scaling.to_tau(settings.damping_s))
        self.limits = np.array(settings.winch_limits(scaling).vector())
        self.count = count
        self.mean_tension = np.zeros(3)
        self.spatial: np.ndarray | None = None
        self.rest = self.rate = self.integral = np.zeros(count)
        self._planar: np.ndarray | None = None
        # The extremes of the flight so far (SI): see :meth:`extremes`.
        self._out_of_plane = self._strain = self._lateral = 0.0
        self._slack_periods = 0

    # ------------------------------------------------------------------ the start
    def start(self, x: np.ndarray) -> None:
        """Start from the planar state ``x``, lifted out of the plane, lines at rest.

        Each line is stretched to the model's equilibrium tension of ``x`` (what holds
        the lengths' accelerations at zero) over the distance between its ends, and paid
        out at the rate they part.
        """
        s, scaling = self.settings, self.scaling
        satellites = spatial_state(
            self.model, x, scaling.to_lambda(np.asarray(s.out_of_plane_m)),
            scaling.to_lambda_rate(np.asarray(s.out_of_plane_rate_m_s)))
        self.spatial = self.tethers.state(satellites)
        # The distances in three dimensions: off the plane a line is longer than the
        # model's length, and a stiff line turns that difference into tension.
        _, _, lam, dlam = _sides(*self.satellites())
        u0, _ = (np.asarray(v).ravel() for v in (
            self.model.equilibrium_tensions if self.closed
            else self.model.equilibrium_tensions_open)(x))
        kappa = self.p[[chain[0] for chain in self.tethers.segments]]
        tension = np.maximum(u0[:self.count], 0.0)
        self.rest = lam[:self.count] / (1.0 + tension / kappa)
        self.rate = dlam[:self.count] * self.rest / lam[:self.count]
        self.integral = np.zeros(self.count)
        self._planar = np.asarray(x, dtype=float).copy()

    # ------------------------------------------------------------------ stepping
    def step_observed(self, x: np.ndarray, u: np.ndarray,
                      dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fly one period with the tensions ``u`` commanded to the winches.

        ``x`` starts the world at the first call (:meth:`start`) and is otherwise not
        read: the world keeps its own state. Returns the planar state a sensor reports,
        the three distances between the satellites and their rates.
        """
        if self.spatial is None:
            self.start(x)
        out = self.integrator.step(self.spatial, self.rest, self.rate, self.integral,
                                   np.asarray(u, dtype=float)[:self.count], self.p,
                                   self.limits, dt)
        self.spatial, self.rest, self.rate, self.integral = (
            out.x, out.rest, out.rate, out.integral)
        self.mean_tension = np.zeros(3)
        self.mean_tension[:self.count] = out.mean_tension
        self._out_of_plane = max(self._out_of_plane, self.out_of_plane())
        self._strain = max(self._strain, float(np.max(self.stretch())))
        self._lateral = max(self._lateral, self.lateral())
        self._slack_periods += int(np.any(out.mean_tension <= 0.0))
        return self.planar_view()

    def step(self, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """Return the planar state after one period (:meth:`step_observed` alone)."""
        return self.step_observed(x, u, dt)[0]

    # ------------------------------------------------------------------ what is seen
    def satellites(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the satellites' positions and velocities (3 x 3 each, rows)."""
        n = self.tethers.world.n_masses
        r = self.spatial[:3 * n].reshape(n, 3)[:3]
        v = self.spatial[3 * n:].reshape(n, 3)[:3]
        return r, v

    def planar_view(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return the model's state as a sensor sees the world now, and the distances.

        Tether k's angle is that of its projection on the orbital plane, kept
        continuous with the last state; its length is the distance between its ends.
        """
        sides, side_rates, lengths, length_rates = _sides(*self.satellites())
        angles, angle_rates = [], []
        for k in range(2):
            (dx, dy, _), (ddx, ddy, _) = sides[k], side_rates[k]
            seen = math.atan2(dy, dx)
            previous = self._planar[k] if self._planar is not None else seen
            angles.append(previous + _wrapped(seen - previous))
            angle_rates.append(float(dx * ddy - dy * ddx) / (dx ** 2 + dy ** 2))
        # Tether 3 runs from satellite 3 to 1; the model's Lambda_3 is that distance.
        x = np.array(angles + list(lengths[:2]) + angle_rates + list(length_rates[:2]))
        self._planar = x
        return x, lengths, length_rates

    def out_of_plane(self) -> float:
        """Return the largest distance of a satellite from the orbital plane now (L)."""
        r, _ = self.satellites()
        return float(np.max(np.abs(r[:, 2])))

    def lateral(self) -> float:
        """Return the largest distance of a tether's bead from its chord now (L)."""
        n = self.tethers.world.n_masses
        r = self.spatial[:3 * n].reshape(n, 3)
        worst = 0.0
        for k, (a, b) in enumerate(self.tethers.tethers):
            chord = r[b] - r[a]
            unit = chord / np.linalg.norm(chord)
            for bead in self.tethers.beads(k):
                off = r[bead] - r[a]
                worst = max(worst, float(np.linalg.norm(off - (off @ unit) * unit)))
        return worst

    def extremes(self) -> dict[str, float]:
        """Return the flight's extremes so far, SI: what the world did that the model cannot.

        The largest out-of-plane distance of a satellite and lateral distance of a bead
        from its chord (m), the largest strain, and the periods over which a winch's
        tension was zero throughout (a slack line).
        """
        metres = float(self.scaling.to_metres(1.0))
        return {'out_of_plane_max_m': self._out_of_plane * metres,
                'lateral_max_m': self._lateral * metres,
                'strain_max': self._strain, 'slack_periods': float(self._slack_periods)}

    def stretch(self) -> np.ndarray:
        """Return each tether's strain now: distance over paid-out length, less one."""
        return _sides(*self.satellites())[2][:self.count] / self.rest - 1.0
