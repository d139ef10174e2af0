"""The plan's continuous representation, the libration feedback and the plan contract.

Independent checks: finite differences of the model for the linearisation and for the
rates of the commanded lengths, the Hermite-Simpson constraints themselves for the
representation, Eq. 22's closed-form steady length offset under a mass error for the
integral action, and a perturbed flight for the stabilisation.
"""

from __future__ import annotations

from dataclasses import replace
import math

from held_formation import hold_only, PERIOD
import numpy as np
from plan_cache import cached_plan
import pytest

from tether_formation.control import gain_schedule
from tether_formation.control.control_law import TensionLaw
from tether_formation.control.gain_schedule import (
    cached_gain_schedule, compute_gain_schedule, Linearisation, linearisation_of,
)
from tether_formation.control.law_settings import LqrWeights
from tether_formation.control.plan_contract import PlanContract
from tether_formation.control.tracking import fly, PlanTracker
from tether_formation.control.trajectory import Reference
from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.model import FormationModel
from tether_formation.planning.collocated import CollocatedPlan, sample_plan, sample_times
from tether_formation.planning.maneuvers import build_problem
from tether_formation.planning.settings import SearchSettings

MISMATCH = (105.0, 100.0, 95.0)


@pytest.fixture(scope='module')
def deploy5():
    """Deployment at 5 rev/orbit in one orbit, the reference gains and weights.

    The plan of test_replanning (shared): the nodes' search on the flights' 100 intervals.
    """
    result = cached_plan(build_problem({'maneuver': 'deploy', 'spin_rate': 5.0}),
                         SearchSettings(control_period=PERIOD))
    assert result.ok, result.message
    return result


def test_representation_meets_the_collocation_constraints(deploy5):
    """Nodes and midpoints of the solution lie on the cubic, with the model's slopes."""
    sol = deploy5.solution
    model = FormationModel.from_masses(deploy5.problem.masses)
    plan = CollocatedPlan.from_interleaved(model, sol.times, sol.states, sol.tensions)
    x, dx, u, _ = plan.evaluate(sol.times)
    np.testing.assert_allclose(x, sol.states, atol=1e-8)  # IPOPT's constraint tolerance
    np.testing.assert_allclose(u, sol.tensions, atol=1e-12)
    nodes = sol.times[0::2]
    np.testing.assert_allclose(dx[:, 0::2], model.dynamics.map(nodes.size)(
        sol.states[:, 0::2], sol.tensions[:, 0::2]), atol=1e-12)


def test_held_tensions_are_the_mean_over_each_period(deploy5):
    """The hold's tension equals the trapezoidal mean of the linear tensions (fine grid)."""
    sol = deploy5.solution
    model = FormationModel.from_masses(deploy5.problem.masses)
    plan = CollocatedPlan.from_interleaved(model, sol.times, sol.states, sol.tensions)
    t0, step = 0.3 * plan.duration, 0.05
    fine = np.linspace(t0, t0 + step, 20001)
    expected = np.trapezoid(plan.evaluate(fine)[2], fine, axis=1) / step
    np.testing.assert_allclose(plan.held_tensions(np.array([t0]), step)[:, 0], expected,
                               rtol=1e-9)


def test_commanded_rates_are_the_derivative_of_the_commanded_lengths(deploy5):
    sol = deploy5.solution
    model = FormationModel.from_masses(deploy5.problem.masses)
    law = TensionLaw(model)
    plan = CollocatedPlan.from_interleaved(model, sol.times, sol.states, sol.tensions)
    # Inside one interval, where the representation is smooth.
    t = 0.5 * (sol.times[20] + sol.times[21])
    h = 1e-6
    x, dx, u, du = plan.evaluate(np.array([t - h, t, t + h]))
    lam_c, rate = law.commanded_lengths_with_rates(x, u, dx, du)
    np.testing.assert_allclose(rate[:, 1], (lam_c[:, 2] - lam_c[:, 0]) / (2 * h), rtol=1e-6,
                               atol=1e-8)
    np.testing.assert_allclose(lam_c[:, 1], law.commanded_lengths(x[:, 1], u[:, 1]),
                               atol=1e-12)


