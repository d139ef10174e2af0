"""The end of a recorded run: what the recorder waits for before it stops (ROS-free).

The end comes on formation/run_status. Counters change until then (a replan timeout in
the last second, say) but /diagnostics comes once a period, so the recorder waits, for at
most FINAL_STATE_WAIT_S, for the final state the run status names and for one more report
of every node that reported lately: node_reports in the summary then holds each node's
counts at the end. The recorder node feeds it the reports and the run statuses it
receives, and asks it on a timer whether it may stop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from .run_record import RunRecord
from ..world.run_protocol import EndReason, RunState, RunStatus

# Longest wall wait after the end for the final state and the nodes' last reports, s.
FINAL_STATE_WAIT_S = 3.0
# A node that reported within this wall time before the end is waited for, s.
REPORTING_NODE_S = 5.0

_ENDED = (RunState.FINISHED, RunState.HALTED)


@dataclass(frozen=True)
class Stop:
    """The recorder may stop; what it waited for in vain, if anything.

    Attributes
    ----------
    final_state_missing : bool
        The final state never arrived (the wait ran out).
    unreported : tuple of str
        The nodes whose report after the end never came, sorted.
    """

    final_state_missing: bool = False
    unreported: tuple[str, ...] = ()


class RunEnd:
    """The last reports of the nodes, the end of the run, and when the recording stops.

    Parameters
    ----------
    simulator_name : str
        Fully qualified name of the simulator, whose reports give the halt reason.
    own_name : str
        Fully qualified name of the recorder, whose own reports are not waited for.

    Attributes
    ----------
    run_state : str
        The run's state on run_status (``unknown`` before the first).
    end_reason : EndReason
        Why the run ended, from run_status.
    steps : int or None
        Steps of the run, from run_status.
    halt_reason : str
        The simulator's halt reason in words, from its reports.
    final_stamp_ns : int or None
        Stamp of the final state, once the run has ended.
    deadline_s : float or None
        Wall time after which the recording stops whatever is missing.
    awaited : set of str
        After the end: the nodes whose next report is still awaited.
    reports : dict
        The latest report of each node: level, message and values.
    """

    def __init__(self, simulator_name: str, own_name: str) -> None:
        self.simulator_name = simulator_name
        self.own_name = own_name
        self.run_state = 'unknown'
        self.end_reason = EndReason.NONE
        self.steps: int | None = None
        self.halt_reason = ''
        self.simulator_values: dict[str, str] = {}
        self.final_stamp_ns: int | None = None
        self.deadline_s: float | None = None
        self.awaited: set[str] = set()
        self.reports: dict[str, dict[str, str]] = {}
        self.report_wall: dict[str, float] = {}

    def on_report(self, name: str, level: str, message: str, values: Mapping[str, str],
                  now_s: float) -> None:
        """Take one node's /diagnostics status received at wall time ``now_s``."""
        self.reports[name] = {'level': level, 'message': message, **values}
        self.report_wall[name] = now_s
        if name != self.simulator_name:
            self.awaited.discard(name)
            return
        # For people: the reason in words (the end itself is on run_status).
        self.simulator_values = dict(values)
        self.halt_reason = self.simulator_values.get('halt_reason', self.halt_reason)
        if self._simulator_ended():
            self.awaited.discard(name)

    def on_run_status(self, labels: Sequence[str], values: Sequence[float], now_s: float,
                      stop_with_simulator: bool = True) -> None:
        """Take a formation/run_status received at wall time ``now_s``.

        Once it says the run ended, and ``stop_with_simulator``, the wait for the final
        state and the last reports begins.

        Raises
        ------
        ValueError
            The status cannot be read; nothing changes.
        """
        status = RunStatus.from_labelled_values(labels, values)
        self.run_state, self.end_reason, self.steps = \
            status.state.value, status.end_reason, status.steps
        if status.state.ended and self.deadline_s is None and stop_with_simulator:
            self.final_stamp_ns = status.stamp_ns
            self.deadline_s = now_s + FINAL_STATE_WAIT_S
            self.awaited = {n for n, wall in self.report_wall.items()
                            if n != self.own_name and now_s - wall < REPORTING_NODE_S}
            if self._simulator_ended():
                self.awaited.discard(self.simulator_name)

    def stop(self, record: RunRecord, truth: RunRecord, now_s: float) -> Stop | None:
        """Return whether the recording may stop at wall time ``now_s`` (None: not yet).

        It may once the final state is in ``record`` (and in ``truth``, when the true
        state is recorded) and every awaited report came, or once the wait ran out.
        """
        if self.deadline_s is None:
            return None
        have_final = all(r.last_stamp is not None and r.last_stamp >= self.final_stamp_ns
                         for r in (record, truth) if r is record or r.states)
        if have_final and not self.awaited:
            return Stop()
        if now_s > self.deadline_s:
            return Stop(not have_final, tuple(sorted(self.awaited)))
        return None

    def summary(self) -> dict[str, Any]:
        """Return the summary's steps, run state, end reason and halt reason."""
        out: dict[str, Any] = {}
        if self.steps is not None and self.end_reason != EndReason.NONE:
            out['steps'] = self.steps  # exact, from the run's end on run_status
        elif 'steps' in self.simulator_values:  # interrupted: the latest report's count
            out['steps'] = int(self.simulator_values['steps'])
        out['run_state'] = self.run_state
        out['end_reason'] = self.end_reason.value
        out['halt_reason'] = self.halt_reason
        return out

    def _simulator_ended(self) -> bool:
        return self.simulator_values.get('run_state') in _ENDED
