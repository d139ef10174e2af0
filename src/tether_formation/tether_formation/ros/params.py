"""Declare and validate node parameters from one schema.

Each node lists its parameters once as :class:`ParamSpec` entries. From that list this
module declares them with full descriptors (description with unit and range, read-only
flag, scalar ranges), validates the start-up values and every run-time change with a
reason that names the parameter, and renders a Markdown table for the README.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import sys
from typing import Any, Callable, Iterable, Sequence

from rcl_interfaces.msg import (
    FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..interface.param_files import shared_names, unknown_name_reason

# The command line rclpy was initialised with (ros_main.run sets it; sys.argv otherwise).
_command_line: list[str] | None = None


def set_command_line(argv: Sequence[str] | None) -> None:
    """Record the command line rclpy is initialised with, for the unknown-name check."""
    global _command_line
    _command_line = None if argv is None else list(argv)


_TYPE_NAMES = {
    ParameterType.PARAMETER_NOT_SET: 'no value', ParameterType.PARAMETER_BOOL: 'a bool',
    ParameterType.PARAMETER_INTEGER: 'an integer', ParameterType.PARAMETER_DOUBLE: 'a double',
    ParameterType.PARAMETER_STRING: 'a string',
    ParameterType.PARAMETER_BYTE_ARRAY: 'a byte array',
    ParameterType.PARAMETER_BOOL_ARRAY: 'a bool array',
    ParameterType.PARAMETER_INTEGER_ARRAY: 'an integer array',
    ParameterType.PARAMETER_DOUBLE_ARRAY: 'a double array',
    ParameterType.PARAMETER_STRING_ARRAY: 'a string array',
}


class ConfigurationError(ValueError):
    """A node cannot start because a parameter is invalid; the message names it."""


_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}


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
    def param_type(self) -> int:
        """Return the rcl_interfaces ParameterType of this parameter."""
        if isinstance(self.default, (list, tuple)):
            return ParameterType.PARAMETER_DOUBLE_ARRAY
        return _TYPES[type(self.default)]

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

    def descriptor(self) -> ParameterDescriptor:
        """Build a ParameterDescriptor; scalar ranges are also enforced by rclpy itself."""
        # dynamic_typing: the type is checked here (validate_type), so that a value of the
        # wrong type gets a reason that names the parameter and reaches /diagnostics.
        desc = ParameterDescriptor(
            name=self.name, type=self.param_type, description=self.describe(),
            read_only=self.read_only, dynamic_typing=True)
        if self.choices:
            desc.additional_constraints = 'one of: ' + ', '.join(self.choices)
        if self.has_range_descriptor:
            if self.param_type == ParameterType.PARAMETER_DOUBLE:
                desc.floating_point_range = [FloatingPointRange(
                    from_value=float(self.low), to_value=float(self.high), step=0.0)]
            else:
                desc.integer_range = [IntegerRange(
                    from_value=int(self.low), to_value=int(self.high), step=1)]
        return desc

    @property
    def has_range_descriptor(self) -> bool:
        """Whether the descriptor carries a range (which rclpy then enforces itself)."""
        if self.low is None or self.high is None:
            return False
        if self.param_type == ParameterType.PARAMETER_DOUBLE:
            return math.isfinite(self.high)
        return self.param_type == ParameterType.PARAMETER_INTEGER

    def validate_type(self, param_type: int) -> str | None:
        """Return why a value of rcl_interfaces type ``param_type`` is not this one's."""
        if param_type == self.param_type:
            return None
        integers_for_doubles = {
            ParameterType.PARAMETER_DOUBLE: ParameterType.PARAMETER_INTEGER,
            ParameterType.PARAMETER_DOUBLE_ARRAY: ParameterType.PARAMETER_INTEGER_ARRAY}
        hint = (' (write 1.0, not 1)'
                if integers_for_doubles.get(self.param_type) == param_type else '')
        return (f'expected {_TYPE_NAMES[self.param_type]}{hint}, got '
                f'{_TYPE_NAMES.get(param_type, str(param_type))}')

    def validate(self, value: Any) -> str | None:
        """Return why ``value`` is unacceptable, or None."""
        values: Sequence[Any]
        if self.param_type == ParameterType.PARAMETER_DOUBLE_ARRAY:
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


