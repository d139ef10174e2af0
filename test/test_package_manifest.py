"""package.xml declares what the code imports, so that rosdep can install it.

Every module imported under src/ that is neither the standard library nor the package
itself must map, through the table below, to a rosdep key that package.xml declares as a
run dependency (test/ imports: a run or test dependency). An import added without its
dependency fails here, and so does a run dependency that nothing imports any more.
"""

from __future__ import annotations

import ast
import os
import sys

from catkin_pkg.package import parse_package
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE_DIR = os.path.join(ROOT, 'src', 'tether_formation')

# Imported module (or dotted prefix) -> its rosdep key. A dotted entry adds its key to the
# key of its top-level module (dask.distributed needs the distributed package too).
MODULE_KEYS = {
    'rclpy': 'rclpy',
    'builtin_interfaces': 'builtin_interfaces',
    'diagnostic_msgs': 'diagnostic_msgs',
    'geometry_msgs': 'geometry_msgs',
    'rcl_interfaces': 'rcl_interfaces',
    'rosgraph_msgs': 'rosgraph_msgs',
    'sensor_msgs': 'sensor_msgs',
    'std_msgs': 'std_msgs',
    'std_srvs': 'std_srvs',
    'trajectory_msgs': 'trajectory_msgs',
    'visualization_msgs': 'visualization_msgs',
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'casadi': 'casadi-pip',
    'rosbags': 'python3-rosbags-pip',
    'mcap': 'python3-mcap-pip',
    'dask': 'python3-dask-pip',
    'dask.distributed': 'python3-distributed-pip',
    'pyarrow': 'python3-pyarrow-pip',
    'pytest': 'python3-pytest',
    'catkin_pkg': 'python3-catkin-pkg',
    'ament_index_python': 'ament_index_python',
    'ament_flake8': 'ament_flake8',
}
# Modules of the repository that are not installed: the test helpers and bench/.
LOCAL_MODULES = {'bench'} | {os.path.splitext(name)[0] for name in os.listdir(
    os.path.dirname(os.path.abspath(__file__))) if name.endswith('.py')}


def _imports(directory: str) -> dict[str, str]:
    """Return ``dotted module -> first file importing it`` of the absolute imports."""
    found: dict[str, str] = {}
    for base, dirs, files in os.walk(directory):
        dirs[:] = [d for d in dirs if d != '__pycache__']
        for name in sorted(files):
            if not name.endswith('.py'):
                continue
            path = os.path.join(base, name)
            with open(path, encoding='utf-8') as f:
                tree = ast.parse(f.read(), path)
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    modules = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                    modules = [node.module]
                else:
                    continue
                for module in modules:
                    found.setdefault(module, os.path.relpath(path, ROOT))
    return found


def _third_party(imports: dict[str, str]) -> dict[str, str]:
    ignored = set(sys.stdlib_module_names) | {'tether_formation'} | LOCAL_MODULES
    return {m: p for m, p in imports.items() if m.split('.')[0] not in ignored}


def _keys_of(module: str) -> list[str]:
    """Return the rosdep keys an import needs (empty when the table does not know it)."""
    return [key for prefix, key in MODULE_KEYS.items()
            if module == prefix or module.startswith(prefix + '.')]


@pytest.fixture(scope='module')
def package():
    return parse_package(os.path.join(PACKAGE_DIR, 'package.xml'))


def _names(dependencies) -> set[str]:
    return {d.name for d in dependencies}


def test_the_manifest_parses_with_a_valid_maintainer(package):
    package.validate()
    assert package.name == 'tether_formation'
    assert package.maintainers and all(m.email for m in package.maintainers)


def test_every_import_of_the_package_is_a_run_dependency(package):
    run = _names(package.exec_depends) | _names(package.run_depends)
    imports = _third_party(_imports(os.path.join(PACKAGE_DIR, 'tether_formation')))
    assert 'casadi' in imports and 'rclpy' in imports, sorted(imports)
    unknown = {m: p for m, p in imports.items() if not _keys_of(m)}
    assert not unknown, f'imports with no rosdep key in MODULE_KEYS: {unknown}'
    missing = {m: k for m in imports for k in _keys_of(m) if k not in run}
    assert not missing, f'imported but not an exec_depend of package.xml: {missing}'


def test_every_run_dependency_is_imported(package):
    imports = _third_party(_imports(os.path.join(PACKAGE_DIR, 'tether_formation')))
    used = {k for m in imports for k in _keys_of(m)}
    unused = _names(package.exec_depends) - used
    assert not unused, f'exec_depends that nothing under src/ imports: {sorted(unused)}'


def test_every_import_of_the_tests_is_a_dependency(package):
    declared = (_names(package.exec_depends) | _names(package.run_depends)
                | _names(package.test_depends))
    imports = _third_party(_imports(os.path.join(ROOT, 'test')))
    assert 'pytest' in imports, sorted(imports)
    unknown = {m: p for m, p in imports.items() if not _keys_of(m)}
    assert not unknown, f'test imports with no rosdep key in MODULE_KEYS: {unknown}'
    missing = {m: k for m in imports for k in _keys_of(m) if k not in declared}
    assert not missing, f'imported by a test but not declared in package.xml: {missing}'


def test_the_table_catches_an_undeclared_import(tmp_path):
    (tmp_path / 'mod.py').write_text('import os\nimport pandas\nfrom . import x\n'
                                     'from dask.distributed import Client\n')
    imports = _third_party(_imports(str(tmp_path)))
    assert set(imports) == {'pandas', 'dask.distributed'}
    assert _keys_of('pandas') == []
    assert _keys_of('dask.distributed') == ['python3-dask-pip', 'python3-distributed-pip']
