"""Code style: ament_flake8 with the ROS 2 configuration (99 columns, single quotes, ...).

ament_flake8 runs in its own process: flake8 forks worker processes, and forking a test
process that already runs rclpy's DDS threads (from the in-process node tests) can crash
the children.
"""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    paths = [os.path.join(ROOT, p) for p in ('src', 'test', 'bench')]
    run = subprocess.run([sys.executable, '-m', 'ament_flake8.main', *paths],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, 'code style errors:\n' + run.stdout[-5000:] + run.stderr[-2000:]
