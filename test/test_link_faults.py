"""Core: the seeded fault decisions of the relay, without ROS.

Checks against binomial statistics, a conservation count, the reorder rule and the
reproducibility that lets a fault run be repeated from its seed.
"""

from __future__ import annotations

import math

import pytest
from tether_formation.world.link_faults import FaultRates, FaultyLink

N = 20000


def _run(rates: FaultRates, seed: int = 7):
    link = FaultyLink(rates, seed)
    out = [link.offer(k, float(k)) for k in range(N)]
    return link, out


@pytest.mark.parametrize('field', ['loss', 'duplicate'])
def test_rates_match_binomial_statistics(field):
    p = 0.1
    link, _ = _run(FaultRates(**{field: p}))
    count = link.counts['dropped' if field == 'loss' else 'duplicated']
    sigma = math.sqrt(N * p * (1.0 - p))
    assert abs(count - N * p) < 5.0 * sigma, count


def test_every_message_is_dropped_delivered_or_held():
    link, out = _run(FaultRates(loss=0.1, duplicate=0.1, reorder=0.1))
    c = link.counts
    delivered = sum(len(d) for d in out)
    assert delivered == c['delivered']
    # Conservation: each survivor comes out once, plus its duplicate, unless still held.
    held_copies = link.held
    assert delivered == c['received'] - c['dropped'] + c['duplicated'] - held_copies
    payloads = [p for d in out for _, p in d]
    assert max(payloads.count(k) for k in range(0, N, 97)) <= 2
    assert len(set(payloads)) == c['received'] - c['dropped'] - min(held_copies, 1)


def test_a_held_message_comes_out_after_the_next_one():
    link, out = _run(FaultRates(reorder=0.2))
    swaps = 0
    for k, deliveries in enumerate(out):
        payloads = [p for _, p in deliveries]
        if not payloads:
            # Held back: it is the second delivery of the next message that is not held.
            later = next(d for d in out[k + 1:] if d)
            assert [p for _, p in later][-1] == k
            swaps += 1
    assert swaps == link.counts['reordered']
    assert swaps > 0.15 * N * 0.8


def test_delays_lie_within_delay_and_jitter():
    _, out = _run(FaultRates(delay_s=0.5, jitter_s=0.25))
    lags = [t - p for d in out for t, p in d]
    assert min(lags) >= 0.5 and max(lags) <= 0.75
    assert max(lags) - min(lags) > 0.2


def test_the_same_seed_repeats_the_run_and_another_does_not():
    rates = FaultRates(loss=0.1, duplicate=0.05, reorder=0.05, jitter_s=0.01)
    _, a = _run(rates, seed=3)
    _, b = _run(rates, seed=3)
    _, c = _run(rates, seed=4)
    assert a == b and a != c


@pytest.mark.parametrize('rates, reason', [
    (FaultRates(loss=1.5), 'loss is a probability'),
    (FaultRates(reorder=-0.1), 'reorder must be finite and >= 0'),
    (FaultRates(delay_s=math.nan), 'delay_s must be finite'),
])
def test_invalid_rates_are_refused_naming_the_field(rates, reason):
    with pytest.raises(ValueError, match=reason):
        FaultyLink(rates, 0)
