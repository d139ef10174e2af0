"""The estimator's convergence and the lag-aware gains, on the sweep's deployments.

``python -m bench.unknown_world OUT [--config-dir DIR] [--cases a,b]``
plans the one-orbit deployments of the sweep (:mod:`tether_formation.tools.sweep`), then
flies each plan as the offline flights do (one command per control period, the
simulator's integrator):

- with the world estimator, in worlds that differ from the model: masses of 105, 100 and
  95 kg; a 2 % tension scale on every tether; both with per-tether scales of 2, -1 and
  1.5 % and the measurement noise of :data:`SENSOR`. Every world has 1 % tension noise.
  The table gives the estimate's errors at a tenth of an orbit and at the plan's end,
  and when the masses came within 0.5 kg for good;
- behind a first-order tension lag of 0 to 200 s, with Eq. 22 alone, with the LQR
  designed without the lag and with the LQR designed for it (the lag declared): the
  end-condition errors (targets 1 %, 5e-3 L, 0.5 deg) or where the run halted.

It writes ``OUT/unknown_world.json`` and ``OUT/unknown_world.md``.
"""

from __future__ import annotations

import argparse
import io
import math
import os
import sys
import time

import numpy as np

from tether_formation.control.control_law import SingularGeometryError
from tether_formation.control.law_settings import ActuatorModel
from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.safety import PhysicalLimits, state_violations
from tether_formation.dynamics.scaling import Scaling
from tether_formation.estimation.world_estimator import EstimatorSettings, WorldEstimator
from tether_formation.planning.planner import flight_law, flight_tracker, Planner
from tether_formation.planning.settings import problem_and_settings
from tether_formation.records.json_file import write_json
from tether_formation.schemas.planner import load_planner_values
from tether_formation.tools.sweep import cases, MISMATCH_MASSES
from tether_formation.world.tension_lag import held_tension_stepper
from tether_formation.world.truth_model import ActuationErrors, MeasurementNoise, TruthWorld

# A star tracker's 0.01 deg, a gyro's 1e-4 deg/s, lengths to 0.1 m, their rates to 1 mm/s.
SENSOR = MeasurementNoise(angle_rad=math.radians(0.01), rate_rad_s=math.radians(1e-4),
                          length_m=0.1, length_rate_m_s=1e-3)
WORLDS = {
    'masses 105/100/95 kg': (MISMATCH_MASSES, (0.0, 0.0, 0.0), MeasurementNoise()),
    'tension scale +2 %': ((100.0, 100.0, 100.0), (0.02, 0.02, 0.02), MeasurementNoise()),
    'both, scales +2/-1/+1.5 %, sensor noise': (MISMATCH_MASSES, (0.02, -0.01, 0.015), SENSOR),
}
LAGS_S = (0.0, 20.0, 40.0, 60.0, 80.0, 100.0, 120.0, 160.0, 200.0)
SEED = 5


def _plan(config_dir: str, name: str, stem: str, overrides: list[str]):
    values = load_planner_values(os.path.join(config_dir, f'{stem}.yaml'), overrides)
    problem, settings = problem_and_settings(values)
    planner = Planner(settings)
    try:
        return planner.plan(problem), settings, Scaling.from_parameters(values)
    finally:
        planner.close()


