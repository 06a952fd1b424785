"""The weights of a constant, the start of every m_hat: b(t)^T w is the constant at every t, in both sets."""

import numpy as np
import pytest

from fjr_control.core.basis import constant_weights, make_basis


@pytest.mark.parametrize("kind", ["fourier", "legendre"])
def test_the_weights_of_a_constant_give_that_constant_at_every_time(kind):
    basis = make_basis(kind, count=7, period=0.8)
    ts = np.linspace(0.0, 3.0, 61)  # past the window too: both sets repeat with the period
    w = constant_weights(basis, 2.5e3)
    assert w.shape == (7,) and np.count_nonzero(w) == 1
    np.testing.assert_allclose([basis.evaluate(t) @ w for t in ts], 2.5e3, rtol=1e-13)
    members = constant_weights(basis, np.array([1.0, -4.0, 0.0]))
    assert members.shape == (3, 7)
    for row, c in zip(members, (1.0, -4.0, 0.0), strict=True):
        np.testing.assert_allclose([basis.evaluate(t) @ row for t in ts], c, rtol=1e-13, atol=1e-15)
