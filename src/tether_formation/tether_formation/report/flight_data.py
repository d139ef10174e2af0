"""A flown run and its plan, read back from the run's rosbag2 bag (nondimensional)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics.scaling import Scaling
from ..dynamics.state import JOINT_NAMES, joint_order, state_from_joint_arrays
from ..interface.stamps import seconds
from ..interface.topics import (
    in_namespace, namespaces_of, REFERENCE_TOPIC, STATE_TOPIC, TRUE_STATE_TOPIC,
)
from ..records.bag_file import bag_counts, read_bag


@dataclass(frozen=True)
class Trajectory:
    """States and tensions against nondimensional time.

    Attributes
    ----------
    times : numpy.ndarray
        tau (K,); for a plan, from its start.
    states : numpy.ndarray
        Model states (8, K), angles unwrapped.
    tensions : numpy.ndarray
        Tensions (3, K), m w^2 L (for a flown run: the tension applied over the step that
        ended at each state; zero at the first).
    lengths, length_rates : numpy.ndarray
        The three lengths (L) and rates (w L), (3, K).
    """

    times: np.ndarray
    states: np.ndarray
    tensions: np.ndarray
    lengths: np.ndarray
    length_rates: np.ndarray


@dataclass(frozen=True)
class Flight:
    """What a run's bag holds: the flown trajectory and the plans published.

    ``plan`` and ``plan_start`` (tau of its first point on the flown clock) are the last
    plan; ``plans`` holds every plan with its start, in the order received (a replanned
    flight has one per replan). ``flown`` is the true state: formation/true_state when
    the bag holds it (a simulator with its truth model on), formation/state otherwise;
    ``errors_from`` names which, and ``measured`` holds formation/state in the first case.
    """

    flown: Trajectory
    plan: Trajectory | None
    plan_start: float | None
    plans_received: int
    plans: tuple[tuple[float, Trajectory], ...] = ()
    errors_from: str = STATE_TOPIC
    measured: Trajectory | None = None


def _trajectory(times, positions, velocities, efforts, scaling: Scaling) -> Trajectory:
    pos, vel = np.asarray(positions), np.asarray(velocities)
    states = np.array([state_from_joint_arrays(p, v, scaling) for p, v in zip(pos, vel)]).T
    return Trajectory(
        times=np.asarray(times, dtype=float), states=states,
        tensions=np.asarray(scaling.to_u(np.asarray(efforts)[:, 2:5])).T,
        lengths=np.asarray(scaling.to_lambda(pos[:, 2:5])).T,
        length_rates=np.asarray(scaling.to_lambda_rate(vel[:, 2:5])).T)


def bag_namespace(bag_path: str) -> str:
    """Return the namespace of the run a bag recorded: that of its one formation/state.

    Raises
    ------
    ValueError
        When the bag holds no formation/state, or holds it in several namespaces (then
        the namespace must be given).
    """
    found = namespaces_of(tuple(bag_counts(bag_path)), STATE_TOPIC)
    if not found:
        raise ValueError(f'{bag_path}: no {STATE_TOPIC} recorded')
    if len(found) > 1:
        raise ValueError(f'{bag_path}: {STATE_TOPIC} recorded in several namespaces '
                         f'({", ".join(ns or "/" for ns in found)}); say which (--namespace)')
    return found[0]


def load_flight(bag_path: str, scaling: Scaling, namespace: str | None = None) -> Flight:
    """Read the flown states and the last formation/reference plan of a run's bag.

    Parameters
    ----------
    bag_path : str
        The bag directory.
    scaling : Scaling
        SI to nondimensional units.
    namespace : str or None
        Namespace of the run's nodes ('' or '/': the root); None: the bag's own
        (:func:`bag_namespace`).

    Raises
    ------
    ValueError
        When the bag holds no formation/state in that namespace.
    """
    if namespace is None:
        namespace = bag_namespace(bag_path)
    state_topic = in_namespace(STATE_TOPIC, namespace)
    true_topic = in_namespace(TRUE_STATE_TOPIC, namespace)
    reference_topic = in_namespace(REFERENCE_TOPIC, namespace)
    series: dict[str, tuple[list, list, list, list]] = {
        state_topic: ([], [], [], []), true_topic: ([], [], [], [])}
    plans = []
    for topic, _, msg in read_bag(bag_path, [state_topic, true_topic, reference_topic]):
        if topic == reference_topic:
            plans.append(msg)
            continue
        t, pos, vel, eff = series[topic]
        stamp = seconds(msg.header.stamp)
        if t and stamp <= t[-1]:
            continue  # a resent state
        order = joint_order(msg.name, JOINT_NAMES, others=True, what='state')
        t.append(stamp)
        pos.append(np.asarray(msg.position)[order])
        vel.append(np.asarray(msg.velocity)[order])
        effort = np.asarray(msg.effort)
        eff.append(effort[order] if effort.size == len(msg.name) else np.zeros(5))
    if not series[state_topic][0]:
        found = namespaces_of(tuple(bag_counts(bag_path)), STATE_TOPIC)
        raise ValueError(f'{bag_path}: no {state_topic} recorded' + (
            f' (it has {STATE_TOPIC} in {", ".join(ns or "/" for ns in found)})'
            if found else ''))
    read_series = {
        topic: _trajectory(scaling.to_tau(np.asarray(t)), pos, vel, eff, scaling)
        for topic, (t, pos, vel, eff) in series.items() if t}
    # With the simulator's truth model on, the errors are the truth's.
    truth = true_topic in read_series
    flown = read_series[true_topic if truth else state_topic]
    errors_from = TRUE_STATE_TOPIC if truth else STATE_TOPIC
    measured = read_series[state_topic] if truth else None
    if not plans:
        return Flight(flown, None, None, 0, errors_from=errors_from, measured=measured)
    read = []
    for ref in plans:
        order = joint_order(ref.joint_names, JOINT_NAMES, others=True, what='reference')
        plan = _trajectory(
            scaling.to_tau(np.array([seconds(p.time_from_start) for p in ref.points])),
            [np.asarray(p.positions)[order] for p in ref.points],
            [np.asarray(p.velocities)[order] for p in ref.points],
            [np.asarray(p.effort)[order] for p in ref.points], scaling)
        # A plan stamped zero starts at the first state its controller answered: the first.
        start = seconds(ref.header.stamp)
        read.append((scaling.to_tau(start) if start > 0.0 else float(flown.times[0]), plan))
    return Flight(flown, read[-1][1], read[-1][0], len(plans), tuple(read), errors_from,
                  measured)
