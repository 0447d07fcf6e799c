"""Declare the schema on a node with descriptors and ranges, and validate runtime changes.

A change is accepted only when every value passes its own range and the node's whole
configuration, rebuilt with the change, passes the core's validate(); otherwise the
reason is returned to the caller (ros2 param set prints it) and logged.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from vineyard_nav.parameters import ParameterSpec

Validator = Callable[[dict[str, Any]], None]


def _descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    description = spec.description
    if spec.choices:
        description += f" One of: {', '.join(spec.choices)}."
    # Dynamic typing lets a YAML "1" reach a float parameter; our check coerces or rejects it.
    descriptor = ParameterDescriptor(
        description=description, read_only=spec.read_only, dynamic_typing=True
    )
    if isinstance(spec.default, float) and spec.minimum is not None and spec.maximum is not None:
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=float(spec.minimum), to_value=float(spec.maximum))
        ]
    elif (isinstance(spec.default, int) and not isinstance(spec.default, bool)
          and spec.minimum is not None and spec.maximum is not None):
        descriptor.integer_range = [
            IntegerRange(from_value=int(spec.minimum), to_value=int(spec.maximum), step=1)
        ]
    return descriptor


class ParameterSet:
    """The declared values of one node, kept current and always valid."""

    def __init__(self, node: Node, specs: Iterable[ParameterSpec],
                 validator: Validator | None = None) -> None:
        self._node = node
        self._specs = {spec.name: spec for spec in specs}
        self._validator = validator
        self._listeners: list[Callable[[dict[str, Any]], None]] = []
        for spec in self._specs.values():
            # Ranges are checked by our own callback with a clear reason, not by rcl,
            # so a bad value in a parameters file is reported rather than fatal.
            descriptor = _descriptor(spec)
            descriptor.floating_point_range = []
            descriptor.integer_range = []
            node.declare_parameter(spec.name, spec.default, descriptor)
        self.values: dict[str, Any] = {
            name: self._coerce(name, node.get_parameter(name).value) for name in self._specs
        }
        reasons = self.reasons(self.values)
        if reasons:
            node.get_logger().error(
                "invalid parameters at start-up, using defaults for them: " + "; ".join(reasons))
            for spec in self._specs.values():
                if spec.check(self.values[spec.name]) is not None:
                    self.values[spec.name] = spec.default
            if self.reasons(self.values):
                self.values = {name: spec.default for name, spec in self._specs.items()}
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._after_set)

    def _coerce(self, name: str, value: Any) -> Any:
        if isinstance(self._specs[name].default, float) and type(value) is int:
            return float(value)
        return value

    def reasons(self, values: Mapping[str, Any]) -> list[str]:
        reasons = [
            reason for name, value in values.items()
            if name in self._specs and (reason := self._specs[name].check(value)) is not None
        ]
        if not reasons and self._validator is not None:
            try:
                self._validator(dict(values))
            except (ValueError, TypeError) as error:
                reasons.append(str(error))
        return reasons

    def on_change(self, listener: Callable[[dict[str, Any]], None]) -> None:
        self._listeners.append(listener)

    def _on_set(self, parameters: list[Parameter]) -> SetParametersResult:
        candidate = dict(self.values)
        for parameter in parameters:
            if parameter.name in self._specs:
                candidate[parameter.name] = self._coerce(parameter.name, parameter.value)
        reasons = self.reasons(candidate)
        if reasons:
            reason = "; ".join(reasons)
            self._node.get_logger().warning(f"rejected parameter change: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _after_set(self, parameters: list[Parameter]) -> None:
        changed = {
            p.name: self._coerce(p.name, p.value) for p in parameters if p.name in self._specs
        }
        if not changed:
            return
        self.values.update(changed)
        self._node.get_logger().info(f"parameters changed: {changed}")
        for listener in self._listeners:
            listener(dict(self.values))
