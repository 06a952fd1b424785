"""Argument checks shared by the core: one clear message per bad value."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fjr_control.core.errors import InvalidArgumentError


def finite_scalar(name: str, value: Any) -> float:
    """Return ``value`` as a float, refusing non-numbers and NaN/inf."""
    if isinstance(value, bool):
        raise InvalidArgumentError(f"{name} must be a number, got a bool")
    try:
        result = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidArgumentError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(result):
        raise InvalidArgumentError(f"{name} must be finite, got {result}")
    return result


def positive(name: str, value: Any) -> float:
    """Return a finite float > 0."""
    result = finite_scalar(name, value)
    if result <= 0.0:
        raise InvalidArgumentError(f"{name} must be > 0, got {result}")
    return result


def non_negative(name: str, value: Any) -> float:
    """Return a finite float >= 0."""
    result = finite_scalar(name, value)
    if result < 0.0:
        raise InvalidArgumentError(f"{name} must be >= 0, got {result}")
    return result


def positive_int(name: str, value: Any) -> int:
    """Return an int >= 1 (bools and floats with a fraction are refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InvalidArgumentError(f"{name} must be an integer, got {value!r}")
    if value < 1:
        raise InvalidArgumentError(f"{name} must be >= 1, got {value}")
    return int(value)


def finite_vector(name: str, value: Any, size: int) -> NDArray[np.float64]:
    """Return a float64 copy of shape (size,), refusing other shapes and NaN/inf."""
    array = _float64_vector(name, value, size)
    # A state or error vector is checked every control step: for a few numbers the builtins are 5x faster.
    finite = all(map(math.isfinite, array.tolist())) if size <= 16 else bool(np.isfinite(array).all())
    if not finite:
        raise InvalidArgumentError(f"{name} must be finite, got {array.tolist()}")
    return array


def finite_vector_values(name: str, value: Any, size: int) -> tuple[NDArray[np.float64], list[float]]:
    """``finite_vector`` of a few numbers, and those numbers as floats (a state's check reads both)."""
    array = _float64_vector(name, value, size)
    values: list[float] = array.tolist()
    if not all(map(math.isfinite, values)):
        raise InvalidArgumentError(f"{name} must be finite, got {values}")
    return array, values


def _float64_vector(name: str, value: Any, size: int) -> NDArray[np.float64]:
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidArgumentError(f"{name} must be {size} numbers, got {value!r}") from exc
    if array.shape != (size,):
        raise InvalidArgumentError(f"{name} must have shape ({size},), got {array.shape}")
    return array


def choice(name: str, value: Any, options: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of ``options``."""
    if value not in options:
        raise InvalidArgumentError(f"{name} must be one of {', '.join(options)}, got {value!r}")
    return str(value)
