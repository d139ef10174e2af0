"""Checking a campaign's offline flights against the nodes: ``campaign.sh --dds K``.

K samples of each mode are flown again through the real nodes over DDS (by
``run_maneuver.sh``'s flight supervisor): the simulator gets the sample's world as
parameters (its masses, its actuation errors, its measurement noise and truth seed, its
orbit, and the dispersed start as its configured initial state), the planner plans the
maneuver from its file as the campaign did, and the run ends at the plan's end. The true
final state recorded over DDS is then compared with the offline one of the same sample.

Both flights draw the same noise (the simulator's truth streams, seeded by the sample's
truth seed) and fly the same law on the same control grid, so they agree to the
integration and unit-conversion round-off, far below the end-condition tolerances.

In a campaign with the estimator the controller of a feedback mode runs it with the
campaign's ``estimator.*`` parameters and publishes every estimate; the recorder's last
one (summary.json ``estimate``) is compared with the offline flight's final estimate.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from typing import Any, Callable, Sequence

import numpy as np

from ..campaign.dispersion import draw_sample
from ..campaign.flights import (
    CampaignCase, end_errors, ESTIMATE_COLUMNS, ESTIMATING_MODES, estimator_parameters,
    simulator_settings,
)
from ..dynamics.model import STATE_NAMES

# Offline and DDS flights of one sample agree when their final true states differ by at
# most this (nondimensional: rad, L, w, w L): the conversions through SI on the topics and
# the integrator's tolerances leave differences of order 1e-9.
AGREEMENT = 1e-6
_ERRORS = ('spin_rate_error', 'length_error', 'angle_error_deg')


def _vector(values: Sequence[float]) -> str:
    return '[' + ','.join(repr(float(v)) for v in values) + ']'


def _scalar(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):  # a choice, such as estimator.tension_input
        return value
    return repr(float(value))


def node_overrides(case: CampaignCase, index: int, mode: str,
                   replan_period_s: float, replan_min_horizon_s: float,
                   blend_s: float) -> list[str]:
    """Return the ``node:name:=value`` overrides that fly sample ``index`` through the nodes.

    Parameters
    ----------
    case : CampaignCase
        The campaign.
    index : int
        The sample.
    mode : str
        'none', 'lqr' or 'lqr_replan'.
    replan_period_s, replan_min_horizon_s, blend_s : float
        The replanning the campaign flew ``lqr_replan`` with.
    """
    draw = draw_sample(case.spec, case.plan.problem.masses, case.seed, index)
    world = simulator_settings(case, draw)
    truth, noise = world.truth, world.truth.noise
    x0 = case.plan.sampled.states[:, 0] + np.asarray(draw.initial_offset)
    sim = {
        'masses_kg': _vector(draw.masses_kg),
        'truth.tension_scale': _vector(truth.tension_scale),
        'truth.tension_bias_n': _vector(truth.tension_bias_n),
        'truth.tension_noise': repr(float(truth.tension_noise)),
        'truth.tension_lag_s': _vector(truth.tension_lag_s),
        'truth.seed': str(truth.seed),
        'truth.noise.angle_deg': repr(math.degrees(noise.angle_rad)),
        'truth.noise.rate_deg_s': repr(math.degrees(noise.rate_rad_s)),
        'truth.noise.length_m': repr(float(noise.length_m)),
        'truth.noise.length_rate_m_s': repr(float(noise.length_rate_m_s)),
        'orbit.eccentricity': repr(float(world.eccentricity)),
        'orbit.start_true_anomaly_deg': repr(math.degrees(world.true_anomaly)),
        # The dispersed start, as a configured one; the planner still plans from its file.
        'initial.source': 'config',
        'initial.theta_1_deg': repr(math.degrees(x0[0])),
        'initial.theta_rel_deg': repr(math.degrees(x0[0] - x0[1])),
        'initial.lengths': _vector(x0[2:4]),
        'initial.spin_rates': _vector(x0[4:6]),
        'initial.length_rates': _vector(x0[6:8]),
        'settle_orbits': '0.0',  # the run ends at the plan's end, where the errors are taken
    }
    elastic = truth.elastic
    if elastic is not None:
        sim.update({
            'truth.elastic.enabled': 'true',
            'truth.elastic.stiffness_n': _vector(elastic.stiffness_n),
            'truth.elastic.tether_mass_kg': _vector(elastic.tether_mass_kg),
            'truth.elastic.out_of_plane_m': _vector(elastic.out_of_plane_m),
            'truth.elastic.winch.max_rate_m_s': repr(float(elastic.max_rate_m_s)),
            'truth.elastic.winch.max_acceleration_m_s2':
                repr(float(elastic.max_acceleration_m_s2))})
    replanning = mode == 'lqr_replan'
    out = [f'simulator:{name}:={value}' for name, value in sim.items()]
    # The controller flies the mode; the planner plans (and validates replans) with the
    # file's law, as the campaign's plan and replans were made.
    out += [f"tension_controller:libration_feedback:={'none' if mode == 'none' else 'lqr'}",
            f'planner:replan_period_s:={replan_period_s if replanning else 0.0!r}',
            f'planner:replan_min_horizon_s:={float(replan_min_horizon_s)!r}',
            f'tension_controller:replan_blend_s:={float(blend_s)!r}']
    if case.estimator is not None and mode in ESTIMATING_MODES:
        # Every estimate goes out, so that the recorder's last is that of the last state.
        estimator = {**estimator_parameters(case.spec), 'estimator.publish_period_s': 0.0}
        out += [f'tension_controller:{name}:={_scalar(value)}'
                for name, value in estimator.items()]
    else:  # whatever the configuration says: the offline flight had none
        out.append('tension_controller:estimator.enabled:=false')
    guarded = mode != 'none' and case.guard is not None
    out.append(f"tension_controller:guard.enabled:={'true' if guarded else 'false'}")
    if mode != 'none':
        if case.declare_lag:
            lag = float(case.spec.tension_lag_s)
            out.append(f'tension_controller:tension_lag_s:=[{lag!r}, {lag!r}, {lag!r}]')
    return out


def final_state(summary: dict[str, Any]) -> np.ndarray:
    """Return the 8-component model state of a flight summary's (true) final state."""
    f = summary['final_state']
    theta_1 = f['theta_1_rad']
    return np.array([theta_1, theta_1 - math.radians(f['theta_rel_deg']), *f['lengths'][:2],
                     *f['spin_rates'], *f['length_rates'][:2]])


