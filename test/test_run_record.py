"""The recorder's run record: states, commands and the states left without one."""

from __future__ import annotations

import numpy as np
from tether_formation.records.run_record import RunRecord


def test_run_record_counts_states_left_without_a_command():
    record = RunRecord()
    x = np.zeros(8)
    x[2:4] = 1.0
    lam = np.ones(3)
    for k in range(6):
        record.add_state(k, x, lam, np.zeros(3), np.zeros(3), float(k))
        record.add_state(k, x, lam, np.zeros(3), np.zeros(3), float(k))  # a resend
        if k not in (2, 5):  # the command of state 2 is lost; state 5 is the last
            record.add_command(k, lam + 0.01 * k)
    record.add_command(1, lam)  # a duplicate answer
    summary = record.summary()
    assert summary['states'] == 6 and summary['commands'] == 5
    assert summary['states_without_command'] == 1
    np.testing.assert_allclose(summary['max_length_error'], 0.04)
