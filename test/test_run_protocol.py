"""Core: the simulator's run protocol, the controller's replan gate and the log throttle.

Without ROS: the lockstep rules against a constructed stream of stale, duplicate and
future commands whose counts are known, the free-running timeout and pause, a latency
that flies every command a fixed number of periods after its state, resends,
the run_status contract (exact stamps, refused malformed messages), the replan waits,
and the log limit's counts, which must add up to every error.
"""

from __future__ import annotations

import random
import re

import pytest
from tether_formation.control.replan_gate import GateDecision, ReplanGate
from tether_formation.records.log_throttle import LogThrottle
from tether_formation.world.run_protocol import (
    EndReason, RUN_STATUS_LABELS, RunProtocol, RunState, RunStatus, Tick, Verdict,
)

P = 1_000_000_000  # control period, ns


def _lockstep(**kwargs) -> RunProtocol:
    return RunProtocol(True, P, 0, False, **kwargs)


def test_codes_are_the_message_contract():
    # The integer codes travel on formation/run_status: a reordering breaks readers.
    assert [s.code for s in RunState] == list(range(6))
    assert [str(s) for s in RunState] == ['waiting_for_plan', 'waiting', 'running', 'paused',
                                          'finished', 'halted']
    assert [r.code for r in EndReason] == list(range(7))
    assert EndReason.from_code(5) == EndReason.TENSION_VIOLATION
    assert [r for r in EndReason if r.is_halt] == [
        EndReason.INITIAL_STATE, EndReason.STATE_VIOLATION, EndReason.TENSION_VIOLATION,
        EndReason.INTEGRATION_FAILED]


def test_lockstep_flies_exactly_one_command_per_state_whatever_else_arrives():
    """Each state gets good, stale, duplicate and future commands in random order."""
    rng = random.Random(3)
    changes = []
    proto = _lockstep(on_change=changes.append)
    expected = {'stale': 0, 'duplicate': 0, 'future': 0}
    flown = []
    for k in range(200):
        t = k * P
        answers = [('good', t)] + [('duplicate', t)] * rng.randrange(3)
        answers += [('stale', rng.randrange(0, t)) for _ in range(rng.randrange(3) if k else 0)]
        answers += [('future', t + rng.randrange(1, 5 * P)) for _ in range(rng.randrange(3))]
        # The first answer for t flies; the rest must be refused whatever their order.
        first_good = True
        rng.shuffle(answers)
        for kind, stamp in answers:
            verdict = proto.classify(stamp)
            if kind in ('good', 'duplicate') and first_good:
                assert verdict == Verdict.ACCEPTED
                first_good = False
                _, step = proto.accept(stamp, stamp)
                assert step
                flown.append(stamp)
                continue
            kind = 'duplicate' if kind == 'good' else kind
            expected[kind] += 1
            assert verdict == Verdict(kind), (k, kind, stamp)
        proto.stepped()
    assert flown == [k * P for k in range(200)]
    assert {k: proto.counts[k] for k in expected} == expected
    assert proto.time_ns == 200 * P and proto.step_index == 200
    # One change of state: waiting -> running at the first command.
    assert changes == [RunStatus(RunState.RUNNING, EndReason.NONE, 0, 0)]


def test_commands_before_the_plan_and_after_the_end_are_ignored_uncounted():
    changes = []
    proto = RunProtocol(True, P, 0, True, on_change=changes.append)
    assert proto.state == RunState.WAITING_FOR_PLAN
    assert proto.classify(0) == Verdict.IGNORED
    assert proto.plan_arrived(7 * P) and proto.time_ns == 7 * P
    assert not proto.plan_arrived(9 * P) and proto.time_ns == 7 * P  # only the first
    proto.accept(7 * P, None)
    proto.stepped()
    assert not proto.finish_if_due(-1)  # no end time
    assert not proto.finish_if_due(9 * P)
    proto.accept(8 * P, None)
    proto.stepped()
    assert proto.finish_if_due(9 * P, EndReason.PLAN_END)
    assert proto.classify(9 * P) == Verdict.IGNORED
    assert proto.counts == dict.fromkeys(RunProtocol.COUNTERS, 0)
    states = [c.state for c in changes]
    assert states == [RunState.WAITING, RunState.RUNNING, RunState.FINISHED]
    assert changes[-1] == RunStatus(RunState.FINISHED, EndReason.PLAN_END, 9 * P, 2)
    with pytest.raises(ValueError, match='not a reason to halt'):
        proto.halt(EndReason.END_TIME)


