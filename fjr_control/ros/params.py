"""ROS parameters from the ParamSpecs of fjr_control.parameters (the rclpy side).

``declare_specs`` declares every spec with a ParameterDescriptor (description
with the unit, a range where the spec has one, read-only where asked) and
returns the values; ``merged`` is the batch an on-set-parameters callback
sees, laid over the current values. Neither checks a value: the node builds
its config objects from the values, which is the one check (core/spec.py), so
a batch with one bad value changes nothing.
"""

from __future__ import annotations

import array
import math
from collections.abc import Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from fjr_control.core.errors import InvalidArgumentError
from fjr_control.parameters import ParamSpec

_INT64_MAX = 2**63 - 1


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The descriptor of one spec; an open lower bound (> 0) is left to the spec's own check."""
    desc = ParameterDescriptor(description=spec.full_description, read_only=spec.read_only)
    constraints = ([f"one of: {', '.join(spec.choices)}"] if spec.choices else []) + [str(r) for r in spec.rules]
    if constraints:  # the rules across parameters too: ros2 param describe shows them
        desc.additional_constraints = "; ".join(constraints)
    if spec.low is not None and type(spec.default) is float:
        high = math.inf if spec.high is None else float(spec.high)
        desc.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=high, step=0.0)]
    elif spec.low is not None and type(spec.default) is int:
        high_int = _INT64_MAX if spec.high is None else int(spec.high)
        desc.integer_range = [IntegerRange(from_value=int(spec.low), to_value=high_int, step=1)]
    return desc


def plain(value: Any) -> Any:
    """A parameter value as the specs expect it (rclpy gives arrays as array.array)."""
    if isinstance(value, array.array):
        return value.tolist()
    return value


def declare_specs(node: Node, specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare each spec (overrides from --params-file / -p apply); return name -> value.

    Raises InvalidArgumentError with a one-line reason for a value of the wrong
    type or outside the descriptor's range, naming the parameter.
    """
    values: dict[str, Any] = {}
    for spec in specs:
        try:
            param = node.declare_parameter(spec.name, spec.default, descriptor(spec))
        except InvalidParameterTypeException as exc:
            raise InvalidArgumentError(f"parameter {spec.name} must be of type {_type_hint(spec)}") from exc
        except InvalidParameterValueException as exc:
            raise InvalidArgumentError(f"parameter {spec.name}: {exc}") from exc
        values[spec.name] = plain(param.value)
    return values


def _type_hint(spec: ParamSpec) -> str:
    """The spec's type, and how to write it where ROS reads another type from the text."""
    kind = type(spec.default)
    if kind is float:
        return "float (write floats with a decimal point, e.g. 700.0)"
    if kind is str:  # '1' reads as an integer: cpu_affinity 1 must be quoted
        return f"str (quote a value that reads as a number: -p \"{spec.name}:='1'\", or '1' in YAML)"
    return kind.__name__


def merged(specs: Mapping[str, ParamSpec], current: Mapping[str, Any], params: Iterable[Parameter]) -> dict[str, Any]:
    """``current`` with the batch laid over it (values unchecked: building the configs checks them).

    Parameters that are not ours (use_sim_time, ...) are left to their owners.
    """
    out = dict(current)
    for param in params:
        if param.name in specs:
            out[param.name] = plain(param.value)
    return out


def foreign_parameter_error(node: Node, params: Iterable[Parameter], specs: Mapping[str, ParamSpec]) -> str:
    """A reason to refuse a batch that names no parameter of this node, or '' if there is none.

    rclpy's own check lets an empty name through (it tests ``any()`` of the
    undeclared names, and '' is falsy) and would then declare it.
    """
    for param in params:
        if not param.name:
            return "a parameter name must not be empty"
        if param.name not in specs and not node.has_parameter(param.name):
            return f"parameter {param.name!r} is not declared on {node.get_name()}"
    return ""


def refused(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


def accepted() -> SetParametersResult:
    return SetParametersResult(successful=True)
