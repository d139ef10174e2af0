"""The planner's parameters: one schema for the planner node and the offline plan.sh.

Maneuver files are ROS parameter files. The offline tool reads the ``/**`` and
``planner`` sections itself (no DDS), validates them with the same schema as the node,
and builds the same problem and search settings.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Sequence

import yaml

from .core import maneuvers
from .core.maneuvers import build_problem, MANEUVERS
from .core.plan_contract import PlanContract
from .core.planner import PlanResult, SearchSettings
from .core.problem import ManeuverProblem, NOMINAL_BOUNDARY
from .ros_common import FORMATION_SPECS, LAW_SPECS, scaling_from, weights_from
from .ros_params import ConfigurationError, ParamSpec


def _pair_increasing(value: Sequence[float]) -> str | None:
    return None if value[0] < value[1] else f'needs lower < upper, got {list(value)}'


def _finite_or_nan(value: Sequence[float]) -> str | None:
    # NaN marks a free component; Inf is never meaningful.
    return None if all(not math.isinf(v) for v in value) else 'Inf is not allowed'


PLANNER_SPECS = FORMATION_SPECS + LAW_SPECS + (
    ParamSpec('maneuver', 'spin_up', 'Which maneuver to plan', choices=MANEUVERS),
    ParamSpec('spin_rate', maneuvers.SPIN_RATE, 'Spin rate of deploy / retrieve', 'rev/orbit',
              low=-50.0, high=50.0),
    ParamSpec('duration_orbits', maneuvers.DURATION_ORBITS, 'Duration of deploy / retrieve',
              'orbits', low=0.05, high=20.0),
    ParamSpec('final_lambda_3', maneuvers.FINAL_LAMBDA_3,
              'Tether 3 length at the end of despin_reshape', 'L', low=0.05, high=1.99),
    ParamSpec('start', list(NOMINAL_BOUNDARY),
              'reconfigure: start [theta_rel_deg, spin 1, spin 2, Lambda 1, Lambda 2, '
              'rate 1, rate 2]; NaN = free', size=7, check=_finite_or_nan),
    ParamSpec('end', list(NOMINAL_BOUNDARY),
              'reconfigure: end conditions, same layout; NaN = free', size=7,
              check=_finite_or_nan),
    ParamSpec('cost', maneuvers.RECONFIGURE_COST, 'reconfigure: cost',
              choices=('min_time', 'acceleration')),
    ParamSpec('final_time', 0.0, 'reconfigure: fixed final time (<= 0: free)', 'tau',
              low=-1.0, high=200.0),
    ParamSpec('n_intervals', ManeuverProblem.n_intervals,
              'Collocation intervals of the final solve', '', low=4, high=5000),
    ParamSpec('tension_bounds', list(ManeuverProblem.tension_bounds),
              'Lower and upper tension bound', 'm w^2 L', size=2, low=0.0, high=1e6,
              check=_pair_increasing),
    ParamSpec('weights', list(ManeuverProblem.weights),
              'W1 (angular) and W2 (length) acceleration weights', '', size=2, low=0.0,
              high=1e6),
    ParamSpec('min_length', ManeuverProblem.min_length,
              'Path constraint on every tether length', 'L', low=1e-4, high=0.99),
    ParamSpec('theta_rel_bounds_deg', list(ManeuverProblem.theta_rel_bounds_deg),
              'Path bounds on theta_1 - theta_2', 'deg', size=2, low=-180.0, high=0.0,
              check=_pair_increasing),
    ParamSpec('search.starts', SearchSettings.starts, 'Initial orientations tried', '',
              low=1, high=200),
    ParamSpec('search.coarse_intervals', SearchSettings.coarse_intervals,
              'Collocation intervals of the search', '', low=4, high=2000),
    ParamSpec('search.workers', SearchSettings.workers,
              'Parallel solver processes (0: one per core)', '', low=0, high=256),
    ParamSpec('search.tau_f_guess', SearchSettings.tau_f_guess,
              'Initial guess of a free final time', 'tau', low=0.01, high=200.0),
    ParamSpec('search.max_wall_time_s', SearchSettings.max_wall_time_s,
              'IPOPT wall-time limit per solve', 's', low=0.1, high=86400.0),
    ParamSpec('search.max_iter', SearchSettings.max_iter, 'IPOPT iteration limit per solve', '',
              low=1, high=100000),
    ParamSpec('validation.control_period_s', 1.0,
              'Control period the plan is sampled on (commanded lengths and reference) and '
              'validated with (match the simulator)', 's', low=1e-3, high=600.0),
    ParamSpec('validation.tolerance', SearchSettings.validation_tolerance,
              'Largest accepted state difference between flown and collocated plans',
              'nondimensional', low=1e-9, high=10.0),
)


def problem_and_settings(values: Mapping[str, Any]) -> tuple[ManeuverProblem, SearchSettings]:
    """Return the problem and search settings a set of planner parameter values asks for."""
    scaling = scaling_from(values)
    config = {
        'maneuver': values['maneuver'], 'masses': scaling.masses_kg,
        'n_intervals': values['n_intervals'], 'min_length': values['min_length'],
        'theta_rel_bounds_deg': values['theta_rel_bounds_deg'],
        'weights': values['weights'], 'closed': values['closed_formation'],
        'tension_bounds': values['tension_bounds'], 'spin_rate': values['spin_rate'],
        'duration_orbits': values['duration_orbits'],
        'final_lambda_3': values['final_lambda_3'], 'start': values['start'],
        'end': values['end'], 'cost': values['cost'], 'final_time': values['final_time'],
    }
    settings = SearchSettings(
        starts=values['search.starts'], coarse_intervals=values['search.coarse_intervals'],
        workers=values['search.workers'], tau_f_guess=values['search.tau_f_guess'],
        k1=values['k1'], k2=values['k2'], feedback=values['libration_feedback'],
        lqr_weights=weights_from(values),
        control_period=scaling.to_tau(values['validation.control_period_s']),
        validation_tolerance=values['validation.tolerance'],
        max_wall_time_s=values['search.max_wall_time_s'], max_iter=values['search.max_iter'])
    return build_problem(config), settings


def _flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    flat = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def _coerce(spec: ParamSpec, value: Any, where: str) -> Any:
    """Apply ROS typing rules: a double needs a decimal point, arrays hold doubles."""
    kind = type(spec.default)
    if isinstance(spec.default, list):
        if not isinstance(value, list) or not all(isinstance(v, float) for v in value):
            raise ConfigurationError(
                f'{where}{spec.name}: expected a list of doubles (write 1.0, not 1), '
                f'got {value!r}')
        return value
    if kind is float and not isinstance(value, float):
        raise ConfigurationError(
            f'{where}{spec.name}: expected a double (write 1.0, not 1), got {value!r}')
    if kind is not float and not isinstance(value, kind):
        raise ConfigurationError(f'{where}{spec.name}: expected {kind.__name__}, got {value!r}')
    return value


def load_planner_values(path: str, overrides: Sequence[str] = (),
                        node: str = 'planner') -> dict[str, Any]:
    """Read, merge (``/**`` then the node's section, then overrides) and validate.

    Parameters
    ----------
    path : str
        ROS parameter file.
    overrides : sequence of str
        ``name:=value`` strings (YAML values, as on the ros2 command line).

    Raises
    ------
    ConfigurationError
        For an unreadable file, unknown or mistyped names, or invalid values.
    """
    try:
        with open(path, encoding='utf-8') as f:
            document = yaml.safe_load(f) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigurationError(f'cannot read parameter file {path}: {exc}') from exc
    if not isinstance(document, Mapping):
        raise ConfigurationError(f'{path}: not a ROS parameter file')
    specs = {s.name: s for s in PLANNER_SPECS}
    values = {s.name: s.default for s in PLANNER_SPECS}
    for section in ('/**', node, '/' + node):
        params = (document.get(section) or {}).get('ros__parameters', {})
        for name, value in _flatten(params).items():
            if name in specs:
                values[name] = _coerce(specs[name], value, f'{path} [{section}] ')
    for rule in overrides:
        name, sep, text = rule.partition(':=')
        if not sep or name not in specs:
            raise ConfigurationError(
                f'override {rule!r}: expected name:=value with a planner parameter name')
        values[name] = _coerce(specs[name], yaml.safe_load(text), 'override ')
    errors = [f'{n}: {r}' for n, r in ((n, specs[n].validate(v)) for n, v in values.items())
              if r]
    if errors:
        raise ConfigurationError('invalid parameters: ' + '; '.join(errors))
    return values


def plan_contract(result: PlanResult, values: Mapping[str, Any], start_time_s: float,
                  next_replan_s: float = 0.0) -> PlanContract:
    """Return what a validated plan was made for, from the parameters it came from."""
    eq22 = result.validation_eq22
    return PlanContract(
        start_time_s=start_time_s, k1=values['k1'], k2=values['k2'],
        control_period_s=values['validation.control_period_s'],
        libration_feedback=values['libration_feedback'], weights=weights_from(values),
        validation_error=result.validation.max_state_error,
        validation_error_eq22=eq22.max_state_error if eq22 is not None else math.nan,
        next_replan_s=next_replan_s)


def plan_record(result: PlanResult, values: Mapping[str, Any]) -> dict[str, Any]:
    """Return the plan.json content: the plan's summary and the parameters it came from.

    ``validated_for`` names the law the commanded lengths were made and validated for
    (the controller reports flying them with another one).
    """
    record = result.summary()
    record['validated_for'] = {
        'k1': values['k1'], 'k2': values['k2'],
        'libration_feedback': values['libration_feedback'],
        'lqr_weights': dataclasses.asdict(weights_from(values)),
        'control_period_s': values['validation.control_period_s']}
    record['parameters'] = dict(values)
    return record
