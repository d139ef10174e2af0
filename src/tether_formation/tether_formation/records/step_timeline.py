"""Where a lockstep step's wall time goes, from time stamps taken in the flying nodes.

The simulator and the controller each mark, on the monotonic clock that all processes of
a machine share, when a message arrives in its callback and when its answer leaves (before
and after the publish call). Keyed by the state's stamp, the two timelines of one run
split every step's period into six consecutive parts that add up to it exactly::

    simulator publishes state s ─► controller callback ─► controller publish ─►
    simulator callback (integration, checks) ─► simulator publish of state s + dt

so that "DDS and the executors" is measured per direction, not left over as a remainder.
ROS-free: the nodes only call :meth:`StepTimeline.mark` and :meth:`StepTimeline.save`.
"""

from __future__ import annotations

import os
import time
from typing import Sequence

import numpy as np

# A timeline keeps this many marks per event (two orbits at 1 s are 11 354); later marks
# are counted, not kept.
MAX_MARKS = 1_000_000

SIMULATOR_EVENTS = ('command_in', 'state_out_begin', 'state_out_end')
CONTROLLER_EVENTS = ('state_in', 'command_out_begin', 'command_out_end')

# The parts of a step, in the order they happen, and what each holds.
PARTS = {
    'to_controller': 'state delivery to the controller: DDS, executor wake-up, take and '
                     'conversion of the message',
    'controller_callback': "the controller's callback up to its publish: parsing, the law, "
                           'Python',
    'controller_publish': "the controller's publish call (DDS write)",
    'to_simulator': 'command delivery to the simulator: DDS, executor wake-up, take and '
                    'conversion of the message',
    'simulator_callback': "the simulator's callback up to its publish: the integrator, "
                          'checks, Python',
    'simulator_publish': "the simulator's publish call of the state (DDS write)",
}


class StepTimeline:
    """Monotonic times of named events, keyed by the stamp of the message they concern.

    Parameters
    ----------
    events : sequence of str
        The event names, in the order of their indices for :meth:`mark`.
    """

    def __init__(self, events: Sequence[str]) -> None:
        self.events = tuple(events)
        self._keys: list[list[int]] = [[] for _ in self.events]
        self._times: list[list[int]] = [[] for _ in self.events]
        self.dropped = 0

    def mark(self, event: int, key_ns: int) -> None:
        """Record that event number ``event`` of the message stamped ``key_ns`` is now."""
        now = time.monotonic_ns()
        keys = self._keys[event]
        if len(keys) >= MAX_MARKS:
            self.dropped += 1
            return
        keys.append(key_ns)
        self._times[event].append(now)

    def arrays(self) -> dict[str, np.ndarray]:
        """Return the keys and the times of every event, as int64 arrays."""
        out: dict[str, np.ndarray] = {}
        for name, keys, times in zip(self.events, self._keys, self._times):
            out[f'{name}_key'] = np.asarray(keys, dtype=np.int64)
            out[f'{name}_ns'] = np.asarray(times, dtype=np.int64)
        return out

    def save(self, path: str) -> None:
        """Write the timeline to ``path`` (.npz), through a temporary file."""
        tmp = f'{path}.tmp.npz'
        np.savez(tmp, dropped=np.int64(self.dropped), **self.arrays())
        os.replace(tmp, path)


def _lookup(keys: np.ndarray, times: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """Return the time of the first mark of each wanted key (NaN where it has none)."""
    first_keys, first = np.unique(keys, return_index=True)
    at = np.clip(np.searchsorted(first_keys, wanted), 0, max(len(first_keys) - 1, 0))
    out = np.full(len(wanted), np.nan)
    if len(first_keys):
        hit = first_keys[at] == wanted
        out[hit] = times[first][at[hit]]
    return out


def step_parts(simulator: dict, controller: dict, period_ns: int) -> dict[str, np.ndarray]:
    """Split each lockstep step into the parts of :data:`PARTS`, in nanoseconds.

    Parameters
    ----------
    simulator, controller : dict
        The nodes' timelines as :meth:`StepTimeline.arrays` gives them (or as loaded
        from their files).
    period_ns : int
        The control period in simulated time: the stamp of the state that answers the
        command stamped s is s + period_ns.

    Returns
    -------
    dict
        One array per part (and ``'period'``, their sum), over the steps whose six marks
        are all present. Only the first mark of a stamp counts: a resend is not a step.
    """
    stamps = np.unique(simulator['command_in_key'])
    nxt = stamps + int(period_ns)

    def at(timeline: dict, event: str, keys: np.ndarray) -> np.ndarray:
        return _lookup(timeline[f'{event}_key'], timeline[f'{event}_ns'], keys)

    t = {
        'state_out_end': at(simulator, 'state_out_end', stamps),
        'state_in': at(controller, 'state_in', stamps),
        'command_out_begin': at(controller, 'command_out_begin', stamps),
        'command_out_end': at(controller, 'command_out_end', stamps),
        'command_in': at(simulator, 'command_in', stamps),
        'next_out_begin': at(simulator, 'state_out_begin', nxt),
        'next_out_end': at(simulator, 'state_out_end', nxt),
    }
    complete = np.all([np.isfinite(v) for v in t.values()], axis=0)
    t = {k: v[complete] for k, v in t.items()}
    parts = {
        'to_controller': t['state_in'] - t['state_out_end'],
        'controller_callback': t['command_out_begin'] - t['state_in'],
        'controller_publish': t['command_out_end'] - t['command_out_begin'],
        'to_simulator': t['command_in'] - t['command_out_end'],
        'simulator_callback': t['next_out_begin'] - t['command_in'],
        'simulator_publish': t['next_out_end'] - t['next_out_begin'],
    }
    parts['period'] = t['next_out_end'] - t['state_out_end']
    return parts


def summary_us(parts: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Return the mean and median of each part (us) and its share of the mean period."""
    period = float(np.mean(parts['period'])) if len(parts['period']) else float('nan')
    return {name: {'mean_us': float(np.mean(v)) * 1e-3, 'median_us': float(np.median(v)) * 1e-3,
                   'share': float(np.mean(v)) / period}
            for name, v in parts.items() if len(v)}
