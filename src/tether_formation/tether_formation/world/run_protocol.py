"""The simulator's run protocol: run states, command acceptance, pauses and resends.

ROS-free, so that the rules that keep a lockstep run deterministic are tested without
DDS. :class:`RunProtocol` decides; the simulator node only integrates, publishes and
keeps the timers. Times are integer nanoseconds of simulated time (stamps compare
exactly); wall times are seconds handed in by the caller.

Lockstep: the state at ``t_k`` waits for the command stamped ``t_k``; older commands are
stale, a second one for ``t_k`` is a duplicate, a later one is from the future.
Free-running: the latest command is held and the run steps on a timer; a command older
than the previous one is stale, one with the same stamp a duplicate. Once the held
command is older than the timeout, the run pauses until a command answers the current
state.

:class:`RunStatus` is the typed form of the run's state on ``formation/run_status``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import enum
import re
from typing import Callable, Generic, Sequence, TypeVar

Payload = TypeVar('Payload')


class _Coded(enum.StrEnum):
    """A string enum with an integer code on the wire: its declaration order.

    Append new members at the end, or the codes of recorded runs change meaning.
    """

    @property
    def code(self) -> int:
        """Return the integer code of this member."""
        return list(type(self)).index(self)

    @classmethod
    def from_code(cls, code: float) -> '_Coded':
        """Return the member of an integer code.

        Raises
        ------
        ValueError
            For a code that is not a whole number naming a member.
        """
        members = list(cls)
        if code != int(code) or not 0 <= int(code) < len(members):
            what = re.sub(r'(?<!^)([A-Z])', r' \1', cls.__name__).lower()  # 'run state'
            raise ValueError(f'{what} code {code} is unknown')
        return members[int(code)]


class RunState(_Coded):
    """State of a simulated run; its value is the name /diagnostics shows."""

    WAITING_FOR_PLAN = 'waiting_for_plan'
    WAITING = 'waiting'
    RUNNING = 'running'
    PAUSED = 'paused'
    FINISHED = 'finished'
    HALTED = 'halted'

    @property
    def ended(self) -> bool:
        """Whether the run is over (finished or halted)."""
        return self in (RunState.FINISHED, RunState.HALTED)


class EndReason(_Coded):
    """Why a run ended (``none`` while it goes on)."""

    NONE = 'none'
    END_TIME = 'end_time'                  # end_time_s reached
    PLAN_END = 'plan_end'                  # the plan's end plus settle_orbits reached
    INITIAL_STATE = 'initial_state'        # the initial state is inadmissible
    STATE_VIOLATION = 'state_violation'    # a physical limit was crossed
    TENSION_VIOLATION = 'tension_violation'  # a tether was commanded to push
    INTEGRATION_FAILED = 'integration_failed'

    @property
    def is_halt(self) -> bool:
        """Whether this reason stops the run as a failure (exit status 1)."""
        return self not in (EndReason.NONE, EndReason.END_TIME, EndReason.PLAN_END)


class Verdict(enum.StrEnum):
    """What becomes of a tension command offered to the protocol."""

    ACCEPTED = 'accepted'
    IGNORED = 'ignored'      # no run to command: waiting for the plan, or ended
    FUTURE = 'future'        # stamped after the current state
    STALE = 'stale'          # answers an older state (or is older than the last command)
    DUPLICATE = 'duplicate'  # a second answer to the same state


class Tick(enum.StrEnum):
    """What a free-running timer tick must do."""

    NOTHING = 'nothing'
    STEP = 'step'            # integrate one period with :attr:`RunProtocol.held`
    PAUSE = 'pause'          # the held command timed out: the run has just paused
    REPEAT = 'repeat'        # waiting for the first command: publish the state again


_NS = 1_000_000_000
# Labels of formation/run_status, in message order.
RUN_STATUS_LABELS = ('run_state', 'end_reason', 'stamp_sec', 'stamp_nanosec', 'time_s',
                     'steps')


@dataclass(frozen=True)
class RunStatus:
    """The run's state as carried on formation/run_status.

    Attributes
    ----------
    state : RunState
        The state the run has just entered.
    end_reason : EndReason
        Why it ended (``NONE`` unless :attr:`state` is finished or halted).
    stamp_ns : int
        Simulated time of the current state, ns: for an ended run, its final state.
    steps : int
        Integration steps taken so far.
    """

    state: RunState
    end_reason: EndReason
    stamp_ns: int
    steps: int

    def labelled_values(self) -> tuple[list[str], list[float]]:
        """Return the labels and values of the message form (all doubles).

        The stamp goes as whole seconds and nanoseconds, each exact in a double (a
        stamp in ns is not beyond 2**53 ns, 104 days); ``time_s`` repeats it in seconds
        for plots and people.
        """
        values = [float(self.state.code), float(self.end_reason.code),
                  float(self.stamp_ns // _NS), float(self.stamp_ns % _NS),
                  self.stamp_ns * 1e-9, float(self.steps)]
        return list(RUN_STATUS_LABELS), values

    @classmethod
    def from_labelled_values(cls, labels: Sequence[str],
                             values: Sequence[float]) -> 'RunStatus':
        """Inverse of :meth:`labelled_values`.

        Raises
        ------
        ValueError
            For a missing label, a size mismatch, an unknown code or a value that is not
            a whole number where one is required.
        """
        if len(labels) != len(values):
            raise ValueError(f'{len(labels)} labels for {len(values)} values')
        data = dict(zip(labels, (float(v) for v in values)))
        missing = [k for k in RUN_STATUS_LABELS if k not in data]
        if missing:
            raise ValueError(f'run_status lacks {missing}')
        whole = {}
        for key in ('run_state', 'end_reason', 'stamp_sec', 'stamp_nanosec', 'steps'):
            v = data[key]
            if not (v == v and abs(v) < 2.0 ** 53 and v == int(v) and v >= 0):
                raise ValueError(f'run_status {key} must be a whole number >= 0, got {v}')
            whole[key] = int(v)
        if whole['stamp_nanosec'] >= _NS:
            raise ValueError(f'run_status stamp_nanosec {whole["stamp_nanosec"]} >= 1e9')
        return cls(RunState.from_code(whole['run_state']),
                   EndReason.from_code(whole['end_reason']),
                   whole['stamp_sec'] * _NS + whole['stamp_nanosec'], whole['steps'])


class RunProtocol(Generic[Payload]):
    """Decides what the simulator does with each command, tick and resend check.

    Parameters
    ----------
    lockstep : bool
        Lockstep (True) or free-running protocol.
    period_ns : int
        Control period, ns of simulated time.
    epoch_ns : int
        Simulated time of the first state, ns.
    wait_for_plan : bool
        The run begins in ``WAITING_FOR_PLAN`` (its initial state comes with the plan).
    on_change : callable, optional
        Called with the new :class:`RunStatus` on every change of state.
    latency_periods : int
        Free-running: a command answering the state at ``t`` is held from the step that
        begins at ``t + latency_periods * period`` (or at once, if it arrives later), so
        that the loop's delay is that many periods however late within it the command
        arrives; 0: each command is held from the tick after it arrives.
    """

    COUNTERS = ('stale', 'duplicate', 'future', 'resends', 'late_command_steps',
                'command_timeouts')

    def __init__(self, lockstep: bool, period_ns: int, epoch_ns: int, wait_for_plan: bool,
                 on_change: Callable[[RunStatus], None] | None = None,
                 latency_periods: int = 0) -> None:
        if period_ns <= 0:
            raise ValueError(f'period_ns must be > 0, got {period_ns}')
        if latency_periods < 0 or (lockstep and latency_periods):
            raise ValueError(f'command_latency_periods: expected 0 or more periods, and 0 in '
                             f'lockstep (each state waits for its own command), got '
                             f'{latency_periods}')
        self.lockstep = lockstep
        self.period_ns = period_ns
        self.epoch_ns = epoch_ns
        self.step_index = 0
        self.state = RunState.WAITING_FOR_PLAN if wait_for_plan else RunState.WAITING
        self.end_reason = EndReason.NONE
        self.on_change = on_change
        # Lockstep: the current state still awaits its command.
        self.pending = True
        self.last_command_ns = -1
        self.held: Payload | None = None  # free-running: the command flown
        self.held_ns = -1  # the state it answers
        self.latency_ns = latency_periods * period_ns
        # Free-running with a latency: the commands accepted and not yet due, oldest first.
        self.due: deque[tuple[int, Payload]] = deque()
        self.counts = dict.fromkeys(self.COUNTERS, 0)
        # Free-running: how many steps flew a command that answers a state so many
        # periods older than the step's own (0: on time).
        self.command_ages: dict[int, int] = {}

    # ------------------------------------------------------------------ state
    @property
    def time_ns(self) -> int:
        """Simulated time of the current state, ns."""
        return self.epoch_ns + self.step_index * self.period_ns

    def status(self) -> RunStatus:
        """Return the run's status now."""
        return RunStatus(self.state, self.end_reason, self.time_ns, self.step_index)

    def _enter(self, state: RunState) -> None:
        self.state = state
        if self.on_change is not None:
            self.on_change(self.status())

    def plan_arrived(self, start_ns: int | None) -> bool:
        """Take the plan's start; whether the run stopped waiting for it.

        Parameters
        ----------
        start_ns : int or None
            Simulated start of the plan, ns (None: the run's own start time).
        """
        if self.state != RunState.WAITING_FOR_PLAN:
            return False
        if start_ns is not None:
            self.epoch_ns = start_ns
        self._enter(RunState.WAITING)
        return True

    # ------------------------------------------------------------------ commands
    @property
    def accepting(self) -> bool:
        """Whether commands are looked at (else :data:`Verdict.IGNORED`, not counted)."""
        return self.state not in (RunState.WAITING_FOR_PLAN, RunState.FINISHED,
                                  RunState.HALTED)

    def classify(self, cmd_ns: int) -> Verdict:
        """Return what a command stamped ``cmd_ns`` is, counting the refusals.

        ``ACCEPTED`` only says that the command may be flown; call :meth:`accept` to fly
        it (the caller may still refuse it, e.g. for a tension that pushes).
        """
        if not self.accepting:
            return Verdict.IGNORED
        verdict = Verdict.ACCEPTED
        if cmd_ns > self.time_ns:
            verdict = Verdict.FUTURE
        elif self.lockstep:
            if cmd_ns < self.time_ns:
                verdict = Verdict.STALE
            elif not self.pending:
                verdict = Verdict.DUPLICATE
        elif cmd_ns < self.last_command_ns:
            verdict = Verdict.STALE
        elif cmd_ns == self.last_command_ns:
            verdict = Verdict.DUPLICATE
        if verdict != Verdict.ACCEPTED:
            self.counts[verdict.value] += 1
        return verdict

    def accept(self, cmd_ns: int, command: Payload) -> tuple[RunState | None, bool]:
        """Take a command that :meth:`classify` accepted.

        Returns
        -------
        entered : RunState or None
            ``RUNNING`` when this command started or resumed the run, else None.
        step : bool
            Whether to integrate one period with ``command`` now (lockstep); in
            free-running the command is held for the ticks instead.
        """
        self.last_command_ns = cmd_ns
        entered = None
        if self.state == RunState.WAITING or (
                self.state == RunState.PAUSED and cmd_ns == self.time_ns):
            entered = RunState.RUNNING
            self._enter(RunState.RUNNING)
        if self.lockstep:
            self.pending = False
            return entered, True
        self.due.append((cmd_ns, command))
        if self.held is None:  # nothing flies before the first command: it is due at once
            self.held_ns, self.held = self.due.popleft()
        return entered, False

    def _take_due(self) -> None:
        """Hold the newest command that is due at the current state."""
        due_ns = self.time_ns - self.latency_ns
        while self.due and self.due[0][0] <= due_ns:
            self.held_ns, self.held = self.due.popleft()

    def tick(self, timeout_ns: int) -> Tick:
        """Return what a free-running tick does (timeout_ns 0: commands never time out).

        A ``STEP`` counts a late step when the held command answers an older state.
        """
        if self.state == RunState.RUNNING and self.held is not None:
            self._take_due()
            age_ns = self.time_ns - self.last_command_ns
            if 0 < timeout_ns < age_ns:
                # Better a paused simulation than one flown on a command this old.
                self.counts['command_timeouts'] += 1
                self._enter(RunState.PAUSED)
                return Tick.PAUSE
            flown_ns = self.time_ns - self.held_ns
            if flown_ns > 0:
                self.counts['late_command_steps'] += 1
            periods = flown_ns // self.period_ns
            self.command_ages[periods] = self.command_ages.get(periods, 0) + 1
            return Tick.STEP
        if self.state == RunState.WAITING:
            return Tick.REPEAT
        return Tick.NOTHING

    @property
    def command_age_ns(self) -> int:
        """Simulated time between the current state and the latest command, ns."""
        return self.time_ns - self.last_command_ns

    # ------------------------------------------------------------------ steps and end
    def stepped(self) -> None:
        """Count one integrated period: the new state awaits its command."""
        self.step_index += 1
        self.pending = True

    def finish_if_due(self, end_ns: int, reason: EndReason = EndReason.END_TIME) -> bool:
        """Finish the run once the current state reaches ``end_ns`` (< 0: no end)."""
        if self.state.ended or not 0 <= end_ns <= self.time_ns:
            return False
        self.end_reason = reason
        self._enter(RunState.FINISHED)
        return True

    def halt(self, reason: EndReason) -> None:
        """Stop the run for a failure."""
        if not reason.is_halt:
            raise ValueError(f'{reason} is not a reason to halt')
        self.end_reason = reason
        self._enter(RunState.HALTED)

    # ------------------------------------------------------------------ resends
    def resend_due(self, idle_s: float, resend_s: float, listeners_ready: bool) -> bool:
        """Whether to publish the current state again, counting a resend.

        Parameters
        ----------
        idle_s : float
            Wall time since the state was last published, s.
        resend_s : float
            Wall time after which an unanswered state goes out again, s.
        listeners_ready : bool
            Whether the run's listeners have subscribed (a run that has not started
            waits for them).
        """
        if self.state == RunState.WAITING_FOR_PLAN or (
                self.state == RunState.WAITING and not listeners_ready):
            return False
        unanswered = (self.lockstep and self.pending
                      and self.state in (RunState.WAITING, RunState.RUNNING)) \
            or self.state == RunState.PAUSED
        if not unanswered or idle_s <= resend_s:
            return False
        if self.state != RunState.WAITING:
            self.counts['resends'] += 1
        return True
