"""Which world estimate a replan takes (core, no ROS).

The state of a replan time and the estimate the controller sends at it reach the planner
in either order; both orders must give the replan the same estimate, the marked one. A
periodic estimate between them must not, and a wait is bounded.
"""

from __future__ import annotations

import numpy as np
from tether_formation.planning.replan_estimate import MassEstimate, ReplanEstimate

PERIODIC = MassEstimate(400.0, np.array([104.0, 101.0, 95.0]))
MARKED = MassEstimate(400.5, np.array([105.0, 100.0, 95.0]), replan_s=401.0)
LATER = MassEstimate(410.0, np.array([106.0, 99.0, 95.0]))


def test_the_marked_estimate_in_either_order():
    first = ReplanEstimate()
    first.take(PERIODIC)
    assert first.take(MARKED) is None  # no replan waiting: kept for the one to come
    first.take(LATER)  # a periodic one after it does not replace it
    assert first.offer(401.0, 'replan', now=0.0) is MARKED
    assert first.waiting is None and first.counts['estimate_waits'] == 0

    second = ReplanEstimate()
    second.take(PERIODIC)
    assert second.offer(401.0, 'replan', now=0.0) is None  # held
    assert second.take(LATER) is None  # not the one it waits for
    released = second.take(MARKED)
    assert released is not None and released.replan == 'replan' and released.due_s == 401.0
    assert second.for_replan is MARKED and second.waiting is None
    assert second.counts == {'estimate_waits': 1, 'estimate_wait_timeouts': 0}


def test_an_estimate_marked_for_another_replan_is_waited_past():
    pairing = ReplanEstimate()
    pairing.take(MARKED)
    assert pairing.offer(801.0, 'next', now=0.0) is None
    assert pairing.take(MassEstimate(800.0, MARKED.masses_kg, replan_s=801.0)).due_s == 801.0


def test_nothing_waits_without_estimates_or_without_a_replan_time():
    pairing = ReplanEstimate()
    assert pairing.offer(401.0, 'replan', now=0.0) is None and pairing.waiting is None
    pairing.take(PERIODIC)
    assert pairing.offer(None, 'request', now=0.0) is PERIODIC and pairing.waiting is None


def test_a_wait_is_bounded():
    pairing = ReplanEstimate()
    pairing.take(PERIODIC)
    assert pairing.offer(401.0, 'replan', now=10.0) is None
    assert pairing.expire(now=12.0, wait_s=2.0) is None  # not over it yet
    released = pairing.expire(now=12.5, wait_s=2.0)
    assert released is not None and released.replan == 'replan'
    assert pairing.waiting is None and pairing.expire(now=20.0, wait_s=2.0) is None
    assert pairing.counts == {'estimate_waits': 1, 'estimate_wait_timeouts': 1}
    # The marked estimate that comes late releases nothing more.
    assert pairing.take(MARKED) is None
