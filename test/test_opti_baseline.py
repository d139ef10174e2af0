"""The Opti baseline of the planner benchmark: a second transcription of the same problems.

Written apart from planning.transcription (Opti's constraint stack, one symbolic expression
per interval), its optimum must satisfy every constraint of the planner's transcription
on the same grid with the same cost, be a stationary point the planner's solver accepts
at once, and reproduce the paper's minimum spin-up time (1.5032, doc/model.md). Where a
plain search finds a better optimum than a narrow search of the planner's would, the
planner as shipped must find it too.
"""

from __future__ import annotations

import math
import os

from bench.opti_baseline import BASELINES, opti_search
import pytest
from tether_formation.planning.maneuvers import build_problem
from tether_formation.planning.planner import _nlp, Planner
from tether_formation.planning.settings import problem_and_settings, SearchSettings
from tether_formation.schemas.planner import load_planner_values
from tether_formation.tools.sweep import cases

N = 30
CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config')


@pytest.mark.parametrize('config', [{'maneuver': 'spin_up'},
                                    {'maneuver': 'deploy', 'spin_rate': 2.0},
                                    {'maneuver': 'retrieve', 'spin_rate': 5.0}])
def test_the_baselines_optimum_is_an_optimum_of_the_planners_transcription(config):
    problem = build_problem(config)
    search = opti_search(problem, starts=1, n_intervals=N)
    assert search.statuses == ['Solve_Succeeded']
    nlp, solver = _nlp(problem, N, SearchSettings())
    w = nlp.pack(search.states, search.mid_states, search.tensions, search.tau_f)
    # Feasible in the other transcription to IPOPT's default tolerance (1e-8)...
    assert nlp.violation(w) < 1e-7
    # ...at the same cost...
    assert nlp.cost(w) == pytest.approx(search.cost, rel=1e-9)
    # ...and stationary there: the planner's solver, started at it, stays.
    own = nlp.solve(w, solver=solver)
    assert own.converged
    assert own.cost == pytest.approx(search.cost, rel=1e-6)


@pytest.mark.parametrize('kind', sorted(BASELINES))
def test_the_baselines_best_spin_up_is_the_papers_time(kind):
    search = opti_search(build_problem({'maneuver': 'spin_up'}), starts=2, n_intervals=100,
                         options=BASELINES[kind])
    assert sum(math.isfinite(c) for c in search.costs) >= 1
    assert search.cost == pytest.approx(1.5032, abs=2e-4)
    assert search.cost == min(c for c in search.costs if math.isfinite(c))
    assert search.wall_s > 0.0


def test_the_planner_finds_the_plain_searchs_better_deployment_at_5_rev_per_orbit():
    """The sweep's one-orbit deployment at 5 rev/orbit, where the basins are narrow.

    Of a plain 12-start search with the adaptive barrier, only the start at 120 deg
    reaches 51.4594 (the others 51.639 and 51.696); searching 6 orientations, 30 deg
    apart, the planner reached 51.639 only.
    """
    overrides = {name: o for name, _, o in cases()}['deploy_s5_o1']
    problem, settings = problem_and_settings(load_planner_values(
        os.path.join(CONFIG, 'deploy.yaml'), overrides))
    plain = opti_search(problem, options=BASELINES['adaptive'], orientations_deg=[120.0])
    assert plain.statuses == ['Solve_Succeeded']
    assert plain.cost == pytest.approx(51.4594, abs=1e-4)
    planner = Planner(settings)
    try:
        result = planner.plan(problem)
    finally:
        planner.close()
    assert result.ok, result.message
    # Both on 100 intervals (the planner's error estimate needs no refinement here): the
    # same optimum agrees to 1e-8; the next one up is 0.35 % dearer.
    assert result.solution.times.size == 2 * problem.n_intervals + 1
    assert result.solution.cost <= plain.cost * (1.0 + 1e-6)
