"""The tension controller without ROS: plans in, one command per measured state out.

A plan comes in three parts on three topics, in any order: its commanded lengths, its
reference and its contract (plan_info), matched by stamp (:class:`PlanBook`).
:class:`TensionController` answers every measured state. Before any plan it holds the
lengths it first measured; while a plan is in force it flies it with
:class:`~.tracking.PlanTracker` (Eq. 22 plus the libration feedback); after the plan it
holds the plan's final state (station keeping). It measures the control period from the
states' spacing, and holds the state at a replan time until the replan is in force
(:class:`~.replan_gate.ReplanGate`). The node around it only translates messages.
"""

from __future__ import annotations

from dataclasses import dataclass
import time
from typing import Callable, Sequence

import numpy as np

from .control_law import SingularGeometryError
from .gain_schedule import LqrWeights
from .plan_contract import PlanContract
from .replan_gate import GateDecision, ReplanGate
from .tracking import PlanTracker
from .trajectory import (
    LengthProfile, parse_length_trajectory, parse_reference, Reference, TrajectoryError,
)
from ..dynamics.scaling import Scaling
from ..dynamics.state import TETHER_NAMES
from ..interface.stamps import seconds, Stamp

# States seen before their spacing counts as the control period (its minimum: a lost
# state doubles one spacing).
SPACINGS_FOR_PERIOD = 20

# Receives (reason, kind) of an error: kind groups a flood of one error in the log.
Report = Callable[[str, 'str | None'], None]


@dataclass(frozen=True)
class ActivePlan:
    """The plan in force (nondimensional).

    Attributes
    ----------
    stamp_s : float
        Its stamp, simulated s (0: it starts with the next state).
    lengths : LengthProfile
        Its commanded lengths against tau from its start.
    reference : Reference or None
        Its reference (None: flown without one).
    """

    stamp_s: float
    lengths: LengthProfile
    reference: Reference | None


class PlanBook:
    """The parts of the plans received, matched by stamp, and the plan in force."""

    def __init__(self) -> None:
        self.lengths: tuple[float, LengthProfile] | None = None  # the latest, with its stamp
        self.references: dict[float, Reference] = {}
        self.contracts: dict[float, PlanContract] = {}
        self.active: ActivePlan | None = None

    def add_lengths(self, stamp_s: float, lengths: LengthProfile) -> None:
        """Take commanded lengths: they replace any received before."""
        self.lengths = (stamp_s, lengths)

    def add_reference(self, stamp_s: float, reference: Reference) -> None:
        """Take the reference of the plan stamped ``stamp_s``."""
        self.references = self._pending(self.references)
        self.references[stamp_s] = reference

    def add_contract(self, contract: PlanContract) -> None:
        """Take the contract of the plan stamped ``contract.start_time_s``."""
        self.contracts = self._pending(self.contracts)
        self.contracts[contract.start_time_s] = contract

    def _pending(self, parts: dict) -> dict:
        """Return the entries that may belong to the plan in force or a later one."""
        active = self.active
        return {k: v for k, v in parts.items() if active is None or k >= active.stamp_s}

    def next_plan(self, need_reference: bool) -> ActivePlan | None:
        """Return the plan the latest parts make, if it is new and complete enough.

        Parameters
        ----------
        need_reference : bool
            Whether a plan without its reference is to wait for it.
        """
        if self.lengths is None:
            return None
        stamp_s, lengths = self.lengths
        reference = self.references.get(stamp_s)
        active = self.active
        if active is not None and active.lengths is lengths and active.reference is reference:
            return None
        if reference is None and need_reference:
            return None
        return ActivePlan(stamp_s, lengths, reference)

    @property
    def contract(self) -> PlanContract | None:
        """The contract of the plan in force, once it has arrived."""
        return None if self.active is None else self.contracts.get(self.active.stamp_s)


@dataclass
class ControllerOptions:
    """What the controller does around the law.

    Attributes
    ----------
    wait_for_plan : bool
        Answer no state before a plan (with the LQR, its reference too) is in force.
    replan_wait_s : float
        Wall time to hold a state at a replan time for the replan (0: never hold).
    replan_blend_s : float
        Simulated time over which a switch of plans fades in (0: at once).
    """

    wait_for_plan: bool = False
    replan_wait_s: float = 60.0
    replan_blend_s: float = 60.0


@dataclass(frozen=True)
class Command:
    """The answer to one state (nondimensional).

    Attributes
    ----------
    stamp : Stamp
        The stamp of the state answered.
    lengths, rates : numpy.ndarray
        The commanded lengths and rates Eq. 22 used (tether 3 of an open formation: its
        held length, rate 0).
    tensions : numpy.ndarray
        The tensions to apply.
    phase : str
        'holding', 'following' or 'station keeping'.
    """

    stamp: Stamp
    lengths: np.ndarray
    rates: np.ndarray
    tensions: np.ndarray
    phase: str


