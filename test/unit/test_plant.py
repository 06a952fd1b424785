"""The plant (5) and its integrator: accuracy shown by convergence order, exact linear motion, and a fine reference."""

import math

import numpy as np
import pytest

from fjr_control.core import InvalidArgumentError, PlantIntegrator, PlantParameters, rk4_step, vector_field
from fjr_control.core.plant import (
    COULOMB_STEP_RATE,
    COULOMB_VELOCITY,
    lawson_coefficients,
    lawson_substeps,
    linear_part,
    transition,
)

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


# The grid of the classical RK4 the integrating-factor integrator replaced (25 us): the reference.
RK4_STEP = 2.5e-5


def independent_rk4_period(q, u, period, substeps, p, *, friction=(0.0, 0.0), coulomb=(0.0, 0.0)):
    """Eq. (5) written out from the physics (I q1'' = -M g L sin q1 - K (q1 - q2) - b1 q1' - c1 tanh(q1'/v_s),
    J q2'' = K (q1 - q2) + u - b3 q2' - c3 tanh(q2'/v_s), v_s = 0.02 rad/s), integrated by a classical
    RK4 on tuples: nothing of the package's plant code is used."""
    b1, b3 = friction
    c1, c3 = coulomb

    def rates(s):
        q1, w1, q2, w2 = s
        torque = p.stiffness * (q1 - q2)
        return (
            w1,
            (-p.mass * p.gravity * p.com_length * math.sin(q1) - torque - b1 * w1 - c1 * math.tanh(w1 / 0.02))
            / p.link_inertia,
            w2,
            (torque + u - b3 * w2 - c3 * math.tanh(w2 / 0.02)) / p.rotor_inertia,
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
@pytest.mark.parametrize("friction", [(0.0, 0.0), (2e-4, 5e-4)])
def test_the_plant_period_is_an_independent_rk4_of_eq_5(period, friction):
    """The integrator at its default sub-step (1 at 0.1 ms, 4 at 1 ms) against eq. (5) written out
    here and integrated by a classical RK4 at 25 us: within 1e-9 rad over 1000 periods."""
    integrator = PlantIntegrator(PARAMS, period=period, link_friction=friction[0], motor_friction=friction[1])
    assert integrator.substeps == math.ceil(period / 2.5e-4 - 1e-9)
    fine = math.ceil(period / RK4_STEP - 1e-9)
    rng = np.random.default_rng(7)
    x, q = X0.copy(), tuple(float(v) for v in X0)
    worst = 0.0
    for _ in range(1000):
        u = rng.uniform(-0.5, 0.5)
        x = integrator.advance(x, u)
        q = independent_rk4_period(q, u, period, fine, PARAMS, friction=friction)
        worst = max(worst, abs(x[0] - q[0]), abs(x[2] - q[2]))
    assert worst < 1e-9, worst
    assert np.all(np.isfinite(x)) and abs(x[0] - X0[0]) > 1e-3  # it moved: the comparison is not vacuous


def test_the_integrating_factor_step_converges_with_fourth_order():
    # Halving the sub-step divides the error by 2^4: the error of the gravity term's sampling.
    duration, period = 0.05, 1e-3
    reference = PlantIntegrator(PARAMS, period=period, substeps=64)
    errors = []
    for substeps in (1, 2, 4):
        integrator = PlantIntegrator(PARAMS, period=period, substeps=substeps)
        x, y = X0.copy(), X0.copy()
        for _ in range(round(duration / period)):
            x, y = integrator.advance(x, 0.2), reference.advance(y, 0.2)
        errors.append(np.max(np.abs(x - y)))
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    assert all(3.6 < order < 4.4 for order in orders), (errors, orders)


def exact_linear_motion(x0, u, t, p):
    """Eq. (5) without gravity, solved by hand: the centre of inertia theta = (I x1 + J x3)/(I + J)
    accelerates as u/(I + J); the deflection d = x1 - x3 oscillates at omega^2 = K/I + K/J about
    -u/(J omega^2)."""
    i, j, k = p.link_inertia, p.rotor_inertia, p.stiffness
    omega = math.sqrt(k / i + k / j)
    theta, theta_dot = (i * x0[0] + j * x0[2]) / (i + j), (i * x0[1] + j * x0[3]) / (i + j)
    d_rest = -u / (j * omega**2)
    d0, d0_dot = x0[0] - x0[2] - d_rest, x0[1] - x0[3]
    theta_t = theta + theta_dot * t + 0.5 * u / (i + j) * t**2
    theta_dot_t = theta_dot + u / (i + j) * t
    d_t = d_rest + d0 * math.cos(omega * t) + d0_dot / omega * math.sin(omega * t)
    d_dot_t = -d0 * omega * math.sin(omega * t) + d0_dot * math.cos(omega * t)
    return np.array(
        [
            theta_t + j / (i + j) * d_t,
            theta_dot_t + j / (i + j) * d_dot_t,
            theta_t - i / (i + j) * d_t,
            theta_dot_t - i / (i + j) * d_dot_t,
        ]
    )


@pytest.mark.parametrize("substeps", [1, 3])
def test_the_spring_and_the_torque_are_integrated_exactly(substeps):
    # Gravity (nearly) off: what is left of (5) is linear, and e^{A h} makes each period exact,
    # even with a period of 20 ms, five times the spring's 26 ms oscillation / 1.3.
    p = PARAMS.scaled(mass=1e-12)
    period = 0.02
    integrator = PlantIntegrator(p, period=period, substeps=substeps)
    x = X0.copy()
    for n in range(1, 51):
        x = integrator.advance(x, 0.3)
        expected = exact_linear_motion(X0, 0.3, n * period, p)
        np.testing.assert_allclose(x, expected, rtol=0.0, atol=1e-10 * (1.0 + np.max(np.abs(expected))))


def test_the_transition_matrix_is_the_flow_of_the_linear_part():
    # e^{A h} e^{A h} = e^{2 A h}; d/dh e^{A h} = A e^{A h} (central difference); the torque row stays.
    p = PARAMS
    j = np.array([p.rotor_inertia])
    a = linear_part(
        np.array([p.link_stiffness]), np.array([p.motor_stiffness]), j, np.array([2e-4 / p.link_inertia]), 5e-4 / j
    )
    h = 2.5e-4
    half, full, double = (transition(a, t, rotor_inertia=j)[0] for t in (h / 2, h, 2 * h))
    np.testing.assert_allclose(half @ half, full, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(full @ full, double, rtol=1e-12, atol=1e-14)
    delta = 1e-7
    slope = (transition(a, h + delta, rotor_inertia=j)[0] - transition(a, h - delta, rotor_inertia=j)[0]) / (2 * delta)
    np.testing.assert_allclose(slope, a[0] @ full, rtol=1e-6, atol=1e-6 * np.max(np.abs(a[0] @ full)))
    np.testing.assert_array_equal(full[4], [0.0, 0.0, 0.0, 0.0, 1.0])


def test_the_batch_form_of_the_step_is_the_float_form():
    # One home for the arithmetic: a stack of plants gives each plant's own coefficients, bit for bit,
    # and (N,) arrays through lawson_substeps give each member's floats.
    rng = np.random.default_rng(3)
    plants = [PARAMS.scaled(stiffness=float(f), link_inertia=float(g)) for f, g in rng.uniform(0.05, 20.0, (5, 2))]
    h = 2.5e-4
    stacked = lawson_coefficients(plants, h)
    per_member = [lawson_coefficients([p], h)[:, 0] for p in plants]
    for i, column in enumerate(per_member):
        np.testing.assert_array_equal(stacked[:, i], column)
    states = rng.normal(size=(4, 5)) * 0.1
    torques = rng.uniform(-1, 1, 5)
    minus_a = -np.array([p.gravity_term for p in plants])
    columns = list(stacked)
    batch = lawson_substeps(*states, torque=torques, minus_a=minus_a, coefficients=columns, substeps=4, sin=np.sin)
    for i, c in enumerate(per_member):
        one = lawson_substeps(
            *(float(v) for v in states[:, i]),
            torque=float(torques[i]),
            minus_a=float(minus_a[i]),
            coefficients=c.tolist(),
            substeps=4,
            sin=math.sin,
        )
        np.testing.assert_allclose([b[i] for b in batch], one, rtol=1e-15, atol=1e-15)


def test_a_plant_too_stiff_for_the_floats_is_refused_at_its_first_period_without_warnings():
    # K = 1e200: e^{A h} overflows; the integrator must not hand out a state, and say so once.
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        integrator = PlantIntegrator(PARAMS.scaled(stiffness=1e200 / PARAMS.stiffness), period=1e-3)
        with pytest.raises(FloatingPointError, match="left the finite numbers"):
            integrator.advance(X0, 0.1)


# --- Coulomb friction: the second sampled term ------------------------------------------------
@pytest.mark.parametrize("coulomb", [(1e-3, 1e-2), (0.0, 1e-2), (1e-3, 0.0)])
def test_with_coulomb_friction_the_step_converges_with_fourth_order(coulomb):
    """Against eq. (5) with c tanh(v / v_s) written out and a classical RK4 at 1 us: halving the
    sub-step divides the error by ~2^4 while the velocities stay within a few v_s (the smoothed
    friction is resolved; slow friction-damped motion, the spring mode excited by the friction)."""
    assert COULOMB_VELOCITY == 0.02  # the reference writes v_s out
    period = 1e-3
    x0 = np.array([0.0, 0.015, 0.0, 0.01])
    references, q = [], tuple(float(v) for v in x0)
    for _ in range(20):
        q = independent_rk4_period(q, 0.0, period, 1000, PARAMS, coulomb=coulomb)
        references.append(q)
    errors = []
    for substeps in (1, 2, 4):
        integrator = PlantIntegrator(
            PARAMS, period=period, substeps=substeps, link_coulomb=coulomb[0], motor_coulomb=coulomb[1]
        )
        x, worst = x0.copy(), 0.0
        for q in references:
            x = integrator.advance(x, 0.0)
            worst = max(worst, abs(x[0] - q[0]), abs(x[2] - q[2]))
        errors.append(worst)
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    assert all(3.6 < order < 4.6 for order in orders), (errors, orders)
    # The friction acted: without it the state is elsewhere by far more than the error.
    free = PlantIntegrator(PARAMS, period=period, substeps=4)
    y = x0.copy()
    for _ in references:
        y = free.advance(y, 0.0)
    assert np.max(np.abs(y - np.array(references[-1]))) > 1e3 * errors[-1]


@pytest.mark.parametrize(("coulomb", "tolerance"), [((0.0, 0.03), 1e-5), ((0.03, 0.0), 5e-5), ((0.005, 0.03), 1.5e-4)])
def test_with_coulomb_friction_the_default_substeps_are_stable_and_track_a_fine_rk4(coulomb, tolerance):
    """A random +-0.5 N m torque through zero velocity again and again, 100 periods at 1 kHz: the
    default sub-step keeps h c / (v_s I) <= COULOMB_STEP_RATE (a link's 0.03 N m needs 12 sub-steps,
    not 4) and stays near a classical RK4 at 2.5 us. The error is the sampling of the sharp tanh
    at each zero crossing (the classical RK4 at the same step has the same)."""
    period = 1e-3
    integrator = PlantIntegrator(PARAMS, period=period, link_coulomb=coulomb[0], motor_coulomb=coulomb[1])
    h = period / integrator.substeps
    rate = max(coulomb[0] / PARAMS.link_inertia, coulomb[1] / PARAMS.rotor_inertia) / COULOMB_VELOCITY
    assert h * rate <= COULOMB_STEP_RATE and integrator.substeps >= 4
    rng = np.random.default_rng(7)
    x, q = X0.copy(), tuple(float(v) for v in X0)
    worst, crossings, last = 0.0, 0, (q[1], q[3])
    for _ in range(100):
        u = rng.uniform(-0.5, 0.5)
        x = integrator.advance(x, u)
        q = independent_rk4_period(q, u, period, 400, PARAMS, coulomb=coulomb)
        worst = max(worst, abs(x[0] - q[0]), abs(x[2] - q[2]))
        crossings += min((q[1] > 0) != (last[0] > 0), coulomb[0] > 0) + min((q[3] > 0) != (last[1] > 0), coulomb[1] > 0)
        last = (q[1], q[3])
    assert worst < tolerance, worst
    assert crossings >= 5  # the friction switched sign: the hard case was exercised


def test_zero_coulomb_arrays_take_the_gravity_path_numbers():
    # A batch member with c1 = c3 = 0 beside members with friction goes through the Coulomb loop:
    # every Coulomb product is added after the gravity term's, so it gets its own rig's numbers.
    rng = np.random.default_rng(5)
    plants = [PARAMS.scaled(stiffness=float(f)) for f in rng.uniform(0.5, 2.0, 3)]
    columns = list(lawson_coefficients(plants, 2.5e-4))
    states = rng.normal(size=(4, 3))
    torques = rng.uniform(-1, 1, 3)
    minus_a = -np.array([p.gravity_term for p in plants])
    plain = lawson_substeps(*states, torque=torques, minus_a=minus_a, coefficients=columns, substeps=4, sin=np.sin)
    zero = np.zeros(3)
    friction_loop = lawson_substeps(
        *states,
        torque=torques,
        minus_a=minus_a,
        coefficients=columns,
        substeps=4,
        sin=np.sin,
        link_coulomb=zero,
        motor_coulomb=zero,
    )
    np.testing.assert_allclose(np.array(friction_loop), np.array(plain), rtol=1e-15, atol=1e-15)
    with_friction = lawson_substeps(
        *states,
        torque=torques,
        minus_a=minus_a,
        coefficients=columns,
        substeps=4,
        sin=np.sin,
        link_coulomb=zero + 50.0,
        motor_coulomb=zero,
    )
    assert np.max(np.abs(np.array(with_friction) - np.array(plain))) > 1e-6


@pytest.mark.parametrize("coulomb", [(0.0, 0.0), (0.0, 0.03)])
def test_an_interval_other_than_the_period_is_integrated_over_that_interval(coulomb):
    # A jittered rig advances over its true interval (whole ns): the period's sub-steps and one of the
    # rest, against eq. (5) written out and a classical RK4 at ~2.5 us over the same interval.
    integrator = PlantIntegrator(PARAMS, period=1e-3, link_coulomb=coulomb[0], motor_coulomb=coulomb[1])
    for interval in (0.6e-3, 1.000001e-3, 1.043217e-3, 1.3e-3):
        x, q = X0.copy(), tuple(float(v) for v in X0)
        for k in range(20):
            u = 0.2 * math.sin(0.3 * k)
            x = integrator.advance(x, u, interval=interval)
            q = independent_rk4_period(q, u, interval, round(interval / 2.5e-6), PARAMS, coulomb=coulomb)
        assert max(abs(x[0] - q[0]), abs(x[2] - q[2])) < 1e-9, (interval, x, q)
    assert np.max(np.abs(integrator.advance(X0, 0.1, interval=1.3e-3) - integrator.advance(X0, 0.1))) > 1e-5
