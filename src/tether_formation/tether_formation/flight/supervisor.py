"""The flight supervisor: start a run's nodes, watch them, stop them, report.

Exit statuses: the simulator's (0 when the run ended as planned, 1 after a physical
violation); 1 when a node exited early, no plan was published or no summary written; 2
for a command line or parameter the run cannot start with; 124 when ``--timeout`` ran
out; 130 when interrupted (Ctrl-C, SIGTERM). Every node is stopped on every path.
"""

from __future__ import annotations

import importlib
import json
import os
import random
import shutil
import signal
import sys
import threading
import time
from typing import IO, Sequence

from .options import FlightOptions, UsageError
from .processes import installed_executable, NodeProcess, stop_in_order
from .run_files import (
    check_config, check_netns, flight_nodes, maneuver_of, NodeLaunch, run_parameters, STOP_ORDER,
    watch_sees_simulator, write_config_in_namespace, write_overrides,
)
from .run_watch import RunWatch
from ..interface.param_files import parameter_files
from ..records.json_file import write_json

# Nodes whose output is copied to the terminal: their progress lines are what a user
# watches.
_ECHOED = ('planner', 'simulator')
_POLL_S = 0.2
_REPORT_MODULE = 'tether_formation.tools.flight_report_cli'
# How long the recorder may take to record the final state after the simulator exits.
RECORDER_END_WAIT_S = 10.0
EXIT_FAILED, EXIT_USAGE, EXIT_TIMEOUT, EXIT_INTERRUPTED = 1, 2, 124, 130


class FlightFailed(RuntimeError):
    """The run stopped before its end; ``status`` is the exit status to give."""

    def __init__(self, message: str, status: int = EXIT_FAILED) -> None:
        super().__init__(message)
        self.status = status


def find_prefix(environ: dict[str, str] | None = None) -> str:
    """Return the install prefix holding ``lib/tether_formation``, as ``ros2 run`` finds it.

    Raises
    ------
    UsageError
        If no prefix on AMENT_PREFIX_PATH has the executables (the workspace is not built
        or not sourced).
    """
    environ = os.environ if environ is None else environ
    for prefix in environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix and os.path.isfile(installed_executable(prefix, 'simulator')):
            return prefix
    raise UsageError('no tether_formation executables on AMENT_PREFIX_PATH: build the '
                     'workspace (scripts/setup.sh) and source install/setup.bash')


def summary_lines(summary: dict) -> list[str]:
    """Return the lines that sum a run's summary.json up on the terminal."""
    lines = [f"[run] {summary.get('run_state')}: {summary.get('steps')} steps, "
             f"{summary.get('sim_time_s', 0.0):.1f} s simulated in "
             f"{summary.get('wall_time_s', 0.0):.1f} s wall"]
    final = summary.get('final_state') or {}
    if final:
        # Not the gap between measured and commanded lengths (summary.json's
        # max_length_error): Eq. 22's commanded lengths encode the tensions, so that gap is
        # large by design. A maneuver's deviation from its plan follows in the report line.
        lines.append(
            f"[run] final lengths {[round(v, 6) for v in final['lengths']]} L, spin rates "
            f"{[round(v, 6) for v in final['spin_rates']]} rev/orbit, relative angle "
            f"{final['theta_rel_deg']:.4f} deg")
    if summary.get('halt_reason'):
        lines.append(f"[run] halted: {summary['halt_reason']}")
    return lines


