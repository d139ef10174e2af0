"""The formation in three dimensions: point masses in the Hill frame, elastic tethers.

A world closer to orbit than :mod:`.model`. Each satellite is a point mass with three
coordinates in the orbital frame of the centre of mass (x radial, y along the track, z
along the orbit normal), and each tether is an elastic line between two of them. While
taut a line pulls with the tension of its strain, a Kelvin-Voigt line of axial stiffness
EA and material damping C, ``T = EA eps + C eps'``; while slack it does not pull, and it
never pushes. Its unstretched length is an input: what a winch has paid out.

Units are those of :mod:`.model`: time ``tau = w t``, lengths in ``L``, masses as
fractions of the total ``m`` and forces in ``m w^2 L``. A line's stiffness is then
``kappa = EA / (m w^2 L)`` and its damping ``eta = C w / (m w^2 L)``.

Gravity is linearised about the centre of mass on its circular orbit, as in
:mod:`.model` (Hill's equations, with the out-of-plane axis):

    x'' - 2 y' - 3 x = F_x / mu,   y'' + 2 x' = F_y / mu,   z'' + z = F_z / mu.

The state is ``[r_1, ..., r_N, v_1, ..., v_N]`` (3 N positions, then 3 N velocities),
the input ``[l0_1, ..., l0_K, l0_1', ..., l0_K']`` (unstretched lengths and their
rates) and the parameters ``[kappa_1, ..., kappa_K, eta_1, ..., eta_K]``, so that one
compiled world serves every stiffness a campaign draws. Any number of masses and any
set of lines between them: the three-satellite formation is one case.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np

from .model import FormationModel, mass_fractions

# The formation's lines: tether k joins the masses of TRIANGLE[k] (tether 3 only when
# the formation is closed), as in :mod:`.model`.
TRIANGLE = ((0, 1), (1, 2), (2, 0))


def line_tension(length: ca.SX, length_rate: ca.SX, rest: ca.SX, rest_rate: ca.SX,
                 stiffness: ca.SX, damping: ca.SX) -> ca.SX:
    """Return the tension of a Kelvin-Voigt line, zero while it is slack.

    Parameters
    ----------
    length, length_rate : casadi.SX
        The distance between the line's ends and its rate.
    rest, rest_rate : casadi.SX
        The unstretched length and its rate (the winch's pay-out).
    stiffness, damping : casadi.SX
        ``kappa`` and ``eta`` (module docstring).

    Returns
    -------
    casadi.SX
        ``max(0, kappa eps + eta eps')`` while ``length > rest``, else 0, with the
        strain ``eps = (length - rest) / rest``.
    """
    strain = (length - rest) / rest
    strain_rate = (length_rate * rest - length * rest_rate) / rest ** 2
    pull = ca.fmax(0.0, stiffness * strain + damping * strain_rate)
    return ca.if_else(length > rest, pull, 0.0)


@dataclass
class SpatialFormation:
    """Symbolic three-dimensional world of point masses joined by elastic lines.

    Parameters
    ----------
    mu : sequence of float
        The masses (any unit; normalised to fractions on construction).
    lines : sequence of (int, int)
        The two masses each line joins (indices into ``mu``).

    Attributes
    ----------
    dynamics : casadi.Function
        ``(x[6N], u[2K], p[2K]) -> xdot[6N]``.
    tensions : casadi.Function
        ``(x, u, p) -> T[K]``.
    lengths : casadi.Function
        ``x -> (l[K], l'[K])``: the distances between the ends of each line, and rates.
    jacobi : casadi.Function
        ``(x, u, p) -> H``: ``sum mu_j (|v_j|^2 - 3 x_j^2 + z_j^2) / 2`` plus the strain
        energy of the taut lines, ``kappa (l - l0)^2 / (2 l0)``. Without damping and with
        the unstretched lengths held it is an integral of the motion.
    """

    mu: Sequence[float]
    lines: Sequence[tuple[int, int]]
    dynamics: ca.Function = field(init=False, repr=False)
    tensions: ca.Function = field(init=False, repr=False)
    lengths: ca.Function = field(init=False, repr=False)
    jacobi: ca.Function = field(init=False, repr=False)

    def __post_init__(self) -> None:
        masses = np.asarray(self.mu, dtype=float)
        if masses.ndim != 1 or masses.size < 1 or not np.all(np.isfinite(masses)) \
                or np.any(masses <= 0.0):
            raise ValueError(f'mu: need one or more finite masses > 0, got {list(self.mu)}')
        self.mu = masses / masses.sum()
        n = self.mu.size
        lines = [tuple(int(i) for i in line) for line in self.lines]
        for a, b in lines:
            if not (0 <= a < n and 0 <= b < n) or a == b:
                raise ValueError(f'lines: ({a}, {b}) does not join two of the {n} masses')
        self.lines = lines
        self._build()

    @classmethod
    def triangle(cls, masses: Sequence[float], closed: bool = True) -> 'SpatialFormation':
        """Return the three-satellite formation of :mod:`.model`: tethers 1, 2 (and 3)."""
        return cls(mass_fractions(masses), TRIANGLE if closed else TRIANGLE[:2])

    @property
    def n_masses(self) -> int:
        """Number of point masses."""
        return int(self.mu.size)

    @property
    def n_lines(self) -> int:
        """Number of elastic lines."""
        return len(self.lines)

    def _build(self) -> None:
        n, k = self.n_masses, self.n_lines
        x = ca.SX.sym('x', 6 * n)
        u = ca.SX.sym('u', 2 * k)
        p = ca.SX.sym('p', 2 * k)
        r = [x[3 * j:3 * j + 3] for j in range(n)]
        v = [x[3 * (n + j):3 * (n + j) + 3] for j in range(n)]
        forces = [ca.SX.zeros(3) for _ in range(n)]
        lengths, rates, tensions, strain_energy = [], [], [], 0.0
        for i, (a, b) in enumerate(self.lines):
            d, dd = r[b] - r[a], v[b] - v[a]
            length = ca.norm_2(d)
            direction = d / length
            rate = ca.dot(dd, direction)
            tension = line_tension(length, rate, u[i], u[k + i], p[i], p[k + i])
            # The line pulls each end towards the other.
            forces[a] = forces[a] + tension * direction
            forces[b] = forces[b] - tension * direction
            stretch = ca.fmax(0.0, length - u[i])
            strain_energy = strain_energy + p[i] * stretch ** 2 / (2.0 * u[i])
            lengths.append(length)
            rates.append(rate)
            tensions.append(tension)
        acc = []
        kinetic_and_field = 0.0
        for j in range(n):
            gravity = ca.vertcat(3.0 * r[j][0] + 2.0 * v[j][1], -2.0 * v[j][0], -r[j][2])
            acc.append(gravity + forces[j] / self.mu[j])
            kinetic_and_field = kinetic_and_field + self.mu[j] * 0.5 * (
                ca.dot(v[j], v[j]) - 3.0 * r[j][0] ** 2 + r[j][2] ** 2)
        xdot = ca.vertcat(*v, *acc)
        self.dynamics = ca.Function('spatial_dynamics', [x, u, p], [xdot],
                                    ['x', 'u', 'p'], ['xdot'])
        self.tensions = ca.Function('spatial_tensions', [x, u, p], [ca.vertcat(*tensions)],
                                    ['x', 'u', 'p'], ['T'])
        self.lengths = ca.Function('spatial_lengths', [x],
                                   [ca.vertcat(*lengths), ca.vertcat(*rates)],
                                   ['x'], ['l', 'dl'])
        self.jacobi = ca.Function('spatial_jacobi', [x, u, p],
                                  [kinetic_and_field + strain_energy], ['x', 'u', 'p'], ['H'])

    def parameters(self, stiffness: Sequence[float] | float,
                   damping: Sequence[float] | float = 0.0) -> np.ndarray:
        """Return the parameter vector of per-line (or common) stiffness and damping."""
        kappa = np.broadcast_to(np.asarray(stiffness, dtype=float), (self.n_lines,))
        eta = np.broadcast_to(np.asarray(damping, dtype=float), (self.n_lines,))
        if not (np.all(np.isfinite(kappa)) and np.all(kappa > 0.0)):
            raise ValueError(f'stiffness: need finite values > 0, got {kappa.tolist()}')
        if not (np.all(np.isfinite(eta)) and np.all(eta >= 0.0)):
            raise ValueError(f'damping: need finite values >= 0, got {eta.tolist()}')
        return np.concatenate([kappa, eta])


def spatial_state(model: FormationModel, x: np.ndarray,
                  offsets: Sequence[float] = (0.0, 0.0, 0.0),
                  offset_rates: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Return the spatial state of a planar state of ``model``, lifted out of the plane.

    Parameters
    ----------
    model : FormationModel
        The planar model whose masses the spatial world shares.
    x : numpy.ndarray
        The planar state (8).
    offsets, offset_rates : sequence of float
        Each satellite's out-of-plane coordinate ``z`` and its rate (L, w L).

    Returns
    -------
    numpy.ndarray
        ``[r_1, r_2, r_3, v_1, v_2, v_3]`` (18).
    """
    r, v = (np.asarray(a) for a in model.positions(np.asarray(x, dtype=float)))
    z = np.asarray(offsets, dtype=float).reshape(3, 1)
    dz = np.asarray(offset_rates, dtype=float).reshape(3, 1)
    return np.concatenate([np.hstack([r, z]).ravel(), np.hstack([v, dz]).ravel()])
