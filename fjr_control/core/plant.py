"""The flexible-joint plant, eq. (5) of the report, and its integrator.

State x = [x1, x2, x3, x4]: link angle (rad), link velocity (rad/s), motor
angle on the link side of the gear (rad), motor velocity (rad/s).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from fjr_control.core.errors import InvalidArgumentError
from fjr_control.core.expm import expm
from fjr_control.core.spec import check_fields, param
from fjr_control.core.validation import finite_scalar, finite_vector, non_negative, positive, positive_int

Vector = NDArray[np.float64]
Array = NDArray[np.float64]
Matrix = NDArray[np.float64]
# Sub-steps of one period at most: 1e5 is ~0.1 s of Python work a period, already useless for a sim.
MAX_SUBSTEPS = 100_000
# Largest sub-step by default, s: as close to eq. (5) as the 25 us classical RK4 it replaced (PlantIntegrator).
DEFAULT_MAX_STEP = 2.5e-4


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
    def gravity_torque(self) -> float:
        """M g L, N m: the largest gravity torque on the link (``gravity_torque``)."""
        return gravity_torque(self.mass, self.gravity, self.com_length)

    @property
    def gravity_term(self) -> float:
        """M g L / I, s^-2."""
        try:
            return gravity_torque(self.mass, self.gravity, self.com_length) / self.link_inertia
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


Num = TypeVar("Num", float, NDArray[np.float64])


def gravity_torque(mass: Num, gravity: Num, com_length: Num) -> Num:
    r"""The gravity torque on the link at x1 = pi/2, N m: :math:`M g L` (floats or (N,) arrays alike).

    One home for the product: the plant's a = M g L / I, the safety envelope's deflection and
    acceleration limits, the batched rigs' varying loads.
    """
    return mass * gravity * com_length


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


def linear_part(link_stiffness: Array, motor_stiffness: Array, rotor_inertia: Array, d_1: Array, d_3: Array) -> Matrix:
    r"""The linear part of eq. (5) with the torque u as a fifth, constant state, one per entry.

    .. math::

        z = \begin{bmatrix} x \\ u \end{bmatrix}, \qquad
        z' = \tilde A z + g(z), \qquad
        \tilde A = \begin{bmatrix}
            0 & 1 & 0 & 0 & 0 \\
            -K/I & -b_1/I & K/I & 0 & 0 \\
            0 & 0 & 0 & 1 & 0 \\
            K/J & 0 & -K/J & -b_3/J & 1/J \\
            0 & 0 & 0 & 0 & 0
        \end{bmatrix}, \qquad
        g(z) = \begin{bmatrix} 0 \\ -\frac{M g L}{I} \sin x_1 \\ 0 \\ 0 \\ 0 \end{bmatrix}

    Arguments (N,) each: K/I, K/J (s^-2), J (kg m^2), and the viscous friction per inertia
    d_1 = b1/I, d_3 = b3/J (1/s) of a simulated rig. Shape (N, 5, 5).
    """
    a = np.zeros((len(link_stiffness), 5, 5))
    a[:, 0, 1] = a[:, 2, 3] = 1.0
    a[:, 1, 0], a[:, 1, 1], a[:, 1, 2] = -link_stiffness, -d_1, link_stiffness
    a[:, 3, 0], a[:, 3, 2], a[:, 3, 3], a[:, 3, 4] = motor_stiffness, -motor_stiffness, -d_3, 1.0 / rotor_inertia
    return a


def transition(a: Matrix, h: float, *, rotor_inertia: Array) -> Matrix:
    r""":math:`e^{\tilde A h}` of each ``linear_part``, balanced by the spring's time scale.

    In the units :math:`D = \mathrm{diag}(1, \omega, 1, \omega, J \omega^2)`,
    :math:`\omega = \sqrt{K/I + K/J}` (velocities in rad per 1/omega, the torque in J omega^2),
    every entry of :math:`D^{-1} \tilde A D` is of the order of omega, so few squarings are needed:
    :math:`e^{\tilde A h} = D e^{D^{-1} \tilde A D h} D^{-1}`.
    """
    omega = np.sqrt(np.abs(a[:, 1, 0]) + np.abs(a[:, 3, 2]))
    d = np.stack([np.ones_like(omega), omega, np.ones_like(omega), omega, rotor_inertia * omega * omega], axis=1)
    balanced = expm(a * (h * d[:, None, :] / d[:, :, None]))
    result: Matrix = balanced * (d[:, :, None] / d[:, None, :])
    return result


def step_coefficients(
    link_stiffness: Array, motor_stiffness: Array, rotor_inertia: Array, d_1: Array, d_3: Array, *, h: float
) -> Matrix:
    """The constants of ``lawson_substeps`` for sub-steps of h (s), shape (COEFFICIENT_ROWS, N): one column per entry.

    Entries of e^{Ã h/2} and e^{Ã h} (``linear_part``'s arguments); they depend on K, I, J and the
    friction, not on M g L (a varying load changes only ``minus_a``). A column does not depend on
    the others. Rows 0-35, all the gravity term needs: E[0, 0:5]; F[0:4, 0:5] row by row;
    (h/6) F[0:4, 1]; (h/3) E[0:4, 1]; (h/2) E[0, 1]; h E[0, 1]; h/6. Rows 36-64, what the Coulomb
    terms add: E[1, 0:5]; E[3, 0:5]; (h/2) E[i, j] for (i, j) = (0, 3), (1, 1), (1, 3), (3, 1), (3, 3);
    h/2; h E[i, j] for the same (i, j); (h/6) F[0:4, 3]; (h/3) E[0:4, 3] (the order ``lawson_substeps``
    unpacks).
    """
    a = linear_part(link_stiffness, motor_stiffness, rotor_inertia, d_1, d_3)
    half = transition(a, 0.5 * h, rotor_inertia=rotor_inertia)
    full = transition(a, h, rotor_inertia=rotor_inertia)
    return coefficient_rows(half, full, h)


def _row_layout() -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Where each row of ``step_coefficients`` comes from: an entry of [E, F, 1] (flat) and its factor."""

    def half(i: int, j: int) -> int:
        return 5 * i + j

    def full(i: int, j: int) -> int:
        return 25 + 5 * i + j

    one = 50
    unit, sixth, third, halved, whole = range(5)  # factors 1, h/6, h/3, h/2, h
    pairs = ((0, 3), (1, 1), (1, 3), (3, 1), (3, 3))
    rows: list[tuple[int, int]] = [(half(0, j), unit) for j in range(5)]
    rows += [(full(i, j), unit) for i in range(4) for j in range(5)]
    rows += [(full(i, 1), sixth) for i in range(4)] + [(half(i, 1), third) for i in range(4)]
    rows += [(half(0, 1), halved), (half(0, 1), whole), (one, sixth)]
    rows += [(half(1, j), unit) for j in range(5)] + [(half(3, j), unit) for j in range(5)]
    rows += [(half(i, j), halved) for i, j in pairs] + [(one, halved)]
    rows += [(half(i, j), whole) for i, j in pairs]
    rows += [(full(i, 3), sixth) for i in range(4)] + [(half(i, 3), third) for i in range(4)]
    source, factor = zip(*rows, strict=True)
    return np.array(source, dtype=np.intp), np.array(factor, dtype=np.intp)


_ROW_SOURCE, _ROW_FACTOR = _row_layout()


def coefficient_rows(half: Matrix, full: Matrix, h: float) -> Matrix:
    """``step_coefficients``' rows from E = e^{Ã h/2} and F = e^{Ã h}, (N, 5, 5) each: entry times factor."""
    n = half.shape[0]
    entries = np.concatenate([half.reshape(n, 25), full.reshape(n, 25), np.ones((n, 1))], axis=1)
    factors = np.array([1.0, h / 6.0, h / 3.0, 0.5 * h, h])[_ROW_FACTOR]
    result: Matrix = (entries[:, _ROW_SOURCE] * factors).T
    return np.ascontiguousarray(result)


# Rows of ``step_coefficients``: the gravity term's, then the Coulomb terms'.
GRAVITY_ROWS = 36
COEFFICIENT_ROWS = 65


def lawson_coefficients(
    plants: Sequence[PlantParameters],
    h: float,
    *,
    link_friction: Sequence[float] | None = None,
    motor_friction: Sequence[float] | None = None,
) -> Matrix:
    """``step_coefficients`` of each plant, with its viscous friction b1, b3 (N m s/rad, default 0)."""
    n = len(plants)
    b_1 = np.zeros(n) if link_friction is None else np.array(link_friction, dtype=np.float64)
    b_3 = np.zeros(n) if motor_friction is None else np.array(motor_friction, dtype=np.float64)
    link_inertia = np.array([p.link_inertia for p in plants])
    rotor_inertia = np.array([p.rotor_inertia for p in plants])
    return step_coefficients(
        np.array([p.link_stiffness for p in plants]),
        np.array([p.motor_stiffness for p in plants]),
        rotor_inertia,
        b_1 / link_inertia,
        b_3 / rotor_inertia,
        h=h,
    )


# Coulomb friction is smoothed over this velocity, rad/s: tanh(v / v_s) reaches 0.96 of the
# full torque at 2 v_s. Sharp enough for a gearbox (1 count a period at 1 kHz and 4096 counts
# is 1.5 rad/s), smooth enough that c / (v_s I) stays a mild rate for the plant's sub-steps.
COULOMB_VELOCITY = 0.02


def coulomb_friction(velocity: Num, coulomb: Num, *, smoothing: float = COULOMB_VELOCITY) -> Num:
    r"""The smoothed Coulomb friction torque opposing ``velocity``, N m.

    .. math::

        \tau_c(v) = c \tanh(v / v_s)

    ``coulomb`` c (N m) is the torque at full slip, ``smoothing`` v_s (rad/s) the velocity it
    is smoothed over. One home for the rig's, the law's and the identification's friction:
    floats and (N,) arrays alike.
    """
    if isinstance(velocity, float) and isinstance(coulomb, float):
        # The plant's float path calls this 16 times a sub-step: math's tanh, not numpy's scalar one.
        return coulomb * math.tanh(velocity / smoothing)
    return coulomb * np.tanh(velocity / smoothing)


def lawson_substeps(
    x1: Num,
    x2: Num,
    x3: Num,
    x4: Num,
    *,
    torque: Num,
    minus_a: Num,
    coefficients: Sequence[Num],
    substeps: int,
    sin: Callable[[Num], Num],
    link_coulomb: Num | None = None,
    motor_coulomb: Num | None = None,
) -> tuple[Num, Num, Num, Num]:
    r"""``substeps`` integrating-factor ("Lawson") RK4 steps of eq. (5) under a constant torque.

    With :math:`E = e^{\tilde A h/2}`, :math:`F = e^{\tilde A h}` (``linear_part``) and the sampled
    nonlinear terms :math:`g(z) = e_2 s + e_4 r`,

    .. math::

        s = -a \sin x_1 - \frac{\tau_c(x_2; c_1)}{I}, \qquad
        r = -\frac{\tau_c(x_4; c_3)}{J}, \qquad a = \frac{M g L}{I}

    (:math:`\tau_c` = ``coulomb_friction``, c1 ``link_coulomb`` / I and c3 ``motor_coulomb`` / J
    given per inertia, rad/s^2), one step is

    .. math::

        z_{n+1} = F z_n + \tfrac{h}{6}\left(F g_1 + 2 E (g_2 + g_3) + g_4\right),

        g_1 = g(z_n),\ g_2 = g(E(z_n + \tfrac{h}{2} g_1)),\
        g_3 = g(E z_n + \tfrac{h}{2} g_2),\ g_4 = g(F z_n + h E g_3).

    The spring, the viscous friction and the torque are integrated exactly; only
    gravity and Coulomb friction are sampled, so the step is limited by a (~290 s^-2
    on the report's rig) and the friction's rate c/(v_s I) (``coulomb_max_step``), not
    by the spring's fast mode (~242 rad/s). Without Coulomb terms (both None) the loop
    is the gravity term's alone; with them, every Coulomb product is added after the
    gravity term's, so a member whose c1 = c3 = 0 gets the same numbers either way.

    One home for the arithmetic: ``PlantIntegrator`` calls it on floats with
    ``math.sin``, ``batch.rig.BatchRig`` on (N,) arrays with ``np.sin``;
    a batch member is its own rig to round-off.
    """
    if link_coulomb is None and motor_coulomb is None:
        return _gravity_substeps(x1, x2, x3, x4, torque, minus_a, coefficients, substeps, sin)
    c1 = 0.0 * torque if link_coulomb is None else link_coulomb
    c3 = 0.0 * torque if motor_coulomb is None else motor_coulomb
    return _coulomb_substeps(x1, x2, x3, x4, torque, minus_a, coefficients, substeps, sin, c1, c3)


def _gravity_substeps(  # noqa: PLR0917  the unrolled loop's inputs, as lawson_substeps takes them
    x1: Num,
    x2: Num,
    x3: Num,
    x4: Num,
    torque: Num,
    minus_a: Num,
    coefficients: Sequence[Num],
    substeps: int,
    sin: Callable[[Num], Num],
) -> tuple[Num, Num, Num, Num]:
    """lawson_substeps with gravity the only sampled term: g = e_2 s."""
    (e00, e01, e02, e03, e04) = coefficients[0:5]
    (f00, f01, f02, f03, f04, f10, f11, f12, f13, f14) = coefficients[5:15]
    (f20, f21, f22, f23, f24, f30, f31, f32, f33, f34) = coefficients[15:25]
    (p0, p1, p2, p3, q0, q1, q2, q3, half_h_e01, h_e01, sixth_h) = coefficients[25:36]
    eu = e04 * torque
    fu0, fu1, fu2, fu3 = f04 * torque, f14 * torque, f24 * torque, f34 * torque
    for _ in range(substeps):
        ez = e00 * x1 + e01 * x2 + e02 * x3 + e03 * x4 + eu
        s1 = minus_a * sin(x1)
        s2 = minus_a * sin(ez + half_h_e01 * s1)
        s3 = minus_a * sin(ez)
        y1 = f00 * x1 + f01 * x2 + f02 * x3 + f03 * x4 + fu0
        s4 = minus_a * sin(y1 + h_e01 * s3)
        m = s2 + s3
        y2 = f10 * x1 + f11 * x2 + f12 * x3 + f13 * x4 + fu1
        y3 = f20 * x1 + f21 * x2 + f22 * x3 + f23 * x4 + fu2
        y4 = f30 * x1 + f31 * x2 + f32 * x3 + f33 * x4 + fu3
        x1 = y1 + p0 * s1 + q0 * m
        x2 = y2 + p1 * s1 + q1 * m + sixth_h * s4
        x3 = y3 + p2 * s1 + q2 * m
        x4 = y4 + p3 * s1 + q3 * m
    return x1, x2, x3, x4


def _coulomb_substeps(  # noqa: PLR0917  the unrolled loop's inputs, as lawson_substeps takes them
    x1: Num,
    x2: Num,
    x3: Num,
    x4: Num,
    torque: Num,
    minus_a: Num,
    coefficients: Sequence[Num],
    substeps: int,
    sin: Callable[[Num], Num],
    c1: Num,
    c3: Num,
) -> tuple[Num, Num, Num, Num]:
    """lawson_substeps with gravity and Coulomb friction sampled: g = e_2 s + e_4 r."""
    (e00, e01, e02, e03, e04) = coefficients[0:5]
    (f00, f01, f02, f03, f04, f10, f11, f12, f13, f14) = coefficients[5:15]
    (f20, f21, f22, f23, f24, f30, f31, f32, f33, f34) = coefficients[15:25]
    (p0, p1, p2, p3, q0, q1, q2, q3, half_h_e01, h_e01, sixth_h) = coefficients[25:36]
    eu = e04 * torque
    fu0, fu1, fu2, fu3 = f04 * torque, f14 * torque, f24 * torque, f34 * torque
    (e10, e11, e12, e13, e14, e30, e31, e32, e33, e34) = coefficients[36:46]
    (half_h_e03, half_h_e11, half_h_e13, half_h_e31, half_h_e33, half_h) = coefficients[46:52]
    (h_e03, h_e11, h_e13, h_e31, h_e33) = coefficients[52:57]
    (pm0, pm1, pm2, pm3, qm0, qm1, qm2, qm3) = coefficients[57:65]
    eu1, eu3 = e14 * torque, e34 * torque
    for _ in range(substeps):
        ez = e00 * x1 + e01 * x2 + e02 * x3 + e03 * x4 + eu
        ez1 = e10 * x1 + e11 * x2 + e12 * x3 + e13 * x4 + eu1
        ez3 = e30 * x1 + e31 * x2 + e32 * x3 + e33 * x4 + eu3
        s1 = minus_a * sin(x1) - coulomb_friction(x2, c1)
        r1 = -coulomb_friction(x4, c3)
        s2 = minus_a * sin(ez + half_h_e01 * s1 + half_h_e03 * r1) - coulomb_friction(
            ez1 + half_h_e11 * s1 + half_h_e13 * r1, c1
        )
        r2 = -coulomb_friction(ez3 + half_h_e31 * s1 + half_h_e33 * r1, c3)
        s3 = minus_a * sin(ez) - coulomb_friction(ez1 + half_h * s2, c1)
        r3 = -coulomb_friction(ez3 + half_h * r2, c3)
        y1 = f00 * x1 + f01 * x2 + f02 * x3 + f03 * x4 + fu0
        y2 = f10 * x1 + f11 * x2 + f12 * x3 + f13 * x4 + fu1
        y4 = f30 * x1 + f31 * x2 + f32 * x3 + f33 * x4 + fu3
        s4 = minus_a * sin(y1 + h_e01 * s3 + h_e03 * r3) - coulomb_friction(y2 + h_e11 * s3 + h_e13 * r3, c1)
        r4 = -coulomb_friction(y4 + h_e31 * s3 + h_e33 * r3, c3)
        m = s2 + s3
        mr = r2 + r3
        y3 = f20 * x1 + f21 * x2 + f22 * x3 + f23 * x4 + fu2
        x1 = y1 + p0 * s1 + q0 * m + (pm0 * r1 + qm0 * mr)
        x2 = y2 + p1 * s1 + q1 * m + sixth_h * s4 + (pm1 * r1 + qm1 * mr)
        x3 = y3 + p2 * s1 + q2 * m + (pm2 * r1 + qm2 * mr)
        x4 = y4 + p3 * s1 + q3 * m + (pm3 * r1 + qm3 * mr + sixth_h * r4)
    return x1, x2, x3, x4


# Largest h c / (v_s I) of a sub-step: RK4 is stable on the friction's stiff rate up to 2.78;
# 1 keeps a margin and the stage error of that mode below 1 % a step.
COULOMB_STEP_RATE = 1.0


def coulomb_max_step(params: PlantParameters, *, link_coulomb: float, motor_coulomb: float) -> float:
    r"""The largest sub-step (s) that keeps the smoothed Coulomb friction stable, inf without it.

    Near v = 0, :math:`\tau_c` is a viscous torque of slope c / v_s: a decay rate
    :math:`\kappa = c / (v_s I)` (link) and :math:`c / (v_s J)` (motor) that RK4 samples, so
    :math:`h \le` ``COULOMB_STEP_RATE`` / kappa (0.09 ms for 0.03 N m on the report's link,
    1.4 ms on its motor).
    """
    rate = max(
        link_coulomb / (COULOMB_VELOCITY * params.link_inertia),
        motor_coulomb / (COULOMB_VELOCITY * params.rotor_inertia),
    )
    return COULOMB_STEP_RATE / rate if rate > 0.0 else math.inf


def substep_count(period: float, max_step: float) -> int:
    """Sub-steps of one period: ceil(period / max_step), at most MAX_SUBSTEPS."""
    ratio = positive("period", period) / positive("max_step", max_step)
    if not ratio <= MAX_SUBSTEPS:
        raise InvalidArgumentError(f"period / max_step must be <= {MAX_SUBSTEPS} sub-steps a period, got {ratio:.3g}")
    return max(1, math.ceil(ratio - 1e-9))


def substep_ns(period: float, substeps: int) -> int:
    """The period's sub-step h0 = period / substeps (s), in whole ns (at least 1)."""
    return max(1, round(period / substeps * 1e9))


def split_interval(interval: float, h0_ns: int) -> tuple[int, int]:
    """An interval (s, whole ns) as (m, r): m sub-steps of h0 (``h0_ns`` ns), then one of r ns, 0 <= r < h0.

    The one rule by which the sim, the batched rigs and the identification's simulation
    (``split_intervals``) split a rig's interval: whole sub-steps of the period's own, then the rest.
    """
    return divmod(round(interval * 1e9), h0_ns)


def split_intervals(intervals: Array, h0_ns: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """``split_interval`` of every entry of ``intervals`` (s): (m, r) as int64 arrays."""
    whole, rest = np.divmod(np.rint(np.asarray(intervals) * 1e9).astype(np.int64), h0_ns)
    return whole, rest


class IntervalLadder:
    r"""The constants of one sub-step of any whole-ns length r below a sub-step h0, by products.

    A jittered rig's interval (whole ns) is ``m`` sub-steps of the period's own h0 and one of
    the rest r = interval - m h0 < h0. :math:`e^{\tilde A r/2} = \prod_j e^{\tilde A 2^j\,\mathrm{ns}/2}`
    over the set bits j of r in ns (one exponential per bit, computed once per plant; a product
    per interval), :math:`e^{\tilde A r}` its square: a few 5 x 5 products an interval instead of
    two exponentials (the exponential costs ~30 products). ``a`` (N, 5, 5): ``linear_part``.
    """

    def __init__(self, a: Matrix, *, rotor_inertia: Array, h0_ns: int) -> None:
        self.pieces = [transition(a, 0.5e-9 * (1 << j), rotor_inertia=rotor_inertia) for j in range(h0_ns.bit_length())]

    def coefficients(self, rest_ns: int) -> Matrix:
        """``step_coefficients`` of one sub-step of ``rest_ns`` ns (0 < rest_ns < 2^len(pieces)), (65, N)."""
        half: Matrix | None = None
        for j, piece in enumerate(self.pieces):
            if rest_ns >> j & 1:
                half = piece if half is None else np.matmul(half, piece)
        assert half is not None, "rest_ns must be > 0"
        return coefficient_rows(half, np.matmul(half, half), rest_ns * 1e-9)


class PlantIntegrator:
    """Advances eq. (5) by one control period under a zero-order-hold torque.

    ``link_friction`` b1 and ``motor_friction`` b3 (N m s/rad, default 0) add
    the viscous torques -b1 x2 and -b3 x4 of a simulated rig to eq. (5);
    ``link_coulomb`` c1 and ``motor_coulomb`` c3 (N m, default 0) the smoothed
    Coulomb torques -c1 tanh(x2 / v_s) and -c3 tanh(x4 / v_s) (``coulomb_friction``).

    The period is split into ``substeps`` integrating-factor RK4 steps
    (``lawson_substeps``); the default keeps each at or below ``max_step``
    (s) and, with Coulomb friction, at or below ``coulomb_max_step``. The linear
    part is exact, so for the report's rig the default
    0.25 ms is within 2e-10 rad of a classical RK4 at 25 us over 1 s with the
    spring's fast mode excited (test/unit/test_plant.py), at a tenth of the
    sub-steps; against a 6.25 us RK4 it is 1.2e-10 rad off, the 25 us RK4 1.4e-10.

    ``advance(x, u, interval=...)`` integrates over another interval than the
    period (a jittered rig's true sampling interval, whole ns): as many of the
    period's own sub-steps as fit, then one of the rest (``IntervalLadder``);
    the constants of the last ``INTERVAL_CACHE`` rests are kept.
    """

    INTERVAL_CACHE = 4096

    def __init__(
        self,
        params: PlantParameters,
        *,
        period: float,
        max_step: float = DEFAULT_MAX_STEP,
        substeps: int | None = None,
        link_friction: float = 0.0,
        motor_friction: float = 0.0,
        link_coulomb: float = 0.0,
        motor_coulomb: float = 0.0,
    ) -> None:
        # Viscous friction of a simulated rig, N m s/rad: -b1 x2 on the link, -b3 x4 on the motor (0 = eq. (5)).
        self.link_friction = non_negative("link_friction", link_friction)
        self.motor_friction = non_negative("motor_friction", motor_friction)
        # Coulomb friction, N m: -c tanh(v / v_s) on each (0 = none).
        self.link_coulomb = non_negative("link_coulomb", link_coulomb)
        self.motor_coulomb = non_negative("motor_coulomb", motor_coulomb)
        self.period = positive("period", period)
        self.max_step = min(
            positive("max_step", max_step),
            coulomb_max_step(params, link_coulomb=self.link_coulomb, motor_coulomb=self.motor_coulomb),
        )
        if substeps is None:
            substeps = substep_count(self.period, self.max_step)
        self.substeps = positive_int("substeps", substeps)
        self._h = self.period / self.substeps
        self._h_ns = substep_ns(self.period, self.substeps)
        self._linear: tuple[float, float, float] | None = None
        self._intervals: dict[int, tuple[float, ...]] = {}
        self._ladder: IntervalLadder | None = None
        self._coulomb: tuple[float | None, float | None] = (None, None)
        self.params = params

    @property
    def params(self) -> PlantParameters:
        """The plant; a new one with the same K, I, J (a load: M changes) keeps the coefficients."""
        return self._params

    @params.setter
    def params(self, params: PlantParameters) -> None:
        linear = (params.stiffness, params.link_inertia, params.rotor_inertia)
        if linear != self._linear:
            self.coefficients: tuple[float, ...] = self._coefficients(params, self._h)
            self._intervals.clear()
            self._ladder = None
            self._linear = linear
            if self.link_coulomb or self.motor_coulomb:
                self._coulomb = (self.link_coulomb / params.link_inertia, self.motor_coulomb / params.rotor_inertia)
        self._params = params

    def _coefficients(self, params: PlantParameters, h: float) -> tuple[float, ...]:
        column = lawson_coefficients(
            [params], h, link_friction=[self.link_friction], motor_friction=[self.motor_friction]
        )
        return tuple(column[:, 0].tolist())

    def rest_coefficients(self, rest_ns: int) -> tuple[float, ...]:
        """The constants of one sub-step of ``rest_ns`` ns (shorter than the period's sub-step), kept."""
        cached = self._intervals.get(rest_ns)
        if cached is None:
            if self._ladder is None:
                p = self._params
                a = linear_part(
                    np.array([p.link_stiffness]),
                    np.array([p.motor_stiffness]),
                    np.array([p.rotor_inertia]),
                    np.array([self.link_friction / p.link_inertia]),
                    np.array([self.motor_friction / p.rotor_inertia]),
                )
                self._ladder = IntervalLadder(a, rotor_inertia=np.array([p.rotor_inertia]), h0_ns=self._h_ns)
            if len(self._intervals) >= self.INTERVAL_CACHE:
                self._intervals.clear()
            cached = self._intervals[rest_ns] = tuple(self._ladder.coefficients(rest_ns)[:, 0].tolist())
        return cached

    def advance(self, x: Vector, u: float, *, interval: float | None = None) -> Vector:
        """Return x after one period (or ``interval`` s, whole ns) with torque u (N m) held over it.

        An ``interval`` is m sub-steps of the period's own h0 and one of the rest (``IntervalLadder``).
        """
        x1, x2, x3, x4 = finite_vector("x", x, 4).tolist()
        torque = finite_scalar("u", u)
        link_coulomb, motor_coulomb = self._coulomb
        if interval is None:
            pieces = [(self.substeps, self.coefficients)]
        else:
            m, rest = split_interval(positive("interval", interval), self._h_ns)
            pieces = [(m, self.coefficients)] if m else []
            if rest:
                pieces.append((1, self.rest_coefficients(rest)))
        for substeps, coefficients in pieces:
            x1, x2, x3, x4 = lawson_substeps(
                x1,
                x2,
                x3,
                x4,
                torque=torque,
                minus_a=-self._params.gravity_term,
                coefficients=coefficients,
                substeps=substeps,
                sin=math.sin,
                link_coulomb=link_coulomb,
                motor_coulomb=motor_coulomb,
            )
        if not (math.isfinite(x1) and math.isfinite(x2) and math.isfinite(x3) and math.isfinite(x4)):
            # Only reachable with absurd torques; the caller must not apply it.
            raise FloatingPointError("plant state left the finite numbers")
        return np.array([x1, x2, x3, x4])
