"""Flight records and their analysis: bag round trip, boundary errors, plan deviation."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores
from tether_formation.bag_file import bag_counts, BagTopic, BagWriter, read_bag
from tether_formation.core import FormationModel, Scaling, state_from_boundary
from tether_formation.core.problem import Boundary
from tether_formation.core.run_record import RunRecord
from tether_formation.report.flight_data import Flight, Trajectory
from tether_formation.report.flight_report import analyse
from tether_formation.tools.bag_reindex import main as reindex_main
from tether_formation.tools.sweep import case_row, markdown

SCALING = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)


def test_bag_round_trip_keeps_messages_and_counts(tmp_path):
    path = str(tmp_path / 'bag')
    writer = BagWriter(path, [BagTopic('/formation/state', 'sensor_msgs/msg/JointState')])
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    sent = []
    for k in range(5):
        header = types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=k, nanosec=0), frame_id='')
        msg = types['sensor_msgs/msg/JointState'](
            header=header, name=['theta_1', 'tether_1'],
            position=np.array([0.1 * k, 100.0 + k]), velocity=np.array([]),
            effort=np.array([]))
        sent.append(msg)
        writer.write('/formation/state', 1_000 + k,
                     store.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))
    writer.close()
    got = list(read_bag(path))
    assert [t for t, _, _ in got] == ['/formation/state'] * 5
    assert [s for _, s, _ in got] == [1_000 + k for k in range(5)]
    for (_, _, msg), ref in zip(got, sent):
        assert list(msg.name) == list(ref.name)
        assert np.allclose(msg.position, ref.position)
        assert msg.header.stamp.sec == ref.header.stamp.sec
    assert bag_counts(path) == {'/formation/state': 5}
    with pytest.raises(FileExistsError):
        BagWriter(path, [])


def test_boundary_errors_against_the_model_geometry():
    model = FormationModel.from_masses((100.0, 120.0, 80.0))
    x = state_from_boundary([-100.0, 2.0, 2.1, 0.8, 1.1, 0.01, -0.02], theta_1=0.4)
    # Tether 3 measured on the model's own positions of the satellites.
    lam3 = float(np.asarray(model.lengths(x)[0]).ravel()[2])
    exact = Boundary.from_vector([-100.0, 2.0, 2.1, 0.8, 1.1, 0.01, -0.02])
    assert max(exact.errors(x).values()) < 1e-12
    shape = Boundary.from_vector([None, 2.0, None, 0.8, 1.1, None, None], lambda_3=lam3)
    assert set(shape.errors(x)) == {'spin_rate_1', 'length_1', 'length_2', 'lambda_3'}
    assert shape.errors(x)['lambda_3'] < 1e-12
    off = Boundary.from_vector([-99.0, 1.9, 2.1, 0.8, 1.0, 0.01, -0.02], lambda_3=None)
    errors = off.errors(x)
    assert errors['theta_rel_deg'] == pytest.approx(1.0, abs=1e-9)
    assert errors['spin_rate_1'] == pytest.approx(0.1, abs=1e-12)
    assert errors['length_2'] == pytest.approx(0.1, abs=1e-12)
    assert Boundary.from_dict(off.as_dict()) == off


def _trajectory(times, states):
    k = len(times)
    return Trajectory(np.asarray(times), states, np.ones((3, k)), np.ones((3, k)),
                      np.zeros((3, k)))


def test_deviation_and_boundary_error_of_a_synthetic_flight():
    # States linear in time, so that interpolating the plan is exact; the flight carries
    # a known offset in theta_2' and starts 3.0 tau late on its own clock.
    def states(t):
        t = np.asarray(t)
        return np.vstack([0.1 * t, 0.1 * t - 2.0, 1.0 + 0 * t, 1.0 + 0 * t, 2.0 + 0 * t,
                          2.0 + 0 * t, 0 * t, 0 * t])
    t_plan = np.linspace(0.0, 6.0, 61)
    t_flown = np.linspace(0.0, 8.0, 801)
    flown_states = states(t_flown)
    flown_states[5] += 1e-3
    flight = Flight(_trajectory(t_flown + 3.0, flown_states), _trajectory(t_plan, states(t_plan)),
                    3.0, 1)
    end = Boundary.from_vector([None, 2.0, 2.0, 1.0, 1.0, 0.0, 0.0])
    result = analyse(flight, end, SCALING)
    dev = result['max_deviation_from_plan']
    assert dev['max'] == pytest.approx(1e-3, rel=1e-9)
    assert dev['worst'] == "theta_2'"
    assert max(dev['components'][:5]) < 1e-12
    be = result['boundary_error']
    assert be['at_plan_end']['spin_rate_2'] == pytest.approx(1e-3, rel=1e-9)
    assert be['plan_end_time_s'] == pytest.approx(SCALING.to_seconds(9.0))
    assert be['run_end_time_s'] == pytest.approx(SCALING.to_seconds(11.0))


def test_sweep_row_units_peaks_and_target_errors():
    plan = {
        'status': 'converged', 'cost': 8.6, 'orbits': 1.0,
        'parameters': {'masses_kg': [100.0] * 3, 'altitude_km': 500.0,
                       'reference_length_m': 10000.0, 'maneuver': 'deploy',
                       'spin_rate': 2.0},
        'end_conditions': {'vector': [-120.0, 2.0, 2.0, 1.0, 0.5, 0.0, 0.0]},
        'end_state': {'boundary': [-120.0, 2.0, 2.0, 1.0, 0.5, 0.0, 0.0]},
        'lengths': {'min': [0.1] * 3, 'max': [1.1, 0.6, 1.5]},
        'length_rates': {'min': [-0.2, -0.5, -0.1], 'max': [0.4, 0.3, 0.2]},
        'validation': {'max_state_error': 1e-3},
        'validation_eq22': {'max_state_error': 2e-3},
    }
    errors = {'theta_rel_deg': 0.3, 'spin_rate_1': 0.02, 'spin_rate_2': 0.01,
              'length_1': 4e-3, 'length_2': 1e-3}
    flight = {'run_state': 'finished', 'max_deviation_from_plan': {'max': 0.05},
              'boundary_error': {'max_at_plan_end': 0.02, 'max_at_run_end': 0.01,
                                 'at_plan_end': errors, 'at_run_end': errors}}
    row = case_row('deploy_s2_o1', plan, {'flight_lqr_mismatch': flight})
    # Peak lengths in L, the deployed length, for both directions.
    assert row['peak_length_3'] == pytest.approx(1.5)
    assert row['peak_length_2'] == pytest.approx(0.6)
    # SPEC.md: one unit of length rate is 1.107 m/s per km of L at 500 km.
    assert row['peak_reel_rate_m_s'] == pytest.approx(0.5 * 10.0 * 1.107, rel=1e-3)
    assert row['flight_lqr_mismatch_spin_run_end'] == pytest.approx(0.02 / 2.0)
    assert row['flight_lqr_mismatch_length_run_end'] == pytest.approx(4e-3)
    assert row['flight_lqr_mismatch_angle_deg_plan_end'] == pytest.approx(0.3)
    assert '1.00 %, 4.0e-03, 0.30' in markdown([row])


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


_KILLED_WRITER = """
import os, signal, sys
from tether_formation.bag_file import BagTopic, BagWriter
writer = BagWriter(sys.argv[1], [BagTopic('/a', 'std_msgs/msg/String', depth=7),
                                 BagTopic('/b', 'std_msgs/msg/String',
                                          transient_local=True)])
