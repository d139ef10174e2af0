"""The simulated run without ROS: life cycle, ends, halts, progress, protocol, the world.

Every number is checked against an independent computation: the core integrators stepped
here with the same tensions, Kepler's equation, the closed form of a first-order lag,
sample statistics of the noise and the seeded generators' own draws.
"""

from __future__ import annotations

from dataclasses import fields
import math

from kepler import kepler_true_anomaly
import numpy as np
import pytest
from tether_formation.control.control_law import TensionLaw
from tether_formation.dynamics.integrator import (
    HeldTensionIntegrator, OrbitIntegrator, world_integrator,
)
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.safety import PhysicalLimits
from tether_formation.dynamics.scaling import Scaling
from tether_formation.dynamics.state import state_from_boundary
from tether_formation.world.elastic_world import ElasticSettings, ElasticStepper
from tether_formation.world.run_protocol import EndReason, RunState, RunStatus, Tick, Verdict
from tether_formation.world.simulated_world import INITIAL_STREAM, truth_rng, TruthSettings
from tether_formation.world.simulation_run import RunListener, RunSettings, SimulationRun
from tether_formation.world.truth_model import MeasurementNoise

MODEL = FormationModel([1.0, 1.0, 1.0])
SCALING = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
X0 = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.0)
S = 1_000_000_000
U = np.array([1.5, 1.5, 1.5]) / SCALING.tension_unit_n  # 1.5 N each


class _Log:
    """A listener that keeps what the run reports."""

    def __init__(self, ready: bool = True) -> None:
        self.published: list[tuple[int, np.ndarray]] = []
        self.statuses: list[RunStatus] = []
        self.infos: list[str] = []
        self.errors: list[tuple[str, str | None]] = []
        self.ends: list[tuple[int, str]] = []
        self.ready = ready
        self.run: SimulationRun | None = None

    def listener(self) -> RunListener:
        return RunListener(self._publish, self.statuses.append, self.infos.append,
                           lambda line, kind=None: self.errors.append((line, kind)),
                           lambda code, message: self.ends.append((code, message)),
                           lambda: self.ready)

    def _publish(self) -> None:
        x, _ = self.run.published
        self.published.append((self.run.time_ns, x.copy()))


def _run(log: _Log | None = None, end_s: float = 0.0, timeout_s: float = 10.0,
         **settings) -> SimulationRun:
    log = log if log is not None else _Log()
    run = SimulationRun(RunSettings(**{'x0': X0, **settings}), MODEL, SCALING, log.listener())
    log.run = run
    run.configure({'end_time_s': end_s, 'stop_after_plan': False, 'settle_orbits': 0.0,
                   'command_timeout_s': timeout_s})
    return run


def test_a_lockstep_run_flies_each_answered_state_and_finishes_at_its_end_time():
    log = _Log()
    run = _run(log, end_s=3.0)
    run.begin()
    assert log.statuses == [RunStatus(RunState.WAITING, EndReason.NONE, 0, 0)]
    assert len(log.published) == 1 and run.state == RunState.WAITING
    for k in range(3):
        assert run.command(k * S, U) == Verdict.ACCEPTED
    # Independent: the model's own integrator, the same tensions held for each second.
    integrator = HeldTensionIntegrator(MODEL)
    x = X0
    for _ in range(3):
        x = integrator.step(x, U, SCALING.to_tau(1.0))
    np.testing.assert_allclose(run.x, x, rtol=0.0, atol=1e-14)
    assert [s.state for s in log.statuses] == [RunState.WAITING, RunState.RUNNING,
                                               RunState.FINISHED]
    assert log.statuses[-1] == RunStatus(RunState.FINISHED, EndReason.END_TIME, 3 * S, 3)
    assert [t for t, _ in log.published] == [0, S, 2 * S, 3 * S]
    assert len(log.ends) == 1 and log.ends[0][0] == 0
    assert log.ends[0][1].startswith('run complete at 3.000 s: 3 steps in ')
    np.testing.assert_allclose(run.applied, U, rtol=0.0)
    # After the end nothing is flown; an answer to the final state is noted.
    assert not run.arrived(2 * S) and not run.final_answered
    assert not run.arrived(3 * S) and run.final_answered
    assert run.command(3 * S, U) == Verdict.IGNORED and run.step_index == 3


