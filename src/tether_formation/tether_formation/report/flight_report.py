"""Plan-versus-flown analysis of a run, its figures and its one-page report.

Inputs are the files a run leaves in its directory: ``summary.json`` (recorder),
``plan.json`` (planner) and ``bag/`` (the rosbag2 record). Nothing here needs ROS.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from .figures import shape_snapshots, time_histories
from .flight_data import Flight
from ..dynamics.model import FormationModel
from ..dynamics.scaling import Scaling
from ..planning.problem import Boundary
from ..planning.validation import state_deviation

STATE_LABELS = ('theta_1', 'theta_2', 'Lambda_1', 'Lambda_2', "theta_1'", "theta_2'",
                "Lambda_1'", "Lambda_2'")
START_MODES = {
    'plan': "the simulator started from the plan's first state (initial.source: plan)",
    'measured': 'the planner planned from the measured state while the lockstep simulation '
                'held its first state (start_from: measured)',
}


def _state_at(flight: Flight, tau: float) -> np.ndarray:
    f = flight.flown
    return np.array([np.interp(tau, f.times, f.states[i]) for i in range(8)])


def _ranges(values: np.ndarray) -> dict[str, list[float]]:
    return {'min': values.min(axis=1).tolist(), 'max': values.max(axis=1).tolist()}


def _largest(errors: dict[str, float]) -> float:
    """Largest boundary error in state units: the relative angle counts in rad."""
    return max((math.radians(v) if k.endswith('_deg') else v for k, v in errors.items()),
               default=0.0)


def deviation_from_plans(flight: Flight) -> np.ndarray:
    """Largest difference per state component from the plan in force at each time.

    Each plan is in force from its start until the next one starts (a replan), the last
    one to its end.
    """
    flown = flight.flown
    plans = flight.plans or ((flight.plan_start, flight.plan),)
    worst = np.zeros(8)
    for k, (start, plan) in enumerate(plans):
        until = plans[k + 1][0] if k + 1 < len(plans) else np.inf
        inside = flown.times < until
        if not np.any(inside & (flown.times >= start)):
            continue  # replaced before its start
        t_plan = plan.times + start
        worst = np.maximum(worst, state_deviation(
            flown.times[inside], flown.states[:, inside], t_plan, plan.states))
    return worst


def analyse(flight: Flight, end: Boundary, scaling: Scaling) -> dict[str, Any]:
    """Deviation from the plan, boundary errors and peak values of a flown run.

    Returns
    -------
    dict
        ``max_deviation_from_plan`` (nondimensional state: rad, rev/orbit, L, w L; the
        largest component and all eight), ``boundary_error`` (against each fixed end
        condition, at the end of the plan and at the end of the run), ``flown`` ranges
        in nondimensional and SI units, all of the true state, and ``errors_from``: the
        topic they come from (formation/true_state when the bag holds it).
    """
    if flight.plan is None:
        raise ValueError('the bag holds no plan on formation/reference')
    plan, flown = flight.plan, flight.flown
    t_plan = plan.times + flight.plan_start
    deviation = deviation_from_plans(flight)
    at_plan_end = end.errors(_state_at(flight, float(t_plan[-1])))
    at_run_end = end.errors(flown.states[:, -1])
    steps = flown.tensions[:, 1:]  # the first state carries no applied tension
    peak_rate = np.max(np.abs(flown.length_rates), axis=1)
    peak_tension = steps.max(axis=1) if steps.size else np.zeros(3)
    return {
        'errors_from': flight.errors_from,
        'max_deviation_from_plan': {
            'max': float(deviation.max()), 'components': deviation.tolist(),
            'names': list(STATE_LABELS),
            'worst': STATE_LABELS[int(np.argmax(deviation))]},
        'boundary_error': {  # theta_rel in deg; the maxima count it in rad
            'at_plan_end': at_plan_end, 'at_run_end': at_run_end,
            'max_at_plan_end': _largest(at_plan_end), 'max_at_run_end': _largest(at_run_end),
            'plan_end_time_s': float(scaling.to_seconds(t_plan[-1])),
            'run_end_time_s': float(scaling.to_seconds(flown.times[-1]))},
        'flown': {
            'lengths': _ranges(flown.lengths), 'length_rates': _ranges(flown.length_rates),
            'spin_rates': _ranges(flown.states[4:6]),
            'peak_reel_rate': peak_rate.tolist(),
            'peak_reel_rate_m_s': np.asarray(scaling.to_metres_per_second(peak_rate)).tolist(),
            'peak_tension': peak_tension.tolist(),
            'peak_tension_n': np.asarray(scaling.to_newtons(peak_tension)).tolist(),
            'lengths_m': _ranges(np.asarray(scaling.to_metres(flown.lengths)))},
    }


def figures(flight: Flight, model: FormationModel, out_dir: str, maneuver: str,
            reference_length_m: float) -> list[str]:
    """Write the flown run with its plan overlaid, and the flown shapes; returns paths."""
    plan, flown = flight.plan, flight.flown
    t0 = flight.plan_start
    applied = flown.tensions.copy()
    applied[:, 0] = np.nan  # no tension has acted yet at the first state
    paths = [
        time_histories(model, plan.times + t0, plan.states, plan.tensions,
                       os.path.join(out_dir, 'flight_histories.png'),
                       f'{maneuver}: plan (solid) and flight over DDS (dashed)',
                       overlay=(flown.times, flown.states, applied)),
        shape_snapshots(model, flown.times - flown.times[0], flown.states,
                        os.path.join(out_dir, 'flight_shapes.png'), f'{maneuver} as flown',
                        reference_length=reference_length_m),
    ]
    return paths


def _row(label: str, values, unit: str, fmt: str = '.4g') -> str:
    cells = ' | '.join(f'{v:{fmt}}' for v in values)
    return f'| {label} | {cells} | {unit} |'


def _eq22_clause(record: dict | None) -> str:
    """Return the plan line's words on the flight of Eq. 22 alone, if there was one."""
    if record is None:
        return ''
    if 'breakdown' in record:
        return f", halted with Eq. 22 alone ({record['breakdown']})"
    return f", {record['max_state_error']:.2e} with Eq. 22 alone"