def _ignore(*_args) -> None:
    return None


class TensionController:
    """Answers measured states with Eq. 22 and the libration feedback.

    Parameters
    ----------
    tracker : PlanTracker
        The law flown (its ``law`` holds the model, the gains and the limits).
    scaling : Scaling
        SI to nondimensional units.
    options : ControllerOptions, optional
        What to do around the law.
    log : callable, optional
        Receives the informational lines.
    report : callable, optional
        Receives ``(reason, kind)`` of every error.
    wall : callable, optional
        Wall clock (s) of the replan wait.
    """

    def __init__(self, tracker: PlanTracker, scaling: Scaling,
                 options: ControllerOptions | None = None,
                 log: Callable[[str], None] = _ignore, report: Report = _ignore,
                 wall: Callable[[], float] = time.monotonic) -> None:
        self.tracker, self.law, self.scaling = tracker, tracker.law, scaling
        self.model = self.law.model
        self.closed = self.law.closed
        self.options = options or ControllerOptions()
        self.log, self.report, self.wall = log, report, wall
        self.book = PlanBook()
        self.hold: np.ndarray | None = None  # lengths held before a plan (L)
        self.plan_start: float | None = None  # simulated start (s); None: next state
        self.last_state_time: float | None = None
        self.period_s: float | None = None  # the shortest spacing of the states
        self.spacings_seen = 0
        self.counts = {'commands': 0, 'rejected_states': 0, 'rejected_trajectories': 0,
                       'accepted_trajectories': 0, 'rejected_references': 0,
                       'saturated_commands': 0, 'singular_states': 0,
                       'states_ahead_of_clock': 0}
        # The state at a replan time, held until the replan: (model state, stamp).
        self.gate: ReplanGate[tuple[np.ndarray, Stamp]] = ReplanGate()
        self.gain_time_s = 0.0
        self.plan_mismatch = ''
        self.last_tensions = np.zeros(3)
        self.last_correction = np.zeros(3)
        self.phase = 'holding'

    # ------------------------------------------------------------------ plans
    def add_lengths(self, stamp_s: float, names: Sequence[str],
                    points: Sequence[tuple[float, Sequence[float], Sequence[float]]]
                    ) -> Command | None:
        """Take formation/commanded_lengths: points of (time s, lengths m, rates m/s).

        Returns the answer to a state held for this plan, if it releases one.
        """
        required = TETHER_NAMES if self.closed else TETHER_NAMES[:2]
        try:
            profile = parse_length_trajectory(names, points, required)
        except TrajectoryError as exc:
            self.counts['rejected_trajectories'] += 1
            self.report(f'rejected commanded-length trajectory: {exc}', 'trajectory')
            return None
        s = self.scaling
        self.book.add_lengths(stamp_s, LengthProfile(
            np.asarray(s.to_tau(profile.times)), np.asarray(s.to_lambda(profile.lengths)),
            None if profile.rates is None else np.asarray(s.to_lambda_rate(profile.rates))))
        self.counts['accepted_trajectories'] += 1
        self.log(f'commanded-length trajectory of {len(points)} points, '
                 f'{profile.duration:.1f} s, stamped {stamp_s:.3f} s')
        return self._activate()

    def add_reference(self, stamp_s: float, names: Sequence[str],
                      points: Sequence[tuple[float, Sequence[float], Sequence[float],
                                             Sequence[float]]]) -> Command | None:
        """Take formation/reference: points of (time s, positions, velocities, efforts)."""
        try:
            reference = parse_reference(names, points, self.scaling)
        except TrajectoryError as exc:
            self.counts['rejected_references'] += 1
            self.report(f'rejected reference: {exc}', 'reference')
            return None
        self.book.add_reference(stamp_s, reference)
        return self._activate()

    def add_contract(self, labels: Sequence[str], values: Sequence[float]) -> Command | None:
        """Take formation/plan_info (labelled values)."""
        try:
            contract = PlanContract.from_labelled_values(labels, values)
        except ValueError as exc:
            self.report(f'rejected plan_info: {exc}', 'plan_info')
            return None
        self.book.add_contract(contract)
        self._check_contract()
        return self._resume()

    def _activate(self) -> Command | None:
        """Put the latest plan in force once the parts it needs have arrived."""
        plan = self.book.next_plan(
            need_reference=self.tracker.feedback == 'lqr' and self.options.wait_for_plan)
        if plan is None:
            return None
        if self.last_state_time is not None and self.book.active is not None:
            # A plan that starts later begins from what is commanded now.
            self.hold = self._commanded_now()
        self.book.active = plan
        self.plan_start = plan.stamp_s if plan.stamp_s > 0.0 else self.last_state_time
        if self.plan_start is not None:  # else at the first state (answer)
            self._set_plan()
        when = 'at the next state' if self.plan_start is None else \
            f'at {self.plan_start:.3f} s'
        self.log(
            f'following the plan stamped {plan.stamp_s:.3f} s ({plan.lengths.times.size} '
            f'points, {self.scaling.to_seconds(plan.lengths.duration):.1f} s) starting '
            f'{when}, '
            + ('with its reference' if plan.reference is not None else 'without a reference')
            + (f'; LQR gains in {self.gain_time_s:.3f} s' if self.tracker.schedule else ''))
        self._check_contract()
        return self._resume()

    def _set_plan(self) -> None:
        plan = self.book.active
        # The hold gains need the control period: the states' spacing once measured,
        # else the plan's own sampling (made for the simulator's period).
        times = plan.lengths.times
        hold_step = self.scaling.to_tau(self.period_s) if self.period_s else (
            float(times[1] - times[0]) if times.size > 1 else 1e-3)
        self.gain_time_s = self.tracker.set_plan(
            self.scaling.to_tau(self.plan_start), plan.lengths, plan.reference, hold_step,
            blend=self.scaling.to_tau(self.options.replan_blend_s))

    def _holding(self, t: float) -> bool:
        """Whether sim time ``t`` is before any plan in force (the held lengths apply)."""
        return self.book.active is None or self.plan_start is None or t < self.plan_start

    def _commanded_now(self) -> np.ndarray:
        """Commanded lengths (nondimensional) at the last state's time."""
        t = self.last_state_time
        if self._holding(t):
            return self.hold.copy()
        return self.tracker.commanded(self.scaling.to_tau(t - self.plan_start))[0]

    def set_law(self, k1: float, k2: float, tension_min: float, tension_max: float,
                feedback: str, weights: LqrWeights, saturation: str | None = None) -> None:
        """Change the law; a plan in force gets its gains anew if they depend on the change.

        ``saturation``: what a saturating correction becomes (None: unchanged).
        """
        law, tracker = self.law, self.tracker
        regain = (k1, k2, feedback, weights) != (
            law.k1[0], law.k2[0], tracker.feedback, tracker.weights)
        law.set_gains(k1, k2)
        law.set_limits(tension_min, tension_max)
        if (feedback, weights, saturation or tracker.saturation) != (
                tracker.feedback, tracker.weights, tracker.saturation):
            tracker.set_feedback(feedback, weights, saturation)
        if regain and self.book.active is not None and self.plan_start is not None:
            self._set_plan()
        self._check_contract()

    def _check_contract(self) -> None:
        contract = self.book.contract
        if contract is None:
            return
        period = self.period_s if self.spacings_seen >= SPACINGS_FOR_PERIOD else None
        mismatch = '; '.join(contract.differences(
            float(self.law.k1[0]), float(self.law.k2[0]), period, self.tracker.feedback,
            self.tracker.weights, self.tracker.saturation))
        if mismatch and mismatch != self.plan_mismatch:
            self.report(f'flying a plan made for another law: {mismatch}', None)
        self.plan_mismatch = mismatch

    # ------------------------------------------------------------------ replans
    def replan_due(self) -> float | None:
        """Replan time of the plan in force (from its plan_info), or None."""
        contract = self.book.contract
        if contract is None or contract.next_replan_s <= 0.0:
            return None
        return contract.next_replan_s

    def _hold_for_replan(self, t: float, x: np.ndarray, stamp: Stamp) -> bool:
        """Whether the state at ``t`` waits for a replan (then it is kept to answer later)."""
        due = self.replan_due()
        wait = self.options.replan_wait_s
        decision = self.gate.offer(t, due, wait, (x, stamp), self.wall())
        if decision == GateDecision.PASS:
            return False
        if decision == GateDecision.TIMED_OUT:
            self.report(f'the replan due at {due:.3f} s has not arrived within '
                        f'replan_wait_s {wait} s; flying on the current plan', None)
            return False
        if decision == GateDecision.HOLD_NEW:
            self.log(f'holding the state at {t:.3f} s for the replan due at {due:.3f} s')
        self.phase = 'waiting for a replan'
        return True

    def _resume(self) -> Command | None:
        """Answer a state held for a replan once that replan and its plan_info are in force."""
        active = self.book.active
        stamp_s = None if active is None else active.stamp_s
        held = self.gate.release(stamp_s, stamp_s in self.book.contracts)
        return None if held is None else self.answer(*held)

    # ------------------------------------------------------------------ control
    def reject_state(self, reason: str, kind: str = 'state') -> None:
        """Count and report a state that is not answered."""
        self.counts['rejected_states'] += 1
        self.report(f'rejected state: {reason}', kind)

    def held(self, stamp: Stamp, tensions: np.ndarray) -> None:
        """Take the world's echo of the command (tension units) it held until ``stamp``."""
        self.tracker.held(self.scaling.to_tau(seconds(stamp)), tensions)

    def measured(self, stamp: Stamp, tensions: np.ndarray) -> None:
        """Take the tensions (tension units) measured over the period ending at ``stamp``.

        Non-finite ones are no measurement: the period is then flown on the commands.
        """
        if np.all(np.isfinite(tensions)):
            self.tracker.measured(self.scaling.to_tau(seconds(stamp)), tensions)

    def answer(self, x: np.ndarray, stamp: Stamp) -> Command | None:
        """Return the command for the measured state ``x`` (nondimensional) at ``stamp``.

        None when there is none to send: an older state than the last, no plan yet with
        ``wait_for_plan``, a state held for a replan, a singular geometry.
        """
        t = seconds(stamp)
        last = self.last_state_time
        if last is not None and t < last:
            self.counts['rejected_states'] += 1
            self.report(f'rejected state stamped {t:.3f} s, older than the last one at '
                        f'{last:.3f} s', 'old state')
            return None
        if last is not None and t > last:
            # The control period is the shortest spacing seen: a lost state makes one
            # spacing twice as long.
            self.spacings_seen += 1
            if self.period_s is None or t - last < self.period_s - 1e-9:
                self.period_s = t - last
            if self.spacings_seen == SPACINGS_FOR_PERIOD:
                self._check_contract()
        self.last_state_time = t
        if self.hold is None:
            self.hold, _ = self.model.length_state(x)
            self.log(f'holding the measured lengths {np.round(self.hold, 6).tolist()} L')
        active = self.book.active
        if active is None and self.options.wait_for_plan:
            self.phase = 'waiting for a plan'
            return None
        if active is not None and self.plan_start is None:
            self.plan_start = t  # a plan stamped zero starts with this state
            self._set_plan()
        if self._hold_for_replan(t, x, stamp):
            return None
        try:
            if self._holding(t):
                lam_c, dlam_c, phase = self.hold.copy(), np.zeros(3), 'holding'
                tau = self.scaling.to_tau(t)
                self.tracker.observe(tau, x)
                out = self.law.evaluate(x, lam_c)
                self.tracker.sent(tau, out.tensions)
                tensions, saturated, correction = out.tensions, out.saturated, np.zeros(3)
            else:
                cmd = self.tracker.command(self.scaling.to_tau(t), x)
                lam_c, dlam_c, phase = cmd.commanded, cmd.commanded_rates, cmd.phase
                tensions, saturated, correction = cmd.tensions, cmd.saturated, cmd.correction
        except SingularGeometryError as exc:
            self.counts['singular_states'] += 1
            self.report(f'no command at {t:.3f} s: {exc}', 'singular')
            return None
        if saturated.any():
            self.counts['saturated_commands'] += 1
        if not self.closed:  # tether 3 of an open formation has no commanded length
            missing = ~np.isfinite(lam_c)
            lam_c[missing] = self.hold[missing]
            dlam_c[missing] = 0.0
        self.last_tensions, self.last_correction = tensions, correction
        self.counts['commands'] += 1
        self.phase = phase
        return Command(stamp, lam_c, dlam_c, tensions, phase)

    # ------------------------------------------------------------------ reporting
    def status_values(self) -> dict:
        """Return the figures the node reports on /diagnostics."""
        profile = self.tracker.profile
        return {
            **self.counts, **self.gate.counts,
            'k1': self.law.k1[0], 'k2': self.law.k2[0],
            'libration_feedback': self.tracker.feedback,
            'feedback_active': self.tracker.schedule is not None,
            'gain_computation_s': self.gain_time_s,
            'saturated_lqr_steps': self.tracker.saturated_steps,
            'length_integral': self.tracker.integral,
            'last_correction': self.last_correction,
            'plan_mismatch': self.plan_mismatch,
            'next_replan_s': self.replan_due() or 0.0,
            'last_state_time_s': self.last_state_time if self.last_state_time else 0.0,
            'tensions_n': self.scaling.to_newtons(self.last_tensions),
            'trajectory_duration_s': self.scaling.to_seconds(profile.duration)
            if profile is not None and self.book.active is not None else 0.0,
        }
