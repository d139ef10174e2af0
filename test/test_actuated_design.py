"""The feedback designed for the loop as flown: a tension lag and a command delay.

- One period of a lagged channel in the design is the closed form of the first-order lag
  driving an acceleration; a delayed command waits one period as state, and one delayed
  d periods first moves the formation d + 1 periods after it is computed.
- The applied tensions the tracker models from its own commands are those the simulator's
  lagged world integrates.
- On the deployment at 2 rev/orbit behind an 80 s lag, twice what Eq. 22 alone tolerates,
  the gains designed for the lag meet the end conditions, where Eq. 22 alone misses them
  and gains designed without the lag halt the run.
- Through a world that holds each command 5 periods late, gains designed for that delay
  meet the deployment's end conditions, where gains designed for one period halt.
- Behind a declared lag the world estimator, given the tensions that acted, finds masses
  of 105, 100 and 95 kg in a tenth of an orbit.
"""

from __future__ import annotations

from dataclasses import replace
import math

import numpy as np
from plan_cache import cached_plan
import pytest
from tether_formation.control import gain_schedule
from tether_formation.control.law_settings import ActuatorModel
from tether_formation.control.tracking import PlanTracker
from tether_formation.dynamics.model import FormationModel, STATE_SIZE
from tether_formation.dynamics.safety import PhysicalLimits, state_violations
from tether_formation.dynamics.scaling import Scaling
from tether_formation.estimation.world_estimator import WorldEstimator
from tether_formation.planning.maneuvers import build_problem
from tether_formation.planning.planner import flight_law
from tether_formation.planning.settings import SearchSettings
from tether_formation.world.tension_lag import held_tension_stepper, LaggedTensionIntegrator

SETTINGS = SearchSettings(starts=3, mirror=False)
PROBLEM = build_problem({'maneuver': 'deploy', 'n_intervals': 40, 'closed': True})
SCALING = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)


def _one_channel(lag: float, delay: int):
    """Tension 1 drives the rate of Lambda_1 with gain beta; nothing else moves."""
    beta, h = 0.7, 0.05
    a = np.zeros((1, STATE_SIZE, STATE_SIZE))
    b = np.zeros((1, STATE_SIZE, 3))
    b[0, 6, 0] = beta
    g = np.zeros((1, 3, STATE_SIZE))
    c_len = np.zeros((1, 3, STATE_SIZE))
    actuator = ActuatorModel((lag, 0.0, 0.0), delay)
    phi, gamma = gain_schedule._discretise_actuated(a, b, g, c_len, np.array([h]), actuator)
    return phi[0], gamma[0], beta, h


def test_a_lagged_channel_over_one_period_is_the_closed_form():
    tau = 0.03
    phi, gamma, beta, h = _one_channel(tau, 0)
    applied = STATE_SIZE  # the applied tension of tether 1
    decay = math.exp(-h / tau)
    # a(h) = c + (a0 - c) e^(-h/tau);  v(h) = v0 + beta (c h + (a0 - c) tau (1 - e^(-h/tau)))
    assert phi[applied, applied] == pytest.approx(decay, rel=1e-12)
    assert gamma[applied, 0] == pytest.approx(1.0 - decay, rel=1e-12)
    assert phi[6, applied] == pytest.approx(beta * tau * (1.0 - decay), rel=1e-12)
    assert gamma[6, 0] == pytest.approx(beta * (h - tau * (1.0 - decay)), rel=1e-12)
    # Tethers without lag take their command at once, and move nothing here.
    assert np.all(gamma[:STATE_SIZE, 1:] == 0.0)


def test_a_delayed_command_waits_one_period_as_state():
    phi, gamma, beta, h = _one_channel(0.0, 1)
    waiting = slice(STATE_SIZE, STATE_SIZE + 3)
    # The command enters the waiting state; the waiting one acts as a held tension.
    assert np.array_equal(gamma[waiting], np.eye(3))
    assert np.all(gamma[:STATE_SIZE] == 0.0)
    assert phi[6, STATE_SIZE] == pytest.approx(beta * h, rel=1e-12)
    assert phi.shape == (STATE_SIZE + 6, STATE_SIZE + 6)


