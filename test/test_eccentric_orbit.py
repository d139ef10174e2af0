"""The eccentric reference orbit of the simulated world, against independent computations.

- ``e = 0`` is the circular model bit for bit: the orbit model's equations, and the
  simulated world's integrator (which is then the circular one itself).
- The true anomaly the world carries as a state follows Kepler's equation, solved here by
  Newton's method (tolerance 1e-9 rad: the integrator runs at rel_tol 1e-12 over one orbit).
- Three point masses propagated in the inertial frame under full two-body gravity (SciPy's
  DOP853, written here with nothing of the package but the start state and the held
  tensions), seen from the orbital frame of their centre of mass, converge to the model.
  The model linearises gravity about the centre of mass: the first neglected term is of
  relative size L/a, so every difference is ``C L/a`` with ``C`` set by how sensitive
  the motion is (bounds below: 1.5 times the largest ``C`` measured). That alone would not
  tell a small model error from the linearisation; the proof is that the differences
  shrink in proportion to L/a (L = 500 m and 50 m on a = 7000 km: the ratio within 10 %
  of 10), while a wrong model (the circular one on the ellipse) leaves a difference that
  does not shrink. The inertial integration's own error (rtol 1e-13 on positions of order
  a) is below 1e-8 L, far under the differences measured.
"""

from __future__ import annotations

import math

from kepler import kepler_true_anomaly
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from tether_formation.control.control_law import TensionLaw
from tether_formation.dynamics.integrator import (
    HeldTensionIntegrator, OrbitIntegrator, world_integrator,
)
from tether_formation.dynamics.model import FormationModel, OrbitModel

MASSES = (100.0, 150.0, 80.0)
SEMI_MAJOR_AXIS_M = 7.0e6
LONG, SHORT = 500.0, 50.0  # tether reference lengths, m
# theta_1 = 0.4 rad, equilateral, 2 rev/orbit, lengths L at rest.
X0 = np.array([0.4, 0.4 + 2.0 * math.pi / 3.0, 1.0, 1.0, 2.0, 2.0, 0.0, 0.0])
# One orbit in units of 1 / mean motion, tensions held over each hundredth.
TIMES = np.linspace(0.0, 2.0 * math.pi, 101)


def _fractions() -> np.ndarray:
    m = np.asarray(MASSES)
    return m / m.sum()


@pytest.fixture(scope='module')
def formation() -> FormationModel:
    return FormationModel.from_masses(MASSES)


@pytest.fixture(scope='module')
def held(formation) -> np.ndarray:
    """Return the equilibrium tensions of the start (all > 0: the formation is taut)."""
    u = np.asarray(formation.equilibrium_tensions(X0)[0]).ravel()
    assert np.all(u > 0.3)
    return u


def test_the_orbit_model_at_zero_eccentricity_is_the_circular_model_bit_for_bit(formation):
    orbit = OrbitModel(formation, 0.0)
    rng = np.random.default_rng(4)
    for _ in range(50):
        x = np.r_[X0[:2] + rng.standard_normal(2), 1.0 + 0.3 * rng.random(2),
                  rng.standard_normal(4), 10.0 * rng.standard_normal()]
        u = rng.random(3)
        xdot = orbit.xdot(x, u)
        assert np.array_equal(xdot[:8], formation.xdot(x[:8], u))
        assert xdot[8] == 1.0
    with pytest.raises(ValueError, match='eccentricity'):
        OrbitModel(formation, 1.0)


def test_a_circular_world_is_the_models_integrator_bit_for_bit(formation, held):
    world = world_integrator(formation, 0.0, math.radians(30.0))
    assert type(world) is HeldTensionIntegrator
    plain = HeldTensionIntegrator(formation)
    a = b = X0
    for _ in range(50):
        a, b = world.step(a, held, 0.05), plain.step(b, held, 0.05)
        assert np.array_equal(a, b)
    assert isinstance(world_integrator(formation, 0.1), OrbitIntegrator)


def _wrapped(angle):
    return (np.asarray(angle) + math.pi) % (2.0 * math.pi) - math.pi


