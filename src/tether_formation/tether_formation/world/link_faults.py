"""Seeded faults of one message link: loss, duplication, reordering and delay.

The decisions are made here, without ROS, so that a fault run can be reproduced from its
seed and the statistics checked in a unit test. :class:`FaultyLink` draws the same number
of random values for every message, so the fate of message k depends only on the seed,
the rates and k.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Generic, TypeVar

import numpy as np

Payload = TypeVar('Payload')


@dataclass(frozen=True)
class FaultRates:
    """What a link does to the messages it carries.

    Attributes
    ----------
    loss, duplicate, reorder : float
        Probabilities per message of dropping it, delivering it twice, and holding it
        back until the next message has been delivered.
    delay_s, jitter_s : float
        Fixed delay of every delivery and the upper bound of a uniform extra delay, s.
    """

    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0

    def errors(self) -> list[str]:
        """Reasons these rates are invalid (empty when valid), each naming its field."""
        out = []
        for f in fields(self):
            value = getattr(self, f.name)
            if not np.isfinite(value) or value < 0.0:
                out.append(f'{f.name} must be finite and >= 0, got {value}')
            elif f.name in ('loss', 'duplicate', 'reorder') and value > 1.0:
                out.append(f'{f.name} is a probability, got {value}')
        return out


class FaultyLink(Generic[Payload]):
    """Decides the deliveries of each message offered to a faulty link.

    Parameters
    ----------
    rates : FaultRates
        The faults; :attr:`rates` may be replaced between messages.
    seed : int
        Seed of the random generator.
    """

    def __init__(self, rates: FaultRates, seed: int) -> None:
        reasons = rates.errors()
        if reasons:
            raise ValueError('; '.join(reasons))
        self.rates = rates
        self._rng = np.random.default_rng(seed)
        self._held: list[tuple[float, Payload]] = []
        self.counts = {'received': 0, 'dropped': 0, 'duplicated': 0, 'reordered': 0,
                       'delivered': 0}

    def offer(self, payload: Payload, now: float) -> list[tuple[float, Payload]]:
        """Return the deliveries (time, payload) that the message arriving at ``now`` causes.

        A message held back for reordering comes out after the next message that is
        not itself held back, with that message's delivery time.
        """
        r = self.rates
        lose, twice, hold, *jitter = self._rng.random(5)
        self.counts['received'] += 1
        if lose < r.loss:
            self.counts['dropped'] += 1
            return []
        copies = 2 if twice < r.duplicate else 1
        self.counts['duplicated'] += copies - 1
        out = [(now + r.delay_s + r.jitter_s * jitter[k], payload) for k in range(copies)]
        if hold < r.reorder and not self._held:
            self.counts['reordered'] += 1
            self._held = out
            return []
        if self._held:
            last = max(t for t, _ in out)
            out += [(max(t, last), p) for t, p in self._held]
            self._held = []
        self.counts['delivered'] += len(out)
        return out

    @property
    def held(self) -> int:
        """Messages held back for reordering and not delivered yet."""
        return len(self._held)
