"""What the planner node records: plan.json, the failures and its reported figures.

plan.json (the plan in force and its replans) and the failure record are for readers
that act on them without parsing a log: the flight report and the flight supervisor.
"""

from __future__ import annotations

from typing import Any, Callable

from .planner import PlanResult
from ..records.json_file import write_json


def plan_figures(result: PlanResult) -> dict[str, Any]:
    """Return the figures of the last good plan the planner reports on /diagnostics."""
    sol = result.solution
    return {'last_plan': result.problem.name, 'last_tau_f': sol.tau_f,
            'last_cost': sol.cost,
            'last_validation_error': result.validation.max_state_error,
            'last_solve_time_s': result.total_time_s,
            'last_intervals': sol.layout.n if sol.layout is not None else 0,
            'last_collocation_error': result.collocation_error.max
            if result.collocation_error is not None else 0.0}


def replan_entry(t_s: float, result: PlanResult) -> dict[str, Any]:
    """Return plan.json's entry of the replan at ``t_s`` (s) that gave ``result``.

    ``masses_kg`` are those it planned with (the estimated ones when it took an estimate).
    """
    entry: dict[str, Any] = {'time_s': t_s, 'status': result.status,
                             'message': result.message, 'total_time_s': result.total_time_s,
                             'masses_kg': [float(m) for m in result.problem.masses]}
    if result.solution is not None:
        entry.update({'cost_to_go': result.solution.cost,
                      'iterations': result.solution.iterations,
                      'solve_time_s': result.solution.solve_time_s})
    if result.ok:
        entry['validation_error'] = result.validation.max_state_error
    return entry


class PlanFiles:
    """Keeps and writes the planner's records (an empty path writes nothing).

    Parameters
    ----------
    report : callable
        Receives the reason a file could not be written.
    """

    def __init__(self, report: Callable[[str], None]) -> None:
        self.report = report
        self.record: dict[str, Any] | None = None
        self.failures: list[dict[str, str]] = []

    def plan(self, path: str, record: dict[str, Any]) -> None:
        """Start plan.json anew with a published plan's record."""
        self.record = {**record, 'replans': []}
        self._write('plan_file', path, self.record)

    def replan(self, path: str, entry: dict[str, Any]) -> None:
        """Add a replan's entry to plan.json (when a plan was written)."""
        if self.record is not None:
            self.record['replans'].append(entry)
            self._write('plan_file', path, self.record)

    def failure(self, path: str, name: str, status: str, message: str,
                plan_in_force: bool) -> None:
        """Add a plan that was not published to the failure record."""
        if path:
            self.failures.append({'problem': name, 'status': status, 'message': message})
            self._write('failure_file', path,
                        {'failures': self.failures, 'plan_in_force': plan_in_force})

    def _write(self, parameter: str, path: str, content: dict[str, Any]) -> None:
        if not path:
            return
        try:
            write_json(path, content)
        except OSError as exc:
            self.report(f'{parameter}: cannot write {path}: {exc}')
