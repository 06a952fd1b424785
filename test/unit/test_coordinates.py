"""Eqs. (7)-(8): along the plant's vector field, z1' = z2, z2' = z3, z3' = z4, z4' = f + m u."""

import numpy as np
import pytest

from fjr_control.core import InvalidArgumentError, PlantParameters, drift_term, linearising_coordinates, vector_field
from fjr_control.core.coordinates import coordinates_and_drift, coordinates_of, drift_of
from fjr_control.core.friction import NominalFriction

PARAMS = PlantParameters()


def derivative_along_field(x, u, params):
    """dz/dt = (dz/dx) F(x, u) by complex step: exact to round-off, no truncation error."""
    h = 1e-30
    direction = vector_field(x, u, params)
    return np.imag(coordinates_of(x + 1j * h * direction, params)) / h


@pytest.mark.parametrize("params", [PARAMS, PARAMS.scaled(mass=1.3, stiffness=0.7, link_inertia=1.2)])
def test_chain_of_integrators_at_random_states(params):
    rng = np.random.default_rng(7)
    m = params.input_gain
    for _ in range(200):
        x = rng.uniform([-4, -30, -4, -30], [4, 30, 4, 30])
        u = rng.uniform(-5, 5)
        z = linearising_coordinates(x, params)
        dz = derivative_along_field(x, u, params)
        np.testing.assert_allclose(dz[:3], z[1:], rtol=1e-12, atol=1e-9)
        expected = drift_term(x, params) + m * u
        assert abs(dz[3] - expected) <= 1e-9 * max(abs(expected), abs(drift_term(x, params)), 1.0)


def test_input_gain_is_k_over_i_j():
    assert PARAMS.input_gain == pytest.approx(7.47 / (1.35e-4 * 2.16e-3), rel=1e-15)
    assert drift_of(np.zeros(4), PARAMS) == 0.0


@pytest.mark.parametrize("x", [[0.0, 0.0, 0.0], [0.0, np.nan, 0.0, 0.0], [[0.0] * 4], "abcd"])
def test_bad_state_is_refused(x):
    with pytest.raises(InvalidArgumentError):
        linearising_coordinates(x, PARAMS)
    with pytest.raises(InvalidArgumentError):
        drift_term(x, PARAMS)


FRICTIONS = [
    NominalFriction(link_friction=2e-4, motor_friction=3e-3),
    NominalFriction(link_coulomb=0.01, motor_coulomb=0.03),
    NominalFriction(link_friction=1e-4, motor_friction=2e-3, link_coulomb=0.005, motor_coulomb=0.02),
]


def field_with_friction(x, u, params, friction):
    """Eq. (5) with the friction torques of core/friction.py on the link and the motor (complex-safe)."""
    x1, x2, x3, x4 = x
    spring = x1 - x3
    return np.array(
        [
            x2,
            -params.gravity_term * np.sin(x1)
            - params.link_stiffness * spring
            - friction.link_torque(x2) / params.link_inertia,
            x4,
            params.motor_stiffness * spring + (u - friction.motor_torque(x4)) / params.rotor_inertia,
        ]
    )


@pytest.mark.parametrize("friction", FRICTIONS)
def test_chain_of_integrators_with_friction_on_the_plant(friction):
    """z' = (z2, z3, z4, f + m u) along eq. (5) with viscous and Coulomb friction, by complex step."""
    params = PARAMS.scaled(mass=1.3, stiffness=0.7)
    rng = np.random.default_rng(11)
    m = params.input_gain
    h = 1e-30
    for i in range(300):
        # Velocities inside the Coulomb smoothing (|v| ~ v_s) as well as far outside it.
        spread = 0.05 if i % 2 else 30.0
        x = rng.uniform([-4, -spread, -4, -spread], [4, spread, 4, spread])
        u = rng.uniform(-5, 5)
        z = linearising_coordinates(x, params, friction)
        direction = field_with_friction(x, u, params, friction)
        dz = np.imag(coordinates_of(x + 1j * h * direction, params, friction)) / h
        np.testing.assert_allclose(dz[:3], z[1:], rtol=1e-12, atol=1e-9)
        f = drift_term(x, params, friction)
        expected = f + m * u
        assert abs(dz[3] - expected) <= 1e-9 * max(abs(expected), abs(f), 1.0)
        # The frictionless f misses what the friction adds (the check could fail).
    assert abs(drift_term(x, params, friction) - drift_term(x, params)) > 1e-6 * abs(drift_term(x, params))


def test_zero_friction_is_the_frictionless_arithmetic():
    rng = np.random.default_rng(3)
    for _ in range(50):
        x = rng.uniform([-4, -30, -4, -30], [4, 30, 4, 30])
        assert drift_of(x, PARAMS, NominalFriction()) == drift_of(x, PARAMS)
        assert np.array_equal(coordinates_of(x, PARAMS, NominalFriction()), coordinates_of(x, PARAMS))


def test_coordinates_and_drift_with_friction_matches_the_array_formulas():
    friction = FRICTIONS[2]
    x = [0.3, 0.01, 0.25, -0.4]
    z, f = coordinates_and_drift(
        *x,
        gravity_term=PARAMS.gravity_term,
        link_stiffness=PARAMS.link_stiffness,
        motor_stiffness=PARAMS.motor_stiffness,
        friction=(friction, PARAMS),
    )
    np.testing.assert_allclose(z, coordinates_of(np.array(x), PARAMS, friction), rtol=1e-13)
    assert f == pytest.approx(drift_of(np.array(x), PARAMS, friction), rel=1e-13)
