"""The three-dimensional world of elastic lines against closed forms and integrals.

Hill's solution of a free mass, in and out of the orbital plane; the Jacobi integral of
a formation whose lines stretch and go slack; the axial frequency of a stretched line
from the linearised equations; the planar model's geometry lifted into three dimensions.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.spatial import spatial_state, SpatialFormation
from tether_formation.dynamics.spatial_integrator import SpatialIntegrator

NO_LINES = np.zeros(0)


def hill_free_motion(r0: np.ndarray, v0: np.ndarray, t: float) -> np.ndarray:
    """Clohessy-Wiltshire solution (unit mean motion), x radial, y along track."""
    x0, y0, z0 = r0
    dx0, dy0, dz0 = v0
    s, c = math.sin(t), math.cos(t)
    x = (4.0 - 3.0 * c) * x0 + s * dx0 + 2.0 * (1.0 - c) * dy0
    y = 6.0 * (s - t) * x0 + y0 - 2.0 * (1.0 - c) * dx0 + (4.0 * s - 3.0 * t) * dy0
    z = z0 * c + dz0 * s
    dx = 3.0 * s * x0 + c * dx0 + 2.0 * s * dy0
    dy = 6.0 * (c - 1.0) * x0 - 2.0 * s * dx0 + (4.0 * c - 3.0) * dy0
    dz = -z0 * s + dz0 * c
    return np.array([x, y, z, dx, dy, dz])


def test_a_free_mass_follows_hills_solution_in_and_out_of_the_plane():
    world = SpatialFormation([1.0], [])
    stepper = SpatialIntegrator(world)
    r0, v0 = np.array([0.01, -0.02, 0.03]), np.array([0.002, -0.001, 0.004])
    times = np.linspace(0.0, 2.0 * math.pi, 9)
    states, _ = stepper.trajectory(np.concatenate([r0, v0]), NO_LINES, NO_LINES,
                                   NO_LINES, times)
    expected = np.array([hill_free_motion(r0, v0, t) for t in times])
    # CVODES at its default relative tolerance of 1e-10, over an orbit.
    np.testing.assert_allclose(states, expected, rtol=0.0, atol=2e-9)


def _formation_at_2_rev_per_orbit(model: FormationModel) -> np.ndarray:
    spin = 2.0  # rad per tau: 2 turns in an orbit of 2 pi
    x = np.array([0.3, 0.3 + 2.0 * math.pi / 3.0, 1.0, 1.0, spin, spin, 0.0, 0.0])
    return spatial_state(model, x, offsets=(0.02, -0.01, 0.0),
                         offset_rates=(0.0, 0.01, -0.005))


def test_the_jacobi_integral_holds_while_lines_stretch_and_go_slack():
    model = FormationModel.from_masses([105.0, 100.0, 95.0])
    world = SpatialFormation.triangle([105.0, 100.0, 95.0])
    x0 = _formation_at_2_rev_per_orbit(model)
    lengths = np.asarray(world.lengths(x0)[0]).ravel()
    # Lines 1 and 2 start stretched; line 3 starts slack by 1e-3 and pulls when taut.
    rest = lengths * np.array([1.0 - 2e-3, 1.0 - 1e-3, 1.0 + 1e-3])
    p = world.parameters(stiffness=[400.0, 300.0, 500.0])
    stepper = SpatialIntegrator(world, rel_tol=1e-11, abs_tol=1e-13)
    times = np.linspace(0.0, 2.0 * math.pi, 201)
    states, _ = stepper.trajectory(x0, rest, np.zeros(3), p, times)
    u = np.concatenate([rest, np.zeros(3)])
    jacobi = np.array([float(world.jacobi(x, u, p)) for x in states])
    tensions = np.array([np.asarray(world.tensions(x, u, p)).ravel() for x in states])
    # The motion did stretch and slacken the lines (otherwise the check is idle).
    assert np.all(tensions.max(axis=0) > 0.1) and np.any(tensions == 0.0)
    # Within 1e-7 of it (the slack-taut kinks cost BDF some of its order); the strain
    # energy alone is some 1e-3 of it.
    assert np.ptp(jacobi) < 1e-7 * np.max(np.abs(jacobi))


def test_damping_only_takes_energy_out():
    model = FormationModel.from_masses([100.0, 100.0, 100.0])
    world = SpatialFormation.triangle([100.0, 100.0, 100.0])
    x0 = _formation_at_2_rev_per_orbit(model)
    rest = np.asarray(world.lengths(x0)[0]).ravel() * (1.0 - 2e-3)
    p = world.parameters(stiffness=400.0, damping=2.0)
    stepper = SpatialIntegrator(world)
    states, _ = stepper.trajectory(x0, rest, np.zeros(3), p, np.linspace(0.0, 1.0, 51))
    u = np.concatenate([rest, np.zeros(3)])
    jacobi = np.array([float(world.jacobi(x, u, p)) for x in states])
    assert np.all(np.diff(jacobi) <= 1e-12) and jacobi[-1] < jacobi[0] - 1e-6


@pytest.mark.parametrize('stiffness', [5.0, 2000.0])
def test_a_radial_line_rings_as_the_linearised_equations_say(stiffness):
    """Two equal masses on the radial axis, the line holding the gravity gradient.

    About the equilibrium, with ``a = k / mu_r - 3`` (``k = kappa / l0`` the line's
    spring rate, ``mu_r`` the reduced mass), the relative motion obeys
    ``dx'' - 2 dy' + a dx = 0`` and ``dy'' + 2 dx' + 3 dy = 0`` (the tension's turn gives
    the lateral ``T0 / (mu_r l) = 3``): two modes with
    ``w^4 - (a + 7) w^2 + 3 a = 0``. The flight of a small axial stretch against it.
    """
    world = SpatialFormation([1.0, 1.0], [(0, 1)])
    reduced = 0.25
    separation = 1.0
    tension = 3.0 * separation * reduced  # the relative motion's equilibrium
    rest = separation * stiffness / (stiffness + tension)
    a = stiffness / rest / reduced - 3.0
    linear = np.array([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0],
                       [-a, 0.0, 0.0, 2.0], [0.0, -3.0, -2.0, 0.0]])
    disc = math.sqrt((a + 7.0) ** 2 - 12.0 * a)
    omegas = np.sqrt([0.5 * ((a + 7.0) - disc), 0.5 * ((a + 7.0) + disc)])
    np.testing.assert_allclose(np.sort(np.abs(np.linalg.eigvals(linear).imag))[::2], omegas,
                               rtol=1e-12)
    amplitude = 1e-5 * separation
    x0 = np.zeros(12)
    x0[0], x0[3] = -0.5 * (separation + amplitude), 0.5 * (separation + amplitude)
    times = np.linspace(0.0, 20.0 * 2.0 * math.pi / omegas[1], 201)
    states, _ = SpatialIntegrator(world).trajectory(
        x0, np.array([rest]), np.zeros(1), world.parameters(stiffness), times)
    flown = np.column_stack([states[:, 3] - states[:, 0] - separation,
                             states[:, 4] - states[:, 1]])
    start = np.array([amplitude, 0.0, 0.0, 0.0])
    expected = np.array([(expm(linear * t) @ start)[:2] for t in times])
    # Twenty periods of the fast mode: a frequency off by 1e-3 would leave 0.13 of the
    # amplitude; the nonlinear terms are of order the amplitude itself (1e-5).
    np.testing.assert_allclose(flown, expected, rtol=0.0, atol=1e-3 * amplitude)


def test_the_lifted_planar_state_has_the_models_lengths_and_centre_of_mass():
    model = FormationModel.from_masses([105.0, 100.0, 95.0])
    world = SpatialFormation.triangle([105.0, 100.0, 95.0])
    x = np.array([0.4, 2.6, 0.7, 1.2, 1.5, -0.5, 0.1, -0.2])
    lifted = spatial_state(model, x)
    lam, dlam = (np.asarray(v).ravel() for v in model.lengths(x))
    length, rate = (np.asarray(v).ravel() for v in world.lengths(lifted))
    np.testing.assert_allclose(length, lam, rtol=1e-13)
    np.testing.assert_allclose(rate, dlam, rtol=1e-12, atol=1e-14)
    positions = lifted[:9].reshape(3, 3)
    np.testing.assert_allclose(world.mu @ positions, 0.0, atol=1e-15)


def test_a_planar_flight_stays_in_the_plane():
    model = FormationModel.from_masses([100.0, 100.0, 100.0])
    world = SpatialFormation.triangle([100.0, 100.0, 100.0])
    x = np.array([0.3, 0.3 + 2.0 * math.pi / 3.0, 1.0, 1.0, 2.0, 2.0, 0.0, 0.0])
    x0 = spatial_state(model, x)
    rest = np.asarray(world.lengths(x0)[0]).ravel() * (1.0 - 1e-3)
    states, _ = SpatialIntegrator(world).trajectory(
        x0, rest, np.zeros(3), world.parameters(1000.0), np.linspace(0.0, 1.0, 11))
    # Zero up to the round-off of the integrator's linear algebra.
    assert np.max(np.abs(states[:, [2, 5, 8, 11, 14, 17]])) < 1e-18


def test_bad_worlds_are_refused_with_the_reason():
    with pytest.raises(ValueError, match='lines'):
        SpatialFormation([1.0, 1.0], [(0, 2)])
    with pytest.raises(ValueError, match='mu'):
        SpatialFormation([1.0, -1.0], [(0, 1)])
    world = SpatialFormation([1.0, 1.0], [(0, 1)])
    with pytest.raises(ValueError, match='stiffness'):
        world.parameters(0.0)
    with pytest.raises(ValueError, match='damping'):
        world.parameters(1.0, damping=math.nan)
