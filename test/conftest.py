"""Shared fixtures: models with equal and unequal masses, random admissible states."""

from __future__ import annotations

import faulthandler
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.state import state_from_boundary

# No test of the suite takes ten minutes; one that runs for 20 has hung. The run then
# ends with every thread's stack printed, not at the CI's bound with no trace.
HUNG_TEST_S = 1200.0


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Run one test under the hang watchdog."""
    faulthandler.dump_traceback_later(HUNG_TEST_S, exit=True)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()


# pytest-xdist (scripts/test.sh) hands whole modules to the workers, each to the next one
# free, in the order collected: the longest go first, so that no worker is left alone at
# the end with one of them.
LONGEST_FIRST = ('test_integration_maneuver_faults', 'test_integration_replanning',
                 'test_integration_maneuver', 'test_campaign', 'test_integration_flight',
                 'test_campaign_dds', 'test_replan_estimate', 'test_integration_faults',
                 'test_plan_symmetry_accuracy',
                 'test_planner_core', 'test_opti_baseline')


def pytest_collection_modifyitems(items):
    """Collect the longest modules first (a stable sort: the rest as they come)."""
    def rank(item) -> int:
        name = item.module.__name__ if item.module is not None else ''
        return LONGEST_FIRST.index(name) if name in LONGEST_FIRST else len(LONGEST_FIRST)
    items.sort(key=rank)


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# What only a test of the integration tier may start (pytest.ini describes the tiers).
_PROGRAM_DIRS = tuple(os.path.join(ROOT, d) + os.sep for d in ('scripts', 'install'))
_SEPARATE_TIERS = ('integration', 'flake8', 'linter')


@pytest.fixture(autouse=True)
def _tier_starts_no_programs(request, monkeypatch):
    """Refuse, outside the integration tier, to start a script, an executable or Python.

    A compiler or a worker pool the library runs itself is left alone.
    """
    if any(request.node.get_closest_marker(m) for m in _SEPARATE_TIERS):
        yield
        return
    start = subprocess.Popen.__init__

    def refusing(self, args, *rest, **kwargs):
        program = os.path.abspath(str(args if isinstance(args, (str, bytes, os.PathLike))
                                      else args[0]))
        if program.startswith(_PROGRAM_DIRS) or program == os.path.abspath(sys.executable):
            raise RuntimeError(f'{request.node.nodeid} starts {program}: mark it integration')
        start(self, args, *rest, **kwargs)
    monkeypatch.setattr(subprocess.Popen, '__init__', refusing)
    yield


@pytest.fixture(scope='session')
def deployment(tmp_path_factory) -> tuple[str, dict]:
    """Fly the undisturbed deployment once per test process (deployment_flight.py).

    Returns its run directory and its summary.
    """
    from deployment_flight import fly_deployment  # imports rclpy: only where flown
    from tether_formation.records.json_file import read_json
    out = str(tmp_path_factory.mktemp('deploy'))
    run = fly_deployment(out)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return out, read_json(os.path.join(out, 'summary.json'))


MASS_CASES = {
    'equal': (100.0, 100.0, 100.0),
    'unequal': (50.0, 120.0, 300.0),
}


@pytest.fixture(params=sorted(MASS_CASES), ids=sorted(MASS_CASES))
def masses(request) -> tuple[float, float, float]:
    """Both mass cases of the model tests."""
    return MASS_CASES[request.param]


@pytest.fixture
def model(masses) -> FormationModel:
    """Build the formation model for ``masses``."""
    return FormationModel.from_masses(masses)


def random_states(count: int, seed: int = 1) -> list[np.ndarray]:
    """Admissible states: non-degenerate triangles, any orientation, rates and lengths."""
    rng = np.random.default_rng(seed)
    states = []
    for _ in range(count):
        boundary = [
            rng.uniform(-170.0, -10.0), rng.uniform(-8.0, 8.0), rng.uniform(-8.0, 8.0),
            rng.uniform(0.1, 1.5), rng.uniform(0.1, 1.5),
            rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0)]
        states.append(state_from_boundary(boundary, rng.uniform(-math.pi, math.pi)))
    return states
