"""The planner's worker pool: results in order, and a dead or stuck worker is an error.

A plain ``multiprocessing.Pool`` waits for ever for the task of a worker that died; the
pool here must report it within its bound, stop the workers it had, and start afresh on
the next run. The planner turns the error into a failed plan.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from tether_formation.planning.maneuvers import build_problem
import tether_formation.planning.planner as planner_module
from tether_formation.planning.planner import Planner
from tether_formation.planning.settings import SearchSettings
from tether_formation.planning.worker_pool import (
    interrupts_deferred, WorkerFailure, WorkerPool)


def _square(x: int) -> tuple[int, int]:
    return x * x, os.getpid()


def _die(x: int) -> int:
    if x == 2:
        os._exit(3)  # as a crash or a kill would: no exception, no result
    return x


def _stall(x: int) -> int:
    if x == 1:
        time.sleep(600.0)
    return x


def _raise(x: int) -> int:
    raise ValueError(f'bad job {x}')


@pytest.fixture
def pool():
    p = WorkerPool(2)
    yield p
    p.close()


def test_results_come_in_the_order_of_the_jobs_from_other_processes(pool):
    # A thread running in this process at the start, as a ROS context's would be.
    stop = threading.Event()
    busy = threading.Thread(target=stop.wait, daemon=True)
    busy.start()
    try:
        out = pool.run(_square, list(range(7)), timeout_s=120.0)
    finally:
        stop.set()
    assert [v for v, _ in out] == [x * x for x in range(7)]
    assert os.getpid() not in {pid for _, pid in out}


def test_a_worker_that_dies_is_an_error_and_the_next_run_works(pool):
    t0 = time.monotonic()
    with pytest.raises(WorkerFailure, match='died'):
        pool.run(_die, [0, 1, 2, 3], timeout_s=300.0)
    assert time.monotonic() - t0 < 120.0  # reported, not waited out to the bound
    assert [v for v, _ in pool.run(_square, [3, 4], timeout_s=120.0)] == [9, 16]


def test_a_stuck_worker_is_stopped_at_the_bound(pool):
    with pytest.raises(WorkerFailure, match='longer than'):
        pool.run(_stall, [0, 1, 2], timeout_s=5.0)
    assert pool.run(_stall, [0, 2], timeout_s=120.0) == [0, 2]


def test_an_exception_of_the_job_propagates(pool):
    with pytest.raises(ValueError, match='bad job'):
        pool.run(_raise, [0, 1], timeout_s=120.0)


def test_one_worker_runs_in_this_process():
    out = WorkerPool(1).run(_square, [2, 3], timeout_s=1.0)
    assert {pid for _, pid in out} == {os.getpid()}


def test_an_unknown_start_method_is_refused():
    with pytest.raises(ValueError, match='start_method'):
        WorkerPool(2, 'teleport')


def test_the_planner_reports_a_dead_search_worker_as_a_failed_plan(monkeypatch):
    planner = Planner(SearchSettings(starts=2, mirror=False, workers=2))
    monkeypatch.setattr(planner_module.Planner, '_map',
                        lambda self, fn, jobs: self._pool.run(_die, [0, 2], 60.0))
    try:
        result = planner.plan(build_problem({'maneuver': 'deploy', 'spin_rate': 5.0}))
    finally:
        planner.close()
    assert result.status == 'failed' and not result.ok
    assert 'search' in result.message and 'died' in result.message


@pytest.mark.integration  # a Python child that ends with os._exit, as the nodes do
def test_a_closed_pool_leaves_no_semaphores_to_an_executable_that_ends_with_os_exit(tmp_path):
    # The nodes end with os._exit (no interpreter teardown); the resource tracker, which
    # outlives the process and writes to its stderr, must find nothing left to clean up.
    script = tmp_path / 'pool_then_exit.py'
    script.write_text(textwrap.dedent("""
        import os
        import time

        from tether_formation.planning.worker_pool import WorkerPool


        def slow_square(x):
            time.sleep(0.2)
            return x * x


        if __name__ == '__main__':
            pool = WorkerPool(2, 'forkserver')
            assert pool.run(slow_square, [1, 2, 3, 4], 60.0) == [1, 4, 9, 16]
            pool.close()
            os._exit(0)
    """))
    for _ in range(2):
        run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                             timeout=120)
        assert run.returncode == 0, run.stderr
        assert 'leaked' not in run.stderr, run.stderr


def test_a_ctrl_c_while_workers_are_forked_comes_after_them_not_between():
    """The interrupt is held while the block runs and raised, once, when it ends."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        reached_the_end = False
        with pytest.raises(KeyboardInterrupt):
            with interrupts_deferred():
                os.kill(os.getpid(), signal.SIGINT)
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)  # the handler runs in this thread, between bytecodes
                reached_the_end = True
        assert reached_the_end
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


def test_an_ignored_ctrl_c_is_left_as_it_is():
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with interrupts_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