def estimate_flight(result, settings, scaling: Scaling, world: tuple) -> dict:
    """Fly a plan with the estimator in ``world``; the estimate's errors along the way."""
    masses, scale, sensor = world
    rng = np.random.default_rng(SEED)
    truth = TruthWorld(HeldTensionIntegrator(FormationModel.from_masses(masses)),
                       ActuationErrors(scale=scale, noise=0.01), rng)
    law = flight_law(result.problem, settings)
    estimator = WorldEstimator(law.model, EstimatorSettings(
        tension_noise=0.01, measurement_sigmas=tuple(sensor.sigmas(scaling))))
    tracker = flight_tracker(law, settings, 'lqr', estimator=estimator)
    period = settings.control_period
    plan = result.sampled
    tracker.set_plan(0.0, plan.profile, plan.reference, period)
    steps = int(math.ceil(plan.times[-1] / period - 1e-9))
    tenth = int(round(0.1 * 2.0 * math.pi / period))
    truth_masses, truth_scale = np.asarray(masses), np.asarray(scale)
    x = plan.states[:, 0].copy()
    within_since = None
    out = {}
    t0 = time.perf_counter()
    for k in range(1, steps + 1):
        y = sensor.measure(x, scaling, rng)
        try:
            x = truth.step(x, tracker.command((k - 1) * period, y).tensions, period)
        except (RuntimeError, SingularGeometryError):
            out['halted_at_orbit'] = k * period / (2.0 * math.pi)
            break
        if state_violations(law.model, x, PhysicalLimits()):
            out['halted_at_orbit'] = k * period / (2.0 * math.pi)
            break
        est = estimator.estimate()
        mass_error = np.max(np.abs(est.mu * scaling.total_mass - truth_masses))
        if mass_error < 0.5:
            within_since = k if within_since is None else within_since
        else:
            within_since = None
        if k == tenth or k == steps:
            key = 'tenth' if k == tenth else 'end'
            out[f'{key}_mass_error_kg'] = float(mass_error)
            out[f'{key}_mass_std_kg'] = float(np.max(est.mu_std) * scaling.total_mass)
            out[f'{key}_scale_error'] = float(np.max(np.abs(est.gain - 1.0 - truth_scale)))
            out[f'{key}_scale_std'] = float(np.max(est.gain_std))
    out['masses_within_0.5_kg_from_orbit'] = (
        None if within_since is None else within_since * period / (2.0 * math.pi))
    out['restarts'] = estimator.restarts
    out['wall_s_per_step'] = (time.perf_counter() - t0) / steps
    return out


def _end_errors(problem, x: np.ndarray) -> dict[str, float]:
    end, target = problem.end, problem.end.vector()
    errors = end.errors(x)
    return {'spin_rate': max(errors[f'spin_rate_{k}'] / abs(target[k]) for k in (1, 2)),
            'length': max(errors[k] for k in ('length_1', 'length_2', 'lambda_3')
                          if k in errors),
            'angle_deg': errors['theta_rel_deg']}


def lag_flight(result, settings, scaling: Scaling, lag_s: float, mode: str) -> dict:
    """Fly a plan behind a lag of ``lag_s`` with 'none', 'lqr' or 'lqr, lag declared'."""
    law = flight_law(result.problem, settings)
    lag = float(scaling.to_tau(lag_s))
    actuator = ActuatorModel((lag,) * 3) if mode == 'lqr, lag declared' else ActuatorModel()
    tracker = flight_tracker(law, settings, 'none' if mode == 'none' else 'lqr',
                             actuator=actuator)
    period = settings.control_period
    plan = result.sampled
    tracker.set_plan(0.0, plan.profile, plan.reference, period)
    world = held_tension_stepper(law.model, lag)
    steps = int(math.ceil(plan.times[-1] / period - 1e-9))
    x = plan.states[:, 0].copy()
    for k in range(steps):
        try:
            x = world.step(x, tracker.command(k * period, x).tensions, period)
        except (RuntimeError, SingularGeometryError) as exc:
            return {'halted_at_orbit': k * period / (2.0 * math.pi), 'reason': str(exc)}
        violations = state_violations(law.model, x, PhysicalLimits())
        if violations:
            return {'halted_at_orbit': (k + 1) * period / (2.0 * math.pi),
                    'reason': violations[0]}
    errors = _end_errors(result.problem, x)
    errors['met'] = (errors['spin_rate'] <= 0.01 and errors['length'] <= 5e-3
                     and errors['angle_deg'] <= 0.5)
    return errors


