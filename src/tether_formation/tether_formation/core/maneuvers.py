"""The maneuvers of SPEC.md section 2 as problems, built from configuration values."""

from __future__ import annotations

import math
from typing import Any, Mapping

from .problem import Boundary, ManeuverProblem
from .state import theta_rel_for_lambda_3

MANEUVERS = ('spin_up', 'despin_reshape', 'deploy', 'retrieve', 'reconfigure')


def _boundary(values: Any, lambda_3: float | None = None) -> Boundary:
    """Boundary from a 7-list in which NaN (or None) marks a free component."""
    vec = [None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)
           for v in values]
    return Boundary.from_vector(vec, lambda_3=lambda_3)


def build_problem(config: Mapping[str, Any]) -> ManeuverProblem:
    """Build the problem a configuration asks for.

    Keys (nondimensional; missing ones take the paper's values): ``maneuver``, ``masses``,
    ``n_intervals``, ``tension_bounds`` [2], ``weights`` [2], ``min_length``,
    ``theta_rel_bounds_deg`` [2]; for deploy/retrieve ``spin_rate`` (rev/orbit) and
    ``duration_orbits``; for despin_reshape ``final_lambda_3``; for reconfigure
    ``start`` [7], ``end`` [7] (NaN = free), ``cost``, ``final_time`` (<= 0: free).

    Raises
    ------
    ValueError
        For an unknown maneuver or a malformed value (the message names the key).
    """
    name = config.get('maneuver')
    if name not in MANEUVERS:
        raise ValueError(f'maneuver: unknown {name!r}; expected one of {list(MANEUVERS)}')
    common = {
        'name': name,
        'masses': tuple(float(v) for v in config.get('masses', (100.0, 100.0, 100.0))),
        'n_intervals': int(config.get('n_intervals', 100)),
        'min_length': float(config.get('min_length', 0.01)),
        'theta_rel_bounds_deg': tuple(config.get('theta_rel_bounds_deg', (-179.0, -1.0))),
        'weights': tuple(float(v) for v in config.get('weights', (1.0, 1.0))),
        'closed': bool(config.get('closed', True)),
    }
    if name == 'spin_up':
        return ManeuverProblem(
            start=_boundary([-120.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0]),
            end=_boundary([-120.0, 3.0, 3.0, 1.0, 1.0, 0.0, 0.0]), cost='min_time',
            tension_bounds=tuple(config.get('tension_bounds', (0.01, 2.0))), **common)
    if name == 'despin_reshape':
        lam3 = float(config.get('final_lambda_3', 1.5))
        theta_rel_for_lambda_3(1.0, 1.0, lam3)  # raises if no triangle closes
        return ManeuverProblem(
            start=_boundary([-120.0, 3.0, 3.0, 1.0, 1.0, 0.0, 0.0]),
            end=_boundary([None, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0], lambda_3=lam3),
            cost='min_time', tension_bounds=tuple(config.get('tension_bounds', (0.01, 2.0))),
            **common)
    if name in ('deploy', 'retrieve'):
        spin = float(config.get('spin_rate', 2.0))
        orbits = float(config.get('duration_orbits', 1.0))
        short = [-120.0, spin, spin, 0.1, 0.1, 0.0, 0.0]
        long = [-120.0, spin, spin, 1.0, 1.0, 0.0, 0.0]
        start, end = (short, long) if name == 'deploy' else (long, short)
        return ManeuverProblem(
            start=_boundary(start), end=_boundary(end), cost='acceleration',
            final_time=2.0 * math.pi * orbits,
            tension_bounds=tuple(config.get('tension_bounds', (0.01, 100.0))), **common)
    final_time = float(config.get('final_time', 0.0))
    return ManeuverProblem(
        start=_boundary(config['start']), end=_boundary(config['end']),
        cost=str(config.get('cost', 'acceleration')),
        final_time=final_time if final_time > 0.0 else None,
        tension_bounds=tuple(config.get('tension_bounds', (0.01, 100.0))), **common)
