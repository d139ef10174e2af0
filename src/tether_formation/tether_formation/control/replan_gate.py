"""The controller's wait for a replan at a replan time (ROS-free).

A plan whose plan_info names a replan time is replanned by the planner from the first
state stamped at or after it. :class:`ReplanGate` holds that state until the replan is in
force, for at most a wall-time budget: a lockstep flight then stays deterministic (the
same state is answered with the same plan whatever the load), and a replan that never
comes is counted and the current plan flown on.
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
from typing import Generic, TypeVar

Payload = TypeVar('Payload')


class GateDecision(enum.StrEnum):
    """What becomes of a state offered to the gate."""

    PASS = 'pass'            # answer it now
    HOLD_NEW = 'hold_new'    # held: the wait for this replan has just begun
    HOLD = 'hold'            # held: the wait goes on (the newer state replaces the held)
    TIMED_OUT = 'timed_out'  # the wait is over: answer it now with the plan in force


@dataclass(frozen=True)
class HeldState(Generic[Payload]):
    """A state held for a replan: the replan time (s), the state and when the wait began."""

    due_s: float
    state: Payload
    began_wall: float


class ReplanGate(Generic[Payload]):
    """Holds the state at a replan time until that replan is in force, with a timeout."""

    def __init__(self) -> None:
        self.waiting: HeldState[Payload] | None = None
        self.given_up: float | None = None  # the replan time waited out
        self.counts = {'replans_received': 0, 'replan_timeouts': 0}

    def offer(self, t_s: float, due_s: float | None, wait_s: float, state: Payload,
              now: float) -> GateDecision:
        """Decide about the state stamped ``t_s`` (s of simulated time).

        Parameters
        ----------
        t_s : float
            Stamp of the state.
        due_s : float or None
            Replan time of the plan in force (None: no replan scheduled).
        wait_s : float
            Longest wall time to hold for one replan, s (0: never hold).
        state : Payload
            The state, kept to be answered on :meth:`release`.
        now : float
            Wall time, s.
        """
        if due_s is None or t_s < due_s or wait_s <= 0.0 or self.given_up == due_s:
            return GateDecision.PASS
        same = self.waiting is not None and self.waiting.due_s == due_s
        began = self.waiting.began_wall if same else now
        if now - began > wait_s:
            self.counts['replan_timeouts'] += 1
            self.given_up = due_s
            self.waiting = None
            return GateDecision.TIMED_OUT
        decision = GateDecision.HOLD_NEW if self.waiting is None else GateDecision.HOLD
        self.waiting = HeldState(due_s, state, began)
        return decision

    def release(self, plan_stamp_s: float | None, has_contract: bool) -> Payload | None:
        """Return the held state once the replan is in force (and forget it), else None.

        Parameters
        ----------
        plan_stamp_s : float or None
            Stamp of the plan in force (None: no plan).
        has_contract : bool
            Whether that plan's plan_info has arrived (it names the next replan time).
        """
        held = self.waiting
        if held is None or plan_stamp_s is None or plan_stamp_s < held.due_s \
                or not has_contract:
            return None
        self.waiting = None
        self.counts['replans_received'] += 1
        return held.state