@pytest.mark.parametrize('e, nu0_deg', [(0.1, 0.0), (0.1, 135.0), (0.4, 250.0)])
def test_the_true_anomaly_follows_keplers_equation(formation, held, e, nu0_deg):
    world = OrbitIntegrator(OrbitModel(formation, e), 1e-12, 1e-14, math.radians(nu0_deg))
    x, tau = X0, 0.0
    for k in range(1, 8):
        dt = 0.9 * k / 7.0
        x, tau = world.step(x, held, dt), tau + dt
        expected = kepler_true_anomaly(e, math.radians(nu0_deg), tau)
        assert abs(_wrapped(world.true_anomaly - expected)) < 1e-9
    # The state is carried on: a failing step leaves the true anomaly where it was.
    before = world.true_anomaly
    with pytest.raises(RuntimeError):
        world.step(np.r_[X0[:7], math.inf], held, 0.1)
    assert world.true_anomaly == before


# ------------------------------------------------------------------ the inertial check
def _relative_start(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of the masses about their centre of mass (units L, L n)."""
    mu1, mu2, mu3 = _fractions()
    a, da = [], []
    for j in range(2):
        e_r = np.array([math.cos(x[j]), math.sin(x[j])])
        e_t = np.array([-e_r[1], e_r[0]])
        a.append(x[2 + j] * e_r)
        da.append(x[6 + j] * e_r + x[2 + j] * x[4 + j] * e_t)

    def place(a1, a2):
        return np.array([-(mu2 + mu3) * a1 - mu3 * a2, mu1 * a1 - mu3 * a2,
                         mu1 * a1 + (mu1 + mu2) * a2])

    return place(*a), place(*da)


def _inertial_flight(x0, tensions, e, nu0, eps, times):
    """Fly three point masses about the Earth; return the model's 8 coordinates at times.

    Units: the semi-major axis a, and 1 / n (mu_earth = 1); ``eps = L / a``. The tension
    ``tensions[k]`` (m n^2 L) is held from ``times[k]`` to ``times[k + 1]`` and
    accelerates mass j by ``u eps / mu_j`` along its tethers.
    """
    mu = _fractions()
    p = 1.0 - e * e
    radius = p / (1.0 + e * math.cos(nu0))
    e_r = np.array([math.cos(nu0), math.sin(nu0)])
    e_t = np.array([-e_r[1], e_r[0]])
    centre_v = np.array([-math.sin(nu0), e + math.cos(nu0)]) / math.sqrt(p)
    rate = math.sqrt(p) / radius ** 2
    r, v = _relative_start(x0)
    y = []
    for j in range(3):
        rel = eps * (r[j, 0] * e_r + r[j, 1] * e_t)
        rel_v = eps * (v[j, 0] * e_r + v[j, 1] * e_t) + rate * np.array([-rel[1], rel[0]])
        y += [*(radius * e_r + rel), *(centre_v + rel_v)]
    pairs = ((0, 1), (1, 2), (2, 0))

    def rhs(_, y, u):
        pos, vel = y.reshape(3, 4)[:, :2], y.reshape(3, 4)[:, 2:]
        acc = -pos / np.linalg.norm(pos, axis=1)[:, None] ** 3
        for k, (a, b) in enumerate(pairs):
            unit = (pos[b] - pos[a]) / np.linalg.norm(pos[b] - pos[a])
            acc[a] += u[k] * eps / mu[a] * unit
            acc[b] -= u[k] * eps / mu[b] * unit
        return np.hstack([vel, acc]).ravel()

    states = [np.array(y)]
    for k, u in enumerate(tensions):
        sol = solve_ivp(rhs, (times[k], times[k + 1]), states[-1], method='DOP853',
                        rtol=1e-13, atol=1e-15, args=(u,))
        assert sol.success
        states.append(sol.y[:, -1])
    out = np.empty((8, len(times)))
    for i, y in enumerate(states):
        pos, vel = y.reshape(3, 4)[:, :2], y.reshape(3, 4)[:, 2:]
        centre, centre_v = mu @ pos, mu @ vel
        e_r = centre / np.linalg.norm(centre)
        e_t = np.array([-e_r[1], e_r[0]])
        turn = (centre[0] * centre_v[1] - centre[1] * centre_v[0]) / (centre @ centre)
        for j, (a, b) in enumerate(pairs[:2]):
            d = pos[b] - pos[a]
            dd = vel[b] - vel[a] - turn * np.array([-d[1], d[0]])  # seen from the frame
            dx, dy = d @ e_r / eps, d @ e_t / eps
            vx, vy = dd @ e_r / eps, dd @ e_t / eps
            length = math.hypot(dx, dy)
            out[j, i] = math.atan2(dy, dx)
            out[2 + j, i] = length
            out[4 + j, i] = (dx * vy - dy * vx) / length ** 2
            out[6 + j, i] = (dx * vx + dy * vy) / length
    return out


def _model_flight(integrator, x0, times, law=None, held=None):
    """Fly the model's world; tensions from ``law`` each period, or ``held`` throughout."""
    states, tensions = [x0], []
    lam_c = np.array([1.0, 1.0, 1.0])
    for k in range(1, len(times)):
        u = held if law is None else law.evaluate(states[-1], lam_c).tensions
        tensions.append(u)
        states.append(integrator.step(states[-1], u, times[k] - times[k - 1]))
    return np.array(states).T, tensions


def _differences(model_states, inertial_states):
    d = model_states - inertial_states
    d[:2] = _wrapped(d[:2])
    return np.abs(d).max(axis=1)


def _converges(formation, e, nu0_deg, law=None, held=None, world=None):
    """Fly both; the largest differences / (L / a) at L = 500 m, and their ratio to 50 m's.

    A ratio of 1: the differences are proportional to L / a. Of 0.1: they do not shrink.
    """
    nu0 = math.radians(nu0_deg)
    world = world or world_integrator(formation, e, nu0, 1e-12, 1e-14)
    states, tensions = _model_flight(world, X0, TIMES, law, held)
    scaled = []
    for size in (LONG, SHORT):
        eps = size / SEMI_MAJOR_AXIS_M
        flown = _inertial_flight(X0, tensions, e, nu0, eps, TIMES)
        scaled.append(_differences(states, flown) / eps)
    return states, tensions, scaled[0], scaled[0] / scaled[1]


@pytest.mark.parametrize('e, nu0_deg', [(0.0, 0.0), (0.1, 0.0), (0.1, 120.0), (0.1, 240.0)])
def test_the_model_is_the_limit_of_point_masses_in_full_gravity(formation, e, nu0_deg):
    """Station keeping (Eq. 22, soft gains) on the model; the same held tensions inertially.

    Measured C up to 2.2 (angles, lengths) and 8.2 (rates); the ratio is 1 to 3 digits.
    """
    law = TensionLaw(formation, 4.0, 4.0)
    law.set_limits(0.05, 10.0)
    states, tensions, scaled, ratio = _converges(formation, e, nu0_deg, law=law)
    assert np.all(scaled <= [3.5, 3.5, 3.5, 3.5, 12.5, 12.5, 12.5, 12.5]), scaled
    np.testing.assert_allclose(ratio, 1.0, rtol=0.05)
    # The formation turned about twice, kept its lengths within 10 % and every tether taut.
    assert abs(states[0, -1] - X0[0]) > 3.5 * math.pi
    assert np.all(np.abs(states[2:4] - 1.0) < 0.1)
    assert np.min(tensions) >= 0.05


def test_constant_tensions_converge_too(formation, held):
    """The start's equilibrium tensions held for an orbit: lengths swing from 0.2 L to 6 L.

    The motion is far more sensitive (measured C up to 103), the convergence as clean.
    """
    states, _, scaled, ratio = _converges(formation, 0.1, 0.0, held=held)
    assert np.all(scaled <= 160.0), scaled
    np.testing.assert_allclose(ratio, 1.0, rtol=0.05)
    assert states[2:4].min() > 0.15


def test_the_circular_model_on_the_ellipse_does_not_converge(formation, held):
    """The check can fail: the wrong frame leaves a difference that does not shrink with L."""
    wrong = HeldTensionIntegrator(formation, 1e-12, 1e-14)
    law = TensionLaw(formation, 4.0, 4.0)
    law.set_limits(0.05, 10.0)
    _, _, scaled, ratio = _converges(formation, 0.1, 0.0, law=law, world=wrong)
    np.testing.assert_allclose(ratio, SHORT / LONG, rtol=0.05)
    assert np.all(scaled > 100.0), scaled
