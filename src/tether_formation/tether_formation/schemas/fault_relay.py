"""The fault relay's parameters: the relayed type, the seed and the fault rates."""

from __future__ import annotations

import importlib
from typing import Any

from ..interface.param_schema import ParamSpec


def message_type(name: str) -> Any:
    """Return the message class named ``package/msg/Name`` (imported when asked for).

    Raises
    ------
    ImportError, AttributeError, ValueError
        If the name is not of that form or names no importable message.
    """
    package, kind, cls = name.split('/')
    if kind != 'msg':
        raise ValueError(f'{name} is not a message type (pkg/msg/Name)')
    return getattr(importlib.import_module(f'{package}.msg'), cls)


def _message_class(name: str) -> str | None:
    try:
        message_type(name)
    except (ImportError, AttributeError, ValueError) as exc:
        return f'not an importable message type ({exc})'
    return None


RELAY_SPECS = (
    ParamSpec('message_type', 'sensor_msgs/msg/JointState',
              'Type of the relayed topic (package/msg/Name)', read_only=True,
              check=_message_class),
    ParamSpec('seed', 1, 'Seed of the fault decisions (the same seed repeats a run)', '',
              read_only=True, low=0, high=2 ** 31 - 1),
    ParamSpec('loss', 0.0, 'Probability that a message is dropped', '', low=0.0, high=1.0),
    ParamSpec('duplicate', 0.0, 'Probability that a message is delivered twice', '',
              low=0.0, high=1.0),
    ParamSpec('reorder', 0.0,
              'Probability that a message is held back until the next one is delivered', '',
              low=0.0, high=1.0),
    ParamSpec('delay_s', 0.0, 'Delay of every delivery (wall time)', 's', low=0.0, high=60.0),
    ParamSpec('jitter_s', 0.0, 'Upper bound of a uniform extra delay per delivery', 's',
              low=0.0, high=60.0),
    ParamSpec('diagnostics_period_s', 1.0, 'Wall time between /diagnostics messages', 's',
              low=0.05, high=60.0),
)
