"""JSON result files, written atomically so that a reader never sees half a file."""

from __future__ import annotations

import json
import os
from typing import Any


def write_json(path: str, data: Any) -> str:
    """Write ``data`` to ``path`` (through a temporary file and a rename); returns path."""
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    tmp = path + '.tmp'
    with open(tmp, 'w', encoding='utf-8') as f:
        json.dump(data, f, indent=2)
        f.write('\n')
    os.replace(tmp, path)
    return path


def read_json(path: str) -> Any:
    """Read a JSON file."""
    with open(path, encoding='utf-8') as f:
        return json.load(f)


def update_json(path: str, entries: dict[str, Any]) -> str:
    """Set ``entries`` in the JSON object of ``path`` (created if absent); returns path."""
    data = read_json(path) if os.path.exists(path) else {}
    data.update(entries)
    return write_json(path, data)
