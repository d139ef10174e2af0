"""Which world estimate a replan plans with (ROS-free).

The controller's estimator sends its estimate every so often, and once more, marked with
the replan time, at the first state of each replan time. The planner receives that state
from the simulator and the estimate from the controller, in whichever order the two
arrive. :class:`ReplanEstimate` pairs them: a replan due at a time plans with the
estimate marked with that time, waiting for it (for a bounded wall time) if the state
came first. A lockstep flight then replans with the same masses however the messages
race; without an estimator (no estimate ever arrived) nothing waits.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

Payload = TypeVar('Payload')


@dataclass(frozen=True)
class MassEstimate:
    """The masses of one world estimate.

    Attributes
    ----------
    time_s : float
        Simulated time of the last state the estimator had taken.
    masses_kg : numpy.ndarray
        The three estimated masses.
    replan_s : float
        The replan time it was sent for (0: a periodic estimate).
    """

    time_s: float
    masses_kg: np.ndarray
    replan_s: float = 0.0


@dataclass(frozen=True)
class WaitingReplan(Generic[Payload]):
    """A replan waiting for its estimate: its time (s), what starts it, the wait's start."""

    due_s: float
    replan: Payload
    began_wall: float


class ReplanEstimate(Generic[Payload]):
    """Pairs each replan with the estimate sent for its replan time.

    Attributes
    ----------
    latest : MassEstimate or None
        The last estimate taken.
    for_replan : MassEstimate or None
        The last one sent for a replan time.
    waiting : WaitingReplan or None
        The replan held until its estimate arrives.
    """

    def __init__(self) -> None:
        self.latest: MassEstimate | None = None
        self.for_replan: MassEstimate | None = None
        self.waiting: WaitingReplan[Payload] | None = None
        self.counts = {'estimate_waits': 0, 'estimate_wait_timeouts': 0}

    def take(self, estimate: MassEstimate) -> WaitingReplan[Payload] | None:
        """Keep ``estimate``; return the waiting replan it completes (forgotten), if any."""
        self.latest = estimate
        if estimate.replan_s > 0.0:
            self.for_replan = estimate
        held = self.waiting
        if held is not None and estimate.replan_s == held.due_s:
            self.waiting = None
            return held
        return None

    def offer(self, due_s: float | None, replan: Payload, now: float) -> MassEstimate | None:
        """Return the estimate to replan with now, or None and hold ``replan`` for it.

        Parameters
        ----------
        due_s : float or None
            The replan time (None: a replan out of schedule, which takes the latest).
        replan : Payload
            What starts the replan, kept while it waits.
        now : float
            Wall time, s.

        Returns
        -------
        MassEstimate or None
            The estimate sent for ``due_s`` if it is here, else the latest when no
            estimate is expected (none ever arrived, or no replan time). None: held.
        """
        marked = self.for_replan
        if marked is not None and marked.replan_s == due_s:
            return marked
        if self.latest is None or due_s is None:
            return self.latest
        self.waiting = WaitingReplan(due_s, replan, now)
        self.counts['estimate_waits'] += 1
        return None

    def expire(self, now: float, wait_s: float) -> WaitingReplan[Payload] | None:
        """Return the waiting replan (forgotten) once it has waited over ``wait_s``."""
        held = self.waiting
        if held is None or now - held.began_wall <= wait_s:
            return None
        self.waiting = None
        self.counts['estimate_wait_timeouts'] += 1
        return held
