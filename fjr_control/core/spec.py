"""The one table of parameters: each config field declares its ROS name, unit, range and meaning.

A config dataclass of the core (ControllerConfig, PlantParameters,
RigConfig, and the nodes' own settings) declares every field with
:func:`param`, which stores a :class:`ParamSpec` in the field's metadata.
Everything else is derived from those fields: the ROS parameters and their
ParameterDescriptors (fjr_control/ros/params.py), the tables of doc/parameters.md
(fjr_control/parameter_docs.py), the scenario files' meaning, and the one
check of each value (:func:`check_fields`, run by the dataclass's
``__post_init__``). No rclpy here.

A rule that ties a field to another field of the same dataclass is declared
on the field too (:func:`above`, :func:`needs`), so the tables show it and
:func:`check_fields` checks it after every field's own range. The objects the
core builds from a checked config (the basis, the law's parts) do not check
those values again.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from fjr_control.core.errors import InvalidArgumentError

SPEC = "fjr_spec"  # the metadata key of a field's ParamSpec
POSITIVE = "> 0"  # the requirement of ``needs`` that the other field be positive


@dataclass(frozen=True)
class Rule:
    """A rule across two fields of one config dataclass, checked after each field's own range.

    ``kind`` ``above``: the value must be > the field ``other``'s value.
    ``kind`` ``needs``: while the value is > 0, ``other`` must be ``requirement``
    (a choice, or ``> 0``). ``other_name`` is the other field's ROS name
    (filled in by :func:`field_specs`); ``str(rule)`` is its text in the tables.
    """

    kind: str
    other: str  # the other field's name in the dataclass
    requirement: str = ""
    other_name: str = ""

    def __str__(self) -> str:
        other = self.other_name or self.other
        if self.kind == "above":
            return f"> {other}"
        return f"> 0 needs {other} {self.requirement}"

    def check(self, name: str, value: Any, other_value: Any) -> None:
        """Raise InvalidArgumentError with a one-line reason if ``value`` of ``name`` breaks the rule."""
        other = self.other_name or self.other
        if self.kind == "above":
            if not value > other_value:
                raise InvalidArgumentError(f"{name} must be > {other} ({other_value:g}), got {value:g}")
            return
        if value > 0 and not _meets(other_value, self.requirement):
            raise InvalidArgumentError(f"{name} > 0 needs {other} {self.requirement}, got {other} {other_value!r}")


def _meets(value: Any, requirement: str) -> bool:
    return bool(value > 0) if requirement == POSITIVE else bool(value == requirement)


def above(other: str) -> Rule:
    """The field must be > the field ``other`` of the same dataclass."""
    return Rule("above", other)


def needs(other: str, requirement: str) -> Rule:
    """While the field is > 0, the field ``other`` must be ``requirement`` (a choice, or POSITIVE)."""
    return Rule("needs", other, requirement)


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: its ROS name, default (which fixes its type), unit and range."""

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None  # inclusive unless low_open
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] = ()
    read_only: bool = False
    rules: tuple[Rule, ...] = ()  # rules across fields, checked by check_fields

    @property
    def full_description(self) -> str:
        text = self.description
        if self.unit:
            text += f" [{self.unit}]"
        if self.choices:
            text += f" (one of: {', '.join(self.choices)})"
        elif self.low is not None:
            text += (
                f" ({'>' if self.low_open else '>='} {self.low:g}"
                + (f", <= {self.high:g}" if self.high is not None else "")
                + ")"
            )
        return text

    def check(self, value: Any) -> Any:
        """Return the value if it fits this spec; raise InvalidArgumentError with a reason otherwise."""
        expected = type(self.default)
        if isinstance(value, np.generic):
            value = value.item()  # numpy scalars from array code are their Python values
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if expected is list:
            return self._check_list(value)
        if type(value) is not expected:
            raise InvalidArgumentError(f"{self.name} must be of type {expected.__name__}, got {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise InvalidArgumentError(f"{self.name} must be finite, got {value}")
        if self.choices and value not in self.choices:
            raise InvalidArgumentError(f"{self.name} must be one of {', '.join(self.choices)}, got {value!r}")
        if self.low is not None and isinstance(value, (int, float)):
            self._check_range(value)
        return value

    def _check_list(self, value: Any) -> list[float]:
        if not isinstance(value, (list, tuple)) or len(value) != len(self.default):
            raise InvalidArgumentError(f"{self.name} must be a list of {len(self.default)} numbers, got {value!r}")
        try:
            items = [float(v) for v in value]
        except (TypeError, ValueError) as exc:
            raise InvalidArgumentError(f"{self.name} must be a list of numbers, got {value!r}") from exc
        if not all(math.isfinite(v) for v in items):
            raise InvalidArgumentError(f"{self.name} must be finite, got {items!r}")
        return items

    def _check_range(self, value: float) -> None:
        assert self.low is not None
        if value < self.low or (self.low_open and value == self.low):
            relation = ">" if self.low_open else ">="
            raise InvalidArgumentError(f"{self.name} must be {relation} {self.low:g}, got {value}")
        if self.high is not None and value > self.high:
            raise InvalidArgumentError(f"{self.name} must be <= {self.high:g}, got {value}")


def param(
    default: Any,
    description: str,
    unit: str = "",
    *,
    name: str | None = None,
    low: float | None = None,
    high: float | None = None,
    positive: bool = False,
    choices: tuple[str, ...] = (),
    read_only: bool = False,
    rules: tuple[Rule, ...] = (),
) -> Any:
    """A dataclass field whose metadata holds its ParamSpec (``name``: the ROS name, if not the field's).

    ``positive``: > 0 (an open lower bound at 0); ``low``: >= low; ``rules``: rules
    across fields (:func:`above`, :func:`needs`).
    """
    spec = ParamSpec(
        name or "",
        list(default) if isinstance(default, tuple) else default,  # a ROS array parameter
        description,
        unit,
        low=0.0 if positive else low,
        high=high,
        low_open=positive,
        choices=choices,
        read_only=read_only,
        rules=rules,
    )
    return dataclasses.field(default=default, metadata={SPEC: spec})


def field_specs(cls: type) -> tuple[tuple[str, ParamSpec], ...]:
    """(field name, spec with its ROS name) of every spec'd field of a dataclass, in order.

    The specs' rules name the other fields by their ROS names too.
    """
    declared = [(item.name, item.metadata[SPEC]) for item in dataclasses.fields(cls) if SPEC in item.metadata]
    ros_names = {field_name: spec.name or field_name for field_name, spec in declared}
    out = []
    for field_name, spec in declared:
        rules = tuple(dataclasses.replace(rule, other_name=ros_names[rule.other]) for rule in spec.rules)
        out.append((field_name, dataclasses.replace(spec, name=ros_names[field_name], rules=rules)))
    return tuple(out)


def specs(cls: type, **read_only: bool) -> tuple[ParamSpec, ...]:
    """The ROS parameters of a config class (``read_only``: name -> True to freeze one)."""
    return tuple(
        dataclasses.replace(spec, read_only=read_only.get(spec.name, spec.read_only)) for _, spec in field_specs(cls)
    )


def check_fields(obj: Any) -> None:
    """The one check of every spec'd field of a frozen dataclass instance (values normalised in place).

    Each field's own range first, then the rules across fields on the checked values.
    """
    checked = field_specs(type(obj))
    for field_name, spec in checked:
        value = spec.check(getattr(obj, field_name))
        object.__setattr__(obj, field_name, tuple(value) if isinstance(value, list) else value)
    for field_name, spec in checked:
        for rule in spec.rules:
            rule.check(spec.name, getattr(obj, field_name), getattr(obj, rule.other))


def check_value(cls: type, field_name: str, value: Any) -> Any:
    """``value`` checked against the range of the field ``field_name`` of ``cls`` (a public class's boundary)."""
    for name, spec in field_specs(cls):
        if name == field_name:
            return spec.check(value)
    raise InvalidArgumentError(f"{cls.__name__} has no parameter field {field_name!r}")


def from_values(cls: type, values: Mapping[str, Any], **extra: Any) -> Any:
    """An instance of ``cls`` from ROS-named values (missing ones take their defaults)."""
    kwargs = {field_name: values[spec.name] for field_name, spec in field_specs(cls) if spec.name in values}
    return cls(**kwargs, **extra)
