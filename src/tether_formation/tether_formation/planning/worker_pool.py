"""Worker processes for the planner's parallel solves, kept between plans.

Two failure modes of a plain ``multiprocessing.Pool`` are closed here:

- A child forked from a process that runs other threads (a ROS context, Fast DDS, a Dask
  client: even after ``rclpy.shutdown`` some stay) can deadlock on a lock one of them
  held at the fork. The default start method is therefore 'forkserver': workers fork
  from a clean server process that has imported the solver once.
- A worker that dies (signal, crash) leaves a ``Pool.map`` waiting for ever. The
  executor used here reports it, and every wait is bounded; either way the workers are
  stopped and the caller gets :class:`WorkerFailure`.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, TimeoutError as FuturesTimeout
from concurrent.futures.process import BrokenProcessPool
import contextlib
import gc
import multiprocessing
import os
import signal
import threading
import time
from typing import Any, Callable, Iterator, Sequence

# Imported by the fork server once, so that each worker starts with the solver loaded.
PRELOAD = ['tether_formation.planning.planner']


class WorkerFailure(RuntimeError):
    """A worker process died, or a run did not finish within its bound."""


@contextlib.contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Hold back a Ctrl-C that comes inside the block and deliver it at the block's end.

    The executor forks its workers while jobs are submitted. A KeyboardInterrupt between a
    worker's fork and the executor's record of it leaves that worker out of
    :meth:`WorkerPool.close`: an orphan that waits for work for ever. Deferred only in the
    main thread and under a Python-level handler. Python cannot see a handler set in C,
    as rclpy's: a ROS node plans off the main thread (the planner node does), where
    nothing is deferred.
    """
    previous = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or not callable(previous):
        yield
        return
    held: list[tuple[int, Any]] = []
    signal.signal(signal.SIGINT, lambda signum, frame: held.append((signum, frame)))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if held:
            previous(*held[0])


class WorkerPool:
    """A bounded-wait process pool.

    Parameters
    ----------
    workers : int
        Most worker processes (0: one per core).
    start_method : str
        multiprocessing start method: 'forkserver' (default, safe in a process that
        runs threads), 'fork' (faster to start; only from a single-threaded process) or
        'spawn'.
    """

    def __init__(self, workers: int = 0, start_method: str = 'forkserver') -> None:
        if start_method not in multiprocessing.get_all_start_methods():
            raise ValueError(f'start_method {start_method!r} is not available here '
                             f'({", ".join(multiprocessing.get_all_start_methods())})')
        self.workers = workers or os.cpu_count() or 1
        self.start_method = start_method
        self._executor: ProcessPoolExecutor | None = None

    def _start(self) -> ProcessPoolExecutor:
        if self._executor is None:
            ctx = multiprocessing.get_context(self.start_method)
            if self.start_method == 'forkserver':
                # Takes effect when this process's fork server starts (once).
                ctx.set_forkserver_preload(PRELOAD)
            self._executor = ProcessPoolExecutor(self.workers, mp_context=ctx)
        return self._executor

    def run(self, fn: Callable[[Any], Any], jobs: Sequence[Any],
            timeout_s: float) -> list[Any]:
        """Return ``[fn(j) for j in jobs]`` computed in the workers, in order.

        One job, or one worker, runs in this process. Raises :class:`WorkerFailure` when
        a worker dies or the results take longer than ``timeout_s`` in all; the pool is
        then stopped (the next run starts a new one). An exception raised by ``fn``
        propagates unchanged.
        """
        if self.workers <= 1 or len(jobs) <= 1:
            return [fn(j) for j in jobs]
        executor = self._start()
        deadline = time.monotonic() + timeout_s
        try:
            with interrupts_deferred():
                futures = [executor.submit(fn, j) for j in jobs]
            return [f.result(timeout=max(deadline - time.monotonic(), 0.0))
                    for f in futures]
        except BrokenProcessPool as exc:
            self.close()
            hint = ('' if self.start_method == 'fork' else
                    f"; with '{self.start_method}' workers import the main script again, "
                    'so a script that plans must do so under '
                    "if __name__ == '__main__':")
            raise WorkerFailure(f'a worker process died ({exc}){hint}') from exc
        except FuturesTimeout as exc:
            self.close()
            raise WorkerFailure(f'{len(jobs)} solves took longer than {timeout_s:.0f} s'
                                ) from exc

    def close(self) -> None:
        """Stop the workers, including any still solving."""
        executor, self._executor = self._executor, None
        if executor is None:
            return
        # The executor cannot stop a running task; its processes are terminated so that a
        # stuck solve does not outlive the pool. (_processes is the executor's own map of
        # its children; absent, shutdown alone still frees the pool.)
        children = list((getattr(executor, '_processes', None) or {}).values())
        manager = getattr(executor, '_executor_manager_thread', None)
        executor.shutdown(wait=False, cancel_futures=True)
        for child in children:
            if child.is_alive():
                child.terminate()
        for child in children:
            child.join(timeout=5.0)
        # The executor's queues hold semaphores that the resource tracker unregisters only
        # when they are collected. Once the manager thread has closed them, drop the last
        # references now: an executable that ends with os._exit right after (the nodes do)
        # would otherwise leave the tracker to warn of leaked semaphores at shutdown.
        if manager is not None:
            manager.join(timeout=5.0)
        del executor, manager, children
        gc.collect()
