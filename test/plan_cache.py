"""One cache of plans for the whole test run, keyed by the problem and the settings.

Planning is much of the suite's time, and test files plan the same maneuvers with the same
settings: the first to ask gets the planner's result, the others that same result. The
key is the problem and the search settings themselves (frozen dataclasses, compared by
value), so a plan is shared only where the planner would have been asked the same thing.
A shared result must not be changed by the tests that read it.
"""

from __future__ import annotations

from tether_formation.planning.planner import Planner, PlanResult, SearchSettings
from tether_formation.planning.problem import ManeuverProblem

_PLANS: dict[tuple[ManeuverProblem, SearchSettings], PlanResult] = {}


def cached_plan(problem: ManeuverProblem, settings: SearchSettings) -> PlanResult:
    """Return the plan of ``problem`` with ``settings``, planned once per test run."""
    key = (problem, settings)
    if key not in _PLANS:
        planner = Planner(settings)
        try:
            _PLANS[key] = planner.plan(problem)
        finally:
            planner.close()
    return _PLANS[key]
