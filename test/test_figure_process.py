"""The figure helper of a plan from the shell.

Each figure is drawn by a process of its own, and every failure reaches the caller instead
of being lost or hanging it.
"""

from __future__ import annotations

import math
import os
import signal

import numpy as np
from png_files import is_png
import pytest

from tether_formation.report.figure_process import FigureFailure, FigureProcess


@pytest.fixture
def helper():
    """Start a figure helper over the test jobs; stop it after the test."""
    figures = FigureProcess('figure_pid_jobs')
    yield figures
    figures.close()


def test_the_helper_draws_both_figures_of_a_plan(tmp_path):
    # A formation turning rigidly at one revolution per orbit, over one orbit.
    times = np.linspace(0.0, 2.0 * math.pi, 51)
    states = np.zeros((8, times.size))
    states[0] = times
    states[1] = 2.0 * math.pi / 3.0
    states[2:4] = 1.0
    states[4] = 1.0
    tensions = np.full((3, times.size), 0.5)
    masses = (1.0, 1.0, 1.0)
    paths = [str(tmp_path / 'histories.png'), str(tmp_path / 'shapes.png')]
    figures = FigureProcess('tether_formation.report.figures')
    try:
        outcomes = figures.draw([
            ('plan_histories', (masses, times, states, tensions, paths[0], 'rigid'),
             {'overlay': (times, states, None)}),
            ('plan_shapes', (masses, times, states, paths[1], 'rigid'),
             {'reference_length': 10000.0})])
    finally:
        figures.close()
    assert outcomes == [None, None]
    for path in paths:
        assert is_png(path), path


def test_each_figure_is_drawn_by_a_process_of_its_own(helper, tmp_path):
    paths = [str(tmp_path / f'pid{k}') for k in range(3)]
    assert helper.draw([('write_pid', (p,), {}) for p in paths]) == [None] * 3
    pids = {int(open(p, encoding='utf-8').read()) for p in paths}
    # The helper draws the first itself and forks one process for each of the others.
    assert len(pids) == 3
    assert helper.pid in pids and os.getpid() not in pids


def test_a_failed_figure_is_named_with_its_reason_and_the_others_drawn(helper, tmp_path):
    outcomes = helper.draw([
        ('write_pid', (str(tmp_path / 'missing' / 'pid'),), {}),
        ('write_pid', (str(tmp_path / 'pid'),), {}),
        ('no_such_figure', (), {}),
        ('exit_now', (3,), {})])
    assert outcomes[0].startswith('write_pid: FileNotFoundError')
    assert outcomes[1] is None and (tmp_path / 'pid').exists()
    assert outcomes[2].startswith('no_such_figure: AttributeError')
    assert outcomes[3] == 'the process drawing it died (exit status 3)'
    # The helper still draws after them.
    assert helper.draw([('write_pid', (str(tmp_path / 'again'),), {})]) == [None]


def test_a_module_that_does_not_import_is_the_reason_given_for_every_figure():
    figures = FigureProcess('tether_formation.no_such_module')
    try:
        outcomes = figures.draw([('plan_shapes', (), {})] * 2)
    finally:
        figures.close()
    assert len(outcomes) == 2
    assert all(o.startswith('cannot import tether_formation.no_such_module') for o in outcomes)


def test_a_helper_that_died_is_a_figure_failure_not_a_hang(helper, tmp_path):
    os.kill(helper.pid, signal.SIGKILL)
    with pytest.raises(FigureFailure, match='died'):
        helper.draw([('write_pid', (str(tmp_path / 'pid'),), {})], timeout_s=60.0)
