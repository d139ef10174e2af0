"""``recorder``: listens to a run and writes its summary when it is stopped.

Subscribes to formation/state and formation/tension_cmd, matches each command with the
state it answers, and on shutdown (Ctrl-C, SIGTERM or end of the simulator's run) writes
``<output_dir>/summary.json``.
"""

from __future__ import annotations

import json
import os
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from .core import TETHER_NAMES
from .core.run_record import RunRecord
from .ros_common import (
    Diagnostics, DIAGNOSTICS_TOPIC, FORMATION_SPECS, measured_state, scaling_from, stamp_ns,
    STATE_TOPIC, StateMessageError, tension_names_order, TENSION_TOPIC,
)
from .ros_main import ManagedNode, run
from .ros_params import ParameterSet, ParamSpec

# Deep queue: the recorder must not drop states when it falls briefly behind.
RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                        reliability=ReliabilityPolicy.RELIABLE)
FINAL_STATE_WAIT_S = 3.0

RECORDER_SPECS = FORMATION_SPECS + (
    ParamSpec('output_dir', 'results/run', 'Directory of summary.json', read_only=True),
    ParamSpec('simulator_name', '/simulator',
              'Fully qualified name of the simulator whose /diagnostics end the record',
              read_only=True),
    ParamSpec('stop_with_simulator', True,
              'Exit once the simulator reports its run finished or halted'),
)


class RecorderNode(ManagedNode):
    """Collects a run into a :class:`RunRecord` and writes its summary."""

    def __init__(self, **kwargs) -> None:
        super().__init__('recorder', **kwargs)
        self.params = ParameterSet(self, RECORDER_SPECS)
        p = self.params.values()
        self.scaling = scaling_from(p)
        self.record = RunRecord()
        self.run_state = 'unknown'
        self.halt_reason = ''
        self.sim_values: dict[str, str] = {}
        self.final_stamp_ns: int | None = None
        self.stop_deadline: float | None = None
        self.written = False
        self.create_subscription(JointState, STATE_TOPIC, self._on_state, RECORD_QOS)
        self.create_subscription(JointState, TENSION_TOPIC, self._on_command, RECORD_QOS)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics, 50)
        self.diagnostics = Diagnostics(self)
        self.diagnostics.update_status('OK', 'recording')
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self.create_timer(0.05, self._check_stop, clock=steady)

    def _on_state(self, msg: JointState) -> None:
        try:
            x, position, velocity = measured_state(msg, self.scaling)
        except StateMessageError as exc:
            self.diagnostics.error(f'ignored state: {exc}')
            return
        tensions = np.zeros(3)
        if len(msg.effort) == len(msg.name):
            effort = dict(zip(msg.name, msg.effort))
            tensions = self.scaling.to_u(np.array([effort.get(n, 0.0) for n in TETHER_NAMES]))
        self.record.add_state(
            stamp_ns(msg.header.stamp), x, self.scaling.to_lambda(position[2:5]),
            self.scaling.to_lambda_rate(velocity[2:5]), tensions, time.monotonic())

    def _on_command(self, msg: JointState) -> None:
        try:
            order = tension_names_order(msg.name)
        except ValueError:
            return
        if len(msg.position) != 3:
            return
        lam_c = np.empty(3)
        lam_c[order] = self.scaling.to_lambda(np.asarray(msg.position, dtype=float))
        self.record.add_command(stamp_ns(msg.header.stamp), lam_c)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        name = self.params.value('simulator_name')
        for status in msg.status:
            if status.name != name:
                continue
            self.sim_values = {kv.key: kv.value for kv in status.values}
            self.run_state = self.sim_values.get('run_state', self.run_state)
            self.halt_reason = self.sim_values.get('halt_reason', self.halt_reason)
            if (self.run_state in ('finished', 'halted') and self.stop_deadline is None
                    and self.params.value('stop_with_simulator')):
                self.final_stamp_ns = int(round(float(self.sim_values['sim_time_s']) * 1e9))
                self.stop_deadline = time.monotonic() + FINAL_STATE_WAIT_S

    def _check_stop(self) -> None:
        # Stop once the simulator's final state is in, or after a bounded wait for it.
        if self.stop_deadline is None:
            return
        have_final = (self.record.last_stamp is not None
                      and self.record.last_stamp >= self.final_stamp_ns)
        if have_final or time.monotonic() > self.stop_deadline:
            if not have_final:
                self.diagnostics.error("the simulator's final state never arrived")
            self.request_exit(0)

    def _publish_diagnostics(self) -> None:
        self.diagnostics.values.update({'states': self.record.states,
                                        'commands': self.record.commands})
        self.diagnostics.publish()

    def write_summary(self) -> str:
        """Write summary.json now; returns its path."""
        out_dir = self.params.value('output_dir')
        os.makedirs(out_dir, exist_ok=True)
        summary = self.record.summary()
        summary['states_recorded'] = summary.pop('states')
        if 'steps' in self.sim_values:
            summary['steps'] = int(self.sim_values['steps'])
        summary['run_state'] = self.run_state
        summary['halt_reason'] = self.halt_reason
        summary['units'] = {
            'lengths': 'L', 'length_rates': 'w L', 'spin_rates': 'rev/orbit (w)',
            'tensions': 'm w^2 L', 'reference_length_m': self.scaling.reference_length_m,
            'orbit_rate_rad_s': self.scaling.rate, 'tension_unit_n': self.scaling.tension_unit_n,
            'tethers': list(TETHER_NAMES)}
        path = os.path.join(out_dir, 'summary.json')
        tmp = path + '.tmp'
        with open(tmp, 'w', encoding='utf-8') as f:
            json.dump(summary, f, indent=2)
            f.write('\n')
        os.replace(tmp, path)
        self.written = True
        return path

    def on_shutdown(self) -> None:
        """Write the summary whatever ended the run."""
        if not self.written:
            path = self.write_summary()
            print(f'[recorder] wrote {path} ({self.record.states} states)', flush=True)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run tether_formation recorder``."""
    raise SystemExit(run(RecorderNode, args))


if __name__ == '__main__':
    main()
