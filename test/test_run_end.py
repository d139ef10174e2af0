"""The end of a recorded run: the last reports awaited and when the recorder may stop."""

from __future__ import annotations

import numpy as np
import pytest
from tether_formation.dynamics.state import state_from_boundary
from tether_formation.records.run_end import FINAL_STATE_WAIT_S, REPORTING_NODE_S, RunEnd, Stop
from tether_formation.records.run_record import RunRecord
from tether_formation.world.run_protocol import EndReason, RunState, RunStatus

FINAL_NS = 11_354_000_000_001


def _add_state(record: RunRecord, stamp_ns: int) -> None:
    x = state_from_boundary([-120.0, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0], 0.0)
    record.add_state(stamp_ns, x, np.ones(3), np.zeros(3), np.zeros(3), 0.0)


def _finished(end: RunEnd, now_s: float) -> None:
    end.on_run_status(*RunStatus(RunState.FINISHED, EndReason.END_TIME, FINAL_NS,
                                 11354).labelled_values(), now_s)


@pytest.fixture
def end() -> RunEnd:
    end = RunEnd('/simulator', '/recorder')
    end.on_report('/tension_controller', 'OK', 'ok', {'replan_timeouts': '0'}, 10.0)
    end.on_report('/simulator', 'OK', 'ok', {'run_state': 'running', 'steps': '2'}, 10.0)
    end.on_report('/recorder', 'OK', 'recording', {'states': '3'}, 10.0)
    return end


def test_a_malformed_run_status_is_refused_with_its_reason_and_changes_nothing(end):
    labels, values = RunStatus(RunState.FINISHED, EndReason.END_TIME, 0, 0).labelled_values()
    values[0] = 17.0
    with pytest.raises(ValueError, match='run state code 17'):
        end.on_run_status(labels, values, 11.0)
    assert end.run_state == 'unknown' and end.end_reason == EndReason.NONE
    assert end.deadline_s is None and end.final_stamp_ns is None and not end.awaited
    assert end.stop(RunRecord(), RunRecord(), 100.0) is None


def test_the_end_awaits_the_last_report_of_each_node_that_reported_lately(end):
    end.on_report('/planner', 'OK', 'ok', {}, 10.0 - REPORTING_NODE_S)  # gone quiet
    _finished(end, 11.0)
    assert end.final_stamp_ns == FINAL_NS and end.deadline_s == 11.0 + FINAL_STATE_WAIT_S
    assert end.awaited == {'/tension_controller', '/simulator'}
    assert (end.run_state, end.end_reason, end.steps) == ('finished', EndReason.END_TIME,
                                                          11354)


def test_a_simulator_whose_report_says_it_ended_is_not_awaited():
    end = RunEnd('/simulator', '/recorder')
    end.on_report('/simulator', 'ERROR', 'halted',
                  {'run_state': 'halted', 'halt_reason': 'tension 3 below 0'}, 10.0)
    end.on_run_status(*RunStatus(RunState.HALTED, EndReason.TENSION_VIOLATION, 5,
                                 3).labelled_values(), 11.0)
    assert not end.awaited and end.halt_reason == 'tension 3 below 0'


def test_the_recording_stops_once_the_final_state_and_every_awaited_report_are_in(end):
    record, truth = RunRecord(), RunRecord()
    _add_state(record, FINAL_NS - 1)
    _finished(end, 11.0)
    assert end.stop(record, truth, 11.1) is None  # not the final state yet
    _add_state(record, FINAL_NS)
    assert end.stop(record, truth, 11.2) is None  # the last reports are not in yet
    end.on_report('/tension_controller', 'OK', 'ok', {'replan_timeouts': '1'}, 11.3)
    assert end.stop(record, truth, 11.3) is None
    end.on_report('/simulator', 'OK', 'ok', {'run_state': 'finished', 'steps': '11354'}, 11.4)
    assert end.stop(record, truth, 11.4) == Stop()
    assert end.summary() == {'steps': 11354, 'run_state': 'finished',
                             'end_reason': 'end_time', 'halt_reason': ''}
    assert end.reports['/tension_controller'] == {'level': 'OK', 'message': 'ok',
                                                  'replan_timeouts': '1'}


def test_a_recorded_true_state_must_reach_the_final_stamp_too(end):
    record, truth = RunRecord(), RunRecord()
    _add_state(record, FINAL_NS)
    _add_state(truth, FINAL_NS - 1)
    _finished(end, 11.0)
    end.on_report('/tension_controller', 'OK', 'ok', {}, 11.0)
    end.on_report('/simulator', 'OK', 'ok', {'run_state': 'finished'}, 11.0)
    assert end.stop(record, truth, 11.1) is None
    _add_state(truth, FINAL_NS)
    assert end.stop(record, truth, 11.1) == Stop()


def test_the_wait_runs_out_and_says_what_never_came(end):
    record = RunRecord()
    _finished(end, 11.0)
    end.on_report('/simulator', 'OK', 'ok', {'run_state': 'finished'}, 11.5)
    assert end.stop(record, RunRecord(), 11.0 + FINAL_STATE_WAIT_S) is None
    assert end.stop(record, RunRecord(), 11.1 + FINAL_STATE_WAIT_S) == Stop(
        final_state_missing=True, unreported=('/tension_controller',))
    _add_state(record, FINAL_NS)
    assert end.stop(record, RunRecord(), 11.1 + FINAL_STATE_WAIT_S) == Stop(
        unreported=('/tension_controller',))


def test_a_run_status_without_stop_with_simulator_waits_for_nothing(end):
    end.on_run_status(*RunStatus(RunState.FINISHED, EndReason.END_TIME, FINAL_NS,
                                 11354).labelled_values(), 11.0, stop_with_simulator=False)
    assert end.run_state == 'finished' and end.deadline_s is None and not end.awaited
    assert end.stop(RunRecord(), RunRecord(), 100.0) is None


def test_an_interrupted_run_takes_its_steps_from_the_latest_report(end):
    assert end.summary() == {'steps': 2, 'run_state': 'unknown', 'end_reason': 'none',
                             'halt_reason': ''}
    assert RunEnd('/simulator', '/recorder').summary() == {
        'run_state': 'unknown', 'end_reason': 'none', 'halt_reason': ''}