class Flight:
    """One run of the suite's nodes with a parameter file.

    Parameters
    ----------
    options : FlightOptions
        The command line.
    prefix : str
        Install prefix of the executables (see :func:`find_prefix`).
    stdout, stderr : file, optional
        Where the run's own lines (and the echoed node output) go.
    """

    def __init__(self, options: FlightOptions, prefix: str, stdout: IO[str] | None = None,
                 stderr: IO[str] | None = None) -> None:
        self.options = options
        self.prefix = prefix
        self.stdout = stdout or sys.stdout
        self.stderr = stderr or sys.stderr
        self.maneuver = maneuver_of(options.config)
        self.nodes = flight_nodes(self.maneuver, options.relay, options.record)
        self.overrides_path = os.path.join(options.out, 'overrides.yaml')
        # The parameter files the nodes get, before the overrides: the shared formation.yaml
        # beside CONFIG, then CONFIG; in a namespace their copies with the node sections
        # keyed for it (formation.yaml and parameters.yaml in the output directory).
        self.config_files = parameter_files(options.config)
        self.parameters_paths = [
            os.path.join(options.out, 'parameters.yaml' if path == options.config
                         else os.path.basename(path)) if options.namespace else path
            for path in self.config_files]
        self.processes: dict[str, NodeProcess] = {}
        self.watch: RunWatch | None = None
        self._preload: threading.Thread | None = None
        self._t0 = time.monotonic()
        self._times: dict[str, float] = {}

    # ---------------------------------------------------------------- preparation
    def prepare(self) -> None:
        """Check every name and write the overrides file; nothing is started.

        Raises
        ------
        UsageError
            For anything the run cannot start with.
        """
        options = self.options
        for path in self.config_files:
            for warning in check_config(path, self.nodes):
                self._say(f'run_maneuver.sh: {warning}', self.stderr)
        values = run_parameters(options, self.maneuver, self.nodes)
        check_netns(options.netns, self.nodes)
        if not watch_sees_simulator(options.netns):
            self._say('run_maneuver.sh: the simulator runs in network namespace '
                      f"'{options.netns['simulator']}', which this supervisor is not in: "
                      'run.json will have no run record (start the supervisor in that '
                      'namespace, as scripts/two_hosts.sh does)', self.stderr)
        os.makedirs(os.path.join(options.out, 'logs'), exist_ok=True)
        # The directory belongs to the flight: a bag of an earlier run into it is replaced,
        # and so are its plan records.
        shutil.rmtree(self._path('bag'), ignore_errors=True)
        if os.path.exists(self._path('plan_failure.json')):
            os.remove(self._path('plan_failure.json'))
        write_overrides(self.overrides_path, options.config, values, options.namespace)
        if options.namespace:
            for copy, path in zip(self.parameters_paths, self.config_files):
                write_config_in_namespace(copy, path, options.namespace)

    def command(self, node: NodeLaunch) -> list[str]:
        """Return the command line of a node: what ``ros2 run`` would execute."""
        netns = self.options.netns.get(node.name)
        prefix = ['ip', 'netns', 'exec', netns] if netns else []
        args = ['--ros-args']
        for path in [*self.parameters_paths, self.overrides_path]:
            args += ['--params-file', path]
        args += node.ros_arguments()
        if self.options.namespace:
            args += ['-r', f'__ns:={self.options.namespace}']
        return [*prefix, installed_executable(self.prefix, node.executable), *args]

    # ---------------------------------------------------------------- the run
    def run(self) -> int:
        """Fly: start the nodes, watch them until the run ends, stop them, report.

        Returns the exit status (see the module docstring). ``run.json`` in the output
        directory records it with the run's timeline, whatever the outcome.
        """
        self._t0 = time.monotonic()
        status = self._run()
        self._mark('done')
        if os.path.isdir(self.options.out):
            self._write_record(status)
        return status

    def _run(self) -> int:
        try:
            self.prepare()
        except UsageError as exc:
            self._say(f'run_maneuver.sh: {exc}', self.stderr)
            return EXIT_USAGE
        # The nodes inherit these; the supervisor's own listener needs them too.
        os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(10, 99)))
        os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        os.environ.setdefault('PYTHONUNBUFFERED', '1')
        self._say(f'[run] {os.path.basename(self.options.config)} -> {self.options.out} '
                  f'(ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]})')
        previous = signal.signal(signal.SIGTERM, _interrupt)
        self.watch = RunWatch(self.options.namespace, int(os.environ['ROS_DOMAIN_ID']))
        try:
            for node in self.nodes:
                log = os.path.join(self.options.out, 'logs', f'{node.name}.log')
                open(log, 'w').close()
                self.processes[node.name] = NodeProcess(
                    node, self.command(node), log,
                    self.stdout if node.name in _ECHOED else None)
            self._mark('nodes_started')
            sim_status = self._wait_for_simulator()
            self._mark('simulator_exited')
        except FlightFailed as exc:
            self._say(f'run_maneuver.sh: {exc}', self.stderr)
            self._stop(STOP_ORDER)
            return exc.status
        except KeyboardInterrupt:
            self._say('run_maneuver.sh: interrupted; stopping the nodes', self.stderr)
            self._stop(STOP_ORDER)
            return EXIT_INTERRUPTED
        finally:
            signal.signal(signal.SIGTERM, previous)
        return self._finish(sim_status)

    def _mark(self, milestone: str) -> None:
        self._times.setdefault(milestone, time.monotonic())

    def _write_record(self, status: int) -> None:
        """Write run.json: the exit status, each node's exit statuses and the timeline."""
        times = dict(self._times)
        final = None
        if self.watch is not None:
            self.watch.close()
            times.update(self.watch.milestones)
            final = self.watch.last_status
        timeline = {k: round(v - self._t0, 4) for k, v in sorted(times.items(),
                                                                 key=lambda kv: kv[1])}
        record = {'exit_status': status, 'config': self.options.config,
                  'nodes': {n: p.statuses for n, p in self.processes.items()},
                  'timeline_s': timeline}
        if final is not None:
            record['run'] = {'state': str(final.state), 'end_reason': str(final.end_reason),
                             'sim_time_s': final.stamp_ns / 1e9, 'steps': final.steps}
            if 'run_started' in times and 'run_ended' in times:
                flying = times['run_ended'] - times['run_started']
                record['run']['flying_wall_s'] = flying
                record['run']['step_rate_hz'] = final.steps / flying if flying > 0 else None
        try:
            write_json(self._path('run.json'), record)
        except OSError as exc:
            self._say(f'run_maneuver.sh: cannot write run.json: {exc}', self.stderr)

    def _wait_for_simulator(self) -> int:
        """Return the simulator's exit status once it has exited."""
        simulator = self.processes['simulator']
        deadline = time.monotonic() + self.options.timeout_s
        stopped: set[str] = set()
        while True:
            status = simulator.poll()
            if status is not None:
                return status
            for name, process in self.processes.items():
                if name == 'simulator' or name in stopped:
                    continue
                code = process.poll()
                if code is None:
                    continue
                if self.options.respawn and name == 'tension_controller':
                    self._say(f'run_maneuver.sh: {name} exited (status {code}); restarting '
                              'it (--respawn)', self.stderr)
                    process.restart()
                elif name == 'recorder' and code == 0:
                    stopped.add(name)  # it ends by itself once it has the final state
                else:
                    raise FlightFailed(
                        f'{name} exited early (status {code}); see {process.log_path}\n'
                        f'{process.tail()}'.rstrip())
            self._check_plan_failure()
            self._preload_report()
            if time.monotonic() >= deadline:
                raise FlightFailed(f'run exceeded --timeout {self.options.timeout_s} s; '
                                   'stopping', EXIT_TIMEOUT)
            simulator.wait(_POLL_S)  # returns as soon as it exits

    def _check_plan_failure(self) -> None:
        # Without a validated plan the flight never starts: stop at once.
        if not self.maneuver or os.path.exists(self._path('plan.json')):
            return
        try:
            with open(self._path('plan_failure.json'), encoding='utf-8') as f:
                failures = json.load(f)['failures']
        except (OSError, ValueError, KeyError):
            return  # not written (yet), or being written: look again next time
        last = failures[-1]
        raise FlightFailed(f"no validated plan, nothing to fly: plan {last['problem']} not "
                           f"published: {last['status']}: {last['message']}")

    def _finish(self, sim_status: int) -> int:
        if sim_status != EXIT_USAGE and 'recorder' in self.processes:
            # The recorder stops by itself once it has the simulator's final state.
            self.processes['recorder'].wait(RECORDER_END_WAIT_S)
        self._stop([n for n in STOP_ORDER if n != 'simulator'])
        self._mark('nodes_stopped')
        if sim_status == EXIT_USAGE:
            self._say('run_maneuver.sh: the simulator rejected its parameters:', self.stderr)
            for process in self.processes.values():
                for line in process.tail(50).splitlines():
                    if 'FATAL' in line:
                        self._say(line, self.stderr)
            return EXIT_USAGE
        if not self.options.record:
            return sim_status  # no bag and no summary: run.json holds what is known
        try:
            with open(self._path('summary.json'), encoding='utf-8') as f:
                summary = json.load(f)
        except (OSError, ValueError):
            self._say(f'run_maneuver.sh: no summary was written; see {self._path("logs")}',
                      self.stderr)
            return EXIT_FAILED
        for line in summary_lines(summary):
            self._say(line)
        self._say(f'[run] summary: {self._path("summary.json")}')
        if self.maneuver:
            if not os.path.exists(self._path('plan.json')):
                self._say('run_maneuver.sh: the planner published no plan; see '
                          f'{self._path("logs", "planner.log")}', self.stderr)
                return EXIT_FAILED
            if self._report() != 0:
                return EXIT_FAILED
            self._mark('report_written')
        return sim_status

    def _preload_report(self) -> None:
        """Import the report's modules while the nodes fly, once (see _report)."""
        # matplotlib and the report take about a second to import. A flight is bound by
        # message latency, not by the two cores, so the import costs it little; after the
        # run it would be a second of waiting.
        if self._preload is not None or not (self.maneuver and self.options.record) or \
                self.watch is None or 'run_started' not in self.watch.milestones:
            return
        self._preload = threading.Thread(
            target=importlib.import_module, args=(_REPORT_MODULE,), daemon=True)
        self._preload.start()

    def _report(self) -> int:
        if self._preload is not None:
            self._preload.join()
        flight_report = importlib.import_module(_REPORT_MODULE).main
        args = [self.options.out, '--start', self.options.start]
        if self.options.namespace:
            args += ['--namespace', self.options.namespace]
        return flight_report(args)

    def _stop(self, order: Sequence[str]) -> None:
        running = [self.processes[n] for n in order if n in self.processes]
        stop_in_order(running, warn=lambda m: self._say(f'run_maneuver.sh: {m}', self.stderr))
        self._recover_bag()

    def _recover_bag(self) -> None:
        # A recorder killed before it closed the bag leaves no metadata.yaml: rebuild it.
        bag = self._path('bag')
        if os.path.isdir(bag) and not os.path.exists(os.path.join(bag, 'metadata.yaml')):
            from ..tools.bag_reindex import main as bag_reindex
            try:
                bag_reindex([bag])
            except Exception as exc:  # a broken bag must not hide the run's own status
                self._say(f'run_maneuver.sh: cannot reindex {bag}: {exc}', self.stderr)

    def _path(self, *parts: str) -> str:
        return os.path.join(self.options.out, *parts)

    def _say(self, line: str, stream: IO[str] | None = None) -> None:
        print(line, file=stream or self.stdout, flush=True)


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt
