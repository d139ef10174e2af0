"""The planner's parameters: one schema for the planner node and the offline tools.

Maneuver files are ROS parameter files. The offline tools (plan.sh, sweep, campaigns)
read their shared and ``planner`` sections here, without ROS, typed as rclpy types them,
validate them with the same schema as the node, and build the same problem and search
settings from them (planning.settings).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

from .shared import FORMATION_SPECS, LAW_SPECS
from ..interface.param_files import (
    is_shared_section, merged_sections, parameter_files, parameter_value, read_sections,
    section_node, unknown_name_reason,
)
from ..interface.param_schema import ConfigurationError, defaults, ParamSpec
from ..planning import maneuvers
from ..planning.maneuvers import MANEUVERS
from ..planning.problem import ManeuverProblem, NOMINAL_BOUNDARY
from ..planning.settings import SearchSettings


def _pair_increasing(value: Sequence[float]) -> str | None:
    return None if value[0] < value[1] else f'needs lower < upper, got {list(value)}'


def _not_empty(value: Sequence[float]) -> str | None:
    return None if len(value) > 0 else 'needs at least one value'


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
              'Collocation intervals of the starting grid of the final solve (refined from '
              'there until accuracy is met)', '', low=4, high=5000),
    ParamSpec('accuracy', SearchSettings.accuracy,
              'Largest accepted collocation error estimate of any interval (the state at '
              'one end of an interval against an accurate integration of the tensions of '
              'the plan from the other end, in plan.json collocation_error): the grid is '
              'refined where the estimate exceeds it until it is met (0: no refinement, '
              'the estimate is still made)', 'nondimensional', low=0.0, high=1.0),
    ParamSpec('refine.max_intervals', SearchSettings.max_intervals,
              'Most collocation intervals refinement may reach (accuracy is then reported '
              'as not met)', '', low=4, high=20000),
    ParamSpec('refine.max_rounds', SearchSettings.max_refinements,
              'Most refinement rounds, each a solve on a refined grid', '', low=0, high=50),
    ParamSpec('tension_bounds', list(ManeuverProblem.tension_bounds),
              'Lower and upper tension bound', 'm w^2 L', size=2, low=0.0, high=1e6,
              check=_pair_increasing),
    ParamSpec('tension_floor_spin_fraction', 0.0,
              'deploy and retrieve: the lower tension bound is at least this times '
              'spin_rate^2, the scale of the tensions of a formation spinning at spin_rate, '
              'so that a faster maneuver keeps its tethers further from slack (0: '
              'tension_bounds alone)', 'm w^2 L per (rev/orbit)^2', low=0.0, high=1.0),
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
    ParamSpec('search.mirror', SearchSettings.mirror,
              'Also search the time-reversed mirror image of the problem (deploy <-> '
              'retrieve, satellites 1 and 3 relabelled) from as many orientations, and '
              'map its optima back: both directions then get the better of the two'),
    ParamSpec('search.coarse_intervals', SearchSettings.coarse_intervals,
              'Collocation intervals of the search', '', low=4, high=2000),
    ParamSpec('search.workers', SearchSettings.workers,
              'Parallel solver processes (0: one per core)', '', low=0, high=256),
    ParamSpec('search.tau_f_guess', SearchSettings.tau_f_guess,
              'Initial guess of a free final time', 'tau', low=0.01, high=200.0),
    ParamSpec('search.tau_f_factors', list(SearchSettings.tau_f_factors),
              'A free final time is searched from each of these multiples of '
              'search.tau_f_guess (every orientation from each)', '', low=0.01, high=100.0,
              check=_not_empty),
    ParamSpec('search.refine_best', SearchSettings.refine_best,
              'Distinct optima of the search (cheapest first) solved again on n_intervals, '
              'in parallel; the cheapest that passes validation is kept (the coarse '
              'ranking can put the wrong one first, and an optimum on a bound may not fly)',
              '', low=1, high=50),
    ParamSpec('search.max_wall_time_s', SearchSettings.max_wall_time_s,
              'IPOPT wall-time limit per solve', 's', low=0.1, high=86400.0),
    ParamSpec('search.max_iter', SearchSettings.max_iter, 'IPOPT iteration limit per solve', '',
              low=1, high=100000),
    ParamSpec('control_period_s', 1.0,
              'Control period the plan is sampled on (commanded lengths and reference) and '
              "validated with: the simulator's control_period_s (config/formation.yaml "
              'states it once)', 's', low=1e-3, high=600.0),
    ParamSpec('validation.tolerance', SearchSettings.validation_tolerance,
              'Largest accepted state difference between flown and collocated plans',
              'nondimensional', low=1e-9, high=10.0),
)


# The node's own parameters besides those of the plan (the offline tools take only those).
PLANNER_NODE_SPECS = PLANNER_SPECS + (
    ParamSpec('plan_on_start', True,
              'Plan once at start-up (with start_from measured: on the first state)'),
    ParamSpec('plan_file', '',
              'Write the figures of each published plan (plan.json content) to this file; '
              'empty: none'),
    ParamSpec('failure_file', '',
              'Write the status and reason of each plan that was not published (JSON) to '
              'this file; empty: none'),
    ParamSpec('start_from', 'config',
              'Plan from the configured start (config) or the latest formation/state '
              '(measured)', choices=('config', 'measured')),
    ParamSpec('start_time_s', 0.0,
              'Simulated time at which a plan from the configured start begins, stamped on '
              'the plan. 0 stamps zero: the controller starts the plan at the next state it '
              'gets, so a controller restarted mid-maneuver would start it again. '
              '(start_from measured stamps the measured state.)', 's', low=0.0, high=1e9),
    ParamSpec('replan_period_s', 0.0,
              'Simulated time from the start of each plan to its replan from the measured '
              'state (0: no replanning)', 's', low=0.0, high=1e9),
    ParamSpec('replan_min_horizon_s', 600.0,
              'No replan is scheduled that would leave less of the plan than this; the '
              'last plan is then flown to its end', 's', low=0.0, high=1e9),
    ParamSpec('replan_with_estimate', True,
              'Replan with the masses of the latest formation/world_estimate (the '
              "controller's estimator) once one has arrived, so that the replan's tensions "
              'are those the estimated world applies; false: with the configured masses'),
    ParamSpec('replan_estimate_wait_s', 2.0,
              'Wall time a replan waits for the world estimate the controller sends at the '
              'state of its replan time (with replan_with_estimate, once estimates arrive); '
              "then it takes the latest. Keep it below the controller's replan_wait_s", 's',
              low=0.0, high=3600.0),
    ParamSpec('replan_max_wall_time_s', 10.0,
              'IPOPT wall-time limit of a replan (a waiting flight waits this long at most '
              'before the remainder of the plan in force is sent instead)', 's',
              low=1e-4, high=86400.0),
    ParamSpec('diagnostics_period_s', 1.0, 'Wall time between /diagnostics messages', 's',
              low=0.05, high=60.0),
)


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

    The file is read after the shared formation.yaml beside it (``parameter_files``).
    Each entry is typed as rclpy types it (:func:`..param_files.parameter_value`), as the
    planner node would be given it. Entries of the shared section that the planner does
    not declare are left to the other nodes.

    Parameters
    ----------
    path : str
        ROS parameter file.
    overrides : sequence of str
        ``name:=value`` strings (YAML values, as on the ros2 command line).
    node : str
        The section to read besides the shared one.

    Raises
    ------
    ConfigurationError
        For an unreadable file, a name of the node's section that the planner node does
        not declare, an override that names no planner parameter, or an invalid value.
    """
    files = parameter_files(path)
    try:
        file_sections = {file: read_sections(file) for file in files}
    except ValueError as exc:
        raise ConfigurationError(str(exc)) from exc
    specs = {s.name: s for s in PLANNER_SPECS}
    node_names = {s.name for s in PLANNER_NODE_SPECS} | {'use_sim_time'}
    values = defaults(PLANNER_SPECS)
    # Sections in the order rcl applies them, each merged over the files in their order.
    for section, file in [(section, file) for section in merged_sections(files)
                          for file in files if section in file_sections[file]]:
        shared = is_shared_section(section)
        if not shared and section_node(section) != node:
            continue
        try:
            # rclpy types a file's entry by the text of its YAML value.
            given = {name: parameter_value(str(value))
                     for name, value in file_sections[file][section].items()}
        except ValueError as exc:
            raise ConfigurationError(f'{file} [{section}]: {exc}') from exc
        unknown = set(given) - node_names
        if unknown and not shared:
            raise ConfigurationError(unknown_name_reason(
                node, unknown, node_names, f'section {section!r} of {file}'))
        for name in given.keys() & specs.keys():
            values[name] = _coerce(specs[name], given[name], f'{file} [{section}] ')
    for rule in overrides:
        name, sep, text = rule.partition(':=')
        if not sep or name not in specs:
            raise ConfigurationError(
                f'override {rule!r}: expected name:=value with a planner parameter name')
        try:
            value = parameter_value(text)
        except ValueError as exc:
            raise ConfigurationError(f'override {rule!r}: {exc}') from exc
        values[name] = _coerce(specs[name], value, 'override ')
    errors = [f'{n}: {r}' for n, r in ((n, specs[n].validate(v)) for n, v in values.items())
              if r]
    if errors:
        raise ConfigurationError('invalid parameters: ' + '; '.join(errors))
    return values
