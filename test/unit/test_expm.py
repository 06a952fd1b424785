"""core/expm.py against exponentials known in closed form, and a stack's independence."""

import math

import numpy as np
import pytest

from fjr_control.core import InvalidArgumentError
from fjr_control.core.expm import expm


@pytest.mark.parametrize("angle", [1e-3, 0.4, 3.0, 250.0])
def test_a_skew_matrix_gives_the_rotation(angle):
    # e^{[[0, t], [-t, 0]]} = [[cos t, sin t], [-sin t, cos t]]; t = 250 needs ~10 squarings.
    rotation = expm(np.array([[[0.0, angle], [-angle, 0.0]]]))[0]
    expected = np.array([[math.cos(angle), math.sin(angle)], [-math.sin(angle), math.cos(angle)]])
    np.testing.assert_allclose(rotation, expected, rtol=0.0, atol=1e-15 * max(1.0, angle) ** 2)


def test_a_nilpotent_matrix_gives_its_finite_series():
    # N = t (shift): e^N = I + N + N^2/2 + N^3/6 exactly, here with a norm that needs squaring.
    t = 7.0
    n = np.diag([t, t, t], k=1)
    expected = np.eye(4) + n + n @ n / 2 + n @ n @ n / 6
    np.testing.assert_allclose(expm(n[None])[0], expected, rtol=1e-14)


def test_a_diagonal_matrix_gives_the_exponentials_and_a_stack_is_each_alone():
    rng = np.random.default_rng(5)
    stack = rng.normal(size=(6, 5, 5)) * np.array([0.01, 0.3, 1.0, 4.0, 30.0, 0.0])[:, None, None]
    together = expm(stack)
    for i in range(len(stack)):
        np.testing.assert_array_equal(together[i], expm(stack[i : i + 1])[0])  # the same bits
    np.testing.assert_array_equal(together[5], np.eye(5))
    d = np.diag([-2.0, 0.5, 3.0])
    np.testing.assert_allclose(expm(d[None])[0], np.diag(np.exp([-2.0, 0.5, 3.0])), rtol=1e-14)
    # e^{A} e^{-A} = I for a general matrix.
    a = stack[3]
    np.testing.assert_allclose(expm(a[None])[0] @ expm(-a[None])[0], np.eye(5), atol=1e-11)


def test_a_matrix_alone_is_the_stack_of_one():
    a = np.array([[0.1, 2.0], [-3.0, 0.4]])
    np.testing.assert_array_equal(expm(a), expm(a[None])[0])


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (np.zeros((2, 3)), "square matrix"),
        (np.zeros((1, 2, 3)), "square matrix"),
    ],
)
def test_bad_matrices_are_refused(value, message):
    with pytest.raises(InvalidArgumentError, match=message):
        expm(value)


def test_a_non_finite_matrix_gives_nan_and_leaves_its_stack_alone():
    huge = [[1e308, 0.0], [1e308, 0.0]]  # finite entries, an infinite norm
    stack = np.array([[[0.0, 1.0], [-1.0, 0.0]], [[np.inf, 0.0], [0.0, 0.0]], [[0.5, 0.0], [0.0, 0.5]], huge])
    result = expm(stack)
    assert np.all(np.isnan(result[1])) and np.all(np.isnan(result[3]))
    np.testing.assert_array_equal(result[0], expm(stack[0]))
    np.testing.assert_array_equal(result[2], expm(stack[2]))
