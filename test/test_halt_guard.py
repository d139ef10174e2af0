"""The halt guard on cases built to cross a bound, checked by flying them.

A short tether reeled in fast is given a command that pulls it in harder: held for one
period and followed by Eq. 22, it takes the tether below the simulator's shortest length.
The guard must see it and send Eq. 22 instead; flying both in the world's own integrator
(not the guard's) shows the halt it avoided and that its choice keeps clear.
"""

from __future__ import annotations

import numpy as np
import pytest
from tether_formation.control.control_law import TensionLaw
from tether_formation.control.halt_guard import GuardSettings, HaltGuard
from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.safety import PhysicalLimits, state_violations

MODEL = FormationModel.from_masses([100.0, 100.0, 100.0])
PERIOD = 0.0011067834463349407  # one second at 500 km
# Tether 1 at 0.02 L, reeled in at 0.2 L per unit of time, the formation spinning at
# 8 rev/orbit with its relative angle well away from folding.
REELING_IN = np.array([-2.0, 0.0, 0.02, 0.1, 8.0, 8.0, -0.2, 0.0])
HARD_PULL = np.array([50.0, 1.0, 1.0])


def _law() -> TensionLaw:
    return TensionLaw(MODEL, 100.0, 10.0, 0.0, 50.0)


def _fly(law: TensionLaw, x: np.ndarray, first: np.ndarray, periods: int) -> float:
    """Shortest length over ``periods``: ``first`` held once, then Eq. 22 on held lengths."""
    world = HeldTensionIntegrator(MODEL)
    lam_c = MODEL.length_state(x)[0]
    shortest = float(np.min(lam_c))
    u = first
    for k in range(periods):
        if k:
            u = law.evaluate(x, lam_c).tensions
        x = world.step(x, u, PERIOD)
        shortest = min(shortest, float(np.min(MODEL.length_state(x)[0])))
        if state_violations(MODEL, x, PhysicalLimits()):
            break
    return shortest


def test_a_pull_that_reels_a_tether_in_past_the_limit_is_replaced():
    law = _law()
    guard = HaltGuard(law, GuardSettings(horizon_steps=60, margin=1.5))
    lam = MODEL.length_state(REELING_IN)[0]
    plain = law.evaluate(REELING_IN, lam).tensions
    sent, replaced = guard.choose(REELING_IN, HARD_PULL, plain, lam, np.zeros(3), PERIOD)
    assert replaced and np.array_equal(sent, plain)
    assert guard.counts == {'guard_checks': 1, 'guard_interventions': 1, 'guard_misses': 0}
    assert 'tether_1 predicted' in guard.last_reason
    # The world's own integrator: the pull would have halted the run, Eq. 22 does not.
    limit = PhysicalLimits().min_length
    assert _fly(law, REELING_IN, HARD_PULL, 120) <= limit
    assert _fly(law, REELING_IN, sent, 120) > 1.5 * limit


def test_far_from_the_limits_nothing_is_predicted():
    law = _law()
    guard = HaltGuard(law)
    x = np.array([-2.0, 0.0, 0.5, 0.5, 2.0, 2.0, 0.0, 0.0])
    lam = MODEL.length_state(x)[0]
    assert not guard.watching(x, PERIOD)
    sent, replaced = guard.choose(x, HARD_PULL, law.evaluate(x, lam).tensions, lam,
                                  np.zeros(3), PERIOD)
    assert not replaced and sent is HARD_PULL
    assert guard.counts['guard_checks'] == 0


def test_when_no_command_avoids_the_limit_the_command_goes_out_and_the_miss_is_counted():
    law = _law()
    guard = HaltGuard(law, GuardSettings(horizon_steps=60, margin=1.5))
    # Already below the guarded length and still reeling in: nothing keeps it above.
    x = REELING_IN.copy()
    x[2], x[6] = 0.0014, -0.5
    lam = MODEL.length_state(x)[0]
    sent, replaced = guard.choose(x, HARD_PULL, law.evaluate(x, lam).tensions, lam,
                                  np.zeros(3), PERIOD)
    assert not replaced and sent is HARD_PULL
    assert guard.counts['guard_misses'] == 1
    assert 'no command within the limits avoids it' in guard.last_reason


def test_the_compiled_horizon_is_the_stepwise_prediction(monkeypatch):
    """One compiled call for the horizon gives the stepwise prediction's verdicts.

    Commands around the limit of the constructed reel-in, from clear to crossing, and a
    fold approached: each verdict (and its wording, the period it names) with the compiled
    call where it answers and with the Python loop of adaptive steps alone.
    """
    law = _law()
    guard = HaltGuard(law, GuardSettings(horizon_steps=60, margin=1.5))
    lam = MODEL.length_state(REELING_IN)[0]
    plain = law.evaluate(REELING_IN, lam).tensions
    folding = np.array([-3.12, 0.0, 0.5, 0.5, 8.0, 8.3, 0.0, 0.0])
    cases = [(REELING_IN, plain * f) for f in (0.0, 0.5, 1.0, 1.5, 3.0)]
    cases += [(REELING_IN, HARD_PULL), (folding, np.array([1.0, 1.0, 1.0]))]
    fast = [guard.violation(x, u, MODEL.length_state(x)[0], np.zeros(3), PERIOD)
            for x, u in cases]
    # The hard pull's first period is too stiff for one step: the stepwise path answers.
    answered = [guard._predicted(x, u, MODEL.length_state(x)[0], np.zeros(3), PERIOD)
                is not None for x, u in cases]
    assert answered == [True] * 5 + [False, True]
    monkeypatch.setattr(guard, '_predicted', lambda *args: None)
    slow = [guard.violation(x, u, MODEL.length_state(x)[0], np.zeros(3), PERIOD)
            for x, u in cases]
    assert fast == slow
    assert any(fast) and not all(fast)
    assert any('folding' in reason for reason in fast)


@pytest.mark.parametrize('field, value', [('horizon_steps', 0), ('margin', 0.5),
                                          ('watch', float('nan'))])
def test_bad_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        GuardSettings(**{field: value})


def test_the_watch_zone_is_the_limits_extrapolated_over_the_horizon():
    """The compiled zone against the model's own lengths and rates, straight lines ahead."""
    guard = HaltGuard(_law())
    ahead, floor, zone = guard.watch_terms(PERIOD)
    assert ahead == pytest.approx(60 * PERIOD) and floor == pytest.approx(10 * 1.5e-3)
    rng = np.random.default_rng(7)
    seen = set()
    for _ in range(400):
        x = np.concatenate([[rng.uniform(-3.0, 3.0), 0.0], rng.uniform(0.005, 0.3, 2),
                            rng.uniform(-20.0, 20.0, 2), rng.uniform(-0.5, 0.5, 2)])
        lam, dlam = MODEL.length_state(x)
        short = np.min(lam + np.minimum(dlam, 0.0) * ahead) < floor
        rel = float(np.angle(np.exp(1j * (x[0] - x[1]))))
        ends = (rel, rel + (x[4] - x[5]) * ahead)
        folding = max(ends) > -zone or min(ends) < -np.pi + zone
        expected = bool(short or folding)
        assert guard.watching(x, PERIOD) == expected and guard.watched == expected, x
        seen.add(expected)
    assert seen == {True, False}
