"""The node processes of a flight: started as ``ros2 run`` would, stopped in order."""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from typing import Callable, IO, Sequence

from .run_files import NodeLaunch

# How long a node has to flush its records after SIGINT before it is killed.
STOP_GRACE_S = 10.0


_PR_SET_PDEATHSIG = 1


def _prctl():
    try:
        return ctypes.CDLL(None).prctl
    except (OSError, AttributeError):
        return None


# Resolved here, in the supervisor: between fork and exec the child may only call it (a
# library lookup there could wait on a lock another thread of the supervisor held).
_PRCTL = _prctl() if sys.platform.startswith('linux') else None


def _stop_with_the_supervisor() -> None:
    """In the child before exec: SIGINT when the supervisor dies.

    A supervisor killed outright (SIGKILL, a test's timeout) cannot stop its nodes; this
    way they still stop, flushing their records as on Ctrl-C, instead of flying on and
    crowding the ROS domain.
    """
    _PRCTL(_PR_SET_PDEATHSIG, int(signal.SIGINT))


_PREEXEC = _stop_with_the_supervisor if _PRCTL is not None else None


def installed_executable(prefix: str, executable: str) -> str:
    """Return ``<prefix>/lib/tether_formation/<executable>``, which ``ros2 run`` starts."""
    return os.path.join(prefix, 'lib', 'tether_formation', executable)


class NodeProcess:
    """One running node, its output appended to its log (and, if asked, the terminal).

    Parameters
    ----------
    launch : NodeLaunch
        What to start.
    command : sequence of str
        The full command line.
    log_path : str
        Its log; a restarted node appends to it.
    echo : IO or None
        Where its output is copied line by line as well (progress on the terminal).
    env : dict, optional
        The environment (this process's by default).
    """

    def __init__(self, launch: NodeLaunch, command: Sequence[str], log_path: str,
                 echo: IO[str] | None = None, env: dict[str, str] | None = None) -> None:
        self.launch = launch
        self.command = list(command)
        self.log_path = log_path
        self._echo = echo
        self._env = env
        self._copier: threading.Thread | None = None
        # Exit statuses of its runs so far (a respawned node has more than one).
        self.statuses: list[int] = []
        self._runs = 0
        self.popen = self._start()

    @property
    def name(self) -> str:
        """The node's name."""
        return self.launch.name

    def _start(self) -> subprocess.Popen:
        self._runs += 1
        log = open(self.log_path, 'ab')
        try:
            if self._echo is None:
                return subprocess.Popen(self.command, stdout=log, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL, env=self._env,
                                        preexec_fn=_PREEXEC)
            popen = subprocess.Popen(self.command, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=self._env, preexec_fn=_PREEXEC)
        except BaseException:
            log.close()
            raise
        self._copier = threading.Thread(target=self._copy, args=(popen.stdout, log),
                                        daemon=True)
        self._copier.start()
        return popen

    def _copy(self, source: IO[bytes], log: IO[bytes]) -> None:
        with log:
            for line in iter(source.readline, b''):
                log.write(line)
                log.flush()
                self._echo.write(line.decode('utf-8', 'replace'))
                self._echo.flush()

    def restart(self) -> None:
        """Start the node again (it appends to its log)."""
        self.popen = self._start()

    def poll(self) -> int | None:
        """Return its exit status, or None while it runs."""
        return self._noted(self.popen.poll())

    def _noted(self, status: int | None) -> int | None:
        # Each run's status once, however often it is asked for.
        if status is not None and len(self.statuses) < self._runs:
            self.statuses.append(status)
        return status

    def interrupt(self) -> None:
        """Send SIGINT (what Ctrl-C sends): the node flushes its records and exits."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)

    def wait(self, timeout_s: float) -> int | None:
        """Wait up to ``timeout_s`` for it to exit; return its status or None."""
        try:
            status = self.popen.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None
        if self._copier is not None:
            self._copier.join(1.0)
        return self._noted(status)

    def kill(self) -> int:
        """Kill it and return its status."""
        self.popen.kill()
        return self.wait(STOP_GRACE_S) or -signal.SIGKILL

    def tail(self, lines: int = 5) -> str:
        """Return the last lines of its log."""
        try:
            with open(self.log_path, encoding='utf-8', errors='replace') as f:
                return ''.join(f.readlines()[-lines:])
        except OSError:
            return ''


def stop_in_order(processes: Sequence[NodeProcess], grace_s: float = STOP_GRACE_S,
                  warn: Callable[[str], None] = lambda m: print(m, file=sys.stderr)
                  ) -> dict[str, int]:
    """Interrupt every process at once, then wait for each in turn, killing stragglers.

    The order is the order of ``processes``: each one's wait starts only after the one
    before it has exited, so the first (the simulator) stops stepping before the
    others are waited for. Returns their exit statuses by name.
    """
    for process in processes:
        process.interrupt()
    statuses = {}
    for process in processes:
        deadline = time.monotonic() + grace_s
        status = process.wait(max(0.0, deadline - time.monotonic()))
        if status is None:
            warn(f'{process.name} did not stop within {grace_s:g} s; killing it')
            status = process.kill()
        statuses[process.name] = status
    return statuses
