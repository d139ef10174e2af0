"""Figures drawn by a helper process, off the critical path of a plan from the shell.

Besides solving, a plan from the shell spends its time importing matplotlib and drawing.
:class:`FigureProcess` forks a helper before the caller imports the solver: on a machine
with two cores the helper imports the figure module while the caller imports CasADi, and
then waits. :meth:`FigureProcess.draw` hands it the figures; it draws them at once, one
process each, and answers with each one's outcome.

The helper and its children are forked from processes that start no threads of their own
(no executor, no manager thread; only NumPy's BLAS pool, whose fork handlers are safe), so
a fork cannot inherit a lock that another thread holds.
"""

from __future__ import annotations

import importlib
import multiprocessing
import os
from typing import Any, Sequence

# (name of a function of the module, positional arguments, keyword arguments)
FigureJob = tuple[str, tuple, dict]

# How often the idle helper checks that the process that started it is still there.
_PARENT_CHECK_S = 1.0


class FigureFailure(RuntimeError):
    """The helper process died or did not answer in time."""


def _draw_one(module: Any, job: FigureJob) -> str | None:
    """Draw one figure; return None, or why it failed."""
    name, args, kwargs = job
    try:
        getattr(module, name)(*args, **kwargs)
    except Exception as exc:  # noqa: B902 - reported to the caller, who decides
        return f'{name}: {type(exc).__name__}: {exc}'
    return None


def _draw_in_child(conn: Any, module: Any, job: FigureJob) -> None:
    conn.send(_draw_one(module, job))
    conn.close()


def _draw_all(module: Any, jobs: Sequence[FigureJob]) -> list[str | None]:
    """Draw every job, all but the first in a forked process of its own."""
    ctx = multiprocessing.get_context('fork')
    children = []
    for job in jobs[1:]:
        receive, send = ctx.Pipe(duplex=False)
        child = ctx.Process(target=_draw_in_child, args=(send, module, job))
        child.start()
        send.close()
        children.append((child, receive))
    outcomes = [_draw_one(module, jobs[0])] if jobs else []
    for child, receive in children:
        try:
            outcome = receive.recv()
        except EOFError:
            child.join()
            outcome = f'the process drawing it died (exit status {child.exitcode})'
        else:
            child.join()
        outcomes.append(outcome)
    return outcomes


def _serve(conn: Any, other_end: Any, module_name: str, parent: int) -> None:
    """Run in the helper: import the module, then draw what arrives until told to stop."""
    other_end.close()
    reason = ''
    try:
        try:
            module: Any = importlib.import_module(module_name)
        except Exception as exc:  # noqa: B902 - every job is then answered with it
            module, reason = None, f'cannot import {module_name}: {exc}'
        while True:
            if not conn.poll(_PARENT_CHECK_S):
                if os.getppid() != parent:
                    return
                continue
            jobs = conn.recv()
            if jobs is None:
                return
            conn.send(_draw_all(module, jobs) if module is not None
                      else [reason] * len(jobs))
    except (EOFError, BrokenPipeError, KeyboardInterrupt):
        # The caller is gone or was interrupted (Ctrl-C reaches the whole group).
        return


class FigureProcess:
    """A helper process that imports a figure module at once and draws on request.

    Parameters
    ----------
    module : str
        Module whose functions the jobs name, imported by the helper as it starts.
    """

    def __init__(self, module: str) -> None:
        ctx = multiprocessing.get_context('fork')
        self._conn, far_end = ctx.Pipe()
        self._process = ctx.Process(target=_serve, name='figures',
                                    args=(far_end, self._conn, module, os.getpid()))
        self._process.start()
        far_end.close()

    @property
    def pid(self) -> int | None:
        """Process id of the helper."""
        return self._process.pid

    def draw(self, jobs: Sequence[FigureJob], timeout_s: float = 300.0) -> list[str | None]:
        """Draw the figures, each in a process of its own; return each one's failure.

        Parameters
        ----------
        jobs : sequence of (function name, args, kwargs)
            Calls of the module's functions; their arguments must pickle.
        timeout_s : float
            Longest wait for all of them.

        Returns
        -------
        list
            Per job, None when it was drawn, else the reason it was not.

        Raises
        ------
        FigureFailure
            The helper died or took longer than ``timeout_s``.
        """
        if not jobs:
            return []
        try:
            self._conn.send(list(jobs))
            if not self._conn.poll(timeout_s):
                raise FigureFailure(f'the figures took longer than {timeout_s:.0f} s')
            return self._conn.recv()
        except (EOFError, BrokenPipeError, ConnectionResetError) as exc:
            self._process.join(timeout=1.0)
            raise FigureFailure('the process drawing the figures died (exit status '
                                f'{self._process.exitcode})') from exc

    def close(self) -> None:
        """Stop the helper (at once: it holds nothing that needs flushing)."""
        if self._process.is_alive():
            self._process.terminate()
        self._process.join(timeout=5.0)
        self._conn.close()
