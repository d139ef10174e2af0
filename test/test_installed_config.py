"""The installed package carries config/, as ``ros2 run ... --params-file`` users need it.

colcon installs the repository's config/ folder to share/tether_formation/config, so an
installed workspace runs with ``$(ros2 pkg prefix tether_formation)/share/...`` files and
no source tree. The installed files must be the repository's, all of them.
"""

from __future__ import annotations

import filecmp
import os

from ament_index_python.packages import get_package_share_directory
from process_helpers import CONFIG_DIR


def _files(top: str) -> set[str]:
    out = set()
    for base, _, files in os.walk(top):
        out.update(os.path.relpath(os.path.join(base, f), top) for f in files)
    return out


def test_the_share_directory_holds_the_repository_config():
    installed = os.path.join(get_package_share_directory('tether_formation'), 'config')
    expected = _files(CONFIG_DIR)
    assert {'station_keeping.yaml', 'foxglove_layout.json',
            os.path.join('dds', 'fastdds_udp_only.xml')} <= expected
    assert _files(installed) == expected
    _, mismatch, errors = filecmp.cmpfiles(CONFIG_DIR, installed, sorted(expected),
                                           shallow=False)
    assert not mismatch and not errors, (mismatch, errors)
