"""The estimating flight in compiled blocks against the same flight stepped from Python.

A campaign's feedback modes fly with the world estimator and the halt guard, through
tension and measurement noise. Their blocks must give the stepwise flight: the same
draws, the same estimate, the same guard decisions and the same halts.
"""

from __future__ import annotations

from dataclasses import replace
import math
import os
from types import SimpleNamespace

import numpy as np
import pytest
from tether_formation.campaign.flights import CampaignCase, fly_sample
from tether_formation.campaign.fused_segments import FusedSegments
from tether_formation.control.tracking import PlanTracker
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.safety import PhysicalLimits, state_violations
from tether_formation.dynamics.scaling import Scaling
from tether_formation.estimation.world_estimator import law_world, WorldEstimator
from tether_formation.planning.planner import flight_law
from tether_formation.planning.replanning import fly_with_replanning, ReplanSchedule
from tether_formation.tools.campaign_cli import make_case
from tether_formation.world.simulated_world import SimulatedWorld, TruthSettings
from tether_formation.world.truth_model import MeasurementNoise

SCALING = Scaling((100.0, 100.0, 100.0), 500.0, 10000.0)
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEPLOY = os.path.join(ROOT, 'config', 'deploy.yaml')
# A quick plan at the spin rate whose plan rides the limits (the guard watches), with
# every noise the blocks draw.
OPTIONS = ['n_intervals:=40', 'search.starts:=3', 'spin_rate:=8.0', 'estimator:=true',
           'guard:=true', 'mass_sigma:=0.02', 'tension_scale_sigma:=0.02',
           'tension_noise:=0.01', 'angle_noise_deg:=0.005', 'length_noise_m:=0.5']


@pytest.fixture(scope='module')
def case() -> CampaignCase:
    return make_case(DEPLOY, OPTIONS, seed=3, progress=lambda _: None)


def _close(fused: dict, stepped: dict) -> None:
    """Assert the rows agree: the same words and counts, numbers to rounding."""
    assert fused.keys() == stepped.keys()
    for key, value in stepped.items():
        if key == 'wall_time_s':
            continue
        if isinstance(value, float) and not math.isnan(value):
            assert fused[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
        elif isinstance(value, float):
            assert math.isnan(fused[key]), key
        else:
            assert fused[key] == value, key


@pytest.mark.parametrize('mode', ['lqr', 'lqr_replan'])
def test_a_sample_in_blocks_is_the_sample_stepped(case, mode, monkeypatch):
    flown = []
    original = FusedSegments.fly

    def counted(self, *args):
        done, reasons = original(self, *args)
        flown.append(done)
        return done, reasons
    monkeypatch.setattr(FusedSegments, 'fly', counted)
    fused = fly_sample(case, 0, mode).row
    periods = int(math.ceil(case.plan.solution.tau_f / case.settings.control_period))
    # Blocks and the stepwise flight both: the guard's checks (this quick plan rides
    # the fold margin for much of its first half) and the replans are stepped.
    assert 0.1 * periods < sum(flown) < periods - fused['guard_checks']
    assert fused['guard_checks'] > 0
    stepped = fly_sample(replace(case, fused=False), 0, mode).row
    _close(fused, stepped)


def test_a_halt_inside_a_block_is_the_stepwise_halt(case):
    """A shortest length the plan reels tether 1 below (0.039 L at a fifth of it).

    Both flights halt at the same state for the same reason.
    """
    plan, settings = case.plan, case.settings
    assert 0.03 < np.min(plan.sampled.states[2]) < 0.045
    limits = PhysicalLimits(min_length=0.05)
    messages = []
    for fused in (True, False):
        simulated = SimulatedWorld(
            TruthSettings(tension_noise=0.01, noise=MeasurementNoise(length_m=0.5), seed=4),
            FormationModel.from_masses([104.0, 100.0, 96.0]), case.scaling)
        law = flight_law(plan.problem, settings)
        estimator = WorldEstimator(law.model, case.estimator)
        tracker = PlanTracker(law, 'lqr', settings.lqr_weights, estimator=estimator)

        class World:
            lengths = None

            def step(self, x, u, dt):
                x, self.lengths, _ = simulated.step_observed(x, u, dt)
                return x
        world = World()
        segments = FusedSegments(tracker, simulated, 1.0, limits) if fused else None
        with pytest.raises(RuntimeError, match='halted at') as caught:
            fly_with_replanning(
                plan, tracker, world, SimpleNamespace(settings=settings), ReplanSchedule(),
                plan.solution.tau_f,
                measure=simulated.measure, segments=segments,
                check=lambda x: state_violations(simulated.model, x, limits, world.lengths))
        if fused:
            assert segments.fused_periods > 10
        messages.append(str(caught.value))
    assert 'at or below the minimum' in messages[0]
    assert messages[0] == messages[1]


def test_the_law_world_keeps_the_estimate_where_the_law_is_defined():
    """The compiled law world against the clipping written out in NumPy."""
    rng = np.random.default_rng(2)
    for _ in range(200):
        p = np.concatenate([rng.uniform(-0.1, 1.0, 2), rng.uniform(0.0, 6.0, 3),
                            rng.normal(0.0, 1e-3, 3)])
        mu = np.clip([p[0], p[1], 1.0 - p[0] - p[1]], 0.02, 0.96)
        expected = np.concatenate([mu / mu.sum(), np.clip(p[2:5], 0.2, 5.0), p[5:8]])
        np.testing.assert_allclose(law_world(p), expected, rtol=1e-15, atol=1e-18)


def test_a_world_of_masses_as_inputs_steps_as_the_world_compiled_for_them():
    """A campaign's worlds build no code of their own, and step to the same bits."""
    model = FormationModel.from_masses([104.0, 100.0, 96.0])
    settings = TruthSettings(tension_scale=(0.02, -0.01, 0.0), tension_noise=0.01, seed=9)
    worlds = [SimulatedWorld(settings, model, SCALING, masses_as_inputs=shared)
              for shared in (False, True)]
    names = [type(w.integrator).__name__ for w in worlds]
    assert names == ['HeldTensionIntegrator', 'WorldIntegrator']
    x = np.array([-2.0, 0.0, 0.1, 0.1, 2.0, 2.0, 0.0, 0.0])
    states = [x.copy(), x.copy()]
    for k in range(200):
        u = np.array([0.5, 0.4, 0.3]) * (1.0 + 0.1 * math.sin(0.05 * k))
        states = [w.step_observed(s, u, 1e-3)[0] for w, s in zip(worlds, states)]
        assert np.array_equal(states[0], states[1]), k
