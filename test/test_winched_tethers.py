"""Tension-controlled winches on elastic tethers, against closed forms.

- With a fast motor, the winch's proportional-integral tension loop with ``t_I = 4 t_T``
  is critically damped: the tension error of a step in the command decays as ``e0 (1 -
  t / (2 t_T)) exp(-t / (2 t_T))`` (the loop's own second-order equation), whatever the
  masses do meanwhile, since the winch pays out at the measured line speed. That holds
  for a line with mass too, a bead swinging sideways, as the winch pays out at the speed
  of the segment it measures (the distance between the satellites would not do: the
  swing changes the segment and its tension, not the distance).
- Reeling in a slack line, the winch accelerates at its limit until its rate limit and
  then holds it; the error integral does not wind up while the rate is at its limit.
- The mean tension over a period is the integral of the tension over it, divided by it.
- Refusals name the limit that is wrong.
"""

from __future__ import annotations

import numpy as np
import pytest
from tether_formation.dynamics.lumped_tethers import lumped_formation
from tether_formation.dynamics.winch import WinchLimits
from tether_formation.dynamics.winched_tethers import WinchedTethers

# A radial dumbbell of two equal masses, a unit apart: gravity gradient alone needs
# 0.75 to hold it (3 x mu_j x_j with x_j = 1/2).
PAIR = lumped_formation([1.0, 1.0], [0.0], 1, tethers=[(0, 1)])
KAPPA = 2.8e4  # some 1e5 N of a 300 kg formation of 10 km at 500 km
X0 = np.array([-0.5, 0.0, 0.0, 0.5, 0.0, 0.0] + [0.0] * 6)


@pytest.fixture(scope='module')
def winched() -> WinchedTethers:
    return WinchedTethers(PAIR)


def _tension(winched, x, rest, rate, p) -> float:
    return float(np.asarray(winched.winch_tensions(x, rest, rate, p)).ravel()[0])


def _step_response(winched, x, p, watched=None):
    """Step the command to 0.8 from the equilibrium line; 50 steps of 0.002.

    Returns the initial error e0, the largest departure of the tension error from the
    loop's closed form, and the largest magnitude of ``x[watched]`` (0 without it).
    """
    t_t = 0.01
    limits = WinchLimits(t_t, 4.0 * t_t, 1e-6, 10.0, 1e6).vector()
    rest, rate, integral = np.array([1.0 / (1.0 + 0.75 / KAPPA)]), np.zeros(1), np.zeros(1)
    command = np.array([0.8])
    e0 = _tension(winched, x, rest, rate, p) - 0.8
    h, worst, largest = 0.002, 0.0, 0.0
    for k in range(1, 51):
        s = winched.step(x, rest, rate, integral, command, p, limits, h)
        x, rest, rate, integral = s.x, s.rest, s.rate, s.integral
        t = k * h
        expected = e0 * (1.0 - t / (2.0 * t_t)) * np.exp(-t / (2.0 * t_t))
        worst = max(worst, abs(_tension(winched, x, rest, rate, p) - 0.8 - expected))
        if watched is not None:
            largest = max(largest, abs(x[watched]))
    return e0, worst, largest


def test_the_tension_loop_is_critically_damped_with_the_integral_at_four_times(winched):
    e0, worst, _ = _step_response(winched, X0.copy(), PAIR.world.parameters(KAPPA, 0.0))
    assert e0 == pytest.approx(-0.05, rel=1e-9)
    # The loop's equation holds to the motor's lag behind the line speed as the ends
    # accelerate (t_v kappa t_T |l''| / |e0|, about 1e-3) and the strain (3e-5).
    assert worst < 2e-3 * abs(e0), worst


