"""The flexible-joint plant, eq. (5) of the report, and its integrator.

State x = [x1, x2, x3, x4]: link angle (rad), link velocity (rad/s), motor
angle on the link side of the gear (rad), motor velocity (rad/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import NDArray

from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.spec import check_fields, param
from fjr_control.core.validation import finite_scalar, finite_vector, non_negative, positive, positive_int

Vector = NDArray[np.float64]
# RK4 sub-steps of one period at most: 1e5 is ~0.1 s of Python work a period, already useless for a sim.
MAX_SUBSTEPS = 100_000


# A physical floor: a micro-motor's rotor is ~1e-8 kg m^2, and I J must not underflow in K/(I J).
MIN_INERTIA = 1.0e-9  # kg m^2


@dataclass(frozen=True, kw_only=True)
class PlantParameters:
    """Physical parameters of the rig (SI units); defaults are the report's (section 4)."""

    mass: float = param(0.2, "link mass M", "kg", positive=True)
    com_length: float = param(0.02, "distance from the joint to the link's centre of mass L", "m", positive=True)
    link_inertia: float = param(
        1.35e-4,
        "link inertia I (the floor is a tenth of the smallest micro-motor rotor's)",
        "kg m^2",
        low=MIN_INERTIA,
    )
    stiffness: float = param(7.47, "joint spring stiffness K", "N m/rad", positive=True)
    rotor_inertia: float = param(
        2.16e-3, "rotor inertia J (link side of the gear; the floor as for I)", "kg m^2", low=MIN_INERTIA
    )
    gravity: float = param(9.81, "gravitational acceleration g", "m/s^2", positive=True)

    def __post_init__(self) -> None:
        check_fields(self)
        # Each value may be in range while a ratio of (5) or (8) overflows
        # (K = 1e308 makes K/(I J) infinite): refuse the set, not the first step.
        for name in ("gravity_term", "link_stiffness", "motor_stiffness", "input_gain"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise InvalidArgumentError(
                    f"these plant parameters make {name} of eq. (5)/(8) {value!r} "
                    f"(M {self.mass:g}, L {self.com_length:g}, I {self.link_inertia:g}, "
                    f"K {self.stiffness:g}, J {self.rotor_inertia:g}, g {self.gravity:g})"
                )

    @property
    def gravity_term(self) -> float:
        """M g L / I, s^-2."""
        try:
            return self.mass * self.gravity * self.com_length / self.link_inertia
        except ZeroDivisionError:
            return math.inf

    @property
    def link_stiffness(self) -> float:
        """K / I, s^-2."""
        try:
            return self.stiffness / self.link_inertia
        except ZeroDivisionError:
            return math.inf

    @property
    def motor_stiffness(self) -> float:
        """K / J, s^-2."""
        try:
            return self.stiffness / self.rotor_inertia
        except ZeroDivisionError:
            return math.inf

    @property
    def input_gain(self) -> float:
        """M = K / (I J) of eq. (8), 1/(kg m^2 s^2 ...) so that z4' = f + m u."""
        try:
            return self.stiffness / (self.link_inertia * self.rotor_inertia)
        except ZeroDivisionError:  # I J underflows to 0
            return math.inf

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
            ratio = self.period / positive("max_step", max_step)
            if not ratio <= MAX_SUBSTEPS:
                raise InvalidArgumentError(
                    f"period / max_step must be <= {MAX_SUBSTEPS} RK4 sub-steps a period, got {ratio:.3g}"
                )
            substeps = max(1, math.ceil(ratio - 1e-9))
        self.substeps = positive_int("substeps", substeps)
        self._h = self.period / self.substeps

    def advance(self, x: Vector, u: float) -> Vector:
        """Return x after one period with torque u (N m) held over it.

        The same arithmetic as repeated ``rk4_step`` on Python floats: a
        period is tens of sub-steps, and small numpy arrays cost more than
        the four-state arithmetic itself.
        """
        x1, x2, x3, x4 = finite_vector("x", x, 4).tolist()
        torque = finite_scalar("u", u)
        p = self.params
        # Constants of the period hoisted: each is the value the sums below used to compute in place
        # (-a sin is (-a) sin, 0.5 h d is (0.5 h) d), so the arithmetic is the same, bit for bit.
        a, k, c, b = p.gravity_term, p.link_stiffness, p.motor_stiffness, torque / p.rotor_inertia
        minus_a = -a
        # Friction per unit inertia, 1/s; with 0 the sums below are those of eq. (5) bit for bit.
        d_1, d_3 = self.link_friction / p.link_inertia, self.motor_friction / p.rotor_inertia
        h = self._h
        half_h = 0.5 * h
        sixth_h = h / 6.0
        sin = math.sin
        for _ in range(self.substeps):
            # Eq. (5) at the four RK4 stages; the spring's deflection once per stage.
            spring = x1 - x3
            d1 = x2
            d2 = minus_a * sin(x1) - k * spring - d_1 * x2
            d3 = x4
            d4 = c * spring + b - d_3 * x4
            y1, y2, y3, y4 = x1 + half_h * d1, x2 + half_h * d2, x3 + half_h * d3, x4 + half_h * d4
            spring = y1 - y3
            e1 = y2
            e2 = minus_a * sin(y1) - k * spring - d_1 * y2
            e3 = y4
            e4 = c * spring + b - d_3 * y4
            y1, y2, y3, y4 = x1 + half_h * e1, x2 + half_h * e2, x3 + half_h * e3, x4 + half_h * e4
            spring = y1 - y3
            f1 = y2
            f2 = minus_a * sin(y1) - k * spring - d_1 * y2
            f3 = y4
            f4 = c * spring + b - d_3 * y4
            y1, y2, y3, y4 = x1 + h * f1, x2 + h * f2, x3 + h * f3, x4 + h * f4
            spring = y1 - y3
            g2 = minus_a * sin(y1) - k * spring - d_1 * y2
            g4 = c * spring + b - d_3 * y4
            x1 += sixth_h * (d1 + 2.0 * e1 + 2.0 * f1 + y2)
            x2 += sixth_h * (d2 + 2.0 * e2 + 2.0 * f2 + g2)
            x3 += sixth_h * (d3 + 2.0 * e3 + 2.0 * f3 + y4)
            x4 += sixth_h * (d4 + 2.0 * e4 + 2.0 * f4 + g4)
        if not (math.isfinite(x1) and math.isfinite(x2) and math.isfinite(x3) and math.isfinite(x4)):
            # Only reachable with absurd torques; the caller must not apply it.
            raise FloatingPointError("plant state left the finite numbers")
        return np.array([x1, x2, x3, x4])