def test_lockstep_refuses_stale_duplicate_and_future_commands_and_counts_them():
    log = _Log()
    run = _run(log, start_ns=10 * S)
    run.begin()
    assert run.command(11 * S, U) == Verdict.FUTURE
    assert log.errors == [('rejected tension command stamped 11.000 s, after the current '
                           'state at 10.000 s', 'future')]
    assert run.command(10 * S, U) == Verdict.ACCEPTED and run.time_ns == 11 * S
    assert run.command(10 * S, U) == Verdict.STALE
    assert run.counts == {'rejected': 0, 'stale': 1, 'duplicate': 0, 'future': 1,
                          'resends': 0, 'late_command_steps': 0, 'command_timeouts': 0}
    assert run.step_index == 1
    # Free-running: a second command with the same stamp is a duplicate, an older stale.
    run = _run(lockstep=False)
    run.begin()
    assert run.command(0, U) == Verdict.ACCEPTED and run.tick() == Tick.STEP
    assert run.command(0, U) == Verdict.DUPLICATE
    assert run.command(S, U) == Verdict.ACCEPTED and run.command(0, U) == Verdict.STALE
    assert (run.counts['duplicate'], run.counts['stale']) == (1, 1)


def test_a_pushing_tether_halts_the_run_and_publishes_its_final_state():
    log = _Log()
    run = _run(log)
    run.begin()
    run.command(0, np.array([U[0], -1e-3, U[2]]))
    assert run.state == RunState.HALTED and run.protocol.end_reason == \
        EndReason.TENSION_VIOLATION
    assert run.halt_reason == 'tether_2 commanded to push (u = -0.001 < 0)'
    assert log.ends == [(1, f'halted: {run.halt_reason}')]
    assert log.errors[-1][0] == f'run stopped at 0.000 s: {run.halt_reason}'
    assert len(log.published) == 2 and run.step_index == 0


def test_a_state_beyond_the_limits_halts_the_run_at_the_step_that_crosses_them():
    # Tethers reeled in at 20 w L for 10 s (0.22 L a step), the limit at 0.9 L.
    x0 = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, -20.0, -20.0], 0.0)
    log = _Log()
    run = _run(log, x0=x0, period_ns=10 * S, limits=PhysicalLimits(min_length=0.9))
    run.begin()
    run.command(0, U)
    assert run.state == RunState.HALTED
    assert run.protocol.end_reason == EndReason.STATE_VIOLATION and run.step_index == 1
    lam = HeldTensionIntegrator(MODEL).step_observed(x0, U, SCALING.to_tau(10.0))[1]
    assert lam[0] < 0.9 and f'tether_1 length {lam[0]:.6g} L' in run.halt_reason
    assert log.ends[-1][0] == 1
    # An inadmissible start halts the run before its first command.
    log = _Log()
    run = _run(log, x0=x0, limits=PhysicalLimits(min_length=1.5))
    run.begin()
    assert run.state == RunState.HALTED and run.protocol.end_reason == \
        EndReason.INITIAL_STATE
    assert run.halt_reason.startswith('initial state inadmissible: tether_1 length 1 L')


