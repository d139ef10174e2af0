"""Where a lockstep step's time goes: the simulator and the controller stepped in-process.

``python -m bench.step_profile CONFIG [--steps N]`` builds the simulator
and the tension controller with the parameter file ``CONFIG`` in this process and flies
the lockstep loop between them without DDS: each publish hands its message to the other
node's subscription callback, in the form the executor would (the CDR bytes for a raw
subscription, else the deserialised message). It times, per step, the integrator, the
law (the tracker or Eq. 22), everything else the two callbacks do (parsing, checks, the
run protocol, packing: Python around them), and rclpy's conversions between messages and
CDR bytes that the executor and the publishers would do. It prints them as JSON, in
microseconds per step; what the closed loop spends beyond their sum is DDS and the
executors (scripts/bench.sh derives it against the measured step rate).
"""

from __future__ import annotations

import argparse
from collections import defaultdict
import json
import sys
import time
from typing import Any, Callable

import rclpy
from rclpy.serialization import deserialize_message, serialize_message

from tether_formation.interface.param_files import params_file_args
from tether_formation.interface.topics import STATE_TOPIC, TENSION_TOPIC
from tether_formation.ros.simulator_node import SimulatorNode
from tether_formation.ros.tension_controller_node import TensionControllerNode

# Names of the stages in the output, in table order.
STAGES = {
    'integrator': 'simulator: integrator (compiled Dormand-Prince)',
    'simulator_python': 'simulator: Python around it (command, protocol, checks, packing)',
    'law': 'controller: law (tracker / Eq. 22, compiled)',
    'controller_python': 'controller: Python around it (state parsing, checks, packing)',
    'conversion': 'rclpy message <-> CDR conversions (publish, take)',
}


class _Clock:
    """Accumulates inclusive wall time per stage."""

    def __init__(self) -> None:
        self.ns: dict[str, int] = defaultdict(int)

    def wrap(self, stage: str, fn: Callable) -> Callable:
        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.perf_counter_ns()
            try:
                return fn(*args, **kwargs)
            finally:
                self.ns[stage] += time.perf_counter_ns() - t0
        return timed


class _Handover:
    """Stands in for a publisher: keeps the last message as the executor would deliver it."""

    def __init__(self, clock: _Clock, stage: str, raw: bool, msg_type: type | None) -> None:
        self._clock, self._stage, self._raw, self._type = clock, stage, raw, msg_type
        self.last: Any = None

    def publish(self, msg: Any) -> None:
        t0 = time.perf_counter_ns()
        data = msg if isinstance(msg, bytes) else serialize_message(msg)
        if self._type is not None:  # a subscriber in the loop takes it
            self.last = data if self._raw else deserialize_message(data, self._type)
        self._clock.ns[self._stage] += time.perf_counter_ns() - t0

    def get_subscription_count(self) -> int:
        return 1


def _subscription(node, topic: str):
    name = node.resolve_topic_name(topic)
    for sub in node.subscriptions:
        if sub.topic_name == name:
            return sub
    raise LookupError(f'{node.get_name()} has no subscription to {name}')


def profile(config: str, steps: int, warmup: int = 300) -> dict[str, Any]:
    """Fly ``warmup + steps`` lockstep steps in-process; return the stage times per step."""
    args = ['--ros-args', *params_file_args(config)]
    sim = SimulatorNode(cli_args=args + ['-p', 'start_after_subscribers:=0',
                                         '-p', 'shutdown_at_end:=false'])
    ctl = TensionControllerNode(cli_args=args)
    clock = _Clock()
    try:
        state_sub, cmd_sub = _subscription(ctl, STATE_TOPIC), _subscription(sim, TENSION_TOPIC)
        # Each publish runs inside a callback: its conversions are kept apart per node.
        states = _Handover(clock, 'conversion_sim', state_sub.raw, state_sub.msg_type)
        commands = _Handover(clock, 'conversion_ctl', cmd_sub.raw, cmd_sub.msg_type)
        sim.state_pub, ctl.cmd_pub = states, commands
        sim.clock_pub = _Handover(clock, 'conversion_sim', True, None)
        sim.marker_pub = _Handover(clock, 'conversion_sim', True, None)
        integrator = sim.run.integrator
        integrator.step_observed = clock.wrap('integrator', integrator.step_observed)
        ctl.law.evaluate = clock.wrap('law', ctl.law.evaluate)
        ctl.tracker.command = clock.wrap('law', ctl.tracker.command)
        on_state = clock.wrap('controller', state_sub.callback)
        on_command = clock.wrap('simulator', cmd_sub.callback)
        sim.run.listener.publish()  # the first state, to the handover
        t_start = 0
        for k in range(warmup + steps):
            if k == warmup:
                clock.ns.clear()
                t_start = time.perf_counter_ns()
            if states.last is None:
                raise RuntimeError('the simulator published no state')
            on_state(states.last)
            if commands.last is None:
                raise RuntimeError('the controller answered no state')
            on_command(commands.last)
            commands.last = None
        wall_ns = time.perf_counter_ns() - t_start
        if sim.run.step_index < warmup + steps:
            raise RuntimeError(f'only {sim.run.step_index} steps taken: {sim.run.halt_reason}')
    finally:
        ctl.destroy_node()
        sim.destroy_node()
    ns = clock.ns
    per_step = {
        'integrator': ns['integrator'],
        'simulator_python': ns['simulator'] - ns['integrator'] - ns['conversion_sim'],
        'law': ns['law'],
        'controller_python': ns['controller'] - ns['law'] - ns['conversion_ctl'],
        'conversion': ns['conversion_sim'] + ns['conversion_ctl'],
    }
    result = {k: v / steps / 1e3 for k, v in per_step.items()}
    result['in_process_total'] = wall_ns / steps / 1e3
    return {'steps': steps, 'per_step_us': result, 'stages': STAGES,
            'state_subscription_raw': state_sub.raw, 'command_subscription_raw': cmd_sub.raw}


def main(argv: list[str] | None = None) -> int:
    """Profile the lockstep step and print the stage times as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('config', help='parameter file (a lockstep maneuver file)')
    parser.add_argument('--steps', type=int, default=3000)
    args, ros_args = parser.parse_known_args(argv)
    rclpy.init(args=ros_args)
    try:
        print(json.dumps(profile(args.config, args.steps)), flush=True)
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
