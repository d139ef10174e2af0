"""The maneuver files state the formation and the law alike: their shared blocks agree.

ROS parameter files cannot include one another, and each maneuver file must stay complete
for ``ros2 run ... --params-file``. So the shared ``/**`` block is repeated in each file;
this test makes the repetition a single statement: any edit must be made to all of them.
"""

from __future__ import annotations

import glob
import os

from process_helpers import CONFIG_DIR
import yaml


def _shared_block(path: str) -> str:
    """Return the text of a parameter file's ``/**`` section, comments included."""
    lines = open(path, encoding='utf-8').read().splitlines()
    start = lines.index('/**:')
    end = next(i for i in range(start + 1, len(lines)) if lines[i] and lines[i][0] != ' ')
    return '\n'.join(lines[start:end]).strip()


def _maneuver_files() -> list[str]:
    """Return the parameter files that plan a maneuver (they have a planner section)."""
    out = []
    for path in sorted(glob.glob(os.path.join(CONFIG_DIR, '*.yaml'))):
        document = yaml.safe_load(open(path, encoding='utf-8'))
        if isinstance(document, dict) and 'planner' in document:
            out.append(path)
    return out


def test_every_maneuver_file_has_the_same_shared_block():
    files = _maneuver_files()
    assert len(files) >= 5, files
    blocks = {os.path.basename(p): _shared_block(p) for p in files}
    first = blocks[os.path.basename(files[0])]
    differing = [name for name, block in blocks.items() if block != first]
    assert not differing, f'the /** blocks of {differing} differ from {files[0]}'


def test_station_keeping_shares_the_formation_of_the_maneuvers():
    maneuver = yaml.safe_load(open(_maneuver_files()[0], encoding='utf-8'))
    keeping = yaml.safe_load(open(os.path.join(CONFIG_DIR, 'station_keeping.yaml'),
                                  encoding='utf-8'))
    shared = keeping['/**']['ros__parameters']
    assert shared.items() <= maneuver['/**']['ros__parameters'].items()
