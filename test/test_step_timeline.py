"""The step timeline: marks of the two nodes split each lockstep step into its parts."""

from __future__ import annotations

import json

from bench import step_split as tool
import numpy as np
import pytest
from tether_formation.records import step_timeline
from tether_formation.records.step_timeline import (
    CONTROLLER_EVENTS, PARTS, SIMULATOR_EVENTS, step_parts, StepTimeline, summary_us,
)

PERIOD_NS = 1_000_000_000


def _fly(monkeypatch, durations: np.ndarray, resend_at: int = -1, lose_at: int = -1):
    """Mark the events of a scripted lockstep run whose parts last ``durations`` (ns).

    Row k of ``durations`` holds the six parts of step k in the order of PARTS. The
    state of ``resend_at`` goes out twice (the second time later); the controller never
    sees the state of ``lose_at``.
    """
    clock = {'now': 10_000}
    monkeypatch.setattr(step_timeline.time, 'monotonic_ns', lambda: clock['now'])
    sim, ctl = StepTimeline(SIMULATOR_EVENTS), StepTimeline(CONTROLLER_EVENTS)

    def at(timeline, event, key, after=0):
        clock['now'] += int(after)
        timeline.mark(event, key)

    at(sim, 1, 0)
    at(sim, 2, 0, 7_000)  # the first state's publish
    for k, (d_ctl, cb_ctl, pub_ctl, d_sim, cb_sim, pub_sim) in enumerate(durations):
        s = k * PERIOD_NS
        if k != lose_at:
            at(ctl, 0, s, d_ctl)
        at(ctl, 1, s, cb_ctl)
        at(ctl, 2, s, pub_ctl)
        at(sim, 0, s, d_sim)
        at(sim, 1, s + PERIOD_NS, cb_sim)
        at(sim, 2, s + PERIOD_NS, pub_sim)
        if k == resend_at:
            at(sim, 1, s + PERIOD_NS, 50_000)
            at(sim, 2, s + PERIOD_NS, 5_000)
            clock['now'] -= 55_000  # the script's next part starts from the first publish
    return sim, ctl


def test_the_parts_are_the_scripted_durations_and_add_up_to_the_period(monkeypatch):
    rng = np.random.default_rng(3)
    durations = rng.integers(1_000, 900_000, size=(200, 6))
    sim, ctl = _fly(monkeypatch, durations)
    parts = step_parts(sim.arrays(), ctl.arrays(), PERIOD_NS)
    for j, name in enumerate(PARTS):
        assert np.array_equal(parts[name], durations[:, j].astype(float)), name
    assert np.array_equal(parts['period'], durations.sum(axis=1).astype(float))
    summary = summary_us(parts)
    assert summary['period']['share'] == pytest.approx(1.0)
    assert sum(summary[name]['share'] for name in PARTS) == pytest.approx(1.0, rel=1e-12)
    assert summary['to_controller']['mean_us'] == pytest.approx(durations[:, 0].mean() * 1e-3)


def test_a_resend_is_not_a_step_and_an_incomplete_step_is_left_out(monkeypatch):
    durations = np.full((50, 6), 10_000)
    sim, ctl = _fly(monkeypatch, durations, resend_at=20, lose_at=30)
    parts = step_parts(sim.arrays(), ctl.arrays(), PERIOD_NS)
    assert len(parts['period']) == 49  # the lost state's step has no controller mark
    assert np.all(parts['period'] == 60_000.0)  # the resend's later marks do not count


def test_the_tool_reads_the_files_the_nodes_write(monkeypatch, tmp_path, capsys):
    durations = np.random.default_rng(4).integers(1_000, 90_000, size=(30, 6))
    sim, ctl = _fly(monkeypatch, durations)
    sim.save(str(tmp_path / 'sim.npz'))
    ctl.save(str(tmp_path / 'ctl.npz'))
    assert tool.main([str(tmp_path / 'sim.npz'), str(tmp_path / 'ctl.npz')]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['steps'] == 30 and out['dropped_marks'] == 0
    assert out['parts']['simulator_callback']['median_us'] == pytest.approx(
        np.median(durations[:, 4]) * 1e-3)
