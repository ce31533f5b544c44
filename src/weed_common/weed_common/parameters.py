"""Declared parameters with descriptions, ranges and validation.

A node lists its parameters once as `Parameter` specs; `declare_parameters` declares
them with descriptors (so `ros2 param describe` and Foxglove show the text), checks
the values the node starts with, and refuses invalid changes at run time with a
message that names the parameter and the rule.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter as RclpyParameter

from weed_common.node_main import StartupError


class ParameterError(StartupError):
    """A parameter value a node cannot start with."""


@dataclass(frozen=True)
class Parameter:
    """One declared parameter: its name, default, what it means, and what is allowed."""

    name: str
    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: Sequence[Any] | None = None
    check: Callable[[Any], str | None] | None = field(default=None, compare=False)
    read_only: bool = False
    dynamic_typing: bool = False

    def problem(self, value: Any) -> str | None:
        """Why `value` is not allowed, or None when it is."""
        if self.choices is not None and value not in self.choices:
            return f'{self.name}={value!r} is not one of {list(self.choices)}'
        if self.minimum is not None and value < self.minimum:
            return f'{self.name}={value!r} is below its minimum {self.minimum}'
        if self.maximum is not None and value > self.maximum:
            return f'{self.name}={value!r} is above its maximum {self.maximum}'
        if self.check is not None:
            return self.check(value)
        return None

    def descriptor(self) -> ParameterDescriptor:
        text = self.description
        if self.choices is not None:
            text += f' One of: {", ".join(map(str, self.choices))}.'
        descriptor = ParameterDescriptor(
            description=text, read_only=self.read_only, dynamic_typing=self.dynamic_typing
        )
        if self.minimum is not None and self.maximum is not None and not isinstance(self.default, bool):
            if isinstance(self.default, int):
                descriptor.integer_range = [IntegerRange(from_value=int(self.minimum), to_value=int(self.maximum))]
            elif isinstance(self.default, float):
                descriptor.floating_point_range = [
                    FloatingPointRange(from_value=float(self.minimum), to_value=float(self.maximum))
                ]
        return descriptor


def declare_parameters(node: Node, specs: Sequence[Parameter]) -> dict[str, Any]:
    """Declare `specs` on `node`, validate the starting values, return them by name.

    Raises ParameterError naming every invalid starting value.
    """
    by_name = {spec.name: spec for spec in specs}
    values: dict[str, Any] = {}
    problems = []
    for spec in specs:
        try:
            value = node.declare_parameter(spec.name, spec.default, spec.descriptor()).value
        except InvalidParameterValueException as exc:  # rclpy enforces the descriptor's range itself
            problems.append(str(exc))
            continue
        values[spec.name] = value
        problem = spec.problem(value)
        if problem:
            problems.append(problem)
    if problems:
        raise ParameterError('invalid parameter(s): ' + '; '.join(problems))

    def refuse_invalid(changes: list[RclpyParameter]) -> SetParametersResult:
        for change in changes:
            spec = by_name.get(change.name)
            problem = spec.problem(change.value) if spec else None
            if problem:
                node.get_logger().error(f'refused parameter change: {problem}')
                return SetParametersResult(successful=False, reason=problem)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(refuse_invalid)
    return values
