"""Helpers of the integration tests: node processes and an rclpy probe, bounded waits.

Each test gets its own ROS domain and localhost discovery, so tests neither see each other
nor anything else on the machine: each test process (one per pytest-xdist worker) has ten
domain ids of its own from ``TF_TEST_DOMAIN_BASE`` on, and its tests take them in turn.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import subprocess
import time
from typing import Any, Callable, Iterable, Iterator

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from tether_formation.interface.param_files import parameter_files
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXE_DIR = os.path.join(ROOT, 'install', 'tether_formation', 'lib', 'tether_formation')
CONFIG_DIR = os.path.join(ROOT, 'config')
_domains = itertools.count()


def domain_base() -> int:
    """Return the first of this test process's ten ROS domain ids."""
    worker = os.environ.get('PYTEST_XDIST_WORKER', 'gw0')  # gw0, gw1, ... under xdist
    return int(os.environ.get('TF_TEST_DOMAIN_BASE', '20')) + 10 * int(worker[2:])


def next_domain() -> int:
    """Return a fresh ROS domain id for one test."""
    return domain_base() + next(_domains) % 10


def isolated_env() -> dict[str, str]:
    """Return this process's environment with a fresh domain and localhost discovery."""
    return dict(os.environ, ROS_DOMAIN_ID=str(next_domain()),
                ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')


UDP_ONLY_PROFILE = os.path.join(CONFIG_DIR, 'dds', 'fastdds_udp_only.xml')


def udp_only(env: dict[str, str]) -> dict[str, str]:
    """Return ``env`` with Fast DDS on UDP alone, without its shared-memory transport.

    For runs that freeze a node with SIGSTOP: a shared-memory port whose process does not
    answer Fast DDS's health check in time is destroyed and made anew, and a frozen writer
    can come back to a port no reader listens on any more. Over UDP a freeze delays
    messages and loses none.
    """
    return dict(env, FASTRTPS_DEFAULT_PROFILES_FILE=UDP_ONLY_PROFILE,
                FASTDDS_DEFAULT_PROFILES_FILE=UDP_ONLY_PROFILE)


@contextlib.contextmanager
def stopped(pid: int) -> Iterator[None]:
    """Freeze process ``pid`` (SIGSTOP) for the block; it goes on (SIGCONT) however it ends."""
    os.kill(pid, signal.SIGSTOP)
    try:
        yield
    finally:
        os.kill(pid, signal.SIGCONT)


def run_node_pid(node: str, out: str) -> int:
    """Pid of ``node`` in the run_maneuver.sh run writing to ``out``.

    Each node of a run is started with that run's overrides file, which tells runs apart.
    """
    found = subprocess.run(['pgrep', '-f', f'{node} --ros-args .*{out}/overrides.yaml'],
                           capture_output=True, text=True).stdout.split()
    assert len(found) == 1, (node, found)
    return int(found[0])


@contextlib.contextmanager
def in_process_ros(offset: int) -> Iterator[None]:
    """Initialise rclpy for in-process node tests, in a domain of their own."""
    rclpy.init(domain_id=domain_base() + offset)
    try:
        yield
    finally:
        rclpy.try_shutdown()


def params_files(files: Iterable[str]) -> list[str]:
    """Return the parameter files a run with ``files`` gives its nodes, in order.

    Each file comes after the shared formation.yaml beside it, as the scripts give them
    (a file named twice is given once, where it first comes).
    """
    out: list[str] = []
    for f in files:
        out += [p for p in parameter_files(f) if p not in out]
    return out


def params_args(*files: str) -> list[str]:
    """Return the ROS command line that loads these parameter files (see params_files)."""
    args = ['--ros-args']
    for f in params_files(files):
        args += ['--params-file', f]
    return args


# The controller as the model's law flies: without the configuration's estimator and guard.
MODEL_LAW = {'tension_controller': {'estimator.enabled': False, 'guard.enabled': False}}


def write_params(path: str, sections: dict[str, dict[str, Any]]) -> str:
    """Write a ROS parameter file with one section per node name."""
    with open(path, 'w', encoding='utf-8') as f:
        yaml.safe_dump({node: {'ros__parameters': values} for node, values in sections.items()},
                       f, default_flow_style=None)
    return path


class NodeProcess:
    """One installed executable started as ``ros2 run tether_formation <name>`` would."""

    def __init__(self, name: str, domain: int, log_dir: str, params: list[str]) -> None:
        self.name = name
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
        args = [os.path.join(EXE_DIR, name), *params_args(*params)]
        self.log_path = os.path.join(log_dir, f'{name}.log')
        self._log = open(self.log_path, 'w', encoding='utf-8')
        self.proc = subprocess.Popen(args, stdout=self._log, stderr=subprocess.STDOUT, env=env)

    def alive(self) -> bool:
        """Whether the process is still running."""
        return self.proc.poll() is None

    def wait(self, timeout: float) -> int:
        """Wait for the process to exit by itself; its status."""
        try:
            return self.proc.wait(timeout)
        finally:
            self._log.flush()

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Send ``sig`` and wait (bounded); kill if it does not exit. Returns the status."""
        if self.alive():
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
                self._log.close()
                raise AssertionError(f'{self.name} ignored signal {sig} for {timeout} s')
        self._log.close()
        return self.proc.returncode

    def log(self) -> str:
        """Everything the process printed so far."""
        if not self._log.closed:
            self._log.flush()
        with open(self.log_path, encoding='utf-8') as f:
            return f.read()


class Probe:
    """An rclpy node of the test in its own context and domain."""

    def __init__(self, domain: int, name: str = 'test_probe') -> None:
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float) -> None:
        """Process callbacks for a while."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def wait_for(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        """Spin until ``predicate()`` holds; fail with ``what`` after ``timeout`` s."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return
            self.executor.spin_once(timeout_sec=0.02)
        if not predicate():
            raise AssertionError(f'timed out after {timeout} s waiting for {what}')

    def close(self) -> None:
        """Destroy the node and shut the context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


class ClockWatch:
    """The furthest simulated time on /clock, s (0 before any): a run's progress."""

    def __init__(self, probe: Probe) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        self.seconds = 0.0
        # Best effort: a reader that can never hold the simulator's reliable writer back.
        probe.node.create_subscription(
            Clock, '/clock', self._on,
            QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))

    def _on(self, msg) -> None:
        # The furthest time seen: a run's time only grows, and a late /clock of another
        # publisher in the domain must not hide how far the run has come.
        self.seconds = max(self.seconds, msg.clock.sec + 1e-9 * msg.clock.nanosec)


