"""The flexible-joint plant, eq. (5) of the report, and its integrator.

State x = [x1, x2, x3, x4]: link angle (rad), link velocity (rad/s), motor
angle on the link side of the gear (rad), motor velocity (rad/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from fjr_control.core.validation import finite_scalar, finite_vector, non_negative, positive, positive_int

Vector = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True)
class PlantParameters:
    """Physical parameters of the rig (SI units); defaults are the report's (section 4)."""

    mass: float = 0.2  # M, kg
    com_length: float = 0.02  # L, m (centre of mass)
    link_inertia: float = 1.35e-4  # I, kg m^2
    stiffness: float = 7.47  # K, N m/rad
    rotor_inertia: float = 2.16e-3  # J, kg m^2
    gravity: float = 9.81  # g, m/s^2

    def __post_init__(self) -> None:
        for item in fields(self):
            object.__setattr__(self, item.name, positive(item.name, getattr(self, item.name)))

    @property
    def gravity_term(self) -> float:
        """M g L / I, s^-2."""
        return self.mass * self.gravity * self.com_length / self.link_inertia

    @property
    def link_stiffness(self) -> float:
        """K / I, s^-2."""
        return self.stiffness / self.link_inertia

    @property
    def motor_stiffness(self) -> float:
        """K / J, s^-2."""
        return self.stiffness / self.rotor_inertia

    @property
    def input_gain(self) -> float:
        """M = K / (I J) of eq. (8), 1/(kg m^2 s^2 ...) so that z4' = f + m u."""
        return self.stiffness / (self.link_inertia * self.rotor_inertia)

    def scaled(self, **factors: float) -> PlantParameters:
        """Return a copy with the named parameters multiplied by the given factors."""
        values = {item.name: getattr(self, item.name) for item in fields(self)}
        for name, factor in factors.items():
            if name not in values:
                raise KeyError(name)
            values[name] *= finite_scalar(name, factor)
        return PlantParameters(**values)


def vector_field(x: Vector, u: float, params: PlantParameters) -> Vector:
    """Right-hand side of eq. (5): x' = F(x, u)."""
    x1, x2, x3, x4 = x
    spring = x1 - x3
    return np.array(
        [
            x2,
            -params.gravity_term * math.sin(x1) - params.link_stiffness * spring,
            x4,
            params.motor_stiffness * spring + u / params.rotor_inertia,
        ]
    )


def rk4_step(x: Vector, u: float, h: float, params: PlantParameters) -> Vector:
    """One classical Runge-Kutta step of eq. (5) with the torque u held constant."""
    k1 = vector_field(x, u, params)
    k2 = vector_field(x + 0.5 * h * k1, u, params)
    k3 = vector_field(x + 0.5 * h * k2, u, params)
    k4 = vector_field(x + h * k3, u, params)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class PlantIntegrator:
    """Advances eq. (5) by one control period under a zero-order-hold torque.

    ``link_friction`` b1 and ``motor_friction`` b3 (N m s/rad, default 0) add
    the viscous torques -b1 x2 and -b3 x4 of a simulated rig to eq. (5).

    The period is split into ``substeps`` RK4 steps; the default keeps each
    sub-step at or below ``max_step`` (s), which for the report's rig
    (sqrt(K/I) ~ 235 rad/s) gives a global error far below sensor resolution.
    """

    def __init__(
        self,
        params: PlantParameters,
        *,
        period: float,
        max_step: float = 2.5e-5,
        substeps: int | None = None,
        link_friction: float = 0.0,
        motor_friction: float = 0.0,
    ) -> None:
        self.params = params
        # Viscous friction of a simulated rig, N m s/rad: -b1 x2 on the link, -b3 x4 on the motor (0 = eq. (5)).
        self.link_friction = non_negative("link_friction", link_friction)
        self.motor_friction = non_negative("motor_friction", motor_friction)
        self.period = positive("period", period)
        if substeps is None:
            substeps = max(1, math.ceil(self.period / positive("max_step", max_step) - 1e-9))
        self.substeps = positive_int("substeps", substeps)
        self._h = self.period / self.substeps

    def advance(self, x: Vector, u: float) -> Vector:
        """Return x after one period with torque u (N m) held over it.

        The same arithmetic as repeated ``rk4_step`` on Python floats: a
        period is tens of sub-steps, and small numpy arrays cost more than
        the four-state arithmetic itself.
        """
        state = finite_vector("x", x, 4)
        torque = finite_scalar("u", u)
        p = self.params
        a, k, c, b = p.gravity_term, p.link_stiffness, p.motor_stiffness, torque / p.rotor_inertia
        # Friction per unit inertia, 1/s; with 0 the sums below are those of eq. (5) bit for bit.
        d_1, d_3 = self.link_friction / p.link_inertia, self.motor_friction / p.rotor_inertia
        h = self._h
        sin = math.sin
        x1, x2, x3, x4 = (float(v) for v in state)
        for _ in range(self.substeps):
            # Eq. (5) at the four RK4 stages.
            d1 = x2
            d2 = -a * sin(x1) - k * (x1 - x3) - d_1 * x2
            d3 = x4
            d4 = c * (x1 - x3) + b - d_3 * x4
            y1, y2, y3, y4 = x1 + 0.5 * h * d1, x2 + 0.5 * h * d2, x3 + 0.5 * h * d3, x4 + 0.5 * h * d4
            e1 = y2
            e2 = -a * sin(y1) - k * (y1 - y3) - d_1 * y2
            e3 = y4
            e4 = c * (y1 - y3) + b - d_3 * y4
            y1, y2, y3, y4 = x1 + 0.5 * h * e1, x2 + 0.5 * h * e2, x3 + 0.5 * h * e3, x4 + 0.5 * h * e4
            f1 = y2
            f2 = -a * sin(y1) - k * (y1 - y3) - d_1 * y2
            f3 = y4
            f4 = c * (y1 - y3) + b - d_3 * y4
            y1, y2, y3, y4 = x1 + h * f1, x2 + h * f2, x3 + h * f3, x4 + h * f4
            g1 = y2
            g2 = -a * sin(y1) - k * (y1 - y3) - d_1 * y2
            g3 = y4
            g4 = c * (y1 - y3) + b - d_3 * y4
            x1 += (h / 6.0) * (d1 + 2.0 * e1 + 2.0 * f1 + g1)
            x2 += (h / 6.0) * (d2 + 2.0 * e2 + 2.0 * f2 + g2)
            x3 += (h / 6.0) * (d3 + 2.0 * e3 + 2.0 * f3 + g3)
            x4 += (h / 6.0) * (d4 + 2.0 * e4 + 2.0 * f4 + g4)
        state = np.array([x1, x2, x3, x4])
        if not np.all(np.isfinite(state)):
            # Only reachable with absurd torques; the caller must not apply it.
            raise FloatingPointError("plant state left the finite numbers")
        return state
