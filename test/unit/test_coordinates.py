"""Eqs. (7)-(8): along the plant's vector field, z1' = z2, z2' = z3, z3' = z4, z4' = f + m u."""

import numpy as np
import pytest

from fjr_control.core import InvalidArgumentError, PlantParameters, drift_term, linearising_coordinates, vector_field
from fjr_control.core.coordinates import coordinates_of, drift_of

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