class SimTimeWatch:
    """Follows the /clock of the run in ``domain``; a context manager.

    Create it before the run starts: a run of a few seconds can be over before a listener
    that starts with it is matched (and /clock keeps no history). It also subscribes to
    formation/run_status, so a run can be told to wait for it: one more than the
    supervisor's count of status subscribers (its watch and the recorder), with
    ``simulator:start_after_status_subscribers:=3``.
    """

    def __init__(self, domain: int) -> None:
        from std_msgs.msg import Float64MultiArray
        from tether_formation.ros.common import PLAN_QOS, RUN_STATUS_TOPIC
        self.probe = Probe(domain, 'test_clock_probe')
        self.clock = ClockWatch(self.probe)
        self.probe.node.create_subscription(Float64MultiArray, RUN_STATUS_TOPIC,
                                            lambda msg: None, PLAN_QOS)

    def wait(self, seconds: float, timeout: float) -> None:
        """Wait until the run has simulated ``seconds``."""
        self.probe.wait_for(lambda: self.clock.seconds >= seconds, timeout,
                            f'the run to simulate {seconds} s')

    def close(self) -> None:
        """Leave the domain."""
        self.probe.close()

    def __enter__(self) -> 'SimTimeWatch':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def wait_for_sim_time(domain: int, seconds: float, timeout: float) -> None:
    """Wait until the run in ``domain`` has simulated ``seconds`` (a run still planning)."""
    with SimTimeWatch(domain) as watch:
        watch.wait(seconds, timeout)


def last_reports(bag: str) -> dict[str, dict[str, str]]:
    """Key/values of the last /diagnostics status of each node recorded in a run's bag."""
    from tether_formation.records.bag_file import read_bag
    reports: dict[str, dict[str, str]] = {}
    for _, _, msg in read_bag(bag, ['/diagnostics']):
        for status in msg.status:
            reports[status.name] = {kv.key: kv.value for kv in status.values}
    return reports


class DiagnosticsWatch:
    """Latest /diagnostics status of each node, by fully qualified name."""

    def __init__(self, probe: Probe) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        self.latest: dict[str, Any] = {}
        probe.node.create_subscription(DiagnosticArray, '/diagnostics', self._on, 100)

    def _on(self, msg) -> None:
        for status in msg.status:
            self.latest[status.name] = status

    def values(self, name: str) -> dict[str, str]:
        """Key/values of the latest status of ``name`` (empty before any)."""
        status = self.latest.get(name)
        return {kv.key: kv.value for kv in status.values} if status else {}

    def level(self, name: str) -> int | None:
        """Level of the latest status of ``name``."""
        status = self.latest.get(name)
        return status.level[0] if status and isinstance(status.level, bytes) else (
            status.level if status else None)