def markdown(results: dict) -> str:
    """Return both tables in markdown."""
    out = io.StringIO()
    out.write('### The estimator\n\n| case | world | masses within 0.5 kg from (orbit) | '
              'mass error at 0.1 orbit (kg) | scale error at 0.1 orbit | mass error at the '
              'end (kg) | scale error at the end | us per step |\n'
              '|---|---|---|---|---|---|---|---|\n')
    for case, worlds in results['estimator'].items():
        for world, r in worlds.items():
            if 'end_mass_error_kg' not in r:  # halted before the plan's end
                out.write(f'| {case} | {world} | halted at {r["halted_at_orbit"]:.3f} orbit'
                          + ' | -' * 6 + ' |\n')
                continue
            since = r['masses_within_0.5_kg_from_orbit']
            out.write(f'| {case} | {world} | {"-" if since is None else f"{since:.3f}"} | '
                      f'{r["tenth_mass_error_kg"]:.3f} (std {r["tenth_mass_std_kg"]:.3f}) | '
                      f'{100 * r["tenth_scale_error"]:.3f} % (std '
                      f'{100 * r["tenth_scale_std"]:.3f} %) | {r["end_mass_error_kg"]:.4f} | '
                      f'{100 * r["end_scale_error"]:.3f} % | '
                      f'{1e6 * r["wall_s_per_step"]:.0f} |\n')
    out.write("\n### Behind a tension lag\n\nEnd-condition errors at the plan's end (spin "
              'rate as a fraction of the target, length in L, relative angle in deg; '
              'met: within 1 %, 5e-3 L and 0.5 deg), or where the run halted.\n\n')
    for case, lags in results['lag'].items():
        modes = list(next(iter(lags.values())))
        out.write(f'{case}:\n\n| lag (s) | ' + ' | '.join(modes) + ' |\n|---|'
                  + '---|' * len(modes) + '\n')
        for lag, rows in lags.items():
            cells = []
            for mode in modes:
                r = rows[mode]
                if 'halted_at_orbit' in r:
                    cells.append(f'halted at {r["halted_at_orbit"]:.3f} orbit')
                else:
                    cells.append(f'{r["spin_rate"]:.2e}, {r["length"]:.1e}, '
                                 f'{r["angle_deg"]:.3f}' + (' met' if r['met'] else ''))
            out.write(f'| {lag} | ' + ' | '.join(cells) + ' |\n')
        out.write('\n')
    return out.getvalue()


def main(argv: list[str] | None = None) -> int:
    """Plan the deployments, fly the estimator's worlds and the lags, write the tables."""
    parser = argparse.ArgumentParser(prog='unknown_world', description=__doc__.splitlines()[0])
    parser.add_argument('out', nargs='?', default=os.path.join('results', 'unknown_world'))
    parser.add_argument('--config-dir', default='config')
    parser.add_argument('--cases', default='deploy_s2_o1,deploy_s5_o1,deploy_s8_o1',
                        help='comma-separated case names of the sweep')
    args = parser.parse_args(argv)
    wanted = args.cases.split(',')
    t0 = time.perf_counter()
    results: dict = {'estimator': {}, 'lag': {}}
    for name, stem, overrides in cases():
        if name not in wanted:
            continue
        result, settings, scaling = _plan(args.config_dir, name, stem, overrides)
        print(f'[unknown_world {time.perf_counter() - t0:6.0f} s] planned {name}: '
              f'{result.status}', flush=True)
        if result.sampled is None:
            continue
        results['estimator'][name] = {
            label: estimate_flight(result, settings, scaling, world)
            for label, world in WORLDS.items()}
        print(f'[unknown_world {time.perf_counter() - t0:6.0f} s] estimated {name}', flush=True)
        results['lag'][name] = {
            f'{lag:g}': {mode: lag_flight(result, settings, scaling, lag, mode)
                         for mode in ('none', 'lqr', 'lqr, lag declared')}
            for lag in LAGS_S}
        print(f'[unknown_world {time.perf_counter() - t0:6.0f} s] lags of {name}', flush=True)
    os.makedirs(args.out, exist_ok=True)
    write_json(os.path.join(args.out, 'unknown_world.json'), results)
    text = markdown(results)
    with open(os.path.join(args.out, 'unknown_world.md'), 'w', encoding='utf-8') as f:
        f.write(text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
