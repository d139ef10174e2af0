"""One dispersed flight of a campaign, with the core objects the nodes fly with.

Each sample flies the campaign's plan in a world of its own (drawn by
:func:`.dispersion.draw_sample`): the law and the libration feedback of the nodes, the
truth model of :mod:`.truth_model` and the simulator's integrator (on the spec's orbit,
circular unless it says otherwise), one command per control period, without DDS. The
result is one flat row.

A campaign may fly its feedback modes with the controller's world estimator
(:class:`~..estimation.world_estimator.WorldEstimator`), told the campaign's own tension
and measurement noise; ``none`` stays Eq. 22 alone on the model. Every row of such a
campaign then holds the final estimate (``est_*``; NaN for ``none``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import time
from typing import Any, Mapping

import numpy as np

from .dispersion import DispersionSpec, draw_sample, FLIGHT_STREAM, SampleDraw
from .fused_segments import FusedSegments
from ..control.control_law import SingularGeometryError
from ..control.halt_guard import GuardSettings, HaltGuard
from ..control.law_settings import ActuatorModel
from ..dynamics.model import FormationModel, STATE_NAMES
from ..dynamics.safety import PhysicalLimits, state_violations
from ..dynamics.scaling import Scaling
from ..estimation.world_estimator import estimator_settings, EstimatorSettings, WorldEstimator
from ..interface.param_schema import defaults
from ..planning.planner import flight_law, flight_tracker, PlanResult
from ..planning.replanning import fly_with_replanning, Replanner, ReplanSchedule
from ..planning.settings import SearchSettings
from ..planning.validation import state_deviation
from ..schemas.estimator import ESTIMATOR_SPECS
from ..world.elastic_world import ElasticSettings
from ..world.simulated_world import SimulatedWorld, TruthSettings

MODES = ('none', 'lqr', 'lqr_replan')
# The modes that replan from the measured state (seconds per sample, not a fraction).
REPLANNING_MODES = ('lqr_replan',)
# The modes that may fly with the world estimator; 'none' stays the paper's law.
ESTIMATING_MODES = ('lqr', 'lqr_replan')
# The final estimate in a row: the estimator's labels (SI) behind 'est_'.
ESTIMATE_COLUMNS = tuple(
    f'est_{name.format(k)}{std}' for std in ('', '_std')
    for name in ('mass_{}_kg', 'tension_scale_{}', 'tension_bias_{}_n') for k in (1, 2, 3))
# The errors of the estimated masses (see mass_estimate_errors).
MASS_ERRORS = ('mass_error_kg', 'mass_error_at_drawn_total_kg')


@dataclass(frozen=True)
class EndTolerances:
    """When a sample meets its end conditions (at the plan's end).

    Attributes
    ----------
    spin_rate_fraction : float
        Largest spin-rate error, as a fraction of the target spin rate.
    length : float
        Largest length error, L.
    angle_deg : float
        Largest error of theta_1 - theta_2, deg.
    """

    spin_rate_fraction: float = 0.01
    length: float = 5e-3
    angle_deg: float = 0.5


@dataclass(frozen=True)
class CampaignCase:
    """What every sample of a campaign shares.

    Attributes
    ----------
    plan : PlanResult
        The validated plan, computed once.
    settings : SearchSettings
        The law, the feedback weights and the control period it was made for.
    scaling : Scaling
        Units of the nominal formation.
    spec : DispersionSpec
        What varies between samples.
    seed : int
        The campaign's seed.
    replan_period, replan_min_horizon, blend : float
        Replanning of the ``lqr_replan`` mode (tau), as the nodes do it.
    tolerances : EndTolerances
        The success criterion.
    estimator : EstimatorSettings or None
        The world estimator the modes of ``ESTIMATING_MODES`` fly with (None: none).
    guard : GuardSettings or None
        The halt guard the feedback modes fly with (None: none).
    declare_lag : bool
        The feedback modes' gains allow for the campaign's nominal tension lag.
    fused : bool
        Fly the estimating modes in compiled blocks where they can
        (:class:`.fused_segments.FusedSegments`; the same flights to rounding); False
        steps every period from Python.
    """

    plan: PlanResult
    settings: SearchSettings
    scaling: Scaling
    spec: DispersionSpec
    seed: int
    replan_period: float
    replan_min_horizon: float
    blend: float
    tolerances: EndTolerances = field(default_factory=EndTolerances)
    estimator: EstimatorSettings | None = None
    guard: GuardSettings | None = None
    declare_lag: bool = False
    fused: bool = True

    def actuator(self) -> ActuatorModel:
        """Return what the feedback modes' gains allow for between command and tension."""
        if not self.declare_lag:
            return ActuatorModel()
        return ActuatorModel((float(self.scaling.to_tau(self.spec.tension_lag_s)),) * 3)


def estimator_parameters(spec: DispersionSpec) -> dict[str, Any]:
    """Return the ``estimator.*`` parameters a campaign's controller flies with (SI).

    The defaults, with the tension and measurement noise of the campaign's world.
    """
    values = defaults(ESTIMATOR_SPECS)
    values.update({
        'estimator.enabled': True, 'estimator.tension_noise': spec.tension_noise,
        'estimator.noise.angle_deg': spec.angle_noise_deg,
        'estimator.noise.rate_deg_s': spec.rate_noise_deg_s,
        'estimator.noise.length_m': spec.length_noise_m,
        'estimator.noise.length_rate_m_s': spec.length_rate_noise_m_s})
    return values


def campaign_estimator(spec: DispersionSpec, scaling: Scaling) -> EstimatorSettings:
    """Return the estimator settings of a campaign (see :func:`estimator_parameters`).

    ``scaling`` is the nominal formation's, in whose units the law flies.
    """
    return estimator_settings(estimator_parameters(spec), scaling)


def guard_columns(guard: HaltGuard | None) -> dict[str, int]:
    """Return a row's halt-guard counts (zeros for a mode flown without the guard)."""
    counts = dict.fromkeys(('guard_checks', 'guard_interventions', 'guard_misses'), 0)
    if guard is not None:
        counts.update(guard.counts)
    return counts


def estimate_columns(estimator: WorldEstimator | None, scaling: Scaling) -> dict[str, float]:
    """Return the estimator's estimate now as row columns (all NaN without one)."""
    if estimator is None:
        return dict.fromkeys(ESTIMATE_COLUMNS, math.nan)
    labelled = estimator.estimate().labelled(scaling)
    return {column: labelled[column[len('est_'):]] for column in ESTIMATE_COLUMNS}


def mass_estimate_errors(row: Mapping[str, Any]) -> dict[str, list[float]]:
    """Return the errors of a row's estimated masses against its drawn ones, kg (absolute).

    ``mass_error_kg``: as estimated. The motion fixes the mass fractions only (the
    estimator takes the total mass as configured and reads a total off as a common
    tension scale), so ``mass_error_at_drawn_total_kg`` gives the estimated fractions'
    errors as masses of the drawn total. Empty lists for a row without estimates.
    """
    drawn = np.array([row[f'mass_{k}_kg'] for k in (1, 2, 3)], dtype=float)
    estimated = np.array([row.get(f'est_mass_{k}_kg', math.nan) for k in (1, 2, 3)],
                         dtype=float)
    if not np.all(np.isfinite(estimated)):
        return {k: [] for k in MASS_ERRORS}
    at_total = estimated * drawn.sum() / estimated.sum()
    return dict(zip(MASS_ERRORS, (np.abs(estimated - drawn).tolist(),
                                  np.abs(at_total - drawn).tolist())))


_REPLANNERS: dict[SearchSettings, Replanner] = {}


def _replanner(settings: SearchSettings) -> Replanner:
    # One per worker process and settings: its NLP is built once and reused by every
    # sample the process flies.
    if settings not in _REPLANNERS:
        _REPLANNERS[settings] = Replanner(settings)
    return _REPLANNERS[settings]


def end_errors(case: CampaignCase, x_end: np.ndarray) -> dict[str, float]:
    """Return the end errors that decide success: spin (fraction), length (L), angle (deg)."""
    end = case.plan.problem.end
    errors = end.errors(x_end)
    targets = end.vector()
    spin_errors = []
    for k in (1, 2):
        key = f'spin_rate_{k}'
        if key in errors:
            spin_errors.append(errors[key] / abs(targets[k]) if targets[k] else errors[key])
    spin = max(spin_errors, default=0.0)
    lengths = [errors[k] for k in ('length_1', 'length_2', 'lambda_3') if k in errors]
    return {'spin_rate_error': float(spin),
            'length_error': float(max(lengths)) if lengths else 0.0,
            'angle_error_deg': float(errors.get('theta_rel_deg', 0.0))}


def sample_truth_seed(seed: int, index: int) -> int:
    """Return the ``truth.seed`` of sample ``index``: its world's noise, from the campaign's."""
    sequence = np.random.SeedSequence([int(seed), int(index), FLIGHT_STREAM])
    return int(sequence.generate_state(1, np.uint32)[0] >> 1)  # within a ROS int32 range


@dataclass(frozen=True)
class SampleWorld:
    """What a simulator needs to fly one sample's world.

    Attributes
    ----------
    scaling : Scaling
        The world's units: its own masses, the nominal orbit and length.
    truth : TruthSettings
        Its actuation errors and measurement noise (SI) and its seed.
    eccentricity, true_anomaly : float
        Its orbit (rad for the anomaly).
    """

    scaling: Scaling
    truth: TruthSettings
    eccentricity: float
    true_anomaly: float


def simulator_settings(case: CampaignCase, draw: SampleDraw) -> SampleWorld:
    """Return the world of a sample as a simulator node's parameters would give it."""
    nominal, spec = case.scaling, case.spec
    scaling = Scaling(tuple(draw.masses_kg), nominal.altitude_km, nominal.reference_length_m)
    elastic = None
    if spec.elastic:
        elastic = ElasticSettings(
            stiffness_n=draw.stiffness_n, tether_mass_kg=draw.tether_mass_kg,
            out_of_plane_m=draw.out_of_plane_m, max_rate_m_s=spec.winch_max_rate_m_s,
            max_acceleration_m_s2=spec.winch_max_acceleration_m_s2)
    truth = TruthSettings(tension_scale=draw.tension_scale,
                          tension_bias_n=draw.tension_bias_n,
                          tension_noise=spec.tension_noise, tension_lag_s=draw.tension_lag_s,
                          noise=spec.measurement_noise(),
                          seed=sample_truth_seed(case.seed, draw.index), elastic=elastic)
    return SampleWorld(scaling, truth, spec.eccentricity,
                       math.radians(spec.start_true_anomaly_deg))


class _SampleWorld:
    """A simulator's world seen by the nominal law: commands and states in its units.

    The law commands tensions in the nominal formation's units (the newtons it means are
    ``u m_nominal w^2 L``); the world applies them in its own (the same newtons over its
    own mass).
    """

    def __init__(self, world: SimulatedWorld, unit_ratio: float) -> None:
        self.world, self.unit_ratio = world, unit_ratio
        self.lengths: np.ndarray | None = None  # at the state of the last step

    def step(self, x: np.ndarray, command: np.ndarray, dt: float) -> np.ndarray:
        x, self.lengths, _ = self.world.step_observed(x, np.asarray(command) * self.unit_ratio,
                                                      dt)
        return x


@dataclass(frozen=True)
class SampleResult:
    """One flown sample.

    Attributes
    ----------
    row : dict
        Its flat result row (draw, end errors, deviation, peak tension, status).
    spins : numpy.ndarray or None
        Time (orbits) and the two spin rates (rev/orbit) on ``history_points`` times,
        when asked for (3, P); None otherwise or after a failure.
    """

    row: dict[str, Any]
    spins: np.ndarray | None = None


def end_state_columns(x: np.ndarray) -> dict[str, float]:
    """Return the true state at the plan's end as row columns (``end_theta_1``, ...)."""
    return {f'end_{name}': float(value) for name, value in zip(STATE_NAMES, x)}


def fly_sample(case: CampaignCase, index: int, mode: str,
               history_points: int = 0) -> SampleResult:
    """Fly sample ``index`` of ``case`` with the law of ``mode``.

    A flight that breaks down (a folded triangle, a diverging integration) is a row
    with status ``failed`` and the reason, not an exception. With the case's estimator
    the row ends with :data:`ESTIMATE_COLUMNS`: the estimate at the end of the flight
    (at the halt for a failed one).
    """
    if mode not in MODES:
        raise ValueError(f'mode {mode!r} is not one of {", ".join(MODES)}')
    t0 = time.perf_counter()
    plan, settings, scaling = case.plan, case.settings, case.scaling
    draw = draw_sample(case.spec, plan.problem.masses, case.seed, index)
    world_settings = simulator_settings(case, draw)
    simulated = SimulatedWorld(world_settings.truth, FormationModel.from_masses(draw.masses_kg),
                               world_settings.scaling, eccentricity=world_settings.eccentricity,
                               true_anomaly=world_settings.true_anomaly, masses_as_inputs=True,
                               closed=plan.problem.closed)
    world = _SampleWorld(simulated,
                         scaling.tension_unit_n / world_settings.scaling.tension_unit_n)
    measure = simulated.measure if simulated.noisy else None
    # The simulator's default limits: a sample halts where a simulator would.
    limits = PhysicalLimits(closed=plan.problem.closed)
    world_model = simulated.model

    def check(x: np.ndarray) -> list[str]:
        # Checked right after each step: the lengths the step observed are those of x.
        return state_violations(world_model, x, limits, world.lengths)
    law = flight_law(plan.problem, settings)
    estimator = None
    if case.estimator is not None and mode in ESTIMATING_MODES:
        estimator = WorldEstimator(law.model, case.estimator, closed=plan.problem.closed)
    feedback = mode != 'none'
    guard = HaltGuard(law, case.guard) if case.guard is not None and feedback else None
    tracker = flight_tracker(law, settings, 'lqr' if feedback else 'none',
                             estimator=estimator, guard=guard,
                             actuator=case.actuator() if feedback else ActuatorModel())
    schedule = ReplanSchedule(case.replan_period if mode in REPLANNING_MODES else 0.0,
                              case.replan_min_horizon)
    row: dict[str, Any] = {'seed': case.seed, 'sample': index, 'mode': mode,
                           'truth_seed': world_settings.truth.seed, **draw.columns()}
    x0 = plan.sampled.states[:, 0] + np.asarray(draw.initial_offset)
    tau_f = plan.solution.tau_f
    segments = None
    if case.fused and FusedSegments.applies(tracker, simulated):
        segments = FusedSegments(tracker, simulated, world.unit_ratio, limits)
    try:
        flight = fly_with_replanning(plan, tracker, world, _replanner(settings), schedule,
                                     tau_f, case.blend, x0=x0, measure=measure, check=check,
                                     segments=segments)
    except (SingularGeometryError, RuntimeError) as exc:
        row.update(status='failed', reason=str(exc), spin_rate_error=math.nan,
                   length_error=math.nan, angle_error_deg=math.nan,
                   max_deviation_from_plan=math.nan, peak_tension_n=math.nan,
                   saturated_steps=tracker.saturated_steps, replans=0, replans_failed=0,
                   **end_state_columns(np.full(len(STATE_NAMES), math.nan)),
                   wall_time_s=time.perf_counter() - t0)
        if case.estimator is not None:
            row.update(estimate_columns(estimator, scaling))
        if case.guard is not None:
            row.update(guard_columns(guard))
        return SampleResult(row)
    errors = end_errors(case, flight.states[:, -1])
    tol = case.tolerances
    met = (errors['spin_rate_error'] <= tol.spin_rate_fraction
           and errors['length_error'] <= tol.length
           and errors['angle_error_deg'] <= tol.angle_deg)
    deviation = state_deviation(flight.times, flight.states, plan.sampled.times,
                                plan.sampled.states)
    row.update(errors)
    row.update(
        status='met' if met else 'missed', reason='',
        max_deviation_from_plan=float(deviation.max()),
        peak_tension_n=float(scaling.to_newtons(np.max(flight.tensions))),
        saturated_steps=int(tracker.saturated_steps), replans=len(flight.replans),
        replans_failed=sum(1 for _, status in flight.replans if status != 'converged'),
        **end_state_columns(flight.states[:, -1]), wall_time_s=time.perf_counter() - t0)
    if case.estimator is not None:
        row.update(estimate_columns(estimator, scaling))
    if case.guard is not None:
        row.update(guard_columns(guard))
    spins = None
    if history_points > 0:
        grid = np.linspace(0.0, flight.times[-1], history_points)
        spins = np.vstack([grid / (2.0 * math.pi), np.interp(grid, flight.times, flight.states[4]),
                           np.interp(grid, flight.times, flight.states[5])])
    return SampleResult(row, spins)
