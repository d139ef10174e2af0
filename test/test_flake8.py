"""Code style: ament_flake8 with the ROS 2 configuration (99 columns, single quotes, ...)."""

import os

from ament_flake8.main import main_with_errors
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    paths = [os.path.join(ROOT, p) for p in ('src', 'test')]
    rc, errors = main_with_errors(argv=paths)
    assert rc == 0, f'{len(errors)} code style errors:\n' + '\n'.join(errors)
