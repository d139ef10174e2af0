"""The maneuvers of doc/model.md as problems, built from configuration values."""

from __future__ import annotations

import math
from typing import Any, Mapping

from .problem import Boundary, ManeuverProblem, NOMINAL_BOUNDARY
from ..dynamics.geometry import theta_rel_for_lambda_3

MANEUVERS = ('spin_up', 'despin_reshape', 'deploy', 'retrieve', 'reconfigure')
# The problem's own defaults (masses, grid, bounds, weights) are those of ManeuverProblem;
# these are the maneuvers' parameters.
SPIN_RATE = 2.0  # rev/orbit, of deploy and retrieve
DURATION_ORBITS = 1.0  # of deploy and retrieve
FINAL_LAMBDA_3 = 1.5  # L, of despin_reshape
RECONFIGURE_COST = 'acceleration'
# The acceleration-cost maneuvers allow far larger tensions than the minimum-time ones
# (whose bounds are ManeuverProblem's default).
ACCELERATION_TENSION_BOUNDS = (0.01, 100.0)


def _boundary(values: Any, lambda_3: float | None = None) -> Boundary:
    """Boundary from a 7-list in which NaN (or None) marks a free component."""
    vec = [None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)
           for v in values]
    return Boundary.from_vector(vec, lambda_3=lambda_3)


def _nominal(spin_rate: float | None = None, length: float | None = None) -> list[Any]:
    """Return the nominal boundary vector with another spin rate or length of tethers 1, 2."""
    vec = list(NOMINAL_BOUNDARY)
    if spin_rate is not None:
        vec[1:3] = [spin_rate, spin_rate]
    if length is not None:
        vec[3:5] = [length, length]
    return vec


def build_problem(config: Mapping[str, Any]) -> ManeuverProblem:
    """Build the problem a configuration asks for.

    Keys (nondimensional; missing ones take the paper's values): ``maneuver``, ``masses``,
    ``n_intervals``, ``tension_bounds`` [2], ``weights`` [2], ``min_length``,
    ``theta_rel_bounds_deg`` [2]; for deploy/retrieve ``spin_rate`` (rev/orbit),
    ``duration_orbits`` and ``tension_floor_spin_fraction`` (the lower tension bound is
    at least this times ``spin_rate^2``, the scale of the tensions at that spin; 0:
    none); for despin_reshape ``final_lambda_3``; for reconfigure ``start`` [7],
    ``end`` [7] (NaN = free), ``cost``, ``final_time`` (<= 0: free).

    Raises
    ------
    ValueError
        For an unknown maneuver or a malformed value (the message names the key).
    """
    name = config.get('maneuver')
    if name not in MANEUVERS:
        raise ValueError(f'maneuver: unknown {name!r}; expected one of {list(MANEUVERS)}')
    default = ManeuverProblem
    common = {
        'name': name,
        'masses': tuple(float(v) for v in config.get('masses', default.masses)),
        'n_intervals': int(config.get('n_intervals', default.n_intervals)),
        'min_length': float(config.get('min_length', default.min_length)),
        'theta_rel_bounds_deg': tuple(config.get('theta_rel_bounds_deg',
                                                 default.theta_rel_bounds_deg)),
        'weights': tuple(float(v) for v in config.get('weights', default.weights)),
        'closed': bool(config.get('closed', default.closed)),
    }
    if name in ('spin_up', 'despin_reshape'):
        bounds = tuple(config.get('tension_bounds', default.tension_bounds))
    else:
        bounds = tuple(config.get('tension_bounds', ACCELERATION_TENSION_BOUNDS))
    if name == 'spin_up':
        return ManeuverProblem(
            start=_boundary(_nominal()), end=_boundary(_nominal(spin_rate=3.0)),
            cost='min_time', tension_bounds=bounds, **common)
    if name == 'despin_reshape':
        lam3 = float(config.get('final_lambda_3', FINAL_LAMBDA_3))
        theta_rel_for_lambda_3(1.0, 1.0, lam3)  # raises if no triangle closes
        end = _nominal()
        end[0] = None  # the shape is fixed by lambda_3
        return ManeuverProblem(
            start=_boundary(_nominal(spin_rate=3.0)), end=_boundary(end, lambda_3=lam3),
            cost='min_time', tension_bounds=bounds, **common)
    if name in ('deploy', 'retrieve'):
        spin = float(config.get('spin_rate', SPIN_RATE))
        orbits = float(config.get('duration_orbits', DURATION_ORBITS))
        floor = float(config.get('tension_floor_spin_fraction', 0.0)) * spin ** 2
        if floor > bounds[0]:
            if floor >= bounds[1]:
                raise ValueError(f'tension_floor_spin_fraction: the floor {floor:g} at '
                                 f'{spin:g} rev/orbit reaches the upper tension bound '
                                 f'{bounds[1]:g}')
            bounds = (floor, bounds[1])
        short, long = _nominal(spin, length=0.1), _nominal(spin)
        start, end = (short, long) if name == 'deploy' else (long, short)
        return ManeuverProblem(
            start=_boundary(start), end=_boundary(end), cost='acceleration',
            final_time=2.0 * math.pi * orbits, tension_bounds=bounds, **common)
    final_time = float(config.get('final_time', 0.0))
    return ManeuverProblem(
        start=_boundary(config['start']), end=_boundary(config['end']),
        cost=str(config.get('cost', RECONFIGURE_COST)),
        final_time=final_time if final_time > 0.0 else None, tension_bounds=bounds, **common)
