"""Orthonormal basis functions on [0, T], section 2 and eqs. (1)-(4).

A set {b_i} is orthonormal on [0, T] when the integral of b_i b_j over the
window is 1 for i = j and 0 otherwise. Both sets here start with the constant
b_0 = 1/sqrt(T), so a constant c is represented by w_0 = c sqrt(T).

Rule for t outside [0, T]: both sets are extended periodically, t -> t mod T.
For the Fourier set that is its own periodicity; for the Legendre set it
restarts the polynomials each window (the estimate jumps at the boundary
unless the learnt function is periodic in T).

The sets are public and built outside a ControllerConfig too, so their
constructors keep the checks the definitions need (an integer count >= 1, a
finite T > 0: b_0 = 1/sqrt(T)); the tuning ceiling of ``basis_count`` is the
config's alone.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from fjr_control.core.plant import Vector
from fjr_control.core.validation import choice, finite_scalar, positive, positive_int

BASIS_TYPES = ("fourier", "legendre")


class Basis(Protocol):
    """A vector b(t) of ``count`` orthonormal functions on [0, period]."""

    count: int
    period: float

    def evaluate(self, t: float) -> Vector:
        """Return b(t), shape (count,)."""
        ...

    def evaluate_unchecked(self, t: float) -> Vector:
        """``evaluate`` for a t the caller has already checked (a finite float)."""
        ...

    def evaluate_shared(self, t: float) -> Vector:
        """``evaluate_unchecked`` without the copy where the basis has a buffer: read it, never write it.

        The next call at another t may overwrite it (one control step reads b(t) in several places).
        """
        ...


class FourierBasis:
    """Real Fourier set: 1/sqrt(T), sqrt(2/T) cos(2 pi k t/T), sqrt(2/T) sin(2 pi k t/T).

    Ordered b_0, then cos and sin of k = 1, 2, ... interleaved (doc/control-law.md, section 6).
    """

    def __init__(self, *, count: int, period: float):
        self.count = positive_int("basis_count", count)
        self.period = positive("basis_period", period)
        # Odd indices 1, 3, .. hold the cosines of k = 1 .. count // 2, even indices 2, 4, .. the
        # sines of k = 1 .. (count - 1) // 2: one array of k serves both (the sines use its head).
        self._k = np.arange(1, self.count // 2 + 1, dtype=np.float64)
        self._k_theta = np.empty(self.count // 2)  # k theta at the t below (no per-call array)
        self._angles_t = math.nan  # the t whose k theta _k_theta holds (none yet)
        self._scale0 = 1.0 / math.sqrt(self.period)
        self._scale = math.sqrt(2.0 / self.period)
        # b(t) at the t below, and the views the ufuncs write through, built once.
        self._b = np.empty(self.count)
        self._b[0] = self._scale0
        self._b_t = math.nan
        self._views = (self._b[1::2], self._b[2::2], self._b[1:], self._k_theta[: (self.count - 1) // 2])

    def evaluate(self, t: float) -> Vector:
        return self.evaluate_unchecked(finite_scalar("t", t))

    def angles(self, t: float) -> Vector:
        r"""The angles k theta, k = 1 .. count // 2, at a checked t (a finite float): theta = 2 pi (t mod T) / T.

        A buffer the next call at another t overwrites; a call at the same t (b(t) and the bias
        estimator's b'(t), b''(t) of one control step) finds it computed.
        """
        if t != self._angles_t:
            theta = 2.0 * math.pi * (t % self.period) / self.period
            np.multiply(self._k, theta, self._k_theta)  # (out positional: a ufunc parses no keyword)
            self._angles_t = t
        return self._k_theta

    def evaluate_unchecked(self, t: float) -> Vector:
        """b(t) for a t the caller has checked (a finite float): a fresh array, as ``evaluate``."""
        return self.evaluate_shared(t).copy()

    def evaluate_shared(self, t: float) -> Vector:
        """b(t) for a checked t in the basis's own buffer, which the next call at another t overwrites.

        The same ufuncs on the same numbers as sqrt(2/T) cos(k theta), sqrt(2/T) sin(k theta)
        written out (bit for bit), with one multiply for k theta and one for the scale. The
        angle-addition recurrences were measured and not taken (doc/benchmarks.md, "Controller
        step"). A control step reads b(t) without keeping it (the law's and the bias estimator's
        products are new arrays), so it takes this buffer, not a copy.
        """
        if t != self._b_t:
            cosines, sines, tail, sine_angles = self._views
            np.cos(self.angles(t), cosines)
            np.sin(sine_angles, sines)
            np.multiply(tail, self._scale, tail)
            self._b_t = t
        return self._b


class LegendreBasis:
    """Shifted Legendre polynomials: sqrt((2n+1)/T) P_n(2 t/T - 1), n = 0 .. count-1.

    Evaluated by Bonnet's three-term recurrence, which is stable on [-1, 1].
    """

    def __init__(self, *, count: int, period: float):
        self.count = positive_int("basis_count", count)
        self.period = positive("basis_period", period)
        n = np.arange(self.count, dtype=np.float64)
        self._norm = np.sqrt((2.0 * n + 1.0) / self.period)

    def evaluate(self, t: float) -> Vector:
        return self.evaluate_unchecked(finite_scalar("t", t))

    def evaluate_unchecked(self, t: float) -> Vector:
        """b(t) for a t the caller has checked (a finite float)."""
        xi = 2.0 * (t % self.period) / self.period - 1.0
        p = np.empty(self.count)
        p[0] = 1.0
        if self.count > 1:
            p[1] = xi
        for n in range(1, self.count - 1):
            p[n + 1] = ((2 * n + 1) * xi * p[n] - n * p[n - 1]) / (n + 1)
        return p * self._norm

    def evaluate_shared(self, t: float) -> Vector:
        """``evaluate_unchecked``: a fresh array (this set has no buffer to share)."""
        return self.evaluate_unchecked(t)


def constant_weights(basis: Basis, value: float | Vector) -> Vector:
    r"""The weights of the constant ``value`` in ``basis``: :math:`w_0 = c \sqrt{T}`, every other 0.

    Both sets start with :math:`b_0 = 1/\sqrt{T}`. ``value`` a float: shape (count,); (N,) values:
    (N, count), one row per member.
    """
    c = np.asarray(value, dtype=np.float64)
    w = np.zeros((*c.shape, basis.count))
    w[..., 0] = c * math.sqrt(basis.period)
    return w


def make_basis(kind: str, *, count: int, period: float) -> FourierBasis | LegendreBasis:
    """Build the basis named ``kind`` ("fourier" or "legendre")."""
    kind = choice("basis_type", kind, BASIS_TYPES)
    if kind == "fourier":
        return FourierBasis(count=count, period=period)
    return LegendreBasis(count=count, period=period)
