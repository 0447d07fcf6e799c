"""The parameter schema's machinery: a setting's default, description and range, written once.

A core config dataclass declares each field with `setting(default, description, minimum=...,
maximum=...)`; a node adds its own ParameterSpecs. From that one declaration come the ROS
parameter descriptors (ranges that `ros2 param describe` shows), the start-up and run-time
validation (`check_settings`, called by every config's validate()), and the README's
parameter table (`vineyard-nav params --markdown`). It sits at the bottom of the core, with
no import of the package, so every config can use it; the parameter groups the nodes share
(robot limits, motion, camera mount) are in vineyard_nav.parameters, the ROS side in
vineyard_nav.ros.parameters.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields, replace
from enum import Enum
from typing import Any

ParameterValue = bool | int | float | str | list


@dataclass(frozen=True, slots=True)
class ParameterSpec:
    """One declared parameter. A range or choices make bad values fail with a reason."""

    name: str
    default: ParameterValue
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] = field(default=())
    read_only: bool = False

    def check(self, value: Any) -> str | None:
        """The reason a value is unacceptable, or None when it is fine."""
        expected = type(self.default)
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, expected) or (expected is int and isinstance(value, bool)):
            return f"{self.name} must be a {expected.__name__}, got {type(value).__name__}"
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name} must be finite, got {value}"
        if self.minimum is not None and value < self.minimum:
            return f"{self.name} must be >= {self.minimum}, got {value}"
        if self.maximum is not None and value > self.maximum:
            return f"{self.name} must be <= {self.maximum}, got {value}"
        if self.choices and value not in self.choices:
            return f"{self.name} must be one of {', '.join(self.choices)}, got '{value}'"
        return None


def setting(default: Any, description: str, *, minimum: float | None = None,
            maximum: float | None = None, choices: Iterable[str] = ()) -> Any:
    """A config dataclass field with its documentation and range: the one place the ROS
    descriptor, the validation and the README table read it from. Enum defaults take their
    choices from the enum."""
    return field(default=default, metadata={
        "description": description, "minimum": minimum, "maximum": maximum,
        "choices": tuple(choices)})


def field_spec(item: Any, default: Any, prefix: str = "") -> ParameterSpec | None:
    """The ParameterSpec of one dataclass field declared with setting(), or None."""
    if "description" not in item.metadata:
        return None
    choices = tuple(item.metadata.get("choices", ()))
    if isinstance(default, Enum):
        choices = choices or tuple(str(member.value) for member in type(default))
        default = str(default.value)
    return ParameterSpec(prefix + item.name, default, item.metadata["description"],
                         item.metadata.get("minimum"), item.metadata.get("maximum"), choices)


def check_settings(config: Any) -> None:
    """Raise ValueError naming the first field of a config dataclass outside its setting():
    wrong type, not finite, out of range or not one of its choices."""
    for item in fields(config):
        value = getattr(config, item.name)
        spec = field_spec(item, item.default)
        if spec is None:
            continue
        if isinstance(value, Enum):
            value = str(value.value)
        reason = spec.check(value)
        if reason is not None:
            raise ValueError(reason)


def undescribed_fields(config_type: type) -> list[str]:
    """Names of the declarable fields of a config dataclass without a setting() description
    (there should be none: dataclass_specs refuses them)."""
    instance = config_type()
    return [item.name for item in fields(config_type)
            if not item.name.startswith("_") and "description" not in item.metadata
            and _scalar_default(getattr(instance, item.name)) is not None]


def defaults(specs: Iterable[ParameterSpec]) -> dict[str, ParameterValue]:
    return {spec.name: spec.default for spec in specs}


def check_all(specs: Iterable[ParameterSpec], values: Mapping[str, Any]) -> list[str]:
    """Every reason the given values are unacceptable (unknown names are ignored)."""
    by_name = {spec.name: spec for spec in specs}
    reasons = []
    for name, value in values.items():
        spec = by_name.get(name)
        if spec is not None and (reason := spec.check(value)) is not None:
            reasons.append(reason)
    return reasons


def spec_names(specs: Iterable[ParameterSpec]) -> set[str]:
    return {spec.name for spec in specs}


def _scalar_default(value: Any) -> tuple[ParameterValue, tuple[str, ...]] | None:
    """A ROS-declarable form of a config default, with its choices for enums."""
    if isinstance(value, Enum):
        return str(value.value), tuple(str(member.value) for member in type(value))
    if isinstance(value, bool | int | float | str):
        return value, ()
    return None


def dataclass_specs(config_type: type, prefix: str = "", skip: Iterable[str] = ()
                    ) -> tuple[ParameterSpec, ...]:
    """Parameters mirroring a core config dataclass, so the schema never drifts from it.

    Every declarable field (bool, int, float, str or enum) must be declared with setting():
    its description and range are the parameter's. A declarable field without one is a
    TypeError, so an undocumented setting cannot reach a node.
    """
    instance = config_type()
    skipped = set(skip)
    specs = []
    for item in fields(config_type):
        if item.name in skipped or item.name.startswith("_"):
            continue
        default = getattr(instance, item.name)
        if _scalar_default(default) is None:
            continue
        spec = field_spec(item, default, prefix)
        if spec is None:
            raise TypeError(f"{config_type.__name__}.{item.name} is a declarable setting "
                            "without a description: declare it with setting()")
        specs.append(spec)
    return tuple(specs)


def build_config(config_type: type, values: Mapping[str, Any], prefix: str = "",
                 overrides: Mapping[str, Any] | None = None) -> Any:
    """The config dataclass from parameter values (enums and floats restored), validated."""
    instance = config_type()
    changes: dict[str, Any] = {}
    for item in fields(config_type):
        key = prefix + item.name
        if overrides and item.name in overrides:
            changes[item.name] = overrides[item.name]
            continue
        if key not in values:
            continue
        current = getattr(instance, item.name)
        value = values[key]
        if isinstance(current, Enum):
            value = type(current)(value)
        elif isinstance(current, float) and not isinstance(value, bool):
            value = float(value)
        changes[item.name] = value
    config = replace(instance, **changes)
    validate = getattr(config, "validate", None)
    if validate is not None:
        validate()
    return config
