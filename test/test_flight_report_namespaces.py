"""The flight report of runs whose nodes ran in a namespace (synthetic bags)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from rosbags.typesys import get_typestore, Stores
from tether_formation.dynamics.model import FormationModel
from tether_formation.dynamics.scaling import Scaling
from tether_formation.dynamics.state import joint_arrays, JOINT_NAMES
from tether_formation.interface.topics import (
    in_namespace, normalised_namespace, REFERENCE_TOPIC, STATE_TOPIC, TRUE_STATE_TOPIC,
)
from tether_formation.records.bag_file import BagTopic, BagWriter
from tether_formation.report.flight_data import bag_namespace, load_flight
from tether_formation.tools.flight_report_cli import main as report_main

SCALING = Scaling.create([100.0, 100.0, 100.0], 500.0, 10000.0)
MODEL = FormationModel.from_masses(SCALING.masses_kg)
STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
PLAN_START = 3.0  # tau on the flown clock


def _states(t: np.ndarray) -> np.ndarray:
    """States linear in time (interpolating the plan is exact), a closed triangle."""
    one = np.ones_like(t)
    return np.vstack([0.1 * t, 0.1 * t + 2.0, one, 0.9 * one, 2.0 * one, 2.0 * one,
                      0.0 * t, 0.0 * t])


def _time(seconds_value: float, kind: str = 'builtin_interfaces/msg/Time'):
    ns = int(round(seconds_value * 1e9))
    return T[kind](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(seconds_value: float):
    return T['std_msgs/msg/Header'](stamp=_time(seconds_value), frame_id='')


def _write_runs(bag: str, offsets: dict[str, float], noise: float | None = None) -> None:
    """Write one run per namespace: a plan and a flight off it by ``offset`` in theta_2'.

    With ``noise``, the flight is the truth on formation/true_state, and formation/state
    is ``noise`` further off (a simulator with measurement noise).
    """
    topics = []
    for ns in offsets:
        if noise is not None:
            topics.append(BagTopic(in_namespace(TRUE_STATE_TOPIC, ns),
                                   'sensor_msgs/msg/JointState'))
        topics += [BagTopic(in_namespace(STATE_TOPIC, ns), 'sensor_msgs/msg/JointState'),
                   BagTopic(in_namespace(REFERENCE_TOPIC, ns),
                            'trajectory_msgs/msg/JointTrajectory', transient_local=True,
                            depth=1)]
    writer = BagWriter(bag, topics)
    effort = np.zeros(5)
    effort[2:5] = SCALING.to_newtons(0.5)
    t_plan = np.linspace(0.0, 6.0, 61)
    t_flown = np.linspace(0.0, 8.0, 401)
    for ns, offset in offsets.items():
        points = []
        for t, x in zip(t_plan, _states(t_plan).T):
            pos, vel = joint_arrays(x, MODEL, SCALING)
            points.append(T['trajectory_msgs/msg/JointTrajectoryPoint'](
                positions=pos, velocities=vel, accelerations=np.array([]), effort=effort,
                time_from_start=_time(SCALING.to_seconds(t), 'builtin_interfaces/msg/Duration')))
        plan = T['trajectory_msgs/msg/JointTrajectory'](
            header=_header(SCALING.to_seconds(PLAN_START)), joint_names=list(JOINT_NAMES),
            points=points)
        writer.write(in_namespace(REFERENCE_TOPIC, ns), 1,
                     STORE.serialize_cdr(plan, 'trajectory_msgs/msg/JointTrajectory'))
        flown = _states(t_flown)
        flown[5] += offset
        streams = [(STATE_TOPIC, flown)]
        if noise is not None:
            measured = flown.copy()
            measured[5] += noise
            streams = [(TRUE_STATE_TOPIC, flown), (STATE_TOPIC, measured)]
        for topic, states in streams:
            for k, (t, x) in enumerate(zip(t_flown, states.T)):
                pos, vel = joint_arrays(x, MODEL, SCALING)
                msg = T['sensor_msgs/msg/JointState'](
                    header=_header(SCALING.to_seconds(t + PLAN_START)),
                    name=list(JOINT_NAMES), position=pos, velocity=vel, effort=effort)
                writer.write(in_namespace(topic, ns), 2 + k,
                             STORE.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))
    writer.close()


def _run_dir(tmp_path, offsets: dict[str, float], noise: float | None = None) -> str:
    run_dir = str(tmp_path / 'run')
    _write_runs(os.path.join(run_dir, 'bag'), offsets, noise)
    plan = {
        'maneuver': 'reconfigure', 'cost_kind': 'acceleration', 'tau_f': 6.0,
        'orbits': 6.0 / (2 * np.pi), 'cost': 1.0, 'n_intervals': 60, 'total_time_s': 1.0,
        'starts': {'tried': 1, 'converged': 1},
        'lengths': {'min': [0.9] * 3, 'max': [1.0] * 3},
        'validation': {'max_state_error': 1e-4, 'tolerance': 0.02},
        'end_conditions': {'vector': [None, 2.0, 2.0, 1.0, 0.9, 0.0, 0.0]},
        'parameters': {'masses_kg': list(SCALING.masses_kg), 'altitude_km': 500.0,
                       'reference_length_m': SCALING.reference_length_m},
    }
    for name, content in (('plan.json', plan), ('summary.json', {'run_state': 'finished'})):
        with open(os.path.join(run_dir, name), 'w', encoding='utf-8') as f:
            json.dump(content, f)
    return run_dir


def test_a_namespaced_run_is_reported_from_the_namespace_its_bag_holds(tmp_path, capsys):
    run_dir = _run_dir(tmp_path, {'/sat_a': 1e-3})
    assert bag_namespace(os.path.join(run_dir, 'bag')) == '/sat_a'
    assert report_main([run_dir]) == 0
    with open(os.path.join(run_dir, 'summary.json'), encoding='utf-8') as f:
        summary = json.load(f)
    dev = summary['max_deviation_from_plan']
    assert dev['max'] == pytest.approx(1e-3, rel=1e-6) and dev['worst'] == "theta_2'"
    assert summary['boundary_error']['at_plan_end']['spin_rate_2'] == pytest.approx(
        1e-3, rel=1e-6)
    assert summary['plans_received'] == 1
    assert os.path.exists(os.path.join(run_dir, 'report.md'))
    # Named explicitly, the same; the root namespace has no run in this bag.
    assert report_main([run_dir, '--namespace', 'sat_a/']) == 0
    assert report_main([run_dir, '--namespace', '/']) == 1
    assert 'no /formation/state recorded (it has formation/state in /sat_a)' in \
        capsys.readouterr().err


def test_a_plan_whose_eq22_validation_halted_is_reported(tmp_path):
    run_dir = _run_dir(tmp_path, {'/sat_a': 1e-3})
    path = os.path.join(run_dir, 'plan.json')
    with open(path, encoding='utf-8') as f:
        plan = json.load(f)
    plan['validation_eq22'] = {'passed': False, 'breakdown': 'the triangle folds'}
    with open(path, 'w', encoding='utf-8') as f:
        json.dump(plan, f)
    assert report_main([run_dir]) == 0
    with open(os.path.join(run_dir, 'report.md'), encoding='utf-8') as f:
        assert 'halted with Eq. 22 alone (the triangle folds).' in f.read()


def test_with_the_truth_recorded_the_errors_are_the_truths(tmp_path):
    # The truth is 1e-3 off the plan in theta_2', the measured state 5e-3 more.
    run_dir = _run_dir(tmp_path, {'/sat_a': 1e-3}, noise=5e-3)
    assert report_main([run_dir]) == 0
    with open(os.path.join(run_dir, 'summary.json'), encoding='utf-8') as f:
        summary = json.load(f)
    assert summary['errors_from'] == 'formation/true_state'
    assert summary['max_deviation_from_plan']['max'] == pytest.approx(1e-3, rel=1e-6)
    assert summary['boundary_error']['at_run_end']['spin_rate_2'] == pytest.approx(
        1e-3, rel=1e-6)
    with open(os.path.join(run_dir, 'report.md'), encoding='utf-8') as f:
        assert 'Errors from `formation/true_state`' in f.read()
    flight = load_flight(os.path.join(run_dir, 'bag'), SCALING)
    np.testing.assert_allclose(flight.measured.states[5] - flight.flown.states[5], 5e-3,
                               rtol=1e-6)
    # Without the truth in the bag: formation/state, and said so.
    plain = _run_dir(tmp_path / 'plain', {'': 2e-3})
    assert report_main([plain]) == 0
    with open(os.path.join(plain, 'summary.json'), encoding='utf-8') as f:
        summary = json.load(f)
    assert summary['errors_from'] == 'formation/state'
    assert summary['max_deviation_from_plan']['max'] == pytest.approx(2e-3, rel=1e-6)


def test_a_bag_of_two_runs_needs_the_namespace_and_reads_the_one_named(tmp_path):
    bag = str(tmp_path / 'bag')
    _write_runs(bag, {'': 2e-3, '/sat_b': 1e-3})
    with pytest.raises(ValueError, match=r'several namespaces \(/, /sat_b\)'):
        load_flight(bag, SCALING)
    for namespace, offset in (('', 2e-3), ('/', 2e-3), ('/sat_b', 1e-3)):
        flight = load_flight(bag, SCALING, namespace)
        np.testing.assert_allclose(flight.flown.states[5] - flight.plan.states[5, 0], offset,
                                   rtol=1e-6)
        assert flight.plan_start == pytest.approx(PLAN_START, rel=1e-9)


@pytest.mark.parametrize('namespace, expected', [
    ('', ''), ('/', ''), ('sat_a', '/sat_a'), ('/sat_a/', '/sat_a'), ('/a/b_2', '/a/b_2')])
def test_namespaces_are_normalised_as_ros_writes_them(namespace, expected):
    assert normalised_namespace(namespace) == expected
    assert in_namespace(STATE_TOPIC, namespace) == f'{expected}/formation/state'
    assert in_namespace('/clock', namespace) == '/clock'


@pytest.mark.parametrize('namespace', ['//', '/2sat', 'sat a', '/a//b', 'a-b'])
def test_a_malformed_namespace_is_refused(namespace):
    with pytest.raises(ValueError, match='is not a ROS namespace'):
        normalised_namespace(namespace)
