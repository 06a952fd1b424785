"""The one table of parameters: each config field declares its ROS name, unit, range and meaning.

A config dataclass of the core (ControllerConfig, PlantParameters,
RigConfig, and the nodes' own settings) declares every field with
:func:`param`, which stores a :class:`ParamSpec` in the field's metadata.
Everything else is derived from those fields: the ROS parameters and their
ParameterDescriptors (fjr_control/ros/params.py), the tables of doc/parameters.md
(fjr_control/parameter_docs.py), the scenario files' meaning, and the one
check of each value (:func:`check_fields`, run by the dataclass's
``__post_init__``). No rclpy here.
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
            if not isinstance(value, (list, tuple)) or len(value) != len(self.default):
                raise InvalidArgumentError(f"{self.name} must be a list of {len(self.default)} numbers, got {value!r}")
            try:
                items = [float(v) for v in value]
            except (TypeError, ValueError) as exc:
                raise InvalidArgumentError(f"{self.name} must be a list of numbers, got {value!r}") from exc
            if not all(math.isfinite(v) for v in items):
                raise InvalidArgumentError(f"{self.name} must be finite, got {items!r}")
            return items
        if type(value) is not expected:
            raise InvalidArgumentError(f"{self.name} must be of type {expected.__name__}, got {value!r}")
        if isinstance(value, float) and not math.isfinite(value):
            raise InvalidArgumentError(f"{self.name} must be finite, got {value}")
        if self.choices and value not in self.choices:
            raise InvalidArgumentError(f"{self.name} must be one of {', '.join(self.choices)}, got {value!r}")
        if self.low is not None and isinstance(value, (int, float)):
            if value < self.low or (self.low_open and value == self.low):
                raise InvalidArgumentError(
                    f"{self.name} must be {'>' if self.low_open else '>='} {self.low:g}, got {value}"
                )
            if self.high is not None and value > self.high:
                raise InvalidArgumentError(f"{self.name} must be <= {self.high:g}, got {value}")
        return value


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
) -> Any:
    """A dataclass field whose metadata holds its ParamSpec (``name``: the ROS name, if not the field's).

    ``positive``: > 0 (an open lower bound at 0); ``low``: >= low.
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
    )
    return dataclasses.field(default=default, metadata={SPEC: spec})


def field_specs(cls: type) -> tuple[tuple[str, ParamSpec], ...]:
    """(field name, spec with its ROS name) of every spec'd field of a dataclass, in order."""
    out = []
    for item in dataclasses.fields(cls):
        spec = item.metadata.get(SPEC)
        if spec is not None:
            out.append((item.name, dataclasses.replace(spec, name=spec.name or item.name)))
    return tuple(out)


def specs(cls: type, **read_only: bool) -> tuple[ParamSpec, ...]:
    """The ROS parameters of a config class (``read_only``: name -> True to freeze one)."""
    return tuple(
        dataclasses.replace(spec, read_only=read_only.get(spec.name, spec.read_only)) for _, spec in field_specs(cls)
    )


def check_fields(obj: Any) -> None:
    """The one check of every spec'd field of a frozen dataclass instance (values normalised in place)."""
    for field_name, spec in field_specs(type(obj)):
        value = spec.check(getattr(obj, field_name))
        object.__setattr__(obj, field_name, tuple(value) if isinstance(value, list) else value)


def from_values(cls: type, values: Mapping[str, Any], **extra: Any) -> Any:
    """An instance of ``cls`` from ROS-named values (missing ones take their defaults)."""
    kwargs = {field_name: values[spec.name] for field_name, spec in field_specs(cls) if spec.name in values}
    return cls(**kwargs, **extra)