def test_free_running_with_a_latency_flies_each_command_that_many_periods_after_its_state():
    """A command is held from its state plus 3 periods, however late within them it came.

    Each command answering the state at k arrives at a tick drawn from k to k + 3 (the
    first on time); the command flown over step j must be the one answering j - 3.
    One that comes later than that (answering 20, arriving at 25) flies from its arrival.
    """
    proto = RunProtocol(False, P, 0, False, latency_periods=3)
    rng = random.Random(4)
    arrivals: dict[int, list[int]] = {}
    last = 0
    for k in range(40):  # in order: a command older than the latest is stale
        last = max(last, k + {0: 0, 20: 5}.get(k, rng.randint(0, 3)))
        arrivals.setdefault(last, []).append(k)
    flown = []
    for tick in range(40):
        for k in arrivals.get(tick, []):
            assert proto.classify(k * P) == Verdict.ACCEPTED
            proto.accept(k * P, k)
        assert proto.tick(0) == Tick.STEP
        flown.append(proto.held)
        proto.stepped()
    # Nothing flies before the first command: it is held at once.
    assert flown[:4] == [0, 0, 0, 0]
    expected = [j - 3 for j in range(4, 40)]
    for j in range(23, 26):  # 20 is missing: 19 flies until 20 comes, then 22 is due
        expected[j - 4] = 19 if j < 25 else 22
    assert flown[4:] == expected
    ages = dict(proto.command_ages)
    assert ages == {0: 1, 1: 1, 2: 1, 3: 35, 4: 1, 5: 1}


def test_a_latency_is_refused_in_lockstep_and_below_zero():
    with pytest.raises(ValueError, match='command_latency_periods'):
        RunProtocol(True, P, 0, False, latency_periods=1)
    with pytest.raises(ValueError, match='command_latency_periods'):
        RunProtocol(False, P, 0, False, latency_periods=-1)


def test_free_running_holds_the_command_then_pauses_until_the_current_state_is_answered():
    proto = RunProtocol(False, P, 0, False)
    timeout = 3 * P

    def run_ticks(n):
        for _ in range(n):
            if proto.tick(timeout) == Tick.STEP:
                proto.stepped()

    assert proto.tick(timeout) == Tick.REPEAT  # no command yet: the state goes out again
    for k in range(3):  # every state answered
        assert proto.classify(k * P) == Verdict.ACCEPTED
        assert proto.accept(k * P, f'u{k}') == (RunState.RUNNING if k == 0 else None, False)
        run_ticks(1)
    assert proto.time_ns == 3 * P and proto.counts['late_command_steps'] == 0
    # The command of 2 s is held: ages 1, 2 and 3 s fly (late), age 4 s > 3 s pauses.
    run_ticks(3)
    assert proto.time_ns == 6 * P and proto.counts['late_command_steps'] == 3
    assert proto.held == 'u2'
    assert proto.tick(timeout) == Tick.PAUSE and proto.state == RunState.PAUSED
    run_ticks(5)
    assert proto.time_ns == 6 * P and proto.counts['command_timeouts'] == 1
    # Older than the latest command: stale; same stamp: duplicate; later: future.
    assert [proto.classify(t) for t in (1 * P, 2 * P, 7 * P)] == [
        Verdict.STALE, Verdict.DUPLICATE, Verdict.FUTURE]
    # A late answer to an older state is taken but does not resume the run.
    assert proto.classify(5 * P) == Verdict.ACCEPTED
    assert proto.accept(5 * P, 'u5') == (None, False)
    run_ticks(2)
    assert proto.state == RunState.PAUSED and proto.time_ns == 6 * P
    proto.accept(6 * P, 'u6')
    assert proto.state == RunState.RUNNING
    run_ticks(1)
    assert proto.time_ns == 7 * P and proto.held == 'u6'
    # Timeout 0: a command is held for ever.
    run_ticks(100)
    assert proto.state == RunState.PAUSED
    proto.accept(proto.time_ns, 'u')
    for _ in range(50):
        assert proto.tick(0) == Tick.STEP
        proto.stepped()


