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


SMOOTH_STEP_DERIVATIVES = [
    np.polynomial.Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70]).deriv(k) for k in range(5)
]


def straightforward_blend(r, start, ramp_time, t):
    """The smooth start as it was first written: numpy Polynomial objects evaluated per call."""
    tau = max(t, 0.0) / ramp_time
    sigma = [float(SMOOTH_STEP_DERIVATIVES[k](tau)) / ramp_time**k for k in range(5)]
    diff = [r[0] - start, *r[1:].tolist()]
    out = np.empty(5)
    out[0] = start + sigma[0] * diff[0]
    for n in range(1, 5):
        out[n] = sum(math.comb(n, k) * sigma[k] * diff[n - k] for k in range(n + 1))
    return out


def test_smooth_start_is_the_polynomial_objects_bit_for_bit():
    """Horner's rule on cached float coefficients gives the Polynomial objects' values, to the bit,
    over the whole ramp (both ends included), for the single reference and a batch's columns."""
    from fjr_control.core.reference import smooth_start_blend

    base = SineReference(offset=0.3, amplitude=1.1, frequency=4.0)
    ramp_time = 0.7
    ts = [0.0, 1e-12, ramp_time * (1.0 - 1e-15), *np.random.default_rng(4).uniform(0.0, ramp_time, 200).tolist()]
    starts = np.array([-0.2, 0.0, 1.7])
    for t in ts:
        r = base.derivatives(t)
        for start in starts.tolist():
            expected = straightforward_blend(r, start, ramp_time, t)
            got = SmoothStartReference(base, start=start, ramp_time=ramp_time).derivatives(t)
            np.testing.assert_array_equal(got, expected)
            assert np.array_equal(np.signbit(got), np.signbit(expected))  # zeros of the same sign
        batch = smooth_start_blend(r, starts, ramp_time, t)
        np.testing.assert_array_equal(
            batch, np.stack([straightforward_blend(r, s, ramp_time, t) for s in starts], axis=1)
        )


def leibniz_blend(r, start, ramp_time, t):
    """The smooth start's derivatives by Leibniz' rule as a generic sum over k (the definition)."""
    from fjr_control.core.reference import smooth_step_derivatives

    sigma = [v / ramp_time**k for k, v in enumerate(smooth_step_derivatives(max(t, 0.0) / ramp_time))]
    diff = [r[0] - start, *r[1:]]
    out = [start + sigma[0] * diff[0]]
    for n in range(1, 5):
        out.append(sum(math.comb(n, k) * sigma[k] * diff[n - k] for k in range(n + 1)))
    return out


def test_the_written_out_blend_is_leibniz_rule_bit_for_bit():
    from fjr_control.core.reference import blend_values

    rng = np.random.default_rng(7)
    base = SineReference()
    for _ in range(500):
        ramp = float(rng.uniform(0.05, 3.0))
        t = float(rng.uniform(-0.1, ramp))  # t < 0 too: the blend starts at rest
        start = float(rng.normal(0.0, 3.0))
        r = base.derivative_values(t)
        got, want = blend_values(r, start, ramp, t), leibniz_blend(r, start, ramp, t)
        assert [v.hex() for v in got] == [float(v).hex() for v in want], (ramp, t, start)
    starts = rng.normal(0.0, 3.0, size=7)  # a batch: one start angle per member
    r = base.derivative_values(0.4)
    for got, want in zip(blend_values(r, starts, 1.0, 0.4), leibniz_blend(r, starts, 1.0, 0.4), strict=True):
        assert np.array_equal(np.asarray(got).view(np.int64), np.asarray(want).view(np.int64))
