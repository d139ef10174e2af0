"""Our integrator against SciPy, and the closed loop of Eq. 22 against its linearisation."""

from __future__ import annotations

import math
import os
import time

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from tether_formation.control.control_law import SingularGeometryError, TensionLaw
from tether_formation.dynamics.compiled import CompiledFunction, KEEP_RECENT_S, prune_cache
from tether_formation.dynamics.integrator import HeldTensionIntegrator, WorldIntegrator
from tether_formation.dynamics.model import FormationModel, mass_fractions, model_world
from tether_formation.dynamics.scaling import Scaling
from tether_formation.dynamics.state import state_from_boundary


def test_held_tension_step_matches_dop853(model):
    integ = HeldTensionIntegrator(model, rel_tol=1e-11, abs_tol=1e-13)
    x = state_from_boundary([-110.0, 3.0, 2.0, 0.7, 0.9, 0.05, -0.02], 0.3)
    u = np.array([0.9, 0.4, 0.7])
    dt = 0.05
    for _ in range(20):
        ref = solve_ivp(lambda _, y: model.xdot(y, u), (0.0, dt), x, method='DOP853',
                        rtol=1e-13, atol=1e-14).y[:, -1]
        x = integ.step(x, u, dt)
        np.testing.assert_allclose(x, ref, rtol=0, atol=1e-9)
        ref_next = ref
    lam, dlam = model.length_state(ref_next)
    _, lam_obs, dlam_obs = integ.step_observed(ref_next, u, 0.0)
    np.testing.assert_allclose(lam_obs, lam, atol=1e-15)


def test_world_integrator_is_the_integrator_of_the_worlds_own_model():
    """Masses, tension gains and biases as numbers: each world against its own model.

    A world of other masses is that model's integrator; a world whose total differs by
    a factor flies tensions in the other unit, so its gain is the ratio of the totals;
    a bias adds to the tension held.
    """
    nominal = FormationModel.from_masses((100.0, 100.0, 100.0))
    world = WorldIntegrator(nominal)
    x = state_from_boundary([-110.0, 3.0, 2.0, 0.7, 0.9, 0.05, -0.02], 0.3)
    u = np.array([0.9, 0.4, 0.7])
    own = HeldTensionIntegrator(nominal)
    np.testing.assert_allclose(world.step(x, u, 0.05), own.step(x, u, 0.05), atol=1e-14)
    masses = (105.0, 100.0, 95.0)
    other = HeldTensionIntegrator(FormationModel.from_masses(masses))
    world.world = model_world(mass_fractions(masses))
    np.testing.assert_allclose(world.step(x, u, 0.05), other.step(x, u, 0.05), atol=1e-13)
    # The same masses, twice as heavy: tensions in units of 300 kg act as half as much.
    world.world = np.concatenate([mass_fractions(masses), np.full(3, 0.5), np.zeros(3)])
    np.testing.assert_allclose(world.step(x, u, 0.05), other.step(x, 0.5 * u, 0.05),
                               atol=1e-13)
    bias = np.array([0.01, -0.02, 0.03])
    world.world = np.concatenate([mass_fractions(masses), np.ones(3), bias])
    np.testing.assert_allclose(world.step(x, u, 0.05), other.step(x, u + bias, 0.05),
                               atol=1e-13)


def test_compiled_and_casadi_evaluations_agree(model):
    law = TensionLaw(model)
    fast = law._law
    plain = CompiledFunction(fast.function, compile_c=False)
    x = state_from_boundary([-95.0, 1.0, 4.0, 0.4, 1.1, 0.2, 0.1], 2.0)
    args = (x, [0.5, 1.0, 0.9], law.k1, law.k2, 0.0, 5.0)
    for a, b in zip(fast(*args), plain(*args)):
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-14)


def test_the_library_cache_drops_the_least_recently_used_beyond_its_limit(tmp_path):
    now = time.time()
    # Ages in units of the time a library in use is kept whatever the count.
    ages = {'a': 50.0, 'b': 40.0, 'c': 30.0, 'd': 2.0, 'e': 0.5, 'f': 0.1}
    for name, age in ages.items():
        path = tmp_path / f'{name}.so'
        path.write_bytes(b'')
        os.utime(path, (now - KEEP_RECENT_S * age, now - KEEP_RECENT_S * age))
    (tmp_path / 'g.so.123.tmp').write_bytes(b'')  # a compile under way: not a library
    removed = prune_cache(str(tmp_path), limit=2)
    # Beyond the two most recent, the ones unused for a while go: a library used just
    # now may be loading in another process, whatever the count.
    assert sorted(os.path.basename(p) for p in removed) == ['a.so', 'b.so', 'c.so', 'd.so']
    assert sorted(os.listdir(tmp_path)) == ['e.so', 'f.so', 'g.so.123.tmp']
    assert prune_cache(str(tmp_path / 'missing')) == []