def test_a_run_from_the_plan_ends_after_the_plan_and_its_settle_time():
    log = _Log()
    run = _run(log, from_plan=True, period_ns=10 * S)
    run.configure({'end_time_s': 5.0, 'stop_after_plan': True, 'settle_orbits': 0.01,
                   'command_timeout_s': 0.0})
    run.begin()
    assert run.state == RunState.WAITING_FOR_PLAN and not log.published
    assert run.command(0, U) == Verdict.IGNORED and run.end_ns == -1
    x_plan = state_from_boundary([-110.0, 2.5, 2.0, 0.9, 1.1, 0.01, 0.0], 1.2)
    run.plan_arrived(x_plan, 30 * S, 100 * S)  # a plan stamped to start at 100 s
    assert run.state == RunState.WAITING and run.epoch_ns == 100 * S
    assert np.array_equal(log.published[0][1], x_plan) and log.published[0][0] == 100 * S
    # Kepler's third law at 500 km: a hundredth of the orbit is 56.77 s.
    settle_s = 0.01 * 2.0 * math.pi * math.sqrt(6878.137 ** 3 / 398600.4418)
    assert run.end_ns == pytest.approx((130.0 + settle_s) * 1e9, abs=1.0)
    for k in range(10):
        if run.state.ended:
            break
        run.command(run.time_ns, U)
    # The first state at or after 186.77 s is at 190 s.
    assert run.state == RunState.FINISHED and run.time_ns == 190 * S
    assert run.protocol.end_reason == EndReason.PLAN_END
    # A second plan once the run is over changes nothing.
    run.plan_arrived(X0, 30 * S, None)
    assert run.time_ns == 190 * S and run.plan_end_ns == 100 * S + 30 * S + run.settle_ns


def test_progress_is_the_simulated_fraction_and_is_logged_every_tenth():
    log = _Log()
    run = _run(log, end_s=20.0)
    run.begin()
    assert run.progress == 0.0
    fractions = []
    for k in range(20):
        run.command(k * S, U)
        fractions.append(run.progress)
    np.testing.assert_allclose(fractions, (np.arange(20) + 1) / 20.0, rtol=1e-15)
    lines = [line for line in log.infos if line.startswith('simulated ')]
    assert len(lines) == 10
    orbit_s = SCALING.orbit_period_s
    assert lines[0] == f'simulated {2.0 / orbit_s:.3f} of {20.0 / orbit_s:.3f} orbits (10 %), ' \
        '2 steps'
    assert lines[-1].endswith('(100 %), 20 steps')
    assert _run().progress is None  # no end time: no fraction


def test_free_running_holds_the_latest_command_and_pauses_on_a_timeout():
    log = _Log()
    run = _run(log, lockstep=False, timeout_s=3.0)
    run.begin()
    assert run.tick() == Tick.REPEAT and len(log.published) == 2  # the state again
    for t in (0, 1, 2):  # a command answers each state, then none comes
        run.command(t * S, (1.0 + t) * U)
        assert run.tick() == Tick.STEP
        assert np.array_equal(run.flown, (1.0 + t) * U)  # what the step's echo says
    assert run.time_ns == 3 * S and run.counts['late_command_steps'] == 0
    for _ in range(3):  # the command of 2 s is held for 3 s: late, but within timeout
        run.tick()
        assert np.array_equal(run.flown, 3.0 * U)
    assert run.time_ns == 6 * S and run.counts['late_command_steps'] == 3
    # Three steps on time, then the command of 2 s one, two and three periods old.
    assert run.protocol.command_ages == {0: 3, 1: 1, 2: 1, 3: 1}
    report = run.report()
    assert report['command_age_median_periods'] == 0.5
    assert report['command_age_max_periods'] == 3.0
    frozen = run.x.copy()
    assert run.tick() == Tick.PAUSE
    for _ in range(4):
        assert run.tick() == Tick.NOTHING
    assert run.state == RunState.PAUSED and run.counts['command_timeouts'] == 1
    assert run.time_ns == 6 * S and np.array_equal(run.x, frozen)
    assert log.errors[-1][1] == 'timeout' and 'paused at 6.000 s' in log.errors[-1][0]
    # While paused the state goes out again, so that a controller can answer it.
    assert run.resend_due(0.6, 0.5) and not run.resend_due(0.4, 0.5)
    # A late answer to an older state does not resume; the answer to this one does.
    run.command(5 * S, U)
    run.tick()
    assert run.state == RunState.PAUSED and run.time_ns == 6 * S
    run.command(6 * S, U)
    assert log.infos[-1] == 'command at 6.000 s: the run goes on'
    run.tick()
    assert run.state == RunState.RUNNING and run.time_ns == 7 * S


def test_a_run_waits_for_its_listeners_before_its_first_state():
    log = _Log(ready=False)
    run = _run(log)
    run.begin()
    assert not log.published and not run.resend_due(10.0, 0.5)
    log.ready = True
    assert run.resend_due(10.0, 0.5) and run.counts['resends'] == 0  # not a resend


