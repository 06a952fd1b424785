"""Feedback-linearised coordinates, eqs. (7) and (8) of the report.

With z1 = x1 the chain is z1' = z2, z2' = z3, z3' = z4, z4' = f(x) + m u.
In the controller these are evaluated with the *nominal* parameters; the
mismatch with the true plant is part of what the FAT estimates absorb.

``coordinates_of`` and ``drift_of`` are the bare formulas: numpy ufuncs only,
so they also take complex or array arguments (the tests differentiate them
by complex step). ``linearising_coordinates`` and ``drift_term`` check x first.
``coordinates_and_drift`` is both on four floats, for the controller's step.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fjr_control.core.plant import PlantParameters, Vector
from fjr_control.core.validation import finite_vector


def coordinates_of(x: Any, params: PlantParameters) -> Any:
    """z(x) of eq. (7) without argument checks: [x1, x2, link acceleration, link jerk]."""
    x1, x2, x3, x4 = x
    a = params.gravity_term
    k = params.link_stiffness
    return np.array([x1, x2, -a * np.sin(x1) - k * (x1 - x3), -a * x2 * np.cos(x1) - k * (x2 - x4)])


def drift_of(x: Any, params: PlantParameters) -> Any:
    """f(x) of eq. (8) without argument checks."""
    x1, x2, x3, _ = x
    a = params.gravity_term
    k_link = params.link_stiffness
    k_motor = params.motor_stiffness
    cos1 = np.cos(x1)
    return a * np.sin(x1) * (x2 * x2 + a * cos1 + k_link) + k_link * (x1 - x3) * (k_link + k_motor + a * cos1)


def coordinates_and_drift(
    x1: float, x2: float, x3: float, x4: float, *, gravity_term: float, link_stiffness: float, motor_stiffness: float
) -> tuple[list[float], float]:
    """(z of (7), f of (8)) on floats, the same operations as ``coordinates_of`` and ``drift_of``.

    The constants are those of ``PlantParameters`` (a = M g L / I, K / I, K / J), which a caller
    computes once per configuration; sin and cos of x1 are taken once for both.
    """
    a = gravity_term
    k = link_stiffness
    sin1 = math.sin(x1)
    cos1 = math.cos(x1)
    z = [x1, x2, -a * sin1 - k * (x1 - x3), -a * x2 * cos1 - k * (x2 - x4)]
    f = a * sin1 * (x2 * x2 + a * cos1 + k) + k * (x1 - x3) * (k + motor_stiffness + a * cos1)
    return z, f


def linearising_coordinates(x: Vector, params: PlantParameters) -> Vector:
    """z(x) of eq. (7): link angle, velocity, acceleration and jerk."""
    return np.asarray(coordinates_of(finite_vector("x", x, 4), params), dtype=np.float64)


def drift_term(x: Vector, params: PlantParameters) -> float:
    """f(x) of eq. (8), the drift of z4' = f(x) + m u."""
    return float(drift_of(finite_vector("x", x, 4), params))


def input_gain(params: PlantParameters) -> float:
    """M = K / (I J) of eq. (8)."""
    return params.input_gain