class ParameterSet:
    """Declares a schema on a node and validates changes to it.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the parameters.
    specs : iterable of ParamSpec
        The schema.
    on_change : callable, optional
        ``dict name -> value`` called after a validated run-time change.
    cross_check : callable, optional
        ``dict name -> value`` (all values as they would be after the change) -> reason or
        None, for constraints between parameters.

    Raises
    ------
    ConfigurationError
        If a start-up value (default or override) is invalid.
    """

    def __init__(self, node: Node, specs: Iterable[ParamSpec],
                 on_change: Callable[[dict[str, Any]], None] | None = None,
                 cross_check: Callable[[dict[str, Any]], str | None] | None = None) -> None:
        self._node = node
        self.specs = {s.name: s for s in specs}
        self._on_change = on_change
        self._cross_check = cross_check
        self._cache: dict[str, Any] = {}
        # Where refused run-time changes are reported (the node's diagnostics, once it
        # has them); the log otherwise.
        self.report: Callable[[str], None] | None = None
        errors = []
        for spec in self.specs.values():
            try:
                node.declare_parameter(spec.name, spec.default, spec.descriptor())
            except Exception as exc:  # rclpy raises several types for bad overrides
                errors.append(f'{spec.name}: {exc}')
                continue
            declared = node.get_parameter(spec.name)
            reason = spec.validate_type(declared.type_.value) or spec.validate(declared.value)
            if reason:
                errors.append(f'{spec.name}: {reason}')
                continue
            self._cache[spec.name] = self._read(spec.name)
        if not errors and cross_check is not None:
            reason = cross_check(self.values())
            if reason:
                errors.append(reason)
        unknown = self._unknown_overrides()
        if unknown:
            errors.append(unknown_name_reason(
                node.get_name(), unknown, self.specs, 'its own parameter-file section or '
                'a node:name:=value override'))
        if errors:
            raise ConfigurationError('invalid parameters: ' + '; '.join(errors))
        node.add_pre_set_parameters_callback(self._report_descriptor_refusals)
        node.add_on_set_parameters_callback(self._validate_request)
        node.add_post_set_parameters_callback(self._applied)

    def _unknown_overrides(self) -> list[str]:
        # rclpy keeps every start-up override aimed at this node, shared or not, in
        # _parameter_overrides (it has no public accessor); the shared ones are recovered
        # from the command line.
        overrides = getattr(self._node, '_parameter_overrides', {})
        shared = shared_names(sys.argv if _command_line is None else _command_line)
        shared |= shared_names(['--ros-args', *getattr(self._node, 'cli_args', [])])
        return sorted(n for n in overrides
                      if n not in shared and not self._node.has_parameter(n))

    def value(self, name: str) -> Any:
        """Return the current value of a declared parameter (cached: hot paths read it)."""
        return self._cache[name]

    def _read(self, name: str) -> Any:
        value = self._node.get_parameter(name).value
        if self.specs[name].param_type == ParameterType.PARAMETER_DOUBLE_ARRAY:
            return [float(v) for v in value]
        return value

    def values(self) -> dict[str, Any]:
        """All current values by name."""
        return {name: self.value(name) for name in self.specs}

    def _validate_request(self, params: list[Parameter]) -> SetParametersResult:
        for p in params:
            spec = self.specs.get(p.name)
            if spec is None:
                continue
            if spec.read_only:
                return self._refuse(f'{p.name}: read-only, set it at start-up')
            reason = spec.validate_type(p.type_.value) or spec.validate(p.value)
            if reason:
                return self._refuse(f'{p.name}: {reason}')
        if self._cross_check is not None:
            candidate = self.values()
            candidate.update({p.name: p.value for p in params if p.name in self.specs})
            reason = self._cross_check(candidate)
            if reason:
                return self._refuse(reason)
        return SetParametersResult(successful=True)

    def _report_descriptor_refusals(self, params: list[Parameter]) -> list[Parameter]:
        # rclpy refuses read-only and out-of-range values from the descriptors before
        # _validate_request runs; report those here so they reach /diagnostics too.
        for p in params:
            spec = self.specs.get(p.name)
            if spec is None:
                continue
            if spec.read_only:
                self._report(f'{p.name}: read-only, set it at start-up')
            elif spec.validate_type(p.type_.value) is None and spec.has_range_descriptor:
                value = p.value
                if not (spec.low <= value <= spec.high):  # also true for NaN
                    self._report(f'{p.name}: {spec.validate(value)}')
        return params

    def _report(self, reason: str) -> None:
        message = f'rejected parameter change: {reason}'
        if self.report is not None:
            self.report(message)
        else:
            self._node.get_logger().warning(message)

    def _refuse(self, reason: str) -> SetParametersResult:
        self._report(reason)
        return SetParametersResult(successful=False, reason=reason)

    def _applied(self, params: list[Parameter]) -> None:
        changed = {p.name: p.value for p in params if p.name in self.specs}
        for name in changed:
            self._cache[name] = self._read(name)
        if changed and self._on_change is not None:
            self._on_change(changed)


def markdown_table(specs: Iterable[ParamSpec]) -> str:
    """Render a schema as a Markdown table (name, type, default, read-only, description)."""
    rows = ['| name | default | read-only | description |', '|---|---|---|---|']
    for s in specs:
        rows.append(f'| `{s.name}` | `{s.default}` | {"yes" if s.read_only else "no"} '
                    f'| {s.describe()} |')
    return '\n'.join(rows)
