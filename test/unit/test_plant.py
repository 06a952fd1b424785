"""The plant (5) and its integrator: accuracy shown by convergence order and a fine reference."""

import math

import numpy as np
import pytest

from fjr_control.core import InvalidArgumentError, PlantIntegrator, PlantParameters, rk4_step, vector_field

PARAMS = PlantParameters()
X0 = np.array([0.3, -2.0, 0.25, 1.5])  # a spring deflection of 0.05 rad: the fast mode is excited


def integrate(x, u, h, duration):
    steps = round(duration / h)
    for _ in range(steps):
        x = rk4_step(x, u, h, PARAMS)
    return x


def test_rk4_converges_with_fourth_order():
    duration = 0.02
    reference = integrate(X0, 0.1, duration / 4096, duration)
    errors = [np.max(np.abs(integrate(X0, 0.1, duration / n, duration) - reference)) for n in (32, 64, 128)]
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    assert all(3.7 < order < 4.3 for order in orders), orders


def test_default_integrator_matches_a_much_finer_reference():
    period = 1.0e-3
    coarse = PlantIntegrator(PARAMS, period=period)
    fine = PlantIntegrator(PARAMS, period=period, max_step=period / 400)
    xc = xf = X0.copy()
    rng = np.random.default_rng(1)
    for _ in range(500):  # 0.5 s under a random zero-order-hold torque
        u = rng.uniform(-0.5, 0.5)
        xc = coarse.advance(xc, u)
        xf = fine.advance(xf, u)
    assert np.max(np.abs(xc - xf)) < 1e-7 * (1.0 + np.max(np.abs(xf)))


def test_energy_is_conserved_without_torque():
    # No damping in (5): kinetic + spring + gravity energy is an invariant.
    p = PARAMS

    def energy(x):
        return (
            0.5 * p.link_inertia * x[1] ** 2
            + 0.5 * p.rotor_inertia * x[3] ** 2
            + 0.5 * p.stiffness * (x[0] - x[2]) ** 2
            - p.mass * p.gravity * p.com_length * math.cos(x[0])
        )

    integrator = PlantIntegrator(p, period=1e-3)
    x = X0.copy()
    e0 = energy(x)
    for _ in range(1000):
        x = integrator.advance(x, 0.0)
    assert abs(energy(x) - e0) < 1e-8 * abs(e0)


def test_vector_field_is_eq_5():
    x = np.array([0.1, 0.2, 0.3, 0.4])
    dx = vector_field(x, 0.5, PARAMS)
    p = PARAMS
    assert dx[0] == x[1] and dx[2] == x[3]
    assert dx[1] == pytest.approx(
        -p.mass * p.gravity * p.com_length / p.link_inertia * math.sin(0.1)
        - p.stiffness / p.link_inertia * (0.1 - 0.3),
        rel=1e-14,
    )
    assert dx[3] == pytest.approx(p.stiffness / p.rotor_inertia * (0.1 - 0.3) + 0.5 / p.rotor_inertia, rel=1e-14)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: PlantIntegrator(PARAMS, period=0.0), "period must be > 0"),
        (lambda: PlantIntegrator(PARAMS, period=-1e-3), "period must be > 0"),
        (lambda: PlantIntegrator(PARAMS, period=math.nan), "period must be finite"),
        (lambda: PlantIntegrator(PARAMS, period=1e-3, substeps=0), "substeps must be >= 1"),
        (lambda: PlantIntegrator(PARAMS, period=1e-3).advance([0.0, 0.0, 0.0], 0.0), "shape"),
        (lambda: PlantIntegrator(PARAMS, period=1e-3).advance([0.0, math.inf, 0.0, 0.0], 0.0), "finite"),
        (lambda: PlantIntegrator(PARAMS, period=1e-3).advance([0.0] * 4, math.nan), "u must be finite"),
        (lambda: PlantParameters(mass=-1.0), "mass must be > 0"),
        (lambda: PlantParameters(stiffness=math.inf), "stiffness must be finite"),
        (lambda: PlantParameters(gravity="9.81x"), "gravity must be of type float"),  # one rule, one wording
    ],
)
def test_bad_arguments_are_refused(call, message):
    with pytest.raises(InvalidArgumentError, match=message):
        call()