# ---------------------------------------------------------------------- the world
def test_an_actuation_change_on_an_eccentric_orbit_keeps_flying_that_orbit():
    """A run-time tension scale on e = 0.2 keeps the true anomaly on Kepler's equation.

    Independent: the eccentric world integrator stepped here from the same start, with
    Eq. 22 holding the start's lengths, its tensions scaled by 1.1 from step 60 on. The
    states agree to 1e-9 and the anomaly to 1e-7 rad (both integrators at rel_tol 1e-10,
    1200 s); a circular world from the change on leaves the anomaly 1e-2 rad off.
    """
    e, nu0 = 0.2, math.radians(150.0)
    run = _run(period_ns=10 * S, eccentricity=e, start_true_anomaly=nu0)
    run.begin()
    assert type(run.integrator) is OrbitIntegrator and run.world is None
    law = TensionLaw(MODEL)
    hold, _ = MODEL.length_state(X0)
    reference = world_integrator(MODEL, e, nu0)
    x = X0.copy()
    dt = SCALING.to_tau(10.0)
    for k in range(120):
        if k == 60:
            run.set_actuation([0.1, 0.1, 0.1], [0.0, 0.0, 0.0], 0.0)
            assert run.world is not None and type(run.integrator) is OrbitIntegrator
        run.command(run.time_ns, law.evaluate(run.x, hold).tensions)
        u = law.evaluate(x, hold).tensions * (1.1 if k >= 60 else 1.0)
        x = reference.step(x, u, dt)
        np.testing.assert_allclose(run.applied, u, rtol=1e-12)
    assert run.step_index == 120, run.halt_reason
    np.testing.assert_allclose(run.x, x, rtol=0.0, atol=1e-9)
    tau = SCALING.to_tau(1200.0)
    assert abs(run.true_anomaly - kepler_true_anomaly(e, nu0, tau)) < 1e-7
    assert run.report()['true_anomaly_deg'] == pytest.approx(
        math.degrees(kepler_true_anomaly(e, nu0, tau)) % 360.0, abs=1e-5)


def test_an_actuation_change_on_the_model_flies_the_scaled_tensions_from_the_next_step():
    run = _run(end_s=0.0)
    run.begin()
    run.command(0, U)
    run.set_actuation([0.5, 0.0, 0.0], [0.0, 0.0, 0.0], 0.0)
    run.command(S, U)
    np.testing.assert_allclose(run.applied, U * [1.5, 1.0, 1.0], rtol=1e-12)
    assert run.truth_summary() == 'tension scale [0.5, 0.0, 0.0], seed 0'
    # The circular world stays circular: the anomaly advances at the orbit rate.
    assert run.true_anomaly == pytest.approx(SCALING.to_tau(2.0), rel=1e-12)


def _truth_run(log: _Log | None = None, **truth) -> SimulationRun:
    return _run(log, truth=TruthSettings(**truth))


def test_an_elastic_run_flies_the_elastic_world_and_reports_its_extremes():
    """The run's steps are the elastic world's own, stepped here with the same commands."""
    settings = ElasticSettings(out_of_plane_m=(5.0, 0.0, -5.0))
    run = _truth_run(elastic=settings)
    run.begin()
    reference = ElasticStepper(settings, MODEL, [100.0, 100.0, 100.0], SCALING)
    x = X0
    for k in range(3):
        u = (1.0 + 0.1 * k) * U
        run.command(k * S, u)
        x = reference.step(x, u, SCALING.to_tau(1.0))
    np.testing.assert_array_equal(run.x, x)
    np.testing.assert_array_equal(run.applied, reference.mean_tension)
    report = run.report()
    assert report['elastic.out_of_plane_max_m'] == reference.extremes()['out_of_plane_max_m']
    assert 4.9 < report['elastic.out_of_plane_max_m'] <= 5.0
    assert 'elastic tethers' in report['truth_model']