@pytest.mark.parametrize('delay', [1, 2, 5])
def test_a_command_delayed_d_periods_reaches_the_formation_after_d_plus_one(delay):
    """A unit command enters at the back, moves up a place a period, then acts.

    Lambda_1' first moves over period d + 1 after the one the command is computed in.
    """
    phi, gamma, beta, h = _one_channel(0.0, delay)
    assert phi.shape == (STATE_SIZE + 3 * delay + 3,) * 2
    z = gamma @ np.array([1.0, 0.0, 0.0])  # after the period the command is computed in
    rates = [z[6]]
    for _ in range(delay):
        z = phi @ z
        rates.append(z[6])
    # Lambda_1' moves first after the period over which the command acts: beta h.
    assert rates[:-1] == [0.0] * delay
    assert rates[-1] == pytest.approx(beta * h, rel=1e-12)


@pytest.fixture(scope='module')
def plan():
    result = cached_plan(PROBLEM, SETTINGS)
    assert result.ok, result.message
    return result


def _fly(plan, feedback: str, actuator: ActuatorModel, lag_s: float, steps: int | None = None,
         late: int = 0):
    """Fly the plan in a world lagging by ``lag_s``; returns (tracker, world, x, halted).

    The world holds each command ``late`` periods after the next.
    """
    law = flight_law(plan.problem, SETTINGS)
    tracker = PlanTracker(law, feedback, SETTINGS.lqr_weights, actuator=actuator)
    period = SETTINGS.control_period
    tracker.set_plan(0.0, plan.sampled.profile, plan.sampled.reference, period)
    world = held_tension_stepper(law.model, float(SCALING.to_tau(lag_s)))
    x = plan.sampled.states[:, 0].copy()
    total = int(math.ceil(plan.sampled.times[-1] / period - 1e-9))
    sent = []
    for k in range(total if steps is None else steps):
        sent.append(tracker.command(k * period, x).tensions)
        x = world.step(x, sent[max(0, k - late)], period)
        if state_violations(law.model, x, PhysicalLimits()):
            return tracker, world, x, True
    return tracker, world, x, False


def test_the_modelled_applied_tensions_are_the_lagged_worlds(plan):
    lag = float(SCALING.to_tau(80.0))
    tracker, world, _, halted = _fly(plan, 'lqr', ActuatorModel((lag,) * 3), 80.0, 600)
    assert not halted
    # The tracker's model has not yet taken in the last command; the world has.
    tracker._advance_actuator(600 * SETTINGS.control_period)
    np.testing.assert_allclose(tracker._lagged, world.tension, rtol=1e-9, atol=1e-12)


def _met(plan, x: np.ndarray) -> bool:
    end, target = plan.problem.end, plan.problem.end.vector()
    errors = end.errors(x)
    spin = max(errors[f'spin_rate_{k}'] / abs(target[k]) for k in (1, 2))
    lengths = max(errors[k] for k in ('length_1', 'length_2', 'lambda_3') if k in errors)
    return spin <= 0.01 and lengths <= 5e-3 and errors['theta_rel_deg'] <= 0.5


def test_gains_for_an_80_s_lag_meet_the_end_conditions(plan):
    """Eq. 22 alone misses, the plain LQR halts, the lag's gains meet the end conditions.

    Measured: Eq. 22 alone misses the spin rate by 3.6 %, the plain LQR halts at 0.07
    orbit (tether 1 reeled in), the lag's gains end within 4e-4 L and 0.03 %.
    """
    lag = float(SCALING.to_tau(80.0))
    *_, x_lag, halted_lag = _fly(plan, 'lqr', ActuatorModel((lag,) * 3), 80.0)
    assert not halted_lag and _met(plan, x_lag)
    *_, x_none, halted_none = _fly(plan, 'none', ActuatorModel(), 80.0)
    assert not halted_none and not _met(plan, x_none)
    *_, _, halted_plain = _fly(plan, 'lqr', ActuatorModel(), 80.0)
    assert halted_plain


def test_gains_for_a_five_period_delay_fly_a_world_that_late(plan):
    """Gains for the delay flown meet the end conditions; gains for one period halt.

    Eq. 22 alone, slower, meets them too.
    """
    *_, x_five, halted_five = _fly(plan, 'lqr', ActuatorModel(delay_periods=5), 0.0, late=5)
    assert not halted_five and _met(plan, x_five)
    *_, x_one, halted_one = _fly(plan, 'lqr', ActuatorModel(delay_periods=1), 0.0, late=5)
    assert halted_one
    *_, x_none, halted_none = _fly(plan, 'none', ActuatorModel(), 0.0, late=5)
    assert not halted_none and _met(plan, x_none)