def test_resends_only_unanswered_states_and_counts_them_once_running():
    proto = _lockstep()
    # Not started: resent (so that a late controller sees it) but not counted.
    assert not proto.resend_due(1.0, 0.5, listeners_ready=False)
    assert not proto.resend_due(0.4, 0.5, listeners_ready=True)
    assert proto.resend_due(0.6, 0.5, listeners_ready=True)
    assert proto.counts['resends'] == 0
    proto.accept(0, None)
    assert not proto.resend_due(10.0, 0.5, True)  # answered, being integrated
    proto.stepped()
    assert proto.resend_due(0.6, 0.5, True) and proto.resend_due(0.6, 0.5, False)
    assert proto.counts['resends'] == 2
    proto.halt(EndReason.STATE_VIOLATION)
    assert not proto.resend_due(10.0, 0.5, True)
    free = RunProtocol(False, P, 0, False)
    free.accept(0, 'u0')
    assert not free.resend_due(10.0, 0.5, True)  # running free: the ticks publish
    free.stepped()
    free.tick(P // 2)
    assert free.state == RunState.PAUSED and free.resend_due(0.6, 0.5, True)
    assert free.counts['resends'] == 1


def test_run_status_carries_the_stamp_exactly():
    # 999999999.999999999 s: beyond what a double in seconds (or in ns) holds exactly.
    stamp_ns = 999_999_999_999_999_999
    assert int(round(stamp_ns * 1e-9 * 1e9)) != stamp_ns
    status = RunStatus(RunState.HALTED, EndReason.INTEGRATION_FAILED, stamp_ns, 12345)
    labels, values = status.labelled_values()
    assert labels == list(RUN_STATUS_LABELS)
    assert all(isinstance(v, float) for v in values)
    assert RunStatus.from_labelled_values(labels, values) == status
    # Any order of the labels.
    assert RunStatus.from_labelled_values(labels[::-1], values[::-1]) == status
    assert values[labels.index('time_s')] == pytest.approx(1e9)


@pytest.mark.parametrize('change, reason', [
    (lambda lab, val: (lab[1:], val[1:]), 'lacks'),
    (lambda lab, val: (lab, val[:-1]), 'labels for'),
    (lambda lab, val: (lab, [9.0] + val[1:]), 'run state code 9'),
    (lambda lab, val: (lab, [val[0], 7.0] + val[2:]), 'end reason code 7'),
    (lambda lab, val: (lab, [1.5] + val[1:]), 'whole number'),
    (lambda lab, val: (lab, val[:5] + [float('nan')]), 'whole number'),
    (lambda lab, val: (lab, val[:2] + [-1.0] + val[3:]), 'whole number'),
    (lambda lab, val: (lab, val[:3] + [1e9] + val[4:]), 'stamp_nanosec'),
])
def test_malformed_run_status_is_refused(change, reason):
    labels, values = RunStatus(RunState.FINISHED, EndReason.END_TIME, 5 * P, 5).labelled_values()
    with pytest.raises(ValueError, match=reason):
        RunStatus.from_labelled_values(*change(labels, values))


def test_replan_gate_holds_until_the_replan_and_its_plan_info_are_in_force():
    gate = ReplanGate()
    assert gate.offer(99.0, 100.0, 60.0, 'x99', now=0.0) == GateDecision.PASS
    assert gate.offer(100.0, None, 60.0, 'x', now=0.0) == GateDecision.PASS
    assert gate.offer(100.0, 100.0, 0.0, 'x', now=0.0) == GateDecision.PASS  # never wait
    assert gate.offer(100.0, 100.0, 60.0, 'x100', now=0.0) == GateDecision.HOLD_NEW
    assert gate.offer(100.0, 100.0, 60.0, 'x100 again', now=0.5) == GateDecision.HOLD
    assert gate.release(None, False) is None
    assert gate.release(1.0, True) is None  # the old plan
    assert gate.release(100.0, False) is None  # the replan, its plan_info not yet
    assert gate.release(100.0, True) == 'x100 again'
    assert gate.release(100.0, True) is None  # answered once
    assert gate.counts == {'replans_received': 1, 'replan_timeouts': 0}


def test_replan_gate_gives_up_after_the_wait_once_per_replan_time():
    gate = ReplanGate()
    assert gate.offer(100.0, 100.0, 1.0, 'a', now=10.0) == GateDecision.HOLD_NEW
    assert gate.offer(100.0, 100.0, 1.0, 'a', now=11.0) == GateDecision.HOLD  # not over 1 s
    assert gate.offer(100.0, 100.0, 1.0, 'a', now=11.01) == GateDecision.TIMED_OUT
    assert gate.offer(101.0, 100.0, 1.0, 'b', now=11.02) == GateDecision.PASS
    assert gate.release(100.0, True) is None  # the late replan answers nothing held
    assert gate.offer(200.0, 200.0, 1.0, 'c', now=20.0) == GateDecision.HOLD_NEW
    assert gate.counts == {'replans_received': 0, 'replan_timeouts': 1}


def _count(line: str) -> int:
    found = re.search(r'\[(\d+) errors of this kind since the last line', line)
    return int(found.group(1)) if found else 1


def test_log_throttle_bounds_lines_and_its_counts_add_up():
    throttle = LogThrottle(1.0)
    lines = []
    offered = {'bad names': 0, 'future': 0}
    # 10 s of a flood at 10 kHz of two kinds, with varying texts.
    for i in range(100_000):
        kind = 'future' if i % 3 == 0 else 'bad names'
        offered[kind] += 1
        line = throttle.offer(kind, f'{kind} #{i}', now=i * 1e-4)
        if line is not None:
            lines.append(line)
        if i % 2000 == 0:
            lines += throttle.flush(now=i * 1e-4)
    # At most one line a second per kind (the first at once).
    assert 2 * 10 <= len(lines) <= 2 * 11
    assert throttle.pending > 0
    lines += throttle.flush(now=10.0 + 1.0)
    assert throttle.pending == 0
    for kind, n in offered.items():
        assert sum(_count(line) for line in lines if line.startswith(kind)) == n
    assert lines[:2] == ['future #0', 'bad names #1']  # the first of a kind: no count
    assert lines[-1].startswith('bad names #99998 [') or lines[-1].startswith('future #99999 [')


def test_log_throttle_lets_a_new_kind_through_and_forgets_quiet_ones():
    throttle = LogThrottle(1.0)
    assert throttle.offer('a', 'a1', 0.0) == 'a1'
    assert throttle.offer('a', 'a2', 0.1) is None
    assert throttle.offer('b', 'b1', 0.2) == 'b1'
    assert throttle.flush(0.5) == []
    assert throttle.flush(1.0) == ['a2']  # one left: no count
    assert throttle.flush(5.0) == []
    assert throttle._kinds == {}
    with pytest.raises(ValueError):
        LogThrottle(0.0)
