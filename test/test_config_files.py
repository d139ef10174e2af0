"""The shared formation is stated once: config/formation.yaml, the first --params-file.

It holds the formation, its orbit and the law, and how the controller flies the law
(with the world estimator and the halt guard).

Every run file of config/ is given to the nodes after formation.yaml and states only
what it changes: an entry that repeats the formation's value is refused, since an edit
of the formation would silently not reach that file. The merge of the two files that the
offline tools make (interface.param_files) is checked against what the nodes themselves
read from the same command line.
"""

from __future__ import annotations

import glob
import os

from process_helpers import CONFIG_DIR, in_process_ros, params_args
import pytest
from tether_formation.interface.param_files import (
    is_shared_section, merged_sections, node_values, parameter_files, read_sections,
)
from tether_formation.schemas.executables import declared_names
from tether_formation.schemas.planner import load_planner_values
import yaml

FORMATION = os.path.join(CONFIG_DIR, 'formation.yaml')
# What every node of every run shares: the formation, its orbit and the law (with how a
# saturating correction is cut, which the planner validates with and the controller flies).
FORMATION_NAMES = {'masses_kg', 'altitude_km', 'reference_length_m', 'closed_formation',
                   'k1', 'k2', 'libration_feedback', 'lqr.saturation', 'control_period_s',
                   'start_time_s'}
# How every run's controller flies the law: in the world it estimates, with the guard.
FLIGHT_DEFAULTS = {'estimator.enabled': True, 'guard.enabled': True}


def _run_files() -> list[str]:
    """Return the parameter files of config/ that runs are started with."""
    return [p for p in sorted(glob.glob(os.path.join(CONFIG_DIR, '*.yaml'))) if p != FORMATION]


def _maneuver_files() -> list[str]:
    """Return the parameter files that plan a maneuver (they have a planner section)."""
    out = []
    for path in _run_files():
        document = yaml.safe_load(open(path, encoding='utf-8'))
        if isinstance(document, dict) and 'planner' in document:
            out.append(path)
    return out


def test_the_formation_file_holds_only_the_shared_formation():
    sections = read_sections(FORMATION)
    assert list(sections) == ['/**', 'tension_controller']
    assert set(sections['/**']) == FORMATION_NAMES
    assert sections['tension_controller'] == FLIGHT_DEFAULTS


def test_every_run_file_comes_after_the_formation_file():
    files = _run_files()
    assert len(_maneuver_files()) >= 5 and len(files) >= 6, files
    for path in files:
        assert parameter_files(path) == [FORMATION, path]
    assert parameter_files(FORMATION) == [FORMATION]


def test_no_run_file_repeats_a_formation_value():
    shared = read_sections(FORMATION)['/**']
    repeated = []
    for path in _run_files():
        for section, params in read_sections(path).items():
            repeated += [f'{os.path.basename(path)} [{section}] {name}'
                         for name, value in params.items()
                         if name in shared and value == shared[name]]
    assert not repeated, f'entries that repeat config/formation.yaml: {repeated}'


def test_a_run_file_may_still_override_the_formation(tmp_path):
    (tmp_path / 'formation.yaml').write_text(
        '/**:\n  ros__parameters:\n    k1: 100.0\n    k2: 10.0\n', encoding='utf-8')
    run = tmp_path / 'run.yaml'
    run.write_text('/**:\n  ros__parameters:\n    k2: 20.0\n'
                   'simulator:\n  ros__parameters:\n    k1: 5.0\n', encoding='utf-8')
    sections = merged_sections(parameter_files(str(run)))
    assert node_values(sections, 'simulator') == {'k1': 5.0, 'k2': 20.0}
    assert node_values(sections, 'planner') == {'k1': 100.0, 'k2': 20.0}
    # A file with no formation.yaml beside it stands alone.
    alone = tmp_path / 'elsewhere'
    alone.mkdir()
    (alone / 'run.yaml').write_text(run.read_text(), encoding='utf-8')
    assert parameter_files(str(alone / 'run.yaml')) == [str(alone / 'run.yaml')]


@pytest.mark.parametrize('path', _maneuver_files())
def test_the_offline_planner_reads_the_merged_files(path):
    expected = node_values(merged_sections(parameter_files(path)), 'planner')
    values = load_planner_values(path)
    assert {'masses_kg', 'k1', 'libration_feedback', 'control_period_s'} <= expected.keys()
    assert {n: values[n] for n in expected if n in values} == {
        n: v for n, v in expected.items() if n in values}


@pytest.fixture(scope='module')
def ros():
    with in_process_ros(6):
        yield


@pytest.mark.parametrize('config', ['station_keeping.yaml', 'deploy.yaml'])
def test_the_nodes_see_the_merged_parameters(ros, config, tmp_path):
    from tether_formation.ros.recorder_node import RecorderNode
    from tether_formation.ros.simulator_node import SimulatorNode
    from tether_formation.ros.tension_controller_node import TensionControllerNode
    path = os.path.join(CONFIG_DIR, config)
    sections = merged_sections(parameter_files(path))
    assert any(is_shared_section(k) for k in sections)
    for node_class, name in [(SimulatorNode, 'simulator'),
                             (TensionControllerNode, 'tension_controller'),
                             (RecorderNode, 'recorder')]:
        declared = declared_names(name)
        expected = {n: v for n, v in node_values(sections, name).items() if n in declared}
        assert FORMATION_NAMES & declared <= expected.keys(), name
        extra = ['-p', f'output_dir:={tmp_path}'] if name == 'recorder' else []
        node = node_class(cli_args=params_args(path) + extra)
        try:
            seen = {n: node.get_parameter(n).value for n in expected}
        finally:
            node.destroy_node()
        seen = {n: list(v) if isinstance(v, (list, tuple)) or hasattr(v, 'tolist') else v
                for n, v in seen.items()}
        assert seen == expected, name