def fly_through_nodes(case: CampaignCase, config: str, planner_overrides: Sequence[str],
                      index: int, mode: str, out: str, replanning: tuple[float, float, float],
                      run: Callable[..., subprocess.CompletedProcess] = subprocess.run
                      ) -> dict[str, Any]:
    """Fly one sample through the nodes into ``out``; return its DDS row.

    The row holds the sample, the mode, the run's exit status, the end errors of the
    recorded true final state and that state (``end_*``), or the reason it failed.
    """
    # What run_maneuver.sh runs, in this (already set up) environment.
    command = [sys.executable, '-m', 'tether_formation.flight', config, '--out', out,
               '--timeout', '1800', *planner_overrides,
               *node_overrides(case, index, mode, *replanning)]
    done = run(command, capture_output=True, text=True, timeout=2400)
    row: dict[str, Any] = {'sample': index, 'mode': mode, 'exit_status': done.returncode,
                           'out': out}
    summary_path = os.path.join(out, 'summary.json')
    if done.returncode != 0 or not os.path.exists(summary_path):
        row['reason'] = (done.stderr or done.stdout)[-500:]
        return row
    with open(summary_path, encoding='utf-8') as f:
        summary = json.load(f)
    x_end = final_state(summary)
    row.update(end_errors(case, x_end))
    row.update({f'end_{name}': float(v) for name, v in zip(STATE_NAMES, x_end)})
    estimate = summary.get('estimate', {})
    row.update({column: estimate[column[len('est_'):]] for column in ESTIMATE_COLUMNS
                if column[len('est_'):] in estimate})
    row['errors_from'] = summary.get('errors_from', 'formation/state')
    row['sim_time_s'] = summary.get('sim_time_s')
    return row


def compare(offline: dict[str, Any], dds: dict[str, Any]) -> dict[str, Any]:
    """Return how a sample's DDS flight compares with its offline one."""
    if dds.get('exit_status') != 0 or 'spin_rate_error' not in dds:
        return {'sample': dds['sample'], 'mode': dds['mode'], 'agrees': False,
                'reason': dds.get('reason', 'no result')}
    x_off = np.array([offline[f'end_{n}'] for n in STATE_NAMES])
    x_dds = np.array([dds[f'end_{n}'] for n in STATE_NAMES])
    x_dds[0:2] = x_off[0:2] + np.angle(np.exp(1j * (x_dds[0:2] - x_off[0:2])))
    difference = float(np.max(np.abs(x_dds - x_off)))
    out = {'sample': dds['sample'], 'mode': dds['mode'],
           'max_state_difference': difference, 'agrees': bool(difference <= AGREEMENT),
           **{f'{k}_offline': offline[k] for k in _ERRORS},
           **{f'{k}_dds': dds[k] for k in _ERRORS}}
    masses = [f'est_mass_{k}_kg' for k in (1, 2, 3)]
    if all(math.isfinite(offline.get(m, math.nan)) for m in masses):
        # The estimates, for people: the final states decide the agreement.
        out['max_mass_estimate_difference_kg'] = (
            max(abs(dds[m] - offline[m]) for m in masses) if all(m in dds for m in masses)
            else None)
    return out


def dds_check(case: CampaignCase, config: str, planner_overrides: Sequence[str],
              offline_rows: dict[tuple[str, int], dict[str, Any]], samples: int,
              modes: Sequence[str], out: str, replanning: tuple[float, float, float],
              progress: Callable[[str], None] = print) -> dict[str, Any]:
    """Fly ``samples`` samples of each mode through the nodes; return the comparison.

    The flights run one after the other (each is a full node suite); their output
    directories are ``out/dds/<mode>_<sample>``.
    """
    comparisons = []
    for mode in modes:
        for index in range(samples):
            where = os.path.join(out, 'dds', f'{mode}_{index}')
            progress(f'[campaign] --dds: flying sample {index} ({mode}) through the nodes')
            dds = fly_through_nodes(case, config, planner_overrides, index, mode, where,
                                    replanning)
            result = compare(offline_rows[(mode, index)], dds)
            comparisons.append(result)
            progress(f'[campaign] --dds: sample {index} ({mode}): '
                     + (f"final states differ by {result['max_state_difference']:.2e}"
                        if 'max_state_difference' in result else
                        f"failed: {result['reason'][-200:]}"))
    return {'samples_per_mode': samples, 'tolerance': AGREEMENT,
            'all_agree': all(c['agrees'] for c in comparisons), 'flights': comparisons}
