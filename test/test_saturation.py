"""A saturating libration correction shortened as a whole (``lqr.saturation: scale``).

Independent checks: the shortened command against the largest share found by bisection
on the limits themselves, the direction of the correction kept, and the tracker's
commands against Eq. 22 alone and with the whole correction, each evaluated on its own.
"""

from __future__ import annotations


import casadi as ca
from held_formation import hold_only, PERIOD
import numpy as np
import pytest

from tether_formation.control.control_law import TensionLaw
from tether_formation.control.law_settings import LqrWeights
from tether_formation.control.plan_contract import PlanContract
from tether_formation.control.saturation import scaled_command
from tether_formation.control.tracking import fly, PlanTracker
from tether_formation.dynamics.integrator import HeldTensionIntegrator
from tether_formation.dynamics.model import FormationModel


def _scaled_function(tethers: int) -> ca.Function:
    plain, raw = ca.SX.sym('plain', 3), ca.SX.sym('raw', 3)
    lo, hi = ca.SX.sym('lo'), ca.SX.sym('hi')
    return ca.Function('scaled', [plain, raw, lo, hi],
                       [scaled_command(plain, raw, lo, hi, tethers)])


def _largest_share(plain: np.ndarray, raw: np.ndarray, lo: float, hi: float,
                   tethers: int) -> float:
    """Bisection on the limits: the largest s that keeps the tethers plain holds inside."""
    held = [j for j in range(tethers) if lo <= plain[j] <= hi]

    def fits(s: float) -> bool:
        cmd = plain + s * (raw - plain)
        return all(lo <= cmd[j] <= hi for j in held)

    if fits(1.0):
        return 1.0
    a, b = 0.0, 1.0
    for _ in range(80):
        m = 0.5 * (a + b)
        a, b = (m, b) if fits(m) else (a, m)
    return a


@pytest.mark.parametrize('tethers', [3, 2])
def test_the_share_is_the_largest_that_keeps_the_limits(tethers):
    """Random commands: the share matches bisection, the direction is kept, clip elsewhere."""
    scaled = _scaled_function(tethers)
    rng = np.random.default_rng(3)
    lo, hi = 0.0, 2.0
    shortened = 0
    for _ in range(500):
        plain = rng.uniform(-0.5, 2.5, 3)
        raw = plain + rng.normal(0.0, 1.5, 3)
        out = np.asarray(scaled(plain, raw, lo, hi)).ravel()
        share = _largest_share(plain, raw, lo, hi, tethers)
        expected = np.clip(plain + share * (raw - plain), lo, hi)
        np.testing.assert_allclose(out, expected, atol=1e-12)
        assert np.all((out >= lo) & (out <= hi))
        shortened += share < 1.0
    assert shortened > 100  # the cases exercise the shortening, not only the clip


def test_an_unsaturated_command_is_the_law_to_the_bit():
    scaled = _scaled_function(3)
    plain = np.array([0.3, 0.7, 1.1])
    raw = plain + np.array([0.1234567, -0.2345678, 0.3456789])
    out = np.asarray(scaled(plain, raw, 0.0, 2.0)).ravel()
    assert out.tobytes() == raw.tobytes()


