"""References: closed-form derivatives agree with numerical differentiation."""

import math

import numpy as np
import pytest

from fjr_control.core import InvalidArgumentError, SineReference, SmoothStartReference


def check_derivatives(reference, times, h=1e-5, rtol=1e-6):
    for t in times:
        d_plus = reference.derivatives(t + h)
        d_minus = reference.derivatives(t - h)
        numeric = (d_plus[:4] - d_minus[:4]) / (2 * h)
        exact = reference.derivatives(t)[1:]
        scale = np.maximum(np.abs(exact), 1.0)
        assert np.all(np.abs(numeric - exact) <= rtol * scale * 1e3), (t, numeric, exact)


def test_sine_reference_is_the_reports():
    ref = SineReference()
    d = ref.derivatives(0.0)
    assert d[0] == pytest.approx(2 * math.pi) and d[1] == pytest.approx(2 * math.pi * 5)
    check_derivatives(ref, [0.1, 0.5, 1.3, 3.9])


def test_smooth_start_begins_at_rest_and_joins_the_base():
    base = SineReference()
    ref = SmoothStartReference(base, start=0.0, ramp_time=1.0)
    np.testing.assert_array_equal(ref.derivatives(0.0), np.zeros(5))
    for t in (1.0, 1.5, 3.0):
        np.testing.assert_array_equal(ref.derivatives(t), base.derivatives(t))
    check_derivatives(ref, [0.05, 0.3, 0.5, 0.77, 0.99])
    # Continuity of every derivative at the junction.
    np.testing.assert_allclose(ref.derivatives(1.0 - 1e-9), base.derivatives(1.0), rtol=1e-5, atol=1e-4)


def test_bad_arguments_are_refused():
    with pytest.raises(InvalidArgumentError):
        SineReference(frequency=math.nan)
    with pytest.raises(InvalidArgumentError):
        SmoothStartReference(SineReference(), start=0.0, ramp_time=-1.0)
    with pytest.raises(InvalidArgumentError):
        SineReference().derivatives(math.inf)
