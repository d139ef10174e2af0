"""``scripts/plan.sh`` from the shell.

It writes the plan's record and both figures; a figure that cannot be written is reported
and does not cost the plan.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess

from png_files import is_png
from process_helpers import CONFIG_DIR, ROOT
import pytest

# A small spin-up: 20 coarse and 40 final intervals plan in a few seconds and validate.
SMALL = ['n_intervals:=40', 'search.coarse_intervals:=20', 'search.starts:=2']
FIGURES = ('plan_histories.png', 'plan_shapes.png')


def _plan(out: str) -> subprocess.CompletedProcess:
    return subprocess.run([os.path.join(ROOT, 'scripts', 'plan.sh'),
                           os.path.join(CONFIG_DIR, 'spin_up.yaml'), '--out', out, *SMALL],
                          cwd=ROOT, capture_output=True, text=True, timeout=300,
                          stdin=subprocess.DEVNULL)


def _record(out: str) -> dict:
    with open(os.path.join(out, 'plan.json'), encoding='utf-8') as stream:
        return json.load(stream)


@pytest.mark.integration
def test_plan_sh_writes_the_validated_plan_and_both_figures(tmp_path):
    run = _plan(str(tmp_path))
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    record = _record(str(tmp_path))
    assert record['status'] == 'converged' and record['validation']['passed']
    # The minimum time of the spin-up on 40 intervals: the published 1.503, to the grid.
    assert record['tau_f'] == pytest.approx(1.503, abs=2e-3)
    for name in FIGURES:
        assert is_png(tmp_path / name), name
    assert 'figure not written' not in run.stderr


@pytest.mark.integration
def test_a_figure_that_cannot_be_written_is_named_and_the_plan_stands(tmp_path):
    # A directory where the figure's file should go: only that figure fails.
    (tmp_path / 'plan_shapes.png').mkdir()
    run = _plan(str(tmp_path))
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert 'plan.sh: figure not written: plan_shapes: IsADirectoryError' in run.stderr
    assert _record(str(tmp_path))['status'] == 'converged'
    assert is_png(tmp_path / 'plan_histories.png')


@pytest.mark.integration
def test_ctrl_c_during_the_search_exits_130_and_leaves_no_process(tmp_path):
    plan = subprocess.Popen([os.path.join(ROOT, 'scripts', 'plan.sh'),
                             os.path.join(CONFIG_DIR, 'deploy.yaml'), '--out', str(tmp_path)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        # Ctrl-C in a terminal signals the whole foreground group, once the search runs.
        assert 'searching' in plan.stdout.readline()
        os.killpg(plan.pid, signal.SIGINT)
        try:
            _, err = plan.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            group = subprocess.run(['ps', '-o', 'pid,ppid,stat,wchan:24,cmd', '-g',
                                    str(plan.pid)], capture_output=True, text=True).stdout
            pytest.fail(f'plan.sh still runs 60 s after Ctrl-C:\n{group}')
    finally:
        if plan.poll() is None:
            os.killpg(plan.pid, signal.SIGKILL)
            plan.communicate()
    assert plan.returncode == 130, err[-2000:]
    assert 'plan.sh: interrupted before writing the plan' in err
    assert 'Traceback' not in err, err[-2000:]
    assert not (tmp_path / 'plan.json').exists()
    # The workers and the figure helper went with it.
    left = subprocess.run(['pgrep', '-g', str(plan.pid)], capture_output=True, text=True)
    assert left.stdout.strip() == ''
