"""Tethers with mass: each one a chain of lumped masses joined by elastic segments.

A massless line (:mod:`.spatial`) only stretches. A tether with mass also swings
sideways, as a string does; with ``n`` elements it is ``n - 1`` beads joined by ``n``
segments of the line's stiffness, each with a ``1 / n`` share of the unstretched length.
Each bead carries ``1 / n`` of the tether's mass and each end satellite half an element
more, so that the chain's mass is the tether's. The beads are point masses of the same
world, so their motion is Hill's too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .spatial import SpatialFormation, TRIANGLE


@dataclass(frozen=True)
class LumpedTethers:
    """A formation whose tethers are chains of lumped elements.

    Attributes
    ----------
    world : SpatialFormation
        The satellites (masses 0 to S - 1), then the beads of each tether in turn.
    satellites : int
        Number of satellites ``S``.
    elements : int
        Elements per tether.
    tethers : tuple of (int, int)
        The satellites each tether joins.
    segments : tuple of tuple of int
        The world's line indices of each tether's segments, from its first end.
    """

    world: SpatialFormation
    satellites: int
    elements: int
    tethers: tuple[tuple[int, int], ...]
    segments: tuple[tuple[int, ...], ...]

    def beads(self, tether: int) -> list[int]:
        """Return the world's mass indices of a tether's beads, from its first end."""
        first = self.satellites + tether * (self.elements - 1)
        return list(range(first, first + self.elements - 1))

    def rest_lengths(self, lengths: Sequence[float]) -> np.ndarray:
        """Return the segments' unstretched lengths for the tethers' ``lengths``."""
        lengths = np.asarray(lengths, dtype=float)
        if lengths.shape != (len(self.tethers),):
            raise ValueError(f'lengths: expected {len(self.tethers)} values, got '
                             f'{lengths.size}')
        return np.repeat(lengths / self.elements, self.elements)

    def state(self, satellites: np.ndarray) -> np.ndarray:
        """Return the world's state with each tether's beads on the straight line.

        Parameters
        ----------
        satellites : numpy.ndarray
            Positions then velocities of the satellites alone (6 S), as
            :func:`.spatial.spatial_state` gives them for three.

        Returns
        -------
        numpy.ndarray
            The state of every mass, the beads spaced evenly between their tether's ends
            and moving with the straight line (6 N).
        """
        s = self.satellites
        satellites = np.asarray(satellites, dtype=float)
        if satellites.shape != (6 * s,):
            raise ValueError(f'satellites: expected {6 * s} values, got {satellites.size}')
        r, v = satellites[:3 * s].reshape(s, 3), satellites[3 * s:].reshape(s, 3)
        fractions = np.arange(1, self.elements) / self.elements
        bead_r, bead_v = [], []
        for a, b in self.tethers:
            bead_r.append(r[a] + np.outer(fractions, r[b] - r[a]))
            bead_v.append(v[a] + np.outer(fractions, v[b] - v[a]))
        positions = np.vstack([r, *bead_r])
        velocities = np.vstack([v, *bead_v])
        return np.concatenate([positions.ravel(), velocities.ravel()])


def lumped_formation(masses: Sequence[float], tether_masses: Sequence[float],
                     elements: int,
                     tethers: Sequence[tuple[int, int]] = TRIANGLE) -> LumpedTethers:
    """Build a formation whose tethers each have ``elements`` lumped elements.

    Parameters
    ----------
    masses : sequence of float
        The satellites' masses.
    tether_masses : sequence of float
        Each tether's mass, in the unit of ``masses`` (0 is allowed with one element).
    elements : int
        Elements per tether (1: a massless line, the tether's mass, if any, at its ends).
    tethers : sequence of (int, int)
        The satellites each tether joins (default: the closed triangle).

    Returns
    -------
    LumpedTethers
    """
    satellites = np.asarray(masses, dtype=float)
    tether_masses = np.asarray(tether_masses, dtype=float)
    tethers = tuple((int(a), int(b)) for a, b in tethers)
    if isinstance(elements, bool) or int(elements) != elements or elements < 1:
        raise ValueError(f'elements: need an integer >= 1, got {elements}')
    elements = int(elements)
    if tether_masses.shape != (len(tethers),) or not np.all(np.isfinite(tether_masses)) \
            or np.any(tether_masses < 0.0):
        raise ValueError(f'tether_masses: need {len(tethers)} finite values >= 0, got '
                         f'{tether_masses.tolist()}')
    if elements > 1 and np.any(tether_masses <= 0.0):
        raise ValueError('tether_masses: a tether of several elements needs a mass > 0')
    all_masses = satellites.copy()
    beads, lines, segments = [], [], []
    for k, (a, b) in enumerate(tethers):
        element = tether_masses[k] / elements
        all_masses[a] += 0.5 * element
        all_masses[b] += 0.5 * element
        first = satellites.size + k * (elements - 1)
        chain = [a, *range(first, first + elements - 1), b]
        beads.extend([element] * (elements - 1))
        segments.append(tuple(range(len(lines), len(lines) + elements)))
        lines.extend(zip(chain[:-1], chain[1:]))
    world = SpatialFormation(np.concatenate([all_masses, beads]), lines)
    return LumpedTethers(world, satellites.size, elements, tethers, tuple(segments))
