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
from sensor_msgs.msg import JointState

from .core import state_from_joint_arrays, TETHER_NAMES
from .core.run_record import RunRecord
from .ros_common import (
    Diagnostics, DIAGNOSTICS_TOPIC, formation_from, FORMATION_SPECS, parse_state_message,
    stamp_ns, STATE_TOPIC, StateMessageError, STREAM_QOS, TENSION_TOPIC, tension_names_order,
)
from .ros_main import ManagedNode, run
from .ros_params import ParameterSet, ParamSpec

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
        self.model, self.scaling = formation_from(p)
        self.record = RunRecord(self.model)
        self.run_state = 'unknown'
        self.halt_reason = ''
        self.written = False
        self.create_subscription(JointState, STATE_TOPIC, self._on_state, STREAM_QOS)
        self.create_subscription(JointState, TENSION_TOPIC, self._on_command, STREAM_QOS)
        self.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics, 50)
        self.diagnostics = Diagnostics(self)
        self.diagnostics.set('OK', 'recording')
        self.create_timer(1.0, self._publish_diagnostics)

    def _on_state(self, msg: JointState) -> None:
        try:
            position, velocity = parse_state_message(msg)
        except StateMessageError as exc:
            self.diagnostics.error(f'ignored state: {exc}')
            return
        x = state_from_joint_arrays(position, velocity, self.scaling)
        tensions = self.scaling.to_u(np.asarray(msg.effort[2:5], dtype=float)) \
            if len(msg.effort) == 5 else np.zeros(3)
        self.record.add_state(stamp_ns(msg.header.stamp), x, tensions, time.monotonic())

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
            values = {kv.key: kv.value for kv in status.values}
            self.run_state = values.get('run_state', self.run_state)
            self.halt_reason = values.get('halt_reason', self.halt_reason)
            if (self.run_state in ('finished', 'halted')
                    and self.params.value('stop_with_simulator')):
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