for k in range(6000):
    text = f'message {k:05d} '.ljust(600, 'x').encode()
    # CDR of std_msgs/String: encapsulation header, length with the NUL, text, NUL.
    writer.write('/a' if k % 3 else '/b', 1000 + k,
                 b'\\x00\\x01\\x00\\x00' + (len(text) + 1).to_bytes(4, 'little') + text + b'\\x00')
sys.stdout.flush()
os.kill(os.getpid(), signal.SIGKILL)  # as the OOM killer would: no close, no summary
"""


def test_a_bag_whose_writer_was_killed_is_recovered(tmp_path):
    bag = str(tmp_path / 'bag')
    run = subprocess.run([sys.executable, '-c', _KILLED_WRITER, bag], capture_output=True)
    assert run.returncode == -9
    assert not os.path.exists(os.path.join(bag, 'metadata.yaml'))
    assert reindex_main([bag]) == 0
    counts = bag_counts(bag)
    recovered = list(read_bag(bag))
    # Whole chunks survive (1 MiB each, about 1600 of these messages); the open one is lost.
    assert 1600 <= len(recovered) < 6000
    assert sum(counts.values()) == len(recovered)
    stamps = [s for _, s, _ in recovered]
    assert stamps == list(range(1000, 1000 + len(recovered)))  # a prefix, in order
    for topic, stamp, msg in recovered[::97]:
        k = stamp - 1000
        assert topic == ('/a' if k % 3 else '/b')
        assert msg.data.startswith(f'message {k:05d} ')
    assert os.path.exists(os.path.join(bag, 'bag.mcap.broken'))