def test_a_crossing_tether_shortens_the_others_correction():
    """Closed form: tether 2's correction would take it to -0.1; it may take it to 0."""
    scaled = _scaled_function(3)
    plain = np.array([1.0, 0.2, 1.0])
    raw = np.array([1.6, -0.1, 0.4])  # the correction (0.6, -0.3, -0.6)
    out = np.asarray(scaled(plain, raw, 0.0, 10.0)).ravel()
    share = 0.2 / 0.3
    np.testing.assert_allclose(out, plain + share * (raw - plain), rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(out[1], 0.0, atol=1e-15)


def test_the_tracker_sends_eq22_plus_the_shortened_correction():
    """Each command against Eq. 22 alone and with the whole correction, evaluated apart."""
    model = FormationModel.from_masses((100.0, 100.0, 100.0))
    x, profile, reference = hold_only(model)
    u0 = reference.tensions[:, 0]
    upper = 1.05 * u0.max()
    trackers = {mode: PlanTracker(TensionLaw(model, 100.0, 10.0, 0.0, upper), 'lqr',
                                  saturation=mode) for mode in ('clip', 'scale')}
    for tracker in trackers.values():
        tracker.set_plan(0.0, profile, reference, PERIOD)
    disturbed = x.copy()
    disturbed[4] += 0.2  # a spin-rate error: the correction moves all three tensions
    disturbed[2] += 2e-4
    outs = {mode: t.command(0.0, disturbed) for mode, t in trackers.items()}
    clip, scale = outs['clip'], outs['scale']
    plain = TensionLaw(model, 100.0, 10.0, 0.0, np.inf).evaluate(
        disturbed, clip.commanded).unclipped
    whole = plain + clip.correction
    assert np.any(whole > upper), 'the case must saturate'
    np.testing.assert_allclose(clip.tensions, np.clip(whole, 0.0, upper), rtol=1e-12)
    share = _largest_share(plain, whole, 0.0, upper, 3)
    assert 0.0 < share < 1.0
    expected = np.clip(plain + share * clip.correction, 0.0, upper)  # tether 3: Eq. 22's clip
    np.testing.assert_allclose(scale.tensions, expected, rtol=1e-9)
    # Saturated either way: the integral is frozen in both.
    assert all(t.saturated_steps == 1 for t in trackers.values())


def test_a_flight_that_never_saturates_is_the_same_to_the_bit():
    model = FormationModel.from_masses((100.0, 100.0, 100.0))
    truth = FormationModel.from_masses((105.0, 100.0, 95.0))
    x, profile, reference = hold_only(model)
    times = np.arange(400) * PERIOD
    flown = {}
    for mode in ('clip', 'scale'):
        tracker = PlanTracker(TensionLaw(model, 100.0, 10.0, 0.0, 1e3), 'lqr',
                              saturation=mode)
        tracker.set_plan(0.0, profile, reference, PERIOD)
        flown[mode] = fly(tracker, HeldTensionIntegrator(truth), x, times, PERIOD)
        assert tracker.saturated_steps == 0
    assert flown['clip'].tobytes() == flown['scale'].tobytes()


def test_an_unknown_mode_is_refused_and_the_contract_names_a_change():
    model = FormationModel.from_masses((100.0, 100.0, 100.0))
    with pytest.raises(ValueError, match='lqr.saturation'):
        PlanTracker(TensionLaw(model), 'lqr', saturation='squash')
    tracker = PlanTracker(TensionLaw(model), 'lqr')
    with pytest.raises(ValueError, match='lqr.saturation'):
        tracker.set_feedback('lqr', LqrWeights(), 'squash')
    assert tracker.saturation == 'clip'
    contract = PlanContract(1.0, 100.0, 10.0, 1.0, 'lqr', LqrWeights(), 0.01, 0.02,
                            saturation='scale')
    labels, values = contract.labelled_values()
    assert PlanContract.from_labelled_values(labels, values) == contract
    assert contract.differences(100.0, 10.0, 1.0, 'lqr', LqrWeights(), 'scale') == []
    assert 'lqr.saturation clip' in contract.differences(
        100.0, 10.0, 1.0, 'lqr', LqrWeights(), 'clip')[0]


def test_a_tracker_switched_to_scale_commands_as_one_made_so():
    """The mode set at run time (the controller's parameter) rebuilds the step."""
    model = FormationModel.from_masses((100.0, 100.0, 100.0))
    x, profile, reference = hold_only(model)
    upper = 1.05 * reference.tensions[:, 0].max()
    switched = PlanTracker(TensionLaw(model, 100.0, 10.0, 0.0, upper), 'lqr')
    switched.set_feedback('lqr', LqrWeights(), 'scale')
    made = PlanTracker(TensionLaw(model, 100.0, 10.0, 0.0, upper), 'lqr', saturation='scale')
    disturbed = x.copy()
    disturbed[4] += 0.2
    for tracker in (switched, made):
        tracker.set_plan(0.0, profile, reference, PERIOD)
    np.testing.assert_array_equal(switched.command(0.0, disturbed).tensions,
                                  made.command(0.0, disturbed).tensions)
