"""The Opti baseline of the planner benchmark: a second transcription of the same problems.

Written apart from planning.transcription (Opti's constraint stack, one symbolic expression
per interval), its optimum must satisfy every constraint of the planner's transcription
on the same grid with the same cost, be a stationary point the planner's solver accepts
at once, and reproduce the paper's minimum spin-up time (1.5032, doc/model.md).
"""

from __future__ import annotations

import math

from bench.opti_baseline import BASELINES, opti_search
import pytest
from tether_formation.planning.maneuvers import build_problem
from tether_formation.planning.planner import _nlp
from tether_formation.planning.settings import SearchSettings

N = 30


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