def report_markdown(summary: dict, plan: dict, analysis: dict, scaling: Scaling,
                    start_mode: str) -> str:
    """Return the run's one-page report (markdown)."""
    p = plan.get('parameters', {})
    flown = analysis['flown']
    dev = analysis['max_deviation_from_plan']
    be = analysis['boundary_error']
    tau_f = plan['tau_f']
    lines = [
        f"# {plan['maneuver']}: planned and flown over DDS",
        '',
        f"Maneuver `{plan['maneuver']}` ({plan.get('cost_kind', '')} cost), "
        f"{tau_f:.4f} in tau = {plan['orbits']:.3f} orbits = "
        f'{scaling.to_seconds(tau_f):.0f} s, then station keeping until '
        f"{be['run_end_time_s']:.0f} s. Start: {START_MODES.get(start_mode, start_mode)}.",
        '',
        f'Formation: masses {p.get("masses_kg")} kg, L = {scaling.reference_length_m:g} m, '
        f'altitude {p.get("altitude_km")} km (orbit {scaling.orbit_period_s / 60.0:.1f} min); '
        f'units: 1 w L = {scaling.length_rate_unit_m_s:.4g} m/s, '
        f'1 m w^2 L = {scaling.tension_unit_n:.4g} N.',
        '',
        '## Figures of the maneuver',
        '',
        '| quantity | tether 1 | tether 2 | tether 3 | unit |',
        '|---|---|---|---|---|',
        _row('planned length, min', plan['lengths']['min'], 'L'),
        _row('planned length, max', plan['lengths']['max'], 'L'),
        _row('flown length, min', flown['lengths_m']['min'], 'm', '.1f'),
        _row('flown length, max', flown['lengths_m']['max'], 'm', '.1f'),
        _row('peak reel rate (flown)', flown['peak_reel_rate'], 'w L'),
        _row('peak reel rate (flown)', flown['peak_reel_rate_m_s'], 'm/s', '.3f'),
        _row('peak tension (flown)', flown['peak_tension'], 'm w^2 L'),
        _row('peak tension (flown)', flown['peak_tension_n'], 'N', '.4f'),
        '',
        f"Plan: cost {plan['cost']:.6g}, {plan['starts']['converged']} of "
        f"{plan['starts']['tried']} starts converged, {plan['n_intervals']} intervals, "
        f"planned in {plan['total_time_s']:.2f} s, validation error "
        f"{plan['validation']['max_state_error']:.2e} with "
        f"{plan['validation'].get('libration_feedback', 'none')} (tolerance "
        f"{plan['validation']['tolerance']:g})"
        + _eq22_clause(plan.get('validation_eq22')) + '.',
        '',
        '## Plan against flight',
        '',
        f"- Errors from `{analysis.get('errors_from', 'formation/state')}`"
        + (' (the true state: the simulator added measurement noise to formation/state).'
           if analysis.get('errors_from', '').endswith('true_state') else '.'),
        f"- Largest deviation of the flown state from the plan: {dev['max']:.2e} "
        f"(in {dev['worst']}; nondimensional rad, rev/orbit, L, w L). The planner's own "
        f"validation flight predicted {plan['validation']['max_state_error']:.2e}.",
        f"- End conditions at the end of the plan ({be['plan_end_time_s']:.0f} s): "
        f"largest error {be['max_at_plan_end']:.2e} (angle in rad); "
        + ', '.join(f'{k} {v:.1e}' for k, v in be['at_plan_end'].items()) + '.',
        f"- At the end of the run ({be['run_end_time_s']:.0f} s, after station keeping): "
        f"largest error {be['max_at_run_end']:.2e}; station keeping holds the plan's "
        'final state (its lengths, the mean spin rate).',
        '',
        '![time histories](flight_histories.png)',
        '',
        'Solid: plan; dashed: flown.',
        '',
        '![shapes](flight_shapes.png)',
        '',
        '## Run',
        '',
        f"{summary.get('steps', 0)} lockstep steps, {summary.get('sim_time_s', 0.0):.0f} s "
        f"simulated in {summary.get('wall_time_s', 0.0):.1f} s of wall time; "
        f"run state `{summary.get('run_state')}`. Record: `bag/` (rosbag2, MCAP) with "
        + ', '.join(f'{k} {v}' for k, v in summary.get('bag', {}).get('messages', {}).items())
        + ' messages.',
        '',
    ]
    return '\n'.join(lines)