def independent_rk4_period(q, u, period, substeps, p):
    """Eq. (5) written out from the physics (I q1'' = -M g L sin q1 - K (q1 - q2), J q2'' = K (q1 - q2) + u),
    integrated by a classical RK4 on tuples: nothing of the package's plant code is used."""

    def rates(s):
        q1, w1, q2, w2 = s
        torque = p.stiffness * (q1 - q2)
        return (
            w1,
            (-p.mass * p.gravity * p.com_length * math.sin(q1) - torque) / p.link_inertia,
            w2,
            (torque + u) / p.rotor_inertia,
        )

    h = period / substeps
    for _ in range(substeps):
        k1 = rates(q)
        k2 = rates(tuple(a + 0.5 * h * b for a, b in zip(q, k1, strict=True)))
        k3 = rates(tuple(a + 0.5 * h * b for a, b in zip(q, k2, strict=True)))
        k4 = rates(tuple(a + h * b for a, b in zip(q, k3, strict=True)))
        q = tuple(
            a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(q, k1, k2, k3, k4, strict=True)
        )
    return q


@pytest.mark.parametrize("period", [1.0e-4, 1.0e-3])
def test_the_plant_period_is_an_independent_rk4_of_eq_5(period):
    """The fast integrator (plain floats) against eq. (5) written out here: within 1e-9 rad over 1000 periods."""
    integrator = PlantIntegrator(PARAMS, period=period)
    rng = np.random.default_rng(7)
    x, q = X0.copy(), tuple(float(v) for v in X0)
    worst = 0.0
    for _ in range(1000):
        u = rng.uniform(-0.5, 0.5)
        x = integrator.advance(x, u)
        q = independent_rk4_period(q, u, period, integrator.substeps, PARAMS)
        worst = max(worst, abs(x[0] - q[0]), abs(x[2] - q[2]))
    assert worst < 1e-9, worst
    assert np.all(np.isfinite(x)) and abs(x[0] - X0[0]) > 1e-3  # it moved: the comparison is not vacuous


def unrolled_rk4_before_issue_12(integrator, x, u):
    """The integrator's loop as it was before issue 12's hoisting (constants computed in place,
    the deflection twice a stage, the final check by numpy): the arithmetic it must keep bit for bit."""
    p = integrator.params
    a, k, c, b = p.gravity_term, p.link_stiffness, p.motor_stiffness, u / p.rotor_inertia
    d_1, d_3 = integrator.link_friction / p.link_inertia, integrator.motor_friction / p.rotor_inertia
    h = integrator.period / integrator.substeps
    x1, x2, x3, x4 = (float(v) for v in x)
    for _ in range(integrator.substeps):
        d1, d2 = x2, -a * math.sin(x1) - k * (x1 - x3) - d_1 * x2
        d3, d4 = x4, c * (x1 - x3) + b - d_3 * x4
        y1, y2, y3, y4 = x1 + 0.5 * h * d1, x2 + 0.5 * h * d2, x3 + 0.5 * h * d3, x4 + 0.5 * h * d4
        e1, e2 = y2, -a * math.sin(y1) - k * (y1 - y3) - d_1 * y2
        e3, e4 = y4, c * (y1 - y3) + b - d_3 * y4
        y1, y2, y3, y4 = x1 + 0.5 * h * e1, x2 + 0.5 * h * e2, x3 + 0.5 * h * e3, x4 + 0.5 * h * e4
        f1, f2 = y2, -a * math.sin(y1) - k * (y1 - y3) - d_1 * y2
        f3, f4 = y4, c * (y1 - y3) + b - d_3 * y4
        y1, y2, y3, y4 = x1 + h * f1, x2 + h * f2, x3 + h * f3, x4 + h * f4
        g1, g2 = y2, -a * math.sin(y1) - k * (y1 - y3) - d_1 * y2
        g3, g4 = y4, c * (y1 - y3) + b - d_3 * y4
        x1 += (h / 6.0) * (d1 + 2.0 * e1 + 2.0 * f1 + g1)
        x2 += (h / 6.0) * (d2 + 2.0 * e2 + 2.0 * f2 + g2)
        x3 += (h / 6.0) * (d3 + 2.0 * e3 + 2.0 * f3 + g3)
        x4 += (h / 6.0) * (d4 + 2.0 * e4 + 2.0 * f4 + g4)
    return np.array([x1, x2, x3, x4])


@pytest.mark.parametrize("period", [1.0e-4, 1.0e-3])
@pytest.mark.parametrize("friction", [(0.0, 0.0), (2e-4, 5e-4)])
def test_the_hoisted_integrator_is_the_old_one_bit_for_bit(period, friction):
    """Issue 12 hoisted the period's constants out of the loop: not one bit of a state may change."""
    integrator = PlantIntegrator(PARAMS, period=period, link_friction=friction[0], motor_friction=friction[1])
    rng = np.random.default_rng(11)
    x = y = X0.copy()
    for _ in range(2000):
        u = rng.uniform(-0.5, 0.5)
        x = integrator.advance(x, u)
        y = unrolled_rk4_before_issue_12(integrator, y, u)
        np.testing.assert_array_equal(x, y)
    assert abs(x[0] - X0[0]) > 1e-3  # it moved