def test_law_clips_to_limits_and_reports_saturation(model):
    law = TensionLaw(model, u_min=0.01, u_max=2.0)
    x = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0])
    out = law.evaluate(x, np.array([0.5, 1.0, 1.5]))  # far too long, right, too short
    assert out.tensions[0] == 2.0 and out.saturated[0]
    assert out.tensions[2] == 0.01 and out.saturated[2]
    assert out.unclipped[0] > 2.0 and out.unclipped[2] < 0.01
    # Unsaturated tether: exactly Eq. 22.
    assert out.tensions[1] == pytest.approx(out.u0[1])


def test_inverse_law_reproduces_tensions(model):
    law = TensionLaw(model)
    x = state_from_boundary([-130.0, 2.0, 2.5, 0.8, 0.9, 0.1, -0.1], 0.2)
    u = np.array([0.3, 1.2, 0.6])
    lam_c = law.commanded_lengths(x, u)
    np.testing.assert_allclose(law.evaluate(x, lam_c).unclipped, u, atol=1e-12)


def test_singular_triangle_is_refused(model):
    law = TensionLaw(model)
    flat = state_from_boundary([-1e-7, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0])
    with pytest.raises(SingularGeometryError, match='degenerated'):
        law.equilibrium(flat)
    with pytest.raises(SingularGeometryError):
        law.evaluate(flat, np.ones(3))


def test_gains_and_limits_are_validated():
    law = TensionLaw(FormationModel([1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match='k1'):
        law.set_gains(-1.0, 10.0)
    with pytest.raises(ValueError, match='k2'):
        law.set_gains(100.0, float('nan'))
    with pytest.raises(ValueError, match='u_max'):
        law.set_limits(1.0, 0.5)


def test_perturbed_length_returns_to_command():
    """Sampled closed loop (1 s period at 500 km) against the linearised continuous loop.

    For small errors e = Lambda - Lambda_c the law gives e'' = A (k1 e + k2 e'), with A the
    tension map at the equilibrium (negative definite: tension shortens a tether); its matrix
    exponential predicts e(tau). The 1 s zero-order hold (1.1e-3 in tau) and the second-order
    terms leave agreement to a few %.
    """
    model = FormationModel([1.0, 1.0, 1.0])
    scaling = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
    law = TensionLaw(model, 100.0, 10.0)
    integ = HeldTensionIntegrator(model)
    lam_c = np.ones(3)
    x = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0])
    # Lengthen tether 1 by 1e-3 L (tether 3 changes with it).
    x[2] += 1e-3
    lam0, dlam0 = model.length_state(x)
    e0 = np.concatenate([lam0 - lam_c, dlam0])
    a_mat = np.asarray(model.tension_map(x)[0])
    k1, k2 = 100.0, 10.0
    system = np.block([[np.zeros((3, 3)), np.eye(3)], [k1 * a_mat, k2 * a_mat]])
    dt = scaling.to_tau(1.0)
    checkpoints = {int(round(t / dt)): t for t in (0.05, 0.1, 0.2, 0.5)}
    steps = int(round(1.0 / dt))
    # The unperturbed formation flown alongside: the zero-order hold alone leaves an error
    # floor (u0 changes as the triangle turns during a period), common to both runs.
    base = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0])
    for k in range(1, steps + 1):
        x = integ.step(x, law.evaluate(x, lam_c).tensions, dt)
        base = integ.step(base, law.evaluate(base, lam_c).tensions, dt)
        if k in checkpoints:
            lam, dlam = model.length_state(x)
            predicted = expm(system * k * dt) @ e0
            err = lam - lam_c
            np.testing.assert_allclose(err, predicted[:3], atol=0.05 * abs(e0[0]))
    # Slowest mode about exp(-11.5 tau): after tau = 1 the perturbation has decayed to
    # ~1e-8, so the two runs agree to that, and both sit on the hold floor (< 1e-5 L).
    slowest = np.max(np.linalg.eigvals(system).real)
    gap = np.abs(model.length_state(x)[0] - model.length_state(base)[0])
    assert np.all(gap < 1e-3 * math.exp(slowest * 1.0) * 10.0), gap
    assert np.all(np.abs(model.length_state(x)[0] - lam_c) < 1e-5)
