"""Declare and validate a node's parameters on the node, from its schema.

A schema is a list of :class:`~..interface.param_schema.ParamSpec` entries
(schemas). This module declares them with full descriptors (description with
unit and range, read-only flag, scalar ranges) and validates the start-up values and
every run-time change with a reason that names the parameter.
"""

from __future__ import annotations

import math
import sys
from typing import Any, Callable, Iterable, Sequence

from rcl_interfaces.msg import (
    FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..interface.param_files import shared_names, unknown_name_reason
from ..interface.param_schema import ConfigurationError, ParamSpec

# The command line rclpy was initialised with (ros_main.run sets it; sys.argv otherwise).
_command_line: list[str] | None = None


def set_command_line(argv: Sequence[str] | None) -> None:
    """Record the command line rclpy is initialised with, for the unknown-name check."""
    global _command_line
    _command_line = None if argv is None else list(argv)


# rcl_interfaces ParameterType -> the kind of interface.param_schema
_KINDS = {
    ParameterType.PARAMETER_NOT_SET: 'not_set', ParameterType.PARAMETER_BOOL: 'bool',
    ParameterType.PARAMETER_INTEGER: 'integer', ParameterType.PARAMETER_DOUBLE: 'double',
    ParameterType.PARAMETER_STRING: 'string',
    ParameterType.PARAMETER_BYTE_ARRAY: 'byte_array',
    ParameterType.PARAMETER_BOOL_ARRAY: 'bool_array',
    ParameterType.PARAMETER_INTEGER_ARRAY: 'integer_array',
    ParameterType.PARAMETER_DOUBLE_ARRAY: 'double_array',
    ParameterType.PARAMETER_STRING_ARRAY: 'string_array',
}
_TYPES = {kind: param_type for param_type, kind in _KINDS.items()}


def validate_type(spec: ParamSpec, param_type: int) -> str | None:
    """Return why a value of rcl_interfaces type ``param_type`` is not ``spec``'s."""
    return spec.validate_kind(_KINDS.get(param_type, str(param_type)))


def has_range_descriptor(spec: ParamSpec) -> bool:
    """Whether the descriptor of ``spec`` carries a range (which rclpy then enforces)."""
    if spec.low is None or spec.high is None:
        return False
    if spec.kind == 'double':
        return math.isfinite(spec.high)
    return spec.kind == 'integer'


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """Build a ParameterDescriptor; scalar ranges are also enforced by rclpy itself."""
    # dynamic_typing: the type is checked here (validate_type), so that a value of the
    # wrong type gets a reason that names the parameter and reaches /diagnostics.
    desc = ParameterDescriptor(
        name=spec.name, type=_TYPES[spec.kind], description=spec.describe(),
        read_only=spec.read_only, dynamic_typing=True)
    if spec.choices:
        desc.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    if has_range_descriptor(spec):
        if spec.kind == 'double':
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
        else:
            desc.integer_range = [IntegerRange(
                from_value=int(spec.low), to_value=int(spec.high), step=1)]
    return desc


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
                node.declare_parameter(spec.name, spec.default, descriptor(spec))
            except Exception as exc:  # rclpy raises several types for bad overrides
                errors.append(f'{spec.name}: {exc}')
                continue
            declared = node.get_parameter(spec.name)
            reason = validate_type(spec, declared.type_.value) or spec.validate(declared.value)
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
        if self.specs[name].kind == 'double_array':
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
            reason = validate_type(spec, p.type_.value) or spec.validate(p.value)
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
            elif validate_type(spec, p.type_.value) is None and has_range_descriptor(spec):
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