def test_samples_lie_on_the_control_grid_and_end_at_the_plan_end():
    times = sample_times(1.0, 0.3)
    np.testing.assert_allclose(times, [0.0, 0.3, 0.6, 0.9, 1.0])
    np.testing.assert_allclose(sample_times(0.9, 0.3), [0.0, 0.3, 0.6, 0.9])


@pytest.mark.parametrize('closed', [True, False])
def test_blocked_compiled_linearisation_is_casadis_own_map(closed):
    law = TensionLaw(FormationModel.from_masses((110.0, 100.0, 90.0)), 100.0, 10.0,
                     closed=closed)
    lin = linearisation_of(law)
    assert linearisation_of(law) is lin  # kept per model and openness
    rng = np.random.default_rng(3)
    count = 150  # two full blocks of 64 and a padded one
    x = np.array([0.3, 2.3, 0.8, 1.1, 2.1, 1.9, 0.05, -0.03])[:, None] \
        + 0.1 * rng.standard_normal((8, count))
    u = 0.5 + 0.1 * rng.standard_normal((3, count))
    ours = lin.evaluate(x, u, law.k1, law.k2)
    theirs = lin.function.map(count)(x, u, law.k1, law.k2)
    for mine, o in zip(ours, theirs):
        o = np.asarray(o)
        assert mine.shape == (count, o.shape[0], o.shape[1] // count)
        for k in (0, 63, 64, 149):
            np.testing.assert_allclose(mine[k], o[:, k * mine.shape[2]:(k + 1) * mine.shape[2]],
                                       rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize('closed', [True, False])
def test_linearisation_matches_finite_differences(closed):
    model = FormationModel.from_masses((110.0, 100.0, 90.0))
    law = TensionLaw(model, 100.0, 10.0, closed=closed)
    lin = Linearisation(law)
    x = np.array([0.3, 0.3 + math.radians(115.0), 0.8, 1.1, 2.1, 1.9, 0.05, -0.03])
    u = np.array([0.7, 0.9, 0.5 if closed else 0.0])
    lam_c = law.commanded_lengths(x, u)
    a, b, g, c_len, c_rate = (m[0] for m in lin.evaluate(
        x[:, None], u[:, None], law.k1, law.k2))

    def closed_loop(xx, v=np.zeros(3)):
        return model.xdot(xx, law.evaluate(xx, lam_c).unclipped + v)

    eps = 1e-6
    a_fd = np.column_stack([(closed_loop(x + eps * e) - closed_loop(x - eps * e)) / (2 * eps)
                            for e in np.eye(8)])
    b_fd = np.column_stack([(closed_loop(x, eps * e) - closed_loop(x, -eps * e)) / (2 * eps)
                            for e in np.eye(3)])
    if not closed:
        b_fd[:, 2] = 0.0  # tether 3 is slack in an open formation
    # The closed loop's Jacobian is the model's with Eq. 22's feedback folded in.
    np.testing.assert_allclose(a + b @ g, a_fd, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(b, b_fd, rtol=1e-6, atol=1e-6)
    g_fd = np.column_stack([(law.evaluate(x + eps * e, lam_c).unclipped
                             - law.evaluate(x - eps * e, lam_c).unclipped) / (2 * eps)
                            for e in np.eye(8)])
    np.testing.assert_allclose(g, g_fd, rtol=1e-6, atol=1e-6)
    lengths = lambda xx: model.length_state(xx)[0]  # noqa: E731
    c_fd = np.column_stack([(lengths(x + eps * e) - lengths(x - eps * e)) / (2 * eps)
                            for e in np.eye(8)])
    np.testing.assert_allclose(c_len, c_fd, atol=1e-7)


def _fly(result, feedback, x0, masses=None, extra=0.0):
    """Fly a planned result with ``feedback`` from ``x0``; returns the plan and the flight."""
    model = FormationModel.from_masses(result.problem.masses)
    law = TensionLaw(model, 100.0, 10.0, 0.0, 1e3)
    plan = sample_plan(CollocatedPlan.from_interleaved(
        model, result.solution.times, result.solution.states, result.solution.tensions),
        law, PERIOD)
    tracker = PlanTracker(law, feedback)
    tracker.set_plan(0.0, plan.profile, plan.reference, PERIOD)
    world = HeldTensionIntegrator(FormationModel.from_masses(masses or result.problem.masses))
    times = np.arange(int((plan.times[-1] + extra) / PERIOD) + 1) * PERIOD
    return plan, times, fly(tracker, world, x0, times, PERIOD), tracker


def test_feedback_stabilises_a_perturbed_start_that_eq22_alone_does_not(deploy5):
    """Spin rate 2 % high and the triangle 1 deg off at the start of the deployment."""
    x0 = deploy5.sampled.states[:, 0].copy()
    x0[1] -= math.radians(1.0)
    x0[4:6] *= 1.02
    initial = deploy5.problem.end.errors(x0)  # the spin and angle conditions hold throughout
    end = {}
    for mode in ('none', 'lqr'):
        plan, times, states, _ = _fly(deploy5, mode, x0)
        errors = deploy5.problem.end.errors(states[:, -1])
        end[mode] = max(errors[k] for k in ('spin_rate_1', 'spin_rate_2'))
    start_error = max(initial['spin_rate_1'], initial['spin_rate_2'])
    assert end['lqr'] < 0.05 * start_error, end
    assert end['none'] > start_error, end


def test_integral_action_removes_the_steady_length_offset_of_a_mass_error():
    """Eq. 22 alone settles (u0_true - u0_model) / k1 off; with the integral, on target.

    The formation holds an equilateral state spinning at 3 rev/orbit for two orbits in a
    world whose masses are 105, 100, 95 kg while the law assumes 100 kg each.
    """
    model = FormationModel.from_masses((100.0, 100.0, 100.0))
    truth = FormationModel.from_masses(MISMATCH)
    x, profile, reference = hold_only(model)
    offsets = {}
    for mode in ('none', 'lqr'):
        tracker = PlanTracker(TensionLaw(model, 100.0, 10.0, 0.0, 1e3), mode)
        tracker.set_plan(0.0, profile, reference, PERIOD)
        times = np.arange(int(4.0 * math.pi / PERIOD)) * PERIOD
        states = fly(tracker, HeldTensionIntegrator(truth), x, times, PERIOD)
        last = times > times[-1] - math.pi / 3.0  # one period of the gravity gradient
        lengths = np.array([model.length_state(s)[0] for s in states[:, last].T])
        offsets[mode] = lengths.mean(axis=0) - 1.0
        if mode == 'none':
            true_law, model_law = TensionLaw(truth), TensionLaw(model)
            expected = np.mean([(true_law.equilibrium(s) - model_law.equilibrium(s)) / 100.0
                                for s in states[:, last].T], axis=0)
    np.testing.assert_allclose(offsets['none'], expected, rtol=0.05, atol=1e-5)
    assert np.max(np.abs(offsets['lqr'])) < 0.1 * np.max(np.abs(expected)), offsets


def test_a_saturated_correction_does_not_wind_up():
    """While a tension sits at its limit, the integral of the length errors is frozen."""
    model = FormationModel.from_masses((100.0, 100.0, 100.0))
    x, profile, reference = hold_only(model)
    u0 = reference.tensions[:, 0]
    tracker = PlanTracker(TensionLaw(model, 100.0, 10.0, 0.0, 0.5 * u0.min()), 'lqr')
    tracker.set_plan(0.0, profile, reference, PERIOD)
    stretched = x.copy()
    stretched[2:4] += 0.01
    for k in range(5):
        out = tracker.command(k * PERIOD, stretched)
        assert np.all(out.tensions <= 0.5 * u0.min() + 1e-15)
    assert tracker.saturated_steps == 5
    np.testing.assert_array_equal(tracker.integral, np.zeros(3))
    # Unsaturated, the error accumulates: once per period, over its length.
    tracker.law.set_limits(0.0, 1e3)
    slightly = x.copy()
    slightly[2] += 1e-5
    error = model.length_state(slightly)[0] - model.length_state(x)[0]
    for k in (5, 6, 6, 7):  # state 6 answered twice: a resend adds nothing
        assert not np.any(tracker.command(k * PERIOD, slightly).saturated)
    np.testing.assert_allclose(tracker.integral, 2 * PERIOD * error, rtol=1e-9)


def test_gain_schedule_is_continuous_into_the_hold(deploy5):
    plan = deploy5.sampled
    law = TensionLaw(FormationModel.from_masses(deploy5.problem.masses))
    schedule = compute_gain_schedule(law, plan.times, plan.states, plan.tensions,
                                     LqrWeights(), PERIOD)
    before = schedule.gains[-2]
    _, after = schedule.at(plan.times[-1] + 0.5 * PERIOD)
    assert np.max(np.abs(after - before)) < 0.02 * np.max(np.abs(before))
    assert schedule.hold_period == pytest.approx(math.pi / 5.0, rel=2 * PERIOD)


def test_gains_are_computed_once_per_plan_and_law(deploy5):
    """A validated plan flown again reuses its gains; another law or plan does not."""
    plan = deploy5.sampled
    law = TensionLaw(FormationModel.from_masses(deploy5.problem.masses))
    first = cached_gain_schedule(law, plan.reference, LqrWeights(), PERIOD)
    # plan.reference is a new Reference on the same arrays each time it is read.
    assert cached_gain_schedule(law, plan.reference, LqrWeights(), PERIOD) is first
    fresh = compute_gain_schedule(law, plan.times, plan.states, plan.tensions,
                                  LqrWeights(), PERIOD)
    np.testing.assert_array_equal(first.gains, fresh.gains)
    stiffer = TensionLaw(law.model, k1=200.0)
    other = cached_gain_schedule(stiffer, plan.reference, LqrWeights(), PERIOD)
    assert other is not first and np.max(np.abs(other.gains - first.gains)) > 0.0
    copied = Reference(plan.times.copy(), plan.states.copy(), plan.tensions.copy())
    assert cached_gain_schedule(law, copied, LqrWeights(), PERIOD) is not first


def test_a_hold_started_from_a_nearby_one_converges_to_the_same_gains(deploy5, monkeypatch):
    """The hold's periodic Riccati iteration from another plan's hold: the same fixed point.

    The reference is the cold iteration from the stage weight; a start from the hold of
    a plan whose end differs by 1e-3 rad (as a replan's does) must reach its gains to
    the iteration's own tolerance (1e-6 between periods, so some 1e-5 from the limit),
    in fewer periods.
    """
    plan = deploy5.sampled
    law = TensionLaw(FormationModel.from_masses(deploy5.problem.masses))
    sweeps = []
    recursion = gain_schedule._riccati
    monkeypatch.setattr(gain_schedule, '_riccati',
                        lambda inputs, p: sweeps.append(inputs.count) or recursion(inputs, p))
    cold = compute_gain_schedule(law, plan.times, plan.states, plan.tensions,
                                 LqrWeights(), PERIOD)
    cold_sweeps = len(sweeps)
    shifted = plan.states.copy()
    shifted[0:2] += 1e-3
    nearby = compute_gain_schedule(law, plan.times, shifted, plan.tensions, LqrWeights(),
                                   PERIOD)
    del sweeps[:]
    warm = compute_gain_schedule(law, plan.times, plan.states, plan.tensions, LqrWeights(),
                                 PERIOD, hold_start=nearby.hold_cost)
    # One sweep per hold period and one over the plan.
    assert len(sweeps) < cold_sweeps / 4, (len(sweeps), cold_sweeps)
    scale = np.max(np.abs(cold.hold_gains))
    assert np.max(np.abs(warm.hold_gains - cold.hold_gains)) < 1e-4 * scale
    assert np.max(np.abs(warm.gains - cold.gains)) < 1e-4 * np.max(np.abs(cold.gains))
    assert np.max(np.abs(warm.hold_cost - cold.hold_cost)) < 1e-4 * np.max(
        np.abs(cold.hold_cost))
    # A start of another size (a design with a lag) is not used: the cold iteration.
    other = compute_gain_schedule(law, plan.times, plan.states, plan.tensions,
                                  LqrWeights(), PERIOD, hold_start=np.eye(3))
    np.testing.assert_array_equal(other.gains, cold.gains)


def test_plan_contract_round_trip_and_differences():
    weights = LqrWeights(spin_rate=3.0)
    contract = PlanContract(12.0, 100.0, 10.0, 1.0, 'lqr', weights, 2e-4, 3e-3, 600.0)
    labels, values = contract.labelled_values()
    assert PlanContract.from_labelled_values(labels, values) == contract
    assert contract.differences(100.0, 10.0, 1.0, 'lqr', weights) == []
    found = contract.differences(50.0, 10.0, 0.5, 'lqr', LqrWeights())
    assert any('k1' in d for d in found) and any('control period' in d for d in found)
    assert any('spin_rate' in d for d in found)
    changed = contract.differences(100.0, 10.0, 1.0, 'none', weights)
    assert 'libration_feedback none' in changed[0]
    with pytest.raises(ValueError, match='lacks'):
        PlanContract.from_labelled_values(labels[1:], values[1:])


def test_mismatch_targets_are_relative_spin_absolute_length_and_angle():
    from tether_formation.planning.problem import Boundary
    from bench.lqr_sensitivity import _within_targets
    end = Boundary.from_vector([-120.0, 5.0, 5.0, 1.0, 1.0, 0.0, 0.0])
    good = {'spin_rate_1': 0.049, 'spin_rate_2': 0.0, 'length_1': 4.9e-3,
            'theta_rel_deg': 0.49}
    assert _within_targets(good, end)
    assert not _within_targets({**good, 'spin_rate_2': 0.051}, end)  # 1.02 % of 5
    assert not _within_targets({**good, 'length_1': 5.1e-3}, end)
    assert not _within_targets({**good, 'theta_rel_deg': 0.51}, end)


def test_the_recursion_skipping_known_zeros_and_ones_is_the_dense_one(deploy5, monkeypatch):
    """The structured Riccati block against the dense one, on a plan: the same bits."""
    plan = deploy5.sampled
    law = TensionLaw(FormationModel.from_masses(deploy5.problem.masses))
    structured = compute_gain_schedule(law, plan.times, plan.states, plan.tensions,
                                       LqrWeights(), PERIOD)
    stacked = gain_schedule._riccati_inputs

    def dense(*args):
        inputs = stacked(*args)
        assert inputs.structure is not None  # the direct design has the structure
        return replace(inputs, structure=None)
    monkeypatch.setattr(gain_schedule, '_riccati_inputs', dense)
    plain = compute_gain_schedule(law, plan.times, plan.states, plan.tensions, LqrWeights(),
                                  PERIOD)
    np.testing.assert_array_equal(structured.gains, plain.gains)
    np.testing.assert_array_equal(structured.hold_gains, plain.hold_gains)
    np.testing.assert_array_equal(structured.hold_cost, plain.hold_cost)
