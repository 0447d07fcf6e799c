"""Declare the schema on a node with descriptors and ranges, and validate every value.

At start-up a value from a parameters file or `-p` that is out of range, of the wrong type,
fails the node's cross-field validator, or carries a name none of our nodes declares, raises
ParameterError naming the parameter and the reason: run_node logs it and exits with code 2,
so a rover never drives on a setting other than the one its operator wrote. At run time a
change is accepted only when every value passes its own range and the node's whole
configuration, rebuilt with the change, passes the core's validate(); otherwise the reason
is returned to the caller (ros2 param set prints it) and logged.
"""

from __future__ import annotations

import difflib
import functools
import importlib
import math
import sys
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from vineyard_nav.parameters import ParameterSpec

Validator = Callable[[dict[str, Any]], None]

# Parameters rclpy itself reads; a params file may set them for any node.
ROS_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})
ROS_PARAMETER_PREFIXES = ("qos_overrides.",)
INTEGER_LIMIT = 2**63 - 1


class ParameterError(ValueError):
    """A start-up parameter a node must not run with; the message names it and says why."""

    def __init__(self, node_name: str, reasons: Iterable[str]) -> None:
        self.node_name = node_name
        self.reasons = list(reasons)
        super().__init__(f"{node_name}: invalid parameters: " + "; ".join(self.reasons))


def _descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """The descriptor `ros2 param describe` shows: description, choices and range.

    A missing bound of a one-sided range is infinite (or the int64 limit), so every bounded
    parameter carries its range.
    """
    description = spec.description
    if spec.choices:
        description += f" One of: {', '.join(spec.choices)}."
    # Dynamic typing lets a YAML "1" reach a float parameter; our check coerces or rejects it.
    descriptor = ParameterDescriptor(
        description=description, read_only=spec.read_only, dynamic_typing=True
    )
    if spec.minimum is None and spec.maximum is None:
        return descriptor
    if isinstance(spec.default, float):
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if spec.minimum is None else float(spec.minimum),
            to_value=math.inf if spec.maximum is None else float(spec.maximum))]
    elif isinstance(spec.default, int) and not isinstance(spec.default, bool):
        descriptor.integer_range = [IntegerRange(
            from_value=-INTEGER_LIMIT if spec.minimum is None else math.ceil(spec.minimum),
            to_value=INTEGER_LIMIT if spec.maximum is None else math.floor(spec.maximum),
            step=1)]
    return descriptor


NAVIGATION_NODE_MODULES = (
    "vineyard_nav.nodes.row_detector", "vineyard_nav.nodes.nmpc_controller",
    "vineyard_nav.nodes.fallback_controller", "vineyard_nav.nodes.target_detector",
    "vineyard_nav.nodes.target_approach", "vineyard_nav.nodes.supervisor",
)


@functools.cache
def navigation_parameter_names() -> frozenset[str]:
    """Every name any navigation node declares: the `/**:` section of a config gives all
    of them every shared key, so such a key is not a typo on a node that ignores it."""
    names: set[str] = set()
    for module_name in NAVIGATION_NODE_MODULES:
        module = sys.modules.get(module_name) or importlib.import_module(module_name)
        names.update(spec.name for spec in module.SPECS)
    return frozenset(names)


def is_ros_parameter(name: str) -> bool:
    return name in ROS_PARAMETERS or name.startswith(ROS_PARAMETER_PREFIXES)


def unknown_parameter_reasons(given: Iterable[str], known: Iterable[str]) -> list[str]:
    """A reason, with the closest known name as a suggestion, for each unknown name."""
    known_names = sorted(set(known))
    reasons = []
    for name in sorted(set(given)):
        if name in known_names or is_ros_parameter(name):
            continue
        close = difflib.get_close_matches(name, known_names, n=1, cutoff=0.6)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        reasons.append(f"{name} is not a parameter of any vineyard_nav node{hint}")
    return reasons


class ParameterSet:
    """The declared values of one node, kept current and always valid.

    Raises ParameterError when the values the node starts with are not acceptable.
    """

    def __init__(self, node: Node, specs: Iterable[ParameterSpec],
                 validator: Validator | None = None,
                 known_names: Iterable[str] | None = None) -> None:
        self._node = node
        self._specs = {spec.name: spec for spec in specs}
        self._validator = validator
        self._listeners: list[Callable[[dict[str, Any]], None]] = []
        overrides = self._overrides()
        reasons = unknown_parameter_reasons(overrides, set(self._specs))
        if reasons:  # names other nodes may declare: only then import their schemas
            known = set(self._specs) | set(
                navigation_parameter_names() if known_names is None else known_names)
            reasons = unknown_parameter_reasons(overrides, known)
        reasons += [
            reason for name, value in overrides.items()
            if name in self._specs
            and (reason := self._specs[name].check(self._coerce(name, value))) is not None
        ]
        if reasons:
            raise ParameterError(node.get_name(), reasons)
        for spec in self._specs.values():
            try:
                node.declare_parameter(spec.name, spec.default, _descriptor(spec))
            except (InvalidParameterValueException, InvalidParameterTypeException) as error:
                raise ParameterError(node.get_name(), [str(error)]) from error
        self.values: dict[str, Any] = {
            name: self._coerce(name, node.get_parameter(name).value) for name in self._specs
        }
        reasons = self.reasons(self.values)
        if reasons:
            raise ParameterError(node.get_name(), reasons)
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._after_set)

    def _overrides(self) -> dict[str, Any]:
        """The values given to this node from parameters files, `-p` and
        parameter_overrides, which rclpy keeps until a parameter of that name is declared."""
        overrides = getattr(self._node, "_parameter_overrides", {})
        return {name: parameter.value for name, parameter in overrides.items()}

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
