"""The tension controller without ROS: plans assembled by stamp, the holds, the answers.

Each answer is checked against Eq. 22 or the plan tracker computed here on their own
(control.control_law, control.tracking), to 1e-12 relative or bit for bit where the same
arithmetic is done.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tether_formation.control.control_law import TensionLaw
from tether_formation.control.controller import ControllerOptions, TensionController
from tether_formation.control.gain_schedule import LqrWeights
from tether_formation.control.plan_contract import PlanContract
from tether_formation.control.tracking import PlanTracker
from tether_formation.control.trajectory import LengthProfile, parse_reference
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.scaling import Scaling
from tether_formation.dynamics.state import joint_arrays, JOINT_NAMES, state_from_boundary
from tether_formation.interface.stamps import seconds

SCALING = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
MODEL = FormationModel.from_masses(SCALING.masses_kg)
X = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.3)


class Stamp:
    """A stamp of ``t`` s, as a message has it."""

    def __init__(self, t: float) -> None:
        self.sec, self.nanosec = int(t), int(round((t - int(t)) * 1e9))


def _law(closed: bool = True) -> TensionLaw:
    return TensionLaw(MODEL, 100.0, 10.0, 0.0, 1000.0, closed=closed)


def _controller(feedback: str = 'none', closed: bool = True, **options) -> TensionController:
    errors: list[tuple[str, str | None]] = []
    core = TensionController(PlanTracker(_law(closed), feedback, LqrWeights()), SCALING,
                             ControllerOptions(**options),
                             report=lambda reason, kind: errors.append((reason, kind)))
    core.errors = errors
    return core


def _length_points(names=('tether_1', 'tether_2', 'tether_3'), to_m=11000.0):
    """Lengths from 10 km to ``to_m`` over 100 s, with their rates."""
    rate = (to_m - 10000.0) / 100.0
    return list(names), [(t, [10000.0 + rate * t] * len(names), [rate] * len(names))
                         for t in (0.0, 50.0, 100.0)]


def _reference_points():
    pos, vel = joint_arrays(X, MODEL, SCALING)
    return list(JOINT_NAMES), [(t, pos.tolist(), vel.tolist(), [0.0, 0.0, 1.0, 1.0, 1.0])
                               for t in (0.0, 50.0, 100.0)]


def _contract(stamp_s: float, next_replan_s: float = 0.0, period_s: float = 1.0,
              feedback: str = 'none'):
    return PlanContract(stamp_s, 100.0, 10.0, period_s, feedback, LqrWeights(), 1e-6, 1e-6,
                        next_replan_s).labelled_values()


def test_holding_the_measured_lengths_is_eq22_with_u0():
    core = _controller()
    cmd = core.answer(X, Stamp(42.0))
    hold, _ = MODEL.length_state(X)
    assert cmd.stamp.sec == 42 and cmd.phase == 'holding'
    np.testing.assert_array_equal(cmd.lengths, hold)
    np.testing.assert_array_equal(cmd.rates, np.zeros(3))
    # Eq. 22 at the held lengths reduces to u0, which zeroes the length accelerations.
    a_mat, b_vec = (np.asarray(v) for v in MODEL.tension_map(X))
    np.testing.assert_allclose(cmd.tensions, np.linalg.solve(a_mat, -b_vec.ravel()),
                               rtol=1e-10)


def _plan_parts(stamp_s: float):
    return {'lengths': lambda core: core.add_lengths(stamp_s, *_length_points()),
            'reference': lambda core: core.add_reference(stamp_s, *_reference_points()),
            'contract': lambda core: core.add_contract(*_contract(stamp_s, feedback='lqr'))}


ORDERS = list(itertools.permutations(('lengths', 'reference', 'contract')))


@pytest.mark.parametrize('order', ORDERS)
def test_a_plan_is_assembled_in_any_arrival_order(order):
    core = _controller('lqr', wait_for_plan=True)
    assert core.answer(X, Stamp(0.0)) is None and core.phase == 'waiting for a plan'
    parts = _plan_parts(0.0)
    for k, name in enumerate(order):
        parts[name](core)
        complete = {'lengths', 'reference'} <= set(order[:k + 1])
        # With the LQR and wait_for_plan, a plan is its lengths and its reference.
        assert (core.book.active is not None) == complete
    active = core.book.active
    assert active.stamp_s == 0.0 and active.reference is not None
    assert core.book.contract is not None and core.plan_mismatch == ''
    cmd = core.answer(X, Stamp(1.0))
    # The same command from a tracker given the same plan here.
    tracker = PlanTracker(_law(), 'lqr', LqrWeights())
    names, points = _length_points()
    profile = LengthProfile(SCALING.to_tau(np.array([p[0] for p in points])),
                            SCALING.to_lambda(np.array([p[1] for p in points])),
                            SCALING.to_lambda_rate(np.array([p[2] for p in points])))
    reference = parse_reference(*_reference_points(), SCALING)
    tracker.set_plan(0.0, profile, reference, float(profile.times[1] - profile.times[0]))
    expected = tracker.command(SCALING.to_tau(1.0), X)
    np.testing.assert_array_equal(cmd.tensions, expected.tensions)
    np.testing.assert_array_equal(cmd.lengths, expected.commanded)
    assert cmd.phase == 'following'


def test_parts_are_matched_by_stamp():
    core = _controller('lqr', wait_for_plan=True)
    core.add_lengths(10.0, *_length_points())
    core.add_reference(20.0, *_reference_points())  # another plan's
    core.add_contract(*_contract(20.0))
    assert core.book.active is None
    core.add_reference(10.0, *_reference_points())
    assert core.book.active.stamp_s == 10.0 and core.book.contract is None
    core.add_contract(*_contract(10.0))
    assert core.book.contract.start_time_s == 10.0
    # Parts older than the plan in force are dropped as the next parts come.
    core.add_reference(5.0, *_reference_points())
    core.add_reference(30.0, *_reference_points())
    assert sorted(core.book.references) == [10.0, 20.0, 30.0]
    # Without wait_for_plan the lengths fly at once, without their reference.
    free = _controller('lqr')
    free.add_lengths(10.0, *_length_points())
    assert free.book.active.reference is None


def test_after_the_plan_its_final_commanded_lengths_are_held():
    core = _controller()
    core.add_lengths(0.0, *_length_points())  # starts with the next state
    assert core.answer(X, Stamp(3.0)).phase == 'following' and core.plan_start == 3.0
    cmd = core.answer(X, Stamp(200.0))
    assert cmd.phase == 'station keeping'
    np.testing.assert_allclose(cmd.lengths, 1.1, rtol=1e-15)
    np.testing.assert_array_equal(cmd.rates, np.zeros(3))
    np.testing.assert_allclose(cmd.tensions, _law().evaluate(X, cmd.lengths).tensions,
                               rtol=1e-12)


def test_an_open_formation_holds_tether_3_at_its_measured_length():
    core = _controller(closed=False)
    core.add_lengths(0.0, *_length_points(('tether_2', 'tether_1')))
    cmd = core.answer(X, Stamp(0.0))
    hold, _ = MODEL.length_state(X)
    assert cmd.lengths[2] == hold[2] and cmd.rates[2] == 0.0 and cmd.tensions[2] == 0.0
    np.testing.assert_allclose(cmd.lengths[:2], 1.0, rtol=1e-15)
    law = _law(closed=False)
    np.testing.assert_allclose(cmd.tensions, law.evaluate(X, cmd.lengths).tensions,
                               rtol=1e-12, atol=1e-15)


def test_the_control_period_is_the_shortest_spacing_and_checked_against_the_plan():
    core = _controller()
    core.add_lengths(0.0, *_length_points())
    core.add_contract(*_contract(0.0, period_s=1.0))
    times = [0.0, 2.0] + [2.0 + 0.5 * k for k in range(1, 21)]  # one spacing of 2 s
    for t in times[:20]:
        core.answer(X, Stamp(t))
    assert core.period_s == pytest.approx(0.5, abs=1e-9)
    assert core.plan_mismatch == ''  # 19 spacings: not yet
    core.answer(X, Stamp(times[20]))
    assert core.plan_mismatch == 'control period 0.5 s (plan sampled and validated at 1 s)'
    assert core.errors[-1][0].startswith('flying a plan made for another law')


def test_a_state_at_the_replan_time_waits_for_the_replan():
    core = _controller(replan_wait_s=10.0)
    core.add_lengths(0.0, *_length_points())
    core.add_contract(*_contract(0.0, next_replan_s=5.0))
    assert core.answer(X, Stamp(0.0)) is not None and core.answer(X, Stamp(4.0)) is not None
    assert core.answer(X, Stamp(5.0)) is None and core.phase == 'waiting for a replan'
    # The replan's lengths alone do not release it: its plan_info names the next replan.
    assert core.add_lengths(5.0, *_length_points(to_m=10500.0)) is None
    released = core.add_contract(*_contract(5.0))
    assert seconds(released.stamp) == 5.0 and core.gate.counts['replans_received'] == 1
    # Bumpless: the new plan starts from the old one's command at the switch.
    old = _controller()
    old.add_lengths(0.0, *_length_points())
    old.answer(X, Stamp(0.0))
    old.answer(X, Stamp(4.0))
    np.testing.assert_allclose(released.lengths, old.answer(X, Stamp(5.0)).lengths,
                               rtol=1e-14)


def test_a_replan_that_never_comes_is_waited_out():
    wall = [0.0]
    core = _controller(replan_wait_s=10.0)
    core.wall = lambda: wall[0]
    core.add_lengths(0.0, *_length_points())
    core.add_contract(*_contract(0.0, next_replan_s=5.0))
    core.answer(X, Stamp(0.0))
    assert core.answer(X, Stamp(5.0)) is None
    wall[0] = 10.5
    assert core.answer(X, Stamp(5.0)) is not None
    assert core.gate.counts['replan_timeouts'] == 1
    assert 'has not arrived within replan_wait_s 10.0 s' in core.errors[-1][0]


def test_bad_parts_and_old_states_are_refused_with_a_reason():
    core = _controller()
    core.add_lengths(0.0, ['tether_1'], [(0.0, [1.0], [])])
    core.add_reference(0.0, list(JOINT_NAMES), [])
    core.add_contract(['k1'], [1.0])
    core.answer(X, Stamp(2.0))
    assert core.answer(X, Stamp(1.0)) is None
    assert [kind for _, kind in core.errors] == ['trajectory', 'reference', 'plan_info',
                                                 'old state']
    assert core.counts['rejected_trajectories'] == core.counts['rejected_references'] == 1
    assert core.counts['rejected_states'] == 1 and core.book.active is None
