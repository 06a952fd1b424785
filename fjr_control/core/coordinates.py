r"""Feedback-linearised coordinates, eqs. (7) and (8) of the report.

With z1 = x1 the chain is z1' = z2, z2' = z3, z3' = z4, z4' = f(x) + m u.
In the controller these are evaluated with the *nominal* parameters; the
mismatch with the true plant is part of what the FAT estimates absorb.

``coordinates_of`` and ``drift_of`` are the bare formulas: numpy ufuncs only,
so they also take complex or array arguments (the tests differentiate them
by complex step). ``linearising_coordinates`` and ``drift_term`` check x first.
``coordinates_and_drift`` is both on four floats, for the controller's step.

With friction in the nominal model (core/friction.py: phi(x2) = tau_1(x2) / I the
link's friction acceleration, tau_3(x4) the motor's friction torque) the coordinates
stay the link's angle, velocity, acceleration and jerk, so the chain of integrators is
exact on the plant with friction:

.. math::

    z_3 = -a \sin x_1 - k (x_1 - x_3) - \varphi(x_2) = x_2',\qquad
    z_4 = -a x_2 \cos x_1 - k (x_2 - x_4) - \varphi'(x_2) z_3 = z_3',

    f = a x_2^2 \sin x_1 - (a \cos x_1 + k) z_3 + k c (x_1 - x_3) - \frac{k}{J} \tau_3(x_4)
        - \varphi''(x_2) z_3^2 - \varphi'(x_2) z_4,\qquad m = \frac{k}{J} = \frac{K}{I J}

(a = M g L / I, k = K / I, c = K / J): z4' = f + m u differentiates z4 along x2' = z3 and
x4' = c (x1 - x3) + (u - tau_3) / J. The link's friction enters z3 and, through x2', z4 and
f; the motor's enters f only, through x4'. Without friction (``friction`` None or all zero)
these are the formulas above, computed as before.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fjr_control.core.friction import NominalFriction
from fjr_control.core.plant import PlantParameters, Vector
from fjr_control.core.validation import finite_vector


def coordinates_of(x: Any, params: PlantParameters, friction: NominalFriction | None = None) -> Any:
    """z(x) of eq. (7) without argument checks: [x1, x2, link acceleration, link jerk]."""
    x1, x2, x3, x4 = x
    a = params.gravity_term
    k = params.link_stiffness
    if friction is not None and friction.any:
        return np.array(_friction_terms(x, params, friction)[0])
    return np.array([x1, x2, -a * np.sin(x1) - k * (x1 - x3), -a * x2 * np.cos(x1) - k * (x2 - x4)])


def _friction_terms(x: Any, params: PlantParameters, friction: NominalFriction) -> tuple[list[Any], Any]:
    """(z, f) of the module docstring's formulas with friction (floats, arrays or complex numbers)."""
    x1, x2, x3, x4 = x
    a = params.gravity_term
    k = params.link_stiffness
    c = params.motor_stiffness
    sin1 = np.sin(x1)
    cos1 = np.cos(x1)
    phi, phi_1, phi_2 = friction.link_acceleration_terms(x2, params.link_inertia)
    z3 = -a * sin1 - k * (x1 - x3) - phi
    z4 = -a * x2 * cos1 - k * (x2 - x4) - phi_1 * z3
    motor = friction.motor_torque(x4) / params.rotor_inertia
    f = a * x2 * x2 * sin1 - (a * cos1 + k) * z3 + k * c * (x1 - x3) - k * motor - phi_2 * z3 * z3 - phi_1 * z4
    return [x1, x2, z3, z4], f


def drift_of(x: Any, params: PlantParameters, friction: NominalFriction | None = None) -> Any:
    """f(x) of eq. (8) without argument checks."""
    if friction is not None and friction.any:
        return _friction_terms(x, params, friction)[1]
    x1, x2, x3, _ = x
    a = params.gravity_term
    k_link = params.link_stiffness
    k_motor = params.motor_stiffness
    cos1 = np.cos(x1)
    return a * np.sin(x1) * (x2 * x2 + a * cos1 + k_link) + k_link * (x1 - x3) * (k_link + k_motor + a * cos1)


def coordinates_and_drift(
    x1: float,
    x2: float,
    x3: float,
    x4: float,
    *,
    gravity_term: float,
    link_stiffness: float,
    motor_stiffness: float,
    friction: tuple[NominalFriction, PlantParameters] | None = None,
) -> tuple[list[float], float]:
    """(z of (7), f of (8)) on floats, the same operations as ``coordinates_of`` and ``drift_of``.

    The constants are those of ``PlantParameters`` (a = M g L / I, K / I, K / J), which a caller
    computes once per configuration; sin and cos of x1 are taken once for both. ``friction``:
    the nominal friction and its model, when it has any (the module docstring's formulas).
    """
    if friction is not None:
        z_f, f_f = _friction_terms((x1, x2, x3, x4), friction[1], friction[0])
        return [float(v) for v in z_f], float(f_f)
    a = gravity_term
    k = link_stiffness
    sin1 = math.sin(x1)
    cos1 = math.cos(x1)
    z = [x1, x2, -a * sin1 - k * (x1 - x3), -a * x2 * cos1 - k * (x2 - x4)]
    f = a * sin1 * (x2 * x2 + a * cos1 + k) + k * (x1 - x3) * (k + motor_stiffness + a * cos1)
    return z, f


def linearising_coordinates(x: Vector, params: PlantParameters, friction: NominalFriction | None = None) -> Vector:
    """z(x) of eq. (7): link angle, velocity, acceleration and jerk (with the nominal friction, if any)."""
    return np.asarray(coordinates_of(finite_vector("x", x, 4), params, friction), dtype=np.float64)


def drift_term(x: Vector, params: PlantParameters, friction: NominalFriction | None = None) -> float:
    """f(x) of eq. (8), the drift of z4' = f(x) + m u (with the nominal friction, if any)."""
    return float(drift_of(finite_vector("x", x, 4), params, friction))


def input_gain(params: PlantParameters) -> float:
    """M = K / (I J) of eq. (8)."""
    return params.input_gain