def test_the_world_applies_scale_and_bias_and_the_lag_its_closed_form_mean():
    run = _truth_run(tension_scale=(0.1, -0.2, 0.0), tension_bias_n=(0.5, 0.0, -0.25))
    run.begin()
    run.command(0, 2.0 / SCALING.tension_unit_n * np.ones(3))
    np.testing.assert_allclose(SCALING.to_newtons(run.applied), [2.7, 1.6, 1.75], rtol=1e-12)
    assert run.measured is None and run.published[0] is run.x
    # Period 1 s, lag 3 s: at rest at 1.5 N after the first step, then a step to 3.0 N.
    tau = 3.0
    run = _truth_run(tension_lag_s=(tau, tau, 0.0))
    run.begin()
    unit = SCALING.tension_unit_n
    run.command(0, 1.5 / unit * np.ones(3))
    np.testing.assert_allclose(SCALING.to_newtons(run.applied), 1.5, rtol=1e-12)
    for k in range(1, 6):  # the mean over [k - 1, k] s of the step's closed form
        run.command(k * S, 3.0 / unit * np.ones(3))
        mean = 3.0 - 1.5 * tau * (math.exp(-(k - 1) / tau) - math.exp(-k / tau))
        np.testing.assert_allclose(SCALING.to_newtons(run.applied), [mean, mean, 3.0],
                                   rtol=1e-9)
    with pytest.raises(ValueError, match='eccentric'):
        _run(eccentricity=0.1, truth=TruthSettings(tension_lag_s=1.0))


