"""A lost message holds the previous command: what that costs a flight, in simulated time.

Free-running over DDS, which commands are lost or late is up to the machine and its load.
Here each direction of the link is a seeded FaultyLink and the flight steps in simulated
time, so the degradation is the seed's alone: a state lost on its way to the controller
leaves it unanswered, a command lost on its way back is never applied, and either way the
step flies on the command held from before, as the free-running simulator does.
"""

from __future__ import annotations

import numpy as np
from plan_cache import cached_plan
import pytest
from tether_formation.control.tracking import PlanTracker
from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.state import boundary_from_state
from tether_formation.planning.maneuvers import build_problem
from tether_formation.planning.planner import flight_law, SearchSettings
from tether_formation.planning.validation import state_deviation
from tether_formation.world.link_faults import FaultRates, FaultyLink

# The deployment of test_fused_flight (the plan is shared): 0.1 L to L at 2 rev/orbit.
SETTINGS = SearchSettings(starts=3, mirror=False)
PROBLEM = build_problem({'maneuver': 'deploy', 'n_intervals': 40, 'closed': True})


@pytest.fixture(scope='module')
def plan():
    result = cached_plan(PROBLEM, SETTINGS)
    assert result.ok, result.message
    return result


def _fly(plan, loss: float, seed: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Fly the plan through a lossy link each way; states, deviation and held steps."""
    sampled, period = plan.sampled, SETTINGS.control_period
    tracker = PlanTracker(flight_law(plan.problem, SETTINGS), 'lqr', SETTINGS.lqr_weights)
    tracker.set_plan(0.0, sampled.profile, sampled.reference, period)
    world = HeldTensionIntegrator(tracker.law.model)
    states_link = FaultyLink(FaultRates(loss=loss), seed)
    commands_link = FaultyLink(FaultRates(loss=loss), seed + 1)
    steps = int(np.ceil(sampled.times[-1] / period - 1e-9))
    times = np.arange(steps + 1) * period
    states = np.empty((8, times.size))
    states[:, 0] = x = sampled.states[:, 0]

    def exchange(k: int) -> np.ndarray | None:
        if not states_link.offer(x, times[k]):
            return None
        command = tracker.command(times[k], x).tensions
        return command if commands_link.offer(command, times[k]) else None

    held, held_steps = None, 0
    while held is None:  # the run starts on the first command, which it waits for
        held = exchange(0)
    for k in range(steps):
        fresh = exchange(k) if k else held
        if fresh is None:
            held_steps += 1
        else:
            held = fresh
        x = world.step(x, held, period)
        states[:, k + 1] = x
    return states, state_deviation(times, states, sampled.times, sampled.states), held_steps


def test_without_loss_the_flight_is_the_planners_validation_flight(plan):
    """The harness itself: with nothing lost it flies what the planner validated."""
    states, deviation, held_steps = _fly(plan, 0.0, 1)
    assert held_steps == 0
    assert deviation.max() == pytest.approx(plan.validation.max_state_error, rel=1e-9)
    np.testing.assert_allclose(states[:, -1], plan.validation.states[:, -1], atol=1e-9)


@pytest.mark.parametrize('loss', [0.1, 0.3])
def test_commands_held_through_loss_cost_the_flight_little(plan, loss):
    """A held command is one control period (1 s) old, next to the law's minutes.

    With a tenth of the messages lost each way, about 19 % of the steps fly on the
    previous command and the deviation from the plan stays within twice the undisturbed
    flight's (measured over five seeds: at most 1.3 times). With 30 % lost each way (51 %
    of the steps held) the flight degrades: runs of held commands take it 1e-3 to 2e-2 off
    the plan over those seeds (9.5e-3 with this one), against 0.05 allowed here. Either
    way the end meets the deployment's end conditions: lengths within 0.01 L, spin rates
    within 2 %.
    """
    _, undisturbed, _ = _fly(plan, 0.0, 1)
    states, deviation, held_steps = _fly(plan, loss, 21)
    steps = states.shape[1] - 1
    assert abs(held_steps / steps - (1.0 - (1.0 - loss) ** 2)) < 0.03, held_steps
    if loss < 0.2:
        assert deviation.max() < 2.0 * undisturbed.max(), deviation.max()
    else:
        assert 2.0 * undisturbed.max() < deviation.max() < 0.05, deviation.max()
    end = boundary_from_state(states[:, -1])
    target = plan.problem.end
    assert np.all(np.abs(end[3:5] - target.lengths) < 0.01), end
    assert np.all(np.abs(end[1:3] - target.spin_rates) < 0.02 * np.abs(target.spin_rates)), end
