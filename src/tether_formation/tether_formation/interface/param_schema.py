"""One parameter of a node as data: its default, description, unit and constraints.

Each executable lists its parameters once as :class:`ParamSpec` entries
(:mod:`.schemas`). From that list the nodes declare their parameters (ros.params), the
offline tools and the flight supervisor check parameter files, and the README's
parameter reference is rendered (:func:`markdown_table`). Nothing here needs ROS.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable, Iterable, Sequence

# The kinds of ROS parameter values, with the article and name a refusal gives them.
KIND_NAMES = {
    'not_set': 'no value', 'bool': 'a bool', 'integer': 'an integer', 'double': 'a double',
    'string': 'a string', 'byte_array': 'a byte array', 'bool_array': 'a bool array',
    'integer_array': 'an integer array', 'double_array': 'a double array',
    'string_array': 'a string array',
}
_KINDS = {bool: 'bool', int: 'integer', float: 'double', str: 'string'}
# A double written without its decimal point is read as an integer.
_INTEGERS_FOR_DOUBLES = {'double': 'integer', 'double_array': 'integer_array'}


class ConfigurationError(ValueError):
    """A node or tool cannot start because a parameter is invalid; the message names it."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: type (from the default), description and constraints.

    Parameters
    ----------
    name : str
        Parameter name (dots for groups).
    default : bool, int, float, str or list of float
        Default value; its Python type fixes the parameter type (a list is a double array).
    description : str
        What the parameter does.
    unit : str
        Unit, shown in the description.
    read_only : bool
        Whether the value is fixed after start-up.
    low, high : float, optional
        Inclusive bounds (scalars and every element of an array).
    choices : tuple of str, optional
        Allowed values of a string parameter.
    size : int, optional
        Exact length of an array parameter.
    allow_inf : bool
        Whether +/-Inf is acceptable (NaN never is).
    check : callable, optional
        ``value -> reason or None`` for anything the fields above cannot say.
    """

    name: str
    default: Any
    description: str
    unit: str = ''
    read_only: bool = False
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    size: int | None = None
    allow_inf: bool = False
    check: Callable[[Any], str | None] | None = None

    @property
    def kind(self) -> str:
        """Return the kind of this parameter (a key of :data:`KIND_NAMES`)."""
        if isinstance(self.default, (list, tuple)):
            return 'double_array'
        return _KINDS[type(self.default)]

    def describe(self) -> str:
        """Return the description with unit, bounds and choices appended."""
        text = self.description
        extras = []
        if self.unit:
            extras.append(f'unit: {self.unit}')
        if self.low is not None or self.high is not None:
            extras.append(f'range: [{self.low}, {self.high}]')
        if self.choices:
            extras.append('one of: ' + ', '.join(self.choices))
        if self.size is not None:
            extras.append(f'{self.size} values')
        return text + (' (' + '; '.join(extras) + ')' if extras else '')

    def validate_kind(self, kind: str) -> str | None:
        """Return why a value of ``kind`` (a key of :data:`KIND_NAMES`) is not this one's."""
        if kind == self.kind:
            return None
        hint = ' (write 1.0, not 1)' if _INTEGERS_FOR_DOUBLES.get(self.kind) == kind else ''
        return f'expected {KIND_NAMES[self.kind]}{hint}, got {KIND_NAMES.get(kind, kind)}'

    def validate(self, value: Any) -> str | None:
        """Return why ``value`` is unacceptable, or None."""
        values: Sequence[Any]
        if self.kind == 'double_array':
            values = list(value)
            if self.size is not None and len(values) != self.size:
                return f'expected {self.size} values, got {len(values)}'
        else:
            values = [value]
        for v in values:
            if isinstance(v, float):
                if math.isnan(v) or (math.isinf(v) and not self.allow_inf):
                    return f'{v} is not a finite number'
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                if self.low is not None and v < self.low:
                    return f'{v} is below the minimum {self.low}'
                if self.high is not None and v > self.high:
                    return f'{v} is above the maximum {self.high}'
        if self.choices is not None and value not in self.choices:
            return f'{value!r} is not one of {list(self.choices)}'
        if self.check is not None:
            return self.check(value)
        return None


def defaults(specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Return the default value of every parameter of a schema, by name."""
    return {s.name: s.default for s in specs}


def markdown_table(specs: Iterable[ParamSpec]) -> str:
    """Render a schema as a Markdown table (name, type, default, read-only, description)."""
    rows = ['| name | default | read-only | description |', '|---|---|---|---|']
    for s in specs:
        rows.append(f'| `{s.name}` | `{s.default}` | {"yes" if s.read_only else "no"} '
                    f'| {s.describe()} |')
    return '\n'.join(rows)
