"""Parameter schemas and parameter files without ROS, read as rclpy reads them."""

from __future__ import annotations

import array
import glob
import os
import subprocess
import sys

from process_helpers import CONFIG_DIR
import pytest
from rclpy.parameter import (
    get_parameter_value, parameter_dict_from_yaml_file, parameter_value_to_python,
)
from tether_formation.interface.param_files import parameter_value, read_sections


def _loaded(module: str, names: tuple[str, ...]) -> list[str]:
    """Return which of ``names`` importing ``module`` loads, in a fresh interpreter."""
    code = (f'import sys, {module}; '
            f'print(" ".join(m for m in {names!r} if m in sys.modules))')
    run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120, check=True)
    return run.stdout.split()


@pytest.mark.parametrize('module', [
    'tether_formation.flight.run_files',
    'tether_formation.schemas.executables',
    'tether_formation.schemas.planner',
    'tether_formation.planning.settings',
])
@pytest.mark.integration  # a fresh Python child, to see what importing loads
def test_the_schemas_and_the_supervisors_checks_load_neither_ros_nor_casadi(module):
    assert _loaded(module, ('rclpy', 'casadi')) == []


@pytest.mark.parametrize('module', [
    'tether_formation.tools.campaign_cli', 'tether_formation.tools.plan_cli',
    'tether_formation.tools.sweep',
])
@pytest.mark.integration  # a fresh Python child, to see what importing loads
def test_the_offline_tools_load_no_ros(module):
    assert _loaded(module, ('rclpy',)) == []


def _rclpy_value(text: str):
    value = parameter_value_to_python(get_parameter_value(text))
    return list(value) if isinstance(value, (tuple, array.array)) else value


TEXTS = ['1', '1.0', '-2.5', '1.0e-3', '1e3', 'true', 'False', 'lqr', "'quoted'", '',
         '[1.0, 2.0]', '[1, 2]', '[1, 2.0]', '[true, false]', '[a, b]', '[.nan, 1.0]',
         '.nan', '.inf', 'nan', '[]', '0x10', '~', 'a b', '[unclosed', '"x"']


@pytest.mark.parametrize('text', TEXTS)
def test_a_value_is_typed_as_rclpy_types_it(text):
    expected = _rclpy_value(text)
    got = parameter_value(text)
    # repr: NaN equals no value, its repr does; the types of list elements must agree too
    assert type(got) is type(expected)
    assert repr(got) == repr(expected)


@pytest.mark.parametrize('path', sorted(glob.glob(os.path.join(CONFIG_DIR, '*.yaml'))),
                         ids=os.path.basename)
def test_every_section_of_the_config_files_reads_as_rclpy_reads_it(path):
    for section, entries in read_sections(path).items():
        ours = {name: parameter_value(str(value)) for name, value in entries.items()}
        theirs = {name: _rclpy_value_of(message.value) for name, message in
                  parameter_dict_from_yaml_file(path, target_nodes=[section]).items()}
        assert repr(ours) == repr(theirs), section


def _rclpy_value_of(message):
    value = parameter_value_to_python(message)
    return list(value) if isinstance(value, (tuple, array.array)) else value