def test_the_tension_loop_holds_its_closed_form_while_a_bead_swings():
    # One bead of 1 % of the satellites' mass, midway, swinging along the track.
    beaded = lumped_formation([1.0, 1.0], [0.02], 2, tethers=[(0, 1)])
    x = beaded.state(X0)
    x[3 * 3 + 3 * 2 + 1] = 0.05  # the bead's along-track velocity
    e0, worst, swing = _step_response(WinchedTethers(beaded), x,
                                      beaded.world.parameters(KAPPA, 0.0), 3 * 2 + 1)
    # The bead leaves the chord by 2e-3 of it (the segment stretches by 8e-6, a tension
    # of 0.2 at this stiffness, four times e0); the loop holds to 1e-4 of e0. Paying out
    # at the rate the satellites part instead, it would be off by e0 itself.
    assert swing > 1.5e-3
    assert worst < 2e-3 * abs(e0), worst


def test_a_slack_line_is_reeled_in_at_the_limits_without_winding_up(winched):
    t_t, t_i, t_v, a_max, v_max = 1e-3, 4e-3, 1e-4, 0.5, 0.01
    limits = WinchLimits(t_t, t_i, t_v, v_max, a_max).vector()
    p = PAIR.world.parameters(KAPPA, 0.0)
    x, rest = X0.copy(), np.array([1.002])  # 2e-3 slack
    rate, integral, command = np.zeros(1), np.zeros(1), np.array([0.8])
    h = 0.005
    for k in range(1, 7):  # still slack: the ends part (at 3 l) as the winch reels in
        s = winched.step(x, rest, rate, integral, command, p, limits, h)
        x, rest, rate, integral = s.x, s.rest, s.rate, s.integral
        t = k * h
        assert s.mean_tension[0] == 0.0
        # To the motor's approach to its rate command (a_max t_v) at the knee.
        assert rate[0] == pytest.approx(-min(a_max * t, v_max), abs=a_max * t_v)
        ramp = min(t, v_max / a_max)
        reeled = 0.5 * a_max * ramp ** 2 + v_max * (t - ramp)
        assert 1.002 - rest[0] == pytest.approx(reeled, abs=a_max * t_v * t_v + 1e-9)
    # Back-calculation holds the integral where the wanted rate is beyond the limit by
    # only e g t_T / t_I, whatever the time spent at the limit; it follows that value with
    # the time t_T, here as the line speed grows at l'' = 3 l (no tension, Hill's radial
    # term).
    length, line_rate = (float(np.asarray(v).ravel()[0]) for v in PAIR.world.lengths(x))
    gain = rest[0] / (KAPPA * t_t)
    wanted = -v_max - 0.8 * gain * t_t / t_i
    held = t_i * ((wanted - rest[0] / length * line_rate) / gain + 0.8)
    lag = t_t * t_i / gain * 3.0 * length
    assert integral[0] == pytest.approx(held + lag, rel=1e-2)


def test_the_mean_tension_is_the_integral_over_the_period(winched):
    limits = WinchLimits(0.01, 0.04, 1e-3, 1.0, 100.0).vector()
    p = PAIR.world.parameters(KAPPA, 3.3)
    start = (X0.copy(), np.array([1.0 / (1.0 + 0.75 / KAPPA)]), np.zeros(1), np.zeros(1))
    command = np.array([0.8])
    whole = winched.step(*start, command, p, limits, 0.01)
    x, rest, rate, integral = start
    samples = []
    for _ in range(200):  # the trapezoid rule on a fine grid of the same span
        samples.append(_tension(winched, x, rest, rate, p))
        s = winched.step(x, rest, rate, integral, command, p, limits, 0.01 / 200)
        x, rest, rate, integral = s.x, s.rest, s.rate, s.integral
    samples.append(_tension(winched, x, rest, rate, p))
    trapezoid = (sum(samples) - 0.5 * (samples[0] + samples[-1])) / 200
    assert whole.mean_tension[0] == pytest.approx(trapezoid, rel=1e-5)
    np.testing.assert_allclose(whole.x, x, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize('field, values', [
    ('tension_time', (0.0, 1.0, 1.0, 1.0, 1.0)),
    ('speed_time', (1.0, 1.0, float('nan'), 1.0, 1.0)),
    ('max_acceleration', (1.0, 1.0, 1.0, 1.0, -2.0)),
])
def test_bad_limits_are_refused_by_name(field, values):
    with pytest.raises(ValueError, match=f'winch {field}'):
        WinchLimits(*values)
