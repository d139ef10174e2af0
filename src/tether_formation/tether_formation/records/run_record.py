"""Accumulates a flown run and summarises it (ROS-free; fed by the recorder node)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..dynamics.geometry import relative_angle

# Commands and states are matched by stamp; keep this many unmatched ones of each.
_MATCH_WINDOW = 256


class RunRecord:
    """Running statistics of a flown run in nondimensional units."""

    def __init__(self) -> None:
        self.first_stamp: int | None = None
        self.last_stamp: int | None = None
        self.last_state: np.ndarray | None = None
        self.last_lengths = (np.zeros(3), np.zeros(3))
        self.first_wall: float | None = None
        self.second_wall: float | None = None
        self.last_wall: float | None = None
        self.states = 0
        self.commands = 0
        self.matched = 0
        self.max_length_error = np.zeros(3)
        self.length_min = np.full(3, np.inf)
        self.length_max = np.full(3, -np.inf)
        self.spin_min = np.full(2, np.inf)
        self.spin_max = np.full(2, -np.inf)
        self.tension_min = np.full(3, np.inf)
        self.tension_max = np.full(3, -np.inf)
        self._lengths_at: dict[int, np.ndarray] = {}
        self._commanded_at: dict[int, np.ndarray] = {}

    def add_state(self, stamp_ns: int, x: np.ndarray, lengths: np.ndarray,
                  length_rates: np.ndarray, tensions: np.ndarray, wall: float) -> None:
        """Record a state with its three lengths and rates (a repeated stamp counts once)."""
        if self.last_stamp is not None and stamp_ns <= self.last_stamp:
            return
        if self.first_stamp is None:
            self.first_stamp, self.first_wall = stamp_ns, wall
        self.last_stamp, self.last_wall, self.last_state = stamp_ns, wall, np.array(x)
        self.states += 1
        if self.states == 2:
            self.second_wall = wall
        lam = np.asarray(lengths, dtype=float)
        self.last_lengths = (lam, np.asarray(length_rates, dtype=float))
        self.length_min = np.minimum(self.length_min, lam)
        self.length_max = np.maximum(self.length_max, lam)
        self.spin_min = np.minimum(self.spin_min, x[4:6])
        self.spin_max = np.maximum(self.spin_max, x[4:6])
        if self.states > 1:  # the first state carries no applied tension yet
            self.tension_min = np.minimum(self.tension_min, tensions)
            self.tension_max = np.maximum(self.tension_max, tensions)
        self._match(stamp_ns, lam, self._lengths_at, self._commanded_at, lengths_first=True)

    def add_command(self, stamp_ns: int, lambda_c: np.ndarray) -> None:
        """Record the commanded lengths that answered the state at ``stamp_ns``."""
        self.commands += 1
        self._match(stamp_ns, np.asarray(lambda_c, dtype=float), self._commanded_at,
                    self._lengths_at, lengths_first=False)

    def _match(self, stamp_ns: int, value: np.ndarray, mine: dict, other: dict,
               lengths_first: bool) -> None:
        if stamp_ns in other:
            partner = other.pop(stamp_ns)
            self.matched += 1
            lam, lam_c = (value, partner) if lengths_first else (partner, value)
            err = np.abs(lam - lam_c)
            err[~np.isfinite(err)] = 0.0
            self.max_length_error = np.maximum(self.max_length_error, err)
            return
        mine[stamp_ns] = value
        while len(mine) > _MATCH_WINDOW:
            mine.pop(next(iter(mine)))

    def summary(self) -> dict[str, Any]:
        """Return the run summary, in nondimensional values with times in seconds."""
        out: dict[str, Any] = {'steps': max(self.states - 1, 0), 'states': self.states,
                               'commands': self.commands,
                               # Each state but the last is answered: any more unanswered
                               # ones are commands this record (or the run) lost.
                               'states_without_command': max(self.states - 1 - self.matched,
                                                             0)}
        if self.last_state is None:
            out.update({'final_state': None, 'sim_time_s': 0.0, 'wall_time_s': 0.0,
                        'max_length_error': [0.0, 0.0, 0.0]})
            return out
        x = self.last_state
        lam, dlam = self.last_lengths
        out['final_state'] = {
            'theta_rel_deg': math.degrees(relative_angle(x)),
            'theta_1_rad': float(x[0]),
            'spin_rates': x[4:6].tolist(),
            'lengths': lam.tolist(),
            'length_rates': dlam.tolist(),
        }
        out['max_length_error'] = self.max_length_error.tolist()
        out['lengths'] = {'min': self.length_min.tolist(), 'max': self.length_max.tolist()}
        out['spin_rates'] = {'min': self.spin_min.tolist(), 'max': self.spin_max.tolist()}
        if self.states > 1:
            out['tensions'] = {'min': self.tension_min.tolist(),
                               'max': self.tension_max.tolist()}
        out['sim_time_s'] = (self.last_stamp - self.first_stamp) * 1e-9
        out['wall_time_s'] = float(self.last_wall - self.first_wall)
        # From the first integrated state on, so that discovery time does not count.
        stepping = self.last_wall - self.second_wall if self.second_wall is not None else 0.0
        out['step_rate_hz'] = (self.states - 2) / stepping if stepping > 0.0 else 0.0
        return out