def test_measurement_noise_has_its_moments_and_a_resend_repeats_its_draw():
    sigma = MeasurementNoise(angle_rad=math.radians(0.01), rate_rad_s=math.radians(1e-4),
                             length_m=2.0, length_rate_m_s=0.01)
    log = _Log()
    # Open loop (held tensions) for 100 s: short enough for the triangle to keep its shape.
    run = _run(log, period_ns=S // 20, truth=TruthSettings(noise=sigma, seed=3))
    run.begin()
    steps = 2000
    errors = []
    for k in range(steps):
        run.command(run.time_ns, 1.2 / SCALING.tension_unit_n * np.ones(3))
        errors.append(run.published[0] - run.x)
    errors = np.array(errors)
    expected = sigma.sigmas(SCALING)
    for column in (0, 1, 2, 3, 4, 5, 6, 7):  # theta, Lambda, then their rates
        e = errors[:, column]
        assert abs(e.mean()) < 5.0 * expected[column] / math.sqrt(steps), column
        assert abs(e.std() / expected[column] - 1.0) < 5.0 / math.sqrt(2 * steps), column
    # The measured lengths follow from the measured state (tether 3 from its geometry).
    x_m, (lam_m, _) = run.published
    np.testing.assert_allclose(lam_m, MODEL.length_state(x_m)[0], rtol=1e-15)
    assert run.resend_due(1.0, 0.5) and run.published[0] is x_m  # resends repeat the draw


def test_the_seed_repeats_a_run_and_disperses_the_start_once():
    truth = {'tension_noise': 0.02, 'noise': MeasurementNoise(angle_rad=1e-4, length_m=1.0),
             'initial_sigma': MeasurementNoise(angle_rad=math.radians(0.2), length_m=10.0)}

    def flight(seed: int) -> np.ndarray:
        log = _Log()
        run = _truth_run(log, seed=seed, **truth)
        run.begin()
        for k in range(30):
            run.command(k * S, 1.4 / SCALING.tension_unit_n * np.ones(3))
        return np.array([x for _, x in log.published])

    first, again, other = flight(5), flight(5), flight(6)
    assert np.array_equal(first, again)
    assert not np.any(np.all(first == other, axis=1))  # every state differs
    sigma = MeasurementNoise(math.radians(0.5), math.radians(1e-3), 20.0, 0.05)
    run = _truth_run(seed=9, initial_sigma=sigma)
    run.begin()
    w = SCALING.rate
    scale = np.array([math.radians(0.5)] * 2 + [20.0 / 1e4] * 2
                     + [math.radians(1e-3) / w] * 2 + [0.05 / (w * 1e4)] * 2)
    expected = X0 + scale * truth_rng(9, INITIAL_STREAM).standard_normal(8)
    np.testing.assert_allclose(run.x, expected, rtol=1e-9, atol=1e-15)


def test_a_world_with_other_masses_flies_the_offline_loop_with_those_masses():
    """The controller's model has 100 kg each, the world 105, 100, 95 kg.

    Independent computation: the core integrator with the world's masses and Eq. 22 with
    the controller's, holding the first lengths, one command per second, to 1e-9; the
    mismatch itself moves the lengths by far more than that.
    """
    masses = [105.0, 100.0, 95.0]
    world = FormationModel.from_masses(masses)
    run = SimulationRun(RunSettings(x0=X0), world, Scaling.create(masses, 500.0, 1e4))
    run.configure({'end_time_s': 0.0, 'stop_after_plan': False, 'settle_orbits': 0.0,
                   'command_timeout_s': 0.0})
    run.begin()
    law = TensionLaw(FormationModel.from_masses([100.0] * 3), 100.0, 10.0, 0.0, 1000.0)
    hold, _ = law.model.length_state(X0)
    integrator, matched = HeldTensionIntegrator(world), HeldTensionIntegrator(law.model)
    x = x_matched = X0.copy()
    dt = SCALING.to_tau(1.0)
    for k in range(600):
        run.command(k * S, law.evaluate(run.x, hold).tensions)
        x = integrator.step(x, law.evaluate(x, hold).tensions, dt)
        x_matched = matched.step(x_matched, law.evaluate(x_matched, hold).tensions, dt)
    assert run.step_index == 600, run.halt_reason
    np.testing.assert_allclose(run.x, x, rtol=0.0, atol=1e-9)
    assert np.max(np.abs(world.length_state(run.x)[0]
                         - law.model.length_state(x_matched)[0])) > 1e-5


def test_settings_from_parameters_and_the_run_time_ones():
    values = {'initial.theta_rel_deg': -120.0, 'initial.spin_rates': [2.0, 2.0],
              'initial.lengths': [1.0, 1.0], 'initial.length_rates': [0.0, 0.0],
              'initial.theta_1_deg': 0.0, 'mode': 'free_running', 'control_period_s': 0.25,
              'start_time_s': 2.5, 'initial.source': 'plan', 'orbit.eccentricity': 0.1,
              'orbit.start_true_anomaly_deg': 90.0, 'integrator.rel_tol': 1e-9,
              'integrator.abs_tol': 1e-11, 'limits.min_length': 0.01,
              'limits.fold_margin_deg': 1.0, 'closed_formation': True,
              'truth.tension_scale': [0.0, 0.1, 0.0], 'truth.tension_bias_n': [0.0] * 3,
              'truth.tension_noise': 0.0, 'truth.tension_lag_s': [0.0] * 3, 'truth.seed': 4,
              'command_latency_periods': 3,
              **{f'truth.{g}.{n}': 0.0 for g in ('noise', 'initial_sigma')
                 for n in ('angle_deg', 'rate_deg_s', 'length_m', 'length_rate_m_s')}}
    settings = RunSettings.from_parameters(values)
    expected = RunSettings(
        x0=X0, lockstep=False, period_ns=S // 4, start_ns=2 * S + S // 2, from_plan=True,
        eccentricity=0.1, start_true_anomaly=math.pi / 2, rel_tol=1e-9, abs_tol=1e-11,
        limits=PhysicalLimits(0.01, math.radians(1.0), True),
        truth=TruthSettings(tension_scale=(0.0, 0.1, 0.0), seed=4), latency_periods=3)
    for name in (f.name for f in fields(RunSettings) if f.name != 'x0'):
        assert getattr(settings, name) == getattr(expected, name), name
    np.testing.assert_allclose(settings.x0, X0, rtol=0.0, atol=0.0)
    run = _run()
    run.configure({'end_time_s': 12.5, 'stop_after_plan': False, 'settle_orbits': 2.0,
                   'command_timeout_s': 0.5})
    assert (run.end_ns, run.command_timeout_ns) == (12 * S + S // 2, S // 2)
    assert run.settle_ns == round(2.0 * SCALING.orbit_period_s * 1e9)