def test_the_delayed_recursion_skipping_known_entries_is_the_dense_one(plan, monkeypatch):
    """Behind 3 periods the design has its structure, and it changes no bit of the gains."""
    law = flight_law(plan.problem, SETTINGS)
    ref, actuator = plan.sampled.reference, ActuatorModel(delay_periods=3)

    def schedule():
        return gain_schedule.compute_gain_schedule(
            law, ref.times, ref.states, ref.tensions, SETTINGS.lqr_weights,
            SETTINGS.control_period, None, actuator)
    structured = schedule()
    stacked = gain_schedule._riccati_inputs

    def dense(*args):
        inputs = stacked(*args)
        assert inputs.structure is not None
        return replace(inputs, structure=None)
    monkeypatch.setattr(gain_schedule, '_riccati_inputs', dense)
    plain = schedule()
    np.testing.assert_array_equal(structured.gains, plain.gains)
    np.testing.assert_array_equal(structured.hold_gains, plain.hold_gains)


@pytest.mark.parametrize('lag, delay, reason', [
    ((0.0, -1.0, 0.0), 0, 'tension lag'), ((0.0, 0.0), 0, 'tension lag'),
    ((0.0, 0.0, 0.0), -1, 'command delay'), ((0.0, 0.0, 0.0), 11, 'command delay'),
    ((0.0, 0.0, 0.0), 1.5, 'command delay'), ((0.0, 0.0, 0.0), True, 'command delay')])
def test_a_bad_actuator_is_refused(lag, delay, reason):
    with pytest.raises(ValueError, match=reason):
        ActuatorModel(lag, delay)


def test_behind_a_declared_lag_the_estimator_is_given_the_tensions_that_acted(plan):
    """The estimator takes each period's mean lagged command: masses found behind 80 s."""
    lag = float(SCALING.to_tau(80.0))
    law = flight_law(plan.problem, SETTINGS)
    estimator = WorldEstimator(law.model)
    tracker = PlanTracker(law, 'lqr', SETTINGS.lqr_weights, estimator=estimator,
                          actuator=ActuatorModel((lag,) * 3))
    period = SETTINGS.control_period
    tracker.set_plan(0.0, plan.sampled.profile, plan.sampled.reference, period)
    masses = np.array([105.0, 100.0, 95.0])
    world = LaggedTensionIntegrator(FormationModel.from_masses(masses), lag)
    x = plan.sampled.states[:, 0].copy()
    for k in range(int(round(0.1 * 2.0 * math.pi / period))):
        x = world.step(x, tracker.command(k * period, x).tensions, period)
    est = estimator.estimate()
    assert np.max(np.abs(est.mu * SCALING.total_mass - masses)) < 0.5, est.mu
    assert np.max(np.abs(est.gain - 1.0)) < 0.003, est.gain


def test_the_estimator_on_measured_tensions_finds_the_masses_behind_a_lag_not_declared(plan):
    """Given each period's mean lagged tension as measured, the lag need not be declared.

    Behind an 80 s lag that the feedback is not told of, the estimator fed the measured
    tensions finds the masses as above; fed the commands, it reads the lag as a world.
    """
    lag = float(SCALING.to_tau(80.0))
    masses = np.array([105.0, 100.0, 95.0])
    period = SETTINGS.control_period

    def estimate(measured: bool):
        law = flight_law(plan.problem, SETTINGS)
        estimator = WorldEstimator(law.model)
        tracker = PlanTracker(law, 'none', SETTINGS.lqr_weights, estimator=estimator)
        tracker.set_plan(0.0, plan.sampled.profile, plan.sampled.reference, period)
        world = LaggedTensionIntegrator(FormationModel.from_masses(masses), lag)
        x = plan.sampled.states[:, 0].copy()
        for k in range(int(round(0.1 * 2.0 * math.pi / period))):
            if measured and k:
                tracker.measured(k * period, world.mean_tension)
            x = world.step_observed(x, tracker.command(k * period, x).tensions, period)[0]
        return estimator.estimate()

    est = estimate(measured=True)
    assert np.max(np.abs(est.mu * SCALING.total_mass - masses)) < 0.5, est.mu
    assert np.max(np.abs(est.gain - 1.0)) < 0.003, est.gain
    est = estimate(measured=False)
    assert np.max(np.abs(est.mu * SCALING.total_mass - masses)) > 0.5 or \
        np.max(np.abs(est.gain - 1.0)) > 0.003
