"""Tethers as chains of lumped masses: the mass bookkeeping and the first string mode."""

from __future__ import annotations

import math

import numpy as np
import pytest
from tether_formation.dynamics.lumped_tethers import lumped_formation
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.spatial import spatial_state
from tether_formation.dynamics.spatial_integrator import SpatialIntegrator


def test_the_chains_carry_the_tethers_mass_and_lie_on_the_tethers():
    masses, tether_masses = [105.0, 100.0, 95.0], [0.7, 0.5, 0.9]
    lumped = lumped_formation(masses, tether_masses, elements=4)
    world = lumped.world
    assert world.n_masses == 3 + 3 * 3 and world.n_lines == 3 * 4
    total = sum(masses) + sum(tether_masses)
    np.testing.assert_allclose(world.mu[3:6], 0.7 / 4 / total, rtol=1e-14)
    np.testing.assert_allclose(world.mu[0], (105.0 + 0.5 * (0.7 + 0.9) / 4) / total,
                               rtol=1e-14)
    model = FormationModel.from_masses(masses)
    x = np.array([0.4, 2.6, 0.7, 1.2, 1.5, -0.5, 0.1, -0.2])
    state = lumped.state(spatial_state(model, x, offsets=(0.01, 0.0, -0.02)))
    lam, dlam = (np.asarray(v).ravel() for v in model.lengths(x))
    seg, dseg = (np.asarray(v).ravel() for v in world.lengths(state))
    for k, lines in enumerate(lumped.segments):
        # Out of the plane the tethers are longer than the planar model's sides.
        assert seg[list(lines)] == pytest.approx(seg[lines[0]], rel=1e-12)
        assert sum(seg[list(lines)]) >= lam[k]
    planar = lumped.state(spatial_state(model, x))
    seg, dseg = (np.asarray(v).ravel() for v in world.lengths(planar))
    for k, lines in enumerate(lumped.segments):
        assert sum(seg[list(lines)]) == pytest.approx(lam[k], rel=1e-13)
        np.testing.assert_allclose(dseg[list(lines)], dlam[k] / 4, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(lumped.rest_lengths([1.0, 2.0, 3.0])[4:8], 0.5, rtol=1e-15)


def test_the_first_string_mode_out_of_the_plane_has_its_closed_form_frequency():
    """Beads between two satellites along the track, swinging out of the plane.

    For ``n - 1`` beads of mass ``m`` spaced ``a`` apart under a tension ``T``, between
    ends that do not move, Hill's out-of-plane term adds one to the square of each
    string frequency: ``w_1^2 = 1 + (4 T / (m a)) sin^2(pi / (2 n))``.
    """
    n = 5
    # Light beads under a small tension: the string is fast (w_1 about 4.5, so the Hill
    # term is 5 % of w_1^2) and the heavy ends drift less than 1e-6 L while it swings.
    lumped = lumped_formation([1.0, 1.0], [1e-8], elements=n, tethers=[(0, 1)])
    world = lumped.world
    # A large strain on a soft line: the ends' drift barely changes the tension.
    strain = 0.1
    spacing = 1.0 / n
    stiffness = 1e-7
    tension = stiffness * strain
    bead = world.mu[2]
    omega = math.sqrt(1.0 + 4.0 * tension / (bead * spacing) * math.sin(math.pi / (2 * n))
                      ** 2)
    satellites = np.zeros(12)
    satellites[1], satellites[4] = -0.5, 0.5
    x0 = lumped.state(satellites)
    amplitude = 1e-5 * spacing
    shape = np.sin(math.pi * np.arange(1, n) / n)
    z = [3 * j + 2 for j in lumped.beads(0)]
    x0[z] = amplitude * shape
    rest = lumped.rest_lengths([1.0 / (1.0 + strain)])
    times = np.linspace(0.0, 5.0 * 2.0 * math.pi / omega, 101)
    states, _ = SpatialIntegrator(world).trajectory(
        x0, rest, np.zeros(n), world.parameters(stiffness), times)
    expected = amplitude * np.outer(np.cos(omega * times), shape)
    # Five periods: a frequency off by 1e-3 would leave 3 % of the amplitude.
    np.testing.assert_allclose(states[:, z], expected, rtol=0.0, atol=3e-3 * amplitude)


def test_bad_chains_are_refused_with_the_reason():
    with pytest.raises(ValueError, match='elements'):
        lumped_formation([1.0, 1.0, 1.0], [1.0, 1.0, 1.0], elements=0)
    with pytest.raises(ValueError, match='tether_masses'):
        lumped_formation([1.0, 1.0, 1.0], [1.0, 1.0], elements=2)
    with pytest.raises(ValueError, match='tether_masses'):
        lumped_formation([1.0, 1.0, 1.0], [0.0, 1.0, 1.0], elements=2)
    lumped = lumped_formation([1.0, 1.0, 1.0], [0.0, 0.0, 0.0], elements=1)
    assert lumped.world.n_masses == 3 and lumped.world.n_lines == 3
    with pytest.raises(ValueError, match='satellites'):
        lumped.state(np.zeros(5))
