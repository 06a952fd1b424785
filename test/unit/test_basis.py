"""Orthonormality (1) of the bases on [0, T], and their rule for t > T."""

import math

import numpy as np
import pytest

from fjr_control.core import FourierBasis, InvalidArgumentError, LegendreBasis, make_basis


def gram_fourier(basis, points):
    # The rectangle rule on a full period is exact for trigonometric
    # polynomials of degree < points; b_i b_j has degree <= count.
    t = np.arange(points) * basis.period / points
    values = np.array([basis.evaluate(ti) for ti in t])
    return values.T @ values * (basis.period / points)


def gram_legendre(basis):
    # Gauss-Legendre with n nodes is exact for polynomials of degree 2n - 1.
    nodes, weights = np.polynomial.legendre.leggauss(basis.count + 1)
    t = (nodes + 1.0) * basis.period / 2.0
    values = np.array([basis.evaluate(ti) for ti in t])
    return (values.T * weights) @ values * (basis.period / 2.0)


@pytest.mark.parametrize(("count", "period"), [(1, 1.0), (2, 0.3), (7, 2.5), (300, 2 * math.pi / 5)])
def test_fourier_gram_matrix_is_identity(count, period):
    gram = gram_fourier(FourierBasis(count=count, period=period), points=2 * count + 8)
    assert np.max(np.abs(gram - np.eye(count))) < 1e-6


@pytest.mark.parametrize(("count", "period"), [(1, 1.0), (5, 0.7), (40, 4.0), (300, 5.0)])
def test_legendre_gram_matrix_is_identity(count, period):
    gram = gram_legendre(LegendreBasis(count=count, period=period))
    assert np.max(np.abs(gram - np.eye(count))) < 1e-6


def test_fourier_layout_is_constant_then_cos_sin_pairs():
    basis = FourierBasis(count=5, period=2.0)
    t = 0.3
    theta = 2 * math.pi * t / 2.0
    expected = [1 / math.sqrt(2.0)] + [f(k * theta) * math.sqrt(2 / 2.0) for k in (1, 2) for f in (math.cos, math.sin)]
    np.testing.assert_allclose(basis.evaluate(t), expected, rtol=1e-14)


@pytest.mark.parametrize("kind", ["fourier", "legendre"])
def test_beyond_the_window_the_basis_repeats(kind):
    basis = make_basis(kind, count=9, period=1.5)
    for t in (0.0, 0.2, 1.1):
        np.testing.assert_allclose(basis.evaluate(t + 3 * 1.5), basis.evaluate(t), atol=1e-12)


def test_a_constant_is_the_first_coefficient_times_sqrt_period():
    for kind in ("fourier", "legendre"):
        basis = make_basis(kind, count=6, period=3.0)
        w = np.zeros(6)
        w[0] = 2.5 * math.sqrt(3.0)
        assert w @ basis.evaluate(1.234) == pytest.approx(2.5, rel=1e-14)


@pytest.mark.parametrize(
    "call",
    [
        lambda: FourierBasis(count=0, period=1.0),
        lambda: FourierBasis(count=3.5, period=1.0),
        lambda: FourierBasis(count=True, period=1.0),
        lambda: LegendreBasis(count=4, period=0.0),
        lambda: LegendreBasis(count=4, period=math.inf),
        lambda: make_basis("chebyshev", count=3, period=1.0),
        lambda: FourierBasis(count=3, period=1.0).evaluate(math.nan),
    ],
)
def test_bad_arguments_are_refused(call):
    with pytest.raises(InvalidArgumentError):
        call()


@pytest.mark.parametrize("count", [1, 2, 3, 30, 31, 300, 301])
def test_fourier_basis_is_the_formula_bit_for_bit(count):
    """evaluate (one k theta array, ufuncs into the output) is, to the bit, 1/sqrt(T),
    sqrt(2/T) cos(k theta), sqrt(2/T) sin(k theta) with theta = 2 pi (t mod T)/T, over a long run of
    t (many periods, odd and even counts). The formula is evaluated for all t at once (the same
    operations on each element as one t at a time, in a fraction of the time)."""
    period = 1.7
    basis = FourierBasis(count=count, period=period)
    rng = np.random.default_rng(5)
    ts = np.array([0.0, period, *np.arange(0.0, 40.0, 0.0137), *rng.uniform(0.0, 1e4, 200)])
    theta = 2.0 * math.pi * (ts % period) / period
    k_theta = theta[:, None] * np.arange(1, count // 2 + 1, dtype=np.float64)[None, :]
    expected = np.empty((len(ts), 2 * (count // 2) + 1))
    expected[:, 0] = 1.0 / math.sqrt(period)
    expected[:, 1::2] = math.sqrt(2.0 / period) * np.cos(k_theta)
    expected[:, 2::2] = math.sqrt(2.0 / period) * np.sin(k_theta)
    got = np.array([basis.evaluate(t).copy() for t in ts])  # a copy: evaluate may reuse its output
    unchecked = np.array([basis.evaluate_unchecked(float(t)).copy() for t in ts])
    assert got.shape == (len(ts), count)
    np.testing.assert_array_equal(got, expected[:, :count])
    np.testing.assert_array_equal(unchecked, got)


def test_fourier_basis_gives_a_fresh_array_at_a_repeated_t():
    """b(t) is computed into a buffer once per t and copied out: a caller that writes into its b(t),
    or asks again at the same t, or at another t in between, gets the formula's bits every time."""
    basis = FourierBasis(count=15, period=1.3)
    first = basis.evaluate(0.4)
    expected = first.copy()
    first[:] = np.nan  # the caller's own array
    np.testing.assert_array_equal(basis.evaluate(0.4), expected)
    other = basis.evaluate(0.9)
    assert not np.array_equal(other, expected)
    np.testing.assert_array_equal(basis.evaluate(0.4), expected)
    assert basis.evaluate(0.4) is not basis.evaluate(0.4)


@pytest.mark.parametrize("kind", ["fourier", "legendre"])
def test_the_shared_b_has_the_fresh_ones_bits_and_leaves_earlier_copies_alone(kind):
    """evaluate_shared (a control step's b(t), read in place) gives evaluate's bits at every t; the
    Fourier set's is its one buffer, which a copy taken before (evaluate_unchecked) does not follow."""
    basis = make_basis(kind, count=15, period=1.3)
    ts = [0.0, 0.4, 0.4, 0.9, 1.3, 7.77, 0.4]
    for t in ts:
        np.testing.assert_array_equal(basis.evaluate_shared(t), basis.evaluate(t))
    kept = basis.evaluate_unchecked(0.4)
    expected = kept.copy()
    shared = basis.evaluate_shared(0.9)
    np.testing.assert_array_equal(kept, expected)
    assert not np.array_equal(shared, expected)
    if kind == "fourier":
        assert basis.evaluate_shared(0.4) is shared  # the buffer, overwritten at another t
        np.testing.assert_array_equal(shared, expected)
