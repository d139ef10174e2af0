"""Shared fixtures: models with equal and unequal masses, random admissible states."""

from __future__ import annotations

import faulthandler
import math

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
